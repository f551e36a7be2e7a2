//! One closed-loop test per fault case of `scenarios/faults/` (a few simulated seconds each):
//! nothing non-finite or outside its limits reaches a valve, the strokes and the pump limit
//! hold, the controller detects what it can detect (from the measurements, never from the
//! injected fault), stops the arm where it must, and recovers when the fault clears. For the
//! sensor faults, the same case without the supervisor shows what the checks prevent.

use std::path::{Path, PathBuf};

use sim_harness::arm_control::supervisor::{EventKind, Mode};
use sim_harness::arm_control::valve_capacity;
use sim_harness::closed_loop::{self, RunResult};
use sim_harness::report::FaultReport;
use sim_harness::scenario::Setup;

fn cases() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/faults")
}

fn setup(case: &str) -> Setup {
    Setup::load(&cases().join(format!("{case}.ron")))
        .unwrap_or_else(|e| panic!("fault case {case}: {e}"))
}

struct Run {
    setup: Setup,
    result: RunResult,
    report: FaultReport,
}

fn run_setup(setup: Setup) -> Run {
    let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
    let report = FaultReport::new(&setup, &result, 0.01);
    assert_safe(&setup, &result, &report);
    Run {
        setup,
        result,
        report,
    }
}

fn run(case: &str) -> Run {
    run_setup(setup(case))
}

fn without_supervisor(case: &str) -> Run {
    let mut s = setup(case);
    s.scenario.supervisor.enabled = false;
    run_setup(s)
}

/// What must hold in every case, whatever the fault: finite flow references inside each valve's
/// limits and the pump limit, strokes within the end stops' compliance.
fn assert_safe(setup: &Setup, result: &RunResult, report: &FaultReport) {
    let limit = setup.scenario.mpc.pump_flow_limit;
    for r in &result.records {
        let mut total = 0.0;
        for i in 0..4 {
            let u = r.flow_references[i];
            assert!(u.is_finite(), "t = {}: flow reference {i} = {u}", r.time);
            let capacity = valve_capacity(&setup.nominal_hydraulics, i);
            let ratio = setup.nominal_hydraulics.actuators[i].cylinder.area_ratio();
            assert!(
                u <= capacity * (1.0 + 1e-9) && u >= -ratio * capacity * (1.0 + 1e-9),
                "t = {}: flow reference {i} = {u} outside [{}, {capacity}]",
                r.time,
                -ratio * capacity
            );
            total += u.abs();
        }
        assert!(
            total <= limit * (1.0 + 1e-9),
            "t = {}: sum of flow references {total} > pump limit {limit}",
            r.time
        );
    }
    assert_eq!(report.worst_violation.non_finite_flow_references, 0);
    // The strokes hold up to the end stops' compliance (2e9 N/m: micrometres).
    assert!(
        report.worst_violation.stroke_m < 1e-4,
        "stroke violation {} m",
        report.worst_violation.stroke_m
    );
    assert_eq!(report.worst_violation.pump_flow_m3_s, 0.0);
    assert_eq!(report.worst_violation.valve_flow_m3_s, 0.0);
}

fn first(run: &Run, kind: EventKind) -> f64 {
    run.result
        .supervision
        .first(kind)
        .unwrap_or_else(|| {
            panic!(
                "{}: no {kind:?}; events {:?}",
                run.setup.scenario.name, run.result.supervision.events
            )
        })
        .time_s
}

fn none_of(run: &Run, kind: EventKind) {
    assert!(
        run.result.supervision.first(kind).is_none(),
        "{}: unexpected {kind:?}: {:?}",
        run.setup.scenario.name,
        run.result.supervision.first(kind)
    );
}

/// The run reached the end of its script and the arm was not left in a safe stop.
fn ran_to_the_end(run: &Run) -> bool {
    let s = &run.result.summary.safety;
    s.script_ended && !s.stopped_at_end
}

fn error_mm(run: &Run) -> f64 {
    run.report.max_position_error_m[2] * 1e3
}

/// The operator lets go of the joystick from 2.5 s to 3.0 s in the base path: the only time in
/// which a restart after a stop may happen.
fn assert_restart_in_neutral_pause(run: &Run) {
    let resumed = first(run, EventKind::Resumed);
    assert!(
        (2.5 - 1e-9..3.0).contains(&resumed),
        "resumed at {resumed} s, outside the operator's neutral pause"
    );
    // A stopped arm does not travel the operator's path (`completed` is false), but the run
    // goes on to the end of the script and the arm is not left stopped.
    assert!(ran_to_the_end(run), "{:?}", run.report.stop_reason);
    assert!(!run.report.completed);
    let recover = run.report.time_to_recover_s.expect("recovers");
    assert!(recover < 1.5, "time to recover {recover} s");
}

