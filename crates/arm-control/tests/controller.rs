//! The controller against a stand-in machine (the first-order cylinders of eq 3.26): it moves
//! the tool as commanded, holds it on neutral, bridges a lost sample, stops safely and restarts,
//! falls back when its solver fails, and never sends anything but an admissible command,
//! whatever arrives.

mod common;

use arm_control::supervisor::{EventDetail, EventKind, Mode, StopReason};
use arm_control::{
    CartesianController, Controller, ControllerConfig, Measurement, OperatorCommand,
};
use nalgebra::Vector4;
use proptest::prelude::*;

use common::{H, StandIn, admissible, started};

fn pose(robot: &arm_control::arm_kinematics::Robot, machine: &StandIn) -> nalgebra::Vector3<f64> {
    robot
        .evaluate(&Vector4::from(machine.lengths))
        .expect("kinematics")
        .pose
}

#[test]
fn the_tool_moves_as_commanded_and_holds_on_neutral() {
    let (mut controller, mut machine, robot) = started();
    let start = pose(&robot, &machine);
    let command = OperatorCommand::new([0.05, -0.03, 0.0]);
    // 2 s of command, then 1 s of neutral.
    for k in 0..150 {
        let c = if k < 100 {
            command
        } else {
            OperatorCommand::NEUTRAL
        };
        let flows = *controller.step(k as f64 * H, &machine.measure(), &c);
        machine.run(&flows, H);
    }
    let moved = pose(&robot, &machine) - start;
    // Independent truth: the integral of the command, 0.1 m in x and -0.06 m in z.
    assert!((moved.x - 0.1).abs() < 2e-3, "x moved {}", moved.x);
    assert!((moved.y + 0.06).abs() < 2e-3, "z moved {}", moved.y);
    assert!(moved.z.abs() < 2e-3, "pitch moved {}", moved.z);
    // On neutral the valves close and the arm holds.
    let held = pose(&robot, &machine);
    for k in 150..200 {
        let flows = *controller.step(k as f64 * H, &machine.measure(), &OperatorCommand::NEUTRAL);
        machine.run(&flows, H);
    }
    assert!((pose(&robot, &machine) - held).norm() < 2e-4);
    assert!(
        controller
            .report()
            .flow_references
            .iter()
            .all(|u| u.abs() < 1e-6)
    );
    assert_eq!(controller.report().supervisor.mode, Mode::Normal);
}

#[test]
fn a_lost_sample_is_bridged_and_a_lost_sensor_stops_the_arm_until_neutral() {
    let (mut controller, mut machine, _) = started();
    let push = OperatorCommand::new([0.05, 0.0, 0.0]);
    let mut kinds = Vec::new();
    let mut stop_at = None;
    let mut resumed_at = None;
    for k in 0..150 {
        let t = k as f64 * H;
        let mut m = machine.measure();
        // One lost sample at 0.2 s; the sensor lost for 0.3 s from 1 s.
        if k == 10 || (50..65).contains(&k) {
            m.lengths[2] = f64::NAN;
        }
        // The operator lets go at 2 s.
        let c = if k < 100 {
            push
        } else {
            OperatorCommand::NEUTRAL
        };
        let flows = *controller.step(t, &m, &c);
        assert!(admissible(&controller, &flows.flows));
        for e in controller.events() {
            kinds.push(e.kind);
            if e.kind == EventKind::SafeStop {
                stop_at = Some(t);
                assert!(
                    matches!(
                        e.detail,
                        EventDetail::Stop(StopReason::NoPlausibleSample { cylinder: 2, .. })
                    ),
                    "{e}"
                );
            }
        }
        if controller.supervisor().is_stopped() {
            assert_eq!(flows.flows, [0.0; 4], "a safe stop sends zero flow");
        }
        if controller.report().resumed {
            resumed_at = Some(t);
        }
        machine.run(&flows, H);
    }
    assert_eq!(kinds.first(), Some(&EventKind::SensorNonFinite));
    // Bridged for 0.1 s (five samples), stopped at the sixth.
    let stop_at = stop_at.expect("a safe stop");
    assert!((stop_at - 1.1).abs() < 1e-9, "stopped at {stop_at}");
    // The sensor is back at 1.3 s; the restart waits for the neutral stick at 2 s.
    let resumed_at = resumed_at.expect("a restart");
    assert!((resumed_at - 2.0).abs() < 1e-9, "resumed at {resumed_at}");
    assert!(kinds.contains(&EventKind::Resumed));
}

