//! The station's virtual walls (`operator_station::walls`): the wall at the tool placed while
//! driving at full stick stops the tool at it without a safe stop, the frames carry the wall
//! and the arm's clearance (checked by hand against the drawn arm and through the JSON the page
//! gets), a rebuild of the controller keeps it, clearing frees the tool, and a wall that would
//! cut the arm is refused with one line.

use std::path::{Path, PathBuf};

use operator_station::Session;
use operator_station::protocol::{ClientMessage, EstimatorChoice, Frame, ServerMessage, WallShape};
use sim_harness::scenario::Setup;

fn session(name: &str) -> Session {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../scenarios/square/{name}.ron"));
    let setup = Setup::load(&path).expect("scenario loads");
    Session::new(setup, path.parent().expect("folder")).expect("session starts")
}

fn run(session: &mut Session, steps: usize) -> Vec<Frame> {
    (0..steps)
        .map(|_| session.step().expect("step").expect("running"))
        .collect()
}

fn apply(session: &mut Session, message: ClientMessage) -> ServerMessage {
    let dir: PathBuf = std::env::temp_dir().join("operator-station-walls");
    session.apply(&message, &dir).expect("applied")
}

/// The smallest signed distance of the drawn arm (base, joints, tool point: the ends of its
/// links, where a line's distance from a segment is smallest) from the half-plane `wall`.
fn by_hand(frame: &Frame, wall: &WallShape) -> f64 {
    let WallShape::HalfPlane { point, normal } = wall else {
        panic!("a placed wall is a half-plane: {wall:?}");
    };
    let d = &frame.drawing;
    std::iter::once(d.ground)
        .chain(d.joints)
        .chain([d.tool])
        .map(|q| normal[0] * (q[0] - point[0]) + normal[1] * (q[1] - point[1]))
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn a_wall_placed_at_the_tool_at_full_stick_stops_the_tool_at_it_without_a_stop() {
    let mut s = session("noise");
    run(&mut s, 25);
    // Before the tool has moved there is no direction of travel to stand across.
    let refused = apply(&mut s, ClientMessage::WallAtTool);
    assert!(
        matches!(&refused, ServerMessage::Error { message } if message.contains("drive the tool")),
        "{refused:?}"
    );
    // Full stick right for 1 s (0.1 m/s), then the wall, then 4 s more of full stick.
    s.input(1.0, 0.0, 0.0).expect("valid");
    let before = run(&mut s, 50);
    assert!(
        before
            .iter()
            .all(|f| f.walls.is_empty() && f.wall_clearance_m.is_none())
    );
    let placed = apply(&mut s, ClientMessage::WallAtTool);
    let ServerMessage::Notice { message } = &placed else {
        panic!("{placed:?}");
    };
    assert!(
        message.contains("wall placed") && message.contains("20 mm off"),
        "{message}"
    );
    let frames = run(&mut s, 200);
    let wall = frames[0].walls[0].shape.clone();
    let WallShape::HalfPlane { point, normal } = &wall else {
        panic!("{wall:?}");
    };
    let tool0 = before[before.len() - 1].drawing.tool;
    let ahead = normal[0] * (tool0[0] - point[0]) + normal[1] * (tool0[1] - point[1]);
    println!(
        "wall placed {:.1} mm ahead of the tool, normal ({:.3}, {:.3}): {message}",
        ahead * 1e3,
        normal[0],
        normal[1]
    );
    assert!(normal[0] < -0.99, "not across the travel: {normal:?}");
    let mut nearest = f64::INFINITY;
    for f in &frames {
        assert_eq!(f.walls.len(), 1);
        assert!(f.walls[0].placed);
        assert!(
            !f.safe_stop && f.wall_stop.is_none(),
            "stopped at {} s",
            f.t
        );
        let d = by_hand(f, &wall);
        let reported = f.wall_clearance_m.expect("walls");
        assert!((reported - d).abs() < 1e-9, "{reported} vs {d} by hand");
        nearest = nearest.min(d);
    }
    let last = &frames[frames.len() - 1];
    let a_second_before = &frames[frames.len() - 51];
    let rest =
        (last.pose[0] - a_second_before.pose[0]).hypot(last.pose[1] - a_second_before.pose[1]);
    println!(
        "closest {:.1} mm, at rest {:.1} mm off the wall (moved {:.1} mm in the last second)",
        nearest * 1e3,
        by_hand(last, &wall) * 1e3,
        rest * 1e3
    );
    // The worksite figure: at most 10 mm past the wall; here it stays on its free side.
    assert!(nearest > -0.010, "{} mm past the wall", -nearest * 1e3);
    assert!(nearest > 0.0, "{} mm past the wall", -nearest * 1e3);
    assert!((0.005..0.035).contains(&by_hand(last, &wall)));
    assert!(rest < 0.005, "still moving: {rest} m in 1 s");

    // The page gets the wall as JSON: kind, placed, point and normal, and the clearance.
    let json: serde_json::Value =
        serde_json::from_str(&ServerMessage::State(Box::new(last.clone())).to_json())
            .expect("JSON");
    let w = &json["walls"][0];
    assert_eq!(w["kind"], "half_plane");
    assert_eq!(w["placed"], true);
    for k in 0..2 {
        assert_eq!(w["point"][k].as_f64(), Some(point[k]));
        assert_eq!(w["normal"][k].as_f64(), Some(normal[k]));
    }
    assert_eq!(json["wall_clearance_m"].as_f64(), last.wall_clearance_m);
    assert!(json["wall_stop"].is_null());

    // A rebuild of the controller (a switch) keeps the wall.
    apply(
        &mut s,
        ClientMessage::Estimator {
            estimator: EstimatorChoice::Kalman,
        },
    );
    let rebuilt = run(&mut s, 50);
    assert!(rebuilt.iter().all(|f| f.walls.len() == 1 && !f.safe_stop));
    let d = by_hand(&rebuilt[rebuilt.len() - 1], &wall);
    assert!(d > 0.0, "{d}");
    // A session with a placed wall is not saved as a scenario (which holds one set of walls).
    let e = s.scenario().expect_err("not saved").to_string();
    assert!(e.contains("switched"), "{e}");

    // Let go and pressed again at rest: the direction is still the travel's (the held tool's
    // wander against the wall does not turn it), so a second wall stands beyond the first.
    s.release();
    run(&mut s, 25);
    let second = apply(&mut s, ClientMessage::WallAtTool);
    assert!(
        matches!(&second, ServerMessage::Notice { .. }),
        "{second:?}"
    );
    let two = run(&mut s, 25);
    let f = &two[two.len() - 1];
    assert_eq!(f.walls.len(), 2);
    let WallShape::HalfPlane { normal: n2, .. } = &f.walls[1].shape else {
        panic!("{:?}", f.walls[1]);
    };
    assert!(n2[0] < -0.99, "the second wall's normal {n2:?}");
    assert!(by_hand(f, &f.walls[1].shape) > 0.0);

    // Cleared: the same stick takes the tool past where the walls were.
    let cleared = apply(&mut s, ClientMessage::ClearWalls);
    assert!(matches!(&cleared, ServerMessage::Notice { message } if message.contains("2 placed")));
    let free = run(&mut s, 75);
    let f = &free[free.len() - 1];
    assert!(f.walls.is_empty() && f.wall_clearance_m.is_none());
    assert!(by_hand(f, &wall) < -0.03, "{}", by_hand(f, &wall));
    let again = apply(&mut s, ClientMessage::ClearWalls);
    assert!(matches!(again, ServerMessage::Error { .. }), "{again:?}");
}

#[test]
fn under_the_unified_mpc_a_placed_wall_is_the_supervisors_stop_and_the_frames_say_so() {
    // The unified MPC has no wall rows: driven into the wall, the arm is stopped 10 mm past it.
    let mut s = session("noise");
    apply(
        &mut s,
        ClientMessage::Controller {
            controller: operator_station::protocol::ControllerChoice::Unified,
        },
    );
    s.input(1.0, 0.0, 0.0).expect("valid");
    run(&mut s, 50);
    let placed = apply(&mut s, ClientMessage::WallAtTool);
    assert!(
        matches!(&placed, ServerMessage::Notice { message } if message.contains("supervisor stops the arm 10 mm past it")),
        "{placed:?}"
    );
    let frames = run(&mut s, 150);
    let stopped = frames
        .iter()
        .find(|f| f.wall_stop.is_some())
        .expect("a wall stop");
    let line = stopped.wall_stop.as_deref().unwrap_or_default();
    println!("{:.2} s: {line}", stopped.t);
    assert!(
        stopped.safe_stop && line.contains("past a placed wall 0"),
        "{line}"
    );
    let deepest = frames
        .iter()
        .filter_map(|f| f.wall_clearance_m)
        .fold(f64::INFINITY, f64::min);
    assert!(deepest < -0.010, "stopped at {deepest} m");
}

#[test]
fn a_wall_that_would_cut_the_arm_is_refused_in_one_line() {
    // Driving back toward the machine, a wall across the travel would stand between the tool
    // and the boom's foot.
    let mut s = session("nominal");
    s.input(-1.0, 0.0, 0.0).expect("valid");
    run(&mut s, 50);
    let refused = apply(&mut s, ClientMessage::WallAtTool);
    let ServerMessage::Error { message } = &refused else {
        panic!("{refused:?}");
    };
    println!("{message}");
    assert!(
        message.contains("no wall placed") && message.contains("past it"),
        "{message}"
    );
    assert!(!message.contains('\n'));
    let frames = run(&mut s, 5);
    assert!(frames.iter().all(|f| f.walls.is_empty()));
}
