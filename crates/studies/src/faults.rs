//! The fault cases of `scenarios/faults/` through the closed loop: each case runs with the
//! controller's supervisor and, for the comparison, once more without it (its sensor checks and
//! safe stop off; the command and flow-reference guards stay on), to show what the supervisor
//! buys. [`run`] returns both runs and their figures ([`CaseReport`], serializable:
//! `sim_harness::report::FaultReport` and the unsupervised run's [`Unsupervised`]);
//! [`report_markdown`] writes the cases' report (the table of [`CaseReport::table_row`], the
//! pressures, the energy and each case's events).

use std::fmt::Write as _;

use serde::Serialize;
use sim_harness::closed_loop::{self, RunResult};
use sim_harness::report::{self, FaultReport, Violations};
use sim_harness::scenario::Setup;

use crate::{Error, Result};

/// The study's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// The error below which the arm counts as tracking again, for the time to recover \[m\].
    pub recovered_error_m: f64,
    /// Whether to run the case once more without the supervisor.
    pub comparison: bool,
}

/// Which of a case's runs a progress report is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Supervision {
    /// The run with the supervisor.
    On,
    /// The comparison run without it.
    Off,
}

/// The figures of the run without the supervisor.
#[derive(Debug, Clone, Serialize)]
pub struct Unsupervised {
    /// Whether the run reached the end of its script.
    pub completed: bool,
    /// Why it stopped early, if it did.
    pub stop_reason: Option<String>,
    /// The largest |controller reference - tool| in x, z and XZ \[m\].
    pub max_position_error_m: [f64; 3],
    /// The worst limit violations.
    pub worst_violation: Violations,
}

/// One case's figures (one entry of `cargo xtask faults`'s `report.json`).
#[derive(Debug, Clone, Serialize)]
pub struct CaseReport {
    /// The supervised run's.
    #[serde(flatten)]
    pub supervised: FaultReport,
    /// The unsupervised run's, if it ran.
    pub without_supervisor: Option<Unsupervised>,
}

/// One case: its runs and its figures.
#[derive(Debug, Clone)]
pub struct Case {
    /// The figures.
    pub report: CaseReport,
    /// The run with the supervisor.
    pub supervised: RunResult,
    /// The run without it, if it ran.
    pub unsupervised: Option<RunResult>,
}

/// Runs the fault case `setup` with the supervisor and, if `settings.comparison`, without it;
/// `progress` hears which run and the fraction of it done.
///
/// # Errors
/// [`Error::Invalid`] for a recovery error that is not a positive length; [`Error::Case`] when
/// a run fails.
pub fn run(
    setup: &Setup,
    settings: &Settings,
    progress: &mut dyn FnMut(Supervision, f64),
) -> Result<Case> {
    let recovered = settings.recovered_error_m;
    if !(recovered.is_finite() && recovered > 0.0) {
        return Err(Error::Invalid {
            field: "recovered_error_m".to_owned(),
            value: recovered,
            expected: "a positive length [m]".to_owned(),
        });
    }
    let run_one =
        |setup: &Setup, which: Supervision, progress: &mut dyn FnMut(Supervision, f64)| {
            closed_loop::run(setup, &mut |fraction| progress(which, fraction)).map_err(|source| {
                Error::Case {
                    case: setup.scenario.name.clone(),
                    source: Box::new(source),
                }
            })
        };
    let supervised = run_one(setup, Supervision::On, progress)?;
    let unsupervised = if settings.comparison {
        let mut bare = setup.clone();
        bare.scenario.supervisor.enabled = false;
        Some(run_one(&bare, Supervision::Off, progress)?)
    } else {
        None
    };
    let report = CaseReport {
        supervised: FaultReport::new(setup, &supervised, recovered),
        without_supervisor: unsupervised.as_ref().map(|u| {
            let report = FaultReport::new(setup, u, recovered);
            Unsupervised {
                completed: report.completed,
                stop_reason: report.stop_reason,
                max_position_error_m: report.max_position_error_m,
                worst_violation: report.worst_violation,
            }
        }),
    };
    Ok(Case {
        report,
        supervised,
        unsupervised,
    })
}

/// Millimetres per metre, in the report.
const MM: f64 = 1e3;
/// L/min per m^3/s, in the report.
const L_MIN: f64 = 6e4;

