//! The machine's balance against hand calculations: the centre of mass of chassis, links, tool
//! and payload from the joint angles by plain trigonometry, its derivative in L against central
//! differences, the margin of points whose distance to a rectangle's edge is obvious, and the
//! chassis fields of the robot file (defaults for files without them, bad values named).

// A failed unwrap in a test is a failed test with its message.
#![allow(clippy::unwrap_used)]

use arm_kinematics::balance::{chord_middle, polygon_margin};
use arm_kinematics::nalgebra::Vector4;
use arm_kinematics::{Error, Robot};

/// The default machine with every centre of mass on its link's line (across = 0), so that the
/// hand calculation needs only the links' directions.
fn on_line_machine() -> Robot {
    let mut d = Robot::default_machine().description().clone();
    for link in &mut d.links {
        link.center_of_mass.across = 0.0;
    }
    d.tool.center_of_mass.across = 0.0;
    Robot::from_description(d).unwrap()
}

#[test]
fn the_centre_of_mass_is_the_mass_weighted_mean_of_the_bodies_by_hand() {
    let robot = on_line_machine();
    let d = robot.description().clone();
    let payload = 80.0;
    let lengths = robot.home_lengths();
    let q = robot.joint_angles(&lengths).unwrap();
    // Link i points at theta_i = q_1 + ... + q_i below the forward horizontal: a point at a
    // along link i lies at x = forward + sum_{j<i} r_j cos theta_j + a cos theta_i.
    let mut theta = 0.0;
    let mut joint_x = d.base.forward;
    let mut joint_z = d.base.height;
    let mut moment_x = d.chassis.mass * d.chassis.center_of_mass[0];
    let mut moment_z = d.chassis.mass * d.chassis.center_of_mass[2];
    let mut mass = d.chassis.mass;
    for (i, link) in d.links.iter().enumerate() {
        theta += q[i];
        let along = link.center_of_mass.along;
        moment_x += link.mass * (joint_x + along * theta.cos());
        moment_z += link.mass * (joint_z - along * theta.sin());
        mass += link.mass;
        if i == 3 {
            let tool = d.tool.mass + payload;
            let along = d.tool.center_of_mass.along;
            moment_x += tool * (joint_x + along * theta.cos());
            moment_z += tool * (joint_z - along * theta.sin());
            mass += tool;
        }
        joint_x += link.length * theta.cos();
        joint_z -= link.length * theta.sin();
    }
    let b = robot.balance(&lengths, payload).unwrap();
    assert!(
        (b.total_mass - mass).abs() < 1e-9,
        "{} vs {mass}",
        b.total_mass
    );
    assert!(
        (b.centre_of_mass[0] - moment_x / mass).abs() < 1e-9,
        "{b:?}"
    );
    assert!(
        (b.centre_of_mass[2] - moment_z / mass).abs() < 1e-9,
        "{b:?}"
    );
    assert!(b.centre_of_mass[1].abs() < 1e-12, "{b:?}");
    // dxr.ron's outriggers: x from -1.0 to 0.9 m, y +-0.8 m; the front edge is the nearest.
    let x = moment_x / mass;
    assert!(x > 0.0 && x < 0.9, "{x}");
    assert!((b.margin - (0.9 - x).min(0.8)).abs() < 1e-12, "{b:?}");
    assert!((b.central_x - (-0.05)).abs() < 1e-12, "{b:?}");
}

#[test]
fn the_gradient_of_the_centre_of_mass_matches_central_differences() {
    let robot = Robot::default_machine();
    let home = robot.home_lengths();
    let b = robot.balance(&home, 120.0).unwrap();
    let step = 1e-6;
    for i in 0..4 {
        let mut up = home;
        let mut down = home;
        up[i] += step;
        down[i] -= step;
        let fd = (robot.balance(&up, 120.0).unwrap().centre_of_mass[0]
            - robot.balance(&down, 120.0).unwrap().centre_of_mass[0])
            / (2.0 * step);
        assert!(
            (fd - b.gradient[i]).abs() < 1e-6 * (1.0 + fd.abs()),
            "cylinder {}: {fd} vs {}",
            i + 1,
            b.gradient[i]
        );
    }
    // The null space has something to move: the centre of mass depends on the lengths.
    assert!(b.gradient.norm() > 1e-3, "{b:?}");
}

#[test]
fn the_margin_is_the_distance_to_the_nearest_edge_in_either_sense() {
    let ccw = [[-1.0, -0.8], [0.9, -0.8], [0.9, 0.8], [-1.0, 0.8]];
    let mut cw = ccw;
    cw.reverse();
    for polygon in [&ccw[..], &cw[..]] {
        assert!((polygon_margin(polygon, [0.5, 0.0]) - 0.4).abs() < 1e-12);
        assert!((polygon_margin(polygon, [0.5, 0.7]) - 0.1).abs() < 1e-12);
        assert!((polygon_margin(polygon, [1.0, 0.0]) + 0.1).abs() < 1e-12);
        assert!((polygon_margin(polygon, [-0.05, 0.0]) - 0.8).abs() < 1e-12);
        assert!((chord_middle(polygon, 0.3) + 0.05).abs() < 1e-12);
    }
    // A triangle: the chord at y = 0.5 of (0,0), (2,0), (0,1) runs from x = 0 to 1.
    let triangle = [[0.0, 0.0], [2.0, 0.0], [0.0, 1.0]];
    assert!((chord_middle(&triangle, 0.5) - 0.5).abs() < 1e-12);
    // Distance of (0.5, 0.25) to the hypotenuse x + 2y = 2: (2 - 1) / sqrt(5).
    let expected = (0.25f64).min(1.0 / 5f64.sqrt());
    assert!((polygon_margin(&triangle, [0.5, 0.25]) - expected).abs() < 1e-12);
}

