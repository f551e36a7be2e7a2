//! The thesis-sized problem (section 3.4 with the weights of section 4.2), shared by the tests,
//! the benchmark and the example: four cylinders with the first-order model of eq 3.26, state
//! `x = [L_1..L_4, Q_1..Q_4]` (m, m^3/s), input `u` = valve flow references (m^3/s).
//!
//! Numbers: `A_C1 = 1.963e-3 m^2`, `A_C2 = 1.348e-3 m^2` (Table 3.2), valve time constant
//! `tau_v = 0.1 s` (Table 3.1, mid-range), `h = 20 ms`, strokes of `x_c,max = 0.35 m` (Table
//! 3.2) from `L_min = 1.2 m`, valve limit `4.6e-4 m^3/s` (= c_d w_a x_v,max sqrt(2 dP_LS / rho)
//! with Table 3.2 values), pump limit `Q_p,max = 5e-4 m^3/s`.
#![allow(dead_code)]

use mpc_core::nalgebra::DMatrix;
use mpc_core::{Limits, ModelPattern, MpcConfig, SlackPenalty, Weight};

/// Number of cylinders.
pub const CYLINDERS: usize = 4;
/// States: lengths and flows.
pub const STATES: usize = 2 * CYLINDERS;
/// Cap-side piston area, m^2.
pub const AREA_EXTEND: f64 = 1.963e-3;
/// Rod-side piston area, m^2.
pub const AREA_RETRACT: f64 = 1.348e-3;
/// Valve time constant, s.
pub const VALVE_TIME_CONSTANT: f64 = 0.1;
/// Control interval, s.
pub const INTERVAL: f64 = 0.02;
/// Shortest cylinder length, m.
pub const LENGTH_MIN: f64 = 1.2;
/// Longest cylinder length, m.
pub const LENGTH_MAX: f64 = 1.55;
/// Valve flow limit, m^3/s.
pub const VALVE_FLOW_MAX: f64 = 4.6e-4;
/// Pump flow limit, m^3/s.
pub const PUMP_FLOW_MAX: f64 = 5e-4;

/// The controller configuration of section 4.2: N = 10, Q = diag(1000 x4, 1e6 x4), R = I,
/// S = 1e6 I, Lambda = 1e5, P_f = Q, all in SI.
pub fn thesis_config() -> MpcConfig {
    config(CYLINDERS, 10)
}

/// The configuration of section 4.2 for `cylinders` cylinders on one pump (twice the flow for
/// eight) and horizon `horizon`.
pub fn config(cylinders: usize, horizon: usize) -> MpcConfig {
    let mut q = vec![1000.0; cylinders];
    q.extend(vec![1e6; cylinders]);
    let mut lower = vec![LENGTH_MIN; cylinders];
    lower.extend(vec![-VALVE_FLOW_MAX; cylinders]);
    let mut upper = vec![LENGTH_MAX; cylinders];
    upper.extend(vec![VALVE_FLOW_MAX; cylinders]);
    MpcConfig {
        horizon,
        state_weight: Weight::Diagonal(q),
        terminal_weight: None,
        input_weight: Weight::Scalar(1.0),
        input_rate_weight: Weight::Scalar(1e6),
        state_limits: Some(Limits::new(lower, upper)),
        input_limits: Some(Limits::symmetric(&vec![VALVE_FLOW_MAX; cylinders])),
        total_input_limit: Some(PUMP_FLOW_MAX * cylinders as f64 / CYLINDERS as f64),
        state_slack: SlackPenalty {
            quadratic: Some(Weight::Scalar(1e5)),
            linear: None,
        },
        model_pattern: Some(pattern_for(cylinders)),
        ..MpcConfig::new(2 * cylinders, cylinders)
    }
}

/// The continuous model of eq 3.26 for all cylinders, the area of each scheduled on the sign of
/// its flow (eq 3.24).
pub fn continuous_model(flows: &[f64]) -> (DMatrix<f64>, DMatrix<f64>) {
    let cylinders = flows.len();
    let mut a = DMatrix::zeros(2 * cylinders, 2 * cylinders);
    let mut b = DMatrix::zeros(2 * cylinders, cylinders);
    for i in 0..cylinders {
        let area = if flows[i] >= 0.0 {
            AREA_EXTEND
        } else {
            AREA_RETRACT
        };
        a[(i, cylinders + i)] = 1.0 / area;
        a[(cylinders + i, cylinders + i)] = -1.0 / VALVE_TIME_CONSTANT;
        b[(cylinders + i, i)] = 1.0 / VALVE_TIME_CONSTANT;
    }
    (a, b)
}

/// The sparsity of the discrete model: per cylinder, `L <- L, Q` and `Q <- Q`; `B` feeds `L`
/// and `Q` of its own cylinder.
pub fn pattern() -> ModelPattern {
    pattern_for(CYLINDERS)
}