impl CaseReport {
    /// The case's row of the fault table ([`TABLE_HEAD`]): mm, L/min and seconds.
    pub fn table_row(&self) -> String {
        let r = self;
        let s = &r.supervised;
        let v = &s.worst_violation;
        let detected = if s.detected.is_empty() {
            "-".to_owned()
        } else {
            format!(
                "{}{}",
                s.detected
                    .iter()
                    .map(|k| format!("{k:?}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                s.first_detection_s
                    .map(|t| format!(" (first at {t:.2} s)"))
                    .unwrap_or_default()
            )
        };
        let without = r.without_supervisor.as_ref().map_or_else(
            || "-".to_owned(),
            |u| {
                format!(
                    "{:.1} / {:.2} / {}",
                    u.max_position_error_m[2] * MM,
                    u.worst_violation.stroke_m * MM,
                    if u.completed {
                        "completed"
                    } else {
                        "not completed"
                    }
                )
            },
        );
        format!(
            "| {} | {} | {} | {:.1} / {:.1} / {:.1} | {} | {:.3} / {:.1} / {:.2} / {:.2} / {} | {} ({} stop) | {} | {} |",
            s.case,
            if s.faults.is_empty() {
                s.description.clone()
            } else {
                s.faults.join("; ")
            },
            detected,
            s.max_position_error_m[0] * MM,
            s.max_position_error_m[1] * MM,
            s.max_position_error_m[2] * MM,
            optional(s.time_to_recover_s, 1.0, 2),
            v.stroke_m * MM,
            v.cartesian_m * MM,
            v.pump_flow_m3_s * L_MIN,
            v.valve_flow_m3_s * L_MIN,
            v.non_finite_flow_references,
            s.fallback_commands,
            s.safe_stop_intervals,
            if s.completed {
                "yes".to_owned()
            } else {
                format!("no: {}", s.stop_reason.clone().unwrap_or_default())
            },
            without,
        )
    }
}

/// `v` times `unit_scale` with `digits` decimals, `-` for none.
fn optional(v: Option<f64>, unit_scale: f64, digits: usize) -> String {
    v.map_or_else(
        || "-".to_owned(),
        |x| format!("{:.digits$}", x * unit_scale),
    )
}

/// The plant's pressure extremes and time at its limits, one row per case (sampled at the
/// control interval; `sim_harness::closed_loop::PressureSummary`).
fn pressure_section(reports: &[&CaseReport]) -> String {
    let mut text = format!(
        "\nPlant pressures (true, sampled at every control interval):\n\n{}\n",
        report::PRESSURE_TABLE_HEAD
    );
    for r in reports {
        let s = &r.supervised;
        text.push_str(&report::pressure_table_row(&s.case, &s.pressures));
        text.push('\n');
    }
    text
}

/// The hydraulic energy of each case's supervised run, one row per case
/// (`sim_harness::closed_loop::EnergySummary`).
fn energy_section(reports: &[&CaseReport]) -> String {
    let mut text = format!(
        "\nHydraulic energy of the supervised runs (integrated by the plant over its own steps):\n\n{}\n",
        report::ENERGY_TABLE_HEAD
    );
    for r in reports {
        let s = &r.supervised;
        text.push_str(&report::energy_table_row(&s.case, &s.energy));
        text.push('\n');
    }
    text
}

/// Head of the fault table of [`CaseReport::table_row`] (mm, L/min and seconds: a report's
/// units).
pub const TABLE_HEAD: &str = "| case | fault | detected | max position error x / z / xz [mm] | time to recover [s] | worst violation: stroke [mm] / cartesian box [mm] / pump [L/min] / valve [L/min] / non-finite | fallback commands | completed | without supervisor: max error [mm] / stroke [mm] / run |\n|---|---|---|---|---|---|---|---|---|";

/// The case's section of the report: its description, faults, how the run ended, its events
/// and its figures (`files`, in its folder named after the case).
fn section(r: &CaseReport, files: &[String]) -> String {
    let s = &r.supervised;
    let mut text = String::new();
    let _ = writeln!(text, "\n## {}\n\n{}\n", s.case, s.description);
    for f in &s.faults {
        let _ = writeln!(text, "- fault: {f}");
    }
    let _ = writeln!(
        text,
        "- run: {}",
        if s.completed {
            "completed".to_owned()
        } else {
            format!(
                "not completed: {}",
                s.stop_reason.clone().unwrap_or_default()
            )
        }
    );
    if s.events.is_empty() {
        let _ = writeln!(text, "- events: none");
    } else {
        let _ = writeln!(text, "- events:");
        for e in &s.events {
            let _ = writeln!(
                text,
                "  - {:.2} s: {:?}{}: {}",
                e.time_s,
                e.kind,
                e.cylinder
                    .map(|c| format!(" (cylinder {c})"))
                    .unwrap_or_default(),
                e.detail
            );
        }
        if s.events_left_out > 0 {
            let _ = writeln!(text, "  - ... and {} more", s.events_left_out);
        }
    }
    let _ = writeln!(text);
    for f in files {
        let _ = writeln!(text, "![{f}]({}/{f})", s.case);
    }
    text
}

/// The fault report in markdown (`cargo xtask faults`'s `report.md`): the fault table, the
/// pressure and energy tables, then each case's section; `cases` are the reports with the
/// names of their figures, `earlier` the paragraph naming an earlier run's case folders (empty
/// when there are none).
pub fn report_markdown(cases: &[(&CaseReport, &[String])], earlier: &str) -> String {
    let mut text = String::from(
        "# Fault report\n\nWritten by `cargo xtask faults`; `docs/faults.md` explains what the controller does in each case. Errors are the largest |controller reference - tool| (the reference is held where the arm is to stand during a safe stop); the time to recover runs from the end of the last fault until the controller is back in normal operation with the error below the bound for the rest of the run. Fallback commands are control intervals in which the valves got a fallback (safe stop, failed MPC or IK) instead of a solved command. The last column is the same case without the supervisor (its sensor checks and safe stop off; the command and flow guards stay on).\n\n",
    );
    if !earlier.is_empty() {
        text.push_str(earlier);
        text.push('\n');
    }
    text.push_str(TABLE_HEAD);
    text.push('\n');
    for (r, _) in cases {
        text.push_str(&r.table_row());
        text.push('\n');
    }
    let reports: Vec<&CaseReport> = cases.iter().map(|(r, _)| *r).collect();
    text.push_str(&pressure_section(&reports));
    text.push_str(&energy_section(&reports));
    for (r, files) in cases {
        text.push_str(&section(r, files));
    }
    text
}
