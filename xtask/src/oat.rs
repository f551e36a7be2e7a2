//! `cargo xtask oat`: the thesis's one-at-a-time study (section 3.1.2, Table 3.1): every listed
//! value of every parameter with the others at nominal, with the spool-position-controlled and
//! the flow-controlled valve.
//!
//! Writes into the output folder (default `target/oat`):
//! - `oat_<parameter>.png`: the piston trajectories of every value, one panel per valve variant
//!   (the thesis's Figures 4.1-4.4, for all ten parameters), with the nominal run dashed;
//! - `oat_<parameter>.csv`: those trajectories (time \[s\], positions \[m\]);
//! - `plausibility.csv` and `plausibility.md`: per value and variant, whether every pressure
//!   stayed in [0, P_s,max], the pressure extremes, the final position, the travel, the rise
//!   time and the eq 3.23 RMSE against the nominal run.
//!
//! Wiring only: the study is `sim_harness::study`.

use crate::workspace_root;
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args as ClapArgs;
use sensitivity::{OatDesign, ParameterSpace};
use sim_harness::step::ValveVariant;
use sim_harness::study::{HydraulicStudy, OatParameterSweep, OatStudy, PlausibilityRow};

use crate::limits::{FIGURE_BYTES, OutputLimit, check_count, csv_bytes};
use crate::output::{self, AtomicFile, OutputDir};
use crate::plot::{Panel, Series, save_png};

/// Arguments of `cargo xtask oat`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Output folder [default: target/oat in the workspace].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Step-test parameter file (RON) [default: scenarios/hydraulics/step_test.ron].
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Problem file (RON) with the parameters and their OAT `values`, SI units [default:
    /// scenarios/morris/thesis_table_3_1.ron].
    #[arg(long)]
    pub problem: Option<PathBuf>,
    /// Largest number of samples the study keeps (its runs times the samples of each run),
    /// checked before anything runs.
    #[arg(long, default_value_t = DEFAULT_MAX_TOTAL_SAMPLES, value_parser = crate::args::count::<1>)]
    pub max_total_samples: usize,
    #[command(flatten)]
    pub output: OutputLimit,
}

/// The default of `--max-total-samples`: 5 000 000 samples kept, about 440 MB of trajectories
/// (the thesis's study keeps 86 runs of 3001 samples, 258 086).
pub const DEFAULT_MAX_TOTAL_SAMPLES: usize = 5_000_000;

/// The points of the sweep of a parameter that lists no values (minimum, nominal, maximum), as
/// `HydraulicStudy::run_oat` draws it.
const DEFAULT_POINTS: usize = 3;

/// The columns of `plausibility.csv` (one row per run).
const PLAUSIBILITY_COLUMNS: usize = 12;

/// Runs the OAT study and writes its files.
pub fn run(args: Args) -> Result<()> {
    let started = Instant::now();
    let root = workspace_root();
    let params_path = args
        .params
        .unwrap_or_else(|| root.join("scenarios/hydraulics/step_test.ron"));
    let problem_path = args
        .problem
        .unwrap_or_else(|| root.join("scenarios/morris/thesis_table_3_1.ron"));
    let out = OutputDir::lock(&args.out.unwrap_or_else(|| root.join("target/oat")))?;
    // Every file of an earlier run goes first, the per-parameter ones by their pattern (this run
    // may sweep other parameters).
    output::remove_stale(&[&out.path("plausibility.md"), &out.path("plausibility.csv")])?;
    output::remove_stale_matching(out.dir(), "oat_", ".png")?;
    output::remove_stale_matching(out.dir(), "oat_", ".csv")?;
    let params = crate::step::load_params(&params_path, None)?;
    let space = ParameterSpace::load(&problem_path)?;
    let study = HydraulicStudy::new(params, space).context("setting up the OAT study")?;
    // The size of the study, from the same design `run_oat` runs: both valve variants at the
    // nominal point and at every value of every sweep, each run keeping its whole trajectory.
    let design = OatDesign::from_listed_values(study.space(), DEFAULT_POINTS)
        .context("setting up the OAT design")?;
    let runs = 2 * design.points().rows();
    let samples = study.base().sample_count();
    check_count(
        runs as f64 * samples as f64,
        args.max_total_samples,
        &format!(
            "samples kept ({runs} runs, both valves at the problem's listed values, of {samples} samples each)"
        ),
        "the step test's duration / sample_interval",
        "--max-total-samples",
    )?;
    let sweeps: u128 = design
        .sweeps()
        .iter()
        .map(|sweep| csv_bytes(samples as u128, 1 + 2 * sweep.values.len()))
        .sum();
    args.output.check(
        &[
            (
                "plausibility.csv",
                csv_bytes(runs as u128, PLAUSIBILITY_COLUMNS),
            ),
            ("the oat_<parameter>.csv files", sweeps),
            (
                "the oat_<parameter>.png files",
                design.sweeps().len() as u128 * FIGURE_BYTES,
            ),
        ],
        &format!("{runs} runs of {samples} samples"),
    )?;
    let oat = study.run_oat().context("running the OAT study")?;
    let out_dir = out.dir();

    let rows = oat.plausibility();
    write_plausibility_csv(&out.path("plausibility.csv"), &rows)?;
    output::write_atomically(&out.path("plausibility.md"), plausibility_markdown(&rows))?;
    let mut figures = Vec::new();
    for sweep in &oat.sweeps {
        let png = out.path(&format!("oat_{}.png", sweep.name));
        plot_sweep(&png, &oat, sweep)?;
        write_sweep_csv(&out.path(&format!("oat_{}.csv", sweep.name)), sweep)?;
        figures.push(png);
    }

    let runs = rows.len();
    let failed = rows.iter().filter(|r| !r.completed).count();
    let implausible = rows.iter().filter(|r| r.completed && !r.plausible).count();
    println!(
        "oat: {runs} runs ({} parameters, both valve variants), {failed} failed, {implausible} implausible, {:.2} s; results in {}",
        oat.sweeps.len(),
        started.elapsed().as_secs_f64(),
        out_dir.display()
    );
    for r in rows.iter().filter(|r| !r.completed || !r.plausible) {
        println!(
            "  {} = {} ({}): {}",
            r.parameter,
            r.value,
            r.variant,
            if r.completed {
                format!(
                    "pressures {:.1} .. {:.1} bar",
                    r.min_pressure_pa / 1e5,
                    r.max_pressure_pa / 1e5
                )
            } else {
                format!("failed: {}", r.error)
            }
        );
    }
    println!("  plausibility.csv, plausibility.md");
    for f in &figures {
        println!("  {}", f.display());
    }
    Ok(())
}

