//! Loading and validating robot descriptions: the default machine, and every kind of bad input
//! giving an error that names the field and the value.

// A failed unwrap in a test is a failed test with its message.
#![allow(clippy::unwrap_used)]

use arm_kinematics::{
    DEFAULT_MACHINE_RON, Error, Joint2Linkage, MIN_LINKAGE_ANGLE, Robot, RobotDescription,
};
use nalgebra::Vector4;

fn default_description() -> RobotDescription {
    Robot::default_machine().description().clone()
}

fn invalid_field(result: Result<Robot, Error>) -> (String, String) {
    match result {
        Err(Error::Invalid { field, value, .. }) => (field, value),
        other => panic!("expected an invalid-field error, got {other:?}"),
    }
}

#[test]
fn the_default_machine_loads_and_has_healthy_linkages() {
    let robot = Robot::default_machine();
    let margins = robot.linkage_margins().unwrap();
    for (i, margin) in margins.min_angle.iter().enumerate() {
        // Far from the 2 degree rejection limit: no triangle comes near degenerate anywhere in the box.
        assert!(
            *margin > 10f64.to_radians(),
            "cylinder {}: smallest linkage angle {} deg",
            i + 1,
            margin.to_degrees()
        );
    }
    assert!(MIN_LINKAGE_ANGLE < 10f64.to_radians());
    // The masses of the thesis: each link 50 kg, the tool 100 kg.
    let bodies = robot.rigid_bodies();
    assert!(bodies[..4].iter().all(|b| b.mass == 50.0));
    assert_eq!(bodies[4].mass, 100.0);
    // Reach of a DXR-class machine: 4 to 5 m from the swing axis.
    let reach = robot.description().base.forward + robot.link_lengths().sum();
    assert!((4.0..=5.0).contains(&reach), "reach {reach} m");
    // Strokes of some hundred millimetres.
    let strokes = robot.cylinder_max() - robot.cylinder_min();
    assert!(
        strokes.iter().all(|s| (0.2..=0.7).contains(s)),
        "strokes {strokes:?}"
    );
}

