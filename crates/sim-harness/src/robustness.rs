//! The closed loop's robustness over the whole machine (the thesis's section 5.1.2
//! asks for it): a Morris screening and a Monte Carlo run over the uncertain parameters of the
//! four actuators, the pump, the fluid, the tool and the sensors, each evaluation a closed-loop
//! run of a scenario (the noisy square by default).
//!
//! - [`RobustnessProblem`]: the problem file (RON, `scenarios/robustness/`): the scenario and the
//!   uncertain parameters with their ranges and scales (a [`sensitivity::Parameter`] each).
//! - Parameter names ([`PARAMETER_NAMES`]): a per-actuator Table 3.1 parameter of cylinder i
//!   (1 to 4) is `<name>.<i>` (`tau_v.1`, `c_v.3`, `f_c.2`, `c_l.4`, `m_p.1`); the system-wide
//!   ones keep their names (`tau_ls`, `c_s`, `dp_ls`, `beta`); `tool_mass` \[kg\] is the tool's
//!   mass (its inertia scaled with it); `length_std` \[m\] and `pressure_std` \[Pa\] are the
//!   sensors' true noise. Table 3.1's `f_ext` has no place here: gravity on the arm (and the
//!   tool's mass) sets the cylinder forces.
//! - [`MachineStudy`]: the scenario loaded once; [`MachineStudy::metrics`] is the model
//!   `Fn(&[f64]) -> Result<Vec<f64>>`: the plant at the point, the controller with the
//!   scenario's nominal model and data sheet (it knows nothing of the point), the closed loop
//!   run, [`METRIC_NAMES`] returned.
//! - [`StudyDesign`]: the runs of a study: a Morris design (the `sensitivity` crate) followed by
//!   `samples` Monte Carlo points drawn uniformly in the unit cube (ChaCha8, seeded) and mapped
//!   by each parameter's scale (eqs 3.20-3.21); one table, so one shard split covers both.
//! - [`analyse`]: the Morris indices of every metric (mu*, sigma, the bootstrap confidence of
//!   mu*) and the Monte Carlo distribution ([`MonteCarloSummary`]: quantiles of the errors, the
//!   probability of completing with its Wilson interval).
//!
//! Metrics of a run (SI): `max_error` \[m\], the largest distance in the x-z plane between the
//! operator's reference and the tool; `rms_error` \[m\], its root mean square over the run;
//! `completed` (1 or 0), whether the run reached the end of the script; `safe_stops`, the
//! supervisor's safe stops; `pump_energy` \[J\], the hydraulic energy the pump delivered over
//! the run, `int P_s Q_p dt` (the summary's [`crate::closed_loop::EnergySummary::pump_energy_j`],
//! integrated by the plant over its own steps; a run that stopped early has the energy of the
//! part it ran). A run whose plant cannot be integrated (or whose setting the controller
//! refuses) is a failed run: its row is NaN and its reason is kept.
//!
//! The sensor noise keeps the scenario's seed in every run (common random numbers): the
//! differences between runs are the parameters' doing, not the noise's draw.
//!
//! Results are reproducible: each run depends on its point only and is written back by index
//! ([`sensitivity::evaluate_rows`]), so the outputs are bit-identical for any thread count and
//! the shards of a split stack to the outputs of one process.

use std::ops::Range;
use std::path::{Path, PathBuf};

use arm_control::supervisor::{EventDetail, EventKind};
use arm_control::{CartesianController, Controller, ControllerConfig};
use arm_kinematics::Robot;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sensitivity::morris::{AnalysisSettings, MorrisAnalysis, MorrisDesign, MorrisSettings};
use sensitivity::{Evaluation, Parameter, ParameterSpace, Table};
use serde::{Deserialize, Serialize};

use crate::closed_loop::{self, RunResult, Stepper};
use crate::error::{Error, Result};
use crate::operator::Operator;
use crate::plant::SimulatedMachine;
use crate::scenario::Setup;

