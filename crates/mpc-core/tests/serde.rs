//! Configuration files: the settings round-trip through serde (feature `serde`), unknown fields
//! are rejected, omitted fields take their documented defaults, and validation after loading
//! names a bad field.
#![cfg(feature = "serde")]

use mpc_core::{
    ActiveSetSettings, Backend, ClarabelSettings, Fallback, Limits, MpcConfig, OsqpSettings,
    RiccatiSettings, SlackPenalty, SolverSettings, Weight,
};

fn thesis_like() -> MpcConfig {
    MpcConfig {
        horizon: 10,
        state_weight: Weight::Diagonal(vec![1e3, 1e6]),
        input_rate_weight: Weight::Scalar(1e6),
        state_limits: Some(Limits::new(vec![1.2, -4.6e-4], vec![1.55, 4.6e-4])),
        input_limits: Some(Limits::symmetric(&[4.6e-4])),
        total_input_limit: Some(5e-4),
        state_slack: SlackPenalty {
            quadratic: Some(Weight::Scalar(1e5)),
            linear: None,
        },
        ..MpcConfig::new(2, 1)
    }
}

#[test]
fn config_and_settings_round_trip() {
    let config = thesis_like();
    let text = serde_json::to_string_pretty(&config).expect("serialisable");
    let back: MpcConfig = serde_json::from_str(&text).expect("deserialisable");
    assert_eq!(back, config);
    back.validate().expect("valid after loading");

    let settings = SolverSettings {
        backend: Backend::Riccati,
        time_limit: Some(2e-3),
        fallback: Fallback::Constant(vec![0.0]),
        riccati: RiccatiSettings { warm_start: false },
        clarabel: ClarabelSettings {
            iterative_refinement: true,
        },
        osqp: OsqpSettings {
            max_iterations: 100,
        },
        active_set: ActiveSetSettings {
            max_iterations: 50,
            ..ActiveSetSettings::default()
        },
        ..SolverSettings::default()
    };
    let text = serde_json::to_string(&settings).expect("serialisable");
    let back: SolverSettings = serde_json::from_str(&text).expect("deserialisable");
    assert_eq!(back, settings);
}

#[test]
fn omitted_fields_take_defaults() {
    let config: MpcConfig =
        serde_json::from_str(r#"{"state_dimension": 2, "input_dimension": 1}"#).expect("minimal");
    assert_eq!(config, MpcConfig::new(2, 1));
    let settings: SolverSettings = serde_json::from_str("{}").expect("empty");
    assert_eq!(settings, SolverSettings::default());
}

#[test]
fn unknown_fields_are_rejected() {
    let error = serde_json::from_str::<MpcConfig>(
        r#"{"state_dimension": 2, "input_dimension": 1, "horizn": 5}"#,
    )
    .expect_err("typo");
    assert!(error.to_string().contains("horizn"), "{error}");
    let error = serde_json::from_str::<SolverSettings>(r#"{"tolerence": 1e-6}"#).expect_err("typo");
    assert!(error.to_string().contains("tolerence"), "{error}");
    // Backend-only settings live in their backend's struct, which rejects unknown fields too;
    // the old flat names are unknown.
    for (text, field) in [
        (r#"{"riccati": {"warm_strat": false}}"#, "warm_strat"),
        (r#"{"osqp": {"max_iteration": 10}}"#, "max_iteration"),
        (r#"{"warm_start": false}"#, "warm_start"),
        (r#"{"admm_max_iterations": 10}"#, "admm_max_iterations"),
    ] {
        let error = serde_json::from_str::<SolverSettings>(text).expect_err("unknown field");
        assert!(error.to_string().contains(field), "{error}");
    }
}

#[test]
fn validation_after_loading_names_the_field() {
    let config: MpcConfig = serde_json::from_str(
        r#"{"state_dimension": 2, "input_dimension": 1, "state_weight": {"Diagonal": [1.0, -2.0]}}"#,
    )
    .expect("well-formed");
    let message = config.validate().expect_err("negative weight").to_string();
    assert!(message.contains("state_weight"), "{message}");
    let settings: SolverSettings =
        serde_json::from_str(r#"{"osqp": {"max_iterations": 0}}"#).expect("well-formed");
    let message = settings.validate().expect_err("no iterations").to_string();
    assert!(message.contains("osqp.max_iterations"), "{message}");
}
