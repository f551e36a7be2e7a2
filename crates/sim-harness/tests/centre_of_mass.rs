//! The centre-of-mass null-space objective in the closed loop, on the case built to need it
//! (`scenarios/square/far_reach_heavy_tool.ron`: a 250 kg tool taken 0.9 m further out and 0.5 m
//! up): the machine keeps a larger tipping margin, smallest and mean, than with the thesis's W
//! objective or with none, while the operator's path is still followed.

use std::path::Path;

use sim_harness::closed_loop;
use sim_harness::ik_qp::NullSpaceObjective;
use sim_harness::scenario::Setup;

fn margins(setup: &Setup) -> (f64, f64, f64) {
    let result = closed_loop::run(setup, &mut |_| {}).expect("run");
    assert!(result.summary.completed, "{:?}", result.summary.stop_reason);
    let t = result.summary.tipping;
    let error = result
        .records
        .iter()
        .map(|r| (r.reference[0] - r.pose[0]).hypot(r.reference[1] - r.pose[1]))
        .fold(0.0, f64::max);
    (
        t.min_margin_m.expect("margin"),
        t.mean_margin_m.expect("margin"),
        error,
    )
}

#[test]
fn the_objective_keeps_the_heavy_tool_further_from_tipping_than_w_or_none() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios/square/far_reach_heavy_tool.ron");
    let setup = Setup::load(&path).expect("scenario");
    assert!(matches!(
        setup.scenario.ik.null_space.objective,
        NullSpaceObjective::CentreOfMass { .. }
    ));
    let mut thesis = setup.clone();
    thesis.scenario.ik.null_space.objective = NullSpaceObjective::DesiredLengths;
    thesis.scenario.ik.null_space.weights = [100.0, 100.0, 1.0, 1.0];
    let mut none = setup.clone();
    none.scenario.ik.null_space.enabled = false;
    let (com_min, com_mean, com_error) = margins(&setup);
    let (w_min, w_mean, _) = margins(&thesis);
    let (none_min, none_mean, _) = margins(&none);
    assert!(
        com_min > w_min && com_min > none_min,
        "smallest margin: centre of mass {com_min}, W {w_min}, none {none_min} m"
    );
    assert!(
        com_mean > w_mean && com_mean > none_mean,
        "mean margin: centre of mass {com_mean}, W {w_mean}, none {none_mean} m"
    );
    // The objective works in the null space: the path is followed as with the others (they
    // reach 19-21 mm on this path with the heavy tool).
    assert!(com_error < 0.03, "max error {com_error} m");
}
