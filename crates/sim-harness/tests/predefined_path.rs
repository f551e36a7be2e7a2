//! Predefined paths (thesis section 5.1.3): the controller follows waypoints with
//! speeds instead of the joystick, knowing the future. Small versions of the shipped
//! `predefined_square` and `drilling_pattern` cases.

use std::path::{Path, PathBuf};

use sim_harness::arm_control::path::{PathPlan, TaskPath, Waypoint};
use sim_harness::closed_loop::{self, RunResult};
use sim_harness::operator::OperatorScript;
use sim_harness::scenario::{Scenario, Setup};

fn scenarios() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/square")
}

fn nominal() -> Scenario {
    Scenario::load(&scenarios().join("nominal.ron")).expect("nominal scenario loads")
}

fn run(scenario: Scenario) -> RunResult {
    let setup = Setup::from_scenario(scenario, &scenarios()).expect("setup");
    closed_loop::run(&setup, &mut |_| {}).expect("run")
}

fn waypoint(offset: [f64; 3], speed_m_s: f64, hold_s: f64) -> Waypoint {
    Waypoint {
        offset,
        speed_m_s,
        pitch_rate_rad_s: 0.2,
        hold_s,
    }
}

/// One corner of the square: 0.15 m along +x, 0.15 m along +z, at 0.1 m/s.
fn corner_path(acceleration_m_s2: f64) -> TaskPath {
    TaskPath {
        hold_start_s: 0.2,
        waypoints: vec![
            waypoint([0.15, 0.0, 0.0], 0.1, 0.0),
            waypoint([0.15, 0.15, 0.0], 0.1, 0.6),
        ],
        acceleration_m_s2,
        pitch_acceleration_rad_s2: 1.0,
    }
}

#[test]
fn the_operator_path_is_the_predefined_path_at_every_step() {
    let path = corner_path(0.5);
    let mut scenario = nominal();
    scenario.operator = OperatorScript::Path(path.clone());
    let setup = Setup::from_scenario(scenario, &scenarios()).expect("setup");
    let h = setup.scenario.control_interval_s;
    // The run lasts until the last hold ends: 0.2 + 2 (0.15 / 0.1 + 0.1 / 0.5) + 0.6 s.
    let expected = 0.2 + 2.0 * (1.5 + 0.2) + 0.6;
    assert_eq!(
        setup.scenario.steps().expect("steps"),
        (expected / h).round() as usize
    );
    let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
    assert!(result.summary.completed, "{:?}", result.summary.stop_reason);
    // The plan compiled here at the start pose, independently of the run.
    let start = setup
        .robot
        .evaluate(&setup.initial_lengths)
        .expect("pose")
        .pose;
    let plan = PathPlan::new(&path, start);
    for r in &result.records {
        let (p, _) = plan.sample(r.time);
        for j in 0..3 {
            assert!(
                (r.reference[j] - p[j]).abs() < 1e-9,
                "t = {}: {:?} != {p}",
                r.time,
                r.reference
            );
        }
    }
    let s = &result.summary;
    assert_eq!(s.added_delay_s, 0.0);
    assert_eq!(s.max_cylinder_limit_violation_m, 0.0);
    assert_eq!(
        (s.solver_failures, s.ik_failures, s.ik_relaxations),
        (0, 0, 0)
    );
}

#[test]
fn knowing_the_future_halves_the_corner_error_of_the_joystick() {
    // The same corner, driven by the joystick (a step of the command at the corner) and as a
    // predefined path with gentle ramps: the path is tracked to within a millimetre, the
    // joystick's corner costs several.
    let mut joystick = nominal();
    joystick.operator = OperatorScript::from_segments(&[
        (0.2, [0.0; 3]),
        (1.5, [0.1, 0.0, 0.0]),
        (1.5, [0.0, 0.1, 0.0]),
        (0.6, [0.0; 3]),
    ]);
    let joystick = run(joystick).summary;
    let mut predefined = nominal();
    predefined.operator = OperatorScript::Path(corner_path(0.05));
    let predefined = run(predefined).summary;
    assert!(joystick.completed && predefined.completed);
    assert!(
        predefined.max_contour_error_m < 1e-3
            && predefined.max_abs_position_error_m.x < 1e-3
            && predefined.max_abs_position_error_m.z < 1e-3,
        "{predefined:?}"
    );
    assert!(
        2.0 * predefined.max_contour_error_m < joystick.max_contour_error_m,
        "predefined {} mm, joystick {} mm",
        predefined.max_contour_error_m * 1e3,
        joystick.max_contour_error_m * 1e3
    );
}

