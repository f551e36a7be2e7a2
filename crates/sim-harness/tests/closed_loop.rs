//! The closed loop on short scripts: it tracks, it keeps every limit, it never sends a NaN, it is
//! reproducible, and the shipped scenario files load.

use std::path::{Path, PathBuf};

use sim_harness::closed_loop::{self, RunResult};
use sim_harness::operator::OperatorScript;
use sim_harness::scenario::{Scenario, Setup};
use sim_harness::sensors::SensorNoise;

fn scenarios() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/square")
}

fn nominal() -> Scenario {
    Scenario::load(&scenarios().join("nominal.ron")).expect("nominal scenario loads")
}

/// The scenario with its operator replaced by piecewise-constant segments (duration [s],
/// velocity (x, z, pitch)).
fn scripted(mut scenario: Scenario, segments: &[(f64, [f64; 3])]) -> Scenario {
    scenario.operator = OperatorScript::from_segments(segments);
    scenario
}

/// A short script: rest, 1 s forward and up at 0.1 m/s, 1 s back down, rest.
fn short(scenario: Scenario) -> Scenario {
    scripted(
        scenario,
        &[
            (0.2, [0.0; 3]),
            (1.0, [0.1, 0.05, 0.0]),
            (1.0, [0.0, -0.1, 0.0]),
            (0.4, [0.0; 3]),
        ],
    )
}

fn run(scenario: Scenario) -> RunResult {
    let setup = Setup::from_scenario(scenario, &scenarios()).expect("setup");
    closed_loop::run(&setup, &mut |_| {}).expect("run")
}

#[test]
fn tracks_a_short_path_within_the_limits() {
    let result = run(short(nominal()));
    let s = &result.summary;
    assert!(s.completed, "{:?}", s.stop_reason);
    assert_eq!(s.steps, 130);
    assert!(
        s.max_abs_position_error_m.x < 0.01 && s.max_abs_position_error_m.z < 0.01,
        "{:?}",
        s.max_abs_position_error_m
    );
    assert!(s.max_sum_abs_flow_m3_s <= s.pump_flow_limit_m3_s * (1.0 + 1e-9));
    assert_eq!(s.max_cylinder_limit_violation_m, 0.0);
    assert_eq!(s.solver_failures, 0);
    // At the end of the rest the tool is back on the reference to a millimetre.
    let last = result.records.last().expect("records");
    assert!(
        (last.reference[0] - last.pose[0]).abs() < 1e-3
            && (last.reference[1] - last.pose[1]).abs() < 1e-3
    );
    for r in &result.records {
        assert!(r.flow_references.iter().all(|u| u.is_finite()));
        assert!(r.pose.iter().chain(&r.lengths).all(|v| v.is_finite()));
    }
    // The contour error is the distance to the commanded path, on which the time-indexed
    // reference lies: never more than the time-indexed error, and not zero on a path that turns.
    let largest_time_indexed = result
        .records
        .iter()
        .map(|r| (r.reference[0] - r.pose[0]).hypot(r.reference[1] - r.pose[1]))
        .fold(0.0, f64::max);
    assert!(
        s.max_contour_error_m <= largest_time_indexed && s.max_contour_error_m > 1e-5,
        "{} {largest_time_indexed}",
        s.max_contour_error_m
    );
    assert!(s.rms_contour_error_m <= s.max_contour_error_m && s.rms_contour_error_m > 0.0);
    assert_eq!(s.added_delay_s, 0.0);
}

#[test]
fn noise_is_seeded_and_reproducible() {
    let mut scenario = short(nominal());
    scenario.sensors = SensorNoise::thesis(11);
    let a = run(scenario.clone());
    let b = run(scenario.clone());
    assert_eq!(a.records.len(), b.records.len());
    for (x, y) in a.records.iter().zip(&b.records) {
        assert_eq!(x.measured_lengths, y.measured_lengths);
        assert_eq!(x.flow_references, y.flow_references);
    }
    scenario.sensors.seed = 12;
    let c = run(scenario);
    assert_ne!(a.records[5].measured_lengths, c.records[5].measured_lengths);
}

#[test]
fn every_shipped_scenario_loads_with_its_files() {
    let mut names = Vec::new();
    for entry in std::fs::read_dir(scenarios()).expect("scenario folder") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "ron") {
            let setup = Setup::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert_eq!(
                path.file_stem().and_then(|s| s.to_str()),
                Some(setup.scenario.name.as_str()),
                "file name = case name"
            );
            names.push(setup.scenario.name);
        }
    }
    names.sort();
    for case in [
        "large_model_error",
        "no_null_space",
        "no_rate_penalty",
        "noise",
        "nominal",
        "open_loop_ik",
    ] {
        assert!(names.iter().any(|n| n == case), "missing scenario {case}");
    }
}

