//! Property tests of the kinematic maps over the whole cylinder box of the default machine and of its
//! mirror image (every rotation sense flipped), against independent truth: central finite differences,
//! round trips, and the pin-to-pin distances of the drawn linkage geometry.

// A failed unwrap in a test is a failed test with its message.
#![allow(clippy::unwrap_used)]

use arm_kinematics::{Joint2Linkage, Robot, RobotDescription, RotationSense};
use nalgebra::{Matrix3x4, Matrix4, Vector3, Vector4};
use proptest::prelude::*;

const STEP: f64 = 1e-6;

fn flip(sense: RotationSense) -> RotationSense {
    match sense {
        RotationSense::Clockwise => RotationSense::CounterClockwise,
        RotationSense::CounterClockwise => RotationSense::Clockwise,
    }
}

/// The default machine mirrored in the XZ plane's horizontal: every linkage measured in the other
/// sense. The same cylinder lengths then give exactly the negated joint angles.
fn mirrored() -> Robot {
    let mut d: RobotDescription = Robot::default_machine().description().clone();
    let l = &mut d.linkages;
    l.joint1.sense = flip(l.joint1.sense);
    match &mut l.joint2 {
        Joint2Linkage::OnBoom(t) => t.sense = flip(t.sense),
        Joint2Linkage::OnBase(c) => {
            c.sense = flip(c.sense);
            c.a_angle = -c.a_angle;
        }
    }
    l.joint3.sense = flip(l.joint3.sense);
    l.joint4.sense = flip(l.joint4.sense);
    Robot::from_description(d).expect("the mirror image of a valid machine is valid")
}

fn robots() -> [Robot; 2] {
    [Robot::default_machine(), mirrored()]
}

/// A point of the cylinder box, extended by `outside` [m] beyond both stroke ends.
fn lengths_in_box(robot: &Robot, unit: [f64; 4], outside: f64) -> Vector4<f64> {
    let (low, high) = (robot.cylinder_min(), robot.cylinder_max());
    Vector4::from_fn(|i, _| low[i] - outside + unit[i] * (high[i] - low[i] + 2.0 * outside))
}

fn unit4() -> impl Strategy<Value = [f64; 4]> {
    [0.0..=1.0f64, 0.0..=1.0f64, 0.0..=1.0f64, 0.0..=1.0f64]
}