#[test]
fn one_hole_of_the_drilling_pattern_is_drilled_without_touching_a_limit() {
    // The first hole of scenarios/square/drilling_pattern.ron: approach, pitch 0.2 rad into it,
    // drill 0.1 m down, dwell, leave, pitch back.
    let shipped = Scenario::load(&scenarios().join("drilling_pattern.ron")).expect("loads");
    let Some(pattern) = shipped.operator.path().cloned() else {
        panic!("drilling_pattern is a predefined path");
    };
    let mut one_hole = pattern.clone();
    one_hole.waypoints.truncate(5);
    one_hole.waypoints[4].hold_s = 0.5;
    let mut scenario = shipped.clone();
    scenario.operator = OperatorScript::Path(one_hole);
    let setup = Setup::from_scenario(scenario, &scenarios()).expect("setup");
    let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
    let s = &result.summary;
    assert!(s.completed, "{:?}", s.stop_reason);
    assert_eq!(s.max_cylinder_limit_violation_m, 0.0);
    assert_eq!(
        (s.solver_failures, s.ik_failures, s.ik_relaxations),
        (0, 0, 0)
    );
    assert!(
        s.safety.supervisor_events.is_empty(),
        "{:?}",
        s.safety.supervisor_events
    );
    // Every cylinder keeps 5 mm from its end stops, and the tool reaches the bottom of the hole
    // pitched: 0.1 m below the approach point, at 0.2 rad.
    let (l_min, l_max) = (setup.robot.cylinder_min(), setup.robot.cylinder_max());
    for r in &result.records {
        for i in 0..4 {
            assert!(
                r.lengths[i] > l_min[i] + 5e-3 && r.lengths[i] < l_max[i] - 5e-3,
                "cylinder {i} at {} m, t = {}",
                r.lengths[i],
                r.time
            );
        }
    }
    // At the bottom of the hole (the reference there for the 1 s dwell) the tool is there too.
    let start = result.records[0].pose;
    let hole = pattern.waypoints[2].offset;
    let bottom: Vec<_> = result
        .records
        .iter()
        .filter(|r| (0..3).all(|j| (r.reference[j] - start[j] - hole[j]).abs() < 1e-9))
        .collect();
    assert!(bottom.len() >= 40, "{} steps at the bottom", bottom.len());
    for r in bottom {
        let error = (r.reference[0] - r.pose[0]).hypot(r.reference[1] - r.pose[1]);
        assert!(
            error < 2e-3 && (r.reference[2] - r.pose[2]).abs() < 5e-3,
            "{r:?}"
        );
    }
    assert!(s.max_contour_error_m < 2e-3, "{}", s.max_contour_error_m);
}

#[test]
fn a_bad_path_is_named_in_the_scenario() {
    let good = std::fs::read_to_string(scenarios().join("predefined_square.ron")).expect("read");
    assert!(Scenario::from_ron_str(&good, "test.ron").is_ok());
    let bad = good.replacen("speed_m_s: 0.1", "speed_m_s: -0.1", 1);
    let msg = Scenario::from_ron_str(&bad, "test.ron")
        .map(|_| ())
        .map_err(|e| e.to_string())
        .err()
        .unwrap_or_default();
    assert!(
        msg.contains("test.ron") && msg.contains("operator.Path.waypoints[0].speed_m_s"),
        "{msg}"
    );
}
