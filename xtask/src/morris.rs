//! `cargo xtask morris`: Morris screening from the command line: the thesis's hydraulic study,
//! and SALib's file layout so that models run elsewhere can be screened here.
//!
//! - `morris [--r 200] [--seed S] [--out DIR]` runs the hydraulic study (section 3.1.3: the
//!   flow-controlled step test over the ten Table 3.1 parameters, rise time and RMSE) with a
//!   progress bar and writes `morris.json`, the design and outputs, the elementary effects and
//!   the convergence (CSV) and the figures (the mu*-sigma plane and the mu* convergence of each
//!   metric, the thesis's Figures 4.5-4.8, PNG) into `DIR` (default `target/morris`).
//! - `morris sample --problem P.ron --r R [--levels 4] [--delta D] [--seed S] [--out design.csv]`
//!   draws a design (stdout by default).
//! - `morris run --design design.csv --shard I/N [--out outputs.csv]` evaluates one contiguous
//!   slice of a design with the hydraulic model and writes its outputs (stdout by default), for
//!   batch schedulers; the shards' outputs concatenated in order are the whole design's.
//! - `morris analyze --problem P.ron --design design.csv --outputs outputs.csv [more.csv ...]
//!   [--seed S] [--plots DIR]` prints the indices as JSON (the shape of `morris.json`) and, with
//!   `--plots`, writes the mu*-sigma plane and the mu* convergence of every metric as PNG beside
//!   their data.
//!
//! Everything here is wiring: the method and the file formats live in the `sensitivity` crate,
//! the hydraulic model in `sim_harness::study`.

use crate::workspace_root;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Subcommand;
use sensitivity::files::ShardLabel;
use sensitivity::morris::{
    AnalysisSettings, Convergence, DEFAULT_MAX_RUNS, DEFAULT_SEED, MorrisAnalysis, MorrisDesign,
    MorrisSettings, ParameterIndices, THESIS_LEVELS, Trajectories, analyze,
};
use sensitivity::{ParameterSpace, Shard, Table, files};
use sim_harness::study::{HydraulicStudy, MorrisStudy, metric_unit};

use crate::limits::{FIGURE_BYTES, OutputLimit, check_count, csv_bytes};
use crate::output::{self, AtomicFile, Lock, OutputDir};
use crate::plot::{Panel, Series, save_png};
use crate::{args, progress};

/// Morris elementary-effects screening: the hydraulic study (no subcommand), or draw a design,
/// evaluate a shard of it, analyse a design's outputs.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    command: Option<Action>,
    #[command(flatten)]
    study: StudyArgs,
}

/// The `morris` subcommands.
#[derive(Debug, Subcommand)]
enum Action {
    /// Draw a Morris design (SALib's layout: a header of parameter names, trajectories of k + 1
    /// rows, physical units) and write it as CSV.
    Sample(SampleArgs),
    /// Evaluate one contiguous shard of a design with the hydraulic step-test model and write
    /// its outputs CSV (rise_time \[s\], rmse \[m\]; NaN for a failed run).
    Run(RunArgs),
    /// Analyse the outputs of a design: print mu, mu*, sigma, the mu* confidence and the number
    /// of elementary effects used, per metric and parameter, as JSON.
    Analyze(AnalyzeArgs),
}

/// The model of the hydraulic study: the step test and the parameter space.
#[derive(Debug, Clone, clap::Args)]
struct ModelArgs {
    /// Step-test parameter file (RON): the constants and settings of the test [default:
    /// scenarios/hydraulics/step_test.ron].
    #[arg(long)]
    params: Option<PathBuf>,
    /// Problem file (RON) with the swept parameters, a subset of tau_v, tau_ls, c_v, f_c, c_s,
    /// c_l, dp_ls, m_p, beta, f_ext in SI units [default: scenarios/morris/thesis_table_3_1.ron].
    #[arg(long)]
    problem: Option<PathBuf>,
    /// Largest number of samples per step test (duration / sample_interval + 1), checked before
    /// anything runs [default: the parameter file's `max_samples`, 1000000 if it has none].
    #[arg(long, value_parser = args::count::<2>)]
    max_samples: Option<usize>,
}

/// Limits on the size of a design (its runs) and of what a command writes.
#[derive(Debug, Clone, Copy, clap::Args)]
struct SizeLimits {
    /// Largest number of runs of a design, r (k + 1), checked before anything is drawn or run.
    #[arg(long, default_value_t = DEFAULT_MAX_RUNS, value_parser = args::count::<1>)]
    max_runs: usize,
    #[command(flatten)]
    output: OutputLimit,
}

