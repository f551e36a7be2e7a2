//! A control step of the unified task-space MPC allocates nothing either: counted by an instrumented global allocator over a few
//! hundred steps that go through every path (tracking, a lost sample, a rejected command, a
//! safe stop, the restart, a solver forced to fail). One test in its own binary, so no other
//! test allocates meanwhile.

mod common;

use std::alloc::System;

use arm_control::arm_kinematics::Robot;
use arm_control::{Controller, OperatorCommand, UnifiedController, UnifiedSettings};
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

#[test]
fn a_unified_control_step_allocates_nothing_on_any_path() {
    let robot = Robot::default_machine();
    let mut controller = UnifiedController::new(
        common::config(),
        UnifiedSettings::default(),
        &robot,
        &common::hydraulics(),
    )
    .expect("controller");
    let mut machine = common::StandIn::at(robot.home_lengths().into());
    controller.reset(&machine.measure()).expect("starts");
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
        assert!(
            common::admissible_flows(&controller, &flows.flows),
            "{flows:?}"
        );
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
}