/// `pattern` for `cylinders` cylinders.
pub fn pattern_for(cylinders: usize) -> ModelPattern {
    let (a, b) = mpc_core::discretize_zoh(
        &continuous_model(&vec![1.0; cylinders]).0,
        &continuous_model(&vec![1.0; cylinders]).1,
        INTERVAL,
    )
    .expect("valid model");
    ModelPattern::from_models([(&a, &b)])
}

/// A reference that exercises every constraint: sinusoidal lengths that leave the stroke at
/// their extremes (soft state limits), with speeds whose flows together exceed the pump (total
/// limit) and individually approach the valve limit. Returns `[L_ref, Q_ref]` at time `t`.
pub fn reference(t: f64) -> [f64; STATES] {
    let mut out = [0.0; STATES];
    reference_for(t, &mut out);
    out
}

/// `reference` for `out.len() / 2` cylinders (beyond the fourth, the first four's again at
/// other frequencies and phases).
pub fn reference_for(t: f64, out: &mut [f64]) {
    let cylinders = out.len() / 2;
    let centre = 0.5 * (LENGTH_MIN + LENGTH_MAX);
    let amplitude = [0.2, 0.1, 0.12, 0.19];
    let omega = [0.35, 0.45, 0.4, 0.55];
    let phase = [1.2, 1.0, 2.0, 3.5];
    for i in 0..cylinders {
        let (j, round) = (i % 4, (i / 4) as f64);
        let (amplitude, omega) = (amplitude[j], omega[j] * (1.0 + 0.3 * round));
        let angle = omega * t + phase[j] + 0.7 * round;
        out[i] = centre + amplitude * angle.sin();
        let speed = amplitude * omega * angle.cos();
        let area = if speed >= 0.0 {
            AREA_EXTEND
        } else {
            AREA_RETRACT
        };
        out[cylinders + i] = speed * area;
    }
}

/// The initial state: mid-stroke, at rest.
pub fn initial_state() -> [f64; STATES] {
    let mut x = [0.0; STATES];
    for value in x.iter_mut().take(CYLINDERS) {
        *value = 0.5 * (LENGTH_MIN + LENGTH_MAX);
    }
    x
}

/// One control step's data, recorded so that several solvers can replay the same sequence.
#[derive(Clone, Debug)]
pub struct StepRecord {
    /// Discrete model per stage, `(A_k, B_k)`, areas scheduled on the sign of the reference
    /// flow at that stage.
    pub models: Vec<(DMatrix<f64>, DMatrix<f64>)>,
    /// `x_ref[1..=N]`, stage-major.
    pub references: Vec<f64>,
    /// Measured state.
    pub x0: Vec<f64>,
    /// Last applied input.
    pub u_prev: Vec<f64>,
}

/// Sets the step's data into a controller.
pub fn load(mpc: &mut mpc_core::Mpc, record: &StepRecord) {
    for (stage, (a, b)) in record.models.iter().enumerate() {
        mpc.set_stage_model(stage, a, b).expect("valid model");
    }
    mpc.set_reference_trajectory(&record.references)
        .expect("valid references");
}

/// Runs `steps` closed-loop steps with `mpc` (plant = the scheduled first-order model itself,
/// areas from the sign of the actual flow) and records each step's data.
pub fn record_closed_loop(mpc: &mut mpc_core::Mpc, steps: usize) -> Vec<StepRecord> {
    let horizon = mpc.horizon();
    let cylinders = mpc.input_dimension();
    let states = 2 * cylinders;
    let mut x = vec![0.5 * (LENGTH_MIN + LENGTH_MAX); cylinders];
    x.extend(vec![0.0; cylinders]);
    let mut u_prev = vec![0.0; cylinders];
    let mut ahead = vec![0.0; states];
    let mut records = Vec::with_capacity(steps);
    for step in 0..steps {
        let t = step as f64 * INTERVAL;
        let mut references = Vec::with_capacity(horizon * states);
        let mut models = Vec::with_capacity(horizon);
        for k in 0..horizon {
            reference_for(t + (k + 1) as f64 * INTERVAL, &mut ahead);
            references.extend_from_slice(&ahead);
            let (ac, bc) = continuous_model(&ahead[cylinders..]);
            models.push(mpc_core::discretize_zoh(&ac, &bc, INTERVAL).expect("valid model"));
        }
        let record = StepRecord {
            models,
            references,
            x0: x.clone(),
            u_prev: u_prev.clone(),
        };
        load(mpc, &record);
        let u = match mpc.solve(&record.x0, &record.u_prev) {
            Ok(solution) => solution.first_input().to_vec(),
            Err(failure) => failure.fallback_input.to_vec(),
        };
        records.push(record);
        // Plant: the same first-order model, areas on the sign of the current flow.
        let (ac, bc) = continuous_model(&x[cylinders..]);
        let (a, b) = mpc_core::discretize_zoh(&ac, &bc, INTERVAL).expect("valid model");
        let next = &a * mpc_core::nalgebra::DVector::from_column_slice(&x)
            + &b * mpc_core::nalgebra::DVector::from_column_slice(&u);
        x = next.as_slice().to_vec();
        u_prev = u;
    }
    records
}
