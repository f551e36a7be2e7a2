//! `cargo xtask square [--scenario FILE | --all] [--out DIR]`: the closed-loop square trajectory
//! of thesis section 4.2. Each case writes `trajectory.csv`, `summary.json` and PNG plots matching
//! the thesis's Figures 4.10-4.28 into `DIR/<case>/`; `--all` also writes `DIR/report.md`, one
//! table of every case next to the thesis's numbers.
//!
//! Plots show mm, bar and L/min; the CSV and JSON stay in SI units.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Parser;
use sim_harness::closed_loop::{self, Record, RunResult, Summary};
use sim_harness::report;

use crate::cases::{self, Case};
use crate::output::{self, OutputDir};
use crate::plot::{Panel, Series, save_png};
use crate::{progress, text};

/// Arguments of `cargo xtask square`.
#[derive(Debug, Parser)]
pub struct Args {
    /// Scenario file to run. Default: scenarios/square/nominal.ron.
    #[arg(long, conflicts_with = "all")]
    scenario: Option<PathBuf>,
    /// Run every scenario in the scenario folder (scenarios/square/).
    #[arg(long)]
    all: bool,
    /// Folder of the scenarios for `--all`.
    #[arg(long, default_value = "scenarios/square")]
    scenarios: PathBuf,
    /// Output folder; each case writes into its own subfolder.
    #[arg(long, default_value = "target/square")]
    out: PathBuf,
    #[command(flatten)]
    limits: cases::Limits,
}

/// Every file a case may write into its folder: removed before the case runs, so that a case
/// that fails or is interrupted leaves none of an earlier run's files beside its own.
const CASE_FILES: [&str; 14] = [
    "trajectory.csv",
    "summary.json",
    "xz_path.png",
    "xz_corners.png",
    "position_error.png",
    "velocity_error.png",
    "cylinder_positions.png",
    "cylinder_velocities.png",
    "cartesian_position.png",
    "cartesian_velocity.png",
    "valve_flows.png",
    "flow_sum.png",
    "pressures.png",
    "length_deviation.png",
];

const MM: f64 = 1e3;
const BAR: f64 = 1e-5;
const L_MIN: f64 = 6e4; // m^3/s -> L/min

fn series(records: &[Record], label: &str, f: impl Fn(&Record) -> f64) -> Series {
    Series::line(label, records.iter().map(|r| (r.time, f(r))).collect())
}

fn dashed(records: &[Record], label: &str, f: impl Fn(&Record) -> f64) -> Series {
    Series::dashed(label, records.iter().map(|r| (r.time, f(r))).collect())
}

fn per_cylinder(
    records: &[Record],
    title: &str,
    y_label: &str,
    actual: impl Fn(&Record, usize) -> f64,
    reference: impl Fn(&Record, usize) -> f64,
    reference_label: &str,
) -> Vec<Panel> {
    (0..4)
        .map(|i| {
            Panel::new(format!("{title}, cylinder {}", i + 1), "time [s]", y_label)
                .with(series(records, "simulated", |r| actual(r, i)))
                .with(dashed(records, reference_label, |r| reference(r, i)).with_color(1))
        })
        .collect()
}

/// The figures of one case as they are written: the folder and the files so far.
struct Figures<'a> {
    dir: &'a Path,
    written: Vec<String>,
}

impl Figures<'_> {
    fn save(
        &mut self,
        file: &str,
        panels: &[Panel],
        columns: usize,
        size: (u32, u32),
    ) -> Result<()> {
        save_png(&self.dir.join(file), panels, columns, size)?;
        self.written.push(file.to_owned());
        Ok(())
    }
}

/// Draws the figures of one case into `dir`; returns the files written.
fn plots(result: &RunResult, dir: &Path) -> Result<Vec<String>> {
    let mut figures = Figures {
        dir,
        written: Vec::new(),
    };
    path_figures(result, &mut figures)?;
    error_figures(result, &mut figures)?;
    motion_figures(result, &mut figures)?;
    hydraulic_figures(result, &mut figures)?;
    Ok(figures.written)
}