fn load_error(text: &str) -> String {
    match Scenario::from_ron_str(text, "test.ron") {
        Ok(s) => match Setup::from_scenario(s, &scenarios()) {
            Ok(_) => String::new(),
            Err(e) => e.to_string(),
        },
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_scenarios_are_rejected_with_the_field_named() {
    let good = std::fs::read_to_string(scenarios().join("nominal.ron")).expect("read");
    assert_eq!(load_error(&good), "");
    let typo = good.replacen("control_interval_s", "control_intervall_s", 1);
    let msg = load_error(&typo);
    assert!(
        msg.contains("test.ron") && msg.contains("control_intervall_s"),
        "{msg}"
    );
    let negative = good.replacen("control_interval_s: 0.02", "control_interval_s: -0.02", 1);
    assert!(
        load_error(&negative).contains("control_interval_s"),
        "{}",
        load_error(&negative)
    );
    let mismatch = good.replacen("        interval: 0.02,", "        interval: 0.01,", 1);
    assert!(
        load_error(&mismatch).contains("ik.interval"),
        "{}",
        load_error(&mismatch)
    );
    let unknown = good.replacen(
        "    control_interval_s: 0.02,",
        "    plant_changes: {\"tau_x\": 0.1},\n    control_interval_s: 0.02,",
        1,
    );
    assert!(
        load_error(&unknown).contains("plant_changes.tau_x"),
        "{}",
        load_error(&unknown)
    );
    let robot = good.replacen("../robot/dxr.ron", "../robot/missing.ron", 1);
    assert!(
        load_error(&robot).contains("missing.ron"),
        "{}",
        load_error(&robot)
    );
    let outside = good.replacen(
        "    control_interval_s: 0.02,",
        "    initial_lengths_m: Some((2.0, 1.5, 1.0, 0.7)),\n    control_interval_s: 0.02,",
        1,
    );
    assert!(
        load_error(&outside).contains("initial_lengths_m[0]"),
        "{}",
        load_error(&outside)
    );
}

#[test]
fn the_full_dynamics_plant_is_tracked_with_the_stronger_move_suppression() {
    let scenario = Scenario::load(&scenarios().join("full_dynamics.ron")).expect("loads");
    let result = run(short(scenario));
    let s = &result.summary;
    assert!(s.completed, "{:?}", s.stop_reason);
    assert!(
        s.max_abs_position_error_m.x < 0.02 && s.max_abs_position_error_m.z < 0.02,
        "{:?}",
        s.max_abs_position_error_m
    );
    // The reflected inertia makes the forces differ from gravity alone while the arm accelerates.
    let gravity = run(short(nominal()));
    let differs = result
        .records
        .iter()
        .zip(&gravity.records)
        .any(|(a, b)| (a.external_forces[0] - b.external_forces[0]).abs() > 1.0);
    assert!(differs);
}

#[test]
fn pressure_sensor_noise_reaches_the_valves_only_through_the_feed_forward() {
    let mut scenario = short(nominal());
    let quiet = run(scenario.clone());
    scenario.sensors = SensorNoise {
        length_std_m: 0.0,
        pressure_std_pa: 0.5e5,
        seed: 3,
        redundant_lengths: false,
        spool_positions: false,
    };
    let noisy = run(scenario);
    assert!(noisy.summary.completed);
    // Lengths are measured exactly in both runs, so the MPC's first inputs agree...
    assert_eq!(
        quiet.records[0].flow_references,
        noisy.records[0].flow_references
    );
    // ...but the valves meter with noisy pressure drops, so the plants part company, a little.
    let last = (
        quiet.records.last().expect("records"),
        noisy.records.last().expect("records"),
    );
    let drift = (0..4)
        .map(|i| (last.0.lengths[i] - last.1.lengths[i]).abs())
        .fold(0.0, f64::max);
    assert!(drift > 0.0 && drift < 1e-3, "drift {drift}");
}

/// Fast diagonal strokes that ask for more total flow than the pump gives (30 L/min).
fn fast(scenario: Scenario) -> Scenario {
    scripted(
        scenario,
        &[
            (0.2, [0.0; 3]),
            (0.6, [0.5, 0.5, 0.0]),
            (0.6, [-0.5, -0.5, 0.0]),
            (0.6, [0.0; 3]),
        ],
    )
}

#[test]
fn the_ik_keeps_its_flow_targets_within_the_pump_budget() {
    let limit = nominal().mpc.pump_flow_limit;
    let total = |flows: &[f64; 4]| flows.iter().map(|q| q.abs()).sum::<f64>();

    // By default the IK takes the MPC's pump limit as its flow budget.
    let budgeted = run(fast(nominal()));
    assert!(budgeted.summary.completed);
    for r in &budgeted.records {
        assert!(
            total(&r.flow_targets) <= limit * (1.0 + 1e-9),
            "{:?}",
            r.flow_targets
        );
    }
    // Without it the IK asks for more than the pump has, and only the MPC's limit cuts it.
    let mut unbudgeted = fast(nominal());
    unbudgeted.ik.limits.total_flow_max = Some(1.0);
    let unbudgeted = run(unbudgeted);
    let demand = unbudgeted
        .records
        .iter()
        .map(|r| total(&r.flow_targets))
        .fold(0.0, f64::max);
    assert!(
        demand > 1.05 * limit,
        "demand {demand} m^3/s, limit {limit}"
    );
    for result in [&budgeted, &unbudgeted] {
        assert!(result.summary.max_sum_abs_flow_m3_s <= limit * (1.0 + 1e-9));
    }
}
