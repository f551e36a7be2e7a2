//! Four hydraulic cylinders on one pump, in closed loop with `mpc-core` (the thesis-sized
//! problem: 8 states, 4 inputs, horizon 10, the weights of section 4.2).
//!
//! Each cylinder follows the first-order model of eq 3.26, `L' = Q / A_c`,
//! `Q' = (u - Q) / tau_v`, with the piston area `A_c` scheduled on the flow direction (eq 3.24):
//! the cap side `A_C1` when extending, the rod side `A_C2` when retracting. The controller gets a
//! model per horizon stage, scheduled on the sign of the reference flow at that stage; the plant
//! (here the same model, integrated exactly over each interval) uses the sign of its actual flow.
//! The references ask for more than the machine can give at times: lengths beyond the stroke
//! (soft state limits), and flows whose sum exceeds the pump (`sum |u| <= Q_p,max`).
//!
//! Run with `cargo run --release -p mpc-core --example cylinders`. It prints a summary and writes
//! `target/mpc-core-example/cylinders.csv` (SI units: s, m, m^3/s).

use std::fmt::Write as _;

use mpc_core::nalgebra::{DMatrix, DVector};
use mpc_core::{
    Limits, ModelPattern, Mpc, MpcConfig, SlackPenalty, SolverSettings, Weight, discretize_zoh,
};

const CYLINDERS: usize = 4;
const AREA_EXTEND: f64 = 1.963e-3; // m^2, A_C1 (thesis Table 3.2)
const AREA_RETRACT: f64 = 1.348e-3; // m^2, A_C2
const VALVE_TIME_CONSTANT: f64 = 0.1; // s
const INTERVAL: f64 = 0.02; // s
const LENGTH_MIN: f64 = 1.2; // m
const LENGTH_MAX: f64 = 1.55; // m (stroke 0.35 m)
const VALVE_FLOW_MAX: f64 = 4.6e-4; // m^3/s
const PUMP_FLOW_MAX: f64 = 5e-4; // m^3/s, Q_p,max

/// Eq 3.26 for all cylinders, areas from the sign of each flow (eq 3.24).
fn continuous_model(flows: &[f64]) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut a = DMatrix::zeros(2 * CYLINDERS, 2 * CYLINDERS);
    let mut b = DMatrix::zeros(2 * CYLINDERS, CYLINDERS);
    for (i, flow) in flows.iter().enumerate() {
        let area = if *flow >= 0.0 {
            AREA_EXTEND
        } else {
            AREA_RETRACT
        };
        a[(i, CYLINDERS + i)] = 1.0 / area;
        a[(CYLINDERS + i, CYLINDERS + i)] = -1.0 / VALVE_TIME_CONSTANT;
        b[(CYLINDERS + i, i)] = 1.0 / VALVE_TIME_CONSTANT;
    }
    (a, b)
}

