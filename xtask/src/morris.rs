//! `cargo xtask morris`: Morris screening from the command line, compatible with SALib's
//! file layout so that models run elsewhere can be screened here.
//!
//! - `morris sample --problem P.ron --r R [--levels 4] [--delta D] [--seed S] [--out design.csv]`
//!   draws a design (stdout by default).
//! - `morris analyze --problem P.ron --design design.csv --outputs outputs.csv [more.csv ...]
//!   [--seed S] [--plots DIR]` prints the indices as JSON (the shape of `morris.json`) and, with
//!   `--plots`, writes the mu*-sigma plane and the mu* convergence of every metric as PNG beside
//!   their data.
//!
//! The hydraulic study itself (bare `cargo xtask morris`, `morris run --shard I/N`) arrives with
//! the hydraulic step test. Everything here is wiring: the method and the file formats live in
//! the `sensitivity` crate.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use sensitivity::morris::{
    AnalysisSettings, Convergence, DEFAULT_SEED, MorrisAnalysis, MorrisDesign, MorrisSettings,
    ParameterIndices, THESIS_LEVELS, Trajectories, analyze,
};
use sensitivity::{ParameterSpace, files};

use crate::plot::{Panel, Series, save_png};

/// Morris elementary-effects screening: draw a design, analyse a design's outputs.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Option<Action>,
}

/// The `morris` subcommands.
#[derive(Debug, Subcommand)]
enum Action {
    /// Draw a Morris design (SALib's layout: a header of parameter names, trajectories of k + 1
    /// rows, physical units) and write it as CSV.
    Sample(SampleArgs),
    /// Analyse the outputs of a design: print mu, mu*, sigma, the mu* confidence and the number
    /// of elementary effects used, per metric and parameter, as JSON.
    Analyze(AnalyzeArgs),
}

/// Arguments of `morris sample`.
#[derive(Debug, clap::Args)]
struct SampleArgs {
    /// The problem file (RON): `(parameters: [(name: "x1", min: 0.0, max: 1.0, scale: Linear), ...])`.
    #[arg(long)]
    problem: PathBuf,
    /// The number of trajectories r (the design has r (k + 1) rows).
    #[arg(long)]
    r: usize,
    /// The number of grid levels p.
    #[arg(long, default_value_t = THESIS_LEVELS)]
    levels: usize,
    /// The step Delta in unit space, a multiple of 1/(p - 1). Default 1/(p - 1), as the thesis
    /// (1/3 for p = 4); SALib's default is p/(2(p - 1)).
    #[arg(long)]
    delta: Option<f64>,
    /// Seed of the design.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    seed: u64,
    /// Write the design here instead of to standard output.
    #[arg(long)]
    out: Option<PathBuf>,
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
    /// cell is a failed run. Several files (shards) are read in the order given and stacked.
    #[arg(long, required = true, num_args = 1..)]
    outputs: Vec<PathBuf>,
    /// Seed of the bootstrap of the mu* confidence.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    seed: u64,
    /// Bootstrap resamples (SALib's default).
    #[arg(long, default_value_t = 100)]
    resamples: usize,
    /// Confidence level of the mu* half-width.
    #[arg(long, default_value_t = 0.95)]
    confidence: f64,
    /// Also write figures into this directory: per metric, the mu*-sigma plane and the mu*
    /// convergence (PNG), beside their data (morris.json, elementary_effects.csv, convergence.csv).
    #[arg(long)]
    plots: Option<PathBuf>,
}

/// Runs `cargo xtask morris ...`.
pub fn run(args: Args) -> Result<()> {
    match args.command {
        Some(Action::Sample(a)) => sample(&a),
        Some(Action::Analyze(a)) => analyze_files(&a),
        None => bail!(
            "the hydraulic Morris study (bare `cargo xtask morris`) arrives with the hydraulic step test; \
             for now use `cargo xtask morris sample` and `cargo xtask morris analyze` (see `--help`)"
        ),
    }
}

fn sample(args: &SampleArgs) -> Result<()> {
    let space = ParameterSpace::load(&args.problem)?;
    let settings = MorrisSettings::new(args.r, args.levels, args.delta, args.seed);
    let design = MorrisDesign::generate(&space, settings)?;
    match &args.out {
        Some(path) => {
            let file =
                File::create(path).with_context(|| format!("creating {}", path.display()))?;
            files::write_table(BufWriter::new(file), design.physical())?;
        }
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
    let design = files::read_design(&args.design, &space)?;
    let trajectories = Trajectories::from_physical(&space, &design)
        .with_context(|| format!("reading {}", args.design.display()))?;
    let outputs = files::read_outputs(&args.outputs)?;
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
    if let Some(dir) = &args.plots {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        std::fs::write(dir.join("morris.json"), format!("{json}\n"))
            .with_context(|| format!("writing {}", dir.join("morris.json").display()))?;
        write_data(dir, &analysis)?;
        let written = write_figures(dir, &analysis, |_| "output per unit range".to_owned())?;
        for path in written {
            eprintln!("wrote {}", path.display());
        }
    }
    Ok(())
}

/// Writes `elementary_effects.csv` and `convergence.csv` of `analysis` into `dir`.
pub fn write_data(dir: &Path, analysis: &MorrisAnalysis) -> Result<()> {
    let create = |name: &str| -> Result<BufWriter<File>> {
        let path = dir.join(name);
        Ok(BufWriter::new(
            File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        ))
    };
    let mut effects = create("elementary_effects.csv")?;
    files::write_effects(&mut effects, analysis)?;
    effects.flush()?;
    let mut convergence = create("convergence.csv")?;
    files::write_convergence(&mut convergence, analysis)?;
    convergence.flush()?;
    Ok(())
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
    use sensitivity::Table;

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
        files::write_table(File::create(&outputs_path)?, &outputs)?;

        let plots = dir.join("plots");
        analyze_files(&AnalyzeArgs {
            problem,
            design: design_path,
            outputs: vec![outputs_path],
            seed: 1,
            resamples: 100,
            confidence: 0.95,
            plots: Some(plots.clone()),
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