#[test]
fn the_chassis_has_defaults_and_its_bad_values_are_named() {
    let text = arm_kinematics::DEFAULT_MACHINE_RON;
    let start = text.find("    chassis: (").unwrap();
    let end = start + text[start..].find("    ),\n").unwrap() + "    ),\n".len();
    let without = format!("{}{}", &text[..start], &text[end..]);
    let old = Robot::from_ron_str(&without).unwrap();
    assert_eq!(
        old.description().chassis,
        Robot::default_machine().description().chassis
    );
    let invalid = |from: &str, to: &str| match Robot::from_ron_str(&text.replacen(from, to, 1)) {
        Err(Error::Invalid { field, .. }) => field,
        other => panic!("{from} -> {to}: {other:?}"),
    };
    assert_eq!(invalid("mass: 1200.0", "mass: -1.0"), "chassis.mass");
    assert_eq!(
        invalid("(0.9, 0.8), (-1.0, 0.8)]", "(-1.0, 0.8), (0.9, 0.8)]"),
        "chassis.support_polygon[2]"
    );
    assert_eq!(
        invalid("[(-1.0, -0.8), (0.9, -0.8), ", "["),
        "chassis.support_polygon"
    );
    let robot = Robot::default_machine();
    assert!(matches!(
        robot.balance(&robot.home_lengths(), f64::NAN),
        Err(Error::NonFinite { .. })
    ));
    assert!(matches!(
        robot.balance(&robot.home_lengths(), -1.0),
        Err(Error::Invalid { .. })
    ));
}

/// The potential energy sum_b m_b g z_b of the arm's bodies at `lengths`, plus `payload` at
/// `along` metres along the tool from joint 4, by the DH frames.
fn potential(robot: &Robot, lengths: &Vector4<f64>, payload: f64, along: f64) -> f64 {
    let q = robot.joint_angles(lengths).unwrap();
    let frames = robot.frames(&q);
    let mut v = 0.0;
    for b in robot.rigid_bodies() {
        v += b.mass * robot.gravity() * Robot::body_point(&frames, b.link, &b.center_of_mass).z;
    }
    let offset = arm_kinematics::CenterOfMass { along, across: 0.0 };
    v + payload * robot.gravity() * Robot::body_point(&frames, 4, &offset).z
}

fn central_gradient(f: impl Fn(&Vector4<f64>) -> f64, at: &Vector4<f64>) -> Vector4<f64> {
    let step = 1e-6;
    Vector4::from_fn(|i, _| {
        let mut plus = *at;
        let mut minus = *at;
        plus[i] += step;
        minus[i] -= step;
        (f(&plus) - f(&minus)) / (2.0 * step)
    })
}

#[test]
fn gravity_cylinder_forces_are_the_gradient_of_the_potential_energy() {
    let robot = Robot::default_machine();
    for lengths in [
        robot.home_lengths(),
        Vector4::new(0.9, 1.6, 0.9, 0.8),
        Vector4::new(1.2, 1.5, 1.0, 0.7),
    ] {
        let ours = robot.gravity_cylinder_forces(&lengths).unwrap();
        let truth = central_gradient(|l| potential(&robot, l, 0.0, 0.0), &lengths);
        assert!(
            (ours - truth).norm() < 1e-5 * truth.norm(),
            "{ours} vs {truth}"
        );
    }
}

#[test]
fn payload_regressors_are_the_gradient_of_a_point_mass_potential() {
    let robot = Robot::default_machine();
    let r4 = robot.link_lengths()[3];
    for lengths in [robot.home_lengths(), Vector4::new(1.2, 1.5, 1.0, 0.7)] {
        let regressors = robot.payload_regressors(&lengths).unwrap();
        assert_eq!(regressors.tool_length, r4);
        for along in [0.0, 0.3, r4] {
            let ours = regressors.at_joint + regressors.per_metre * along;
            let truth = central_gradient(|l| potential(&robot, l, 1.0, along), &lengths)
                - central_gradient(|l| potential(&robot, l, 0.0, 0.0), &lengths);
            assert!(
                (ours - truth).norm() < 1e-5 * truth.norm(),
                "{ours} vs {truth}"
            );
        }
        // At the tool point: m g dz/dL, the z row of J_bar (eq 3.48) times g.
        let state = robot.evaluate(&lengths).unwrap();
        let z_row: Vector4<f64> = state.cylinder_jacobian.row(1).transpose() * robot.gravity();
        assert!((regressors.at_tool_point() - z_row).norm() < 1e-9 * z_row.norm());
        // The balance with the payload at the tool point moves the centre of mass by m x / M.
        let plain = robot.balance(&lengths, 0.0).unwrap();
        let loaded = robot.balance_at_tool_point(&lengths, 200.0).unwrap();
        let x_tool = state.pose[0];
        let expected = (plain.centre_of_mass[0] * plain.total_mass + 200.0 * x_tool)
            / (plain.total_mass + 200.0);
        assert!((loaded.centre_of_mass[0] - expected).abs() < 1e-12);
    }
}