/// Reference lengths and flows at time `t`: slow sinusoids, some beyond the stroke.
fn reference(t: f64) -> Vec<f64> {
    let centre = 0.5 * (LENGTH_MIN + LENGTH_MAX);
    let (amplitude, omega, phase) = (
        [0.2, 0.1, 0.12, 0.19],
        [0.35, 0.45, 0.4, 0.55],
        [1.2, 1.0, 2.0, 3.5],
    );
    let mut out = vec![0.0; 2 * CYLINDERS];
    for i in 0..CYLINDERS {
        let angle = omega[i] * t + phase[i];
        out[i] = centre + amplitude[i] * angle.sin();
        let speed = amplitude[i] * omega[i] * angle.cos();
        out[CYLINDERS + i] = speed
            * if speed >= 0.0 {
                AREA_EXTEND
            } else {
                AREA_RETRACT
            };
    }
    out
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut q = vec![1e3; CYLINDERS];
    q.extend([1e6; CYLINDERS]);
    let mut lower = vec![LENGTH_MIN; CYLINDERS];
    lower.extend([-VALVE_FLOW_MAX; CYLINDERS]);
    let mut upper = vec![LENGTH_MAX; CYLINDERS];
    upper.extend([VALVE_FLOW_MAX; CYLINDERS]);
    // The discrete model's sparsity (only matters for the sparse Clarabel and OSQP backends).
    let (a_c, b_c) = continuous_model(&[1.0; CYLINDERS]);
    let (a, b) = discretize_zoh(&a_c, &b_c, INTERVAL)?;
    let config = MpcConfig {
        horizon: 10,
        state_weight: Weight::Diagonal(q),
        input_weight: Weight::Scalar(1.0),
        input_rate_weight: Weight::Scalar(1e6),
        state_limits: Some(Limits::new(lower, upper)),
        input_limits: Some(Limits::symmetric(&[VALVE_FLOW_MAX; CYLINDERS])),
        total_input_limit: Some(PUMP_FLOW_MAX),
        state_slack: SlackPenalty {
            quadratic: Some(Weight::Scalar(1e5)),
            linear: None,
        },
        model_pattern: Some(ModelPattern::from_models([(&a, &b)])),
        ..MpcConfig::new(2 * CYLINDERS, CYLINDERS)
    };
    let mut mpc = Mpc::new(config, SolverSettings::default())?;

    let mut x = vec![0.5 * (LENGTH_MIN + LENGTH_MAX); CYLINDERS];
    x.extend([0.0; CYLINDERS]);
    let mut u = vec![0.0; CYLINDERS];
    let mut csv = String::from("t_s");
    for name in [
        "length_m",
        "length_reference_m",
        "flow_m3_per_s",
        "input_m3_per_s",
    ] {
        for i in 1..=CYLINDERS {
            let _ = write!(csv, ",{name}_{i}");
        }
    }
    csv.push_str(",sum_abs_input_m3_per_s,max_slack,iterations,solve_time_s\n");

    let steps = 500;
    let (mut worst_tracking, mut worst_total, mut worst_slack, mut failures) =
        (0.0f64, 0.0f64, 0.0f64, 0);
    let (mut iterations, mut solve_time) = (0u32, 0.0f64);
    for step in 0..steps {
        let t = step as f64 * INTERVAL;
        for k in 1..=mpc.horizon() {
            let ahead = reference(t + k as f64 * INTERVAL);
            mpc.set_reference(k, &ahead)?;
            // Stage k-1 moves the state to stage k: schedule its area on the reference flow.
            mpc.set_stage_continuous_model(
                k - 1,
                &continuous_model(&ahead[CYLINDERS..]).0,
                &b_c,
                INTERVAL,
            )?;
        }
        let (stage_slack, stage_iterations, stage_time) = match mpc.solve(&x, &u) {
            Ok(solution) => {
                u.copy_from_slice(solution.first_input());
                (
                    solution.max_slack(),
                    solution.iterations(),
                    solution.solve_time().as_secs_f64(),
                )
            }
            Err(failure) => {
                eprintln!("step {step}: {failure}");
                failures += 1;
                u.copy_from_slice(failure.fallback_input);
                (0.0, 0, 0.0)
            }
        };
        let total: f64 = u.iter().map(|value| value.abs()).sum();
        worst_total = worst_total.max(total);
        worst_slack = worst_slack.max(stage_slack);
        iterations += stage_iterations;
        solve_time += stage_time;
        let now = reference(t);
        if t > 4.0 {
            // After the start-up transient, away from the limits the lengths track closely.
            for i in 0..CYLINDERS {
                if now[i] > LENGTH_MIN + 0.01 && now[i] < LENGTH_MAX - 0.01 {
                    worst_tracking = worst_tracking.max((x[i] - now[i]).abs());
                }
            }
        }
        let _ = write!(csv, "{t:.3}");
        for values in [&x[..CYLINDERS], &now[..CYLINDERS], &x[CYLINDERS..], &u[..]] {
            for value in values {
                let _ = write!(csv, ",{value:.6e}");
            }
        }
        let _ = writeln!(
            csv,
            ",{total:.6e},{stage_slack:.3e},{stage_iterations},{stage_time:.6e}"
        );

        // Plant: the same model, area on the sign of the actual flow, held input over h.
        let (a, b) = discretize_zoh(&continuous_model(&x[CYLINDERS..]).0, &b_c, INTERVAL)?;
        let next = &a * DVector::from_column_slice(&x) + &b * DVector::from_column_slice(&u);
        x.copy_from_slice(next.as_slice());
    }

    println!(
        "{steps} steps of {} ms, 4 cylinders, horizon {}",
        INTERVAL * 1e3,
        mpc.horizon()
    );
    println!(
        "  largest tracking error inside the stroke after 4 s: {:.2} mm",
        worst_tracking * 1e3
    );
    println!(
        "  largest sum |u|: {:.3} L/min (pump limit {:.3} L/min)",
        worst_total * 6e4,
        PUMP_FLOW_MAX * 6e4
    );
    println!("  largest slack used: {worst_slack:.2e} (state units)");
    println!(
        "  mean {:.1} iterations, mean solve time {:.3} ms, {failures} failures",
        f64::from(iterations) / steps as f64,
        solve_time / steps as f64 * 1e3
    );
    let directory = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../target")
        .join("mpc-core-example");
    std::fs::create_dir_all(&directory)?;
    let path = directory.canonicalize()?.join("cylinders.csv");
    std::fs::write(&path, csv)?;
    println!("  wrote {}", path.display());
    Ok(())
}
