//! The size check of `Mpc::new`: the memory estimate (`mpc_core::footprint`) bounds what a
//! controller really allocates (counted by a global allocator), without being far above it,
//! and a problem above the limit is refused, naming the field, before anything is allocated.
//! One test in its own binary, so that no other test allocates while it counts.

mod common;

use std::alloc::System;

use mpc_core::nalgebra::DMatrix;
use mpc_core::{Backend, Error, Limits, Mpc, MpcConfig, Resource, SolverSettings, Weight};
use proptest::prelude::*;
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

fn config(n: usize, m: usize, horizon: usize, limits: bool, total: bool) -> MpcConfig {
    MpcConfig {
        horizon,
        state_weight: Weight::Scalar(1.0),
        input_weight: Weight::Scalar(0.1),
        input_rate_weight: Weight::Scalar(0.5),
        state_limits: limits.then(|| Limits::symmetric(&vec![2.0; n])),
        input_limits: Some(Limits::symmetric(&vec![1.0; m])),
        total_input_limit: total.then_some(0.8 * m as f64),
        ..MpcConfig::new(n, m)
    }
}

/// Bytes allocated (cumulative, so the set-up's temporaries count) by building a controller
/// and running three solves with a model change between them.
fn allocated(config: &MpcConfig, backend: Backend) -> (usize, f64) {
    let (n, m) = (config.state_dimension, config.input_dimension);
    // Stable (row sums below one), so that every backend solves it.
    let a = DMatrix::from_fn(n, n, |i, j| if i == j { 0.9 } else { 0.05 / n as f64 });
    let b = DMatrix::from_fn(n, m, |i, j| 0.1 * ((i + 2 * j) % 3) as f64);
    let x0 = vec![1.5; n];
    let u_prev = vec![0.0; m];
    let mut u = vec![0.0; m];
    let settings = SolverSettings {
        backend,
        memory_limit: None,
        work_limit: None,
        ..SolverSettings::default()
    };
    let estimate = mpc_core::footprint(config, backend).bytes;
    let region = Region::new(GLOBAL);
    let mut mpc = Mpc::new(config.clone(), settings).expect("valid configuration");
    mpc.set_model(&a, &b).expect("valid model");
    mpc.set_constant_reference(&vec![0.5; n])
        .expect("valid reference");
    for step in 0..3 {
        if step == 2 {
            mpc.set_model(&(&a * 0.99), &b).expect("valid model");
        }
        let info = mpc.solve_into(&x0, &u_prev, &mut u);
        assert!(
            info.is_solved(),
            "{backend:?} n {n} m {m} N {} step {step}: {:?}",
            config.horizon,
            info.error
        );
    }
    let bytes = region.change().bytes_allocated;
    drop(mpc);
    (bytes, estimate)
}

#[test]
fn the_estimate_bounds_the_allocation_and_large_problems_are_refused_before_allocating() {
    // Horizon 1000 on the active set (the configuration that used to abort allocating
    // 10.4 GB): refused, naming the horizon, with next to nothing allocated.
    let large = config(8, 4, 1000, true, true);
    for backend in [Backend::ActiveSet, Backend::Auto] {
        let region = Region::new(GLOBAL);
        let result = Mpc::new(
            large.clone(),
            SolverSettings {
                backend,
                ..SolverSettings::default()
            },
        );
        let bytes = region.change().bytes_allocated;
        match result {
            Err(Error::TooLarge {
                field,
                value,
                resource,
                estimate,
                limit,
            }) => {
                assert_eq!(
                    (field, value, resource),
                    ("horizon", 1000, Resource::Memory)
                );
                assert!(estimate > limit && limit == mpc_core::DEFAULT_MEMORY_LIMIT as f64);
                // The condensed working set's factor alone is 10.4 GB; Auto takes the
                // stage-wise active set at this size, whose packed factor is still quadratic
                // in the working set's rows.
                if backend == Backend::ActiveSet {
                    assert!(estimate > 6e9, "{estimate:e}");
                }
            }
            other => panic!("{backend:?}: {other:?}"),
        }
        assert!(
            bytes < 4096,
            "{backend:?}: {bytes} bytes allocated before refusing"
        );
    }
    // The limit is the caller's: raised, the same problem on the interior point is built.
    let fits = Mpc::new(
        large.clone(),
        SolverSettings {
            backend: Backend::Riccati,
            ..SolverSettings::default()
        },
    );
    assert!(fits.is_ok(), "{:?}", fits.err());
    // Dimensions: a million states is refused naming the state dimension.
    match Mpc::new(MpcConfig::new(1_000_000, 2), SolverSettings::default()) {
        Err(Error::TooLarge { field, value, .. }) => {
            assert_eq!((field, value), ("state_dimension", 1_000_000));
        }
        other => panic!("{other:?}"),
    }
    // The work limit: the same message for the other resource.
    match Mpc::new(
        config(8, 4, 200, true, true),
        SolverSettings {
            backend: Backend::ActiveSet,
            memory_limit: None,
            work_limit: Some(1e6),
            ..SolverSettings::default()
        },
    ) {
        Err(error @ Error::TooLarge { .. }) => {
            let text = error.to_string();
            assert!(text.starts_with("`horizon` = 200 is too large"), "{text}");
            assert!(text.contains("work per step"), "{text}");
        }
        other => panic!("{other:?}"),
    }

    // The estimate bounds what is allocated, within a factor: random sizes and structures.
    let mut backends = common::backends();
    backends.push(Backend::Auto);
    let mut runner = proptest::test_runner::TestRunner::new(common::config(48));
    let strategy = (
        1usize..9,
        1usize..5,
        1usize..50,
        any::<bool>(),
        any::<bool>(),
        0..backends.len(),
    );
    runner
        .run(&strategy, |(n, m, horizon, limits, total, which)| {
            let backend = backends[which];
            let config = config(n, m, horizon, limits, total);
            let (bytes, estimate) = allocated(&config, backend);
            prop_assert!(
                estimate >= bytes as f64,
                "{backend:?} n {n} m {m} N {horizon}: {bytes} allocated, estimate {estimate}"
            );
            Ok(())
        })
        .expect("the estimate bounds the allocation");
    // Not vacuous: on the thesis-sized problem the estimate is within a small factor.
    for backend in [Backend::Riccati, Backend::ActiveSet] {
        for horizon in [10, 40, 160] {
            let (bytes, estimate) = allocated(&config(8, 4, horizon, true, true), backend);
            assert!(
                estimate >= bytes as f64 && estimate < 3.0 * bytes as f64 + 65536.0,
                "{backend:?} N {horizon}: {bytes} allocated, estimate {estimate}"
            );
        }
    }
}
