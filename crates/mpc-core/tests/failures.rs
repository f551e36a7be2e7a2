//! Bad configurations are rejected with the field and value named; bad step data and solver
//! failures return an error and an admissible fallback, never NaN or an out-of-limit input.

mod common;

use mpc_core::nalgebra::DMatrix;
use mpc_core::{
    ActiveSetSettings, Error, Fallback, Limits, ModelPattern, Mpc, MpcConfig, OsqpSettings,
    SlackPenalty, SolveStatus, SolverSettings, Weight,
};
use proptest::prelude::*;

/// A double integrator (position, velocity) with an input box `[-1, 2]` on two inputs that
/// both push the velocity, and a total limit of 1.5.
fn config() -> MpcConfig {
    MpcConfig {
        horizon: 8,
        state_limits: Some(Limits::new(vec![-5.0, -2.0], vec![5.0, 2.0])),
        input_limits: Some(Limits::new(vec![-1.0, -1.0], vec![2.0, 2.0])),
        total_input_limit: Some(1.5),
        input_rate_weight: Weight::Scalar(0.1),
        ..MpcConfig::new(2, 2)
    }
}

fn model() -> (DMatrix<f64>, DMatrix<f64>) {
    let h = 0.1;
    (
        DMatrix::from_row_slice(2, 2, &[1.0, h, 0.0, 1.0]),
        DMatrix::from_row_slice(2, 2, &[0.5 * h * h, 0.5 * h * h, h, h]),
    )
}

fn ready(settings: SolverSettings) -> Mpc {
    let mut mpc = Mpc::new(config(), settings).expect("valid configuration");
    let (a, b) = model();
    mpc.set_model(&a, &b).expect("valid model");
    mpc.set_constant_reference(&[3.0, 0.0])
        .expect("valid reference");
    mpc
}

fn rejected(config: MpcConfig) -> Error {
    match Mpc::new(config, SolverSettings::default()) {
        Ok(_) => panic!("configuration accepted"),
        Err(error) => error,
    }
}

#[test]
fn configuration_errors_name_field_and_value() {
    let cases: Vec<(MpcConfig, &str)> = vec![
        (
            MpcConfig {
                horizon: 0,
                ..config()
            },
            "horizon",
        ),
        (MpcConfig::new(0, 1), "state_dimension"),
        (MpcConfig::new(1, 0), "input_dimension"),
        (
            MpcConfig {
                state_weight: Weight::Diagonal(vec![1.0]),
                ..config()
            },
            "state_weight",
        ),
        (
            MpcConfig {
                state_weight: Weight::Diagonal(vec![1.0, f64::NAN]),
                ..config()
            },
            "state_weight",
        ),
        (
            MpcConfig {
                terminal_weight: Some(Weight::Matrix(vec![vec![1.0, 2.0], vec![2.0, 1.0]])),
                ..config()
            },
            "terminal_weight",
        ),
        (
            MpcConfig {
                input_weight: Weight::Matrix(vec![vec![1.0, 0.5], vec![0.0, 1.0]]),
                ..config()
            },
            "input_weight",
        ),
        (
            MpcConfig {
                input_weight: Weight::Scalar(0.0),
                input_rate_weight: Weight::Scalar(0.0),
                ..config()
            },
            "input_weight + input_rate_weight",
        ),
        (
            MpcConfig {
                state_limits: Some(Limits::new(vec![1.0, 0.0], vec![0.0, 1.0])),
                ..config()
            },
            "state_limits",
        ),
        (
            MpcConfig {
                input_limits: Some(Limits::new(vec![0.0], vec![1.0])),
                ..config()
            },
            "input_limits",
        ),
        (
            MpcConfig {
                total_input_limit: Some(-1.0),
                ..config()
            },
            "total_input_limit",
        ),
        (
            MpcConfig {
                state_slack: SlackPenalty {
                    quadratic: Some(Weight::Scalar(-1.0)),
                    linear: None,
                },
                ..config()
            },
            "state_slack.quadratic",
        ),
        (
            MpcConfig {
                state_scale: Some(vec![1.0, 0.0]),
                ..config()
            },
            "state_scale",
        ),
        (
            MpcConfig {
                model_pattern: Some(ModelPattern {
                    a_entries: vec![(0, 2)],
                    b_entries: vec![],
                }),
                ..config()
            },
            "model_pattern.a_entries",
        ),
    ];
    for (config, field) in cases {
        let error = rejected(config);
        let message = error.to_string();
        assert!(
            message.contains(field),
            "`{message}` does not name `{field}`"
        );
    }
    // The value is in the message too.
    let message = rejected(MpcConfig {
        total_input_limit: Some(-1.0),
        ..config()
    })
    .to_string();
    assert!(message.contains("-1"), "{message}");
}

