//! The look-ahead, tipping, estimator and end-stop studies end to end at a small size, each
//! checked against what can be known without it: the shaping families' group delays in closed
//! form, the loop's own summary of the same run, the thesis's W as `NullSpaceConfig`'s default.

use std::path::{Path, PathBuf};

use arm_control::estimator::EstimatorKind;
use ik_qp::{NullSpaceConfig, NullSpaceObjective};
use sim_harness::closed_loop;
use sim_harness::scenario::Setup;
use studies::{end_stop, estimators, lookahead, tipping};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The fault cases' base: 6 s of joystick script at 20 ms, noisy sensors.
fn short() -> Setup {
    Setup::load(&root().join("scenarios/faults/baseline.ron")).expect("the base scenario")
}

#[test]
fn lookahead_delays_are_the_families_group_delays_and_the_unshaped_run_is_the_loops() {
    let setup = short();
    let h = setup.scenario.control_interval_s;
    let settings = lookahead::Settings {
        delays_s: vec![0.0, 0.04],
    };
    let mut calls = Vec::new();
    let rows = lookahead::run(
        std::slice::from_ref(&setup),
        &settings,
        &mut |done, total, _| calls.push((done, total)),
    )
    .expect("the sweep");
    // The zero delay once, then each family at 40 ms.
    assert_eq!(rows.len(), 4);
    assert_eq!(calls.last(), Some(&(4, 4)));
    assert_eq!(
        rows.iter().map(|r| r.shaping).collect::<Vec<_>>(),
        [
            lookahead::Family::Delay,
            lookahead::Family::Delay,
            lookahead::Family::MovingAverage,
            lookahead::Family::Both
        ]
    );
    for r in &rows {
        // A delay d; a moving average over 2 d + h (group delay (2 d + h - h) / 2 = d); a delay
        // of d / 2 and a window of d + h (d / 2 + d / 2).
        assert!(
            (r.added_delay_s - r.requested_delay_s).abs() < 1e-12,
            "{r:?} at h = {h}"
        );
        assert!(r.completed, "{r:?}");
        assert!(r.rms_contour_error_m <= r.max_contour_error_m, "{r:?}");
    }
    let unshaped = closed_loop::run(&setup, &mut |_| {})
        .expect("the loop")
        .summary;
    assert_eq!(rows[0].max_contour_error_m, unshaped.max_contour_error_m);
    assert_eq!(rows[0].rms_contour_error_m, unshaped.rms_contour_error_m);
    // A predefined path is refused, naming the scenario.
    let mut path = Setup::load(&root().join("scenarios/square/predefined_square.ron"))
        .expect("the predefined square");
    path.scenario.name = "a_path".into();
    let error = lookahead::run(&[path], &settings, &mut |_, _, _| {}).expect_err("a path");
    assert!(error.to_string().contains("a_path"), "{error}");
    // A delay outside 0..2 s is refused, naming it.
    let bad = lookahead::Settings {
        delays_s: vec![0.0, 3.0],
    };
    let error = lookahead::run(&[setup], &bad, &mut |_, _, _| {}).expect_err("3 s");
    assert!(error.to_string().contains("delays_s[1]"), "{error}");
}

#[test]
fn tipping_margins_match_the_loops_summary_and_the_thesis_w_is_the_default() {
    let mut setup = short();
    setup.scenario.ik.null_space.objective = NullSpaceObjective::CentreOfMass { payload_kg: 0.0 };
    let runs = tipping::run(std::slice::from_ref(&setup), &mut |_, _, _| {}).expect("the runs");
    assert_eq!(
        runs.iter().map(|r| r.objective).collect::<Vec<_>>(),
        tipping::Objective::ALL
    );
    for (run, objective) in runs.iter().zip(tipping::Objective::ALL) {
        // The same run as the loop's, whose summary computes the margin on its own.
        let variant = objective.apply(&setup);
        let summary = closed_loop::run(&variant, &mut |_| {})
            .expect("the loop")
            .summary;
        assert_eq!(Some(run.min_margin_m()), summary.tipping.min_margin_m);
        let mean = summary.tipping.mean_margin_m.expect("a mean");
        assert!(
            (run.mean_margin_m() - mean).abs() <= 1e-12 * mean.abs(),
            "{mean}"
        );
        assert_eq!(run.max_error_m, summary.max_position_error_xz_m);
        assert_eq!(run.margins.len(), summary.steps);
        assert!(run.min_margin_m() <= run.final_margin_m());
    }
    let w = tipping::Objective::ThesisW
        .apply(&setup)
        .scenario
        .ik
        .null_space;
    assert_eq!(
        (w.enabled, w.weights, w.gain, w.objective),
        (
            true,
            [100.0, 100.0, 1.0, 1.0],
            1.0,
            NullSpaceObjective::DesiredLengths
        )
    );
    assert_eq!(w.weights, NullSpaceConfig::default().weights);
    assert!(
        !tipping::Objective::None
            .apply(&setup)
            .scenario
            .ik
            .null_space
            .enabled
    );
    // A scenario without the centre-of-mass objective is refused, naming it.
    let error = tipping::run(&[short()], &mut |_, _, _| {}).expect_err("W");
    assert!(error.to_string().contains("baseline"), "{error}");
}