/// Symbol and display unit of a Table 3.1 parameter, and the factor from SI to that unit.
fn display(name: &str) -> (&'static str, &'static str, f64) {
    match name {
        "tau_v" => ("τ_v", "s", 1.0),
        "tau_ls" => ("τ_LS", "s", 1.0),
        "c_v" => ("c_v", "N s/m", 1.0),
        "f_c" => ("F_c", "N", 1.0),
        "c_s" => ("c_s", "m³/(Pa s)", 1.0),
        "c_l" => ("c_l", "m³/(Pa s)", 1.0),
        "dp_ls" => ("ΔP_LS", "bar", 1e-5),
        "m_p" => ("m_p", "kg", 1.0),
        "beta" => ("β", "GPa", 1e-9),
        "f_ext" => ("F_ext", "N", 1.0),
        _ => ("", "SI", 1.0),
    }
}

/// A parameter value in its display unit, short: `0.05`, `1e-13`, `10000`.
fn format_value(name: &str, value: f64) -> String {
    let (_, unit, factor) = display(name);
    let v = value * factor;
    let text = if v != 0.0 && (v.abs() < 1e-3 || v.abs() >= 1e5) {
        format!("{v:e}")
    } else {
        format!("{}", (v * 1e6).round() / 1e6)
    };
    format!("{text} {unit}")
}

fn variant_title(variant: ValveVariant) -> &'static str {
    match variant {
        ValveVariant::PositionControlled => "spool-position-controlled valve",
        ValveVariant::FlowControlled => "flow-controlled valve",
    }
}

fn plot_sweep(path: &Path, oat: &OatStudy, sweep: &OatParameterSweep) -> Result<()> {
    let (symbol, _, _) = display(&sweep.name);
    let to_mm = |t: &[f64], x: &[f64]| -> Vec<(f64, f64)> {
        t.iter().zip(x).map(|(&t, &x)| (t, x * 1e3)).collect()
    };
    let mut panels = Vec::new();
    for variant in [
        ValveVariant::PositionControlled,
        ValveVariant::FlowControlled,
    ] {
        let mut panel = Panel::new(
            format!("{symbol} sweep (OAT), {}", variant_title(variant)),
            "time [s]",
            "piston position x_c [mm]",
        );
        if let Ok(run) = oat.nominal.variant(variant) {
            panel.series.push(
                Series::dashed(
                    "nominal",
                    to_mm(&run.trajectory.time, &run.trajectory.position),
                )
                .with_color(7),
            );
        }
        for (i, (&value, point)) in sweep.values.iter().zip(&sweep.points).enumerate() {
            let label = format!("{symbol} = {}", format_value(&sweep.name, value));
            match point.variant(variant) {
                Ok(run) => {
                    let suffix = if run.metrics.plausible {
                        ""
                    } else {
                        " (implausible)"
                    };
                    panel.series.push(
                        Series::line(
                            format!("{label}{suffix}"),
                            to_mm(&run.trajectory.time, &run.trajectory.position),
                        )
                        .with_color(i),
                    );
                }
                // A failed run has no trajectory; its legend entry says so.
                Err(_) => panel
                    .series
                    .push(Series::line(format!("{label} (failed)"), Vec::new()).with_color(i)),
            }
        }
        panels.push(panel);
    }
    // One vertical range for both panels, with head room for the legend (upper right).
    let (lo, hi) = panels
        .iter()
        .flat_map(|p| p.series.iter().flat_map(|s| s.points.iter().map(|q| q.1)))
        .filter(|y| y.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| {
            (lo.min(y), hi.max(y))
        });
    if lo < hi {
        let span = hi - lo;
        for panel in &mut panels {
            panel.y_range = Some((lo - 0.05 * span, hi + 0.5 * span));
        }
    }
    save_png(path, &panels, 2, (760, 520))
}

