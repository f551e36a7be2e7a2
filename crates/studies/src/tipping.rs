//! The tipping margin of the machine under three null-space objectives (thesis 6.2): the centre
//! of mass towards the middle of the support polygon (`ik_qp::NullSpaceObjective::CentreOfMass`,
//! as the scenario files say), the thesis's W pulling the cylinders to their start lengths
//! (eq 3.31: `ik_qp::NullSpaceConfig`'s defaults, W = diag(100, 100, 1, 1), k = 1), and none
//! (the minimum-norm solution).
//!
//! The margin is the distance of the ground projection of the whole machine's centre of mass
//! (chassis, arm, tool; `arm_kinematics::Robot::balance` at the true lengths) from the nearest
//! edge of the support polygon, at every control interval.

use std::fmt::Write as _;

use ik_qp::{NullSpaceConfig, NullSpaceObjective};
use nalgebra::Vector4;
use serde::Serialize;
use sim_harness::closed_loop;
use sim_harness::scenario::Setup;

use crate::{Error, Result};

/// The scenarios of the default comparison (relative to the workspace root): the square and
/// the far reach with a 250 kg tool.
pub const DEFAULT_SCENARIOS: [&str; 2] = [
    "scenarios/square/centre_of_mass.ron",
    "scenarios/square/far_reach_heavy_tool.ron",
];

/// Most scenarios of one comparison.
pub const MAX_SCENARIOS: usize = 8;

/// The null-space objectives compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Objective {
    /// The scenario's own: the centre of mass towards the middle of the support polygon.
    CentreOfMass,
    /// The thesis's W towards the start lengths (`NullSpaceConfig::default()`).
    ThesisW,
    /// No null-space objective.
    None,
}

impl Objective {
    /// The three objectives, in the order of a comparison.
    pub const ALL: [Self; 3] = [Self::CentreOfMass, Self::ThesisW, Self::None];

    /// The objective's name in tables and legends.
    pub fn label(self) -> &'static str {
        match self {
            Self::CentreOfMass => "centre of mass",
            Self::ThesisW => "W (thesis)",
            Self::None => "none",
        }
    }

    /// `setup` with this objective (its desired lengths kept).
    pub fn apply(self, setup: &Setup) -> Setup {
        let mut setup = setup.clone();
        let null_space = &mut setup.scenario.ik.null_space;
        match self {
            Self::CentreOfMass => {}
            Self::ThesisW => {
                *null_space = NullSpaceConfig {
                    desired_lengths: null_space.desired_lengths,
                    ..NullSpaceConfig::default()
                };
            }
            Self::None => null_space.enabled = false,
        }
        setup
    }
}

/// The figures of one run (SI units).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Run {
    /// The scenario's name.
    pub case: String,
    /// The objective.
    pub objective: Objective,
    /// Whether the run reached the end of its script.
    pub completed: bool,
    /// (time \[s\], tipping margin \[m\]) at every control interval.
    pub margins: Vec<(f64, f64)>,
    /// Largest |operator path - tool| in the x/z plane \[m\].
    pub max_error_m: f64,
    /// Pump energy per metre of tool path \[J/m\] (`None` when the tool hardly moved).
    pub energy_per_metre_j_m: Option<f64>,
}

impl Run {
    /// The smallest margin \[m\] (infinite without intervals).
    pub fn min_margin_m(&self) -> f64 {
        self.margins
            .iter()
            .map(|m| m.1)
            .fold(f64::INFINITY, f64::min)
    }

    /// The mean margin \[m\].
    pub fn mean_margin_m(&self) -> f64 {
        self.margins.iter().map(|m| m.1).sum::<f64>() / self.margins.len().max(1) as f64
    }

    /// The margin at the end \[m\] (NaN without intervals).
    pub fn final_margin_m(&self) -> f64 {
        self.margins.last().map_or(f64::NAN, |m| m.1)
    }
}

