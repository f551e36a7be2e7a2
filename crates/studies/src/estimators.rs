//! The thesis's finite differences against the controller's Kalman filter on the noisy square
//! (thesis 6.2, "filtering or estimation methods"), each over a sweep of the MPC's rate penalty
//! S: the thesis argues that S works as a low-pass filter on the flow references; does the
//! filter allow a smaller S?
//!
//! The two scenarios differ only in their estimator. For each estimator and each S the closed
//! loop runs the square; the figures ([`Row`]) are the largest and RMS |operator path - tool|,
//! the total variation of the flow references, the RMS error of the flow estimate the MPC starts
//! from (Q_hat against the true valve flow), and the pump energy per metre.

use std::fmt::Write as _;

use serde::Serialize;
use sim_harness::closed_loop::{self, Record};
use sim_harness::scenario::Setup;

use crate::{Error, Result};

/// The scenarios of the default comparison (relative to the workspace root): the noisy square
/// with finite differences, and with the Kalman filter.
pub const DEFAULT_SCENARIOS: [&str; 2] = [
    "scenarios/square/noise.ron",
    "scenarios/square/noise_kalman.ron",
];

/// The rate penalties of the default sweep (the scenarios' is 1e6).
pub const DEFAULT_RATE_WEIGHTS: [f64; 6] = [1e7, 1e6, 1e5, 1e4, 1e3, 0.0];

/// Largest number of runs of one sweep (two estimators times the rate penalties).
pub const MAX_RUNS: usize = 40;

/// The estimators' names, in the order of [`run`]'s scenarios.
pub const ESTIMATORS: [&str; 2] = ["finite differences", "Kalman"];

/// The figures of one run of the sweep (SI units).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// The estimator (one of [`ESTIMATORS`]).
    pub estimator: &'static str,
    /// The MPC's rate penalty S.
    pub rate_weight: f64,
    /// Whether the run reached the end of its script.
    pub completed: bool,
    /// Largest |operator path - tool| in the x/z plane \[m\].
    pub max_error_m: f64,
    /// RMS of the same \[m\].
    pub rms_error_m: f64,
    /// Sum over intervals and valves of |u_k - u_(k-1)| \[m^3/s\].
    pub total_variation_m3_s: f64,
    /// RMS over the run and the four valves of |Q_hat - Q| \[m^3/s\].
    pub flow_estimate_rms_m3_s: f64,
    /// Pump energy per metre of tool path \[J/m\] (`None` when the tool hardly moved).
    pub energy_per_metre_j_m: Option<f64>,
}

/// RMS over the run of |Q_hat - Q| over the four valves \[m^3/s\].
pub fn flow_estimate_rms(records: &[Record]) -> f64 {
    let n = (records.len() * 4).max(1) as f64;
    let sum: f64 = records
        .iter()
        .flat_map(|r| (0..4).map(move |i| (r.estimated_flows[i] - r.valve_flows[i]).powi(2)))
        .sum();
    (sum / n).sqrt()
}

/// Runs `finite_difference` and `kalman` (the same square with either estimator) at each rate
/// penalty of `rate_weights`, finite differences first; `progress(done, total, running)` before
/// each run and once at the end.
///
/// # Errors
/// Two scenarios with the same estimator, more than [`MAX_RUNS`] runs, a rate penalty the
/// scenario refuses, or a run that fails.
pub fn run(
    finite_difference: &Setup,
    kalman: &Setup,
    rate_weights: &[f64],
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<Vec<Row>> {
    if finite_difference.scenario.estimator == kalman.scenario.estimator {
        return Err(Error::Scenario {
            case: kalman.scenario.name.clone(),
            message: format!(
                "uses the same estimator as `{}`",
                finite_difference.scenario.name
            ),
        });
    }
    let total = 2 * rate_weights.len();
    if total > MAX_RUNS {
        return Err(Error::Invalid {
            field: "rate_weights".into(),
            value: rate_weights.len() as f64,
            expected: format!("at most {} rate weights ({MAX_RUNS} runs)", MAX_RUNS / 2),
        });
    }
    let mut rows = Vec::with_capacity(total);
    for (base, estimator) in [finite_difference, kalman].into_iter().zip(ESTIMATORS) {
        for &rate_weight in rate_weights {
            let mut setup = base.clone();
            setup.scenario.mpc.rate_weight = rate_weight;
            setup.scenario.validate()?;
            progress(
                rows.len(),
                total,
                &format!("{estimator}, S = {rate_weight:e}"),
            );
            let result = closed_loop::run(&setup, &mut |_| {})?;
            let s = &result.summary;
            rows.push(Row {
                estimator,
                rate_weight,
                completed: s.completed,
                max_error_m: s.max_position_error_xz_m,
                rms_error_m: s.rms_position_error_xz_m,
                total_variation_m3_s: s.flow_reference_total_variation_m3_s,
                flow_estimate_rms_m3_s: flow_estimate_rms(&result.records),
                energy_per_metre_j_m: s.energy.pump_energy_per_metre_j_m,
            });
        }
    }
    progress(total, total, "");
    Ok(rows)
}

/// The rows as CSV (SI units; an empty cell for an energy per metre without travel): the file
/// `estimators.csv` of `cargo xtask estimators`.
pub fn csv(rows: &[Row]) -> String {
    let mut csv = String::from(
        "estimator,rate_weight,completed,max_error_m,rms_error_m,flow_reference_total_variation_m3_s,flow_estimate_rms_m3_s,pump_energy_per_metre_j_m\n",
    );
    for r in rows {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{}",
            r.estimator,
            r.rate_weight,
            u8::from(r.completed),
            r.max_error_m,
            r.rms_error_m,
            r.total_variation_m3_s,
            r.flow_estimate_rms_m3_s,
            r.energy_per_metre_j_m
                .map_or(String::new(), |v| v.to_string()),
        );
    }
    csv
}

/// The rows as a markdown report in mm, L/min and kJ/m: the file `estimators.md` of
/// `cargo xtask estimators`.
pub fn markdown(rows: &[Row]) -> String {
    const MM: f64 = 1e3;
    const L_MIN: f64 = 6e4;
    let mut md = String::from(
        "# Finite differences against the Kalman filter on the noisy square\n\nWritten by `cargo xtask estimators`. Error: |operator path - tool| in the x/z plane. Flow estimate: RMS of Q_hat (the MPC's initial state) - true valve flow over the four valves.\n\n| estimator | S | completed | max error [mm] | RMS error [mm] | flow reference total variation [L/min] | flow estimate RMS error [L/min] | pump energy per metre [kJ/m] |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            md,
            "| {} | {:e} | {} | {:.2} | {:.2} | {:.1} | {:.3} | {} |",
            r.estimator,
            r.rate_weight,
            if r.completed { "yes" } else { "no" },
            r.max_error_m * MM,
            r.rms_error_m * MM,
            r.total_variation_m3_s * L_MIN,
            r.flow_estimate_rms_m3_s * L_MIN,
            r.energy_per_metre_j_m
                .map_or_else(|| "-".to_owned(), |v| format!("{:.2}", v * 1e-3)),
        );
    }
    md
}