/// The metrics of a run, in the order of [`MachineStudy::metrics`].
pub const METRIC_NAMES: [&str; 5] = [
    "max_error",
    "rms_error",
    "completed",
    "safe_stops",
    "pump_energy",
];

/// The per-actuator Table 3.1 parameters, written `<name>.<i>` for cylinder i = 1..4.
pub const ACTUATOR_PARAMETERS: [&str; 5] = ["tau_v", "c_v", "f_c", "c_l", "m_p"];

/// The system-wide Table 3.1 parameters (pump and fluid).
pub const SYSTEM_PARAMETERS: [&str; 4] = ["tau_ls", "c_s", "dp_ls", "beta"];

/// Every parameter name a problem may use, `<name>.i` standing for `.1` to `.4`.
pub const PARAMETER_NAMES: &str = "tau_v.i, c_v.i, f_c.i, c_l.i, m_p.i (i = 1..4), tau_ls, c_s, dp_ls, beta, tool_mass, length_std, pressure_std";

/// Most Monte Carlo samples a study may draw, whatever the command line allows (each is a
/// closed-loop run; the design is kept in memory).
pub const MAX_SAMPLES: usize = 10_000_000;

/// The number of worker threads of the current rayon pool (the evaluation's parallelism; set
/// by `RAYON_NUM_THREADS`), for reports.
pub fn worker_threads() -> usize {
    rayon::current_num_threads()
}

/// The unit of a metric, for labels.
pub fn metric_unit(metric: &str) -> &'static str {
    match metric {
        "max_error" | "rms_error" => "m",
        "pump_energy" => "J",
        _ => "-",
    }
}

/// A robustness problem file: the scenario each run plays and the uncertain parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobustnessProblem {
    /// The scenario (sim-harness RON), relative to the problem file.
    pub scenario: PathBuf,
    /// The uncertain parameters ([`PARAMETER_NAMES`]), SI units.
    pub parameters: Vec<Parameter>,
}

/// Largest problem file read \[bytes\].
pub const MAX_PROBLEM_BYTES: u64 = 1 << 20;

impl RobustnessProblem {
    /// Reads a problem file (a regular file of at most [`MAX_PROBLEM_BYTES`]).
    pub fn load(path: &Path) -> Result<Self> {
        let text = config_io::read_text(path, MAX_PROBLEM_BYTES)?;
        Ok(config_io::from_ron_str(&text, &path.display().to_string())?)
    }
}

/// Where a parameter of the study acts.
#[derive(Debug, Clone, PartialEq)]
enum Target {
    /// A system-wide Table 3.1 parameter.
    System(String),
    /// A per-actuator Table 3.1 parameter of actuator `.0` (0-based).
    Actuator(usize, String),
    /// The tool's mass \[kg\].
    ToolMass,
    /// The true standard deviation of the length sensors \[m\].
    LengthNoise,
    /// The true standard deviation of the pressure sensors \[Pa\].
    PressureNoise,
}

fn target(name: &str) -> Result<Target> {
    let unknown = || Error::UnknownParameter {
        name: name.to_owned(),
        expected: PARAMETER_NAMES.to_owned(),
    };
    match name {
        "tool_mass" => return Ok(Target::ToolMass),
        "length_std" => return Ok(Target::LengthNoise),
        "pressure_std" => return Ok(Target::PressureNoise),
        n if SYSTEM_PARAMETERS.contains(&n) => return Ok(Target::System(n.to_owned())),
        _ => {}
    }
    let (base, index) = name.rsplit_once('.').ok_or_else(unknown)?;
    let index: usize = index.parse().map_err(|_| unknown())?;
    if !ACTUATOR_PARAMETERS.contains(&base) || !(1..=4).contains(&index) {
        return Err(unknown());
    }
    Ok(Target::Actuator(index - 1, base.to_owned()))
}

/// The study of one scenario over a parameter space of the whole machine. Plain data and
/// `Sync`: shared by reference by every rayon task.
#[derive(Debug, Clone)]
pub struct MachineStudy {
    base: Setup,
    controller_config: ControllerConfig,
    space: ParameterSpace,
    targets: Vec<Target>,
}

