//! The control modes of thesis section 3.5 in the closed loop, on short paths of the shipped
//! mode scenarios (`scenarios/square/pitch_free.ron`, `tool_frame.ron`): each completes, tracks
//! within a stated bound in the frame the operator commands, and does what its mode says: the
//! pitch-free mode leaves the pitch to the arm while its null-space choice keeps the tool
//! cylinder (the pitch's actuator) away from its end stops, where the thesis's W lets it run;
//! the tool-frame mode moves the tool along the tilted tool axes, onto the closed-form line and
//! arc, not along the base axes.

use std::path::{Path, PathBuf};

use nalgebra::Vector4;
use sim_harness::closed_loop::{self, RunResult};
use sim_harness::ik_qp::ControlMode;
use sim_harness::operator::OperatorScript;
use sim_harness::scenario::{Scenario, Setup};

fn scenarios() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/square")
}

fn load(name: &str) -> Scenario {
    Scenario::load(&scenarios().join(format!("{name}.ron"))).expect("scenario loads")
}

fn run(scenario: Scenario) -> (Setup, RunResult) {
    let setup = Setup::from_scenario(scenario, &scenarios()).expect("setup");
    let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
    (setup, result)
}

/// Largest x/z error in the summary's frame \[m\].
fn max_error(r: &RunResult) -> f64 {
    let e = r.summary.max_abs_position_error_m;
    e.x.max(e.z)
}

/// The pitch-free path: 0.3 s at rest, 3 s forward at 0.1 m/s, 2.5 s up and back, 0.7 s at
/// rest, with `pitch_rate` \[rad/s\] commanded throughout the motion.
fn pitch_free_path(pitch_rate: f64) -> OperatorScript {
    OperatorScript::from_segments(&[
        (0.3, [0.0; 3]),
        (3.0, [0.1, 0.0, pitch_rate]),
        (2.5, [-0.05, 0.1, pitch_rate]),
        (0.7, [0.0; 3]),
    ])
}

#[test]
fn pitch_free_tracks_x_z_and_keeps_the_tool_cylinder_off_its_stops() {
    let mut scenario = load("pitch_free");
    assert_eq!(scenario.ik.mode, ControlMode::LinearPitchFree);
    // A pitch command of 0.2 rad/s, which this mode ignores.
    scenario.operator = pitch_free_path(0.2);
    let (setup, chosen) = run(scenario.clone());
    let s = &chosen.summary;
    assert!(s.completed, "{:?}", s.stop_reason);
    assert_eq!(s.error_frame, "base");
    assert_eq!(s.solver_failures, 0);
    // x and z tracked as the all-DOF mode tracks them on the same path (the nominal case): the
    // corner transients of the valve lag, within 1 mm of each other (all DOF holding the pitch).
    let mut all_dof = load("nominal");
    all_dof.operator = pitch_free_path(0.0);
    let (_, all_dof) = run(all_dof);
    assert!(all_dof.summary.completed);
    assert!(
        max_error(&chosen) < max_error(&all_dof) + 0.001,
        "max error {:.2} mm pitch free, {:.2} mm all DOF",
        max_error(&chosen) * 1e3,
        max_error(&all_dof) * 1e3
    );
    // The pitch is free: not commanded (its 0.2 rad/s is ignored, so the pitch error is not
    // scored), it moves with the arm.
    assert_eq!(s.max_abs_pitch_error_rad, 0.0);
    let (p0, p1) = (s.pitch_range_rad[0], s.pitch_range_rad[1]);
    assert!(
        p1 - p0 > 0.05,
        "pitch range {:.1} deg",
        (p1 - p0).to_degrees()
    );
    assert!(
        p1 - p0 < 1.0,
        "pitch range {:.1} deg",
        (p1 - p0).to_degrees()
    );

    // The choice (docs/ik.md): W_4 holds the tool cylinder near its start. The start is 56.9 mm
    // from its lower stop; it keeps more than 45 mm of it, and moves less than a third as far
    // as under the thesis's W = diag(100, 100, 1, 1) with the same task weights.
    let start_margin = {
        let l = setup.initial_lengths;
        let (lo, hi) = (setup.robot.cylinder_min(), setup.robot.cylinder_max());
        (l[3] - lo[3]).min(hi[3] - l[3])
    };
    assert!((start_margin - 0.0569).abs() < 1e-3, "{start_margin}");
    assert!(
        s.min_stroke_margin_m[3] > 0.045,
        "cylinder 4 came {:.1} mm near its stop",
        s.min_stroke_margin_m[3] * 1e3
    );
    let mut thesis_w = scenario;
    thesis_w.ik.null_space.weights = [100.0, 100.0, 1.0, 1.0];
    let (_, thesis) = run(thesis_w);
    let (held, loose) = (
        s.max_length_deviation_m[3],
        thesis.summary.max_length_deviation_m[3],
    );
    assert!(
        held < loose / 3.0,
        "cylinder 4 moved {:.1} mm with W_4 = 10000, {:.1} mm with W_4 = 1",
        held * 1e3,
        loose * 1e3
    );
    // The desired lengths are the start in both runs.
    assert_eq!(chosen.desired_lengths, thesis.desired_lengths);
}

