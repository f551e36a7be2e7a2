//! `cargo xtask lookahead [--out DIR] [--scenario FILE ...] [--delays-ms D ...]`: the operator
//! look-ahead's trade-off (`studies::lookahead`, thesis sections 5.1.3 and 6.2). Writes
//! `DIR/lookahead.csv` and `DIR/lookahead.json` (one row per run: the max and RMS contour error,
//! the time-indexed error, the added delay) and `DIR/lookahead.png` (max and RMS contour error
//! against the added delay, in mm and ms).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use studies::lookahead::{self, Family, Row};

use crate::output::{self, OutputDir};
use crate::plot::{Panel, Series, save_png};
use crate::{cases, progress, text};

/// Arguments of `cargo xtask lookahead`.
#[derive(Debug, Parser)]
pub struct Args {
    /// Scenario files to sweep (repeatable). Default: scenarios/square/nominal.ron,
    /// scenarios/lookahead/diagonals_reversals.ron, scenarios/lookahead/pitch_changes.ron.
    #[arg(long = "scenario")]
    scenarios: Vec<PathBuf>,
    /// Added delays to sweep \[ms\] (repeatable). Default: 0, 20, 40, 60, 80, 100, 120, 160, 200.
    #[arg(long = "delay-ms", value_parser = delay_ms)]
    delays_ms: Vec<f64>,
    /// Output folder.
    #[arg(long, default_value = "target/lookahead")]
    out: PathBuf,
    #[command(flatten)]
    limits: cases::Limits,
}

/// An added delay \[ms\]: 0 to 2000.
fn delay_ms(value: &str) -> Result<f64, String> {
    match value.parse::<f64>() {
        Ok(v) if v.is_finite() && (0.0..=2000.0).contains(&v) => Ok(v),
        _ => Err(format!("{value}: expected a delay between 0 and 2000 ms")),
    }
}

const FILES: [&str; 3] = ["lookahead.csv", "lookahead.json", "lookahead.png"];

/// Entry point.
pub fn run(args: Args) -> Result<()> {
    let paths: Vec<PathBuf> = if args.scenarios.is_empty() {
        lookahead::DEFAULT_SCENARIOS
            .iter()
            .map(PathBuf::from)
            .collect()
    } else {
        args.scenarios.clone()
    };
    let settings = if args.delays_ms.is_empty() {
        lookahead::Settings::default()
    } else {
        lookahead::Settings {
            delays_s: args.delays_ms.iter().map(|d| d * 1e-3).collect(),
        }
    };
    let out = OutputDir::lock(&args.out)?;
    let files: Vec<PathBuf> = FILES.iter().map(|f| out.path(f)).collect();
    output::remove_stale(&files.iter().map(PathBuf::as_path).collect::<Vec<_>>())?;
    let loaded = cases::load(&paths, "scenario", args.limits.max_steps)?;
    let runs = lookahead::plan(loaded.len(), &settings);
    let total_steps: usize = runs.iter().map(|(i, _, _)| loaded[*i].steps).sum();
    let setups: Vec<_> = loaded.into_iter().map(|c| c.setup).collect();
    println!(
        "{} runs ({} cases x {} delays, three shapings), {total_steps} control intervals",
        runs.len(),
        setups.len(),
        settings.delays_s.len(),
    );
    let bar = progress::bar(runs.len() as u64, "look-ahead sweep");
    let rows = lookahead::run(&setups, &settings, &mut |done, _, running| {
        bar.set_position(done as u64);
        bar.set_message(text::name(running));
    })
    .context("the look-ahead sweep")?;
    bar.finish_and_clear();

    output::with_partial(&out.path("lookahead.csv"), |partial| {
        let mut writer = csv::Writer::from_path(partial)?;
        for row in &rows {
            writer.serialize(row)?;
        }
        writer.flush()?;
        Ok(())
    })?;
    plot(&rows, &out)?;
    output::write_atomically(
        &out.path("lookahead.json"),
        serde_json::to_string_pretty(&rows)?,
    )?;

    println!(
        "\n| case | shaping | added delay [ms] | contour error max / RMS [mm] | time-indexed max x / z [mm] | completed |\n|---|---|---|---|---|---|"
    );
    for r in &rows {
        println!(
            "| {} | {} | {:.0} | {:.2} / {:.2} | {:.2} / {:.2} | {} |",
            text::name(&r.case),
            r.shaping.label(),
            r.added_delay_s * 1e3,
            r.max_contour_error_m * 1e3,
            r.rms_contour_error_m * 1e3,
            r.max_position_error_x_m * 1e3,
            r.max_position_error_z_m * 1e3,
            if r.completed { "yes" } else { "no" }
        );
    }
    println!(
        "\nwritten: {}",
        files
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

/// Max and RMS contour error against the added delay, one line per case and shaping (the
/// unshaped run starts both lines of a case).
fn plot(rows: &[Row], out: &OutputDir) -> Result<()> {
    let mut cases: Vec<&str> = Vec::new();
    for r in rows {
        if !cases.contains(&r.case.as_str()) {
            cases.push(&r.case);
        }
    }
    let mut max = Panel::new(
        "max contour error against the added delay",
        "added delay [ms]",
        "max contour error [mm]",
    );
    let mut rms = Panel::new(
        "RMS contour error against the added delay",
        "added delay [ms]",
        "RMS contour error [mm]",
    );
    for (color, case) in cases.iter().enumerate() {
        for family in Family::ALL {
            let of_line =
                |r: &&Row| r.case == *case && (r.shaping == family || r.requested_delay_s == 0.0);
            let mut line: Vec<&Row> = rows.iter().filter(of_line).collect();
            line.sort_by(|a, b| a.added_delay_s.total_cmp(&b.added_delay_s));
            let points = |f: fn(&Row) -> f64| -> Vec<(f64, f64)> {
                line.iter()
                    .map(|r| (r.added_delay_s * 1e3, f(r) * 1e3))
                    .collect()
            };
            let label = format!("{} ({})", text::name(case), family.label());
            let (a, b) = match family {
                Family::Delay => (
                    Series::line(label.clone(), points(|r| r.max_contour_error_m)),
                    Series::line(label, points(|r| r.rms_contour_error_m)),
                ),
                Family::MovingAverage => (
                    Series::dashed(label.clone(), points(|r| r.max_contour_error_m)),
                    Series::dashed(label, points(|r| r.rms_contour_error_m)),
                ),
                Family::Both => (
                    Series::points(label.clone(), points(|r| r.max_contour_error_m)),
                    Series::points(label, points(|r| r.rms_contour_error_m)),
                ),
            };
            max = max.with(a.with_color(color));
            rms = rms.with(b.with_color(color));
        }
    }
    save_png(&out.path("lookahead.png"), &[max, rms], 2, (800, 560))
}