impl MachineStudy {
    /// The study of `space` on the loaded scenario `base`. Every name must be one of
    /// [`PARAMETER_NAMES`], and both ends of every range must be accepted by the plant (each
    /// checked alone, the others at the scenario's values), so that a bad range is refused
    /// before anything runs, with the parameter and the value named.
    pub fn new(base: Setup, space: ParameterSpace) -> Result<Self> {
        let targets = space
            .parameters()
            .iter()
            .map(|p| target(&p.name))
            .collect::<Result<Vec<_>>>()?;
        let controller_config = base.scenario.controller_config();
        let study = Self {
            base,
            controller_config,
            space,
            targets,
        };
        for (parameter, target) in study.space.parameters().iter().zip(&study.targets) {
            for value in [parameter.min, parameter.max] {
                let mut setup = study.base.clone();
                apply(&mut setup, target, value).map_err(|e| Error::Parse {
                    source_name: format!("parameter `{}`", parameter.name),
                    message: e.to_string(),
                })?;
            }
        }
        Ok(study)
    }

    /// Loads a problem file and its scenario (relative to the problem file).
    pub fn load(problem: &Path) -> Result<Self> {
        let file = RobustnessProblem::load(problem)?;
        let source = problem.display().to_string();
        let space = ParameterSpace::new(file.parameters).map_err(|e| Error::Parse {
            source_name: source.clone(),
            message: e.to_string(),
        })?;
        let base = problem.parent().unwrap_or_else(|| Path::new("."));
        let setup = Setup::load(&base.join(&file.scenario))?;
        Self::new(setup, space).map_err(|e| Error::Parse {
            source_name: source,
            message: e.to_string(),
        })
    }

    /// The parameter space.
    pub fn space(&self) -> &ParameterSpace {
        &self.space
    }

    /// The scenario as loaded (the controller's view of the machine).
    pub fn setup(&self) -> &Setup {
        &self.base
    }

    /// The scenario with the plant, the tool and the sensors at `point` (one value per
    /// parameter, SI units). The controller's settings are not part of it: see [`Self::run`].
    pub fn setup_at(&self, point: &[f64]) -> Result<Setup> {
        if point.len() != self.space.len() {
            return Err(Error::invalid(
                "point",
                point.len() as f64,
                format!(
                    "one value per parameter of the study ({})",
                    self.space.len()
                ),
            ));
        }
        let mut setup = self.base.clone();
        for ((parameter, target), &value) in
            self.space.parameters().iter().zip(&self.targets).zip(point)
        {
            apply(&mut setup, target, value).map_err(|e| Error::Parse {
                source_name: format!("parameter `{}`", parameter.name),
                message: e.to_string(),
            })?;
        }
        Ok(setup)
    }

    /// The machine of [`Self::setup_at`] and the controller of the scenario as loaded
    /// (nominal model and sensor data sheet), started at the machine's first measurement.
    fn start(&self, setup: &Setup) -> Result<(SimulatedMachine, CartesianController)> {
        let mut machine = SimulatedMachine::new(setup)?;
        let mut controller = CartesianController::new(
            self.controller_config.clone(),
            &self.base.robot,
            &self.base.nominal_hydraulics,
        )?;
        controller.reset_at(&machine.first_measurement(), &setup.initial_lengths)?;
        Ok((machine, controller))
    }

    /// The closed-loop run at `point` with everything recorded: the machine of
    /// [`Self::setup_at`], the controller of the scenario as loaded (nominal model and sensor
    /// data sheet).
    pub fn run(&self, point: &[f64]) -> Result<RunResult> {
        let setup = self.setup_at(point)?;
        let (mut machine, mut controller) = self.start(&setup)?;
        closed_loop::run_with(&setup, &mut machine, &mut controller, &mut |_| {})
    }

