//! `Backend::ActiveSet` against the certified reference (the exact optimum of the exported QP
//! with its KKT certificate), on the recorded thesis steps and on random problems, and its
//! failures.

mod common;
#[path = "common/hydraulic.rs"]
mod hydraulic;

use mpc_core::nalgebra::{DMatrix, DVector};
use mpc_core::{
    ActiveSetSettings, Backend, Limits, Mpc, MpcConfig, SlackPenalty, SolveStatus, SolverSettings,
    Weight, WorkingSetShift,
};
use proptest::prelude::*;

fn active_set() -> SolverSettings {
    exact(Backend::ActiveSet)
}

/// The two exact backends: the dual active set on the condensed problem and on the
/// stage-wise problem (the same iteration over another factor of the Hessian).
const EXACT: [Backend; 2] = [Backend::ActiveSet, Backend::RiccatiActiveSet];

fn exact(backend: Backend) -> SolverSettings {
    SolverSettings {
        backend,
        ..SolverSettings::default()
    }
}

#[test]
fn auto_takes_the_active_set_exactly_where_it_applies() {
    let auto = || SolverSettings::default();
    assert_eq!(SolverSettings::default().backend, Backend::Auto);
    let mpc = Mpc::new(hydraulic::thesis_config(), auto()).expect("valid test data");
    assert_eq!(mpc.backend(), Backend::ActiveSet);
    assert_eq!(mpc.settings().backend, Backend::Auto);
    // An exact (linear-only) slack penalty: no curvature for the dual, so the interior point.
    let mut linear_only = hydraulic::thesis_config();
    linear_only.state_slack = SlackPenalty {
        quadratic: Some(Weight::Scalar(0.0)),
        linear: Some(Weight::Scalar(1e3)),
    };
    let mpc = Mpc::new(linear_only.clone(), auto()).expect("valid test data");
    assert_eq!(mpc.backend(), Backend::Riccati);
    assert!(Mpc::new(linear_only, active_set()).is_err());
    // 13 inputs under a total limit: 2^13 sign rows per stage are refused, so the interior point.
    let wide = MpcConfig {
        horizon: 3,
        input_limits: Some(Limits::symmetric(&[1.0; 13])),
        total_input_limit: Some(2.0),
        ..MpcConfig::new(2, 13)
    };
    let mpc = Mpc::new(wide.clone(), auto()).expect("valid test data");
    assert_eq!(mpc.backend(), Backend::Riccati);
    assert!(Mpc::new(wide, active_set()).is_err());
}

#[test]
fn auto_solves_as_the_backend_it_chose() {
    // The thesis's 40 variables: the condensed active set; 4 x 20 = 80 beyond
    // CONDENSED_VARIABLES_MAX: the stage-wise one. Auto gives the chosen one's inputs bit for bit.
    for (horizon, expected) in [(10, Backend::ActiveSet), (20, Backend::RiccatiActiveSet)] {
        let config = || hydraulic::config(hydraulic::CYLINDERS, horizon);
        assert_eq!(
            horizon * hydraulic::CYLINDERS > mpc_core::CONDENSED_VARIABLES_MAX,
            expected == Backend::RiccatiActiveSet
        );
        let mut recorder = Mpc::new(
            config(),
            SolverSettings {
                backend: Backend::Riccati,
                ..SolverSettings::default()
            },
        )
        .expect("valid test data");
        let records = hydraulic::record_closed_loop(&mut recorder, 40);
        let mut auto = Mpc::new(config(), SolverSettings::default()).expect("valid test data");
        assert_eq!(auto.backend(), expected, "horizon {horizon}");
        let mut chosen = Mpc::new(config(), exact(expected)).expect("valid test data");
        for (step, record) in records.iter().enumerate() {
            hydraulic::load(&mut auto, record);
            hydraulic::load(&mut chosen, record);
            let a = auto
                .solve(&record.x0, &record.u_prev)
                .map(|s| s.first_input().to_vec());
            let b = chosen
                .solve(&record.x0, &record.u_prev)
                .map(|s| s.first_input().to_vec());
            match (a, b) {
                (Ok(a), Ok(b)) => assert_eq!(a, b, "horizon {horizon}, step {step}"),
                _ => panic!("horizon {horizon}, step {step}: a solve failed"),
            }
        }
    }
}

