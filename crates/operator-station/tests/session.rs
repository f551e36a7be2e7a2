//! The session logic without a browser: stepping with the sticks, neutral on release and on a
//! bad value, switches, fault buttons, and the recording replayed through the scripted closed
//! loop (`sim_harness::closed_loop::run`, what `cargo xtask square --scenario` runs).

use std::path::{Path, PathBuf};

use operator_station::protocol::{
    ClientMessage, ControllerChoice, FaultButton, Frame, ServerMessage,
};
use operator_station::{FULL_SPEED, Session};
use sim_harness::closed_loop;
use sim_harness::scenario::Setup;

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../scenarios/square/{name}.ron"))
}

fn session(name: &str) -> Session {
    let path = scenario(name);
    let setup = Setup::load(&path).expect("scenario loads");
    Session::new(setup, path.parent().expect("folder")).expect("session starts")
}

fn run(session: &mut Session, steps: usize, frames: &mut Vec<Frame>) {
    for _ in 0..steps {
        frames.push(session.step().expect("step").expect("running"));
    }
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("operator-station-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn a_predefined_path_scenario_is_driven_by_the_sticks_not_by_its_path() {
    // predefined_square's path would move the tool 0.8 m along +x; neutral sticks hold it.
    let mut s = session("predefined_square");
    let mut frames = Vec::new();
    run(&mut s, 150, &mut frames);
    let (first, last) = (frames[0].clone(), frames[frames.len() - 1].clone());
    let moved = (last.pose[0] - first.pose[0]).hypot(last.pose[1] - first.pose[1]);
    assert!(moved < 1e-3, "moved {moved} m with the sticks neutral");
    s.input(1.0, 0.0, 0.0).expect("valid");
    run(&mut s, 50, &mut frames);
    let pushed = &frames[frames.len() - 1];
    assert!(pushed.pose[0] - last.pose[0] > 0.5 * 50.0 * s.control_interval() * FULL_SPEED[0]);
}

#[test]
fn the_sticks_move_the_tool_and_release_holds_it() {
    let mut s = session("nominal");
    let h = s.control_interval();
    let mut frames = Vec::new();
    run(&mut s, 10, &mut frames);
    let start = frames[frames.len() - 1].pose;
    // Full right for 2 s: 0.2 m at 0.1 m/s.
    s.input(1.0, 0.0, 0.0).expect("valid");
    assert_eq!(s.command(), [FULL_SPEED[0], 0.0, 0.0]);
    run(&mut s, 100, &mut frames);
    s.release();
    assert_eq!(s.command(), [0.0; 3]);
    run(&mut s, 75, &mut frames);
    let after = frames[frames.len() - 1].pose;
    let commanded = 100.0 * h * FULL_SPEED[0];
    let (dx, dz) = (after[0] - start[0], after[1] - start[1]);
    assert!(
        (dx - commanded).abs() < 0.01,
        "moved {dx} m right for {commanded} m"
    );
    assert!(dz.abs() < 0.005, "moved {dz} m up on a move right");
    // Released: the reference stands still and the tool stays on it.
    let held = frames[frames.len() - 1].clone();
    run(&mut s, 50, &mut frames);
    let last = &frames[frames.len() - 1];
    assert_eq!(last.command, [0.0; 3]);
    assert!((last.reference[0] - held.reference[0]).abs() < 1e-12);
    let drift = (last.pose[0] - held.pose[0]).hypot(last.pose[1] - held.pose[1]);
    assert!(drift < 0.002, "the released arm drifted {drift} m in 1 s");
    assert!(
        last.error_m < 0.005,
        "held {} m off its reference",
        last.error_m
    );
}

#[test]
fn a_bad_stick_value_is_refused_by_name_and_means_neutral() {
    let mut s = session("nominal");
    s.input(0.5, 0.0, 0.0).expect("valid");
    let e = s.input(0.5, f64::NAN, 0.0).expect_err("NaN refused");
    assert!(e.contains("`z`") && e.contains("NaN"), "{e}");
    assert_eq!(s.command(), [0.0; 3]);
    let e = s.input(1.5, 0.0, 0.0).expect_err("out of range refused");
    assert!(e.contains("`x` = 1.5"), "{e}");
    assert_eq!(s.command(), [0.0; 3]);
}

#[test]
fn switches_change_the_controller_and_a_switched_session_is_not_saved() {
    let mut s = session("nominal");
    let dir = temp_dir("switch");
    let mut frames = Vec::new();
    run(&mut s, 5, &mut frames);
    assert!(frames[4].settings.clik && frames[4].settings.null_space);
    let answer = s
        .apply(&ClientMessage::Clik { enabled: false }, &dir)
        .expect("CLIK off");
    assert!(matches!(answer, ServerMessage::Notice { ref message } if message == "CLIK off"));
    s.apply(&ClientMessage::NullSpace { enabled: false }, &dir)
        .expect("null space off");
    s.apply(
        &ClientMessage::Mode {
            mode: sim_harness::ik_qp::ControlMode::LinearPitchFree,
        },
        &dir,
    )
    .expect("mode");
    s.input(0.0, 1.0, 0.0).expect("valid");
    run(&mut s, 50, &mut frames);
    let last = &frames[frames.len() - 1];
    assert!(!last.settings.clik && !last.settings.null_space);
    assert_eq!(
        last.settings.mode,
        sim_harness::ik_qp::ControlMode::LinearPitchFree
    );
    // The rebuilt controller still drives: 1 s up at 0.1 m/s.
    let dz = last.pose[1] - frames[4].pose[1];
    assert!(
        (dz - 0.1).abs() < 0.02,
        "moved {dz} m up after the switches"
    );
    let e = s.save(&dir, "switched").expect_err("refused").to_string();
    assert!(e.contains("switched at t = 0.10 s"), "{e}");
    assert!(!dir.join("switched.ron").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_fault_button_makes_the_supervisor_act() {
    let mut s = session("noise");
    let mut frames = Vec::new();
    run(&mut s, 25, &mut frames);
    let fault = s.inject(FaultButton::SensorNoise).expect("injected");
    assert!((fault.start_s - 0.5).abs() < 1e-12);
    run(&mut s, 50, &mut frames);
    assert!(frames[25].fault_active && !frames[24].fault_active);
    let events: Vec<&String> = frames[25..].iter().flat_map(|f| &f.events).collect();
    assert!(
        events
            .iter()
            .any(|e| e.contains("SensorNoisy (cylinder 3)")),
        "{events:?}"
    );
}

#[test]
fn a_saved_session_replays_the_same_path_through_the_scripted_loop() {
    let mut s = session("noise");
    let dir = temp_dir("replay");
    let mut frames = Vec::new();
    run(&mut s, 25, &mut frames);
    s.input(1.0, 0.0, 0.0).expect("valid");
    run(&mut s, 60, &mut frames);
    s.input(0.4, 1.0, -0.5).expect("valid");
    run(&mut s, 40, &mut frames);
    s.inject(FaultButton::ValveHalfFlow).expect("fault");
    run(&mut s, 40, &mut frames);
    s.release();
    run(&mut s, 35, &mut frames);
    let path = s.save(&dir, "replay").expect("saved");
    assert_eq!(path, dir.join("replay.ron"));

    // Replayed as `cargo xtask square --scenario` does: load the file, run the scripted loop.
    let setup = Setup::load(&path).expect("the saved scenario loads");
    assert_eq!(setup.scenario.steps().expect("steps"), frames.len());
    assert_eq!(setup.scenario.faults.len(), 1);
    let result = closed_loop::run(&setup, &mut |_| {}).expect("replay runs");
    assert_eq!(result.records.len(), frames.len());
    assert!(result.summary.stop_reason.is_none());
    let mut worst: f64 = 0.0;
    for (k, (live, replay)) in frames.iter().zip(&result.records).enumerate() {
        assert_eq!(live.t, replay.time);
        // The script gives back, interval by interval, the command the sticks held.
        assert_eq!(live.command, result.supervision.records[k].operator_command);
        for j in 0..3 {
            worst = worst.max((live.pose[j] - replay.pose[j]).abs());
        }
    }
    // The same step, the same inputs, the same integrator: the paths agree to far below the
    // integrator's tolerance.
    eprintln!("live and replayed paths differ by at most {worst:e} m");
    assert!(worst < 1e-9, "live and replayed paths differ by {worst}");
    let moved = frames[frames.len() - 1].pose[0] - frames[0].pose[0];
    assert!(moved > 0.1, "the session moved only {moved} m");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_kalman_filter_switched_in_while_driving_still_drives() {
    use operator_station::protocol::EstimatorChoice;
    let mut s = session("noise");
    let dir = temp_dir("kalman");
    let mut frames = Vec::new();
    run(&mut s, 10, &mut frames);
    s.apply(
        &ClientMessage::Estimator {
            estimator: EstimatorChoice::Kalman,
        },
        &dir,
    )
    .expect("Kalman");
    s.input(0.0, 1.0, 0.0).expect("valid");
    run(&mut s, 100, &mut frames);
    s.release();
    run(&mut s, 50, &mut frames);
    let last = &frames[frames.len() - 1];
    assert_eq!(last.settings.estimator, EstimatorChoice::Kalman);
    let dz = last.pose[1] - frames[9].pose[1];
    eprintln!(
        "Kalman: moved {dz} m up for 0.2 m, error {} m",
        last.error_m
    );
    assert!(
        (dz - 0.2).abs() < 0.01,
        "moved {dz} m up for 0.2 m with the Kalman filter"
    );
    assert!(
        last.error_m < 0.006,
        "held {} m off its reference",
        last.error_m
    );
}

// The controller the scenario's `controller` field selects.

#[test]
fn a_unified_scenario_runs_the_unified_controller_and_replays_as_it() {
    // unified.ron selects the unified MPC: the session runs it and says so, and the recording,
    // replayed by the scripted loop (which builds the controller the scenario names), gives the
    // same path to far below the integrator's tolerance. The cascade, given the same sticks,
    // moves the tool differently, so the agreement is the unified controller's.
    let mut s = session("unified");
    assert_eq!(
        s.hello().expect("hello").settings.controller,
        ControllerChoice::Unified
    );
    let dir = temp_dir("unified");
    let mut frames = Vec::new();
    let script = |s: &mut Session, frames: &mut Vec<Frame>| {
        run(s, 10, frames);
        s.input(1.0, 0.0, 0.0).expect("valid");
        run(s, 60, frames);
        s.input(0.0, 1.0, 0.3).expect("valid");
        run(s, 40, frames);
        s.release();
        run(s, 30, frames);
    };
    script(&mut s, &mut frames);
    assert!(
        frames
            .iter()
            .all(|f| f.settings.controller == ControllerChoice::Unified)
    );
    let path = s.save(&dir, "unified_session").expect("saved");
    let setup = Setup::load(&path).expect("the saved scenario loads");
    assert!(matches!(
        setup.scenario.controller,
        sim_harness::arm_control::ControllerKind::Unified(_)
    ));
    let result = closed_loop::run(&setup, &mut |_| {}).expect("replay runs");
    assert_eq!(result.records.len(), frames.len());
    let mut worst: f64 = 0.0;
    for (live, replay) in frames.iter().zip(&result.records) {
        for j in 0..3 {
            worst = worst.max((live.pose[j] - replay.pose[j]).abs());
        }
    }
    assert!(worst < 1e-9, "live and replayed paths differ by {worst}");

    let mut cascade = session("nominal");
    assert_eq!(
        cascade.hello().expect("hello").settings.controller,
        ControllerChoice::Cascade
    );
    let mut cascade_frames = Vec::new();
    script(&mut cascade, &mut cascade_frames);
    let apart = frames
        .iter()
        .zip(&cascade_frames)
        .map(|(u, c)| (u.pose[0] - c.pose[0]).hypot(u.pose[1] - c.pose[1]))
        .fold(0.0, f64::max);
    eprintln!("unified and cascade paths differ by up to {apart:e} m");
    assert!(
        apart > 1e-4,
        "the unified and cascade sessions moved alike ({apart} m)"
    );
    // And it drives the sticks' path: 1.2 s right at 0.1 m/s is 0.12 m, then 0.8 s up is 0.08 m.
    let (first, last) = (frames[9].pose, frames[frames.len() - 1].pose);
    let (dx, dz) = (last[0] - first[0], last[1] - first[1]);
    assert!(
        (dx - 0.12).abs() < 0.01,
        "the unified session moved {dx} m right for 0.12 m"
    );
    assert!(
        (dz - 0.08).abs() < 0.01,
        "the unified session moved {dz} m up for 0.08 m"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_controller_switches_live_and_clik_is_refused_under_the_unified_mpc() {
    let mut s = session("nominal");
    let dir = temp_dir("controller-switch");
    let mut frames = Vec::new();
    run(&mut s, 5, &mut frames);
    assert_eq!(frames[4].settings.controller, ControllerChoice::Cascade);
    let answer = s
        .apply(
            &ClientMessage::Controller {
                controller: ControllerChoice::Unified,
            },
            &dir,
        )
        .expect("switch to the unified MPC");
    assert!(
        matches!(answer, ServerMessage::Notice { ref message } if message.contains("unified task-space MPC")),
        "{answer:?}"
    );
    // Under the unified MPC the CLIK switch is refused with one line, and nothing changes.
    let answer = s
        .apply(&ClientMessage::Clik { enabled: false }, &dir)
        .expect("answered");
    match answer {
        ServerMessage::Error { message } => {
            assert!(message.contains("switch to the cascade first"), "{message}")
        }
        other => panic!("CLIK switched under the unified MPC: {other:?}"),
    }
    // It drives: 1 s up at 0.1 m/s, and holds on release.
    s.input(0.0, 1.0, 0.0).expect("valid");
    run(&mut s, 50, &mut frames);
    s.release();
    run(&mut s, 50, &mut frames);
    let last = &frames[frames.len() - 1];
    assert_eq!(last.settings.controller, ControllerChoice::Unified);
    assert!(
        last.settings.clik,
        "the refused CLIK switch changed the setting"
    );
    let dz = last.pose[1] - frames[4].pose[1];
    assert!(
        (dz - 0.1).abs() < 0.01,
        "moved {dz} m up under the unified MPC"
    );
    assert!(
        last.error_m < 0.005,
        "held {} m off its reference",
        last.error_m
    );
    // The same switch again is a notice, not a rebuild; back to the cascade, which drives too.
    let answer = s
        .apply(
            &ClientMessage::Controller {
                controller: ControllerChoice::Unified,
            },
            &dir,
        )
        .expect("answered");
    assert!(
        matches!(answer, ServerMessage::Notice { ref message } if message.contains("runs already"))
    );
    s.apply(
        &ClientMessage::Controller {
            controller: ControllerChoice::Cascade,
        },
        &dir,
    )
    .expect("back to the cascade");
    let before = frames[frames.len() - 1].pose;
    s.input(1.0, 0.0, 0.0).expect("valid");
    run(&mut s, 50, &mut frames);
    s.release();
    run(&mut s, 50, &mut frames);
    let last = &frames[frames.len() - 1];
    assert_eq!(last.settings.controller, ControllerChoice::Cascade);
    let dx = last.pose[0] - before[0];
    assert!(
        (dx - 0.1).abs() < 0.01,
        "moved {dx} m right after switching back"
    );
    let e = s.save(&dir, "switched").expect_err("refused").to_string();
    assert!(e.contains("switched at t = 0.10 s"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_emergency_stop_survives_every_rebuild_and_a_restart_and_resets_only_in_neutral() {
    use operator_station::protocol::EstimatorChoice;
    let mut s = session("nominal");
    let dir = temp_dir("estop");
    let mut frames = Vec::new();
    run(&mut s, 10, &mut frames);
    s.input(1.0, 0.0, 0.0).expect("valid");
    run(&mut s, 50, &mut frames);
    s.emergency_stop();
    assert!(s.emergency_stopped() && s.controller_stop_latched());
    assert_eq!(s.command(), [0.0; 3]);
    // From the next interval: the supervisor's stop, its own event, zero flow to every valve.
    let stopped_from = frames.len();
    run(&mut s, 5, &mut frames);
    let events: Vec<&String> = frames[stopped_from..]
        .iter()
        .flat_map(|f| &f.events)
        .collect();
    assert!(
        events.iter().any(|e| e.contains("EmergencyStop")),
        "{events:?}"
    );
    assert!(
        events
            .iter()
            .any(|e| e.contains("the operator's emergency stop")),
        "{events:?}"
    );
    let zero_flow = |f: &Frame| f.safe_stop && f.emergency_stop && f.flow_references == [0.0; 4];
    assert!(frames[stopped_from..].iter().all(zero_flow));

    // Every switch rebuilds the controller at the current state; the latch is applied to each
    // new one, and the flow stays zero.
    let switches = [
        ClientMessage::Estimator {
            estimator: EstimatorChoice::Kalman,
        },
        ClientMessage::Controller {
            controller: ControllerChoice::Unified,
        },
        ClientMessage::NullSpace { enabled: false },
        ClientMessage::Controller {
            controller: ControllerChoice::Cascade,
        },
        ClientMessage::Clik { enabled: false },
    ];
    for switch in &switches {
        let answer = s.apply(switch, &dir).expect("switched");
        assert!(matches!(answer, ServerMessage::Notice { .. }), "{answer:?}");
        assert!(
            s.emergency_stopped() && s.controller_stop_latched(),
            "{switch:?} dropped the latch"
        );
        let from = frames.len();
        run(&mut s, 10, &mut frames);
        assert!(
            frames[from..].iter().all(zero_flow),
            "flow after {switch:?}"
        );
    }
    // A restart is not a reset either.
    let mut s = s.restarted().expect("restarted");
    assert!(s.emergency_stopped() && s.controller_stop_latched());
    let mut frames = Vec::new();
    run(&mut s, 10, &mut frames);
    assert!(frames.iter().all(zero_flow));
    // The recording of a stopped session cannot be saved as a scenario (a scenario holds no
    // emergency stop).
    let e = s.save(&dir, "stopped").expect_err("refused").to_string();
    assert!(e.contains("emergency stop was pressed"), "{e}");

    // Latched: 2 s of neutral and healthy sensors restart nothing.
    run(&mut s, 100, &mut frames);
    assert!(frames.iter().all(zero_flow));
    // The reset is refused with a deflected stick...
    s.input(0.0, 1.0, 0.0).expect("valid");
    let e = s.reset_emergency_stop().expect_err("refused");
    assert!(e.contains("let go of every input"), "{e}");
    assert!(s.emergency_stopped() && s.controller_stop_latched());
    // ...and accepted in neutral; it starts nothing: the arm stays where it stood.
    s.release();
    s.reset_emergency_stop().expect("reset in neutral");
    assert!(!s.emergency_stopped() && !s.controller_stop_latched());
    let at_reset = frames[frames.len() - 1].pose;
    let from = frames.len();
    run(&mut s, 100, &mut frames);
    let drift = frames[from..]
        .iter()
        .map(|f| (f.pose[0] - at_reset[0]).hypot(f.pose[1] - at_reset[1]))
        .fold(0.0, f64::max);
    assert!(drift < 0.002, "the arm moved {drift} m after the reset");
    assert!(
        !frames[frames.len() - 1].safe_stop,
        "not restarted after 2 s"
    );
    assert!(!frames[frames.len() - 1].emergency_stop);
    // Then it drives again: 1 s up at 0.1 m/s.
    s.input(0.0, 1.0, 0.0).expect("valid");
    run(&mut s, 50, &mut frames);
    let dz = frames[frames.len() - 1].pose[1] - at_reset[1];
    assert!(dz > 0.07, "moved only {dz} m up after the reset");
    let _ = std::fs::remove_dir_all(&dir);
}