fn write_sweep_csv(path: &Path, sweep: &OatParameterSweep) -> Result<()> {
    let mut file = AtomicFile::create(path)?;
    let mut header = String::from("time_s");
    let mut columns = Vec::new();
    for variant in [
        ValveVariant::PositionControlled,
        ValveVariant::FlowControlled,
    ] {
        for (&value, point) in sweep.values.iter().zip(&sweep.points) {
            if let Ok(run) = point.variant(variant) {
                let _ = write!(
                    header,
                    ",{}_{}={}_position_m",
                    sim_harness::study::variant_name(variant),
                    sweep.name,
                    value
                );
                columns.push(run);
            }
        }
    }
    writeln!(file, "{header}")?;
    let samples = columns
        .iter()
        .map(|r| r.trajectory.time.len())
        .min()
        .unwrap_or(0);
    let mut line = String::new();
    for k in 0..samples {
        line.clear();
        let _ = write!(line, "{}", columns[0].trajectory.time[k]);
        for run in &columns {
            let _ = write!(line, ",{}", run.trajectory.position[k]);
        }
        writeln!(file, "{line}")?;
    }
    file.commit()
}

fn write_plausibility_csv(path: &Path, rows: &[PlausibilityRow]) -> Result<()> {
    let mut writer = csv::Writer::from_writer(AtomicFile::create(path)?);
    for row in rows {
        writer.serialize(row)?;
    }
    writer
        .into_inner()
        .map_err(|e| anyhow::anyhow!("writing {}: {}", path.display(), e.error()))?
        .commit()
}

/// The plausibility table in markdown, in display units (bar, mm).
fn plausibility_markdown(rows: &[PlausibilityRow]) -> String {
    let mut md = String::from(
        "# OAT plausibility (thesis section 3.1.2, Table 3.1)\n\n\
         Plausible: every chamber and supply pressure stayed in [0, P_s,max] = [0, 280] bar. \
         RMSE (eq 3.23) against the nominal run of the same valve variant.\n\n\
         | parameter | value | valve | plausible | pressures [bar] | final position [mm] | travel [mm] | rise time [s] | RMSE [mm] |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let value = if r.parameter == "nominal" {
            "-".to_owned()
        } else {
            format_value(&r.parameter, r.value)
        };
        let variant = match r.variant {
            "position_controlled" => "spool position",
            _ => "flow",
        };
        if r.completed {
            let rise = if r.rise_time_s.is_finite() {
                format!("{:.3}", r.rise_time_s)
            } else {
                "-".to_owned()
            };
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {:.1} .. {:.1} | {:.2} | {:.2} | {} | {:.2} |",
                r.parameter,
                value,
                variant,
                if r.plausible { "yes" } else { "**no**" },
                r.min_pressure_pa / 1e5,
                r.max_pressure_pa / 1e5,
                r.final_position_m * 1e3,
                r.travel_m * 1e3,
                rise,
                r.rmse_m * 1e3
            );
        } else {
            let _ = writeln!(
                md,
                "| {} | {} | {} | **failed** | {} | | | | |",
                r.parameter,
                value,
                variant,
                r.error.replace('|', "/")
            );
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_shown_in_display_units() {
        assert_eq!(format_value("dp_ls", 2.5e6), "25 bar");
        assert_eq!(format_value("beta", 1.5e9), "1.5 GPa");
        assert_eq!(format_value("c_l", 1e-13), "1e-13 m³/(Pa s)");
        assert_eq!(format_value("tau_v", 0.05), "0.05 s");
        assert_eq!(format_value("f_ext", 10000.0), "10000 N");
        assert_eq!(format_value("c_s", 1e-11), "1e-11 m³/(Pa s)");
    }
}
