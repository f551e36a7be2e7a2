//! `cargo xtask robustness`: the closed loop's robustness over the whole machine
//! (`studies::robustness`): a
//! Morris screening and a Monte Carlo run over the uncertain parameters of the four actuators,
//! the pump, the fluid, the tool and the sensors (`scenarios/robustness/machine.ron`), each run
//! a closed-loop scenario (the noisy square), on the rayon pool or as shards of a batch job.
//!
//! - `robustness [--problem FILE] [--r 50] [--samples 200] [--seed S] [--out DIR]` runs every
//!   run with a progress bar and writes into `DIR` (default `target/robustness`): `design.csv`
//!   (the Morris design's rows, then the Monte Carlo samples), `outputs.csv` (max_error and
//!   rms_error \[m\], completed, safe_stops, pump_energy \[J\] per run), `monte_carlo.csv` (the
//!   samples with their outputs), the Morris files of `cargo xtask morris`
//!   (`elementary_effects.csv`, `convergence.csv`, the mu*-sigma plane and the mu* convergence
//!   of every metric, PNG; the errors in mm, the energy in kJ), the Monte Carlo histograms of
//!   the errors and the pump energy (`histogram_<metric>.png`), the max error against the
//!   most influential parameters (`error_vs_parameters.png`), and `robustness.json` last: mu*,
//!   sigma and the confidence of mu* per metric and parameter, the ranking by mu*, the Monte
//!   Carlo quantiles, the probability of completing with its 95 % Wilson interval, and
//!   `timing` (wall time, runs per second, threads).
//! - `--shard I/N` evaluates only the runs `floor(I n / N) .. floor((I + 1) n / N)` and writes
//!   their labelled `outputs.csv` and `shard.json` into `DIR` (default
//!   `target/robustness/shard_I_of_N`), for the tasks of a Slurm array
//!   (`scenarios/robustness/slurm/`).
//! - `--merge DIR...` reads the shards' outputs (refused if one is missing, given twice, or of
//!   another design: the same `--problem`, `--r`, `--samples` and `--seed` draw the same design)
//!   and writes what one process writes, the same numbers bit for bit; only `timing` differs.
//!
//! Errors and sizes: the problem file is read through config-io (bounded, one line naming the
//! field), its scenario's length checked against `--max-steps`, the number of runs against
//! `--max-runs` and the files against `--max-output-mb`, before anything runs.

use crate::workspace_root;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use sensitivity::files::ShardLabel;
use sensitivity::morris::{DEFAULT_MAX_RUNS, DEFAULT_SEED};
use sensitivity::{ParameterSpace, Scale, Shard, Table, files};
use sim_harness::robustness::{METRIC_NAMES, RobustnessAnalysis, StudyDesign, metric_unit};
use studies::robustness::{self, Plan, RobustnessReport, Settings, Timing, ranking};

use crate::limits::{FIGURE_BYTES, OutputLimit, csv_bytes};
use crate::output::{self, AtomicFile, OutputDir};
use crate::plot::{Panel, Series, save_png};
use crate::{args, morris, progress};

