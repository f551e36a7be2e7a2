//! The closed loop's robustness over the whole machine (`docs/robustness.md`): a Morris
//! screening and a Monte Carlo run over the uncertain parameters of the four actuators, the
//! pump, the fluid, the tool and the sensors (`scenarios/robustness/machine.ron`), each run a
//! closed-loop scenario, in one process or as shards of a batch job whose outputs are merged.
//!
//! The runs and their metrics are `sim_harness::robustness`'s ([`MachineStudy`],
//! [`StudyDesign`], [`analyse`]); this module plans a study ([`plan`]), evaluates it whole or by
//! shard ([`evaluate`], [`ShardReport`]) and assembles its report ([`RobustnessReport`], the
//! shape of `robustness.json`).

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::Path;

use sensitivity::morris::{
    AnalysisSettings, MetricAnalysis, MorrisReport, MorrisSettings, THESIS_LEVELS,
};
use sensitivity::{Shard, Table};
use serde::Serialize;
use sim_harness::robustness::{
    MachineStudy, MonteCarloSummary, RobustnessAnalysis, RobustnessProblem, StudyDesign, analyse,
};

use crate::Result;

/// The default problem (relative to the workspace root): the noisy square over 27 parameters.
pub const DEFAULT_PROBLEM: &str = "scenarios/robustness/machine.ron";

/// The size and seeds of a study.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Settings {
    /// Morris trajectories r (r (k + 1) closed-loop runs).
    pub r: usize,
    /// Monte Carlo samples (0: the Morris study alone).
    pub samples: usize,
    /// Seed of the Morris design and of the bootstrap; the Monte Carlo samples use seed + 1.
    pub seed: u64,
    /// Largest number of runs, Morris and Monte Carlo together.
    pub max_runs: usize,
}

impl Settings {
    /// The Morris design's settings (the thesis's levels).
    pub fn morris(&self) -> MorrisSettings {
        MorrisSettings::new(self.r, THESIS_LEVELS, None, self.seed).with_max_runs(self.max_runs)
    }

    /// The seed of the Monte Carlo samples.
    pub fn monte_carlo_seed(&self) -> u64 {
        self.seed.wrapping_add(1)
    }
}

/// A study loaded and counted, before anything is drawn.
#[derive(Debug)]
pub struct Plan {
    /// The scenario, the parameter space and the closed loop of every run.
    pub study: MachineStudy,
    /// The Morris design's runs.
    pub morris_runs: usize,
    /// Every run: the Morris design's, then the Monte Carlo samples.
    pub runs: usize,
}

/// Loads the problem file and counts the runs of `settings` (no design drawn yet).
///
/// # Errors
/// A problem file that cannot be read or is invalid, or settings the Morris design refuses.
pub fn plan(problem: &Path, settings: &Settings) -> Result<Plan> {
    let study = MachineStudy::load(problem)?;
    let morris = settings.morris();
    morris.validate()?;
    let morris_runs = morris.runs(study.space().len())?;
    Ok(Plan {
        study,
        morris_runs,
        runs: morris_runs.saturating_add(settings.samples),
    })
}

impl Plan {
    /// Draws the study's design: the Morris trajectories, then the Monte Carlo samples.
    ///
    /// # Errors
    /// More runs than `settings.max_runs`, or more samples than the study allows.
    pub fn design(&self, settings: &Settings) -> Result<StudyDesign> {
        Ok(StudyDesign::generate(
            self.study.space(),
            settings.morris(),
            settings.samples,
            settings.monte_carlo_seed(),
        )?)
    }
}

/// A run that failed (its outputs are NaN).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Failure {
    /// The run's row in the design.
    pub run: usize,
    /// Why.
    pub reason: String,
}

/// The rows `rows` of `design` evaluated on the rayon pool: their outputs (one row each, NaN
/// where a run failed) and the failures; `progress(done, total)` after every run.
///
/// # Errors
/// A row range outside the design.
pub fn evaluate(
    plan: &Plan,
    design: &StudyDesign,
    rows: Range<usize>,
    progress: impl Fn(usize, usize) + Sync,
) -> Result<(Table, Vec<Failure>)> {
    let evaluation = plan.study.evaluate_rows(&design.inputs, rows, progress)?;
    let failures = evaluation
        .failures
        .iter()
        .map(|f| Failure {
            run: f.run,
            reason: f.reason.clone(),
        })
        .collect();
    Ok((evaluation.outputs, failures))
}

/// The wall time of a shard.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ShardTiming {
    /// From the start of the command \[s\].
    pub wall_time_s: f64,
    /// Runs per second of wall time.
    pub runs_per_s: f64,
    /// Worker threads.
    pub threads: usize,
}

/// What a shard writes beside its outputs (`shard.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ShardReport {
    /// `I/N`.
    pub shard: String,
    /// The design's rows it evaluated, `[start, end)`.
    pub rows: [usize; 2],
    /// The design's rows in all.
    pub design_rows: usize,
    /// Its runs that failed.
    pub failed_runs: usize,
    /// Why they failed.
    pub failures: Vec<Failure>,
    /// Its wall time.
    pub timing: ShardTiming,
}

