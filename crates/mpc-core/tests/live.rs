//! A live controller: `solve_into` writes an admissible input into the caller's buffer whatever
//! happens, the limits of a running controller change in place, and "change the limits, forget
//! the previous solution" gives bit for bit what rebuilding the controller gives.

#[path = "common/hydraulic.rs"]
mod hydraulic;

mod common;

use hydraulic::{CYLINDERS, StepRecord, thesis_config};
use mpc_core::{Backend, Error, Fallback, Mpc, SolveStatus, SolverSettings};

fn settings(backend: Backend) -> SolverSettings {
    SolverSettings {
        backend,
        fallback: Fallback::ShiftedPlan,
        ..SolverSettings::default()
    }
}

fn records(steps: usize) -> Vec<StepRecord> {
    let mut recorder =
        Mpc::new(thesis_config(), SolverSettings::default()).expect("valid configuration");
    hydraulic::record_closed_loop(&mut recorder, steps)
}

/// The injected solver fault of step `k`: `(time limit, iteration limit)`, as the harness's
/// `SolverLimits` fault gives them (one solve in three starved of iterations, then a stretch in
/// which no solve gets any time).
fn limits(k: usize) -> Option<(Option<f64>, Option<u32>)> {
    if (20..50).contains(&k) && (k - 20).is_multiple_of(3) {
        Some((None, Some(3)))
    } else if (60..66).contains(&k) {
        Some((Some(1e-9), None))
    } else {
        None
    }
}

#[test]
fn solve_into_writes_the_solution_or_the_fallback() {
    let records = records(5);
    for backend in common::backends() {
        let mut mpc = Mpc::new(thesis_config(), settings(backend)).expect("valid configuration");
        let mut twin = Mpc::new(thesis_config(), settings(backend)).expect("valid configuration");
        let mut u = vec![f64::NAN; CYLINDERS];
        for record in &records {
            hydraulic::load(&mut mpc, record);
            hydraulic::load(&mut twin, record);
            let info = mpc.solve_into(&record.x0, &record.u_prev, &mut u);
            assert!(info.is_solved(), "{backend:?}: {:?}", info.error);
            assert_eq!(info.status, SolveStatus::Solved);
            assert!(info.iterations > 0);
            let solution = twin.solve(&record.x0, &record.u_prev).expect("solvable");
            assert_eq!(u, solution.first_input(), "{backend:?}");
            assert_eq!(mpc.last_solution().inputs(), solution.inputs());
            assert_eq!(info.max_slack, solution.max_slack());
            assert!(mpc.is_admissible_input(&u));
        }

        // A failure writes the fallback (here the shifted plan of the last success).
        let expected = mpc.last_solution().input(1).to_vec();
        let record = &records[4];
        mpc.set_time_limit(Some(1e-9)).expect("valid limit");
        let info = mpc.solve_into(&record.x0, &record.u_prev, &mut u);
        assert_eq!(info.status, SolveStatus::TimeLimit, "{backend:?}");
        assert!(matches!(
            info.error,
            Some(Error::SolverFailed {
                status: SolveStatus::TimeLimit,
                ..
            })
        ));
        assert!(!info.is_solved());
        if backend == Backend::ActiveSet {
            // An exact plan lies on the limits; projected onto them (as every fallback is),
            // it moves by rounding only.
            for (value, planned) in u.iter().zip(&expected) {
                assert!((value - planned).abs() <= 1e-15, "{u:?} vs {expected:?}");
            }
        } else {
            assert_eq!(u, expected);
        }
        assert!(mpc.is_admissible_input(&u));

        // Bad data: the fallback again (Hold after a failure), status InvalidData.
        mpc.set_time_limit(None).expect("no limit");
        let mut bad = record.x0.clone();
        bad[2] = f64::NAN;
        let info = mpc.solve_into(&bad, &record.u_prev, &mut u);
        assert_eq!(info.status, SolveStatus::InvalidData);
        assert!(matches!(
            info.error,
            Some(Error::NonFinite { field: "x0", .. })
        ));
        assert_eq!(u, vec![0.0; CYLINDERS]);

        // A buffer of the wrong length is the one case left untouched.
        let mut short = vec![7.0; CYLINDERS - 1];
        let info = mpc.solve_into(&record.x0, &record.u_prev, &mut short);
        assert!(matches!(
            info.error,
            Some(Error::DimensionMismatch { field: "u", .. })
        ));
        assert_eq!(short, vec![7.0; CYLINDERS - 1]);
        // And the controller still solves.
        let info = mpc.solve_into(&record.x0, &record.u_prev, &mut u);
        assert!(info.is_solved(), "{backend:?}: {:?}", info.error);
    }
}

