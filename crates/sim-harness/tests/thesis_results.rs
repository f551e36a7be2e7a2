//! The thesis's closed-loop results (section 4.2) guarded on a shortened path, each case against
//! its own comparison run on the same script: CLIK beats the open-loop IK; the null-space
//! objective keeps its heavily weighted cylinders (1 and 2, W = 100) nearer their desired
//! lengths; the input-rate penalty cuts the flow-reference variation under sensor noise; the
//! large-model-error plant completes with CLIK.

use std::path::{Path, PathBuf};

use sim_harness::closed_loop::{self, RunResult};
use sim_harness::operator::OperatorScript;
use sim_harness::scenario::{Scenario, Setup};

fn scenarios() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/square")
}

/// The shipped square case `name` on a 4 s path: rest, 1.5 s forward and up, 1.5 s down,
/// 0.7 s at rest (two corners, at the square's speed).
fn case(name: &str) -> Scenario {
    let mut scenario =
        Scenario::load(&scenarios().join(format!("{name}.ron"))).expect("scenario loads");
    scenario.operator = OperatorScript::from_segments(&[
        (0.3, [0.0; 3]),
        (1.5, [0.1, 0.05, 0.0]),
        (1.5, [0.0, -0.1, 0.0]),
        (0.7, [0.0; 3]),
    ]);
    scenario
}

fn run(scenario: Scenario) -> RunResult {
    let setup = Setup::from_scenario(scenario, &scenarios()).expect("setup");
    closed_loop::run(&setup, &mut |_| {}).expect("run")
}

/// Largest |reference - tool| in x and z \[m\].
fn max_error(r: &RunResult) -> f64 {
    let e = r.summary.max_abs_position_error_m;
    e.x.max(e.z)
}

/// |reference - tool| in XZ at the end of the run, after the closing rest \[m\].
fn final_error(r: &RunResult) -> f64 {
    let last = r.records.last().expect("records");
    (last.reference[0] - last.pose[0]).hypot(last.reference[1] - last.pose[1])
}

#[test]
fn clik_tracks_better_than_the_open_loop_ik() {
    // On a short path the largest error of both is the corner transient (the valve lag, which
    // CLIK does not remove); what CLIK removes is the drift that the open-loop IK accumulates
    // and keeps: the error left at rest after the path, and the RMS over it.
    let clik = run(case("nominal"));
    let open = run(case("open_loop_ik"));
    assert!(clik.summary.completed && open.summary.completed);
    let (with, without) = (final_error(&clik), final_error(&open));
    assert!(
        with < 0.5 * without,
        "error left at rest: CLIK {:.2} mm, open loop {:.2} mm",
        with * 1e3,
        without * 1e3
    );
    let rms = |r: &RunResult| {
        let e = r.summary.rms_position_error_m;
        e.x.hypot(e.z)
    };
    assert!(
        rms(&clik) < rms(&open),
        "RMS: CLIK {:.2} mm, open loop {:.2} mm",
        rms(&clik) * 1e3,
        rms(&open) * 1e3
    );
}

#[test]
fn the_null_space_objective_keeps_its_weighted_cylinders_nearer_their_desired_lengths() {
    let with = run(case("nominal"));
    let without = run(case("no_null_space"));
    assert!(with.summary.completed && without.summary.completed);
    // W = diag(100, 100, 1, 1): cylinders 1 and 2 are the ones it holds.
    for i in [0, 1] {
        let (a, b) = (
            with.summary.max_length_deviation_m[i],
            without.summary.max_length_deviation_m[i],
        );
        assert!(
            a < 0.8 * b,
            "cylinder {}: {:.2} mm with the objective, {:.2} mm without",
            i + 1,
            a * 1e3,
            b * 1e3
        );
    }
    // The same desired lengths (the start) in both runs.
    assert_eq!(with.desired_lengths, without.desired_lengths);
}

#[test]
fn the_rate_penalty_cuts_the_flow_reference_variation() {
    // no_rate_penalty is the noisy case with S = 0; the same case with the nominal S.
    let free = run(case("no_rate_penalty"));
    let mut penalised = case("no_rate_penalty");
    penalised.mpc.rate_weight = case("nominal").mpc.rate_weight;
    assert!(penalised.mpc.rate_weight > 0.0);
    let penalised = run(penalised);
    assert!(free.summary.completed && penalised.summary.completed);
    let (a, b) = (
        penalised.summary.flow_reference_total_variation_m3_s,
        free.summary.flow_reference_total_variation_m3_s,
    );
    assert!(
        a < 0.5 * b,
        "total variation {:.3} L/min with S, {:.3} L/min without",
        a * 6e4,
        b * 6e4
    );
}

#[test]
fn the_large_model_error_plant_completes_with_clik() {
    let r = run(case("large_model_error"));
    assert!(r.summary.completed, "{:?}", r.summary.stop_reason);
    assert_eq!(r.summary.solver_failures, 0);
    let e = max_error(&r);
    assert!(e < 0.03, "max error {:.2} mm", e * 1e3);
}
