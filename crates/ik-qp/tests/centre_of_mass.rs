//! The centre-of-mass null-space objective on the default machine: it changes the cylinder
//! velocities only inside the null space of J_bar (the task velocity is that of the IK without
//! a secondary objective), and with the operator's sticks at rest it moves the machine's centre
//! of mass towards the middle of the support polygon while the tool stands still, so the
//! tipping margin grows.

use arm_kinematics::Robot;
use ik_qp::{CylinderAreas, CylinderKinematics, IkConfig, IkController, NullSpaceObjective};
use nalgebra::{Vector3, Vector4};

fn areas() -> CylinderAreas {
    CylinderAreas::new(Vector4::repeat(1.963e-3), Vector4::repeat(1.348e-3)).expect("valid areas")
}

fn config(objective: Option<NullSpaceObjective>) -> IkConfig {
    let mut config = IkConfig {
        interval: 0.02,
        ..IkConfig::default()
    };
    config.limits.cartesian_min = [-100.0; 3];
    config.limits.cartesian_max = [100.0; 3];
    match objective {
        Some(objective) => {
            config.null_space.objective = objective;
            config.null_space.weights = [1.0; 4];
            config.null_space.gain = 0.2;
        }
        None => config.null_space.enabled = false,
    }
    config
}

/// Configurations inside the stroke box: home and fractions of the box around it.
fn configurations(robot: &Robot) -> Vec<Vector4<f64>> {
    let (min, max) = (robot.cylinder_min(), robot.cylinder_max());
    let mut list = vec![robot.home_lengths()];
    for fraction in [
        [0.3, 0.4, 0.5, 0.5],
        [0.6, 0.5, 0.4, 0.3],
        [0.5, 0.7, 0.3, 0.6],
    ] {
        list.push(min + (max - min).component_mul(&Vector4::from(fraction)));
    }
    list
}

#[test]
fn the_objective_leaves_the_task_velocity_unchanged() {
    let robot = Robot::default_machine();
    let objective = NullSpaceObjective::CentreOfMass { payload_kg: 150.0 };
    let mut moved = 0;
    for lengths in configurations(&robot) {
        for command in [
            Vector3::new(0.1, 0.0, 0.0),
            Vector3::new(0.0, -0.1, 0.0),
            Vector3::new(0.05, 0.05, 0.1),
        ] {
            let mut with = IkController::new(config(Some(objective)), areas(), &robot, &lengths)
                .expect("valid");
            let mut without =
                IkController::new(config(None), areas(), &robot, &lengths).expect("valid");
            let a = with
                .step(&robot, &command, &lengths)
                .expect("step")
                .cylinder_velocity;
            let b = without
                .step(&robot, &command, &lengths)
                .expect("step")
                .cylinder_velocity;
            let (_, jacobian) = robot.pose_and_jacobian(&lengths).expect("inside");
            // Both realise the command (the reference starts at the pose: no CLIK term).
            assert!(
                (jacobian * a - command).norm() < 1e-9,
                "{lengths:?}: {:?}",
                jacobian * a
            );
            assert!((jacobian * b - command).norm() < 1e-9);
            // What the objective adds lies in the null space of J_bar, and is not nothing.
            let added = a - b;
            assert!(
                (jacobian * added).norm() < 1e-9 * (1.0 + added.norm()),
                "{:?}",
                jacobian * added
            );
            moved += usize::from(added.norm() > 1e-4);
            // It descends (x_com - x_c)^2: d x_com/dt has the sign that brings x_com to x_c.
            let balance = robot.balance(&lengths, 150.0).expect("balance");
            let rate = balance.gradient.dot(&added);
            assert!(
                rate * (balance.centre_of_mass[0] - balance.central_x) < 0.0,
                "{lengths:?}: d x_com/dt {rate}, x_com - x_c {}",
                balance.centre_of_mass[0] - balance.central_x
            );
        }
    }
    assert_eq!(moved, 12, "the objective moved the cylinders in every case");
}

#[test]
fn at_rest_the_objective_brings_the_centre_of_mass_in_and_the_tool_stays() {
    let robot = Robot::default_machine();
    let payload = 150.0;
    let objective = NullSpaceObjective::CentreOfMass {
        payload_kg: payload,
    };
    let start = robot.home_lengths();
    let mut controller =
        IkController::new(config(Some(objective)), areas(), &robot, &start).expect("valid");
    let h = controller.config().interval;
    let mut lengths = start;
    let (pose0, _) = robot.pose_and_jacobian(&start).expect("inside");
    let first = robot.balance(&start, payload).expect("balance");
    let mut previous = (first.centre_of_mass[0] - first.central_x).abs();
    for _ in 0..250 {
        let step = controller
            .step(&robot, &Vector3::zeros(), &lengths)
            .expect("step");
        lengths += step.cylinder_velocity * h;
        let b = robot.balance(&lengths, payload).expect("balance");
        let distance = (b.centre_of_mass[0] - b.central_x).abs();
        assert!(distance <= previous + 1e-12, "{distance} after {previous}");
        previous = distance;
    }
    let (pose, _) = robot.pose_and_jacobian(&lengths).expect("inside");
    let last = robot.balance(&lengths, payload).expect("balance");
    assert!(
        (pose - pose0).norm() < 1e-3,
        "the tool moved by {:?}",
        pose - pose0
    );
    assert!(
        last.margin > first.margin + 1e-3,
        "margin {} m -> {} m",
        first.margin,
        last.margin
    );
}
