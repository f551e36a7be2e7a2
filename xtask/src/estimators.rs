//! `cargo xtask estimators [--rate-weight S ...] [--out DIR]`: the thesis's finite differences
//! against the controller's Kalman filter on the noisy square over a sweep of the MPC's rate
//! penalty S (`studies::estimators`, thesis 6.2). The two scenarios are
//! `scenarios/square/noise.ron` and `noise_kalman.ron` by default. Writes `estimators.csv` (SI
//! units), `estimators.md` (the table, mm and L/min) and `estimators.png` (the figures against S).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use sim_harness::scenario::Setup;
use studies::estimators::{self, ESTIMATORS, Row};

use crate::output::{self, OutputDir};
use crate::plot::{Panel, Series, save_png};
use crate::{progress, text};

/// Arguments of `cargo xtask estimators`.
#[derive(Debug, Parser)]
pub struct Args {
    /// The noisy square with the thesis's finite differences.
    #[arg(long, default_value = "scenarios/square/noise.ron")]
    finite_difference: PathBuf,
    /// The same square with the Kalman filter.
    #[arg(long, default_value = "scenarios/square/noise_kalman.ron")]
    kalman: PathBuf,
    /// Rate penalties S of the sweep (repeatable) \[1\]. Default: 1e7, 1e6 (the scenarios'), 1e5,
    /// 1e4, 1e3, 0.
    #[arg(long = "rate-weight", value_parser = crate::args::non_negative)]
    rate_weights: Vec<f64>,
    /// Output folder.
    #[arg(long, default_value = "target/estimators")]
    out: PathBuf,
}

const MM: f64 = 1e3;
const L_MIN: f64 = 60_000.0;

/// The plotted abscissa: log10 S, with S = 0 drawn one decade below the smallest positive S.
fn abscissa(s: f64, floor: f64) -> f64 {
    if s > 0.0 { s.log10() } else { floor }
}

/// Entry point.
pub fn run(args: Args) -> Result<()> {
    let weights = if args.rate_weights.is_empty() {
        estimators::DEFAULT_RATE_WEIGHTS.to_vec()
    } else {
        args.rate_weights.clone()
    };
    if 2 * weights.len() > estimators::MAX_RUNS {
        bail!(
            "{} rate weights make {} runs, more than the {} a sweep may run",
            weights.len(),
            2 * weights.len(),
            estimators::MAX_RUNS
        );
    }
    let out = OutputDir::lock(&args.out)?;
    let files = ["estimators.csv", "estimators.md", "estimators.png"];
    let paths: Vec<PathBuf> = files.iter().map(|f| out.path(f)).collect();
    output::remove_stale(&paths.iter().map(PathBuf::as_path).collect::<Vec<_>>())?;
    let load =
        |path: &PathBuf| Setup::load(path).with_context(|| format!("loading {}", path.display()));
    let fd = load(&args.finite_difference)?;
    let kalman = load(&args.kalman)?;
    let bar = progress::bar((2 * weights.len()) as u64, "estimators");
    let rows = estimators::run(&fd, &kalman, &weights, &mut |done, _, running| {
        bar.set_position(done as u64);
        bar.set_message(text::name(running));
    })
    .with_context(|| {
        format!(
            "{} against {}",
            args.finite_difference.display(),
            args.kalman.display()
        )
    })?;
    bar.finish_and_clear();

    let csv = estimators::csv(&rows);
    let md = estimators::markdown(&rows);
    let smallest = weights
        .iter()
        .filter(|s| **s > 0.0)
        .fold(f64::INFINITY, |a, s| a.min(s.log10()));
    let floor = if smallest.is_finite() {
        smallest - 1.0
    } else {
        0.0
    };
    let panel = |title: &str, unit: &str, f: &dyn Fn(&Row) -> f64| {
        let mut p = Panel::new(
            title,
            "log10 S (S = 0 drawn one decade below the rest)",
            unit,
        );
        for (k, name) in ESTIMATORS.iter().enumerate() {
            let mut pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.estimator == *name)
                .map(|r| (abscissa(r.rate_weight, floor), f(r)))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            p = p.with(Series::line(*name, pts).with_color(k));
        }
        p
    };
    let panels = [
        panel("max |path - tool|", "max error [mm]", &|r| {
            r.max_error_m * MM
        }),
        panel("RMS |path - tool|", "RMS error [mm]", &|r| {
            r.rms_error_m * MM
        }),
        panel(
            "flow reference total variation",
            "total variation [L/min]",
            &|r| r.total_variation_m3_s * L_MIN,
        ),
        panel("flow estimate Q_hat - Q, RMS", "RMS error [L/min]", &|r| {
            r.flow_estimate_rms_m3_s * L_MIN
        }),
    ];
    output::write_atomically(&paths[0], &csv)?;
    output::write_atomically(&paths[1], &md)?;
    output::with_partial(&paths[2], |partial| {
        save_png(partial, &panels, 2, (640, 400))
    })?;
    print!("{md}");
    println!("\nwritten: {}", out.dir().display());
    Ok(())
}