#[test]
fn input_box_and_total_limit_must_intersect() {
    let error = rejected(MpcConfig {
        input_limits: Some(Limits::new(vec![1.0, 1.0], vec![2.0, 2.0])),
        total_input_limit: Some(1.5),
        ..config()
    });
    assert_eq!(
        error,
        Error::NoAdmissibleInput {
            minimum_total: 2.0,
            total_input_limit: 1.5
        }
    );
}

#[test]
fn settings_errors_name_field() {
    for (settings, field) in [
        (
            SolverSettings {
                tolerance: 0.0,
                ..SolverSettings::default()
            },
            "tolerance",
        ),
        (
            SolverSettings {
                max_iterations: 0,
                ..SolverSettings::default()
            },
            "max_iterations",
        ),
        (
            SolverSettings {
                time_limit: Some(-1e-3),
                ..SolverSettings::default()
            },
            "time_limit",
        ),
        (
            SolverSettings {
                fallback: Fallback::Constant(vec![0.0]),
                ..SolverSettings::default()
            },
            "fallback",
        ),
        (
            SolverSettings {
                osqp: OsqpSettings { max_iterations: 0 },
                ..SolverSettings::default()
            },
            "osqp.max_iterations",
        ),
        (
            SolverSettings {
                active_set: ActiveSetSettings {
                    max_iterations: 0,
                    ..ActiveSetSettings::default()
                },
                ..SolverSettings::default()
            },
            "active_set.max_iterations",
        ),
    ] {
        let message = Mpc::new(config(), settings)
            .expect_err("rejected")
            .to_string();
        assert!(
            message.contains(field),
            "`{message}` does not name `{field}`"
        );
    }
}

#[test]
fn non_finite_step_data_fails_with_hold() {
    let mut mpc = ready(SolverSettings::default());
    for (x0, u_prev, field) in [
        ([f64::NAN, 0.0], [0.0, 0.0], "x0"),
        ([0.0, f64::INFINITY], [0.0, 0.0], "x0"),
        ([0.0, 0.0], [f64::NAN, 0.0], "u_prev"),
    ] {
        let failure = mpc.solve(&x0, &u_prev).expect_err("bad data");
        assert!(
            matches!(failure.error, Error::NonFinite { field: f, .. } if f == field),
            "{}",
            failure.error
        );
        assert_eq!(failure.fallback_input, &[0.0, 0.0]);
    }
    let failure = mpc.solve(&[0.0], &[0.0, 0.0]).expect_err("bad size");
    assert!(matches!(
        failure.error,
        Error::DimensionMismatch {
            field: "x0",
            expected: 2,
            actual: 1
        }
    ));
}

#[test]
fn bad_setter_data_poisons_the_stage_until_fixed() {
    let mut mpc = ready(SolverSettings::default());
    assert!(mpc.solve(&[0.0, 0.0], &[0.0, 0.0]).is_ok());

    let error = mpc
        .set_reference(3, &[f64::NAN, 0.0])
        .expect_err("NaN reference");
    assert!(matches!(
        error,
        Error::NonFinite {
            field: "reference",
            index: 0,
            ..
        }
    ));
    let failure = mpc
        .solve(&[0.0, 0.0], &[0.0, 0.0])
        .expect_err("stale reference is not used");
    assert!(matches!(
        failure.error,
        Error::NonFinite {
            field: "reference",
            index: 0,
            ..
        }
    ));
    mpc.set_reference(3, &[3.0, 0.0]).expect("valid reference");
    assert!(mpc.solve(&[0.0, 0.0], &[0.0, 0.0]).is_ok());

    let (a, b) = model();
    let mut bad = a.clone();
    bad[(1, 0)] = f64::INFINITY;
    assert!(mpc.set_stage_model(2, &bad, &b).is_err());
    assert!(mpc.solve(&[0.0, 0.0], &[0.0, 0.0]).is_err());
    mpc.set_stage_model(2, &a, &b).expect("valid model");
    assert!(mpc.solve(&[0.0, 0.0], &[0.0, 0.0]).is_ok());

    assert!(matches!(
        mpc.set_reference(0, &[0.0, 0.0]),
        Err(Error::StageOutOfRange {
            stage: 0,
            first: 1,
            last: 8,
            ..
        })
    ));
    assert!(matches!(
        mpc.set_stage_model(8, &a, &b),
        Err(Error::StageOutOfRange {
            stage: 8,
            first: 0,
            last: 7,
            ..
        })
    ));
}