/// Runs every scenario of `setups` (each with the centre-of-mass objective) under each
/// [`Objective`], scenario by scenario; `progress(done, total, running)` before each run and once
/// at the end.
///
/// # Errors
/// More than [`MAX_SCENARIOS`] scenarios, a scenario without the centre-of-mass objective, a run
/// that fails or a configuration whose balance cannot be computed.
pub fn run(setups: &[Setup], progress: &mut dyn FnMut(usize, usize, &str)) -> Result<Vec<Run>> {
    if setups.len() > MAX_SCENARIOS {
        return Err(Error::Invalid {
            field: "scenarios".into(),
            value: setups.len() as f64,
            expected: format!("at most {MAX_SCENARIOS} scenarios"),
        });
    }
    for setup in setups {
        let null_space = &setup.scenario.ik.null_space;
        if !matches!(
            null_space.objective,
            NullSpaceObjective::CentreOfMass { .. }
        ) || !null_space.enabled
        {
            return Err(Error::Scenario {
                case: setup.scenario.name.clone(),
                message: "the scenario must use the centre-of-mass objective (ik.null_space.objective: CentreOfMass(...))".into(),
            });
        }
    }
    let total = Objective::ALL.len() * setups.len();
    let mut runs = Vec::with_capacity(total);
    for setup in setups {
        for objective in Objective::ALL {
            let setup = objective.apply(setup);
            let case = setup.scenario.name.clone();
            progress(runs.len(), total, &format!("{case}, {}", objective.label()));
            let result = closed_loop::run(&setup, &mut |_| {})?;
            let mut margins = Vec::with_capacity(result.records.len());
            for r in &result.records {
                let balance = setup
                    .robot
                    .balance(&Vector4::from(r.lengths), 0.0)
                    .map_err(|e| Error::Scenario {
                        case: case.clone(),
                        message: format!("the balance at t = {} s: {e}", r.time),
                    })?;
                margins.push((r.time, balance.margin));
            }
            let s = &result.summary;
            runs.push(Run {
                case,
                objective,
                completed: s.completed,
                margins,
                max_error_m: s.max_position_error_xz_m,
                energy_per_metre_j_m: s.energy.pump_energy_per_metre_j_m,
            });
        }
    }
    progress(total, total, "");
    Ok(runs)
}

/// The margins over time as CSV (SI units): the file `tipping.csv` of `cargo xtask tipping`.
pub fn csv(runs: &[Run]) -> String {
    let mut csv = String::from("case,objective,time_s,tipping_margin_m\n");
    for r in runs {
        for (t, m) in &r.margins {
            let _ = writeln!(csv, "{},{},{t},{m}", r.case, r.objective.label());
        }
    }
    csv
}

/// The runs as a markdown report in mm and kJ/m: the file `tipping.md` of
/// `cargo xtask tipping`.
pub fn markdown(runs: &[Run]) -> String {
    const MM: f64 = 1e3;
    let mut md = String::from(
        "# Tipping margin under three null-space objectives\n\nWritten by `cargo xtask tipping`. Margin: distance of the ground projection of the machine's centre of mass (chassis, arm, tool) from the nearest edge of the support polygon, at every control interval. Error: |operator path - tool| in the x/z plane.\n\n| case | objective | completed | smallest margin [mm] | mean margin [mm] | margin at the end [mm] | max error [mm] | pump energy per metre [kJ/m] |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in runs {
        let (min, mean, last) = (r.min_margin_m(), r.mean_margin_m(), r.final_margin_m());
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.2} | {} |",
            r.case,
            r.objective.label(),
            if r.completed { "yes" } else { "no" },
            min * MM,
            mean * MM,
            last * MM,
            r.max_error_m * MM,
            r.energy_per_metre_j_m
                .map_or_else(|| "-".to_owned(), |v| format!("{:.2}", v * 1e-3)),
        );
    }
    md
}
