//! The IK on the default machine of `arm-kinematics` (`scenarios/robot/dxr.ron`): the kinematics
//! contract, pseudo-inverse equivalence over the stroke box, the thesis's square with and without the
//! null-space objective, limits in closed loop, the tool frame, horizon re-solving and CLIK.

use arm_kinematics::Robot;
use ik_qp::{
    Binding, ControlMode, CylinderAreas, CylinderKinematics, HorizonMode, IkConfig, IkController,
    IkInput, IkQp, IkStep, LimitKind, TaskReference,
};
use nalgebra::{Vector3, Vector4};
use proptest::prelude::*;

fn areas() -> CylinderAreas {
    CylinderAreas::new(Vector4::repeat(1.963e-3), Vector4::repeat(1.348e-3)).expect("valid areas")
}

fn lengths_at(robot: &Robot, fraction: [f64; 4]) -> Vector4<f64> {
    let (min, max) = (robot.cylinder_min(), robot.cylinder_max());
    min + (max - min).component_mul(&Vector4::from(fraction))
}

/// Perfect plant: `L <- L + h (L_dot_ref + bias)`.
fn run(
    robot: &Robot,
    controller: &mut IkController,
    lengths: &mut Vector4<f64>,
    command: Vector3<f64>,
    bias: Vector4<f64>,
    steps: usize,
    mut each: impl FnMut(&IkStep, &Vector4<f64>),
) {
    let h = controller.config().interval;
    for _ in 0..steps {
        let step = controller
            .step(robot, &command, lengths)
            .expect("valid step");
        each(step, lengths);
        *lengths += (step.cylinder_velocity + bias) * h;
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// The kinematics this crate relies on: J_bar is d pose / d L (central differences).
    #[test]
    fn cylinder_jacobian_is_the_derivative_of_the_pose(fraction in proptest::array::uniform4(0.02f64..0.98)) {
        let robot = Robot::default_machine();
        let lengths = lengths_at(&robot, fraction);
        let (_, jacobian) = robot.pose_and_jacobian(&lengths).expect("inside the box");
        let step = 1e-6;
        for column in 0..4 {
            let mut plus = lengths;
            let mut minus = lengths;
            plus[column] += step;
            minus[column] -= step;
            let (pose_plus, _) = robot.pose_and_jacobian(&plus).expect("inside");
            let (pose_minus, _) = robot.pose_and_jacobian(&minus).expect("inside");
            let difference = (pose_plus - pose_minus) / (2.0 * step);
            prop_assert!((difference - jacobian.column(column)).norm() < 1e-5 * (1.0 + difference.norm()));
        }
    }

    /// Over the whole stroke box: without binding constraints and null-space term the QP returns
    /// J_bar^+ x_dot (nalgebra's SVD pseudo-inverse).
    #[test]
    fn pseudo_inverse_over_the_stroke_box(
        fraction in proptest::array::uniform4(0.0f64..1.0),
        velocity in proptest::array::uniform3(-0.05f64..0.05),
    ) {
        let robot = Robot::default_machine();
        let lengths = lengths_at(&robot, fraction);
        let (pose, jacobian) = robot.pose_and_jacobian(&lengths).expect("inside the box");
        let mut config = IkConfig::default();
        config.null_space.enabled = false;
        config.limits.cylinder_velocity_max = [10.0; 4];
        config.limits.cartesian_min = [-100.0; 3];
        config.limits.cartesian_max = [100.0; 3];
        // Stroke far away: this checks the objective, not the limits.
        let input = IkInput {
            cylinder_jacobian: jacobian,
            pose,
            lengths,
            cylinder_min: lengths - Vector4::repeat(1.0),
            cylinder_max: lengths + Vector4::repeat(1.0),
            task_velocity: Vector3::from(velocity),
            desired_lengths: lengths,
        };
        let solution = *IkQp::new(&config).expect("valid").solve(&input).expect("solves");
        let expected = jacobian.pseudo_inverse(1e-12).expect("pinv") * Vector3::from(velocity);
        prop_assert!(!solution.report.any_active());
        prop_assert!((solution.cylinder_velocity - expected).norm() < 1e-8 * (1.0 + expected.norm()));
    }

    /// Closed loop from random configurations under random commands up to twice the velocity
    /// limits, in every mode: the arm never leaves the stroke box, the references never exceed
    /// the cylinder velocity limit and the length targets stay inside the stroke.
    #[test]
    fn closed_loop_respects_the_stroke_box(
        fraction in proptest::array::uniform4(0.0f64..1.0),
        command in proptest::array::uniform3(-1.0f64..1.0),
        mode in prop_oneof![Just(ControlMode::AllTaskDof), Just(ControlMode::LinearPitchFree), Just(ControlMode::ToolFrame)],
    ) {
        let robot = Robot::default_machine();
        let start = lengths_at(&robot, fraction);
        let config = IkConfig { mode, ..IkConfig::default() };
        let limit = config.limits.cylinder_velocity_max;
        let mut controller = IkController::new(config, areas(), &robot, &start).expect("valid");
        let mut lengths = start;
        let (min, max) = (robot.cylinder_min(), robot.cylinder_max());
        for _ in 0..150 {
            let step = controller.step(&robot, &Vector3::from(command), &lengths).expect("valid");
            for i in 0..4 {
                prop_assert!(step.cylinder_velocity[i].abs() <= limit[i] + 1e-9);
                prop_assert!(step.length_targets.iter().all(|t| t[i] >= min[i] - 1e-9 && t[i] <= max[i] + 1e-9));
            }
            lengths += step.cylinder_velocity * 0.01;
            prop_assert!(robot.contains(&lengths, 1e-9), "left the stroke box: {}", lengths);
        }
    }
}

/// The thesis's square (section 4.2): 0.8 m side in XZ from the home pose (lower-left corner),
/// counter-clockwise, at 0.1 m/s, pitch held. Returns the largest deviation of each cylinder from
/// its initial length and the largest task error.
fn square(null_space: bool) -> (Vector4<f64>, f64) {
    let robot = Robot::default_machine();
    let start = robot.home_lengths();
    let mut config = IkConfig::default();
    config.null_space.enabled = null_space;
    let mut controller = IkController::new(config, areas(), &robot, &start).expect("valid");
    let mut lengths = start;
    let mut deviation = Vector4::<f64>::zeros();
    let mut max_error = 0.0f64;
    let speed = 0.1;
    for direction in [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)] {
        let command = Vector3::new(direction.0 * speed, direction.1 * speed, 0.0);
        run(
            &robot,
            &mut controller,
            &mut lengths,
            command,
            Vector4::zeros(),
            800,
            |step, now| {
                max_error = max_error.max(step.error.norm());
                deviation = deviation.sup(&(now - start).abs());
                assert!(!step.report.any_relaxed());
            },
        );
    }
    (deviation, max_error)
}