#[test]
fn load_reads_a_file_and_names_it_in_errors() {
    let dir = std::env::temp_dir().join(format!("arm-kinematics-load-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("good.ron");
    std::fs::write(&good, DEFAULT_MACHINE_RON).unwrap();
    assert_eq!(
        Robot::load(&good).unwrap().description(),
        Robot::default_machine().description()
    );
    let bad = dir.join("bad.ron");
    std::fs::write(&bad, DEFAULT_MACHINE_RON.replace("gravity", "gravityy")).unwrap();
    let message = Robot::load(&bad).unwrap_err().to_string();
    assert!(
        message.contains("bad.ron") && message.contains("gravityy"),
        "{message}"
    );
    let missing = Robot::load(&dir.join("missing.ron"))
        .unwrap_err()
        .to_string();
    assert!(missing.contains("missing.ron"), "{missing}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn unknown_fields_are_rejected_by_name() {
    let text = DEFAULT_MACHINE_RON.replacen("inertia:", "intertia:", 1);
    let message = Robot::from_ron_str(&text).unwrap_err().to_string();
    assert!(message.contains("intertia"), "{message}");
}

#[test]
fn an_impossible_cylinder_triangle_names_the_stroke_end() {
    let mut d = default_description();
    let j = &mut d.linkages.joint1;
    j.length_max = j.b + j.c + 0.01;
    let (field, value) = invalid_field(Robot::from_description(d));
    assert_eq!(field, "linkages.joint1.length_max");
    assert!(value.starts_with(
        &format!(
            "{}",
            default_description().linkages.joint1.b
                + default_description().linkages.joint1.c
                + 0.01
        )[..5]
    ));
}

#[test]
fn an_inverted_stroke_is_rejected() {
    let mut d = default_description();
    d.linkages.joint3.length_min = d.linkages.joint3.length_max;
    assert_eq!(
        invalid_field(Robot::from_description(d)).0,
        "linkages.joint3.length_max"
    );
}

#[test]
fn negative_masses_and_inertias_are_rejected() {
    let mut d = default_description();
    d.links[2].mass = -1.0;
    assert_eq!(
        invalid_field(Robot::from_description(d)),
        ("links[2].mass".to_string(), "-1".to_string())
    );
    let mut d = default_description();
    d.tool.inertia = -0.5;
    assert_eq!(invalid_field(Robot::from_description(d)).0, "tool.inertia");
}

#[test]
fn link_and_home_counts_and_home_inside_the_box() {
    let mut d = default_description();
    d.links.pop();
    assert_eq!(invalid_field(Robot::from_description(d)).0, "links");
    let mut d = default_description();
    d.home_lengths[3] = d.linkages.joint4.length_max + 0.01;
    assert_eq!(
        invalid_field(Robot::from_description(d)).0,
        "home_lengths[3]"
    );
}

#[test]
fn a_stroke_that_leaves_the_coupled_triangle_is_rejected() {
    let mut d = default_description();
    if let Joint2Linkage::OnBase(c) = &mut d.linkages.joint2 {
        // Longer than b_2 + c_2 for the raised boom is impossible.
        c.length_max = 2.4;
    }
    let (field, _) = invalid_field(Robot::from_description(d));
    assert!(field.starts_with("linkages.joint2"), "{field}");
}

#[test]
fn a_tool_linkage_that_flips_is_rejected() {
    let mut d = default_description();
    // A stroke far beyond the point where the connecting link passes the rocker.
    d.linkages.joint4.length_max = d.linkages.joint4.b + d.linkages.joint4.c - 0.01;
    let (field, _) = invalid_field(Robot::from_description(d));
    assert_eq!(field, "linkages.joint4.length_max");
}

#[test]
fn non_finite_inputs_are_errors() {
    let robot = Robot::default_machine();
    let mut lengths = robot.home_lengths();
    lengths[2] = f64::NAN;
    assert!(matches!(
        robot.evaluate(&lengths),
        Err(Error::NonFinite { .. })
    ));
    assert!(
        robot
            .joint_angles(&lengths)
            .unwrap_err()
            .to_string()
            .contains("lengths[2]")
    );
    assert!(matches!(
        robot.cylinder_lengths(&Vector4::new(0.0, f64::INFINITY, 0.0, 0.0)),
        Err(Error::NonFinite { .. })
    ));
}

#[test]
fn outside_the_linkage_domain_is_an_error_naming_the_cylinder() {
    let robot = Robot::default_machine();
    let mut lengths = robot.home_lengths();
    lengths[0] = 0.01;
    match robot.evaluate(&lengths) {
        Err(Error::OutsideLinkage {
            cylinder, length, ..
        }) => assert_eq!((cylinder, length), (1, 0.01)),
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        robot.cylinder_lengths(&Vector4::new(0.0, 0.0, 0.0, 3.0)),
        Err(Error::OutsideJointRange { joint: 4, .. })
    ));
}

#[test]
fn contains_is_the_box_check_with_tolerance() {
    let robot = Robot::default_machine();
    let mut lengths = robot.cylinder_max();
    assert!(robot.contains(&lengths, 0.0));
    lengths[1] += 1e-4;
    assert!(!robot.contains(&lengths, 0.0));
    assert!(robot.contains(&lengths, 2e-4));
    // Just outside the box the kinematics still evaluate (noisy measurements).
    assert!(robot.evaluate(&lengths).is_ok());
    assert!(!robot.contains(&(robot.cylinder_min() - Vector4::repeat(1e-3)), 5e-4));
}

/// The pin coordinates quoted in `scenarios/robot/dxr.ron` and `docs/robot.md` (forward, up relative
/// to the joint, in the link frames; at q = 0 every link points forward) are those of the numbers.
#[test]
fn the_documented_pin_positions_match_the_parameters() {
    let robot = Robot::default_machine();
    let s = robot.skeleton(&Vector4::zeros()).unwrap();
    let [j1, j2, j3, j4] = s.joints;
    let near = |a: nalgebra::Vector2<f64>, b: (f64, f64)| {
        (a.x - b.0).abs() < 1e-3 && (a.y - b.1).abs() < 1e-3
    };
    let (b1, c1) = s.cylinders[0];
    assert!(
        near(b1 - j1, (0.303, -0.390)) && near(c1 - j1, (0.964, -0.202)),
        "{} {}",
        b1 - j1,
        c1 - j1
    );
    let (b2, c2) = s.cylinders[1];
    assert!(
        near(b2 - j1, (0.135, -0.065)) && near(c2 - j2, (0.345, -0.289)),
        "{} {}",
        b2 - j1,
        c2 - j2
    );
    let (b3, c3) = s.cylinders[2];
    assert!(
        near(b3 - j3, (-0.880, 0.170)) && near(c3 - j3, (-0.137, 0.243)),
        "{} {}",
        b3 - j3,
        c3 - j3
    );
    let (b4, _) = s.cylinders[3];
    let [pivot, _, pin] = s.four_bar;
    assert!(
        near(pivot - j4, (-0.300, 0.060))
            && near(b4 - j4, (-0.950, 0.450))
            && near(pin - j4, (0.173, 0.100))
    );
}