#[test]
fn missing_model_fails() {
    let mut mpc = Mpc::new(config(), SolverSettings::default()).expect("valid configuration");
    let failure = mpc
        .solve(&[0.0, 0.0], &[0.0, 0.0])
        .expect_err("no model yet");
    assert!(matches!(
        failure.error,
        Error::MissingData {
            field: "model",
            stage: 0
        }
    ));
}

#[test]
fn model_outside_declared_pattern_is_rejected() {
    let (a, b) = model();
    let config = MpcConfig {
        model_pattern: Some(ModelPattern::from_models([(&a, &b)])),
        ..config()
    };
    let mut mpc = Mpc::new(config, SolverSettings::default()).expect("valid configuration");
    let mut outside = a.clone();
    outside[(1, 0)] = 0.3;
    assert!(matches!(
        mpc.set_model(&outside, &b),
        Err(Error::OutsidePattern {
            field: "model_a",
            row: 1,
            col: 0,
            ..
        })
    ));
}

#[test]
fn solver_limits_fail_with_fallback() {
    for backend in common::backends() {
        let mut mpc = ready(SolverSettings {
            backend,
            time_limit: Some(1e-9),
            ..SolverSettings::default()
        });
        let failure = mpc.solve(&[0.0, 0.0], &[0.0, 0.0]).expect_err("no time");
        assert!(
            matches!(
                failure.error,
                Error::SolverFailed {
                    status: SolveStatus::TimeLimit,
                    ..
                }
            ),
            "{backend:?}: {}",
            failure.error
        );
        assert_eq!(failure.fallback_input, &[0.0, 0.0]);

        // From x = -4 the unconstrained optimum breaks the input limits: one change of the
        // active set is not enough either.
        let mut mpc = ready(SolverSettings {
            backend,
            max_iterations: 1,
            active_set: ActiveSetSettings {
                max_iterations: 1,
                ..ActiveSetSettings::default()
            },
            ..SolverSettings::default()
        });
        let failure = mpc
            .solve(&[-4.0, 0.0], &[0.0, 0.0])
            .expect_err("one iteration is not enough");
        assert!(
            matches!(
                failure.error,
                Error::SolverFailed {
                    status: SolveStatus::IterationLimit,
                    ..
                }
            ),
            "{backend:?}: {}",
            failure.error
        );
    }
}

#[test]
fn fallback_policies_are_admissible() {
    let admissible = |u: &[f64]| {
        u.iter().all(|value| (-1.0..=2.0).contains(value))
            && u.iter().map(|value| value.abs()).sum::<f64>() <= 1.5
    };
    let failing = |fallback: Fallback| {
        ready(SolverSettings {
            fallback,
            ..SolverSettings::default()
        })
    };
    // Constant, projected onto the limits.
    let mut mpc = failing(Fallback::Constant(vec![3.0, -3.0]));
    let fallback = mpc
        .solve(&[f64::NAN, 0.0], &[0.0, 0.0])
        .expect_err("bad data")
        .fallback_input
        .to_vec();
    assert!(admissible(&fallback), "{fallback:?}");
    assert!(fallback[0] > 0.0 && fallback[1] < 0.0);
    // Previous input, projected (here it was out of the box).
    let mut mpc = failing(Fallback::PreviousInput);
    let fallback = mpc
        .solve(&[f64::NAN, 0.0], &[1.0, 0.25])
        .expect_err("bad data")
        .fallback_input
        .to_vec();
    assert_eq!(fallback, vec![1.0, 0.25]);
    let fallback = mpc
        .solve(&[f64::NAN, 0.0], &[5.0, 5.0])
        .expect_err("bad data")
        .fallback_input
        .to_vec();
    assert!(admissible(&fallback), "{fallback:?}");
    // Shifted plan: the second input of the last successful plan, then hold.
    let mut mpc = failing(Fallback::ShiftedPlan);
    let planned = mpc
        .solve(&[0.0, 0.0], &[0.0, 0.0])
        .expect("solvable")
        .input(1)
        .to_vec();
    let fallback = mpc
        .solve(&[f64::NAN, 0.0], &[0.0, 0.0])
        .expect_err("bad data")
        .fallback_input
        .to_vec();
    assert_eq!(fallback, planned);
    let fallback = mpc
        .solve(&[f64::NAN, 0.0], &[0.0, 0.0])
        .expect_err("bad data")
        .fallback_input
        .to_vec();
    assert_eq!(fallback, vec![0.0, 0.0]);
}

#[test]
fn hold_outside_the_box_is_its_point_closest_to_zero() {
    let config = MpcConfig {
        input_limits: Some(Limits::new(vec![0.5, -2.0], vec![1.0, -0.25])),
        total_input_limit: Some(2.0),
        ..config()
    };
    let mut mpc = Mpc::new(config, SolverSettings::default()).expect("valid configuration");
    let failure = mpc
        .solve(&[0.0, 0.0], &[0.0, 0.0])
        .expect_err("model missing");
    assert_eq!(failure.fallback_input, &[0.5, -0.25]);
}