    /// The model of the study: [`METRIC_NAMES`] of the run at `point`, the same numbers bit
    /// for bit as [`run_metrics`] of [`Self::run`] (see [`scored_run`]).
    pub fn metrics(&self, point: &[f64]) -> Result<Vec<f64>> {
        let setup = self.setup_at(point)?;
        let (mut machine, mut controller) = self.start(&setup)?;
        Ok(scored_run(&setup, &mut machine, &mut controller)?.to_vec())
    }

    /// Evaluates the rows `rows` of `inputs` on the current rayon pool (see
    /// [`sensitivity::evaluate_rows`]); `progress(done, total)` after every run.
    pub fn evaluate_rows(
        &self,
        inputs: &Table,
        rows: Range<usize>,
        progress: impl Fn(usize, usize) + Sync,
    ) -> sensitivity::Result<Evaluation> {
        let names: Vec<String> = METRIC_NAMES.iter().map(|s| (*s).to_owned()).collect();
        sensitivity::evaluate_rows(inputs, rows, &names, |x| self.metrics(x), progress)
    }
}

/// [`METRIC_NAMES`] of a finished run.
pub fn run_metrics(run: &RunResult) -> [f64; 5] {
    [
        run.summary.max_position_error_xz_m,
        run.summary.rms_position_error_xz_m,
        // The study's `completed`: the script ran to its end and the arm was not left
        // stopped (whether the path was travelled within the scenario's tolerance is the
        // error's business here).
        if run.summary.safety.script_ended && !run.summary.safety.stopped_at_end {
            1.0
        } else {
            0.0
        },
        run.summary.safety.safe_stops as f64,
        run.summary.energy.pump_energy_j,
    ]
}

/// [`METRIC_NAMES`] of the closed-loop run of `setup` on `machine` with `controller`
/// (started), accumulated interval by interval as [`closed_loop::run_with`] runs it (the same
/// [`Stepper`], operator and stop rules): the same numbers, bit for bit, as [`run_metrics`] of
/// that run's result, without what the study does not use: the records (about 0.6 kB per
/// interval), the supervision log and the summary's other figures (contour errors, pressures,
/// tipping margins, timing). The sums run in the records' order, so they round alike.
///
/// # Errors
/// As [`closed_loop::run_with`].
pub fn scored_run(
    setup: &Setup,
    machine: &mut SimulatedMachine,
    controller: &mut dyn Controller,
) -> Result<[f64; 5]> {
    let scenario = &setup.scenario;
    let h = scenario.control_interval_s;
    let operator = Operator::new(&scenario.operator)?;
    let steps = scenario.steps()?;
    let mut stepper = Stepper::new(setup)?;
    let (mut max, mut sum_sq, mut energy) = (0.0_f64, 0.0, 0.0);
    let mut intervals = 0usize;
    // Safe stops as the summary counts them: a stop opens, the next resumption closes it.
    let (mut safe_stops, mut stopped) = (0usize, false);
    let mut stopped_early = false;
    for k in 0..steps {
        let t = k as f64 * h;
        let interval = stepper.step(machine, controller, operator.command(t, h), None)?;
        let r = &interval.record;
        let e = (r.reference[0] - r.pose[0]).hypot(r.reference[1] - r.pose[1]);
        max = max.max(e);
        sum_sq += e * e;
        energy += r.pump_energy_j;
        intervals += 1;
        for event in controller.events() {
            match (event.kind, &event.detail) {
                (EventKind::SafeStop, EventDetail::Stop(_)) => {
                    safe_stops += 1;
                    stopped = true;
                }
                (EventKind::Resumed, _) => stopped = false,
                _ => {}
            }
        }
        if interval.stop_reason.is_some() {
            stopped_early = true;
            break;
        }
    }
    let completed = !stopped_early && intervals == steps && !stopped;
    Ok([
        max,
        (sum_sq / intervals.max(1) as f64).sqrt(),
        if completed { 1.0 } else { 0.0 },
        safe_stops as f64,
        energy,
    ])
}