/// The recorded thesis steps, every exact backend and warm start on the same certified optima
/// (the certified reference is what costs: at N = 40, 160 variables, it is slow): 300 steps at
/// the thesis's horizon, the first 40 at N = 40. The stage-wise active set runs with its
/// working set held by stage, moved one stage earlier every step, and as detected (the
/// default): each exact (references in absolute time, so the active rows move one stage
/// earlier every step, except near the first stages, where the move suppression holds the
/// plan to the previous input), and detecting the move needs fewer iterations than holding
/// the set, at N = 40 and at the thesis's N = 10 (where moving it every step needs more).
#[test]
fn thesis_steps_match_the_certified_optimum() {
    let shifts: Vec<SolverSettings> = [
        WorkingSetShift::Hold,
        WorkingSetShift::Shift,
        WorkingSetShift::Detect,
    ]
    .into_iter()
    .map(|shift| SolverSettings {
        active_set: ActiveSetSettings {
            shift,
            ..ActiveSetSettings::default()
        },
        ..exact(Backend::RiccatiActiveSet)
    })
    .collect();
    let mut at_thesis_size = vec![exact(Backend::ActiveSet)];
    at_thesis_size.extend(shifts.iter().cloned());
    for (settings, horizon, steps) in [(at_thesis_size, 10, 300), (shifts, 40, 40)] {
        let totals = thesis_steps_match(&settings, horizon, steps);
        let n = totals.len();
        let (held, detected) = (totals[n - 3], totals[n - 1]);
        println!("N {horizon}: iterations {totals:?} (the last three held / moved / detected)");
        assert!(
            detected < held,
            "N {horizon}: detected {detected} against held {held}"
        );
    }
}

/// Every step of the recorded closed loop, solved by a controller with each of `settings`,
/// against its certified optimum; returns each controller's iterations over all steps.
fn thesis_steps_match(settings: &[SolverSettings], horizon: usize, steps: usize) -> Vec<u32> {
    let config = MpcConfig {
        horizon,
        ..hydraulic::thesis_config()
    };
    let mut recorder =
        Mpc::new(config.clone(), SolverSettings::default()).expect("valid test data");
    let records = hydraulic::record_closed_loop(&mut recorder, steps);
    let mut controllers: Vec<Mpc> = settings
        .iter()
        .map(|settings| Mpc::new(config.clone(), settings.clone()).expect("valid test data"))
        .collect();
    let label = |settings: &SolverSettings| match settings.backend {
        Backend::RiccatiActiveSet => format!("RiccatiActiveSet ({:?})", settings.active_set.shift),
        backend => format!("{backend:?}"),
    };
    let mut worst = vec![0.0f64; settings.len()];
    let mut iterations = vec![Vec::new(); settings.len()];
    for (step, record) in records.iter().enumerate() {
        hydraulic::load(&mut controllers[0], record);
        let qp = controllers[0]
            .export_qp(&record.x0, &record.u_prev)
            .expect("valid test data");
        let exact = qp.certified_solution().expect("valid test data");
        assert!(
            exact.certificate.holds(1e-10),
            "step {step}: {:?}",
            exact.certificate
        );
        let expected = qp.first_input(exact.z.as_slice());
        for (index, mpc) in controllers.iter_mut().enumerate() {
            hydraulic::load(mpc, record);
            let solution = mpc
                .solve(&record.x0, &record.u_prev)
                .unwrap_or_else(|failure| {
                    panic!(
                        "{} N {horizon} step {step}: {}",
                        label(&settings[index]),
                        failure.error
                    )
                });
            iterations[index].push(solution.iterations());
            for (a, b) in solution.first_input().iter().zip(&expected) {
                worst[index] = worst[index].max((a - b).abs() / hydraulic::VALVE_FLOW_MAX);
            }
        }
    }
    let mut totals = Vec::new();
    for (index, iterations) in iterations.iter_mut().enumerate() {
        totals.push(iterations.iter().sum());
        iterations.sort_unstable();
        let name = label(&settings[index]);
        println!(
            "{name} N {horizon}: worst {:e}, iterations median {} max {}",
            worst[index],
            iterations[steps / 2],
            iterations[steps - 1]
        );
        assert!(
            worst[index] <= 1e-9,
            "{name} N {horizon}: first input off by {:e} of the valve limit",
            worst[index]
        );
    }
    totals
}

/// A random controller (after the generator of `constraints.rs`, with soft inputs in some
/// cases and a model that changes every few steps) run in closed loop: every plan matches the
/// certified optimum of the exported QP to 1e-9 of the input limit, through warm starts,
/// kept factors and model changes.
#[derive(Debug, Clone)]
struct RandomCase {
    n: usize,
    m: usize,
    horizon: usize,
    values: Vec<f64>,
    total_fraction: f64,
    move_weight: f64,
    soft_inputs: bool,
}