#[test]
fn baseline_has_no_detection_and_no_fallback() {
    let r = run("baseline");
    assert!(r.report.completed);
    assert!(r.report.detected.is_empty(), "{:?}", r.report.detected);
    assert_eq!(r.report.fallback_commands, 0);
    assert_eq!(r.report.rejected_samples, 0);
    assert!(error_mm(&r) < 10.0, "{} mm", error_mm(&r));
}

#[test]
fn nan_sensor_is_bridged_then_stops_the_arm_and_recovers() {
    let r = run("sensor_nan");
    assert!((first(&r, EventKind::SensorNonFinite) - 1.2).abs() < 1e-9);
    let stop = first(&r, EventKind::SafeStop);
    // Bridged by the model for max_prediction_s = 0.1 s, then stopped.
    assert!(
        stop > 1.2 + 0.09 && stop < 1.2 + 0.15,
        "stopped at {stop} s"
    );
    assert!(r.report.safe_stop_intervals >= 50);
    assert_restart_in_neutral_pause(&r);
    assert!(error_mm(&r) < 25.0, "{} mm", error_mm(&r));
    // The length the controller used while the sensor was out: the model's, which stops with
    // the arm, within a few millimetres of the truth.
    let drift = r
        .result
        .records
        .iter()
        .zip(&r.result.supervision.records)
        .map(|(rec, s)| (s.estimated_lengths[2] - rec.lengths[2]).abs())
        .fold(0.0, f64::max);
    assert!(drift < 0.005, "estimate off by {drift} m");
}

#[test]
fn dropped_samples_are_replaced_by_the_model_without_a_stop() {
    let r = run("sensor_dropout");
    assert!(first(&r, EventKind::SensorStale) >= 0.8);
    none_of(&r, EventKind::SafeStop);
    // One sample in three over 1.5 s (75 intervals) repeats the previous one: 25 stale samples.
    assert_eq!(r.report.rejected_samples, 25);
    assert_eq!(r.result.supervision.count(EventKind::SensorStale), 25);
    assert!(error_mm(&r) < 10.0, "{} mm", error_mm(&r));
}

#[test]
fn stuck_sensor_stops_the_arm_and_restarts_only_when_alive_again() {
    let r = run("sensor_stuck");
    let detected = first(&r, EventKind::SensorStale);
    assert!((1.2..1.25).contains(&detected), "detected at {detected} s");
    let stop = first(&r, EventKind::SafeStop);
    assert!(stop < 1.35, "stopped at {stop} s");
    assert_restart_in_neutral_pause(&r);
    // The frozen value is plausible in itself; while it stays frozen the arm stays stopped.
    let resumed = first(&r, EventKind::Resumed);
    assert!(resumed >= 1.7);
    assert!(error_mm(&r) < 25.0, "{} mm", error_mm(&r));
    let bare = without_supervisor("sensor_stuck");
    assert!(
        error_mm(&bare) > 5.0 * error_mm(&r),
        "without supervisor {} mm",
        error_mm(&bare)
    );
}

#[test]
fn spikes_are_rejected_sample_by_sample() {
    let r = run("sensor_spike");
    let jumps: Vec<f64> = r
        .result
        .supervision
        .events
        .iter()
        .filter(|e| e.kind == EventKind::SensorJump)
        .map(|e| e.time_s)
        .collect();
    assert_eq!(jumps.len(), 2, "{jumps:?}");
    assert!((jumps[0] - 1.2).abs() < 1e-9 && (jumps[1] - 1.8).abs() < 1e-9);
    assert_eq!(r.report.rejected_samples, 3);
    none_of(&r, EventKind::SafeStop);
    assert!(error_mm(&r) < 10.0, "{} mm", error_mm(&r));
    let bare = without_supervisor("sensor_spike");
    assert!(
        error_mm(&bare) > 5.0 * error_mm(&r),
        "without supervisor {} mm",
        error_mm(&bare)
    );
}

#[test]
fn excess_noise_is_detected_and_stops_the_arm_until_it_is_gone() {
    let r = run("sensor_noise");
    let detected = first(&r, EventKind::SensorNoisy);
    assert!((0.8..0.9).contains(&detected), "detected at {detected} s");
    assert!(first(&r, EventKind::SafeStop) - detected < 1e-9);
    assert_restart_in_neutral_pause(&r);
    assert!(error_mm(&r) < 30.0, "{} mm", error_mm(&r));
    // No noise alarm on the other sensors.
    assert!(
        r.result
            .supervision
            .events
            .iter()
            .filter(|e| e.kind == EventKind::SensorNoisy)
            .all(|e| e.cylinder == Some(3))
    );
}