fn close(a: f64, b: f64, tolerance: f64) -> bool {
    (a - b).abs() <= tolerance * (1.0 + a.abs().max(b.abs()))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn xi_matches_finite_differences_of_the_joint_map(unit in unit4(), which in 0usize..2) {
        let robot = &robots()[which];
        // Half a millimetre outside the box too: noisy measurements must evaluate.
        let lengths = lengths_in_box(robot, unit, 5e-4);
        let xi = robot.xi(&lengths).unwrap();
        for k in 0..4 {
            let mut plus = lengths;
            let mut minus = lengths;
            plus[k] += STEP;
            minus[k] -= STEP;
            let column = (robot.joint_angles(&plus).unwrap() - robot.joint_angles(&minus).unwrap()) / (2.0 * STEP);
            for i in 0..4 {
                prop_assert!(close(xi[(i, k)], column[i], 1e-6), "xi[{i},{k}] = {} vs finite difference {}", xi[(i, k)], column[i]);
            }
        }
        let (joints, xi_again) = robot.joints_and_xi(&lengths).unwrap();
        prop_assert_eq!(joints, robot.joint_angles(&lengths).unwrap());
        prop_assert_eq!(xi_again, xi);
        // Structure: lower triangular with only the coupling entry off the diagonal.
        for i in 0..4 {
            for k in 0..4 {
                if i != k && !(i == 1 && k == 0) {
                    prop_assert_eq!(xi[(i, k)], 0.0);
                }
            }
        }
    }

    #[test]
    fn round_trip_lengths_to_joints_to_lengths(unit in unit4(), which in 0usize..2) {
        let robot = &robots()[which];
        let lengths = lengths_in_box(robot, unit, 5e-4);
        let joints = robot.joint_angles(&lengths).unwrap();
        let back = robot.cylinder_lengths(&joints).unwrap();
        prop_assert!((back - lengths).amax() < 1e-11, "L {lengths:?} -> q {joints:?} -> L {back:?}");
    }

    #[test]
    fn task_jacobian_matches_finite_differences(unit in unit4(), which in 0usize..2) {
        let robot = &robots()[which];
        let joints = robot.joint_angles(&lengths_in_box(robot, unit, 0.0)).unwrap();
        let jacobian = robot.task_jacobian(&joints);
        let geometric = robot.geometric_jacobian(&joints);
        let tip = |q: &Vector4<f64>| robot.frames(q)[4].fixed_view::<3, 1>(0, 3).into_owned();
        for k in 0..4 {
            let mut plus = joints;
            let mut minus = joints;
            plus[k] += STEP;
            minus[k] -= STEP;
            let column = (robot.task_pose(&plus) - robot.task_pose(&minus)) / (2.0 * STEP);
            let linear = (tip(&plus) - tip(&minus)) / (2.0 * STEP);
            for i in 0..3 {
                prop_assert!(close(jacobian[(i, k)], column[i], 1e-7), "J[{i},{k}] = {} vs {}", jacobian[(i, k)], column[i]);
                prop_assert!(close(geometric[(i, k)], linear[i], 1e-7), "J6[{i},{k}] = {} vs {}", geometric[(i, k)], linear[i]);
            }
            // Planar arm: every joint axis is the world y axis, so omega = (0, sum qdot, 0).
            prop_assert!(geometric[(3, k)].abs() < 1e-15 && geometric[(5, k)].abs() < 1e-15);
            prop_assert!((geometric[(4, k)] - 1.0).abs() < 1e-15);
        }
        // The pitch is the angle of link 4 below the forward horizontal.
        let frame = robot.frames(&joints)[4];
        let measured = (-frame[(2, 0)]).atan2(frame[(0, 0)]);
        let pitch = robot.task_pose(&joints).z;
        prop_assert!((measured - pitch).sin().abs() < 1e-12 && (measured - pitch).cos() > 0.0);
    }

    #[test]
    fn cylinder_jacobian_matches_finite_differences_of_the_composed_map(unit in unit4(), which in 0usize..2) {
        let robot = &robots()[which];
        let lengths = lengths_in_box(robot, unit, 5e-4);
        let state = robot.evaluate(&lengths).unwrap();
        let pose = |l: &Vector4<f64>| robot.task_pose(&robot.joint_angles(l).unwrap());
        let mut finite = Matrix3x4::zeros();
        for k in 0..4 {
            let mut plus = lengths;
            let mut minus = lengths;
            plus[k] += STEP;
            minus[k] -= STEP;
            finite.set_column(k, &((pose(&plus) - pose(&minus)) / (2.0 * STEP)));
        }
        for (a, b) in state.cylinder_jacobian.iter().zip(finite.iter()) {
            prop_assert!(close(*a, *b, 1e-6), "J_bar {} vs {}", a, b);
        }
        prop_assert!((state.cylinder_jacobian - state.jacobian * state.xi).amax() < 1e-14);
        prop_assert_eq!(state.pose, pose(&lengths));
    }

    #[test]
    fn xi_rate_matches_finite_differences_along_the_velocity(
        unit in unit4(),
        rates in [-0.3..0.3f64, -0.3..0.3f64, -0.3..0.3f64, -0.3..0.3f64],
        which in 0usize..2,
    ) {
        let robot = &robots()[which];
        let lengths = lengths_in_box(robot, unit, 0.0);
        let rates = Vector4::from_column_slice(&rates);
        let exact = robot.xi_rate(&lengths, &rates).unwrap();
        let h = 1e-5;
        let finite: Matrix4<f64> =
            (robot.xi(&(lengths + rates * h)).unwrap() - robot.xi(&(lengths - rates * h)).unwrap()) / (2.0 * h);
        for (a, b) in exact.iter().zip(finite.iter()) {
            prop_assert!((a - b).abs() < 1e-5 * (1.0 + b.abs()), "d(xi)/dt {} vs finite difference {}", a, b);
        }
    }

    #[test]
    fn drawn_pins_are_one_cylinder_length_apart(unit in unit4(), which in 0usize..2) {
        let robot = &robots()[which];
        let lengths = lengths_in_box(robot, unit, 0.0);
        let joints = robot.joint_angles(&lengths).unwrap();
        let skeleton = robot.skeleton(&joints).unwrap();
        for (i, (a, b)) in skeleton.cylinders.iter().enumerate() {
            prop_assert!(((a - b).norm() - lengths[i]).abs() < 1e-12, "cylinder {}: pins {} apart, L = {}", i + 1, (a - b).norm(), lengths[i]);
        }
        let t = &robot.description().linkages.joint4;
        let [pivot, rocker, pin] = skeleton.four_bar;
        prop_assert!(((rocker - pivot).norm() - t.g).abs() < 1e-12);
        prop_assert!(((pin - rocker).norm() - t.o).abs() < 1e-12);
        prop_assert!(((pin - skeleton.joints[3]).norm() - t.j).abs() < 1e-12);
        prop_assert!(((pivot - skeleton.joints[3]).norm() - t.f).abs() < 1e-12);
        let pose = robot.task_pose(&joints);
        prop_assert!((skeleton.tool_point - nalgebra::Vector2::new(pose.x, pose.y)).norm() < 1e-12);
    }

    #[test]
    fn the_mirror_image_negates_every_joint_angle(unit in unit4()) {
        let [robot, mirror] = robots();
        let lengths = lengths_in_box(&robot, unit, 0.0);
        let q = robot.joint_angles(&lengths).unwrap();
        let q_mirror = mirror.joint_angles(&lengths).unwrap();
        prop_assert!((q + q_mirror).amax() < 1e-12, "{q:?} vs {q_mirror:?}");
        prop_assert!((robot.xi(&lengths).unwrap() + mirror.xi(&lengths).unwrap()).amax() < 1e-10);
    }

    #[test]
    fn evaluation_far_from_the_box_is_an_error_or_finite_never_nan(
        lengths in [0.05..3.5f64, 0.05..3.5f64, 0.05..3.5f64, 0.05..3.5f64],
    ) {
        let robot = Robot::default_machine();
        let lengths = Vector4::from_column_slice(&lengths);
        if let Ok(state) = robot.evaluate(&lengths) {
            prop_assert!(state.joints.iter().chain(state.pose.iter()).chain(state.xi.iter()).chain(state.cylinder_jacobian.iter()).all(|v| v.is_finite()));
        }
        if let Ok(lengths) = robot.cylinder_lengths(&Vector4::from_column_slice(&[lengths[0] - 1.5, lengths[1] - 1.5, lengths[2] - 1.5, lengths[3] - 1.5])) {
            prop_assert!(lengths.iter().all(|v| v.is_finite() && *v > 0.0));
        }
    }
}