/// The limit on the CSV files a command reads.
#[derive(Debug, Clone, Copy, clap::Args)]
struct InputLimit {
    /// Largest design or outputs file read \[MB\].
    #[arg(long, default_value_t = 1024, value_parser = args::count::<1>)]
    max_input_mb: usize,
}

impl InputLimit {
    fn bytes(self) -> u64 {
        (self.max_input_mb as u64).saturating_mul(1 << 20)
    }
}

/// Arguments of the hydraulic study (bare `cargo xtask morris`).
#[derive(Debug, clap::Args)]
struct StudyArgs {
    /// The number of trajectories r (r (k + 1) simulations; the thesis: 200).
    #[arg(long, default_value_t = 200, value_parser = args::count::<1>)]
    r: usize,
    /// Seed of the design (and of the bootstrap of the mu* confidence).
    #[arg(long, default_value_t = DEFAULT_SEED, value_parser = args::seed)]
    seed: u64,
    /// The number of grid levels p (the thesis: 4).
    #[arg(long, default_value_t = THESIS_LEVELS, value_parser = args::count::<2>)]
    levels: usize,
    /// The step Delta in unit space [default: 1/(p - 1), the thesis's 1/3].
    #[arg(long, value_parser = args::positive)]
    delta: Option<f64>,
    /// Output folder [default: target/morris in the workspace].
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    limits: SizeLimits,
}

/// Arguments of `morris run`.
#[derive(Debug, clap::Args)]
struct RunArgs {
    /// The design CSV (a header of parameter names; SI units; trajectories of k + 1 rows).
    #[arg(long)]
    design: PathBuf,
    /// The shard I/N to evaluate: rows floor(I n / N) .. floor((I + 1) n / N) of the n design
    /// rows, I counting from 0 (as SLURM_ARRAY_TASK_ID).
    #[arg(long, default_value = "0/1")]
    shard: Shard,
    /// Write the outputs here instead of to standard output.
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    limits: SizeLimits,
    #[command(flatten)]
    input: InputLimit,
}
/// Arguments of `morris sample`.
#[derive(Debug, clap::Args)]
struct SampleArgs {
    /// The problem file (RON): `(parameters: [(name: "x1", min: 0.0, max: 1.0, scale: Linear), ...])`.
    #[arg(long)]
    problem: PathBuf,
    /// The number of trajectories r (the design has r (k + 1) rows).
    #[arg(long, value_parser = args::count::<1>)]
    r: usize,
    /// The number of grid levels p.
    #[arg(long, default_value_t = THESIS_LEVELS, value_parser = args::count::<2>)]
    levels: usize,
    /// The step Delta in unit space, a multiple of 1/(p - 1). Default 1/(p - 1), as the thesis
    /// (1/3 for p = 4); SALib's default is p/(2(p - 1)).
    #[arg(long, value_parser = args::positive)]
    delta: Option<f64>,
    /// Seed of the design.
    #[arg(long, default_value_t = DEFAULT_SEED, value_parser = args::seed)]
    seed: u64,
    /// Write the design here instead of to standard output.
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    limits: SizeLimits,
}

/// Arguments of `morris analyze`.
#[derive(Debug, clap::Args)]
struct AnalyzeArgs {
    /// The problem file (RON) the design was drawn for.
    #[arg(long)]
    problem: PathBuf,
    /// The design CSV (a header of parameter names, in any order; or SALib's headerless file).
    #[arg(long)]
    design: PathBuf,
    /// The outputs CSV: a header of metric names and one row per design row; an empty or NaN
    /// cell is a failed run (in a file of one metric, a blank line). Several files must be the
    /// shards written by `morris run`, which say which rows they hold: they are put in shard
    /// order, and a shard given twice or missing, or a shard of another design, is refused.
    #[arg(long, required = true, num_args = 1..)]
    outputs: Vec<PathBuf>,
    /// Seed of the bootstrap of the mu* confidence.
    #[arg(long, default_value_t = DEFAULT_SEED, value_parser = args::seed)]
    seed: u64,
    /// Bootstrap resamples (SALib's default).
    #[arg(long, default_value_t = 100, value_parser = args::count::<2>)]
    resamples: usize,
    /// Confidence level of the mu* half-width.
    #[arg(long, default_value_t = 0.95, value_parser = args::open_fraction)]
    confidence: f64,
    /// Also write figures into this directory: per metric, the mu*-sigma plane and the mu*
    /// convergence (PNG), beside their data (morris.json, elementary_effects.csv, convergence.csv).
    #[arg(long)]
    plots: Option<PathBuf>,
    /// Largest number of bootstrap draws, resamples times the elementary effects of every
    /// metric, checked before the analysis runs.
    #[arg(long, default_value_t = 10_000_000_000, value_parser = args::count::<1>)]
    max_draws: usize,
    #[command(flatten)]
    output: OutputLimit,
    #[command(flatten)]
    input: InputLimit,
}

