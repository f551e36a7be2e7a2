//! Virtual walls replaced at run time (`Supervised::set_walls`, what the operator station's
//! "wall at tool" uses) against the stand-in machine of eq 3.26: a wall set ahead of a tool
//! that drives toward it stops the tool at the IK's margin without a safe stop, and the
//! controller keeps its state through the change (no restart, the motion goes on until the
//! wall's damper slows it); clearing the walls frees the tool again; walls the settings refuse
//! leave the walls as they were.

mod common;

use arm_control::arm_kinematics::Robot;
use arm_control::supervisor::Mode;
use arm_control::worksite::{MAX_WALLS, Wall, clearance};
use arm_control::{CartesianController, Controller, OperatorCommand};
use nalgebra::Vector4;

use common::{H, StandIn, started};

/// Steps the loop `steps` intervals with `command` from interval `*k` on; returns the tool's
/// x after each and the smallest clearance of the arm from `walls` (the truth: the stand-in's
/// lengths).
fn drive(
    loop_: (&mut CartesianController, &mut StandIn, &Robot),
    k: &mut usize,
    steps: usize,
    command: &OperatorCommand,
    walls: &[Wall],
) -> (Vec<f64>, f64) {
    let (controller, machine, robot) = loop_;
    let mut xs = Vec::with_capacity(steps);
    let mut nearest = f64::INFINITY;
    for _ in 0..steps {
        let flows = *controller.step(*k as f64 * H, &machine.measure(), command);
        machine.run(&flows, H);
        *k += 1;
        let lengths = Vector4::from(machine.lengths);
        xs.push(robot.evaluate(&lengths).expect("kinematics").pose.x);
        if let Some((d, _)) = clearance(walls, robot, &lengths) {
            nearest = nearest.min(d);
        }
        assert!(!controller.report().resumed, "restarted at interval {k}");
        assert_eq!(controller.report().supervisor.mode, Mode::Normal);
    }
    (xs, nearest)
}

#[test]
fn a_wall_set_while_driving_stops_the_tool_at_its_margin_and_clearing_it_frees_the_tool() {
    let (mut controller, mut machine, robot) = started();
    let right = OperatorCommand::new([0.1, 0.0, 0.0]);
    let mut k = 0;
    // 1 s at full speed toward +x: the tool runs at 0.1 m/s.
    let (xs, _) = drive(
        (&mut controller, &mut machine, &robot),
        &mut k,
        50,
        &right,
        &[],
    );
    let x0 = xs[xs.len() - 1];
    // A wall 70 mm ahead: its damper allows (70 - 20) mm / 0.4 s = 0.125 m/s there, more than
    // the tool's speed, so it brakes the tool only as it comes closer.
    let wall_x = x0 + 0.07;
    let wall = Wall::HalfPlane {
        point: [wall_x, 0.0],
        normal: [-1.0, 0.0],
    };
    controller.set_walls(vec![wall.clone()]).expect("walls");
    assert_eq!(controller.config().worksite.walls, vec![wall.clone()]);
    let (xs, nearest) = drive(
        (&mut controller, &mut machine, &robot),
        &mut k,
        200,
        &right,
        std::slice::from_ref(&wall),
    );
    // The state is kept: the tool goes on at its speed in the first 0.1 s (no restart at rest).
    assert!(xs[4] - x0 > 0.008, "moved {} m in 0.1 s", xs[4] - x0);
    // Stopped at the IK's 20 mm margin (within the stand-in's lag), nothing past the wall.
    let last = xs[xs.len() - 1];
    println!(
        "closest {:.1} mm, at rest {:.1} mm off the wall",
        nearest * 1e3,
        (wall_x - last) * 1e3
    );
    assert!(nearest > 0.0, "the arm went {} m past the wall", -nearest);
    assert!(
        (wall_x - last - 0.02).abs() < 0.005,
        "the tool stopped {} m off the wall",
        wall_x - last
    );
    assert!(
        (xs[xs.len() - 1] - xs[xs.len() - 26]).abs() < 1e-3,
        "not at rest"
    );
    // Cleared: the same command takes the tool past where the wall was.
    controller.set_walls(Vec::new()).expect("no walls");
    let (xs, _) = drive(
        (&mut controller, &mut machine, &robot),
        &mut k,
        50,
        &right,
        &[],
    );
    assert!(
        xs[xs.len() - 1] > wall_x + 0.02,
        "the tool reached only {} m past the old wall",
        xs[xs.len() - 1] - wall_x
    );
}

#[test]
fn walls_the_settings_refuse_leave_the_walls_unchanged() {
    let (mut controller, _, _) = started();
    let ground = Wall::HalfPlane {
        point: [0.0, 0.0],
        normal: [0.0, 1.0],
    };
    controller.set_walls(vec![ground.clone()]).expect("ground");
    let e = controller
        .set_walls(vec![ground.clone(); MAX_WALLS + 1])
        .expect_err("too many")
        .to_string();
    assert!(e.contains("worksite.walls") && e.contains("17"), "{e}");
    let flat = Wall::HalfPlane {
        point: [1.0, 0.0],
        normal: [0.0, 0.0],
    };
    let e = controller
        .set_walls(vec![ground.clone(), flat])
        .expect_err("no normal")
        .to_string();
    assert!(e.contains("worksite.walls[1].normal"), "{e}");
    assert_eq!(controller.config().worksite.walls, vec![ground]);
}