#[test]
fn task_pose_follows_the_sign_conventions() {
    let robot = Robot::default_machine();
    let base = robot.description().base;
    let reach: f64 = robot.link_lengths().sum();
    // All joints at zero: the arm is stretched horizontally forward at the height of joint 1.
    let pose = robot.task_pose(&Vector4::zeros());
    assert!((pose - Vector3::new(base.forward + reach, base.height, 0.0)).norm() < 1e-12);
    // A positive q_1 turns the boom downward (clockwise with x right, z up).
    let down = robot.task_pose(&Vector4::new(0.1, 0.0, 0.0, 0.0));
    assert!(down.y < base.height && down.z == 0.1);
    // Pitch is the sum of the joint angles.
    let q = Vector4::new(-0.5, 0.7, 0.2, -0.1);
    assert!((robot.task_pose(&q).z - q.sum()).abs() < 1e-15);
}

#[test]
fn extension_directions_follow_the_rotation_senses() {
    let robot = Robot::default_machine();
    let state = robot.evaluate(&robot.home_lengths()).unwrap();
    let l = &robot.description().linkages;
    // A triangle linkage measured counter-clockwise lifts its link when extended (dq/dL < 0).
    assert_eq!(state.xi[(0, 0)].signum(), l.joint1.sense.sign());
    assert_eq!(state.xi[(2, 2)].signum(), l.joint3.sense.sign());
    // The coupling entry exists for a base-mounted cylinder 2.
    assert!(matches!(l.joint2, Joint2Linkage::OnBase(_)));
    assert!(
        state.xi[(1, 0)].abs() > 0.1,
        "coupling dq2/dL1 = {}",
        state.xi[(1, 0)]
    );
}

