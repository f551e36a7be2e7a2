//! The operator look-ahead (thesis sections 5.1.3 and 6.2): a delayed or smoothed
//! operator command whose known future the IK is solved at over the horizon. Small versions of
//! `cargo xtask lookahead` on one corner of the square.

use std::path::{Path, PathBuf};

use sim_harness::arm_control::shaping::CommandShaping;
use sim_harness::closed_loop::{self, Summary};
use sim_harness::operator::OperatorScript;
use sim_harness::scenario::{Scenario, Setup};

fn scenarios() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/square")
}

/// One corner of the square by the joystick: 1.5 s along +x, 1.5 s along +z, at 0.1 m/s.
fn corner(shaping: CommandShaping) -> Summary {
    let mut scenario = Scenario::load(&scenarios().join("nominal.ron")).expect("loads");
    scenario.operator = OperatorScript::from_segments(&[
        (0.2, [0.0; 3]),
        (1.5, [0.1, 0.0, 0.0]),
        (1.5, [0.0, 0.1, 0.0]),
        (0.6, [0.0; 3]),
    ]);
    scenario.shaping = shaping;
    let setup = Setup::from_scenario(scenario, &scenarios()).expect("setup");
    closed_loop::run(&setup, &mut |_| {}).expect("run").summary
}

#[test]
fn a_delay_lets_the_mpc_see_the_corner_and_costs_its_length_in_time_indexed_error() {
    let plain = corner(CommandShaping::default());
    let delayed = corner(CommandShaping::delay(0.06));
    assert!(plain.completed && delayed.completed);
    assert_eq!(plain.added_delay_s, 0.0);
    assert!((delayed.added_delay_s - 0.06).abs() < 1e-12);
    // The corner's contour error falls by at least a third...
    assert!(
        delayed.max_contour_error_m < 0.67 * plain.max_contour_error_m,
        "delayed {} mm, plain {} mm",
        delayed.max_contour_error_m * 1e3,
        plain.max_contour_error_m * 1e3
    );
    // ...while the reference runs 60 ms behind the operator: at 0.1 m/s, 6 mm of time-indexed
    // error along the path that the contour error does not count.
    assert!(
        delayed.max_abs_position_error_m.x > 0.9 * 0.006
            && delayed.max_abs_position_error_m.x > plain.max_abs_position_error_m.x,
        "{:?} {:?}",
        delayed.max_abs_position_error_m,
        plain.max_abs_position_error_m
    );
    assert_eq!(delayed.max_cylinder_limit_violation_m, 0.0);
    assert_eq!((delayed.solver_failures, delayed.ik_failures), (0, 0));
}

#[test]
fn a_moving_average_reports_its_group_delay_and_the_shipped_case_loads() {
    // A 100 ms window (5 intervals) delays by 2 intervals.
    let smoothed = corner(CommandShaping {
        delay_s: 0.0,
        smoothing_windows_s: vec![0.1],
    });
    assert!(smoothed.completed);
    assert!((smoothed.added_delay_s - 0.04).abs() < 1e-12);
    let shipped = Scenario::load(&scenarios().join("lookahead.ron")).expect("loads");
    assert!(shipped.shaping.is_active(shipped.control_interval_s));
    let bad = std::fs::read_to_string(scenarios().join("lookahead.ron"))
        .expect("read")
        .replacen("delay_s: 0.06", "delay_s: -0.06", 1);
    let msg = Scenario::from_ron_str(&bad, "test.ron")
        .map(|_| ())
        .map_err(|e| e.to_string())
        .err()
        .unwrap_or_default();
    assert!(msg.contains("shaping.delay_s"), "{msg}");
    // The sweep's own paths load with their files.
    for name in ["diagonals_reversals", "pitch_changes"] {
        let path = scenarios().join(format!("../lookahead/{name}.ron"));
        let setup = Setup::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(setup.scenario.name, name);
    }
}
