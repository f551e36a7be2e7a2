//! `cargo xtask safety [--controller cascade|unified|both] [--matrix FILE] [--out DIR]`: the
//! safety case's fault matrix (`studies::safety`, `scenarios/safety/matrix.ron`): every failure
//! mode of the failure-mode table on every component it applies to, at every magnitude and
//! operating point, for the selected controllers, each with and without the supervisor's
//! checks, in parallel with a progress bar.
//!
//! Writes `DIR/safety.json` (`rows`, `summary`, `modes`), `DIR/safety.csv` (one line per row),
//! `DIR/report.md` (the figures, the failure-mode table with its measured columns, the rows
//! that do not hold) and `DIR/matrix.png` (the failure modes against the operating points,
//! coloured by the supervised runs' largest deviation, and by the detection time of the
//! dangerous rows). Stale files go first; the summary (`safety.json`) is written last.
//! JSON and CSV in SI units; the report and the picture in mm and s.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, ValueEnum};
use studies::safety::report::{csv, markdown, mm};
use studies::safety::{self, Row, SafetyMatrix, SafetyReport, Settings};

use crate::plot::{Heatmap, save_heatmaps};
use crate::{output, progress};

/// Which controllers run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Which {
    /// The CLIK-QP + MPC cascade.
    Cascade,
    /// The unified task-space MPC.
    Unified,
    /// Both.
    Both,
}

/// Arguments of `cargo xtask safety`.
#[derive(Debug, Parser)]
pub struct Args {
    /// The controllers to run.
    #[arg(long, value_enum, default_value_t = Which::Both)]
    controller: Which,
    /// The matrix file.
    #[arg(long, default_value = "scenarios/safety/matrix.ron")]
    matrix: PathBuf,
    /// Only these operating points (repeatable). Default: all.
    #[arg(long = "point")]
    points: Vec<String>,
    /// One row per failure mode (its first instance at its largest magnitude): the small
    /// version that `cargo test` runs.
    #[arg(long)]
    small: bool,
    /// Measure each length on one channel (the matrix's machine has two): the safety case of
    /// a machine without the second channel.
    #[arg(long)]
    single_channel: bool,
    /// Output folder.
    #[arg(long, default_value = "target/safety")]
    out: PathBuf,
    /// Also write the supervised runs (trajectory.csv, supervision.csv) of the rows whose id
    /// (controller/point/component_instance/mode/magnitude) contains this text, into
    /// `DIR/traces/<id>/` ("" for every row).
    #[arg(long)]
    trace: Option<String>,
}