/// Sets one study parameter on `setup`.
fn apply(setup: &mut Setup, target: &Target, value: f64) -> Result<()> {
    let finite_non_negative = |field: &str| {
        if value.is_finite() && value >= 0.0 {
            Ok(())
        } else {
            Err(Error::invalid(field, value, "a finite number >= 0"))
        }
    };
    match target {
        Target::System(name) => setup.plant_hydraulics.set_table_3_1(name, value)?,
        Target::Actuator(index, name) => setup
            .plant_hydraulics
            .set_table_3_1_actuator(*index, name, value)?,
        Target::ToolMass => {
            finite_non_negative("tool_mass")?;
            let mut description = setup.robot.description().clone();
            let old = description.tool.mass;
            if old > 0.0 {
                description.tool.inertia *= value / old;
            }
            description.tool.mass = value;
            setup.robot = Robot::from_description(description)?;
        }
        Target::LengthNoise => {
            finite_non_negative("length_std")?;
            setup.scenario.sensors.length_std_m = value;
        }
        Target::PressureNoise => {
            finite_non_negative("pressure_std")?;
            setup.scenario.sensors.pressure_std_pa = value;
        }
    }
    Ok(())
}

/// The runs of a study: a Morris design, then the Monte Carlo points, in one table.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyDesign {
    /// The Morris design (its rows are the first rows of [`Self::inputs`]).
    pub morris: MorrisDesign,
    /// Every run's point, SI units: the Morris design's rows, then the Monte Carlo samples.
    pub inputs: Table,
}

impl StudyDesign {
    /// Draws the Morris design of `settings` and `samples` Monte Carlo points (seed
    /// `monte_carlo_seed`) over `space`. The total is checked against `settings.max_runs`
    /// and `samples` against [`MAX_SAMPLES`] before anything is allocated.
    pub fn generate(
        space: &ParameterSpace,
        settings: MorrisSettings,
        samples: usize,
        monte_carlo_seed: u64,
    ) -> Result<Self> {
        let morris_runs = settings.runs(space.len())?;
        if samples > MAX_SAMPLES {
            return Err(Error::invalid(
                "samples",
                samples as f64,
                format!("at most {MAX_SAMPLES} Monte Carlo samples"),
            ));
        }
        let total = morris_runs.saturating_add(samples);
        if total > settings.max_runs {
            return Err(Error::invalid(
                "runs",
                total as f64,
                format!(
                    "at most {} runs (Morris {morris_runs} + Monte Carlo {samples})",
                    settings.max_runs
                ),
            ));
        }
        let morris = MorrisDesign::generate(space, settings)?;
        let monte_carlo = monte_carlo_points(space, samples, monte_carlo_seed)?;
        let inputs = Table::concat(&[morris.physical().clone(), monte_carlo])?;
        Ok(Self { morris, inputs })
    }

    /// The rows of the Morris design in [`Self::inputs`].
    pub fn morris_rows(&self) -> Range<usize> {
        0..self.morris.physical().rows()
    }

    /// The rows of the Monte Carlo samples in [`Self::inputs`].
    pub fn monte_carlo_rows(&self) -> Range<usize> {
        self.morris.physical().rows()..self.inputs.rows()
    }
}

/// `samples` points drawn uniformly in the unit cube (ChaCha8 seeded with `seed`, 53 random
/// bits per coordinate) and mapped onto the parameters' ranges by their scales.
pub fn monte_carlo_points(space: &ParameterSpace, samples: usize, seed: u64) -> Result<Table> {
    let k = space.len();
    let cells = samples
        .checked_mul(k)
        .filter(|&c| c <= MAX_SAMPLES.saturating_mul(64))
        .ok_or_else(|| Error::invalid("samples", samples as f64, "fewer samples"))?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data = Vec::with_capacity(cells);
    let mut unit = vec![0.0; k];
    let mut physical = vec![0.0; k];
    for _ in 0..samples {
        for u in &mut unit {
            *u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        }
        space.to_physical_into(&unit, &mut physical);
        data.extend_from_slice(&physical);
    }
    Ok(Table::new(space.names(), data)?)
}