/// Eq 3.41 as printed, for the thesis's coupling geometry (cylinder-2 base pin on the horizontal
/// through joint 1, eq 3.38's cos(-q_1)), with r_2 the boom length and its dq1/dL1 = +2 L_1 / S_1 of
/// eq 3.37. Both joints of that geometry extend counter-clockwise (eq 3.36), for which the true
/// dq1/dL1 is negative: the printed eq 3.41 carries eq 3.37's sign error and is the negative of the
/// true coupling entry, which the finite-difference tests above confirm for the implemented xi.
#[test]
fn eq_3_41_as_printed_is_the_coupling_entry_with_eq_3_37s_sign() {
    let mut description = Robot::default_machine().description().clone();
    let Joint2Linkage::OnBase(coupled) = &mut description.linkages.joint2 else {
        panic!("cylinder 2 is on the base")
    };
    coupled.a_angle = 0.0;
    let (a2, c2) = (coupled.a, coupled.c);
    let robot = Robot::from_description(description).unwrap();
    let j1 = robot.description().linkages.joint1;
    assert_eq!(j1.sense, RotationSense::CounterClockwise);
    let (b1, c1) = (j1.b, j1.c);
    let r2 = robot.link_lengths()[0];
    for unit in [
        [0.1, 0.2, 0.5, 0.5],
        [0.5, 0.5, 0.5, 0.5],
        [0.9, 0.7, 0.5, 0.5],
        [0.3, 0.95, 0.5, 0.5],
    ] {
        let lengths = lengths_in_box(&robot, unit, 0.0);
        let q1 = robot.joint_angles(&lengths).unwrap()[0];
        let (l1, l2) = (lengths[0], lengths[1]);
        let s1 = (4.0 * b1 * b1 * c1 * c1 - (-l1 * l1 + b1 * b1 + c1 * c1).powi(2)).sqrt();
        let b2_sq = a2 * a2 + r2 * r2 - 2.0 * a2 * r2 * q1.cos();
        let n = -l2 * l2 + a2 * a2 - 2.0 * q1.cos() * a2 * r2 + c2 * c2 + r2 * r2;
        let (sin, cos) = q1.sin_cos();
        let printed = (2.0 * l1 * a2 * cos / s1
            - 2.0 * l1 * a2 * a2 * r2 * sin * sin / (b2_sq * s1))
            / (b2_sq - a2 * a2 * sin * sin).sqrt()
            + (4.0 * l1 * a2 * r2 * sin / s1 - 2.0 * l1 * a2 * r2 * sin * n / (b2_sq * s1))
                / (4.0 * b2_sq * c2 * c2 - n * n).sqrt();
        let xi21 = robot.xi(&lengths).unwrap()[(1, 0)];
        assert!(
            (printed + xi21).abs() < 1e-9 * (1.0 + xi21.abs()),
            "eq 3.41 {printed} vs xi21 {xi21}"
        );
    }
}

/// Eq 3.47 as printed (with the corrected beta_1, beta_2 of eqs 3.44-3.45) is the tool entry for a
/// linkage measured clockwise, as the default machine's.
#[test]
fn eq_3_47_as_printed_is_the_tool_entry() {
    let robot = Robot::default_machine();
    let t = robot.description().linkages.joint4;
    assert_eq!(t.sense, RotationSense::Clockwise);
    for unit in [0.0, 0.3, 0.6, 1.0] {
        let lengths = lengths_in_box(&robot, [0.5, 0.5, 0.5, unit], 0.0);
        let l4 = lengths[3];
        let alpha_b = ((t.b * t.b + t.c * t.c - l4 * l4) / (2.0 * t.b * t.c)).acos();
        let theta1 = std::f64::consts::PI - t.alpha_a - alpha_b - t.alpha_c;
        let delta = (t.f * t.f + t.g * t.g - 2.0 * t.f * t.g * theta1.cos()).sqrt();
        let beta1 = ((t.g * t.g - t.f * t.f - delta * delta) / (-2.0 * delta * t.f)).acos();
        let beta2 = ((t.o * t.o - t.j * t.j - delta * delta) / (-2.0 * delta * t.j)).acos();
        let printed = -1.0 / (delta * delta)
            * ((t.f * beta1.cos() - delta) / (t.f * beta1.sin())
                + (t.j * beta2.cos() - delta) / (t.j * beta2.sin()))
            * (t.f * t.g * theta1.sin() * l4 / (t.b * t.c * alpha_b.sin()));
        let xi44 = robot.xi(&lengths).unwrap()[(3, 3)];
        assert!(
            (printed - xi44).abs() < 1e-9 * (1.0 + xi44.abs()),
            "eq 3.47 {printed} vs xi44 {xi44}"
        );
    }
}
