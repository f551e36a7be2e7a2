//! The OSQP backend (feature `osqp`, which builds OSQP from source with cmake; `cargo xtask
//! test` installs cmake and runs this file): on the recorded thesis steps it solves every
//! step, returns admissible inputs, and its first input stays near the certified optimum at a
//! tight tolerance; at the default tolerance it only stays admissible (ADMM's answer is rough
//! there, which is why it is no default).
#![cfg(feature = "osqp")]

#[path = "common/hydraulic.rs"]
mod hydraulic;

use mpc_core::{Backend, Mpc, OsqpSettings, SolverSettings};

#[test]
fn osqp_solves_the_thesis_steps_near_the_certified_optimum() {
    let mut recorder =
        Mpc::new(hydraulic::thesis_config(), SolverSettings::default()).expect("valid test data");
    let records = hydraulic::record_closed_loop(&mut recorder, 60);
    for (tolerance, bound) in [(1e-5, None), (1e-9, Some(0.05))] {
        let mut mpc = Mpc::new(
            hydraulic::thesis_config(),
            SolverSettings {
                backend: Backend::Osqp,
                tolerance,
                osqp: OsqpSettings {
                    max_iterations: 200_000,
                },
                ..SolverSettings::default()
            },
        )
        .expect("valid test data");
        assert_eq!(mpc.backend(), Backend::Osqp);
        let mut worst: f64 = 0.0;
        let mut u = vec![0.0; hydraulic::CYLINDERS];
        for (step, record) in records.iter().enumerate() {
            hydraulic::load(&mut mpc, record);
            let qp = mpc
                .export_qp(&record.x0, &record.u_prev)
                .expect("valid test data");
            let exact = qp.certified_solution().expect("valid test data");
            let expected = qp.first_input(exact.z.as_slice());
            let info = mpc.solve_into(&record.x0, &record.u_prev, &mut u);
            assert!(
                info.is_solved(),
                "tolerance {tolerance:e}, step {step}: {info:?}"
            );
            assert!(mpc.is_admissible_input(&u), "step {step}: {u:?}");
            for (a, b) in u.iter().zip(&expected) {
                worst = worst.max((a - b).abs() / hydraulic::VALVE_FLOW_MAX);
            }
        }
        println!(
            "OSQP at tolerance {tolerance:e}: worst first-input error {worst:.2e} of the valve limit"
        );
        if let Some(bound) = bound {
            assert!(worst <= bound, "tolerance {tolerance:e}: {worst:e}");
        }
    }
}