/// Runs `cargo xtask morris ...`.
pub fn run(args: Args) -> Result<()> {
    match args.command {
        Some(Action::Sample(a)) => sample(&a),
        Some(Action::Run(a)) => run_shard(&a),
        Some(Action::Analyze(a)) => analyze_files(&a),
        None => study(&args.study),
    }
}

impl ModelArgs {
    fn problem_path(&self) -> PathBuf {
        self.problem
            .clone()
            .unwrap_or_else(|| workspace_root().join("scenarios/morris/thesis_table_3_1.ron"))
    }

    /// Loads the step test and the space and computes the nominal trajectories.
    fn study(&self) -> Result<HydraulicStudy> {
        let params_path = self
            .params
            .clone()
            .unwrap_or_else(|| workspace_root().join("scenarios/hydraulics/step_test.ron"));
        let params = crate::step::load_params(&params_path, self.max_samples)?;
        let space = ParameterSpace::load(&self.problem_path())?;
        HydraulicStudy::new(params, space).with_context(|| {
            format!(
                "setting up the study of {} on {}",
                self.problem_path().display(),
                params_path.display()
            )
        })
    }
}

/// The data files of an analysis, written beside its figures (`morris.json` last).
const ANALYSIS_FILES: [&str; 3] = ["morris.json", "elementary_effects.csv", "convergence.csv"];

/// Removes the files an earlier analysis (and the files `extra`) left in `out`, the figures by
/// their pattern (this analysis may have other metrics).
fn remove_stale_analysis(out: &OutputDir, extra: &[&str]) -> Result<()> {
    for name in ANALYSIS_FILES.iter().chain(extra) {
        output::remove_stale(&[&out.path(name)])?;
    }
    output::remove_stale_matching(out.dir(), "mu_star_sigma_", ".png")?;
    output::remove_stale_matching(out.dir(), "convergence_", ".png")
}