/// Whole-machine robustness: Morris screening and Monte Carlo of the closed loop.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Problem file (RON): the scenario and the uncertain parameters [default:
    /// scenarios/robustness/machine.ron, the noisy square over 27 parameters].
    #[arg(long)]
    pub problem: Option<PathBuf>,
    /// Morris trajectories r (r (k + 1) closed-loop runs).
    #[arg(long, default_value_t = 50, value_parser = args::count::<1>)]
    pub r: usize,
    /// Monte Carlo samples (closed-loop runs at points drawn uniformly in the unit cube; 0:
    /// the Morris study alone).
    #[arg(long, default_value_t = 200, value_parser = args::count::<0>)]
    pub samples: usize,
    /// Seed of the Morris design and of the bootstrap; the Monte Carlo samples use seed + 1.
    #[arg(long, default_value_t = DEFAULT_SEED, value_parser = args::seed)]
    pub seed: u64,
    /// Evaluate only shard I/N of the runs (I from 0, as SLURM_ARRAY_TASK_ID) and write its
    /// outputs; merge the shards with --merge.
    #[arg(long, conflicts_with = "merge")]
    pub shard: Option<Shard>,
    /// Analyse the outputs of these shard folders (written by --shard) instead of running.
    #[arg(long, num_args = 1..)]
    pub merge: Vec<PathBuf>,
    /// Output folder [default: target/robustness; with --shard: target/robustness/shard_I_of_N].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Largest number of control intervals of the scenario, checked before anything runs.
    #[arg(long, default_value_t = sim_harness::operator::DEFAULT_MAX_STEPS, value_parser = args::count::<1>)]
    pub max_steps: usize,
    /// Largest number of runs (Morris and Monte Carlo together), checked before anything is
    /// drawn or run.
    #[arg(long, default_value_t = DEFAULT_MAX_RUNS, value_parser = args::count::<1>)]
    pub max_runs: usize,
    /// Largest outputs file of a shard read by --merge \[MB\].
    #[arg(long, default_value_t = 1024, value_parser = args::count::<1>)]
    pub max_input_mb: usize,
    #[command(flatten)]
    pub output: OutputLimit,
}

/// The files a whole study writes (the Morris figures and data by their patterns).
const STUDY_FILES: [&str; 7] = [
    "design.csv",
    "outputs.csv",
    "monte_carlo.csv",
    "error_vs_parameters.png",
    "elementary_effects.csv",
    "convergence.csv",
    "robustness.json",
];

impl Args {
    /// The study's size and seeds.
    fn settings(&self) -> Settings {
        Settings {
            r: self.r,
            samples: self.samples,
            seed: self.seed,
            max_runs: self.max_runs,
        }
    }
}

/// Runs `cargo xtask robustness ...`.
pub fn run(args: Args) -> Result<()> {
    let started = Instant::now();
    let problem = args
        .problem
        .clone()
        .unwrap_or_else(|| workspace_root().join(robustness::DEFAULT_PROBLEM));
    let settings = args.settings();
    let plan = robustness::plan(&problem, &settings)?;
    let scenario = &plan.study.setup().scenario;
    scenario
        .operator
        .steps(scenario.control_interval_s, args.max_steps)
        .context("the scenario (the limit is raised with --max-steps)")?;
    let (k, runs) = (plan.study.space().len(), plan.runs);
    if runs > args.max_runs {
        bail!(
            "{runs} runs (Morris {} + Monte Carlo {}) are above the limit of {} (raise it with --max-runs)",
            plan.morris_runs,
            args.samples,
            args.max_runs
        );
    }
    let m = METRIC_NAMES.len();
    let (r128, k128, n128) = (args.r as u128, k as u128, runs as u128);
    args.output.check(
        &[
            ("design.csv", csv_bytes(n128, k)),
            ("outputs.csv", csv_bytes(n128, m)),
            ("monte_carlo.csv", csv_bytes(args.samples as u128, k + m)),
            (
                "elementary_effects.csv",
                csv_bytes(r128 * k128 * m as u128, 4),
            ),
            ("convergence.csv", csv_bytes(r128 * m as u128, k + 2)),
            ("the figures", (3 * m as u128 + 1) * FIGURE_BYTES),
        ],
        &format!("{runs} runs"),
    )?;
    let design = plan.design(&settings)?;
    if let Some(shard) = args.shard {
        return run_shard(&args, &plan, &design, shard, started);
    }
    let out = OutputDir::lock(
        &args
            .out
            .clone()
            .unwrap_or_else(|| workspace_root().join("target/robustness")),
    )?;
    remove_stale(&out)?;
    let (outputs, mut timing) = if args.merge.is_empty() {
        let bar = progress::bar(runs as u64, "robustness");
        let eval_start = Instant::now();
        let (outputs, failures) = robustness::evaluate(&plan, &design, 0..runs, |done, _| {
            bar.set_position(done as u64);
        })?;
        bar.finish_and_clear();
        let wall = eval_start.elapsed().as_secs_f64();
        for failure in failures.iter().take(5) {
            eprintln!("run {} failed: {}", failure.run, failure.reason);
        }
        let timing = Timing {
            evaluation_wall_time_s: Some(wall),
            merged_shards: None,
            runs_per_s: Some(runs as f64 / wall),
            threads: Some(sim_harness::robustness::worker_threads()),
            wall_time_s: 0.0,
        };
        (outputs, timing)
    } else {
        let paths: Vec<PathBuf> = args.merge.iter().map(|d| d.join("outputs.csv")).collect();
        let bytes = (args.max_input_mb as u64).saturating_mul(1 << 20);
        let outputs =
            files::read_outputs_for(&paths, &design.inputs, bytes).context("merging the shards")?;
        let timing = Timing {
            evaluation_wall_time_s: None,
            merged_shards: Some(paths.len()),
            runs_per_s: None,
            threads: None,
            wall_time_s: 0.0,
        };
        (outputs, timing)
    };
    let analysis = robustness::analyse_outputs(&settings, &design, &outputs)?;
    let joined = robustness::monte_carlo_table(&design, &analysis)?;
    let figures = write_study(
        &out,
        plan.study.space(),
        &design,
        &outputs,
        &joined,
        &analysis,
    )?;
    timing.wall_time_s = started.elapsed().as_secs_f64();
    let report = robustness::report(&problem, &settings, &design, &analysis, timing);
    output::write_atomically(&out.path("robustness.json"), json_text(&report)?)?;
    print_summary(out.dir(), &analysis, &report, &figures);
    Ok(())
}