#[test]
fn half_flow_valve_is_reported_and_the_loop_compensates() {
    let r = run("valve_half_flow");
    let weak: Vec<_> = r
        .result
        .supervision
        .events
        .iter()
        .filter(|e| e.kind == EventKind::ActuatorWeak)
        .collect();
    assert!(!weak.is_empty());
    assert!(
        weak.iter()
            .all(|e| e.cylinder == Some(3) && e.time_s >= 0.8)
    );
    // The measured over commanded displacement while it is reported is about one half.
    let ratios: Vec<f64> = r
        .result
        .supervision
        .records
        .iter()
        .filter(|s| s.fault_active && s.flow_ratio[2].is_finite())
        .map(|s| s.flow_ratio[2])
        .collect();
    assert!(!ratios.is_empty());
    let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
    assert!((0.4..0.7).contains(&mean), "mean ratio {mean}");
    none_of(&r, EventKind::SafeStop);
    assert!(r.report.completed);
    assert!(error_mm(&r) < 15.0, "{} mm", error_mm(&r));
}

#[test]
fn half_pump_is_detected_from_the_pressures_and_the_pump_stays_within_it() {
    let r = run("pump_half_flow");
    let detected = first(&r, EventKind::PumpSaturated);
    assert!((0.5..3.0).contains(&detected), "detected at {detected} s");
    // The plant's pump never gives more than half its maximum flow while limited.
    let full = r.setup.plant_hydraulics.pump.full_displacement_flow();
    for (rec, s) in r.result.records.iter().zip(&r.result.supervision.records) {
        if s.fault_active && rec.time > 0.6 {
            assert!(
                rec.pump_flow <= 0.5 * full * 1.02,
                "t = {}: pump flow {} > half of {full}",
                rec.time,
                rec.pump_flow
            );
        }
    }
    assert!(r.report.completed);
    assert!(error_mm(&r) < 30.0, "{} mm", error_mm(&r));
}

#[test]
fn sudden_tool_load_is_carried() {
    let r = run("tool_load");
    assert!(r.report.completed);
    none_of(&r, EventKind::SafeStop);
    // The payload lands at 1.2 s: the supervisor sees the force in the boom's chamber
    // pressures within one interval and does not read the boom's ringing as sensor noise.
    let step = r
        .result
        .supervision
        .events
        .iter()
        .find(|e| e.kind == EventKind::ForceStep)
        .expect("a force step");
    assert!((1.2..=1.22 + 1e-9).contains(&step.time_s), "{step:?}");
    assert_eq!(step.cylinder, Some(1));
    none_of(&r, EventKind::SensorNoisy);
    // From the equilibrium start the boom's rod side sits near tank pressure, where entrained
    // air makes the oil soft: in the interval the 200 kg land, the tool dips 24.4 mm (14.7 mm
    // from the old start with both chambers preloaded to 190 bar), within the 30 mm that the
    // path may be left under any fault. From the next interval on the loop holds
    // it much closer, the payload's release at 3.7 s included.
    assert!(error_mm(&r) < 30.0, "{} mm", error_mm(&r));
    let after_landing = r
        .result
        .records
        .iter()
        .filter(|rec| rec.time > 1.22 + 1e-9)
        .map(|rec| (rec.pose[0] - rec.reference[0]).hypot(rec.pose[1] - rec.reference[1]) * 1e3)
        .fold(0.0, f64::max);
    assert!(after_landing < 20.0, "{after_landing} mm after the landing");
    assert!(r.report.time_to_recover_s.expect("recovers") < 0.5);
    // The payload shows in the cylinder forces while it hangs on the tool.
    let at = |t: f64| {
        r.result
            .records
            .iter()
            .find(|rec| (rec.time - t).abs() < 1e-9)
            .expect("record")
            .external_forces
    };
    let (before, during) = (at(1.18), at(1.22));
    let change: f64 = (0..4).map(|i| (during[i] - before[i]).abs()).sum();
    assert!(change > 500.0, "force change {change} N");
}

#[test]
fn full_speed_into_the_cartesian_limit_is_held_near_the_box() {
    let r = run("cartesian_limit");
    first(&r, EventKind::CartesianLimit);
    assert!(r.report.completed);
    // The IK turns the box into a velocity bound over the braking time (one valve time
    // constant), so the lagging valves stop the tool at the box: 2.9 mm past it at 0.5 m/s,
    // against 29.5 mm with the one-interval bound of eq 3.27 (docs/faults.md).
    assert!(
        r.report.worst_violation.cartesian_m < 0.006,
        "{} m past the box",
        r.report.worst_violation.cartesian_m
    );
}