/// Quantiles and moments of one metric over the Monte Carlo runs that have it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Distribution {
    /// The metric.
    pub metric: String,
    /// Runs with a value.
    pub count: usize,
    /// Mean (NaN without values).
    pub mean: f64,
    /// Sample standard deviation (NaN below two values).
    pub std: f64,
    /// Smallest value.
    pub min: f64,
    /// 5 % quantile (linear interpolation between order statistics).
    pub p05: f64,
    /// Median.
    pub p50: f64,
    /// 95 % quantile.
    pub p95: f64,
    /// Largest value.
    pub max: f64,
}

/// The value at quantile `q` of sorted values (linear interpolation, NaN if empty).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let pos = q * (n - 1) as f64;
            let i = pos.floor() as usize;
            let j = (i + 1).min(n - 1);
            sorted[i] + (pos - i as f64) * (sorted[j] - sorted[i])
        }
    }
}

impl Distribution {
    /// The distribution of `values` (non-finite values are left out).
    pub fn of(metric: &str, values: &[f64]) -> Self {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let mean = if n == 0 {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / n as f64
        };
        let std = if n < 2 {
            f64::NAN
        } else {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        };
        Self {
            metric: metric.to_owned(),
            count: n,
            mean,
            std,
            min: v.first().copied().unwrap_or(f64::NAN),
            p05: quantile(&v, 0.05),
            p50: quantile(&v, 0.5),
            p95: quantile(&v, 0.95),
            max: v.last().copied().unwrap_or(f64::NAN),
        }
    }
}

/// The Monte Carlo part of a study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MonteCarloSummary {
    /// Samples drawn.
    pub samples: usize,
    /// Runs that failed as a whole (no metrics).
    pub failed_runs: usize,
    /// Runs that completed the script.
    pub completed: usize,
    /// completed / (samples - failed_runs): the probability of completing (NaN without runs).
    pub p_complete: f64,
    /// The 95 % Wilson score interval of `p_complete`.
    pub p_complete_interval: [f64; 2],
    /// Every metric's distribution.
    pub metrics: Vec<Distribution>,
}

/// The 95 % Wilson score interval of `successes` in `n` trials (NaN without trials).
pub fn wilson_interval(successes: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [f64::NAN, f64::NAN];
    }
    let z = 1.959_963_984_540_054_f64;
    let n = n as f64;
    let p = successes as f64 / n;
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z / (1.0 + z * z / n) * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

impl MonteCarloSummary {
    /// The summary of the Monte Carlo outputs `outputs` (columns [`METRIC_NAMES`]).
    pub fn of(outputs: &Table) -> Self {
        let column = |name: &str| -> Vec<f64> {
            outputs
                .column_index(name)
                .map(|c| (0..outputs.rows()).map(|r| outputs.value(r, c)).collect())
                .unwrap_or_default()
        };
        let completed_column = column("completed");
        let evaluated = completed_column.iter().filter(|v| v.is_finite()).count();
        let completed = completed_column.iter().filter(|&&v| v == 1.0).count();
        let metrics = outputs
            .names()
            .iter()
            .map(|name| Distribution::of(name, &column(name)))
            .collect();
        Self {
            samples: outputs.rows(),
            failed_runs: outputs.rows() - evaluated,
            completed,
            p_complete: if evaluated == 0 {
                f64::NAN
            } else {
                completed as f64 / evaluated as f64
            },
            p_complete_interval: wilson_interval(completed, evaluated),
            metrics,
        }
    }
}

/// The analysis of a study's outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustnessAnalysis {
    /// The Morris indices of every metric.
    pub morris: MorrisAnalysis,
    /// The Monte Carlo distribution.
    pub monte_carlo: MonteCarloSummary,
    /// The Monte Carlo outputs (one row per sample, [`METRIC_NAMES`]).
    pub monte_carlo_outputs: Table,
}

