//! The reachable-set sampling and the position-level inverse kinematics, including the suggested
//! square of the default machine.

// A failed unwrap in a test is a failed test with its message.
#![allow(clippy::unwrap_used)]

use arm_kinematics::workspace::{SolveOptions, sample_box, solve_pose, trace_square};
use arm_kinematics::{Error, Robot};
use nalgebra::{Vector3, Vector4};
use proptest::prelude::*;

#[test]
fn sampling_covers_the_box_with_finite_poses() {
    let robot = Robot::default_machine();
    let samples = sample_box(&robot, 4).unwrap();
    assert_eq!(samples.len(), 256);
    assert_eq!(samples[0].lengths, robot.cylinder_min());
    assert_eq!(samples[255].lengths, robot.cylinder_max());
    for s in &samples {
        assert!(s.pose.iter().all(|v| v.is_finite()));
        assert_eq!(s.pose, robot.task_pose(&s.joints));
    }
    // A DXR-class envelope: the tool reaches beyond 4.5 m forward and above 4 m.
    let x_max = samples
        .iter()
        .map(|s| s.pose.x)
        .fold(f64::NEG_INFINITY, f64::max);
    let z_max = samples
        .iter()
        .map(|s| s.pose.y)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(x_max > 4.5 && z_max > 4.0, "x_max {x_max}, z_max {z_max}");
    assert!(matches!(sample_box(&robot, 1), Err(Error::Invalid { .. })));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    #[test]
    fn solve_pose_recovers_a_reachable_pose(unit in [0.05..0.95f64, 0.05..0.95f64, 0.05..0.95f64, 0.05..0.95f64]) {
        let robot = Robot::default_machine();
        let (low, high) = (robot.cylinder_min(), robot.cylinder_max());
        let truth = Vector4::from_fn(|i, _| low[i] + unit[i] * (high[i] - low[i]));
        let target = robot.task_pose(&robot.joint_angles(&truth).unwrap());
        // Start from a nearby configuration (the redundant direction may end elsewhere).
        let start = truth + Vector4::new(0.02, -0.02, 0.015, -0.01);
        let start = Vector4::from_fn(|i, _| start[i].clamp(low[i], high[i]));
        if let Ok(found) = solve_pose(&robot, &target, &start, &start, &SolveOptions::default()) {
            let reached = robot.task_pose(&robot.joint_angles(&found).unwrap());
            prop_assert!((reached - target).norm() < 1e-9);
            prop_assert!(robot.contains(&found, 0.0));
        } else {
            // The only admissible failure: the null-space drift left the box near a stroke end.
            prop_assert!(unit.iter().any(|u| !(0.1..=0.9).contains(u)));
        }
    }
}

#[test]
fn unreachable_targets_are_errors() {
    let robot = Robot::default_machine();
    let home = robot.home_lengths();
    let far = Vector3::new(8.0, 0.0, 0.0);
    assert!(matches!(
        solve_pose(&robot, &far, &home, &home, &SolveOptions::default()),
        Err(Error::NoConvergence { .. } | Error::OutsideStroke { .. })
    ));
    let bad = SolveOptions {
        weights: Vector4::new(1.0, 0.0, 1.0, 1.0),
        ..SolveOptions::default()
    };
    assert!(matches!(
        solve_pose(&robot, &far, &home, &home, &bad),
        Err(Error::Invalid { .. })
    ));
}

/// The main simulation drives a square in XZ at constant pitch from the home pose (lower-left
/// corner, counter-clockwise). With the thesis's null-space weights (cylinders 1 and 2 penalised a
/// hundred times more) every cylinder keeps a margin from its stroke ends along the whole square.
#[test]
fn the_suggested_square_is_reachable_with_margin() {
    let robot = Robot::default_machine();
    let home = robot.home_lengths();
    let options = SolveOptions {
        weights: Vector4::new(100.0, 100.0, 1.0, 1.0),
        ..SolveOptions::default()
    };
    let trace = trace_square(&robot, &home, 0.8, 50, &options).unwrap();
    assert_eq!(trace.poses.len(), 201);
    assert!(
        trace.min_margin.min() > 0.04,
        "smallest stroke margins along the square {:?} m",
        trace.min_margin
    );
    for (pose, lengths) in trace.poses.iter().zip(&trace.lengths) {
        let reached = robot.task_pose(&robot.joint_angles(lengths).unwrap());
        assert!((reached - pose).norm() < 1e-9);
    }
    let (first, last) = (trace.poses[0], trace.poses[200]);
    assert!((first - last).norm() < 1e-12);
    // Counter-clockwise: first along +x, then +z.
    assert!(
        trace.poses[50].x > first.x + 0.79 && (trace.poses[100].y - first.y - 0.8).abs() < 1e-12
    );
    assert!(trace_square(&robot, &home, -1.0, 10, &options).is_err());
    // A square far too large leaves the reachable set.
    assert!(trace_square(&robot, &home, 3.0, 10, &options).is_err());
}
