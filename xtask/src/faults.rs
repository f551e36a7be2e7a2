//! `cargo xtask faults [--scenarios DIR] [--case NAME]... [--out DIR] [--no-comparison]`: every
//! fault case of `scenarios/faults/` through the closed loop, with the controller's supervisor
//! and (unless `--no-comparison`) once more without it, to show what the supervisor buys.
//!
//! Writes per case `DIR/<case>/`: `trajectory.csv` and `supervision.csv` (SI units),
//! `report.json` (the figures of `sim_harness::report::FaultReport`, and the unsupervised run's),
//! `signals.png` (position error, the cylinder at fault, flow references, pump flow and margin,
//! operator command) and `xz_path.png`; and `DIR/report.md` and `DIR/report.json` for all cases.
//! The summaries are written under temporary names and renamed at the end, and stale ones are
//! removed first, so a failed run never leaves a report that looks complete.
//!
//! Plots show mm, bar and L/min; CSV and JSON stay in SI units.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Parser;
use sim_harness::arm_control::supervisor::{EventKind, Mode};
use sim_harness::closed_loop::{self, Record, RunResult, SupervisionRecord};
use sim_harness::scenario::Setup;
use studies::faults::{self, CaseReport, Settings, Supervision};

use crate::plot::{Panel, Series, save_png};
use crate::{output, progress};

/// Arguments of `cargo xtask faults`.
#[derive(Debug, Parser)]
pub struct Args {
    /// Folder of the fault cases (every `*.ron` in it).
    #[arg(long, default_value = "scenarios/faults")]
    scenarios: PathBuf,
    /// Run only these cases (file stems, repeatable). Default: all.
    #[arg(long = "case")]
    cases: Vec<String>,
    /// Output folder.
    #[arg(long, default_value = "target/faults")]
    out: PathBuf,
    /// Skip the comparison run without the supervisor.
    #[arg(long)]
    no_comparison: bool,
    /// Error below which the arm counts as tracking again, for the time to recover \[mm\].
    #[arg(long, default_value_t = 10.0)]
    recovered_error_mm: f64,
    #[command(flatten)]
    limits: crate::cases::Limits,
}

/// Every file a case writes into its folder, removed before the first case runs.
const CASE_FILES: [&str; 5] = [
    "trajectory.csv",
    "supervision.csv",
    "report.json",
    "signals.png",
    "xz_path.png",
];

const MM: f64 = 1e3;
const BAR: f64 = 1e-5;
const L_MIN: f64 = 6e4; // m^3/s -> L/min

fn time_series(
    result: &RunResult,
    label: &str,
    f: impl Fn(&Record, &SupervisionRecord) -> f64,
) -> Series {
    Series::line(
        label,
        result
            .records
            .iter()
            .zip(&result.supervision.records)
            .map(|(r, s)| (r.time, f(r, s)))
            .collect(),
    )
}

/// A 0/1 indicator drawn at `height` (the fault window, the safe stop).
fn indicator(
    result: &RunResult,
    label: &str,
    height: f64,
    on: impl Fn(&SupervisionRecord) -> bool,
) -> Series {
    Series::dashed(
        label,
        result
            .supervision
            .records
            .iter()
            .map(|s| (s.time, if on(s) { height } else { 0.0 }))
            .collect(),
    )
}

/// The cylinder a case is about: the faulted one, else the first to reach a stroke limit, else
/// the one with most rejected samples, else cylinder 3 (the base path's busiest).
fn cylinder_of(setup: &Setup, result: &RunResult) -> usize {
    if let Some(c) = setup.scenario.faults.iter().find_map(|f| f.kind.cylinder()) {
        return c;
    }
    if let Some(c) = result
        .supervision
        .events
        .iter()
        .find(|e| e.kind == EventKind::StrokeLimit)
        .and_then(|e| e.cylinder)
    {
        // Events number cylinders from 1.
        return c.saturating_sub(1);
    }
    let mut counts = [0usize; 4];
    for s in &result.supervision.records {
        for (i, r) in s.rejected.iter().enumerate() {
            counts[i] += usize::from(*r);
        }
    }
    match (0..4).max_by_key(|&i| counts[i]) {
        Some(i) if counts[i] > 0 => i,
        _ => 2,
    }
}

