//! The supervisor's safety classes of issue 14, each over a sweep, on short closed-loop runs of
//! the fault cases' base path (`scenarios/faults/baseline.ron`): large intermittent noise on
//! one length sensor stops the arm within 0.2 s and keeps the tool within 30 mm of its path;
//! perfect or nominally noisy sensors give no false stop at any speed the machine can follow; a
//! run that stopped says so in its summary; an operator driving out of reach puts no cylinder
//! into its end stop.

use std::path::{Path, PathBuf};

use sim_harness::arm_control::supervisor::{EventKind, Mode};
use sim_harness::closed_loop::{self, RunResult};
use sim_harness::fault::{Fault, FaultKind};
use sim_harness::operator::OperatorScript;
use sim_harness::scenario::Setup;

fn base() -> Setup {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/faults/baseline.ron");
    Setup::load(&path).expect("baseline")
}

fn scenarios() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios")
}

/// Largest distance of the tool from the operator's scripted path in the XZ plane over the
/// run \[m\], and when \[s\]: the script integrated from the start pose (whatever the
/// supervisor accepted), as a polyline, and the distance of each pose to its nearest segment.
fn path_error(setup: &Setup, result: &RunResult) -> (f64, f64) {
    let h = setup.scenario.control_interval_s;
    let operator = sim_harness::operator::Operator::new(&setup.scenario.operator).expect("script");
    let start = result.records[0].reference;
    let mut path = vec![[start[0], start[1]]];
    let end = result.records.len() as f64 * h + 1.0;
    let mut t = 0.0;
    while t < end {
        let v = operator.command(t, h);
        let last = path[path.len() - 1];
        path.push([last[0] + v[0] * h, last[1] + v[1] * h]);
        t += h;
    }
    let distance = |p: [f64; 2]| {
        path.windows(2)
            .map(|w| {
                let (a, b) = (w[0], w[1]);
                let d = [b[0] - a[0], b[1] - a[1]];
                let len2 = d[0] * d[0] + d[1] * d[1];
                let s = if len2 > 0.0 {
                    (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (p[0] - a[0] - s * d[0]).hypot(p[1] - a[1] - s * d[1])
            })
            .fold(f64::INFINITY, f64::min)
    };
    result
        .records
        .iter()
        .map(|r| (distance([r.pose[0], r.pose[1]]), r.time))
        .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a })
}

fn segments(speed: f64, side_s: f64) -> OperatorScript {
    OperatorScript::from_segments(&[
        (0.3, [0.0; 3]),
        (side_s, [speed, 0.0, 0.0]),
        (0.3, [0.0; 3]),
        (side_s, [0.0, speed, 0.0]),
        (0.3, [0.0; 3]),
    ])
}

/// Class 1: for any noise level on one length sensor, from the nominal to decimetres, the arm
/// stops within 0.2 s of the onset (or the noise is too small to matter) and the tool stays
/// within 30 mm of its path.
#[test]
fn large_intermittent_noise_stops_within_0_2_s_at_every_level() {
    let onset = 0.8;
    let mut failures = Vec::new();
    for std_mm in [1.0, 3.0, 10.0, 30.0, 100.0, 300.0] {
        let mut setup = base();
        setup.scenario.operator = segments(0.1, 1.5);
        setup.scenario.faults = vec![Fault {
            start_s: onset,
            duration_s: None,
            kind: FaultKind::SensorNoise {
                cylinder: 3,
                std_m: std_mm * 1e-3,
            },
        }];
        let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
        let stop = result
            .supervision
            .first(EventKind::SafeStop)
            .unwrap_or_else(|| panic!("{std_mm} mm: no stop; {:?}", result.supervision.events));
        let (error, when) = path_error(&setup, &result);
        eprintln!(
            "noise {std_mm} mm: stop {:.2} s after onset ({}), path error {:.1} mm at {when:.2} s",
            stop.time_s - onset,
            stop,
            error * 1e3
        );
        if stop.time_s - onset > 0.2 + 1e-9 {
            failures.push(format!(
                "{std_mm} mm: stopped {:.2} s after the onset",
                stop.time_s - onset
            ));
        }
        if error >= 0.03 {
            failures.push(format!(
                "{std_mm} mm: tool {:.1} mm off its path",
                error * 1e3
            ));
        }
        // The noise lasts to the end: the arm stands, and the summary says so.
        assert!(
            !result.summary.completed,
            "{std_mm} mm: a stopped run is not completed"
        );
        assert!(result.summary.safety.stopped_at_end);
        assert!(result.summary.safety.script_ended);
        assert!(result.summary.safety.safe_stops >= 1);
        let first = &result.summary.safety.safe_stop_events[0];
        assert_eq!(first.time_s, stop.time_s);
        assert!(first.reason.contains("cylinder 3"), "{}", first.reason);
        assert_eq!(
            result.summary.safety.supervisor_events.get("SafeStop"),
            Some(&1)
        );
        assert!(result.summary.safety.path_fraction < 0.5);
    }
    assert!(failures.is_empty(), "{failures:?}");
}

