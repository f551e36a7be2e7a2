//! A control step allocates nothing: counted by an instrumented global allocator over a few
//! hundred steps that go through every path (tracking, a lost sample, a rejected command, a
//! safe stop, the restart, a solver forced to fail). One test in its own binary, so no other
//! test allocates meanwhile.

mod common;

use std::alloc::System;

use arm_control::path::{TaskPath, Waypoint};
use arm_control::shaping::CommandShaping;
use arm_control::{Controller, OperatorCommand};
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

#[test]
fn a_control_step_allocates_nothing_on_any_path() {
    let (mut controller, mut machine, _) = common::started();
    let push = OperatorCommand::new([0.05, 0.02, 0.0]);
    // Warm up (the first solve and the first events touch nothing new, but be fair).
    for k in 0..10 {
        let flows = *controller.step(k as f64 * common::H, &machine.measure(), &push);
        machine.run(&flows, common::H);
    }
    let region = Region::new(GLOBAL);
    let mut stopped = false;
    let mut resumed = false;
    let mut failed = false;
    for k in 10..400 {
        let t = k as f64 * common::H;
        // A solver that cannot finish in time for 0.2 s (its fallback goes out), then restored;
        // changing the limits of the live solver allocates nothing either.
        if k == 200 {
            controller
                .set_solver_limits(Some(1e-9), Some(1))
                .expect("valid limits");
        }
        if k == 210 {
            controller
                .set_solver_limits(None, None)
                .expect("valid limits");
        }
        let mut measurement = machine.measure();
        // A sensor that fails for 0.3 s: bridged, then a safe stop, then a restart in neutral.
        if (60..75).contains(&k) {
            measurement.lengths[1] = f64::NAN;
        }
        let command = match k {
            20 => OperatorCommand::new([f64::NAN, 1e9, 0.0]),
            75..=120 => OperatorCommand::NEUTRAL,
            _ => push,
        };
        let flows = *controller.step(t, &measurement, &command);
        assert!(common::admissible(&controller, &flows.flows), "{flows:?}");
        stopped |= controller.supervisor().is_stopped();
        resumed |= controller.report().resumed;
        failed |= !controller.report().mpc_solved;
        machine.run(&flows, common::H);
    }
    let change = region.change();
    assert!(
        stopped && resumed && failed,
        "the run went through a stop, a restart and a failed solve: {stopped} {resumed} {failed}"
    );
    assert_eq!(
        (change.allocations, change.reallocations),
        (0, 0),
        "{change:?}"
    );

    // A predefined path: its references over the horizon go into buffers made at start.
    let mut config = common::config();
    config.path = Some(TaskPath {
        hold_start_s: 0.1,
        waypoints: vec![
            Waypoint {
                offset: [0.05, 0.03, 0.05],
                speed_m_s: 0.1,
                pitch_rate_rad_s: 0.2,
                hold_s: 0.2,
            };
            2
        ],
        acceleration_m_s2: 0.5,
        pitch_acceleration_rad_s2: 1.0,
    });
    let (mut controller, mut machine, _) = common::started_with(config);
    let region = Region::new(GLOBAL);
    let mut moved = 0.0f64;
    for k in 0..150 {
        let flows = *controller.step(
            k as f64 * common::H,
            &machine.measure(),
            &OperatorCommand::NEUTRAL,
        );
        assert!(common::admissible(&controller, &flows.flows), "{flows:?}");
        moved = moved.max(flows.flows.iter().map(|u| u.abs()).sum());
        machine.run(&flows, common::H);
    }
    let change = region.change();
    assert!(
        moved > 0.0,
        "the path moved the arm with the joystick neutral"
    );
    assert_eq!(
        (change.allocations, change.reallocations),
        (0, 0),
        "{change:?}"
    );

    // The operator look-ahead: the shaper's history and horizon are made at start too.
    let mut config = common::config();
    config.shaping = CommandShaping {
        delay_s: 0.06,
        smoothing_windows_s: vec![0.1, 0.04],
    };
    let (mut controller, mut machine, _) = common::started_with(config);
    let region = Region::new(GLOBAL);
    for k in 0..150 {
        let command = if k < 100 {
            push
        } else {
            OperatorCommand::NEUTRAL
        };
        let flows = *controller.step(k as f64 * common::H, &machine.measure(), &command);
        assert!(common::admissible(&controller, &flows.flows), "{flows:?}");
        machine.run(&flows, common::H);
    }
    let change = region.change();
    assert_eq!(
        (change.allocations, change.reallocations),
        (0, 0),
        "{change:?}"
    );
}
