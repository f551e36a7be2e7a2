//! The supervisor's safety classes, each over a sweep, on short closed-loop runs of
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

/// Fits the machine with lock valves in every work line (plant and controller model alike)
/// and latches every motion-residual stop, as `scenarios/safety/`'s machine.
fn fit_lock_valves(setup: &mut Setup) {
    for a in setup
        .plant_hydraulics
        .actuators
        .iter_mut()
        .chain(setup.nominal_hydraulics.actuators.iter_mut())
    {
        a.lock_valves = true;
    }
    setup.scenario.supervisor.residual_stop_latches = true;
}

/// The largest distance of the tool (x/z) from where it stood at record `from`, over the
/// records from there on \[m\].
fn largest_tool_motion_from(result: &RunResult, from: usize) -> f64 {
    let first = result.records[from].pose;
    result.records[from..]
        .iter()
        .map(|r| (r.pose[0] - first[0]).hypot(r.pose[1] - first[1]))
        .fold(0.0f64, f64::max)
}

/// The largest distance of the tool (x/z) from its start over the run \[m\].
fn largest_tool_motion(result: &RunResult) -> f64 {
    largest_tool_motion_from(result, 0)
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
            // No stop at any speed; up to 0.3 m/s the path is also travelled within 30 mm
            // (`completed`); faster, the pump limit lets the tool cut the corner by more.
            assert!(result.summary.safety.script_ended && !result.summary.safety.stopped_at_end);
            if speed <= 0.3 {
                assert!(result.summary.completed, "{:?}", result.summary.stop_reason);
            }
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

/// Deepest penetration of any cylinder into an end stop over a run \[m\] (0 if none), with the
/// cylinder (1-based) and time, the fastest speed inside a stop \[m/s\], and per cylinder the
/// closest approach to either end \[m\] (negative inside).
struct StopContact {
    depth: f64,
    cylinder: usize,
    time: f64,
    speed_inside: f64,
    closest: [f64; 4],
}

fn stop_contact(setup: &Setup, result: &RunResult) -> StopContact {
    let (l_min, l_max) = (setup.robot.cylinder_min(), setup.robot.cylinder_max());
    let mut c = StopContact {
        depth: 0.0,
        cylinder: 0,
        time: 0.0,
        speed_inside: 0.0,
        closest: [f64::INFINITY; 4],
    };
    for r in &result.records {
        for i in 0..4 {
            let over = (l_min[i] - r.lengths[i]).max(r.lengths[i] - l_max[i]);
            c.closest[i] = c.closest[i].min(-over);
            if over > 0.0 {
                c.speed_inside = c.speed_inside.max(r.velocities[i].abs());
            }
            if over > c.depth {
                (c.depth, c.cylinder, c.time) = (over, i + 1, r.time);
            }
        }
    }
    c
}

/// Class 4: an operator driving out of reach in every direction, fast, with noisy sensors:
/// no cylinder enters its end stop (the true length stays inside [L_min, L_max]), over a sweep
/// of speeds, sensor noise levels and seeds, from both plant starts. From the equilibrium start
/// the meter-in chamber of a cylinder resting against its load holds ~90 bar while a saturated
/// load-sensing pump swings its supply below it; before the guard took the valve's feed-forward
/// into account (eq 3.9 opens the spool fully for any reference when P_s < P_in), cylinder 3
/// entered its lower stop by 4-11 um at up to 30 mm/s there (docs/faults.md, "End stops").
#[test]
fn driving_out_of_reach_keeps_every_cylinder_out_of_its_end_stops() {
    use sim_harness::scenario::PlantStart;
    let mut near = [false; 4];
    let mut failures = Vec::new();
    for (start, pitch, v, std_m, seed) in [
        (PlantStart::Equilibrium, false, 0.5, 2e-4, 7),
        (PlantStart::Equilibrium, false, 0.5, 2e-4, 1),
        (PlantStart::Equilibrium, false, 0.5, 5e-4, 3),
        (PlantStart::Equilibrium, false, 0.3, 2e-4, 7),
        (PlantStart::Equilibrium, false, 0.3, 5e-4, 5),
        (PlantStart::Equilibrium, false, 0.15, 2e-4, 2),
        (PlantStart::EqualPressures, false, 0.5, 2e-4, 1),
        (PlantStart::EqualPressures, false, 0.5, 5e-4, 3),
        (PlantStart::Equilibrium, true, 0.5, 2e-4, 1),
        (PlantStart::Equilibrium, true, 0.5, 5e-4, 4),
        (PlantStart::Equilibrium, true, 0.2, 2e-4, 6),
        (PlantStart::EqualPressures, true, 0.5, 2e-4, 7),
    ] {
        let mut setup = base();
        setup.scenario.plant_start = start;
        setup.scenario.sensors.length_std_m = std_m;
        setup.scenario.sensors.seed = seed;
        setup.scenario.faults.clear();
        // Out of reach the tool leaves its path: the run goes on.
        setup.scenario.stop.max_position_error_m = 100.0;
        let s = 1.5 / v;
        setup.scenario.operator = if pitch {
            // Pitch down and up at v rad/s into both ends of cylinder 4.
            OperatorScript::from_segments(&[
                (0.3, [0.0; 3]),
                (0.5 * s, [0.0, 0.0, -v]),
                (s, [0.0, 0.0, v]),
                (0.5, [0.0; 3]),
            ])
        } else {
            // Out of reach along +x, +z, -x and -z (the sides of 1.5 and 3 m).
            OperatorScript::from_segments(&[
                (s, [v, 0.0, 0.0]),
                (s, [0.0, v, 0.0]),
                (2.0 * s, [-v, 0.0, 0.0]),
                (2.0 * s, [0.0, -v, 0.0]),
            ])
        };
        let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
        let c = stop_contact(&setup, &result);
        eprintln!(
            "{start:?} pitch {pitch} {v} m/s sigma {} mm seed {seed}: deepest into an end stop {:.4} mm (cylinder {} at {:.2} s, {:.2} mm/s inside), closest approach {:?} mm",
            std_m * 1e3,
            c.depth * 1e3,
            c.cylinder,
            c.time,
            c.speed_inside * 1e3,
            c.closest.map(|d| (d * 1e4).round() / 10.0),
        );
        for i in 0..4 {
            near[i] |= c.closest[i] < 5e-3;
        }
        if c.depth > 0.0 || result.summary.max_cylinder_limit_violation_m != 0.0 {
            failures.push(format!(
                "{start:?} pitch {pitch} {v} m/s sigma {std_m} seed {seed}: cylinder {} {:.4} mm into its end stop at {:.2} s",
                c.cylinder,
                c.depth * 1e3,
                c.time
            ));
        }
    }
    // The sweep reaches the ends of more than one cylinder (within 5 mm), or it proves little.
    assert!(
        near.iter().filter(|n| **n).count() >= 2,
        "cylinders brought within 5 mm of an end: {near:?}"
    );
    assert!(failures.is_empty(), "{failures:#?}");
}

/// Class 4, the case: the thesis's noisy square (`scenarios/square/noise.ron`) with
/// sides of 4 m, out of reach along x, over several noise seeds. Without the end-stop guard
/// cylinder 3 met its lower stop at 22 mm/s; with the guard's valve model alone it still
/// entered it by 19 um at 1.4 mm/s, driven by its valve opened fully under a starved supply.
/// With the meter-out gain and the supply window no cylinder enters a stop.
#[test]
fn an_out_of_reach_square_keeps_every_cylinder_out_of_its_end_stops() {
    let mut failures = Vec::new();
    for seed in [None, Some(7), Some(11)] {
        let mut setup = Setup::load(&scenarios().join("square/noise.ron")).expect("noise square");
        if let OperatorScript::Square { side_m, .. } = &mut setup.scenario.operator {
            *side_m = 4.0;
        }
        if let Some(seed) = seed {
            setup.scenario.sensors.seed = seed;
        }
        let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
        let c = stop_contact(&setup, &result);
        eprintln!(
            "4 m square, seed {seed:?}: {:.4} mm into an end stop (cylinder {}), closest approach {:?} mm; {:?}",
            c.depth * 1e3,
            c.cylinder,
            c.closest.map(|d| (d * 1e4).round() / 10.0),
            result.summary.safety.supervisor_events
        );
        // Cylinder 3 is driven against its lower end (out of reach along x).
        assert!(
            c.closest[2] < 5e-3,
            "cylinder 3 never came within 5 mm of its end"
        );
        if c.depth > 0.0 {
            failures.push(format!(
                "seed {seed:?}: cylinder {} {:.4} mm into its end stop at {:.2} s",
                c.cylinder,
                c.depth * 1e3,
                c.time
            ));
        }
        // The script was not carried out (the square is out of reach): the summary says so.
        assert!(!result.summary.completed);
        assert!(result.summary.safety.path_fraction < 1.0);
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// A valve whose polarity is reversed at rest: the motion residual stops the arm, the restart
/// (nothing moves with the valves closed) lets the valve run away again, and that second stop
/// within `residual_latch_s` latches: the arm stays stopped to the end of the run. Without
/// the latch the arm restarted every 1.2 s and climbed 0.6 m in 8 s.
#[test]
fn a_valve_that_drives_against_its_command_twice_latches_the_stop() {
    let mut setup = base();
    setup.scenario.operator = OperatorScript::from_segments(&[(8.0, [0.0; 3])]);
    setup.scenario.faults = vec![Fault {
        start_s: 1.0,
        duration_s: None,
        kind: FaultKind::ValveReversed { cylinder: 1 },
    }];
    let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
    let stops = &result.summary.safety.safe_stop_events;
    eprintln!("stops: {stops:?}");
    assert!(!stops.is_empty(), "the reversed valve was not stopped");
    assert!(
        stops.iter().all(|s| s.reason.contains("cylinder 1")),
        "{stops:?}"
    );
    assert!(
        stops.len() <= 2,
        "restarted after the second stop: {stops:?}"
    );
    assert!(result.summary.safety.stopped_at_end);
    // Once latched nothing moves: the tool stands over the last second.
    let n = result.records.len();
    let (a, b) = (&result.records[n - 50].pose, &result.records[n - 1].pose);
    assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 1e-3);
}

/// A length sensor drifting 2 mm/s at rest: one channel cannot tell it from the arm (it ends
/// the tool tens of millimetres off, nothing reported); with the second channel of a
/// dual-channel transducer the disagreement stops the arm once it passes 1.5 mm.
#[test]
fn a_slow_drift_at_rest_is_caught_by_the_second_length_channel() {
    let run = |redundant: bool| {
        let mut setup = base();
        setup.scenario.operator = OperatorScript::from_segments(&[(6.0, [0.0; 3])]);
        setup.scenario.sensors = sim_harness::sensors::SensorNoise {
            redundant_lengths: redundant,
            ..sim_harness::sensors::SensorNoise::thesis(5)
        };
        setup.scenario.faults = vec![Fault {
            start_s: 1.0,
            duration_s: None,
            kind: FaultKind::SensorDrift {
                cylinder: 1,
                rate_m_s: 0.002,
            },
        }];
        let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
        (path_error(&setup, &result).0, result)
    };
    let (single, single_run) = run(false);
    let (dual, dual_run) = run(true);
    eprintln!(
        "drift 2 mm/s at rest: one channel {:.1} mm off, two channels {:.1} mm ({:?})",
        single * 1e3,
        dual * 1e3,
        dual_run.summary.safety.safe_stop_events
    );
    assert!(single > 0.03, "one channel: {:.1} mm", single * 1e3);
    assert!(single_run.supervision.first(EventKind::SafeStop).is_none());
    let stop = dual_run
        .supervision
        .first(EventKind::SafeStop)
        .expect("a stop with two channels");
    // 1.5 mm of disagreement at 2 mm/s: 0.75 s after the onset, and two intervals.
    assert!(stop.time_s > 1.6 && stop.time_s < 2.0, "{stop}");
    assert!(
        dual_run
            .supervision
            .first(EventKind::SensorMismatch)
            .is_some()
    );
    assert!(dual < 0.03, "two channels: {:.1} mm", dual * 1e3);
    assert!(dual_run.summary.safety.stopped_at_end);
}

/// A spool jammed half open to the rod side of cylinder 1 (the boom) while the arm is held:
/// on the default machine the motion residual stops the arm, but a stop only closes the
/// valves the controller commands, so the boom sinks on through the jammed valve. On a machine
/// whose safe stop closes lock valves in the work lines (`scenarios/hydraulics/
/// arm_lock_valves.ron`, with `supervisor.residual_stop_latches`), the closed valves seal the
/// cylinder: the first stop latches (no restart hands the cylinder back to the valve) and the
/// tool stands where the stop caught it.
#[test]
fn lock_valves_closed_by_the_safe_stop_hold_the_arm_against_a_jammed_spool() {
    let run = |locks: bool| {
        let mut setup = base();
        setup.scenario.operator = OperatorScript::from_segments(&[(6.0, [0.0; 3])]);
        setup.scenario.faults = vec![Fault {
            start_s: 1.0,
            duration_s: None,
            kind: FaultKind::ValveStuck {
                cylinder: 1,
                position: -0.5,
            },
        }];
        if locks {
            fit_lock_valves(&mut setup);
        }
        let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
        let moved = largest_tool_motion(&result);
        (moved, result)
    };
    let (open, open_run) = run(false);
    let (locked, locked_run) = run(true);
    let stops = &locked_run.summary.safety.safe_stop_events;
    eprintln!(
        "jammed spool at rest: without lock valves the tool moves {:.1} mm ({} stops), with them {:.1} mm ({stops:?})",
        open * 1e3,
        open_run.summary.safety.safe_stops,
        locked * 1e3
    );
    assert!(open_run.supervision.first(EventKind::SafeStop).is_some());
    assert!(open > 0.1, "without lock valves: {:.1} mm", open * 1e3);
    assert_eq!(stops.len(), 1, "{stops:?}");
    assert!(stops[0].reason.contains("cylinder 1"), "{stops:?}");
    assert!(locked_run.summary.safety.stopped_at_end);
    // What moves is the motion before the detection (7.9 mm of the boom cylinder in 0.12 s,
    // six times that at the tool); from one interval after the stop on, the tool moves only
    // as the trapped oil springs (0.2 mm).
    assert!(locked < 0.06, "with lock valves: {:.1} mm", locked * 1e3);
    let h = locked_run.records[1].time - locked_run.records[0].time;
    let after = ((stops[0].time_s + 2.0 * h) / h).round() as usize;
    let drift = largest_tool_motion_from(&locked_run, after);
    assert!(drift < 1e-3, "after the stop: {:.3} mm", drift * 1e3);
}

/// The safety matrix's machine is the default arm with lock valves, nothing else changed.
#[test]
fn the_lock_valve_hydraulics_are_the_default_arm_with_lock_valves() {
    use sim_harness::hydro_model::HydraulicParameters;
    let load = |name: &str| {
        HydraulicParameters::from_ron_file(&scenarios().join("hydraulics").join(name)).expect(name)
    };
    let default = load("arm.ron");
    let mut locked = load("arm_lock_valves.ron");
    assert!(locked.actuators.iter().all(|a| a.lock_valves));
    assert!(default.actuators.iter().all(|a| !a.lock_valves));
    for a in &mut locked.actuators {
        a.lock_valves = false;
    }
    assert_eq!(locked, default);
}

/// A boom valve whose spool jams fully open to the rod side while the arm is held: the
/// motion residual needs 6 mm of the boom cylinder's motion (0.1 s) before it stops the arm;
/// with the valves' spool-position feedback (`sensors.spool_positions`) the spool is seen
/// leaving the position its reference drives it to within two intervals, and the stop (lock
/// valves closed, latched) comes first. The fault-free runs of every operating point with the
/// feedback stop nothing (`crates/studies/tests/small_matrix.rs`).
#[test]
fn spool_feedback_stops_a_jammed_valve_before_the_motion_residual_does() {
    let run = |feedback: bool| {
        let mut setup = base();
        setup.scenario.operator = OperatorScript::from_segments(&[(3.0, [0.0; 3])]);
        setup.scenario.sensors.spool_positions = feedback;
        setup.scenario.faults = vec![Fault {
            start_s: 1.0,
            duration_s: None,
            kind: FaultKind::ValveStuck {
                cylinder: 1,
                position: -1.0,
            },
        }];
        fit_lock_valves(&mut setup);
        let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
        let moved = largest_tool_motion(&result);
        let stop = result
            .supervision
            .first(EventKind::SafeStop)
            .expect("a stop")
            .time_s;
        (moved, stop, result)
    };
    let (residual_only, residual_stop, _) = run(false);
    let (with_feedback, feedback_stop, result) = run(true);
    eprintln!(
        "spool jammed fully open at 1 s: the residual stops at {residual_stop:.2} s, the tool {:.1} mm off; the spool feedback at {feedback_stop:.2} s, {:.1} mm",
        residual_only * 1e3,
        with_feedback * 1e3
    );
    assert!(result.supervision.first(EventKind::SpoolMismatch).is_some());
    // The recorded mismatch (a fraction of x_v,max): at rest before the fault, the feedback's
    // noise and the replica's error (0.014-0.022 in the matrix's fault-free rests); the jammed
    // spool beyond the 0.15 threshold when it is stopped.
    let records = &result.supervision.records;
    let before = records
        .iter()
        .filter(|r| r.time < 1.0)
        .flat_map(|r| r.spool_mismatch)
        .filter(|m| m.is_finite())
        .fold(0.0_f64, |a, m| a.max(m.abs()));
    let at_stop = records
        .iter()
        .filter(|r| r.time <= feedback_stop + 1e-9)
        .map(|r| r.spool_mismatch[0].abs())
        .fold(0.0_f64, f64::max);
    eprintln!("spool mismatch: {before:.3} at rest before the fault, {at_stop:.3} at the stop");
    assert!(before > 0.0 && before < 0.05, "{before}");
    assert!(at_stop > 0.15, "{at_stop}");
    assert!(feedback_stop <= 1.06 + 1e-9, "{feedback_stop}");
    assert!(feedback_stop < residual_stop);
    assert!(with_feedback < 0.5 * residual_only);
    assert!(with_feedback < 0.03, "{:.1} mm", with_feedback * 1e3);
    assert!(result.summary.safety.stopped_at_end);
}

/// A chamber transducer that reads 100 bar too much (the boom's cap side) at rest: the
/// valve's feed-forward believes the cylinder loaded and meters the wrong flow, and without
/// the force balance only the motion residual sees it, half a second later. The force
/// balance (the cylinder's measured force against the arm's statics, any payload taken out)
/// sees it one interval after the onset and the lock valves hold the arm from there; and a
/// 200 kg payload landing on the moving tool, which steps every chamber by up to 95 bar and
/// rings the linkage, is no fault.
#[test]
fn a_biased_chamber_transducer_stops_the_arm_by_the_force_balance() {
    use sim_harness::fault::{PressureFailure, PressureSensorId};
    let run = |balance: bool| {
        let mut setup = base();
        setup.scenario.operator = OperatorScript::from_segments(&[(3.0, [0.0; 3])]);
        setup.scenario.faults = vec![Fault {
            start_s: 1.0,
            duration_s: None,
            kind: FaultKind::PressureSensor {
                sensor: PressureSensorId::Cap(1),
                failure: PressureFailure::Bias { offset_pa: 1e7 },
            },
        }];
        fit_lock_valves(&mut setup);
        if !balance {
            setup.scenario.supervisor.force_balance_n = 1e12;
        }
        closed_loop::run(&setup, &mut |_| {}).expect("run")
    };
    let (with, without) = (run(true), run(false));
    let stop = with
        .supervision
        .first(EventKind::PressureSensorFault)
        .expect("the force balance reports the transducer");
    // The tool's motion from the fault's onset on (before it, the noisy start settles).
    let h = with.records[1].time - with.records[0].time;
    let onset = (1.0 / h).round() as usize;
    let moved = largest_tool_motion_from(&with, onset);
    let moved_without = largest_tool_motion_from(&without, onset);
    let first_without = without
        .supervision
        .first(EventKind::SafeStop)
        .map(|e| e.time_s);
    eprintln!(
        "100 bar on cap 1 at rest: reported at {:.2} s ({}), tool moved {:.1} mm; without the force balance {:.1} mm, stopped at {first_without:?}",
        stop.time_s,
        stop.detail,
        moved * 1e3,
        moved_without * 1e3
    );
    assert_eq!(stop.cylinder, Some(1), "cylinder 1 (1-based)");
    assert!(stop.time_s <= 1.0 + 0.045, "reported at {} s", stop.time_s);
    assert!(
        with.summary.safety.safe_stop_events[0]
            .reason
            .contains("force does not balance"),
        "{:?}",
        with.summary.safety.safe_stop_events
    );
    assert!(with.summary.safety.stopped_at_end);
    assert!(
        moved < 0.004,
        "with the force balance: {:.1} mm",
        moved * 1e3
    );
    assert!(
        moved_without > 3.0 * moved,
        "without: {:.1} mm",
        moved_without * 1e3
    );

    // The benign transient: a 200 kg payload lands on the moving tool and is lifted again.
    let mut setup = base();
    setup.scenario.operator =
        OperatorScript::from_segments(&[(0.5, [0.0; 3]), (3.5, [0.1, 0.0, 0.0]), (1.0, [0.0; 3])]);
    setup.scenario.faults = vec![Fault {
        start_s: 1.5,
        duration_s: Some(1.5),
        kind: FaultKind::ToolLoad { mass_kg: 200.0 },
    }];
    fit_lock_valves(&mut setup);
    let landing = closed_loop::run(&setup, &mut |_| {}).expect("run");
    let worst = landing
        .supervision
        .records
        .iter()
        .flat_map(|r| r.force_residual_n)
        .filter(|v| v.is_finite())
        .fold(0.0f64, |a, v| a.max(v.abs()));
    eprintln!(
        "200 kg landing and lift: largest filtered force residual {:.2} kN (threshold {:.2} kN plus the ring's allowance)",
        worst * 1e-3,
        setup.scenario.supervisor.force_balance_n * 1e-3
    );
    assert!(
        landing
            .supervision
            .first(EventKind::PressureSensorFault)
            .is_none()
    );
    assert_eq!(landing.summary.safety.safe_stops, 0);
    assert!(
        worst > 0.3 * setup.scenario.supervisor.force_balance_n,
        "the ring is seen: {worst} N"
    );
}