#[test]
fn a_failing_solver_falls_back_then_stops_the_arm() {
    let (mut controller, mut machine, _) = started();
    let push = OperatorCommand::new([0.05, 0.0, 0.0]);
    for k in 0..20 {
        let flows = *controller.step(k as f64 * H, &machine.measure(), &push);
        machine.run(&flows, H);
    }
    // A 1 ns time limit and one iteration: no backend can solve (the default active set,
    // warm-started on a steady push, needs a single iteration, so the limit alone would not do).
    controller
        .set_solver_limits(Some(1e-9), Some(1))
        .expect("limits accepted");
    let mut failures = 0;
    let mut stop = None;
    for k in 20..40 {
        let flows = *controller.step(k as f64 * H, &machine.measure(), &push);
        assert!(admissible(&controller, &flows.flows));
        failures += usize::from(!controller.report().mpc_solved);
        for e in controller.events() {
            if e.kind == EventKind::SafeStop {
                stop = Some(e.detail);
            }
        }
        machine.run(&flows, H);
    }
    assert!(failures >= 5, "{failures} failures");
    assert!(
        matches!(
            stop,
            Some(EventDetail::Stop(StopReason::ControllerFailing { .. }))
        ),
        "{stop:?}"
    );
    assert!(controller.set_solver_limits(Some(-1.0), None).is_err());
}

#[test]
fn before_a_start_the_controller_sends_zero_flow_and_a_bad_start_is_refused() {
    let robot = arm_control::arm_kinematics::Robot::default_machine();
    let mut controller =
        CartesianController::new(common::config(), &robot, &common::hydraulics()).expect("built");
    let m = Measurement::lengths(robot.home_lengths().into());
    let flows = *controller.step(0.0, &m, &OperatorCommand::new([0.1, 0.0, 0.0]));
    assert_eq!(flows.flows, [0.0; 4]);
    let mut bad = m;
    bad.lengths[0] = f64::NAN;
    assert!(controller.reset(&bad).is_err());
    assert_eq!(
        controller.step(0.0, &m, &OperatorCommand::NEUTRAL).flows,
        [0.0; 4]
    );
    assert!(controller.reset(&m).is_ok());
}

#[test]
fn bad_settings_and_mismatched_machines_are_refused_with_the_field_named() {
    let robot = arm_control::arm_kinematics::Robot::default_machine();
    let hydraulics = common::hydraulics();
    let message = |config: ControllerConfig| {
        CartesianController::new(config, &robot, &hydraulics)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    let mut c = common::config();
    c.mpc.pump_flow_limit = f64::NAN;
    assert!(message(c).contains("mpc.pump_flow_limit"));
    let mut c = common::config();
    c.control_interval_s = 1e-300;
    assert!(message(c).contains("control_interval_s"));
    let mut c = common::config();
    c.mpc.horizon = 5;
    assert!(message(c).contains("ik.horizon"));
    let mut c = common::config();
    c.supervisor.recovery_s = -1.0;
    assert!(message(c).contains("supervisor.recovery_s"));
    let mut three = hydraulics.clone();
    three.actuators.pop();
    let e = CartesianController::new(common::config(), &robot, &three).expect_err("refused");
    assert!(e.to_string().contains("4 cylinders"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Whatever the sensors and the operator deliver, the valves get finite, admissible flows.
    #[test]
    fn every_command_is_admissible_whatever_arrives(
        samples in prop::collection::vec(
            (
                prop::array::uniform4(prop_oneof![
                    3 => Just(None),
                    1 => Just(Some(f64::NAN)),
                    1 => Just(Some(f64::INFINITY)),
                    1 => (-0.2f64..0.2).prop_map(Some),
                    1 => (-1e6f64..1e6).prop_map(Some),
                ]),
                prop::array::uniform3(prop_oneof![
                    3 => -0.3f64..0.3,
                    1 => Just(f64::NAN),
                    1 => -1e12f64..1e12,
                ]),
            ),
            1..60,
        )
    ) {
        let (mut controller, mut machine, _) = started();
        for (k, (offsets, velocity)) in samples.iter().enumerate() {
            let mut m = machine.measure();
            for i in 0..4 {
                if let Some(o) = offsets[i] {
                    m.lengths[i] += o;
                }
            }
            let flows = *controller.step(k as f64 * H, &m, &OperatorCommand::new(*velocity));
            prop_assert!(admissible(&controller, &flows.flows), "{:?}", flows);
            machine.run(&flows, H);
        }
    }
}

#[test]
fn a_horizon_too_large_for_the_mpc_is_refused_naming_the_scenario_field() {
    // Within MAX_HORIZON, but the MPC's memory estimate is above its default limit: refused
    // before anything is allocated, naming `mpc.horizon` (the MPC's own error says `horizon`).
    let mut config = common::config();
    config.mpc.horizon = 1000;
    config.ik.horizon = 1000;
    let robot = arm_control::arm_kinematics::Robot::default_machine();
    let Err(error) = CartesianController::new(config, &robot, &common::hydraulics()) else {
        panic!("a horizon of 1000 was accepted");
    };
    let text = error.to_string();
    assert!(
        text.contains("`mpc.horizon`") && text.contains("1000"),
        "{text}"
    );
}
