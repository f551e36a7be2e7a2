//! Model updates: a continuous model set per stage gives exactly the controller that the
//! discretised model gives, the per-stage cache never serves a stale model, and the plan changes
//! when (and only when) the model does.

#[path = "common/hydraulic.rs"]
mod hydraulic;

use hydraulic::{CYLINDERS, INTERVAL, continuous_model, thesis_config};
use mpc_core::{Backend, Mpc, RiccatiSettings, SolverSettings, discretize_zoh};

/// The Riccati backend from cold starts, so that each plan is a deterministic function of the
/// step's data and plans can be compared exactly (the active set starts from its last working
/// set, so its plans agree to rounding, not bit for bit).
fn settings() -> SolverSettings {
    SolverSettings {
        backend: Backend::Riccati,
        riccati: RiccatiSettings { warm_start: false },
        ..SolverSettings::default()
    }
}

fn solve(mpc: &mut Mpc) -> Vec<f64> {
    let mut x0 = hydraulic::initial_state();
    x0[CYLINDERS] = 1e-4;
    mpc.set_constant_reference(&hydraulic::reference(0.5))
        .expect("valid reference");
    mpc.solve(&x0, &[0.0; CYLINDERS])
        .expect("solvable")
        .inputs()
        .to_vec()
}

#[test]
fn continuous_and_discrete_models_give_the_same_plan() {
    let extend = continuous_model(&[1.0; CYLINDERS]);
    let retract = continuous_model(&[-1.0, 1.0, -1.0, 1.0]);
    let extend_discrete = discretize_zoh(&extend.0, &extend.1, INTERVAL).expect("valid model");
    let retract_discrete = discretize_zoh(&retract.0, &retract.1, INTERVAL).expect("valid model");

    let mut continuous = Mpc::new(thesis_config(), settings()).expect("valid configuration");
    let mut discrete = Mpc::new(thesis_config(), settings()).expect("valid configuration");
    continuous
        .set_continuous_model(&extend.0, &extend.1, INTERVAL)
        .expect("valid model");
    discrete
        .set_model(&extend_discrete.0, &extend_discrete.1)
        .expect("valid model");
    let plan = solve(&mut continuous);
    assert_eq!(plan, solve(&mut discrete));

    // Setting the same continuous model again reuses the cached discretisation: same plan.
    continuous
        .set_continuous_model(&extend.0, &extend.1, INTERVAL)
        .expect("valid model");
    assert_eq!(plan, solve(&mut continuous));

    // Rescheduling one stage changes the plan exactly as the discrete model does.
    continuous
        .set_stage_continuous_model(3, &retract.0, &retract.1, INTERVAL)
        .expect("valid model");
    discrete
        .set_stage_model(3, &retract_discrete.0, &retract_discrete.1)
        .expect("valid model");
    let rescheduled = solve(&mut continuous);
    assert_eq!(rescheduled, solve(&mut discrete));
    assert_ne!(rescheduled, plan, "the model change must reach the plan");

    // A discrete model set in between invalidates the cache of that stage.
    continuous
        .set_stage_model(3, &extend_discrete.0, &extend_discrete.1)
        .expect("valid model");
    assert_eq!(plan, solve(&mut continuous));
    continuous
        .set_stage_continuous_model(3, &retract.0, &retract.1, INTERVAL)
        .expect("valid model");
    assert_eq!(rescheduled, solve(&mut continuous));

    // So does a failed update: the stage stays invalid until a valid model arrives.
    let mut bad = retract.0.clone();
    bad[(0, 0)] = f64::NAN;
    assert!(
        continuous
            .set_stage_continuous_model(3, &bad, &retract.1, INTERVAL)
            .is_err()
    );
    assert!(
        continuous
            .solve(&hydraulic::initial_state(), &[0.0; CYLINDERS])
            .is_err()
    );
    continuous
        .set_stage_continuous_model(3, &retract.0, &retract.1, INTERVAL)
        .expect("valid model");
    assert_eq!(rescheduled, solve(&mut continuous));
}

/// The Riccati backend's warm starts (its default) give the cold start's inputs, in fewer
/// iterations, over a closed loop that pushes every limit.
#[test]
fn warm_start_matches_cold_start_with_fewer_iterations() {
    let riccati = SolverSettings {
        backend: Backend::Riccati,
        ..SolverSettings::default()
    };
    let mut warm = Mpc::new(thesis_config(), riccati).expect("valid configuration");
    let mut cold = Mpc::new(thesis_config(), settings()).expect("valid configuration");
    let records = hydraulic::record_closed_loop(&mut warm, 150);
    let (mut warm_iterations, mut cold_iterations, mut largest_difference) = (0, 0, 0.0f64);
    for record in &records {
        hydraulic::load(&mut warm, record);
        hydraulic::load(&mut cold, record);
        let warm_solution = warm.solve(&record.x0, &record.u_prev).expect("solvable");
        warm_iterations += warm_solution.iterations();
        let warm_input = warm_solution.first_input().to_vec();
        let cold_solution = cold.solve(&record.x0, &record.u_prev).expect("solvable");
        cold_iterations += cold_solution.iterations();
        for (a, b) in warm_input.iter().zip(cold_solution.first_input()) {
            largest_difference = largest_difference.max((a - b).abs());
        }
    }
    assert!(
        largest_difference < 1e-3 * hydraulic::VALVE_FLOW_MAX,
        "warm and cold first inputs differ by {largest_difference} m^3/s"
    );
    assert!(
        warm_iterations * 10 < cold_iterations * 9,
        "warm {warm_iterations} vs cold {cold_iterations} iterations"
    );
}