/// Random systems (stable and unstable), weights and limits spread over up to six decades,
/// initial states (also outside the limits) and previous inputs: every step either succeeds with
/// a finite, admissible first input and a finite plan, or fails with an admissible fallback.
#[derive(Debug, Clone)]
struct RandomProblem {
    n: usize,
    m: usize,
    horizon: usize,
    values: Vec<f64>,
    spread: f64,
    instability: f64,
}

fn random_problem() -> impl Strategy<Value = RandomProblem> {
    (
        1usize..6,
        1usize..4,
        1usize..15,
        proptest::collection::vec(-1.0f64..1.0, 96),
        0.0f64..3.0,
        0.0f64..1.5,
    )
        .prop_map(
            |(n, m, horizon, values, spread, instability)| RandomProblem {
                n,
                m,
                horizon,
                values,
                spread,
                instability,
            },
        )
}

proptest! {
    #![proptest_config(common::config(128))]

    #[test]
    fn random_problems_never_give_nan_or_out_of_limit_inputs(problem in random_problem()) {
        let RandomProblem { n, m, horizon, ref values, spread, instability } = problem;
        let at = |k: usize| values[k % values.len()];
        let magnitude = |k: usize| 10f64.powf(spread * at(k));
        let state_bound: Vec<f64> = (0..n).map(|i| magnitude(i) * (0.5 + at(i + 1).abs())).collect();
        let input_bound: Vec<f64> = (0..m).map(|i| magnitude(i + 7) * (0.5 + at(i + 3).abs())).collect();
        let total = input_bound.iter().sum::<f64>() * (0.3 + 0.5 * at(5).abs());
        let config = MpcConfig {
            horizon,
            state_weight: Weight::Diagonal((0..n).map(|i| magnitude(i + 11).powi(2) / state_bound[i].powi(2)).collect()),
            input_weight: Weight::Diagonal((0..m).map(|i| 1e-2 * magnitude(i + 13) / input_bound[i].powi(2)).collect()),
            input_rate_weight: Weight::Scalar(at(17).abs() / input_bound[0].powi(2)),
            state_limits: Some(Limits::symmetric(&state_bound)),
            input_limits: Some(Limits::symmetric(&input_bound)),
            total_input_limit: Some(total),
            ..MpcConfig::new(n, m)
        };
        // Every backend on every problem.
        for backend in common::backends() {
            let mut mpc = Mpc::new(config.clone(), SolverSettings { backend, ..SolverSettings::default() })
                .map_err(|error| TestCaseError::fail(error.to_string()))?;
            let a = DMatrix::from_fn(n, n, |i, j| (if i == j { 0.6 + 0.4 * instability } else { 0.0 }) + 0.5 * at(i * 3 + j * 7 + 20));
            let b = DMatrix::from_fn(n, m, |i, j| (at(i * 5 + j + 40) + if i == j { 0.5 } else { 0.0 }) * state_bound[i] / input_bound[j]);
            mpc.set_model(&a, &b).map_err(|error| TestCaseError::fail(error.to_string()))?;
            let references: Vec<f64> = (0..horizon * n).map(|k| 3.0 * at(k + 50) * state_bound[k % n]).collect();
            mpc.set_reference_trajectory(&references).map_err(|error| TestCaseError::fail(error.to_string()))?;
            let x0: Vec<f64> = (0..n).map(|i| 2.0 * at(i + 60) * state_bound[i]).collect();
            let u_prev: Vec<f64> = (0..m).map(|i| 2.0 * at(i + 70) * input_bound[i]).collect();
            match mpc.solve(&x0, &u_prev) {
                Ok(solution) => {
                    let u0 = solution.first_input().to_vec();
                    prop_assert!(solution.inputs().iter().chain(solution.states()).all(|value| value.is_finite()));
                    prop_assert!(solution.max_slack().is_finite());
                    prop_assert!(mpc.is_admissible_input(&u0), "{u0:?}");
                }
                Err(failure) => {
                    // Clarabel fails on a few of these badly scaled problems (about 4 in 1000);
                    // the failure must then be reported with an admissible fallback. The Riccati
                    // backend solved 1000 of 1000 in an offline run with the same generator; the
                    // active-set backend solves all 128 here.
                    let fallback = failure.fallback_input.to_vec();
                    let error = failure.error.to_string();
                    prop_assert!(mpc.is_admissible_input(&fallback), "{fallback:?}");
                    prop_assert!(common::is_clarabel(backend), "{backend:?} failed: {error}");
                }
            }
        }
    }
}