#[test]
fn square_with_the_null_space_objective_keeps_cylinders_1_and_2_near_their_start() {
    let (with, error_with) = square(true);
    let (without, error_without) = square(false);
    // Thesis Figures 4.20-4.21: with W = diag(100, 100, 1, 1) cylinders 1 and 2 move considerably
    // less; the task is tracked either way.
    assert!(
        with[0] < 0.8 * without[0] || with[1] < 0.8 * without[1],
        "with {with} without {without}"
    );
    assert!(
        with[0] + with[1] < without[0] + without[1],
        "with {with} without {without}"
    );
    assert!(
        error_with < 2e-3 && error_without < 2e-3,
        "errors {error_with} {error_without}"
    );
}

#[test]
fn tool_frame_x_is_along_the_tool_holder() {
    let robot = Robot::default_machine();
    let start = robot.home_lengths();
    let config = IkConfig {
        mode: ControlMode::ToolFrame,
        ..IkConfig::default()
    };
    let mut controller = IkController::new(config, areas(), &robot, &start).expect("valid");
    let step = controller
        .step(&robot, &Vector3::new(0.1, 0.0, 0.0), &start)
        .expect("valid");
    // The direction of link 4 (joint 4 to the tool point) from the drawn skeleton, independently of
    // the pitch formula.
    let joints = robot.joint_angles(&start).expect("inside");
    let skeleton = robot.skeleton(&joints).expect("closes");
    let axis = (skeleton.tool_point - skeleton.joints[3]).normalize();
    let moved = step.task_velocity.fixed_rows::<2>(0).into_owned();
    assert!(
        (moved - axis * 0.1).norm() < 1e-9,
        "moved {moved} axis {axis}"
    );
    assert!(step.task_velocity[2].abs() < 1e-9);
}