fn random_case() -> impl Strategy<Value = RandomCase> {
    (
        1usize..5,
        1usize..4,
        1usize..10,
        proptest::collection::vec(-1.0f64..1.0, 64),
        0.2f64..1.0,
        0.0f64..1.0,
        proptest::bool::weighted(0.3),
    )
        .prop_map(
            |(n, m, horizon, values, total_fraction, move_weight, soft_inputs)| RandomCase {
                n,
                m,
                horizon,
                values,
                total_fraction,
                move_weight,
                soft_inputs,
            },
        )
}

fn model(case: &RandomCase, variant: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    let at = |k: usize| case.values[(k + 3 * variant) % case.values.len()];
    let a = DMatrix::from_fn(case.n, case.n, |i, j| {
        (if i == j { 1.0 } else { 0.0 }) + 0.4 * at(i * 7 + j * 3)
    });
    let b = DMatrix::from_fn(case.n, case.m, |i, j| {
        at(i * 5 + j * 11 + 1) + if i == j { 0.5 } else { 0.0 }
    });
    (a, b)
}

fn controller(case: &RandomCase, settings: SolverSettings) -> Mpc {
    let at = |k: usize| case.values[k % case.values.len()];
    let (n, m) = (case.n, case.m);
    let input_bound: Vec<f64> = (0..m).map(|i| 0.2 + at(i + 17).abs()).collect();
    let config = MpcConfig {
        horizon: case.horizon,
        state_weight: Weight::Scalar(1.0),
        input_weight: Weight::Scalar(0.01),
        input_rate_weight: Weight::Scalar(case.move_weight),
        state_limits: Some(Limits::symmetric(
            &(0..n).map(|i| 0.5 + at(i + 13).abs()).collect::<Vec<_>>(),
        )),
        input_limits: Some(Limits::symmetric(&input_bound)),
        total_input_limit: Some(case.total_fraction * input_bound.iter().sum::<f64>()),
        input_slack: case.soft_inputs.then(SlackPenalty::default),
        ..MpcConfig::new(n, m)
    };
    Mpc::new(config, settings).expect("valid configuration")
}

/// `case`'s controller in closed loop for eight steps (the model changing at steps 0, 3 and
/// 6): every plan within 1e-9 of the input limit of the certified optimum.
/// The stage-wise backend also with its working set moved one stage every step (here the
/// references stand still, so that start is the wrong one: exact all the same).
fn check_closed_loop(case: &RandomCase) -> Result<(), TestCaseError> {
    for backend in EXACT {
        check_closed_loop_with(case, exact(backend))?;
    }
    let moved = SolverSettings {
        active_set: ActiveSetSettings {
            shift: WorkingSetShift::Shift,
            ..ActiveSetSettings::default()
        },
        ..exact(Backend::RiccatiActiveSet)
    };
    check_closed_loop_with(case, moved)
}

fn check_closed_loop_with(
    case: &RandomCase,
    settings: SolverSettings,
) -> Result<(), TestCaseError> {
    let (n, m) = (case.n, case.m);
    let at = |k: usize| case.values[k % case.values.len()];
    let backend = settings.backend;
    let mut mpc = controller(case, settings);
    let input_scale = mpc
        .config()
        .input_limits
        .as_ref()
        .expect("valid test data")
        .upper
        .iter()
        .fold(0.0f64, |acc, v| acc.max(*v));
    let references: Vec<f64> = (0..case.horizon * n).map(|k| 4.0 * at(k + 19)).collect();
    mpc.set_reference_trajectory(&references)
        .expect("valid test data");
    let mut x: Vec<f64> = (0..n).map(|i| 1.5 * at(i + 23)).collect();
    let mut u_prev: Vec<f64> = (0..m).map(|i| 0.5 * at(i + 29)).collect();
    for step in 0..8 {
        // The model changes at steps 0, 3 and 6 (the kept factor is rebuilt then).
        let (a, b) = model(case, step / 3);
        mpc.set_model(&a, &b).expect("valid test data");
        let qp = mpc.export_qp(&x, &u_prev).expect("valid test data");
        let exact = qp
            .certified_solution()
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let scale = 1.0 + exact.multipliers.amax();
        prop_assert!(
            exact.certificate.holds(1e-9 * scale),
            "{:?}",
            exact.certificate
        );
        let solution = mpc
            .solve(&x, &u_prev)
            .map_err(|f| TestCaseError::fail(f.to_string()))?;
        for k in 0..case.horizon {
            for i in 0..m {
                let expected = exact.z[k * m + i] * qp.variable_scale[k * m + i];
                let error = (solution.input(k)[i] - expected).abs();
                prop_assert!(
                    error <= 1e-9 * input_scale,
                    "{backend:?} step {step}, u_{k}[{i}]: {} vs {expected} ({error:e})",
                    solution.input(k)[i]
                );
            }
        }
        let u = solution.first_input().to_vec();
        let next = &a * DVector::from_column_slice(&x) + &b * DVector::from_column_slice(&u);
        x = next.as_slice().to_vec();
        u_prev = u;
    }
    Ok(())
}