/// Fig 4.10, the path in XZ, and its corners magnified.
fn path_figures(result: &RunResult, figures: &mut Figures<'_>) -> Result<()> {
    let r = &result.records;
    let name = &result.summary.case;
    // Fig 4.10: the path in XZ.
    let xz = |p: &Record| (p.pose[0], p.pose[1]);
    let xz_ref = |p: &Record| (p.reference[0], p.reference[1]);
    let mut path = Panel::new(format!("{name}: tool path in XZ"), "x [m]", "z [m]")
        .with(Series::line("simulated", r.iter().map(xz).collect()))
        .with(Series::dashed("reference", r.iter().map(xz_ref).collect()).with_color(1));
    path.equal_aspect = true;
    figures.save("xz_path.png", &[path], 1, (900, 800))?;

    // The corners, where the error is made, magnified: +-20 mm around each point where the
    // operator's command turns.
    let turns: Vec<&Record> = r
        .windows(2)
        .filter(|w| w[0].command != w[1].command && w[1].command.iter().any(|c| *c != 0.0))
        .map(|w| &w[1])
        .take(4)
        .collect();
    let corners: Vec<Panel> = turns
        .iter()
        .map(|c| {
            let (cx, cz) = xz_ref(c);
            let mut panel = Panel::new(
                format!("turn at t = {:.1} s", c.time),
                "x [mm] from the corner",
                "z [mm] from the corner",
            )
            .with(Series::line(
                "simulated",
                r.iter()
                    .map(|p| ((p.pose[0] - cx) * MM, (p.pose[1] - cz) * MM))
                    .collect(),
            ))
            .with(
                Series::dashed(
                    "reference",
                    r.iter()
                        .map(|p| ((p.reference[0] - cx) * MM, (p.reference[1] - cz) * MM))
                        .collect(),
                )
                .with_color(1),
            );
            panel.x_range = Some((-20.0, 20.0));
            panel.y_range = Some((-20.0, 20.0));
            panel
        })
        .collect();
    if !corners.is_empty() {
        figures.save("xz_corners.png", &corners, 2, (520, 500))?;
    }

    Ok(())
}

/// Fig 4.11-4.12: position and velocity tracking errors.
fn error_figures(result: &RunResult, figures: &mut Figures<'_>) -> Result<()> {
    let r = &result.records;
    // Fig 4.11-4.12: position and velocity tracking errors, in the frame the operator commands
    // (the base frame but in tool-frame mode).
    let s = &result.summary;
    let mode = s.control_mode;
    let err = |j: usize| move |p: &Record| closed_loop::commanded_frame_errors(mode, p).0[j] * MM;
    let verr = |j: usize| move |p: &Record| closed_loop::commanded_frame_errors(mode, p).1[j];
    let frame = if s.error_frame == "base" {
        String::new()
    } else {
        format!(" ({} frame)", s.error_frame)
    };
    figures.save(
        "position_error.png",
        &[
            Panel::new(
                format!(
                    "position error{frame}, max |x| {:.2} mm, max |z| {:.2} mm",
                    s.max_abs_position_error_m.x * MM,
                    s.max_abs_position_error_m.z * MM
                ),
                "time [s]",
                "reference - tool [mm]",
            )
            .with(series(r, "x", err(0)))
            .with(series(r, "z", err(1))),
            Panel::new("pitch error", "time [s]", "reference - tool [mrad]").with(series(
                r,
                "pitch",
                |p| (p.reference[2] - p.pose[2]) * 1e3,
            )),
        ],
        1,
        (1100, 380),
    )?;
    figures.save(
        "velocity_error.png",
        &[Panel::new(
            format!(
                "velocity error{frame}, max |x| {:.3} m/s, max |z| {:.3} m/s",
                s.max_abs_velocity_error_m_s.x, s.max_abs_velocity_error_m_s.z
            ),
            "time [s]",
            "command - tool [m/s]",
        )
        .with(series(r, "x", verr(0)))
        .with(series(r, "z", verr(1)))],
        1,
        (1100, 420),
    )?;

    Ok(())
}