const FILES: [&str; 4] = ["safety.json", "safety.csv", "report.md", "matrix.png"];

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let root = crate::workspace_root();
    let matrix_path = if args.matrix.is_absolute() {
        args.matrix.clone()
    } else {
        root.join(&args.matrix)
    };
    let matrix = SafetyMatrix::load(&matrix_path)
        .with_context(|| format!("loading the safety matrix {}", matrix_path.display()))?;
    let out = output::OutputDir::lock(&args.out)?;
    let paths: Vec<PathBuf> = FILES.iter().map(|f| out.path(f)).collect();
    output::remove_stale(&paths.iter().map(PathBuf::as_path).collect::<Vec<_>>())?;
    let settings = Settings {
        controllers: match args.controller {
            Which::Both => None,
            Which::Cascade => Some(vec!["cascade".into()]),
            Which::Unified => Some(vec!["unified".into()]),
        },
        operating_points: (!args.points.is_empty()).then(|| args.points.clone()),
        one_per_mode: args.small,
        trace: args.trace.clone(),
        single_channel_lengths: args.single_channel,
    };
    let total = safety::rows(&matrix, &settings).len();
    eprintln!(
        "safety matrix: {total} rows ({} failure modes, {} operating points), each run with and without supervision",
        matrix.failure_modes.len(),
        matrix.operating_points.len()
    );
    let bar = progress::bar(total as u64, "rows");
    let base = matrix_path
        .parent()
        .map_or_else(|| PathBuf::from("."), PathBuf::from);
    let report = safety::run(&matrix, &base, &settings, &|done, _| {
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    for (id, run) in &report.traces {
        let dir = out.dir().join("traces").join(id);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        sim_harness::closed_loop::write_csv(&run.records, &dir.join("trajectory.csv"))?;
        sim_harness::closed_loop::write_supervision_csv(
            &run.supervision,
            &dir.join("supervision.csv"),
        )?;
    }
    output::write_atomically(&out.path("safety.csv"), csv(&report.rows)?)?;
    output::write_atomically(&out.path("report.md"), markdown(&matrix, &report))?;
    picture(&matrix, &report, &out.path("matrix.png"))?;
    output::write_atomically(
        &out.path("safety.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    let s = &report.summary;
    println!(
        "{} rows in {:.0} s: diagnostic coverage {:.1} % ({} of {} dangerous rows detected), largest deviation {:.1} mm, {} end-stop entries, largest neutral motion {:.1} mm, {} false stops, {} rows hold every figure",
        s.rows,
        report.wall_time_s,
        100.0 * s.diagnostic_coverage,
        s.detected_dangerous_rows,
        s.dangerous_rows,
        1e3 * s.max_deviation_m,
        s.end_stop_entries,
        1e3 * s.max_neutral_motion_m,
        s.false_stops,
        s.rows_holding
    );
    println!("report: {}", out.path("report.md").display());
    Ok(())
}

/// The failure modes (rows) against the operating points and controllers (columns): the worst
/// supervised deviation of each cell's rows, and the slowest detection of its dangerous rows.
fn picture(matrix: &SafetyMatrix, report: &SafetyReport, path: &std::path::Path) -> Result<()> {
    let limits = &report.limits;
    let mut columns = Vec::new();
    for c in &matrix.controllers {
        for p in &matrix.operating_points {
            if report
                .rows
                .iter()
                .any(|r| r.controller == c.name && r.operating_point == p.name)
            {
                columns.push((c.name.clone(), p.name.clone()));
            }
        }
    }
    let mut labels = vec!["none (fault-free)".to_string()];
    labels.extend(
        matrix
            .failure_modes
            .iter()
            .map(|f| format!("{}: {}", f.component.name(), f.mode.name())),
    );
    let keys: Vec<(String, String)> = std::iter::once(("none".to_string(), "none".to_string()))
        .chain(
            matrix
                .failure_modes
                .iter()
                .map(|f| (f.component.name().to_string(), f.mode.name().to_string())),
        )
        .collect();
    let cell_rows = |key: &(String, String), column: &(String, String)| -> Vec<&Row> {
        report
            .rows
            .iter()
            .filter(|r| {
                r.component == key.0
                    && r.failure_mode == key.1
                    && r.controller == column.0
                    && r.operating_point == column.1
            })
            .collect()
    };
    let green = (90, 180, 90);
    let yellow = (240, 200, 60);
    let red = (220, 60, 50);
    let mut deviation = Heatmap {
        title: "Largest deviation with supervision (worst row of each cell)".into(),
        rows: labels.clone(),
        columns: columns.iter().map(|(c, p)| format!("{c} {p}")).collect(),
        cells: Vec::new(),
        texts: Vec::new(),
        legend: vec![
            (
                green,
                format!(
                    "<= {} mm and no entry, no neutral motion",
                    mm(limits.deviation_m / 3.0)
                ),
            ),
            (
                yellow,
                format!(
                    "<= {} mm and no entry, neutral motion <= {} mm",
                    mm(limits.deviation_m),
                    mm(limits.neutral_motion_m)
                ),
            ),
            (
                red,
                "beyond a limit, an end-stop entry, or a failed run".into(),
            ),
        ],
    };
    let mut detection = Heatmap {
        title: "Slowest detection of a dangerous row [s]".into(),
        rows: labels,
        columns: deviation.columns.clone(),
        cells: Vec::new(),
        texts: Vec::new(),
        legend: vec![
            (
                green,
                "every dangerous row detected within its budget".into(),
            ),
            (yellow, "detected, some beyond the budget".into()),
            (red, "a dangerous row not detected".into()),
            ((220, 220, 220), "no dangerous row".into()),
        ],
    };
    for (m, key) in keys.iter().enumerate() {
        let budget = if m == 0 {
            f64::INFINITY
        } else {
            matrix.failure_modes[m - 1].budget_s
        };
        let mut dev_row = Vec::new();
        let mut dev_text = Vec::new();
        let mut det_row = Vec::new();
        let mut det_text = Vec::new();
        for column in &columns {
            let rows = cell_rows(key, column);
            if rows.is_empty() {
                dev_row.push(None);
                dev_text.push(String::new());
                det_row.push(None);
                det_text.push(String::new());
                continue;
            }
            let worst = rows.iter().map(|r| r.max_deviation_m).fold(0.0, f64::max);
            let bad = rows.iter().any(|r| !r.holds(limits));
            dev_row.push(Some(if bad {
                red
            } else if worst <= limits.deviation_m / 3.0 {
                green
            } else {
                yellow
            }));
            dev_text.push(format!("{:.0}", 1e3 * worst));
            let dangerous: Vec<&&Row> = rows.iter().filter(|r| r.dangerous).collect();
            if dangerous.is_empty() {
                det_row.push(None);
                det_text.push(String::new());
                continue;
            }
            let missed = dangerous.iter().any(|r| !r.detected);
            let slowest = dangerous
                .iter()
                .filter_map(|r| r.detection_time_s)
                .fold(0.0, f64::max);
            det_row.push(Some(if missed {
                red
            } else if slowest <= budget + 1e-9 {
                green
            } else {
                yellow
            }));
            det_text.push(if missed {
                "miss".into()
            } else {
                format!("{slowest:.2}")
            });
        }
        deviation.cells.push(dev_row);
        deviation.texts.push(dev_text);
        detection.cells.push(det_row);
        detection.texts.push(det_text);
    }
    save_heatmaps(path, &[deviation, detection], (46, 22), 300)
}