/// `value` as pretty JSON with its keys sorted (as the files have always had them) and a final
/// newline.
fn json_text(value: &impl serde::Serialize) -> Result<String> {
    let value = serde_json::to_value(value)?;
    Ok(format!("{}\n", serde_json::to_string_pretty(&value)?))
}

/// `--shard I/N`: evaluates the shard's runs and writes its labelled outputs.
fn run_shard(
    args: &Args,
    plan: &Plan,
    design: &StudyDesign,
    shard: Shard,
    started: Instant,
) -> Result<()> {
    let dir = args.out.clone().unwrap_or_else(|| {
        workspace_root().join(format!(
            "target/robustness/shard_{}_of_{}",
            shard.index, shard.count
        ))
    });
    let out = OutputDir::lock(&dir)?;
    output::remove_stale(&[&out.path("outputs.csv"), &out.path("shard.json")])?;
    let rows = shard.rows(design.inputs.rows());
    let bar = progress::bar(rows.len() as u64, "shard");
    let (outputs, failures) = robustness::evaluate(plan, design, rows.clone(), |done, _| {
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let label = ShardLabel::new(shard, &design.inputs);
    let mut file = AtomicFile::create(&out.path("outputs.csv"))?;
    files::write_outputs(&mut file, &outputs, Some(&label))?;
    file.commit()?;
    let wall = started.elapsed().as_secs_f64();
    let failed = failures.len();
    let summary = robustness::shard_report(shard, design, rows.clone(), failures, wall);
    output::write_atomically(&out.path("shard.json"), json_text(&summary)?)?;
    println!(
        "shard {shard}: runs {}..{} of {} in {wall:.1} s ({failed} failed) -> {}",
        rows.start,
        rows.end,
        design.inputs.rows(),
        out.dir().display()
    );
    Ok(())
}

fn remove_stale(out: &OutputDir) -> Result<()> {
    for name in STUDY_FILES {
        output::remove_stale(&[&out.path(name)])?;
    }
    for (prefix, suffix) in [
        ("mu_star_sigma_", ".png"),
        ("convergence_", ".png"),
        ("histogram_", ".png"),
    ] {
        output::remove_stale_matching(out.dir(), prefix, suffix)?;
    }
    Ok(())
}

/// The unit of a metric in figures and reports: the errors in mm, the energy in kJ.
fn plot_unit(metric: &str) -> &'static str {
    match metric {
        "max_error" | "rms_error" => "mm",
        "pump_energy" => "kJ",
        other => metric_unit(other),
    }
}

/// The factor from SI to the figures' unit.
fn plot_scale(metric: &str) -> f64 {
    match plot_unit(metric) {
        "mm" => 1e3,
        "kJ" => 1e-3,
        _ => 1.0,
    }
}

/// The metrics with a Monte Carlo histogram.
const HISTOGRAMS: [&str; 3] = ["max_error", "rms_error", "pump_energy"];

/// Writes the study's tables and figures; returns the figures.
fn write_study(
    out: &OutputDir,
    study_space: &ParameterSpace,
    design: &StudyDesign,
    outputs: &Table,
    joined: &Table,
    analysis: &RobustnessAnalysis,
) -> Result<Vec<PathBuf>> {
    morris::write_table_file(&out.path("design.csv"), &design.inputs, None)?;
    let label = ShardLabel::new(Shard::new(0, 1)?, &design.inputs);
    morris::write_table_file(&out.path("outputs.csv"), outputs, Some(&label))?;
    morris::write_table_file(&out.path("monte_carlo.csv"), joined, None)?;
    morris::write_data(out.dir(), &analysis.morris)?;
    let mut figures = morris::write_figures(
        out.dir(),
        &morris::in_plot_units(&analysis.morris, plot_scale),
        |m| format!("{} per unit range", plot_unit(m)),
    )?;
    for metric in HISTOGRAMS {
        let path = out.path(&format!("histogram_{metric}.png"));
        plot_histogram(&path, metric, &analysis.monte_carlo_outputs)?;
        figures.push(path);
    }
    let influential = analysis
        .morris
        .metric("max_error")
        .map(ranking)
        .unwrap_or_default();
    let top: Vec<String> = influential.iter().take(3).map(|(n, _)| n.clone()).collect();
    let scatter = out.path("error_vs_parameters.png");
    plot_error_vs_parameters(&scatter, &top, joined, study_space)?;
    figures.push(scatter);
    Ok(figures)
}

fn print_summary(
    out: &Path,
    analysis: &RobustnessAnalysis,
    report: &RobustnessReport,
    figures: &[PathBuf],
) {
    let mc = &analysis.monte_carlo;
    println!(
        "robustness: {} runs ({} Morris, {} Monte Carlo), {} Morris runs failed, {} Monte Carlo runs failed",
        report.runs, report.morris_runs, mc.samples, analysis.morris.failed_runs, mc.failed_runs
    );
    for metric in &analysis.morris.metrics {
        let top: Vec<String> = ranking(metric)
            .iter()
            .take(5)
            .map(|(n, v)| format!("{n} {:.3}", v * plot_scale(&metric.metric)))
            .collect();
        println!(
            "  mu* of {} [{} per unit range]: {}",
            metric.metric,
            plot_unit(&metric.metric),
            top.join(", ")
        );
    }
    if mc.samples == 0 {
        println!("  Monte Carlo: no samples (--samples 0)");
    } else {
        print_monte_carlo(mc);
    }
    let t = &report.timing;
    if let (Some(rate), Some(threads)) = (t.runs_per_s, t.threads) {
        println!(
            "  {rate:.2} runs/s on {threads} threads; wall time {:.1} s",
            t.wall_time_s
        );
    }
    println!(
        "  -> {} (robustness.json, {} figures)",
        out.display(),
        figures.len()
    );
}

/// The Monte Carlo lines of the printed summary (the errors in mm, the energy in kJ).
fn print_monte_carlo(mc: &sim_harness::robustness::MonteCarloSummary) {
    println!(
        "  P(complete) = {:.3} (95 % {:.3}..{:.3}, {} of {})",
        mc.p_complete,
        mc.p_complete_interval[0],
        mc.p_complete_interval[1],
        mc.completed,
        mc.samples - mc.failed_runs
    );
    for d in mc
        .metrics
        .iter()
        .filter(|d| HISTOGRAMS.contains(&d.metric.as_str()))
    {
        let s = plot_scale(&d.metric);
        println!(
            "  {} [{}]: median {:.2}, 5-95 % {:.2}..{:.2}, max {:.2}",
            d.metric,
            plot_unit(&d.metric),
            d.p50 * s,
            d.p05 * s,
            d.p95 * s,
            d.max * s
        );
    }
}

/// The Monte Carlo histogram of one metric (in the figures' unit), as steps over 20 equal
/// bins.
fn plot_histogram(path: &Path, metric: &str, outputs: &Table) -> Result<()> {
    let scale = plot_scale(metric);
    let values: Vec<f64> = outputs
        .column_index(metric)
        .map(|c| {
            (0..outputs.rows())
                .map(|r| outputs.value(r, c) * scale)
                .filter(|v| v.is_finite())
                .collect()
        })
        .unwrap_or_default();
    let mut panel = Panel::new(
        format!("Monte Carlo: {metric} ({} runs)", values.len()),
        format!("{metric} [{}]", plot_unit(metric)),
        "runs [-]",
    );
    if let (Some(lo), Some(hi)) = (
        values.iter().copied().reduce(f64::min),
        values.iter().copied().reduce(f64::max),
    ) {
        let bins = 20;
        let width = if hi > lo {
            (hi - lo) / bins as f64
        } else {
            1.0
        };
        let mut counts = vec![0usize; bins];
        for v in &values {
            let b = (((v - lo) / width) as usize).min(bins - 1);
            counts[b] += 1;
        }
        let mut steps = vec![(lo, 0.0)];
        for (b, &c) in counts.iter().enumerate() {
            let x0 = lo + b as f64 * width;
            steps.push((x0, c as f64));
            steps.push((x0 + width, c as f64));
        }
        steps.push((lo + bins as f64 * width, 0.0));
        panel = panel.with(Series::line("runs per bin", steps).with_color(0));
    }
    save_png(path, &[panel], 1, (720, 480))
}

/// The Monte Carlo max error (mm) against each of the most influential parameters (a log-scale
/// parameter on a log10 axis).
fn plot_error_vs_parameters(
    path: &Path,
    top: &[String],
    joined: &Table,
    space: &ParameterSpace,
) -> Result<()> {
    let Some(error) = joined.column_index("max_error") else {
        bail!("no max_error column in the Monte Carlo outputs");
    };
    let mut panels = Vec::new();
    for name in top {
        let Some(c) = joined.column_index(name) else {
            continue;
        };
        let log = space
            .index_of(name)
            .is_some_and(|i| space.parameters()[i].scale == Scale::Log);
        let x = |v: f64| if log { v.log10() } else { v };
        let points: Vec<(f64, f64)> = (0..joined.rows())
            .map(|r| (x(joined.value(r, c)), joined.value(r, error) * 1e3))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        let top_error = points.iter().map(|p| p.1).fold(0.0_f64, f64::max);
        let range = space.index_of(name).map(|i| {
            let p = &space.parameters()[i];
            (x(p.min), x(p.max))
        });
        let mut panel = Panel::new(
            format!("max error against {name}"),
            if log {
                format!("log10 {name} [SI]")
            } else {
                format!("{name} [SI]")
            },
            "max error [mm]",
        )
        .with(Series::points("", points).with_color(0));
        if let Some((lo, hi)) = range {
            let pad = 0.03 * (hi - lo);
            panel.x_range = Some((lo - pad, hi + pad));
        }
        panel.y_range = Some((
            0.0,
            if top_error > 0.0 {
                1.08 * top_error
            } else {
                1.0
            },
        ));
        panels.push(panel);
    }
    if panels.is_empty() {
        panels.push(Panel::new(
            "max error: no Morris ranking (every run failed)",
            "-",
            "max error [mm]",
        ));
    }
    let columns = panels.len();
    save_png(path, &panels, columns, (520, 420))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(shard: Option<Shard>, merge: Vec<PathBuf>, out: PathBuf) -> Args {
        Args {
            problem: Some(workspace_root().join("scenarios/robustness/small.ron")),
            r: 2,
            samples: 3,
            seed: 11,
            shard,
            merge,
            out: Some(out),
            max_steps: 100_000,
            max_runs: 1000,
            max_input_mb: 1,
            output: OutputLimit::new(100),
        }
    }

    fn without_timing(path: &Path) -> Result<serde_json::Value> {
        let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path)?)?;
        v.as_object_mut().map(|o| o.remove("timing"));
        Ok(v)
    }

    #[test]
    fn shards_merge_to_the_single_process_study() -> Result<()> {
        let dir = std::env::temp_dir().join(format!("xtask-robustness-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        run(args(None, vec![], dir.join("whole")))?;
        let shards: Vec<PathBuf> = (0..3).map(|i| dir.join(format!("shard{i}"))).collect();
        for (i, d) in shards.iter().enumerate() {
            run(args(Some(Shard::new(i, 3)?), vec![], d.clone()))?;
        }
        // In any order.
        let reversed: Vec<PathBuf> = shards.iter().rev().cloned().collect();
        run(args(None, reversed, dir.join("merged")))?;
        let read = |d: &str, f: &str| std::fs::read(dir.join(d).join(f));
        for file in [
            "outputs.csv",
            "design.csv",
            "monte_carlo.csv",
            "elementary_effects.csv",
        ] {
            assert_eq!(read("whole", file)?, read("merged", file)?, "{file}");
        }
        let whole = without_timing(&dir.join("whole/robustness.json"))?;
        assert_eq!(whole, without_timing(&dir.join("merged/robustness.json"))?);
        assert_eq!(whole["runs"], 13);
        assert_eq!(whole["monte_carlo"]["samples"], 3);
        assert_eq!(
            whole["ranking_by_mu_star"]["max_error"]
                .as_array()
                .map(Vec::len),
            Some(4)
        );
        // The pump energy is a metric like the others: ranked, its Monte Carlo distribution
        // (SI: J) and its figures.
        assert_eq!(
            whole["ranking_by_mu_star"]["pump_energy"]
                .as_array()
                .map(Vec::len),
            Some(4)
        );
        let energy = whole["monte_carlo"]["metrics"]
            .as_array()
            .and_then(|m| m.iter().find(|d| d["metric"] == "pump_energy"))
            .expect("the energy's distribution");
        assert!(energy["p50"].as_f64().is_some_and(|e| e > 1e3), "{energy}");
        let header = String::from_utf8(read("whole", "outputs.csv")?)?;
        assert!(
            header
                .lines()
                .find(|l| !l.starts_with('#'))
                .is_some_and(|l| l.ends_with(",pump_energy")),
            "{header}"
        );
        for name in [
            "mu_star_sigma_max_error.png",
            "mu_star_sigma_pump_energy.png",
            "convergence_pump_energy.png",
            "histogram_max_error.png",
            "histogram_rms_error.png",
            "histogram_pump_energy.png",
            "error_vs_parameters.png",
        ] {
            assert!(
                std::fs::metadata(dir.join("whole").join(name))?.len() > 1000,
                "{name}"
            );
        }
        // A Morris study alone (--samples 0): the design's rows only, an empty Monte Carlo.
        let morris_only = Args {
            samples: 0,
            ..args(None, vec![], dir.join("morris_only"))
        };
        run(morris_only)?;
        let alone = without_timing(&dir.join("morris_only/robustness.json"))?;
        assert_eq!(
            (alone["runs"].as_u64(), alone["morris_runs"].as_u64()),
            (Some(10), Some(10))
        );
        assert_eq!(alone["monte_carlo"]["samples"], 0);
        assert_eq!(
            alone["morris"], whole["morris"],
            "the Morris part does not depend on the samples"
        );
        // A missing shard is refused, naming it.
        let e = run(args(None, shards[..2].to_vec(), dir.join("bad")))
            .expect_err("a shard missing")
            .to_string();
        let chain = format!("{e:#}");
        assert!(chain.contains("shard") || e.contains("shard"), "{chain}");
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