/// Draws `signals.png` and `xz_path.png` of a case into `dir`; returns their names.
fn plots(
    setup: &Setup,
    result: &RunResult,
    unsupervised: Option<&RunResult>,
    dir: &Path,
) -> Result<Vec<String>> {
    let mut panels = tracking_panels(setup, result, unsupervised).to_vec();
    panels.extend(hydraulic_panels(setup, result));
    save_png(&dir.join("signals.png"), &panels, 2, (760, 380))?;
    let xz = xz_panel(&setup.scenario.name, result, unsupervised);
    save_png(&dir.join("xz_path.png"), &[xz], 1, (800, 700))?;
    Ok(vec!["signals.png".into(), "xz_path.png".into()])
}

/// The error against the controller's reference (with the fault window and the safe stop),
/// the same with and without the supervisor, and the length of the cylinder the case is about.
fn tracking_panels(
    setup: &Setup,
    result: &RunResult,
    unsupervised: Option<&RunResult>,
) -> [Panel; 3] {
    let name = &setup.scenario.name;
    let c = cylinder_of(setup, result);
    let error =
        |r: &Record, s: &SupervisionRecord, j: usize| (s.controller_reference[j] - r.pose[j]) * MM;
    let max_error = result
        .records
        .iter()
        .zip(&result.supervision.records)
        .map(|(r, s)| error(r, s, 0).abs().max(error(r, s, 1).abs()))
        .filter(|v| v.is_finite())
        .fold(1.0, f64::max);
    let error_panel = Panel::new(
        format!("{name}: controller reference - tool"),
        "time [s]",
        "error [mm]",
    )
    .with(time_series(result, "x", |r, s| error(r, s, 0)))
    .with(time_series(result, "z", |r, s| error(r, s, 1)))
    .with(indicator(result, "fault active", max_error, |s| s.fault_active).with_color(4))
    .with(
        indicator(result, "safe stop", 0.8 * max_error, |s| {
            s.mode == Mode::SafeStop
        })
        .with_color(3),
    );
    let xz_error = |r: &RunResult| {
        r.records
            .iter()
            .zip(&r.supervision.records)
            .map(|(p, s)| {
                let e = (s.controller_reference[0] - p.pose[0])
                    .hypot(s.controller_reference[1] - p.pose[1]);
                (p.time, e * MM)
            })
            .collect::<Vec<_>>()
    };
    let mut comparison = Panel::new(
        "|controller reference - tool| in XZ, with and without the supervisor",
        "time [s]",
        "error [mm]",
    )
    .with(Series::line("with supervisor", xz_error(result)));
    if let Some(u) = unsupervised {
        comparison =
            comparison.with(Series::dashed("without supervisor", xz_error(u)).with_color(5));
    }
    let mut length_panel = Panel::new(format!("cylinder {} length", c + 1), "time [s]", "L [mm]")
        .with(time_series(result, "true", |r, _| r.lengths[c] * MM))
        .with(time_series(result, "used by the controller", |_, s| {
            s.estimated_lengths[c] * MM
        }))
        .with(
            Series::points(
                "measured",
                result
                    .records
                    .iter()
                    .map(|r| (r.time, r.measured_lengths[c] * MM))
                    .collect(),
            )
            .with_color(3),
        );
    // Keep the view on the cylinder's own range; a spike or a stuck value shows as points.
    let (lo, hi) = result
        .records
        .iter()
        .map(|r| r.lengths[c] * MM)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo.is_finite() && hi.is_finite() {
        let pad = (0.3 * (hi - lo)).max(60.0);
        length_panel.y_range = Some((lo - pad, hi + pad));
    }
    [error_panel, comparison, length_panel]
}