/// The estimated sizes of the files of an analysis of `r` trajectories of `k` parameters with
/// `metrics` metrics: one line per elementary effect, one per metric and trajectory count, two
/// figures per metric.
fn analysis_sizes(r: usize, k: usize, metrics: usize) -> [(&'static str, u128); 3] {
    let (r, k, m) = (r as u128, k as u128, metrics as u128);
    [
        ("elementary_effects.csv", csv_bytes(r * k * m, 4)),
        ("convergence.csv", csv_bytes(r * m, k as usize + 2)),
        ("the figures", 2 * m * FIGURE_BYTES),
    ]
}

/// The hydraulic Morris study: design, evaluation with a progress bar, analysis, files.
fn study(args: &StudyArgs) -> Result<()> {
    let started = Instant::now();
    let out = OutputDir::lock(
        &args
            .out
            .clone()
            .unwrap_or_else(|| workspace_root().join("target/morris")),
    )?;
    remove_stale_analysis(&out, &["design.csv", "outputs.csv"])?;
    let study = args.model.study()?;
    let settings = MorrisSettings::new(args.r, args.levels, args.delta, args.seed)
        .with_max_runs(args.limits.max_runs);
    settings.validate()?;
    let k = study.space().len();
    let runs = settings
        .runs(k)
        .context("the design (the limit is raised with --max-runs)")?;
    let mut sizes = vec![
        ("design.csv", csv_bytes(runs as u128, k)),
        ("outputs.csv", csv_bytes(runs as u128, 2)),
    ];
    sizes.extend(analysis_sizes(args.r, k, 2));
    args.limits.output.check(&sizes, &format!("{runs} runs"))?;
    let bar = progress::bar(runs as u64, "morris");
    let analysis_settings = AnalysisSettings {
        seed: args.seed,
        ..AnalysisSettings::default()
    };
    let result = study.run_morris(settings, &analysis_settings, |done, _| {
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let report = result.report();
    let json = serde_json::to_string_pretty(&report)?;
    let design = result.design.physical();
    write_table_file(&out.path("design.csv"), design, None)?;
    // The whole design's outputs, labelled as its only shard so that `morris analyze` can
    // check they belong to this design.
    let label = ShardLabel::new(Shard::new(0, 1)?, design);
    write_table_file(
        &out.path("outputs.csv"),
        &result.evaluation.outputs,
        Some(&label),
    )?;
    write_data(out.dir(), &result.analysis)?;
    // The figures show the RMSE in mm (its effects are in m per unit range in the files).
    let mm = |m: &str| if m == "rmse" { 1e3 } else { 1.0 };
    let figures = write_figures(out.dir(), &in_plot_units(&result.analysis, mm), |m| {
        format!("{} per unit range", plot_unit(m))
    })?;
    // The summary last: it is there only when the rest is.
    output::write_atomically(&out.path("morris.json"), format!("{json}\n"))?;
    print_summary(
        &result,
        out.dir(),
        &figures,
        started.elapsed().as_secs_f64(),
    );
    Ok(())
}

/// The unit of a study metric in the figures.
fn plot_unit(metric: &str) -> &'static str {
    match metric {
        "rmse" => "mm",
        other => metric_unit(other),
    }
}

/// A copy of `analysis` with every metric's effects, indices and convergence multiplied by
/// `scale(metric)` (the factor from SI to the figures' unit).
pub fn in_plot_units(analysis: &MorrisAnalysis, scale: impl Fn(&str) -> f64) -> MorrisAnalysis {
    let mut scaled = analysis.clone();
    for metric in &mut scaled.metrics {
        let s = scale(&metric.metric);
        metric.effects.iter_mut().for_each(|e| *e *= s);
        for i in &mut metric.indices {
            i.mu *= s;
            i.mu_star *= s;
            i.sigma *= s;
            i.mu_star_conf *= s;
        }
        for curve in &mut metric.convergence.mu_star {
            curve.iter_mut().for_each(|v| *v *= s);
        }
    }
    scaled
}

fn print_summary(result: &MorrisStudy, out: &Path, figures: &[PathBuf], total_s: f64) {
    let a = &result.analysis;
    println!(
        "morris: {} runs (r = {}, k = {}), {} failed, {} implausible; {:.2} s evaluation, {} rayon threads ({:.0} runs/s), {:.2} s in all",
        a.runs,
        a.trajectories,
        a.parameters.len(),
        a.failed_runs,
        result.implausible_runs.len(),
        result.evaluation_wall_time_s,
        result.threads,
        result.runs_per_second(),
        total_s
    );
    for failure in result.evaluation.failures.iter().take(10) {
        println!(
            "  failed run {} (design row): {}",
            failure.run,
            crate::text::for_terminal(&failure.reason)
        );
    }
    for warning in a.warnings() {
        println!("  warning: {}", crate::text::for_terminal(&warning));
    }
    if result.evaluation.failures.len() > 10 {
        println!(
            "  ... and {} more (all in morris.json)",
            result.evaluation.failures.len() - 10
        );
    }
    for metric in &a.metrics {
        let unit = plot_unit(&metric.metric);
        let scale = if unit == "mm" { 1e3 } else { 1.0 };
        println!(
            "  {:<10} {:>12} {:>12} {:>12} {:>12} {:>5}",
            metric.metric,
            format!("mu [{unit}]"),
            format!("mu* [{unit}]"),
            format!("sigma [{unit}]"),
            "conf",
            "n"
        );
        let mut order: Vec<&ParameterIndices> = metric.indices.iter().collect();
        order.sort_by(|x, y| y.mu_star.total_cmp(&x.mu_star));
        for i in order {
            println!(
                "  {:<10} {:>12.4} {:>12.4} {:>12.4} {:>12.4} {:>5}",
                i.name,
                i.mu * scale,
                i.mu_star * scale,
                i.sigma * scale,
                i.mu_star_conf * scale,
                i.n_effects
            );
        }
    }
    println!("results in {}", out.display());
    for f in figures {
        println!("  {}", f.display());
    }
}

/// Locks the single output file `path`, if any, and removes what an earlier run left there.
fn lock_output(path: Option<&Path>) -> Result<Option<Lock>> {
    let Some(path) = path else { return Ok(None) };
    let lock = Lock::file(path)?;
    output::remove_stale(&[path])?;
    Ok(Some(lock))
}

/// Writes `table` (with its shard label, if any) to `path` atomically (also `robustness`'s).
pub fn write_table_file(path: &Path, table: &Table, label: Option<&ShardLabel>) -> Result<()> {
    let mut file = AtomicFile::create(path)?;
    files::write_outputs(&mut file, table, label)
        .with_context(|| format!("writing {}", path.display()))?;
    file.commit()
}

/// `morris run`: one shard of a design through the hydraulic model.
fn run_shard(args: &RunArgs) -> Result<()> {
    let started = Instant::now();
    let study = args.model.study()?;
    let design = files::read_design_limited(&args.design, study.space(), args.input.bytes())?;
    let rows = args.shard.rows(design.rows());
    check_count(
        rows.len() as f64,
        args.limits.max_runs,
        "runs",
        &format!("--shard {} of {} design rows", args.shard, design.rows()),
        "--max-runs",
    )?;
    args.limits.output.check_csv(
        &[("the outputs", rows.len() as u128, 2)],
        &format!("{} runs", rows.len()),
    )?;
    // Another run writing the same file is refused before this one runs, and an earlier
    // run's file goes: a failed run leaves none.
    let _lock = lock_output(args.out.as_deref())?;
    let bar = progress::bar(rows.len() as u64, &format!("shard {}", args.shard));
    let evaluation = study.evaluate_rows(&design, rows.clone(), |done, _| {
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let label = ShardLabel::new(args.shard, &design);
    match &args.out {
        Some(path) => write_table_file(path, &evaluation.outputs, Some(&label))?,
        None => files::write_outputs(std::io::stdout().lock(), &evaluation.outputs, Some(&label))?,
    }
    eprintln!(
        "morris run: shard {} = design rows {}..{} of {} ({} runs), {} failed, {:.2} s",
        args.shard,
        rows.start,
        rows.end,
        design.rows(),
        rows.len(),
        evaluation.failures.len(),
        started.elapsed().as_secs_f64()
    );
    for failure in &evaluation.failures {
        eprintln!(
            "  failed run {} (design row): {}",
            failure.run,
            crate::text::for_terminal(&failure.reason)
        );
    }
    Ok(())
}

fn sample(args: &SampleArgs) -> Result<()> {
    let space = ParameterSpace::load(&args.problem)?;
    let settings = MorrisSettings::new(args.r, args.levels, args.delta, args.seed)
        .with_max_runs(args.limits.max_runs);
    let runs = settings
        .runs(space.len())
        .context("the design (the limit is raised with --max-runs)")?;
    args.limits.output.check_csv(
        &[("the design", runs as u128, space.len())],
        &format!("{runs} runs"),
    )?;
    let _lock = lock_output(args.out.as_deref())?;
    let design = MorrisDesign::generate(&space, settings)?;
    match &args.out {
        Some(path) => write_table_file(path, design.physical(), None)?,
        None => files::write_table(std::io::stdout().lock(), design.physical())?,
    }
    eprintln!(
        "morris sample: {} runs = {} trajectories x {} points, p = {}, delta = {:.6}, seed {}",
        design.physical().rows(),
        args.r,
        space.len() + 1,
        settings.levels,
        settings.delta,
        args.seed
    );
    Ok(())
}

fn analyze_files(args: &AnalyzeArgs) -> Result<()> {
    let space = ParameterSpace::load(&args.problem)?;
    let design = files::read_design_limited(&args.design, &space, args.input.bytes())?;
    let trajectories = Trajectories::from_physical(&space, &design)
        .with_context(|| format!("reading {}", args.design.display()))?;
    let outputs = files::read_outputs_for(&args.outputs, &design, args.input.bytes())?;
    let (r, k, m) = (
        trajectories.trajectories(),
        trajectories.parameters(),
        outputs.columns(),
    );
    check_count(
        args.resamples as f64 * (r * k) as f64 * m as f64,
        args.max_draws,
        &format!("bootstrap draws ({r} trajectories x {k} parameters x {m} metrics)"),
        &format!("--resamples {}", args.resamples),
        "--max-draws",
    )?;
    let plots = match &args.plots {
        Some(dir) => {
            args.output
                .check(&analysis_sizes(r, k, m), &format!("{m} metrics"))?;
            let out = OutputDir::lock(dir)?;
            remove_stale_analysis(&out, &[])?;
            Some(out)
        }
        None => None,
    };
    let settings = AnalysisSettings {
        resamples: args.resamples,
        confidence_level: args.confidence,
        seed: args.seed,
    };
    let analysis = analyze(&trajectories, &outputs, &settings).with_context(|| {
        let names: Vec<String> = args
            .outputs
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        format!(
            "analysing {} against the design {}",
            names.join(" + "),
            args.design.display()
        )
    })?;
    let json = serde_json::to_string_pretty(&analysis.report(args.seed))?;
    println!("{json}");
    if analysis.failed_runs > 0 {
        eprintln!(
            "morris analyze: {} of {} runs lack a value for at least one metric; their effects are left out (see n_effects)",
            analysis.failed_runs, analysis.runs
        );
    }
    // Nulls that are results beyond the range of f64, not missing runs (also in the JSON).
    for warning in analysis.warnings() {
        eprintln!("warning: {}", crate::text::for_terminal(&warning));
    }
    if let Some(out) = &plots {
        write_data(out.dir(), &analysis)?;
        let written = write_figures(out.dir(), &analysis, |_| "output per unit range".to_owned())?;
        for path in written {
            eprintln!("wrote {}", path.display());
        }
        output::write_atomically(&out.path("morris.json"), format!("{json}\n"))?;
    }
    Ok(())
}

/// Writes `elementary_effects.csv` and `convergence.csv` of `analysis` into `dir`.
pub fn write_data(dir: &Path, analysis: &MorrisAnalysis) -> Result<()> {
    let mut effects = AtomicFile::create(&dir.join("elementary_effects.csv"))?;
    files::write_effects(&mut effects, analysis)?;
    effects.commit()?;
    let mut convergence = AtomicFile::create(&dir.join("convergence.csv"))?;
    files::write_convergence(&mut convergence, analysis)?;
    convergence.commit()
}

/// Draws, for every metric of `analysis`, `mu_star_sigma_<metric>.png` and
/// `convergence_<metric>.png` into `dir`; `unit(metric)` is the unit text of the metric's
/// elementary effects for the axis labels. Returns the files written.
pub fn write_figures(
    dir: &Path,
    analysis: &MorrisAnalysis,
    unit: impl Fn(&str) -> String,
) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    for metric in &analysis.metrics {
        let stem = file_stem(&metric.metric);
        let plane = dir.join(format!("mu_star_sigma_{stem}.png"));
        plot_mu_star_sigma(
            &plane,
            &metric.metric,
            &unit(&metric.metric),
            &metric.indices,
        )?;
        written.push(plane);
        let curves = dir.join(format!("convergence_{stem}.png"));
        plot_convergence(
            &curves,
            &metric.metric,
            &unit(&metric.metric),
            &analysis.parameters,
            &metric.convergence,
        )?;
        written.push(curves);
    }
    Ok(written)
}

/// A metric name made safe for a file name.
fn file_stem(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The mu*-sigma plane of one metric (the thesis's Figures 4.5-4.6): a labelled point per
/// parameter and the diagonal mu* = sigma, above which effects are non-linear or interacting.
pub fn plot_mu_star_sigma(
    path: &Path,
    metric: &str,
    unit: &str,
    indices: &[ParameterIndices],
) -> Result<()> {
    let finite: Vec<&ParameterIndices> = indices
        .iter()
        .filter(|i| i.mu_star.is_finite() && i.sigma.is_finite())
        .collect();
    let top = finite
        .iter()
        .map(|i| i.mu_star.max(i.sigma))
        .fold(0.0_f64, f64::max);
    let top = if top > 0.0 { top * 1.12 } else { 1.0 };
    let mut panel = Panel::new(
        format!("Morris screening: {metric}"),
        format!("μ* [{unit}]"),
        format!("σ [{unit}]"),
    )
    .with(Series::dashed("μ* = σ", vec![(0.0, 0.0), (top, top)]).with_color(7))
    .with(Series::points("", finite.iter().map(|i| (i.mu_star, i.sigma)).collect()).with_color(0));
    panel.x_range = Some((0.0, top));
    panel.y_range = Some((0.0, top));
    // Labels a little right of and above their points.
    panel.annotations = label_groups(&finite, 0.03 * top)
        .into_iter()
        .map(|(x, y, text)| (x + 0.01 * top, y + 0.015 * top, text))
        .collect();
    save_png(path, &[panel], 1, (720, 620))
}

/// Labels for the points (mu*, sigma): points closer than `radius` to a group's first point
/// (typically the negligible parameters near the origin) share one label, "a, b, c".
fn label_groups(indices: &[&ParameterIndices], radius: f64) -> Vec<(f64, f64, String)> {
    let mut groups: Vec<(f64, f64, Vec<&str>)> = Vec::new();
    for i in indices {
        match groups
            .iter_mut()
            .find(|(x, y, _)| (x - i.mu_star).hypot(y - i.sigma) < radius)
        {
            Some((_, _, names)) => names.push(&i.name),
            None => groups.push((i.mu_star, i.sigma, vec![&i.name])),
        }
    }
    groups
        .into_iter()
        .map(|(x, y, names)| (x, y, names.join(", ")))
        .collect()
}

/// The convergence of mu* over the first n trajectories (the thesis's Figures 4.7-4.8), one
/// curve per parameter (solid for the first eight, dashed after, as the palette repeats; the
/// legend says which).
pub fn plot_convergence(
    path: &Path,
    metric: &str,
    unit: &str,
    names: &[String],
    convergence: &Convergence,
) -> Result<()> {
    let mut panel = Panel::new(
        format!("Convergence of μ*: {metric}"),
        "trajectories n [-]",
        format!("μ* over the first n trajectories [{unit}]"),
    );
    let mut top = 0.0_f64;
    for (i, (name, curve)) in names.iter().zip(&convergence.mu_star).enumerate() {
        let points: Vec<(f64, f64)> = curve
            .iter()
            .enumerate()
            .map(|(n, &v)| ((n + 1) as f64, v))
            .collect();
        top = points
            .iter()
            .map(|p| p.1)
            .filter(|v| v.is_finite())
            .fold(top, f64::max);
        let series = if i < 8 {
            Series::line(name.clone(), points)
        } else {
            Series::dashed(format!("{name} (dashed)"), points)
        };
        panel.series.push(series.with_color(i));
    }
    // Head room so that the legend (upper right) does not hide the converged values.
    panel.y_range = Some((0.0, if top > 0.0 { 1.45 * top } else { 1.0 }));
    let trajectories = convergence.mu_star.first().map_or(1, Vec::len).max(1);
    panel.x_range = Some((0.0, 1.03 * trajectories as f64));
    save_png(path, &[panel], 1, (900, 560))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> SizeLimits {
        SizeLimits {
            max_runs: DEFAULT_MAX_RUNS,
            output: OutputLimit::new(100),
        }
    }

    #[test]
    fn sample_then_analyze_with_plots() -> Result<()> {
        let dir = std::env::temp_dir().join(format!("xtask-morris-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let problem = dir.join("p.ron");
        std::fs::write(
            &problem,
            r#"(parameters: [(name: "a", min: -1.0, max: 3.0, scale: Linear), (name: "b", min: 1.0, max: 100.0, scale: Log)])"#,
        )?;
        let design_path = dir.join("design.csv");
        sample(&SampleArgs {
            problem: problem.clone(),
            r: 12,
            levels: 4,
            delta: None,
            seed: 5,
            out: Some(design_path.clone()),
            limits: limits(),
        })?;

        // y = 2 a - 3 ln b: linear in unit space, E_a = 2 * 4, E_b = -3 ln 100.
        let space = ParameterSpace::load(&problem)?;
        let design = files::read_design(&design_path, &space)?;
        assert_eq!(design.rows(), 12 * 3);
        let mut outputs = Table::with_columns(vec!["y".into()])?;
        for row in design.iter_rows() {
            outputs.push_row(&[2.0 * row[0] - 3.0 * row[1].ln()])?;
        }
        let outputs_path = dir.join("outputs.csv");
        files::write_table(std::fs::File::create(&outputs_path)?, &outputs)?;

        let plots = dir.join("plots");
        analyze_files(&AnalyzeArgs {
            problem,
            design: design_path,
            outputs: vec![outputs_path],
            seed: 1,
            resamples: 100,
            confidence: 0.95,
            plots: Some(plots.clone()),
            max_draws: 1_000_000,
            output: OutputLimit::new(100),
            input: InputLimit { max_input_mb: 1 },
        })?;
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(plots.join("morris.json"))?)?;
        assert_eq!(json["r"], 12);
        assert_eq!(json["levels"], 4);
        let y = &json["metrics"]["y"];
        let mu_a = y[0]["mu"].as_f64().unwrap_or(f64::NAN);
        let mu_b = y[1]["mu"].as_f64().unwrap_or(f64::NAN);
        assert!((mu_a - 8.0).abs() < 1e-9, "{mu_a}");
        assert!((mu_b + 3.0 * 100f64.ln()).abs() < 1e-9, "{mu_b}");
        for name in [
            "mu_star_sigma_y.png",
            "convergence_y.png",
            "elementary_effects.csv",
            "convergence.csv",
        ] {
            let bytes = std::fs::read(plots.join(name))?;
            assert!(bytes.len() > 100, "{name} is too small");
        }
        let effects = std::fs::read_to_string(plots.join("elementary_effects.csv"))?;
        assert_eq!(effects.lines().count(), 1 + 12 * 2);
        if std::env::var_os("KEEP_PLOT").is_none() {
            std::fs::remove_dir_all(&dir)?;
        }
        Ok(())
    }

    #[test]
    fn hydraulic_study_and_shards_write_their_files() -> Result<()> {
        let dir = std::env::temp_dir().join(format!("xtask-morris-study-{}", std::process::id()));
        let model = ModelArgs {
            params: None,
            problem: None,
            max_samples: None,
        };
        // The whole study, r = 2 (22 step tests).
        study(&StudyArgs {
            r: 2,
            seed: 9,
            levels: THESIS_LEVELS,
            delta: None,
            out: Some(dir.clone()),
            model: model.clone(),
            limits: limits(),
        })?;
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("morris.json"))?)?;
        assert_eq!(json["runs"], 22);
        assert_eq!(json["failed_runs"], 0);
        assert!(json["wall_time_s"].as_f64().is_some_and(|t| t > 0.0));
        assert_eq!(
            json["metrics"]["rise_time"].as_array().map(Vec::len),
            Some(10)
        );
        for name in [
            "design.csv",
            "outputs.csv",
            "elementary_effects.csv",
            "convergence.csv",
            "mu_star_sigma_rise_time.png",
            "mu_star_sigma_rmse.png",
            "convergence_rise_time.png",
            "convergence_rmse.png",
        ] {
            assert!(std::fs::metadata(dir.join(name))?.len() > 100, "{name}");
        }
        // The study's design in two shards through `morris run`: the outputs, stacked, are
        // the study's own, value for value.
        let shards: Vec<PathBuf> = (0..2).map(|i| dir.join(format!("shard_{i}.csv"))).collect();
        for (i, out) in shards.iter().enumerate() {
            run_shard(&RunArgs {
                design: dir.join("design.csv"),
                shard: Shard::new(i, 2)?,
                out: Some(out.clone()),
                model: model.clone(),
                limits: limits(),
                input: InputLimit { max_input_mb: 1 },
            })?;
        }
        let stacked = files::read_outputs(&shards)?;
        let whole = files::read_outputs(&[dir.join("outputs.csv")])?;
        assert_eq!(stacked.rows(), 22);
        let bits = |t: &Table| t.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&stacked), bits(&whole));
        // The shards say which rows they hold: in any order they stack the same; given twice,
        // one missing, or mixed with the whole design's outputs (another split), refused.
        let reversed: Vec<PathBuf> = shards.iter().rev().cloned().collect();
        assert_eq!(bits(&files::read_outputs(&reversed)?), bits(&whole));
        for (bad, needle) in [
            (vec![shards[0].clone(), shards[0].clone()], "given already"),
            (vec![shards[1].clone()], "give all 2 shards"),
            (
                vec![shards[0].clone(), dir.join("outputs.csv")],
                "one split",
            ),
        ] {
            let e = files::read_outputs(&bad).expect_err(needle).to_string();
            assert!(e.contains(needle), "{e}");
        }
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    #[test]
    fn labels_of_coinciding_points_are_merged() -> Result<()> {
        let index = |name: &str, mu_star: f64, sigma: f64| ParameterIndices {
            name: name.into(),
            mu: mu_star,
            mu_star,
            sigma,
            mu_star_conf: 0.0,
            n_effects: 3,
        };
        let all = [
            index("big", 2.0, 1.0),
            index("tiny1", 0.0, 0.0),
            index("tiny2", 0.01, 0.0),
            index("none", f64::NAN, f64::NAN),
        ];
        let finite: Vec<&ParameterIndices> = all.iter().filter(|i| i.mu_star.is_finite()).collect();
        let labels = label_groups(&finite, 0.05);
        assert_eq!(
            labels,
            vec![
                (2.0, 1.0, "big".to_owned()),
                (0.0, 0.0, "tiny1, tiny2".to_owned())
            ]
        );
        // The figure draws with a parameter that has no indices at all.
        let dir = std::env::temp_dir().join(format!("xtask-morris-plane-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        plot_mu_star_sigma(&dir.join("plane.png"), "m", "s", &all)?;
        assert!(std::fs::metadata(dir.join("plane.png"))?.len() > 1000);
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