/// Analyses the outputs of every run of `design` (one row per row of `design.inputs`).
pub fn analyse(
    design: &StudyDesign,
    outputs: &Table,
    settings: &AnalysisSettings,
) -> Result<RobustnessAnalysis> {
    if outputs.rows() != design.inputs.rows() {
        return Err(Error::invalid(
            "outputs",
            outputs.rows() as f64,
            format!("one row per run of the design ({})", design.inputs.rows()),
        ));
    }
    let morris_outputs = outputs.slice_rows(design.morris_rows())?;
    let morris =
        sensitivity::morris::analyze(design.morris.trajectories(), &morris_outputs, settings)?;
    let monte_carlo_outputs = outputs.slice_rows(design.monte_carlo_rows())?;
    Ok(RobustnessAnalysis {
        morris,
        monte_carlo: MonteCarloSummary::of(&monte_carlo_outputs),
        monte_carlo_outputs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_map_onto_their_targets() {
        assert_eq!(
            target("tau_v.1").ok(),
            Some(Target::Actuator(0, "tau_v".into()))
        );
        assert_eq!(
            target("m_p.4").ok(),
            Some(Target::Actuator(3, "m_p".into()))
        );
        assert_eq!(target("beta").ok(), Some(Target::System("beta".into())));
        assert_eq!(target("tool_mass").ok(), Some(Target::ToolMass));
        for bad in [
            "tau_v", "tau_v.0", "tau_v.5", "beta.1", "f_ext", "c_v.x", "",
        ] {
            let e = target(bad).expect_err(bad).to_string();
            assert!(e.contains(bad) && e.contains("tool_mass"), "{e}");
        }
    }

    #[test]
    fn quantiles_and_wilson_interval_match_hand_values() {
        let d = Distribution::of("x", &[4.0, f64::NAN, 1.0, 3.0, 2.0, 5.0]);
        assert_eq!(d.count, 5);
        assert_eq!((d.min, d.p50, d.max, d.mean), (1.0, 3.0, 5.0, 3.0));
        // 5 % of the way from the 1st to the 5th order statistic: 1 + 0.05 * 4.
        assert!((d.p05 - 1.2).abs() < 1e-12 && (d.p95 - 4.8).abs() < 1e-12);
        assert!((d.std - 2.5_f64.sqrt()).abs() < 1e-12);
        // Wilson, 8 of 10 at 95 %: 0.4902 .. 0.9433 (Newcombe 1998, table I).
        let [lo, hi] = wilson_interval(8, 10);
        assert!(
            (lo - 0.4902).abs() < 1e-4 && (hi - 0.9433).abs() < 1e-4,
            "{lo} {hi}"
        );
        assert!(wilson_interval(0, 0)[0].is_nan());
    }

    #[test]
    fn monte_carlo_points_cover_the_ranges_by_scale() -> Result<()> {
        let space = ParameterSpace::new(vec![
            Parameter::new("a", 2.0, 4.0, sensitivity::Scale::Linear),
            Parameter::new("b", 1e-15, 1e-11, sensitivity::Scale::Log),
        ])?;
        let t = monte_carlo_points(&space, 4000, 7)?;
        assert_eq!(t.rows(), 4000);
        let col = |c: usize| (0..t.rows()).map(|r| t.value(r, c)).collect::<Vec<_>>();
        let a = col(0);
        assert!(a.iter().all(|&v| (2.0..4.0).contains(&v)));
        let mean_a = a.iter().sum::<f64>() / 4000.0;
        assert!((mean_a - 3.0).abs() < 0.05, "{mean_a}");
        // A log range: half the draws below the geometric mean 1e-13.
        let below = col(1).iter().filter(|&&v| v < 1e-13).count();
        assert!((1800..2200).contains(&below), "{below}");
        // The same seed draws the same points; another seed others.
        assert_eq!(monte_carlo_points(&space, 4000, 7)?, t);
        assert_ne!(monte_carlo_points(&space, 4000, 8)?, t);
        Ok(())
    }
}