#[test]
fn resolving_the_horizon_tracks_a_turning_trajectory_better() {
    let robot = Robot::default_machine();
    let start = robot.home_lengths();
    let (pose, _) = robot.pose_and_jacobian(&start).expect("inside");
    let h = 0.01;
    // A pitch turn at 0.8 rad/s while moving forward and up: J_bar changes over the horizon.
    let rate = Vector3::new(0.15, 0.1, 0.8);
    let trajectory: Vec<TaskReference> = (0..=10)
        .map(|k| TaskReference {
            position: pose + rate * (k as f64 * h),
            velocity: rate,
        })
        .collect();
    let mut end_errors = Vec::new();
    let mut first_velocities = Vec::new();
    for horizon_mode in [HorizonMode::Integrate, HorizonMode::Resolve] {
        let mut config = IkConfig {
            horizon_mode,
            ..IkConfig::default()
        };
        config.limits.cylinder_velocity_max = [0.5; 4];
        config.limits.cartesian_velocity_max = [1.0; 3];
        let mut controller = IkController::new(config, areas(), &robot, &start).expect("valid");
        let step = controller
            .step_tracking(&robot, &trajectory, &start)
            .expect("valid");
        let (end, _) = robot
            .pose_and_jacobian(&step.length_targets[9])
            .expect("inside");
        end_errors.push((end - trajectory[10].position).norm());
        first_velocities.push(step.cylinder_velocity);
    }
    // The first step is the same solve in both modes.
    assert!((first_velocities[0] - first_velocities[1]).norm() < 1e-12);
    assert!(
        end_errors[1] < 0.5 * end_errors[0],
        "integrate {} resolve {}",
        end_errors[0],
        end_errors[1]
    );
}

#[test]
fn clik_rejects_a_gravity_like_sag_and_open_loop_drifts() {
    let robot = Robot::default_machine();
    let start = robot.home_lengths();
    // Cylinders creep as under load: boom and arm cylinders retract by 3 mm/s.
    let bias = Vector4::new(-0.003, -0.003, 0.001, 0.0);
    let final_error = |enabled: bool| {
        let mut config = IkConfig::default();
        config.clik.enabled = enabled;
        let mut controller = IkController::new(config, areas(), &robot, &start).expect("valid");
        let mut lengths = start;
        let command = Vector3::new(0.05, 0.0, 0.0);
        run(
            &robot,
            &mut controller,
            &mut lengths,
            command,
            bias,
            1000,
            |_, _| {},
        );
        let (pose, _) = robot.pose_and_jacobian(&lengths).expect("inside");
        if !enabled {
            // Open loop the reference is the plain integral of the command (no leash).
            let (start_pose, _) = robot.pose_and_jacobian(&start).expect("inside");
            let integral = start_pose + command * 10.0;
            assert!((controller.reference().position - integral).norm() < 1e-9);
        }
        controller.reference().position - pose
    };
    let closed = final_error(true);
    let open = final_error(false);
    // While moving, the sag seen in task space changes with J_bar, so a fraction of a millimetre
    // remains; open loop the tool sinks by centimetres.
    assert!(closed.norm() < 5e-4, "closed-loop error {closed}");
    assert!(
        open.norm() > 0.02 && open.norm() > 100.0 * closed.norm(),
        "open-loop error {open}"
    );
}

#[test]
fn pushing_down_into_the_floor_stops_at_the_cartesian_limit() {
    let robot = Robot::default_machine();
    let start = robot.home_lengths();
    let (pose, _) = robot.pose_and_jacobian(&start).expect("inside");
    let mut config = IkConfig::default();
    let floor = pose[1] - 0.1;
    config.limits.cartesian_min[1] = floor;
    let speed = config.limits.cartesian_velocity_max[1];
    let mut controller = IkController::new(config, areas(), &robot, &start).expect("valid");
    let mut lengths = start;
    let mut lowest = f64::INFINITY;
    let mut held = 0;
    run(
        &robot,
        &mut controller,
        &mut lengths,
        Vector3::new(0.0, -speed, 0.0),
        Vector4::zeros(),
        300,
        |step, now| {
            let (pose, _) = robot.pose_and_jacobian(now).expect("inside");
            lowest = lowest.min(pose[1]);
            if step.report.task[1] == Binding::Lower(LimitKind::Position) {
                held += 1;
            }
        },
    );
    assert!(
        lowest >= floor - 1e-4,
        "went down to {lowest}, floor {floor}"
    );
    assert!(held > 100, "held at the floor for {held} steps");
}

#[test]
fn a_measurement_outside_the_linkage_domain_is_an_error_with_the_safe_reference() {
    let robot = Robot::default_machine();
    let start = robot.home_lengths();
    // Accept anything as far as the stroke check goes, so the kinematics themselves must refuse.
    let config = IkConfig {
        stroke_tolerance: 10.0,
        ..IkConfig::default()
    };
    let mut controller = IkController::new(config, areas(), &robot, &start).expect("valid");
    let mut broken = start;
    broken[0] = 5.0; // no triangle closes with a 5 m cylinder 1
    let error = controller
        .step(&robot, &Vector3::zeros(), &broken)
        .expect_err("outside the linkage");
    assert!(matches!(error, ik_qp::Error::Kinematics { .. }), "{error}");
    assert!(!controller.output().valid);
    assert_eq!(controller.output().cylinder_velocity, Vector4::zeros());
}