/// Fig 4.13-4.16: cylinder and cartesian positions and velocities.
fn motion_figures(result: &RunResult, figures: &mut Figures<'_>) -> Result<()> {
    let r = &result.records;
    // Fig 4.13-4.14: cylinder positions and velocities.
    figures.save(
        "cylinder_positions.png",
        &per_cylinder(
            r,
            "length",
            "L [mm]",
            |p, i| p.lengths[i] * MM,
            |p, i| p.length_reference[i] * MM,
            "reference (integrated L_dot_ref)",
        ),
        2,
        (700, 360),
    )?;
    figures.save(
        "cylinder_velocities.png",
        &per_cylinder(
            r,
            "velocity",
            "L_dot [mm/s]",
            |p, i| p.velocities[i] * MM,
            |p, i| p.velocity_reference[i] * MM,
            "reference (IK)",
        ),
        2,
        (700, 360),
    )?;

    // Fig 4.15-4.16: cartesian position and velocity.
    let coord = |j: usize, title: &str, unit: &str, scale: f64| {
        Panel::new(title.to_owned(), "time [s]", unit.to_owned())
            .with(series(r, "tool", move |p| p.pose[j] * scale))
            .with(dashed(r, "reference", move |p| p.reference[j] * scale).with_color(1))
    };
    figures.save(
        "cartesian_position.png",
        &[
            coord(0, "x", "x [m]", 1.0),
            coord(1, "z", "z [m]", 1.0),
            coord(2, "pitch", "pitch [deg]", 180.0 / std::f64::consts::PI),
        ],
        1,
        (1100, 300),
    )?;
    let vel = |j: usize, title: &str| {
        Panel::new(title.to_owned(), "time [s]", "velocity [m/s]")
            .with(series(r, "tool", move |p| p.task_velocity[j]))
            .with(dashed(r, "command", move |p| p.command[j]).with_color(1))
    };
    figures.save(
        "cartesian_velocity.png",
        &[vel(0, "x velocity"), vel(1, "z velocity")],
        1,
        (1100, 340),
    )?;

    Ok(())
}

/// Fig 4.17-4.21: valve flows, their sum against the pump, pressures, and the deviation from
/// the desired lengths.
fn hydraulic_figures(result: &RunResult, figures: &mut Figures<'_>) -> Result<()> {
    let r = &result.records;
    let s = &result.summary;
    // Fig 4.17: valve flows against their references.
    let flows: Vec<Panel> = (0..4)
        .map(|i| {
            Panel::new(
                format!("valve flow, cylinder {}", i + 1),
                "time [s]",
                "flow [L/min]",
            )
            // The plant's flow last, so the noisy references do not hide it.
            .with(
                series(r, "flow reference (MPC)", move |p| {
                    p.flow_references[i] * L_MIN
                })
                .with_color(1),
            )
            .with(dashed(r, "flow target (IK)", move |p| p.flow_targets[i] * L_MIN).with_color(2))
            .with(series(r, "valve flow (plant)", move |p| p.valve_flows[i] * L_MIN).with_color(0))
        })
        .collect();
    figures.save("valve_flows.png", &flows, 2, (700, 360))?;

    // Fig 4.18: the sum of flows against the pump limit.
    let limit = s.pump_flow_limit_m3_s * L_MIN;
    figures.save(
        "flow_sum.png",
        &[Panel::new(
            format!("sum of |valve flows|, pump limit {limit:.1} L/min"),
            "time [s]",
            "flow [L/min]",
        )
        .with(series(r, "sum |flow reference|", |p| {
            p.flow_references.iter().map(|u| u.abs()).sum::<f64>() * L_MIN
        }))
        .with(series(r, "sum |valve flow|", |p| {
            p.valve_flows.iter().map(|u| u.abs()).sum::<f64>() * L_MIN
        }))
        .with(series(r, "pump flow", |p| p.pump_flow * L_MIN))
        .with(
            Series::dashed("pump limit", vec![(0.0, limit), (s.sim_time_s, limit)]).with_color(1),
        )],
        1,
        (1100, 420),
    )?;

    // Fig 4.19: chamber and supply pressures.
    let pressures: Vec<Panel> = (0..4)
        .map(|i| {
            Panel::new(
                format!("pressures, cylinder {}", i + 1),
                "time [s]",
                "pressure [bar]",
            )
            .with(series(r, "P_C1 (cap)", move |p| p.cap_pressures[i] * BAR))
            .with(series(r, "P_C2 (rod)", move |p| p.rod_pressures[i] * BAR))
            .with(dashed(r, "P_s (supply)", |p| p.supply_pressure * BAR).with_color(2))
        })
        .collect();
    figures.save("pressures.png", &pressures, 2, (700, 360))?;

    // Fig 4.20-4.21: deviation from the desired lengths of the null-space objective.
    let desired = result.desired_lengths;
    let mut deviation = Panel::new(
        "deviation from the desired lengths L_desired",
        "time [s]",
        "L - L_desired [mm]",
    );
    for i in 0..4 {
        deviation = deviation.with(series(r, &format!("cylinder {}", i + 1), move |p| {
            (p.lengths[i] - desired[i]) * MM
        }));
    }
    figures.save("length_deviation.png", &[deviation], 1, (1100, 420))?;
    Ok(())
}

