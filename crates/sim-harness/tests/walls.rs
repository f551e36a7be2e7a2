//! Virtual walls in the closed loop (`scenarios/square/walls.ron`): the noisy square cut by a
//! front wall and a ceiling. The truth is the plant's: the true lengths' links and tool point
//! against the walls' geometry, checked here by hand for the half-planes.

use std::path::Path;

use sim_harness::closed_loop;
use sim_harness::scenario::Setup;

fn scenario() -> Setup {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/square/walls.ron");
    Setup::load(&path).expect("scenario")
}

#[test]
fn the_tool_stops_at_the_walls_and_slides_along_them() {
    let setup = scenario();
    let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
    let s = &result.summary;
    assert!(s.completed, "{:?}", s.stop_reason);
    assert_eq!(s.safety.safe_stops, 0, "no stop caused by a wall");
    // By hand: the tool point's x and z from the records.
    let max_x = result
        .records
        .iter()
        .map(|r| r.pose[0])
        .fold(f64::MIN, f64::max);
    assert!(max_x <= 3.8 + 0.01, "the tool reached x = {max_x}");
    let penetration = s.worksite.max_wall_penetration_m.expect("walls");
    assert!(penetration <= 0.01, "{penetration}");
    // Sliding: on the second side (up the front wall) the tool still climbs at the command's
    // speed; on the third it moves back until the boom meets the ceiling, and stops there.
    let at = |t: f64| {
        let i = (t / setup.scenario.control_interval_s).round() as usize;
        result.records[i].pose
    };
    let climb = at(14.0)[1] - at(10.0)[1];
    assert!(
        (climb - 0.4).abs() < 0.02,
        "climbed {climb} m in 4 s up the wall"
    );
    let back = at(18.0)[0] - at(20.0)[0];
    assert!((back - 0.2).abs() < 0.03, "moved back {back} m in 2 s");
    let held = at(24.0)[0] - at(26.0)[0];
    assert!(held.abs() < 0.1, "held under the ceiling: {held} m in 2 s");
    let boom = s.worksite.min_wall_distance_m.expect("walls");
    assert!(
        (0.0..0.02).contains(&boom),
        "the boom kept {boom} m off the ceiling"
    );
}