proptest! {
    #![proptest_config(common::config(48))]

    #[test]
    fn random_closed_loops_match_the_certified_optimum(case in random_case()) {
        check_closed_loop(&case)?;
    }
}

#[test]
fn problems_beyond_64_variables_match_the_certified_optimum() {
    // More than 64 variables: the condensed Hessian is factorised densely (faer's Cholesky
    // with the default features), not by supports
    for (seed, (n, m, horizon)) in [(4, 3, 25), (3, 4, 20), (2, 4, 17), (1, 3, 23)]
        .into_iter()
        .enumerate()
    {
        assert!(m * horizon > 64);
        let values = (0..64)
            .map(|k| ((k * 37 + seed * 11) as f64 * 0.61).sin())
            .collect();
        let case = RandomCase {
            n,
            m,
            horizon,
            values,
            total_fraction: 0.6,
            move_weight: 0.3,
            soft_inputs: seed == 1,
        };
        if let Err(e) = check_closed_loop(&case) {
            panic!("{n} states, {m} inputs, N = {horizon}: {e}");
        }
    }
}

#[test]
fn failures_return_the_fallback_and_the_next_step_recovers() {
    let mut recorder =
        Mpc::new(hydraulic::thesis_config(), SolverSettings::default()).expect("valid test data");
    let records = hydraulic::record_closed_loop(&mut recorder, 40);
    // Two iterations: enough for most warm-started steps, never for a cold start.
    let mut limited = Mpc::new(
        hydraulic::thesis_config(),
        SolverSettings {
            active_set: ActiveSetSettings {
                max_iterations: 2,
                ..ActiveSetSettings::default()
            },
            ..active_set()
        },
    )
    .expect("valid test data");
    // No time at steps 10..15, then unlimited again.
    let mut timed = Mpc::new(hydraulic::thesis_config(), active_set()).expect("valid test data");
    let mut reference =
        Mpc::new(hydraulic::thesis_config(), active_set()).expect("valid test data");
    let (mut iteration_failures, mut time_failures) = (0, 0);
    for (step, record) in records.iter().enumerate() {
        for mpc in [&mut limited, &mut timed, &mut reference] {
            hydraulic::load(mpc, record);
        }
        let expected = reference
            .solve(&record.x0, &record.u_prev)
            .expect("valid test data")
            .first_input()
            .to_vec();
        timed
            .set_time_limit((10..15).contains(&step).then_some(1e-9))
            .expect("valid test data");
        for (mpc, failures, status) in [
            (
                &mut limited,
                &mut iteration_failures,
                SolveStatus::IterationLimit,
            ),
            (&mut timed, &mut time_failures, SolveStatus::TimeLimit),
        ] {
            let mut u = vec![f64::NAN; hydraulic::CYLINDERS];
            let info = mpc.solve_into(&record.x0, &record.u_prev, &mut u);
            assert!(mpc.is_admissible_input(&u), "{u:?}");
            if info.is_solved() {
                // Solved: the exact answer, whatever the start (warm, or cold after a failure).
                for (a, b) in u.iter().zip(&expected) {
                    assert!(
                        (a - b).abs() <= 1e-9 * hydraulic::VALVE_FLOW_MAX,
                        "step {step}"
                    );
                }
            } else {
                *failures += 1;
                assert_eq!(info.status, status, "step {step}");
                assert_eq!(u, vec![0.0; hydraulic::CYLINDERS], "Hold fallback");
            }
        }
    }
    assert!(iteration_failures > 0, "the limit of 2 never bit");
    assert_eq!(time_failures, 5, "exactly the steps without time fail");
}

#[test]
fn zero_quadratic_slack_weight_is_rejected_by_name() {
    let config = MpcConfig {
        state_slack: SlackPenalty {
            quadratic: Some(Weight::Scalar(0.0)),
            linear: None,
        },
        ..hydraulic::thesis_config()
    };
    let error = Mpc::new(config, active_set()).expect_err("rejected");
    assert!(
        error.to_string().contains("state_slack.quadratic"),
        "{error}"
    );
}