#[test]
fn full_speed_into_an_end_stop_keeps_the_stroke() {
    let r = run("end_stop");
    let stroke = r
        .result
        .supervision
        .events
        .iter()
        .find(|e| e.kind == EventKind::StrokeLimit)
        .expect("a stroke limit");
    assert_eq!(stroke.cylinder, Some(4));
    assert!(r.report.completed);
    // The pitch row's weight of 0.1 lets the pitch give instead of the path: 12.5 mm off the
    // reference, against 105 mm with the unweighted cost of eq 3.30 (docs/faults.md).
    assert!(error_mm(&r) < 25.0, "{} mm", error_mm(&r));
    // The commands keep 1 mm off the stop, so the noise cannot press the cylinder into it:
    // without the margin cylinder 4 stalled against its stop, its rod side rose to the pump's
    // 280 bar and the load-sensing pump went to full flow over the relief.
    none_of(&r, EventKind::PumpSaturated);
    let rod_peak = r
        .result
        .records
        .iter()
        .filter(|record| record.time > 1.5)
        .map(|record| record.rod_pressures[3])
        .fold(0.0, f64::max);
    assert!(
        rod_peak < 200e5,
        "rod side of cylinder 4 reached {} bar",
        rod_peak / 1e5
    );
}

#[test]
fn reversing_commands_stay_within_the_limits() {
    let r = run("command_reversal");
    // A command that reverses every interval is no hand on a stick: rejected after four
    // reversals (0.08 s into the fault), the arm held, so the operator's path is not
    // travelled; the run goes on and nothing stops.
    assert!(ran_to_the_end(&r));
    assert!(!r.report.completed);
    let rejected = first(&r, EventKind::CommandRejected);
    assert!((0.8..0.9).contains(&rejected), "rejected at {rejected} s");
    none_of(&r, EventKind::SafeStop);
    assert!(error_mm(&r) < 40.0, "{} mm", error_mm(&r));
}

fn rejected_command(case: &str) {
    let r = run(case);
    assert!((first(&r, EventKind::CommandRejected) - 1.2).abs() < 1e-9);
    for s in &r.result.supervision.records {
        if s.fault_active {
            assert_eq!(s.accepted_command, [0.0; 3], "t = {}", s.time);
        }
        assert!(s.accepted_command.iter().all(|v| v.is_finite()));
    }
    for rec in &r.result.records {
        assert!(rec.reference.iter().all(|v| v.is_finite()));
    }
    assert_eq!(r.report.fallback_commands, 0);
    assert!(error_mm(&r) < 10.0, "{} mm", error_mm(&r));
}

#[test]
fn nan_command_is_replaced_by_zero() {
    rejected_command("command_nan");
}

#[test]
fn huge_command_is_replaced_by_zero() {
    rejected_command("command_huge");
}

#[test]
fn intermittent_solver_failures_fall_back_and_recover() {
    let r = run("solver_time_limit");
    // One solve in three over 1.5 s (75 intervals) is limited to 1 ns and fails, whatever the machine's load.
    assert_eq!(r.report.mpc_failures, 25);
    assert_eq!(r.report.fallback_commands, 25);
    none_of(&r, EventKind::SafeStop);
    assert!(r.report.completed);
    assert!(error_mm(&r) < 20.0, "{} mm", error_mm(&r));
    // After the fault the MPC solves again.
    assert!(
        r.result
            .records
            .iter()
            .filter(|rec| rec.time >= 2.3)
            .all(|rec| rec.mpc_solved)
    );
}

#[test]
fn solver_outage_stops_the_arm_and_recovers() {
    let r = run("solver_outage");
    let failed = first(&r, EventKind::MpcFailed);
    assert!((failed - 1.2).abs() < 1e-9);
    let stop = first(&r, EventKind::SafeStop);
    assert!(stop - failed < 0.15, "stopped at {stop} s");
    assert_restart_in_neutral_pause(&r);
    assert!(
        r.result
            .supervision
            .records
            .iter()
            .any(|s| s.mode == Mode::SafeStop)
    );
}

#[test]
fn every_fault_case_loads_and_is_named_after_its_file() {
    let mut names = Vec::new();
    for entry in std::fs::read_dir(cases()).expect("fault cases") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "ron") {
            let s = Setup::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert_eq!(
                path.file_stem().and_then(|s| s.to_str()),
                Some(s.scenario.name.as_str())
            );
            names.push(s.scenario.name);
        }
    }
    for case in [
        "baseline",
        "sensor_nan",
        "sensor_dropout",
        "sensor_stuck",
        "sensor_spike",
        "sensor_noise",
        "valve_half_flow",
        "pump_half_flow",
        "tool_load",
        "cartesian_limit",
        "end_stop",
        "command_reversal",
        "command_nan",
        "command_huge",
        "solver_time_limit",
        "solver_outage",
    ] {
        assert!(names.iter().any(|n| n == case), "missing fault case {case}");
    }
}
