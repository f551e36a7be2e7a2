//! No allocation per control step: a counting global allocator (stats_alloc) around
//! `Mpc::solve_into` of the active-set backend (warm starts, model changes that rebuild the
//! condensed Hessian and the factor, cold starts after `forget_previous_solution`) and of the
//! default backend. One test in its own binary, so no other test allocates while it counts.

#[path = "common/hydraulic.rs"]
mod hydraulic;

use std::alloc::System;

use mpc_core::nalgebra::DMatrix;
use mpc_core::{Backend, Limits, Mpc, MpcConfig, SolverSettings, Weight};
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

#[test]
fn solving_allocates_nothing() {
    // The instrument itself sees an allocation.
    let region = Region::new(GLOBAL);
    let probe = std::hint::black_box(vec![1.0f64; 16]);
    assert!(region.change().allocations >= 1);
    drop(probe);
    let mut recorder =
        Mpc::new(hydraulic::thesis_config(), SolverSettings::default()).expect("valid test data");
    let records = hydraulic::record_closed_loop(&mut recorder, 120);
    for backend in [
        Backend::ActiveSet,
        Backend::RiccatiActiveSet,
        Backend::Riccati,
    ] {
        let mut mpc = Mpc::new(
            hydraulic::thesis_config(),
            SolverSettings {
                backend,
                ..SolverSettings::default()
            },
        )
        .expect("valid test data");
        let mut u = vec![0.0; hydraulic::CYLINDERS];
        let mut model_changes = 0;
        for (step, record) in records.iter().enumerate() {
            if step > 0 && record.models != records[step - 1].models {
                model_changes += 1;
            }
            hydraulic::load(&mut mpc, record);
            if step % 40 == 39 {
                mpc.forget_previous_solution();
            }
            let region = Region::new(GLOBAL);
            let info = mpc.solve_into(&record.x0, &record.u_prev, &mut u);
            let change = region.change();
            assert!(
                info.is_solved(),
                "{backend:?} step {step}: {:?}",
                info.error
            );
            assert_eq!(
                change.allocations + change.reallocations,
                0,
                "{backend:?} step {step} allocated"
            );
        }
        assert!(model_changes > 0, "no model change in the recorded steps");
    }
    // Beyond 64 variables the active set factorises the condensed Hessian densely (faer's
    // Cholesky with the default features): no allocation there either, at a model change
    let (n, m) = (3, 4);
    let config = MpcConfig {
        horizon: 20,
        state_weight: Weight::Scalar(1.0),
        input_weight: Weight::Scalar(0.01),
        input_rate_weight: Weight::Scalar(0.1),
        input_limits: Some(Limits::symmetric(&[0.5; 4])),
        total_input_limit: Some(1.2),
        ..MpcConfig::new(n, m)
    };
    let settings = SolverSettings {
        backend: Backend::ActiveSet,
        ..SolverSettings::default()
    };
    let mut mpc = Mpc::new(config, settings).expect("valid test data");
    let mut u = vec![0.0; m];
    let (mut x, u_prev) = (vec![0.8, -0.5, 0.3], vec![0.0; m]);
    for step in 0..6 {
        let a = DMatrix::from_fn(n, n, |i, j| {
            f64::from(u8::from(i == j)) * 0.95 + 0.05 * ((i + 2 * j + step) as f64).sin()
        });
        let b = DMatrix::from_fn(n, m, |i, j| 0.1 * ((3 * i + j + step) as f64).cos());
        mpc.set_model(&a, &b).expect("valid test data");
        let region = Region::new(GLOBAL);
        let info = mpc.solve_into(&x, &u_prev, &mut u);
        let change = region.change();
        assert!(info.is_solved(), "large step {step}: {:?}", info.error);
        assert_eq!(
            change.allocations + change.reallocations,
            0,
            "large step {step} allocated"
        );
        x.iter_mut().for_each(|v| *v *= 0.9);
    }
}