#[test]
fn live_limits_are_validated_and_applied() {
    let records = records(3);
    let mut mpc = Mpc::new(thesis_config(), SolverSettings::default()).expect("valid");
    for bad in [Some(0.0), Some(-1.0), Some(f64::NAN), Some(f64::INFINITY)] {
        let error = mpc.set_time_limit(bad).expect_err("rejected");
        assert!(error.to_string().contains("time_limit"), "{error}");
    }
    let error = mpc.set_max_iterations(0).expect_err("rejected");
    assert!(error.to_string().contains("max_iterations"), "{error}");
    assert_eq!(mpc.settings().time_limit, None);
    assert_eq!(mpc.settings().max_iterations, 100);

    let mut u = vec![0.0; CYLINDERS];
    hydraulic::load(&mut mpc, &records[0]);
    mpc.set_max_iterations(2).expect("valid");
    assert_eq!(mpc.settings().max_iterations, 2);
    let info = mpc.solve_into(&records[0].x0, &records[0].u_prev, &mut u);
    assert_eq!(info.status, SolveStatus::IterationLimit);
    assert!(info.iterations <= 2);
    mpc.set_max_iterations(100).expect("valid");
    let info = mpc.solve_into(&records[0].x0, &records[0].u_prev, &mut u);
    assert!(info.is_solved());
}

/// What the harness did to inject a solver fault (rebuild the controller with the limits at
/// every switch) and what a live controller does instead (change the limits, forget the previous
/// solution) give the same inputs, statuses, iteration counts and plans, bit for bit, over a run
/// with warm starts, failures and shifted-plan fallbacks.
#[test]
fn changing_limits_and_forgetting_equals_rebuilding() {
    let records = records(80);
    for backend in common::backends() {
        let base = settings(backend);
        let mut rebuilt = Mpc::new(thesis_config(), base.clone()).expect("valid");
        let mut live = Mpc::new(thesis_config(), base.clone()).expect("valid");
        let mut current = None;
        let mut u = vec![0.0; CYLINDERS];
        let (mut failures, mut switches) = (0, 0);
        for (k, record) in records.iter().enumerate() {
            if limits(k) != current {
                current = limits(k);
                switches += 1;
                let (time_limit, max_iterations) = current.unwrap_or((None, None));
                let time_limit = time_limit.or(base.time_limit);
                let max_iterations = max_iterations.unwrap_or(base.max_iterations);
                rebuilt = Mpc::new(
                    thesis_config(),
                    SolverSettings {
                        time_limit,
                        max_iterations,
                        // The live controller's `set_max_iterations` sets the active-set
                        // backend's own limit too.
                        active_set: mpc_core::ActiveSetSettings {
                            max_iterations,
                            ..Default::default()
                        },
                        ..base.clone()
                    },
                )
                .expect("valid");
                live.set_time_limit(time_limit).expect("valid");
                live.set_max_iterations(max_iterations).expect("valid");
                live.forget_previous_solution();
                assert_eq!(live.last_solution().status(), SolveStatus::NotRun);
            }
            hydraulic::load(&mut rebuilt, record);
            hydraulic::load(&mut live, record);
            let info = live.solve_into(&record.x0, &record.u_prev, &mut u);
            let (expected, status, iterations) = match rebuilt.solve(&record.x0, &record.u_prev) {
                Ok(solution) => (
                    solution.first_input().to_vec(),
                    solution.status(),
                    solution.iterations(),
                ),
                Err(failure) => {
                    failures += 1;
                    let (status, iterations) = match failure.error {
                        Error::SolverFailed { status, iterations } => (status, iterations),
                        ref other => panic!("{backend:?} step {k}: {other}"),
                    };
                    (failure.fallback_input.to_vec(), status, iterations)
                }
            };
            let bits = |values: &[f64]| values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&u), bits(&expected), "{backend:?} step {k}");
            assert_eq!(info.status, status, "{backend:?} step {k}");
            assert_eq!(info.iterations, iterations, "{backend:?} step {k}");
            assert_eq!(
                bits(live.last_solution().inputs()),
                bits(rebuilt.last_solution().inputs()),
                "{backend:?} step {k}"
            );
        }
        assert!(switches >= 12, "{backend:?}: {switches} switches");
        assert!(failures >= 10, "{backend:?}: {failures} failures");
    }
}