/// Class 2: perfect and nominally noisy sensors give no stop and no noise alarm at any speed
/// the machine can follow (up to the IK's cartesian velocity limit).
#[test]
fn no_false_stop_at_any_followable_speed() {
    for std_m in [0.0, 2e-4] {
        for speed in [0.05, 0.1, 0.2, 0.3, 0.4, 0.5] {
            let mut setup = base();
            setup.scenario.sensors.length_std_m = std_m;
            setup.scenario.operator = segments(speed, 0.6);
            let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
            let worst = result
                .supervision
                .records
                .iter()
                .flat_map(|s| s.innovation_rms)
                .fold(0.0, f64::max);
            eprintln!(
                "sigma {} mm, {speed} m/s: worst innovation RMS {:.3} mm, events {:?}",
                std_m * 1e3,
                worst * 1e3,
                result.summary.safety.supervisor_events
            );
            for kind in [
                EventKind::SafeStop,
                EventKind::SensorNoisy,
                EventKind::SensorJump,
            ] {
                assert!(
                    result.supervision.first(kind).is_none(),
                    "sigma {std_m} m, {speed} m/s: {:?}",
                    result.supervision.first(kind)
                );
            }
            assert!(
                result
                    .supervision
                    .records
                    .iter()
                    .all(|s| s.mode == Mode::Normal)
            );
            assert!(result.summary.completed);
            assert!(result.summary.safety.path_fraction > 0.999);
            assert_eq!(result.summary.safety.safe_stops, 0);
            // Up to twice the nominal speed the tool also keeps its path; faster, the pump
            // limit (0.5 L/s shared by four cylinders) lets it lag, without a stop.
            if speed <= 0.2 {
                let (error, _) = path_error(&setup, &result);
                assert!(error < 0.03, "{speed} m/s: {} mm off the path", error * 1e3);
            }
        }
    }
}

/// Class 4: an operator driving out of reach in every direction, fast, with noisy sensors:
/// no cylinder enters its end stop (the true length stays inside [L_min, L_max]), at any
/// sensor noise up to the nominal level's few times.
#[test]
fn driving_out_of_reach_keeps_every_cylinder_out_of_its_end_stops() {
    for (std_m, seed) in [(2e-4, 1), (2e-4, 7), (5e-4, 3)] {
        let mut setup = base();
        // The start this guard was proven on (both chambers at the same pressure). From the
        // equilibrium start, with the unloaded chamber soft at tank pressure, the load presses
        // a resting cylinder a few micrometres into its stop through the oil's compliance:
        // `an_out_of_reach_square_only_touches_an_end_stop` bounds that touch.
        setup.scenario.plant_start = sim_harness::scenario::PlantStart::EqualPressures;
        setup.scenario.sensors.length_std_m = std_m;
        setup.scenario.sensors.seed = seed;
        setup.scenario.faults.clear();
        let v = 0.5;
        setup.scenario.operator = OperatorScript::from_segments(&[
            (3.0, [v, 0.0, 0.0]),
            (3.0, [0.0, v, 0.0]),
            (6.0, [-v, 0.0, 0.0]),
            (6.0, [0.0, -v, 0.0]),
        ]);
        let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
        let (l_min, l_max) = (setup.robot.cylinder_min(), setup.robot.cylinder_max());
        let mut worst = (0.0f64, 0usize, 0.0f64);
        let mut entry_speed = 0.0f64;
        for r in &result.records {
            for i in 0..4 {
                let over = (l_min[i] - r.lengths[i]).max(r.lengths[i] - l_max[i]);
                if over > 0.0 {
                    entry_speed = entry_speed.max(r.velocities[i].abs());
                }
                if over > worst.0 {
                    worst = (over, i + 1, r.time);
                }
            }
        }
        eprintln!("  fastest in an end stop {:.1} mm/s", entry_speed * 1e3);
        eprintln!(
            "sigma {} mm seed {seed}: deepest into an end stop {:.3} mm (cylinder {} at {:.2} s), events {:?}",
            std_m * 1e3,
            worst.0 * 1e3,
            worst.1,
            worst.2,
            result.summary.safety.supervisor_events
        );
        assert!(
            worst.0 <= 0.0,
            "sigma {std_m}: cylinder {} {} mm into its end stop at {} s",
            worst.1,
            worst.0 * 1e3,
            worst.2
        );
        assert!(result.summary.max_cylinder_limit_violation_m == 0.0);
    }
}

/// Class 4, the case: the thesis's noisy square (`scenarios/square/noise.ron`) with
/// sides of 4 m, out of reach along x. Without the end-stop guard cylinder 3 meets its lower
/// stop at 22 mm/s (measured on this branch); with it, it only touches: at most 2 mm/s, at most
/// 0.05 mm into the stop's compliance. The touch that remains is the plant's: near the stop the
/// real valve's flow lags its reference under the overrunning load (reference +5e-5 m^3/s, valve
/// -2e-5 m^3/s), which no flow limit that never reverses a command can prevent.
#[test]
fn an_out_of_reach_square_only_touches_an_end_stop() {
    let mut setup = Setup::load(&scenarios().join("square/noise.ron")).expect("noise square");
    if let OperatorScript::Square { side_m, .. } = &mut setup.scenario.operator {
        *side_m = 4.0;
    }
    let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
    let (l_min, l_max) = (setup.robot.cylinder_min(), setup.robot.cylinder_max());
    let (mut depth, mut speed) = (0.0f64, 0.0f64);
    for r in &result.records {
        for i in 0..4 {
            let over = (l_min[i] - r.lengths[i]).max(r.lengths[i] - l_max[i]);
            depth = depth.max(over);
            if over > 0.0 {
                speed = speed.max(r.velocities[i].abs());
            }
        }
    }
    eprintln!(
        "4 m square: {:.3} mm into an end stop, at most {:.1} mm/s there; {:?}",
        depth * 1e3,
        speed * 1e3,
        result.summary.safety.supervisor_events
    );
    assert!(speed < 2e-3, "{} mm/s in an end stop", speed * 1e3);
    assert!(depth < 5e-5, "{} mm into an end stop", depth * 1e3);
    // The script was not carried out (the square is out of reach): the summary says so.
    assert!(!result.summary.completed);
    assert!(result.summary.safety.path_fraction < 1.0);
}