/// The valve flow references, their sum against the pump, the load-sensing margin and the
/// operator's command.
fn hydraulic_panels(setup: &Setup, result: &RunResult) -> [Panel; 4] {
    let mut flows = Panel::new("valve flow references (MPC)", "time [s]", "flow [L/min]");
    for i in 0..4 {
        flows = flows.with(time_series(
            result,
            &format!("valve {}", i + 1),
            move |r, _| r.flow_references[i] * L_MIN,
        ));
    }
    let limit = setup.scenario.mpc.pump_flow_limit * L_MIN;
    let end = result.records.last().map_or(0.0, |r| r.time);
    let pump = Panel::new(
        format!("sum of |flow references| and pump flow, limit {limit:.0} L/min"),
        "time [s]",
        "flow [L/min]",
    )
    .with(time_series(result, "sum |flow reference|", |r, _| {
        r.flow_references.iter().map(|u| u.abs()).sum::<f64>() * L_MIN
    }))
    .with(time_series(result, "pump flow", |r, _| r.pump_flow * L_MIN))
    .with(Series::dashed("limit", vec![(0.0, limit), (end, limit)]).with_color(1));
    let margin = Panel::new(
        "load-sensing margin P_s - P_LS (measured)",
        "time [s]",
        "pressure [bar]",
    )
    .with(time_series(result, "P_s - P_LS", |_, s| {
        s.supply_margin_pa * BAR
    }))
    .with(
        Series::dashed(
            "nominal dP_LS",
            vec![
                (0.0, setup.nominal_hydraulics.pump.margin_pressure * BAR),
                (end, setup.nominal_hydraulics.pump.margin_pressure * BAR),
            ],
        )
        .with_color(1),
    );
    // A rejected command (NaN, 1e9) would flatten the axis: clip the drawn values to +-1 m/s.
    let clip = |v: f64| {
        if v.is_finite() {
            v.clamp(-1.0, 1.0)
        } else {
            f64::NAN
        }
    };
    let command = Panel::new(
        "operator command (clipped to +-1) and accepted command",
        "time [s]",
        "velocity [m/s], pitch rate [rad/s]",
    )
    .with(
        Series::points(
            "received x",
            result
                .supervision
                .records
                .iter()
                .map(|s| (s.time, clip(s.operator_command[0])))
                .collect(),
        )
        .with_color(5),
    )
    .with(time_series(result, "accepted x", |_, s| {
        s.accepted_command[0]
    }))
    .with(time_series(result, "accepted z", |_, s| {
        s.accepted_command[1]
    }))
    .with(time_series(result, "accepted pitch", |_, s| {
        s.accepted_command[2]
    }));
    [flows, pump, margin, command]
}

/// The tool's path in XZ against the controller's reference, and without the supervisor.
fn xz_panel(name: &str, result: &RunResult, unsupervised: Option<&RunResult>) -> Panel {
    let path_of = |r: &RunResult, label: &str| {
        Series::line(
            label,
            r.records.iter().map(|p| (p.pose[0], p.pose[1])).collect(),
        )
    };
    let mut xz = Panel::new(format!("{name}: tool path in XZ"), "x [m]", "z [m]")
        .with(path_of(result, "tool"))
        .with(
            Series::dashed(
                "controller reference",
                result
                    .supervision
                    .records
                    .iter()
                    .map(|s| (s.controller_reference[0], s.controller_reference[1]))
                    .collect(),
            )
            .with_color(1),
        );
    if let Some(u) = unsupervised {
        xz = xz.with(path_of(u, "tool without supervisor").with_color(5));
    }
    xz.equal_aspect = true;
    xz
}

/// Runs one case (loaded and checked, its folder `dir` emptied of its files) and writes its
/// files, each under a partial name renamed when complete, `report.json` last.
fn run_case(
    case: &crate::cases::Case,
    dir: &Path,
    args: &Args,
) -> Result<(CaseReport, Vec<String>)> {
    let setup = &case.setup;
    let settings = Settings {
        recovered_error_m: args.recovered_error_mm / MM,
        comparison: !args.no_comparison,
    };
    let mut bar = progress::bar(1000, &crate::text::name(&setup.scenario.name));
    let mut supervised = true;
    let run = faults::run(setup, &settings, &mut |which, fraction| {
        if supervised && which == Supervision::Off {
            bar.finish_and_clear();
            bar = progress::bar(1000, "unsupervised");
            supervised = false;
        }
        bar.set_position((fraction * 1000.0) as u64);
    })?;
    bar.finish_and_clear();
    let (result, unsupervised) = (&run.supervised, &run.unsupervised);
    output::with_partial(&dir.join("trajectory.csv"), |partial| {
        Ok(closed_loop::write_csv(&result.records, partial)?)
    })?;
    output::with_partial(&dir.join("supervision.csv"), |partial| {
        Ok(closed_loop::write_supervision_csv(
            &result.supervision,
            partial,
        )?)
    })?;
    let files = plots(setup, result, unsupervised.as_ref(), dir)?;
    let report = run.report;
    output::write_atomically(
        &dir.join("report.json"),
        &serde_json::to_string_pretty(&report)?,
    )?;
    Ok((report, files))
}