/// Runs one case with a progress bar and writes its files into `dir` (emptied of its files
/// before the first case ran), the summary last.
fn run_case(case: &Case, dir: &Path) -> Result<(RunResult, Vec<String>)> {
    let setup = &case.setup;
    let bar = progress::bar(1000, &text::name(&setup.scenario.name));
    let result = closed_loop::run(setup, &mut |fraction| {
        bar.set_position((fraction * 1000.0) as u64)
    })
    .with_context(|| format!("running scenario {}", case.path.display()))?;
    bar.finish_and_clear();
    output::with_partial(&dir.join("trajectory.csv"), |partial| {
        Ok(closed_loop::write_csv(&result.records, partial)?)
    })?;
    let files = plots(&result, dir)?;
    if let Some(file) = files.iter().find(|f| !CASE_FILES.contains(&f.as_str())) {
        bail!("{file} is missing in the list of a case's files (square.rs, CASE_FILES)");
    }
    output::write_atomically(
        &dir.join("summary.json"),
        serde_json::to_string_pretty(&result.summary)?,
    )?;
    Ok((result, files))
}

/// Entry point.
pub fn run(args: Args) -> Result<()> {
    let paths: Vec<PathBuf> = if args.all {
        let mut p: Vec<PathBuf> = std::fs::read_dir(&args.scenarios)
            .with_context(|| format!("reading {}", args.scenarios.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "ron"))
            .collect();
        p.sort();
        if p.is_empty() {
            bail!("no scenario files (*.ron) in {}", args.scenarios.display());
        }
        p
    } else {
        vec![
            args.scenario
                .unwrap_or_else(|| args.scenarios.join("nominal.ron")),
        ]
    };
    let out = OutputDir::lock(&args.out)?;
    // Nothing of an earlier run may look like this run's: the report goes first (it describes
    // case folders that this run changes), then every file is checked before any case runs,
    // then every file of the cases about to run goes.
    output::remove_stale(&[&out.path("report.md")])?;
    let cases = cases::load(&paths, "scenario", args.limits.max_steps)?;
    let total = cases::total_steps(&cases);
    args.limits.output.check_csv(
        &[(
            "the trajectory.csv files",
            total,
            closed_loop::csv_header().len(),
        )],
        &format!("{total} control intervals in {} cases", cases.len()),
    )?;
    let dirs = cases::prepare(&out, &cases, &CASE_FILES)?;
    let earlier = cases::earlier_note(&cases::earlier_folders(&out, &cases, &CASE_FILES)?);
    let mut results = Vec::with_capacity(cases.len());
    for (case, dir) in cases.iter().zip(&dirs) {
        let (result, files) = run_case(case, dir)?;
        println!(
            "{}: {} (plots, trajectory.csv, summary.json)",
            text::name(&result.summary.case),
            dir.display()
        );
        results.push((result.summary, files));
    }
    let failed: Vec<&str> = results
        .iter()
        .filter(|(s, _)| s.integration_failed)
        .map(|(s, _)| s.case.as_str())
        .collect();
    if args.all && !earlier.is_empty() {
        println!("\n{}", earlier.trim_end());
    }
    println!("\n{}", report::SQUARE_TABLE_HEAD);
    for (s, _) in &results {
        println!("{}", report::square_table_row(s));
    }
    println!("\n{}", report::ENERGY_TABLE_HEAD);
    for (s, _) in &results {
        println!("{}", report::energy_table_row(&s.case, &s.energy));
    }
    if args.all {
        let cases: Vec<(&Summary, &[String])> =
            results.iter().map(|(s, f)| (s, f.as_slice())).collect();
        let path = out.path("report.md");
        output::write_atomically(&path, report::square_report(&cases, &earlier))?;
        println!("\nreport: {}", path.display());
    }
    if !failed.is_empty() {
        bail!(
            "the plant's integration failed in {} (a failure of the simulation, not a result; see its summary.json)",
            failed.join(", ")
        );
    }
    Ok(())
}