/// How long a study took, and how it was evaluated (one process, or merged shards).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Timing {
    /// The evaluation's wall time \[s\] (one process).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub evaluation_wall_time_s: Option<f64>,
    /// The shards merged (`--merge`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub merged_shards: Option<usize>,
    /// Runs per second of the evaluation (one process).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub runs_per_s: Option<f64>,
    /// Worker threads (one process).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub threads: Option<usize>,
    /// From the start of the command to the report \[s\].
    pub wall_time_s: f64,
}

/// The report of a whole study (`robustness.json`). Its fields are in alphabetical order, as
/// the file has always had them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobustnessReport {
    /// The Monte Carlo distribution of every metric and the probability of completing.
    pub monte_carlo: MonteCarloSummary,
    /// The seed of the Monte Carlo samples.
    pub monte_carlo_seed: u64,
    /// mu*, sigma and the confidence of mu* per metric and parameter.
    pub morris: MorrisReport,
    /// The Morris design's runs.
    pub morris_runs: usize,
    /// The uncertain parameters.
    pub parameters: Vec<String>,
    /// The problem file.
    pub problem: String,
    /// Morris trajectories.
    pub r: usize,
    /// The parameters of each metric by mu*, largest first.
    pub ranking_by_mu_star: BTreeMap<String, Vec<String>>,
    /// Every run.
    pub runs: usize,
    /// Monte Carlo samples.
    pub samples: usize,
    /// The scenario file, as the problem names it.
    pub scenario: String,
    /// The Morris design's seed.
    pub seed: u64,
    /// Wall time.
    pub timing: Timing,
}

/// The parameters of `metric` ordered by mu*, largest first (NaN last).
pub fn ranking(metric: &MetricAnalysis) -> Vec<(String, f64)> {
    let mut ranked: Vec<(String, f64)> = metric
        .indices
        .iter()
        .map(|i| (i.name.clone(), i.mu_star))
        .collect();
    ranked.sort_by(|a, b| match (a.1.is_nan(), b.1.is_nan()) {
        (false, false) => b.1.total_cmp(&a.1),
        (x, y) => x.cmp(&y),
    });
    ranked
}

/// Analyses the outputs of every run of `design` (the bootstrap seeded with the design's seed).
///
/// # Errors
/// Outputs that do not match the design.
pub fn analyse_outputs(
    settings: &Settings,
    design: &StudyDesign,
    outputs: &Table,
) -> Result<RobustnessAnalysis> {
    let analysis = AnalysisSettings {
        seed: settings.seed,
        ..AnalysisSettings::default()
    };
    Ok(analyse(design, outputs, &analysis)?)
}

/// The Monte Carlo samples with their outputs, one table (the inputs' columns, then the
/// metrics').
///
/// # Errors
/// Tables that do not fit together.
pub fn monte_carlo_table(design: &StudyDesign, analysis: &RobustnessAnalysis) -> Result<Table> {
    let inputs = design.inputs.slice_rows(design.monte_carlo_rows())?;
    let mut names = inputs.names().to_vec();
    names.extend(analysis.monte_carlo_outputs.names().iter().cloned());
    let mut joined = Table::with_columns(names)?;
    for (x, y) in inputs
        .iter_rows()
        .zip(analysis.monte_carlo_outputs.iter_rows())
    {
        let row: Vec<f64> = x.iter().chain(y).copied().collect();
        joined.push_row(&row)?;
    }
    Ok(joined)
}

/// The report of the study of `problem` with `settings`.
pub fn report(
    problem: &Path,
    settings: &Settings,
    design: &StudyDesign,
    analysis: &RobustnessAnalysis,
    timing: Timing,
) -> RobustnessReport {
    let ranking_by_mu_star = analysis
        .morris
        .metrics
        .iter()
        .map(|m| {
            let names = ranking(m).into_iter().map(|(n, _)| n).collect();
            (m.metric.clone(), names)
        })
        .collect();
    RobustnessReport {
        monte_carlo: analysis.monte_carlo.clone(),
        monte_carlo_seed: settings.monte_carlo_seed(),
        morris: analysis.morris.report(settings.seed),
        morris_runs: design.morris_rows().len(),
        parameters: analysis.morris.parameters.clone(),
        problem: problem.display().to_string(),
        r: settings.r,
        ranking_by_mu_star,
        runs: design.inputs.rows(),
        samples: settings.samples,
        scenario: RobustnessProblem::load(problem)
            .map(|p| p.scenario.display().to_string())
            .unwrap_or_default(),
        seed: settings.seed,
        timing,
    }
}

/// The report of shard `shard` of `design`, which evaluated `rows` in `wall_time_s`.
pub fn shard_report(
    shard: Shard,
    design: &StudyDesign,
    rows: Range<usize>,
    failures: Vec<Failure>,
    wall_time_s: f64,
) -> ShardReport {
    ShardReport {
        shard: shard.to_string(),
        rows: [rows.start, rows.end],
        design_rows: design.inputs.rows(),
        failed_runs: failures.len(),
        failures,
        timing: ShardTiming {
            wall_time_s,
            runs_per_s: rows.len() as f64 / wall_time_s,
            threads: sim_harness::robustness::worker_threads(),
        },
    }
}