/// Entry point.
pub fn run(args: Args) -> Result<()> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&args.scenarios)
        .with_context(|| format!("reading {}", args.scenarios.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "ron"))
        .filter(|p| {
            args.cases.is_empty()
                || p.file_stem()
                    .and_then(|s| s.to_str())
                    .is_some_and(|s| args.cases.iter().any(|c| c == s))
        })
        .collect();
    paths.sort();
    if paths.is_empty() {
        bail!(
            "no fault cases (*.ron{}) in {}",
            if args.cases.is_empty() {
                String::new()
            } else {
                format!(" named {}", args.cases.join(", "))
            },
            args.scenarios.display()
        );
    }
    if !(args.recovered_error_mm.is_finite() && args.recovered_error_mm > 0.0) {
        bail!(
            "--recovered-error-mm {}: expected a positive number of millimetres",
            args.recovered_error_mm
        );
    }
    let out = crate::output::OutputDir::lock(&args.out)?;
    // Stale results must not outlive a failed run: the summaries go first, then every case is
    // checked before any runs, then every file of the cases about to run goes.
    output::remove_stale(&[&out.path("report.md"), &out.path("report.json")])?;
    let cases = crate::cases::load(&paths, "fault case", args.limits.max_steps)?;
    let total = crate::cases::total_steps(&cases);
    args.limits.output.check_csv(
        &[
            (
                "the trajectory.csv files",
                total,
                closed_loop::csv_header().len(),
            ),
            (
                "the supervision.csv files",
                total,
                closed_loop::supervision_csv_header().len(),
            ),
        ],
        &format!("{total} control intervals in {} cases", cases.len()),
    )?;
    let dirs = crate::cases::prepare(&out, &cases, &CASE_FILES)?;
    let earlier =
        crate::cases::earlier_note(&crate::cases::earlier_folders(&out, &cases, &CASE_FILES)?);
    let mut reports = Vec::with_capacity(cases.len());
    for (case, dir) in cases.iter().zip(&dirs) {
        let (report, files) = run_case(case, dir, &args)?;
        let s = &report.supervised;
        println!(
            "{}: max error {:.1} mm, recover {} s, {} fallback commands, detected: {}",
            crate::text::name(&s.case),
            s.max_position_error_m[2] * MM,
            s.time_to_recover_s
                .map_or_else(|| "-".to_owned(), |t| format!("{t:.2}")),
            s.fallback_commands,
            if s.detected.is_empty() {
                "-".to_owned()
            } else {
                format!("{:?}", s.detected)
            }
        );
        reports.push((report, files));
    }
    if !earlier.is_empty() {
        println!("\n{}", earlier.trim_end());
    }
    println!("\n{}", faults::TABLE_HEAD);
    for (r, _) in &reports {
        println!("{}", r.table_row());
    }
    let text = faults::report_markdown(
        &reports
            .iter()
            .map(|(r, f)| (r, f.as_slice()))
            .collect::<Vec<_>>(),
        &earlier,
    );
    let reports: Vec<CaseReport> = reports.into_iter().map(|(r, _)| r).collect();
    output::write_atomically(
        &out.path("report.json"),
        &serde_json::to_string_pretty(&reports)?,
    )?;
    // A fault read from a file may hold any finite number (a spike of 1e300 m): written in
    // scientific notation, not with hundreds of digits.
    output::write_atomically(&out.path("report.md"), crate::text::shorten_numbers(&text))?;
    println!("\nreport: {}", out.path("report.md").display());
    Ok(())
}