#[test]
fn estimator_errors_are_the_loops_and_the_same_estimator_twice_is_refused() {
    let fd = short();
    let mut kalman = short();
    kalman.scenario.name = "baseline_kalman".into();
    kalman.scenario.estimator = EstimatorKind::Kalman {
        measurement_std_m: 2e-4,
        acceleration_psd: 0.01,
    };
    let rows = estimators::run(&fd, &kalman, &[1e6, 1e4], &mut |_, _, _| {}).expect("the sweep");
    assert_eq!(rows.len(), 4);
    assert_eq!(
        rows.iter()
            .map(|r| (r.estimator, r.rate_weight))
            .collect::<Vec<_>>(),
        [
            ("finite differences", 1e6),
            ("finite differences", 1e4),
            ("Kalman", 1e6),
            ("Kalman", 1e4)
        ]
    );
    // The scenario's S completes; at S = 1e4 the noise's jitter may leave the path's tolerance.
    assert!(rows[0].completed && rows[2].completed, "{rows:?}");
    for r in &rows {
        assert!(
            0.0 < r.rms_error_m && r.rms_error_m <= r.max_error_m,
            "{r:?}"
        );
        assert!(r.flow_estimate_rms_m3_s > 0.0, "{r:?}");
    }
    // The RMS of the error's length is the root of the summed squares of its components'
    // RMS (base frame): the loop's figures, computed apart.
    let s = closed_loop::run(&fd, &mut |_| {})
        .expect("the loop")
        .summary;
    let from_axes = s.rms_position_error_m.x.hypot(s.rms_position_error_m.z);
    assert!(
        (rows[0].rms_error_m - from_axes).abs() < 1e-12,
        "{from_axes}"
    );
    assert!(
        rows[0].max_error_m
            >= s.max_abs_position_error_m
                .x
                .max(s.max_abs_position_error_m.z)
    );
    let error = estimators::run(&fd, &fd, &[1e6], &mut |_, _, _| {}).expect_err("twice");
    assert!(error.to_string().contains("same estimator"), "{error}");
    let error = estimators::run(&fd, &kalman, &[1.0; 21], &mut |_, _, _| {}).expect_err("42 runs");
    assert!(error.to_string().contains("rate_weights"), "{error}");
}

#[test]
fn the_meter_out_gain_keeps_cylinder_3_out_of_its_lower_end() {
    let setup =
        Setup::load(&root().join(end_stop::DEFAULT_SCENARIO)).expect("the end-stop scenario");
    let steps = setup.scenario.steps().expect("steps");
    let runs = end_stop::run(&setup).expect("both guards");
    assert_eq!(
        runs.iter().map(|r| r.guard).collect::<Vec<_>>(),
        ["model only", "meter-out gain"]
    );
    for run in &runs {
        assert_eq!(run.samples.len(), steps);
        let deepest = run
            .samples
            .iter()
            .map(|s| -s.distance_to_lower_end_m)
            .fold(0.0, f64::max);
        assert_eq!(run.depth_m, deepest);
    }
    assert_eq!(runs[1].depth_m, 0.0, "the meter-out gain keeps it out");
    // The drive reaches cylinder 3's end: within 5 mm of it.
    let closest = runs[1]
        .samples
        .iter()
        .map(|s| s.distance_to_lower_end_m)
        .fold(f64::INFINITY, f64::min);
    assert!(closest < 5e-3, "{closest}");
}

/// A NaN on one length sensor from 1.2 s: with the supervisor the NaN is caught at once and the
/// arm held in a safe stop; the unsupervised run is the same scenario with the supervisor off (its figures those of a
/// plain closed-loop run of it), and the progress reports cover both runs in order.
#[test]
fn a_fault_case_runs_with_and_without_the_supervisor() {
    use arm_control::supervisor::EventKind;
    use studies::faults::{self, Supervision};
    let setup = Setup::load(&root().join("scenarios/faults/sensor_nan.ron")).expect("the case");
    let settings = faults::Settings {
        recovered_error_m: 0.01,
        comparison: true,
    };
    let mut seen = Vec::new();
    let case = faults::run(&setup, &settings, &mut |which, _| {
        if seen.last() != Some(&which) {
            seen.push(which);
        }
    })
    .expect("the case");
    assert_eq!(seen, [Supervision::On, Supervision::Off]);
    let report = &case.report;
    let start = setup.scenario.faults[0].start_s;
    let first = report.supervised.first_detection_s.expect("a detection");
    assert!((first - start).abs() < 1e-9, "{first} {start}");
    assert!(report.supervised.safe_stop_intervals > 0);
    assert!(
        report
            .supervised
            .detected
            .contains(&EventKind::SensorNonFinite),
        "{:?}",
        report.supervised.detected
    );
    let mut bare = setup.clone();
    bare.scenario.supervisor.enabled = false;
    let plain = closed_loop::run(&bare, &mut |_| {}).expect("the bare run");
    let without = report.without_supervisor.as_ref().expect("the comparison");
    assert_eq!(without.completed, plain.summary.completed);
    let unsupervised = case.unsupervised.as_ref().expect("its run");
    assert_eq!(unsupervised.records.len(), plain.records.len());
    let bad = faults::Settings {
        recovered_error_m: -1.0,
        comparison: false,
    };
    let e = faults::run(&setup, &bad, &mut |_, _| {})
        .expect_err("a negative bound")
        .to_string();
    assert!(e.contains("recovered_error_m") && e.contains("-1"), "{e}");
}
