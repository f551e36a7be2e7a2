//! `cargo xtask lookahead [--out DIR] [--scenario FILE ...] [--delays-ms D ...]`: the operator
//! look-ahead's trade-off (issue 20, thesis sections 5.1.3 and 6.2). Every scenario (by default
//! the nominal square and the two paths of `scenarios/lookahead/`: diagonals with quick
//! reversals, pitch changes) runs with its operator's command shaped by each added delay d: a
//! pure delay, a moving average of the same group delay (window 2 d + h), and both (a delay of
//! d / 2 and a window of d + h). Writes
//! `DIR/lookahead.csv` and `DIR/lookahead.json` (one row per run: the max and RMS contour error,
//! the time-indexed error, the added delay) and `DIR/lookahead.png` (max and RMS contour error
//! against the added delay, in mm and ms).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use serde::Serialize;
use sim_harness::arm_control::shaping::CommandShaping;
use sim_harness::closed_loop;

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

const DEFAULT_DELAYS_MS: [f64; 9] = [0.0, 20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 160.0, 200.0];
const DEFAULT_SCENARIOS: [&str; 3] = [
    "scenarios/square/nominal.ron",
    "scenarios/lookahead/diagonals_reversals.ron",
    "scenarios/lookahead/pitch_changes.ron",
];
const FILES: [&str; 3] = ["lookahead.csv", "lookahead.json", "lookahead.png"];

/// The two shapings of one added delay d \[s\] at interval h \[s\].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
enum Family {
    /// A pure delay of d.
    Delay,
    /// A moving average over 2 d + h: group delay d.
    MovingAverage,
    /// Both: a delay of d / 2 and a moving average over d + h (group delay d / 2 + d / 2).
    Both,
}

impl Family {
    fn label(self) -> &'static str {
        match self {
            Self::Delay => "delay",
            Self::MovingAverage => "moving average",
            Self::Both => "delay + moving average",
        }
    }

    fn shaping(self, delay_s: f64, h: f64) -> CommandShaping {
        match self {
            Self::Delay => CommandShaping::delay(delay_s),
            Self::MovingAverage => CommandShaping {
                delay_s: 0.0,
                smoothing_windows_s: if delay_s > 0.0 {
                    vec![2.0 * delay_s + h]
                } else {
                    Vec::new()
                },
            },
            Self::Both => CommandShaping {
                delay_s: 0.5 * delay_s,
                smoothing_windows_s: if delay_s > 0.0 {
                    vec![delay_s + h]
                } else {
                    Vec::new()
                },
            },
        }
    }
}

/// One run of the sweep (SI units).
#[derive(Debug, Clone, Serialize)]
struct Row {
    case: String,
    shaping: Family,
    requested_delay_s: f64,
    added_delay_s: f64,
    completed: bool,
    max_contour_error_m: f64,
    rms_contour_error_m: f64,
    max_position_error_x_m: f64,
    max_position_error_z_m: f64,
    max_pitch_error_rad: f64,
    ik_relaxations: usize,
    solver_failures: usize,
}

/// Entry point.
pub fn run(args: Args) -> Result<()> {
    let paths: Vec<PathBuf> = if args.scenarios.is_empty() {
        DEFAULT_SCENARIOS.iter().map(PathBuf::from).collect()
    } else {
        args.scenarios.clone()
    };
    let delays: Vec<f64> = if args.delays_ms.is_empty() {
        DEFAULT_DELAYS_MS.to_vec()
    } else {
        args.delays_ms.clone()
    };
    let out = OutputDir::lock(&args.out)?;
    let files: Vec<PathBuf> = FILES.iter().map(|f| out.path(f)).collect();
    output::remove_stale(&files.iter().map(PathBuf::as_path).collect::<Vec<_>>())?;
    let loaded = cases::load(&paths, "scenario", args.limits.max_steps)?;
    for case in &loaded {
        if case.setup.scenario.operator.path().is_some() {
            bail!(
                "{}: a predefined path is followed unshaped; the look-ahead sweep needs a joystick script",
                case.path.display()
            );
        }
    }
    // Every run: (case, family, delay); the zero delay once per case.
    let mut runs = Vec::new();
    for (index, _) in loaded.iter().enumerate() {
        for &d in &delays {
            runs.push((index, Family::Delay, d * 1e-3));
            if d > 0.0 {
                runs.push((index, Family::MovingAverage, d * 1e-3));
                runs.push((index, Family::Both, d * 1e-3));
            }
        }
    }
    let total_steps: usize = runs.iter().map(|(i, _, _)| loaded[*i].steps).sum();
    println!(
        "{} runs ({} cases x {} delays, three shapings), {total_steps} control intervals",
        runs.len(),
        loaded.len(),
        delays.len()
    );
    let bar = progress::bar(runs.len() as u64, "look-ahead sweep");
    let mut rows = Vec::with_capacity(runs.len());
    for (index, family, delay_s) in runs {
        let case = &loaded[index];
        let mut setup = case.setup.clone();
        let h = setup.scenario.control_interval_s;
        setup.scenario.shaping = family.shaping(delay_s, h);
        setup.scenario.validate().with_context(|| {
            format!(
                "{} with {} {delay_s} s",
                case.path.display(),
                family.label()
            )
        })?;
        bar.set_message(format!(
            "{} {} {:.0} ms",
            text::name(&setup.scenario.name),
            family.label(),
            delay_s * 1e3
        ));
        let result = closed_loop::run(&setup, &mut |_| {})
            .with_context(|| format!("running {}", case.path.display()))?;
        let s = &result.summary;
        rows.push(Row {
            case: s.case.clone(),
            shaping: family,
            requested_delay_s: delay_s,
            added_delay_s: s.added_delay_s,
            completed: s.completed,
            max_contour_error_m: s.max_contour_error_m,
            rms_contour_error_m: s.rms_contour_error_m,
            max_position_error_x_m: s.max_abs_position_error_m.x,
            max_position_error_z_m: s.max_abs_position_error_m.z,
            max_pitch_error_rad: s.max_abs_pitch_error_rad,
            ik_relaxations: s.ik_relaxations,
            solver_failures: s.solver_failures,
        });
        bar.inc(1);
    }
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
        for family in [Family::Delay, Family::MovingAverage, Family::Both] {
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