#[test]
fn tool_frame_moves_along_the_tilted_tool_axes_onto_the_line_and_the_arc() {
    let mut scenario = load("tool_frame");
    assert_eq!(scenario.ik.mode, ControlMode::ToolFrame);
    // 1.5 s along the tool's x axis, 1.5 s along its z axis, then 2 s along its x axis while
    // the tool pitches down at 0.1 rad/s (an arc), and 0.7 s at rest.
    let (u, omega) = (0.1, 0.1);
    scenario.operator = OperatorScript::from_segments(&[
        (0.3, [0.0; 3]),
        (1.5, [u, 0.0, 0.0]),
        (1.5, [0.0, u, 0.0]),
        (2.0, [u, 0.0, omega]),
        (0.7, [0.0; 3]),
    ]);
    let (setup, result) = run(scenario);
    let s = &result.summary;
    assert!(s.completed, "{:?}", s.stop_reason);
    assert_eq!(s.error_frame, "tool");
    assert_eq!(s.solver_failures, 0);
    assert!(
        max_error(&result) < 0.006,
        "max error {:.2} mm",
        max_error(&result) * 1e3
    );
    assert!(
        s.max_abs_pitch_error_rad < 0.01,
        "{}",
        s.max_abs_pitch_error_rad
    );

    // Closed form at the start pitch p0: x_tool = (cos p0, -sin p0), z_tool = (sin p0, cos p0);
    // then the arc x += u/omega (sin p - sin p0), z += u/omega (cos p - cos p0), p = p0 + 0.2.
    let start = setup
        .robot
        .evaluate(&Vector4::from(setup.initial_lengths))
        .expect("start pose")
        .pose;
    let p0 = start[2];
    let side = 1.5 * u;
    let (sin, cos) = p0.sin_cos();
    let corner = [
        start[0] + side * cos + side * sin,
        start[1] - side * sin + side * cos,
    ];
    let p_end = p0 + 2.0 * omega;
    let end = [
        corner[0] + u / omega * (p_end.sin() - sin),
        corner[1] + u / omega * (p_end.cos() - cos),
    ];
    let last = result.records.last().expect("records");
    let off = (last.pose[0] - end[0]).hypot(last.pose[1] - end[1]);
    assert!(
        off < 0.003,
        "the tool ends {:.2} mm from the closed form",
        off * 1e3
    );
    assert!(
        (last.pose[2] - p_end).abs() < 0.005,
        "pitch {}",
        last.pose[2]
    );
    // The path the harness scores against is that closed form too (its Euler integral).
    let path_off = (last.reference[0] - end[0]).hypot(last.reference[1] - end[1]);
    assert!(path_off < 1e-3, "path {:.2} mm off", path_off * 1e3);
    // Integrated along the base axes (what the harness did before), the same commands end
    // far from it: the test tells the frames apart.
    let base_end = [start[0] + side + 2.0 * u, start[1] + side];
    let apart = (base_end[0] - end[0]).hypot(base_end[1] - end[1]);
    assert!(apart > 0.05, "{apart}");
}
