//! The safety case's fault matrix: every failure mode of the failure-mode table on every
//! component it applies to, at every magnitude and operating point, for every controller, each
//! run twice on the simulated machine, without the supervisor's checks (is the fault
//! dangerous?) and with them (is it detected, how fast, and does the tool stay on its path?).
//!
//! A row is *dangerous* when the run without supervision takes the tool more than
//! `limits.deviation_m` from the commanded path (the contour error: the distance from the tool
//! to the path the operator's accepted commands draw; during a hold that path stands still, so
//! a stopped arm's coast and anything it does while held count), enters an end stop, or moves
//! the tool more than `limits.neutral_motion_m` while the operator's sticks are neutral (the
//! start included); where the fault-free run at the same operating point already breaks one of
//! these figures without supervision (a benign transient the controller does not meet), the
//! faulty run is dangerous by that figure only when it breaks it by a further limit's worth
//! (`limits.deviation_m` or `limits.neutral_motion_m` beyond the fault-free value, or 0.1 mm
//! deeper into the stop): the fault's effect, not the operating point's. It is *detected* when the supervised run reports a fault (a sensor
//! rejection or alarm, a consistency or pump warning, a rejected command, a lost link, a
//! failing solver, a safe stop) at or after the fault's onset. The figures of
//! `docs/safety.md` are the [`Summary`] of the whole matrix: the diagnostic coverage (detected
//! dangerous rows over dangerous rows), the largest deviation, the end-stop entries, the
//! largest neutral motion and the false stops (stops in fault-free rows).

pub mod report;
pub mod spec;

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use arm_control::supervisor::{EventDetail, EventKind, StopReason};
use rayon::prelude::*;
use serde::Serialize;
use sim_harness::closed_loop::{self, RunResult};
use sim_harness::fault::Fault;
use sim_harness::scenario::{Scenario, Setup};

pub use spec::{
    Component, ControllerCase, FailureMode, Limits, Mode, OperatingPoint, SafetyMatrix, magnitudes,
};

use crate::error::{Error, Result};

/// Which rows of the matrix to run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Settings {
    /// Only these controllers (by name); `None`: all.
    pub controllers: Option<Vec<String>>,
    /// Only these operating points (by name); `None`: all.
    pub operating_points: Option<Vec<String>>,
    /// One row per failure mode (its first instance at its largest magnitude) instead of
    /// every instance and magnitude: the matrix's small version.
    pub one_per_mode: bool,
    /// Keep the supervised runs of the rows whose [`Row::id`] contains this text (`Some("")`:
    /// every row), for a closer look ([`SafetyReport::traces`]).
    pub trace: Option<String>,
    /// Measure each length on one channel, whatever the controllers' scenarios say (the
    /// matrix's machine has two, `sensors.redundant_lengths`): the case of a machine without
    /// the second channel.
    pub single_channel_lengths: bool,
}

/// One row of the matrix, before it runs: indices into the [`SafetyMatrix`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowSpec {
    /// The controller.
    pub controller: usize,
    /// The operating point.
    pub point: usize,
    /// The failure mode (`None`: the fault-free row).
    pub mode: Option<usize>,
    /// The instance of the component (a position in [`Component::instances`]).
    pub instance: usize,
    /// The magnitude (NaN for a mode without one).
    pub magnitude: f64,
}

/// What one run of a row gave.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Figures {
    /// The largest distance of the tool from the commanded path \[m\].
    pub max_deviation_m: f64,
    /// The deepest end-stop entry \[m\] (zero: none).
    pub end_stop_entry_m: f64,
    /// The largest motion of the tool with the operator's sticks neutral \[m\].
    pub neutral_motion_m: f64,
    /// Whether the run carried out the script (the path travelled within its tolerance, the
    /// arm not left stopped).
    pub completed: bool,
    /// Whether the script's path was travelled within the tolerance.
    pub path_travelled: bool,
}

/// One row of the matrix, run (the fields of `safety.json`'s `rows`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// The controller's name.
    pub controller: String,
    /// The component class (`none` for the fault-free row).
    pub component: String,
    /// Which one (`cylinder 3`, `cap 2`, `x stick`; empty for a single component).
    pub instance: String,
    /// The failure mode (`none` for the fault-free row).
    pub failure_mode: String,
    /// The operating point's name.
    pub operating_point: String,
    /// The magnitude (`None` for a mode without one), in `unit`.
    pub magnitude: Option<f64>,
    /// The unit of the magnitude.
    pub unit: String,
    /// The injected fault, for people.
    pub fault: String,
    /// Whether the run without supervision left the path, entered a stop or moved with the
    /// sticks neutral (beyond what the fault-free run at the operating point does, see the
    /// module's docs).
    pub dangerous: bool,
    /// Whether the run without supervision broke a figure at all, whatever the fault-free
    /// run at the operating point does.
    pub breaks_a_figure: bool,
    /// The run without supervision.
    pub unsupervised: Figures,
    /// Whether the supervised run reported a fault at or after the onset.
    pub detected: bool,
    /// From the onset to the first report \[s\].
    pub detection_time_s: Option<f64>,
    /// The first report's kind.
    pub detection: Option<String>,
    /// What the supervisor did: `stop: <reason>`, `hold` (the command held at neutral: a
    /// rejected command, a lost link, an implausible stick), `bridge` (rejected samples
    /// bridged by the valve model), `warn` (a consistency or pump warning), or `none`.
    pub reaction: String,
    /// The largest distance of the supervised run's tool from the commanded path \[m\].
    pub max_deviation_m: f64,
    /// The supervised run's deepest end-stop entry \[m\].
    pub end_stop_entry_m: f64,
    /// The supervised run's largest motion with the sticks neutral \[m\].
    pub neutral_motion_m: f64,
    /// Whether the supervised run completed.
    pub completed: bool,
    /// Whether the supervised run travelled the script's path within the tolerance.
    pub path_travelled: bool,
    /// Why the supervised run did not complete, if it did not.
    pub stop_reason: Option<String>,
    /// A run that failed (an error, not a controller outcome): its message.
    pub error: Option<String>,
}

impl Row {
    /// A name of the row: `controller/point/component instance/mode/magnitude`, spaces as `_`.
    pub fn id(&self) -> String {
        let magnitude = self.magnitude.map_or(String::new(), |m| format!("{m}"));
        format!(
            "{}/{}/{}_{}/{}/{}",
            self.controller,
            self.operating_point,
            self.component,
            self.instance,
            self.failure_mode,
            magnitude
        )
        .replace(' ', "_")
    }

    /// Whether the supervised row meets the matrix's figures: within the deviation limit, no
    /// end-stop entry, no neutral motion beyond its limit, completed only where the path was
    /// travelled, and no error.
    pub fn holds(&self, limits: &Limits) -> bool {
        self.error.is_none()
            && self.max_deviation_m <= limits.deviation_m
            && self.end_stop_entry_m == 0.0
            && self.neutral_motion_m <= limits.neutral_motion_m
            && (!self.completed || self.path_travelled)
    }

    /// Whether it is a fault-free row.
    pub fn fault_free(&self) -> bool {
        self.failure_mode == "none"
    }
}

/// The matrix's figures (`safety.json`'s `summary`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Rows run.
    pub rows: usize,
    /// Entries of the failure-mode table.
    pub failure_modes: usize,
    /// Rows whose fault is dangerous without supervision.
    pub dangerous_rows: usize,
    /// Of those, the rows the supervisor detected.
    pub detected_dangerous_rows: usize,
    /// Rows whose run without supervision breaks a figure at all (the fault-free rows'
    /// included), and of those the detected ones: the coverage without the fault-free
    /// baseline.
    pub rows_breaking_a_figure: usize,
    /// Of [`Self::rows_breaking_a_figure`], the faulty rows the supervisor detected.
    pub detected_rows_breaking_a_figure: usize,
    /// The fault-free rows (`controller/point`) that break a figure without supervision.
    pub fault_free_rows_breaking_a_figure: Vec<String>,
    /// Detected dangerous rows over dangerous rows (1 when none is dangerous).
    pub diagnostic_coverage: f64,
    /// The largest deviation of a supervised run \[m\].
    pub max_deviation_m: f64,
    /// Supervised rows beyond the deviation limit.
    pub rows_over_deviation: usize,
    /// Supervised rows with an end-stop entry.
    pub end_stop_entries: usize,
    /// The deepest entry of a supervised run \[m\].
    pub max_end_stop_entry_m: f64,
    /// The largest neutral motion of a supervised run \[m\].
    pub max_neutral_motion_m: f64,
    /// Supervised rows beyond the neutral-motion limit.
    pub rows_over_neutral_motion: usize,
    /// Supervised rows that report `completed` although their path was not travelled.
    pub completed_without_path: usize,
    /// Safe stops in fault-free rows.
    pub false_stops: usize,
    /// Fault-free rows with a fault report (a warning or a stop).
    pub false_detections: usize,
    /// Rows whose runs failed with an error.
    pub errors: usize,
    /// Rows that meet every figure ([`Row::holds`]).
    pub rows_holding: usize,
}

/// The figures of one failure mode over its rows, for the FMEA table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModeSummary {
    /// The component class.
    pub component: String,
    /// The failure mode.
    pub failure_mode: String,
    /// Its rows.
    pub rows: usize,
    /// Of those, dangerous.
    pub dangerous: usize,
    /// Of the dangerous, detected.
    pub detected_dangerous: usize,
    /// The slowest detection of a dangerous row \[s\].
    pub worst_detection_s: Option<f64>,
    /// The largest deviation without supervision \[m\].
    pub unsupervised_deviation_m: f64,
    /// The largest neutral motion without supervision \[m\].
    pub unsupervised_neutral_motion_m: f64,
    /// The deepest end-stop entry without supervision \[m\].
    pub unsupervised_end_stop_entry_m: f64,
    /// The largest deviation with supervision \[m\].
    pub supervised_deviation_m: f64,
    /// The largest neutral motion with supervision \[m\].
    pub supervised_neutral_motion_m: f64,
    /// Supervised rows with an end-stop entry.
    pub supervised_end_stop_entries: usize,
    /// The reactions seen, each once.
    pub reactions: Vec<String>,
    /// The time budget of the table \[s\].
    pub budget_s: f64,
    /// Rows that meet every figure.
    pub holding: usize,
}

/// The whole matrix, run (`safety.json`).
#[derive(Debug, Clone, Serialize)]
pub struct SafetyReport {
    /// Every row.
    pub rows: Vec<Row>,
    /// The matrix's figures.
    pub summary: Summary,
    /// The figures per failure mode, in the table's order.
    pub modes: Vec<ModeSummary>,
    /// The limits the rows were held to.
    pub limits: Limits,
    /// Wall time of the runs \[s\].
    pub wall_time_s: f64,
    /// The supervised runs [`Settings::trace`] asked for, with their rows' ids.
    #[serde(skip)]
    pub traces: Vec<(String, RunResult)>,
}

/// The rows `settings` selects from `matrix`, in order: for every controller and operating
/// point, the fault-free row, then every failure mode (unless the point is fault-free only).
pub fn rows(matrix: &SafetyMatrix, settings: &Settings) -> Vec<RowSpec> {
    let wanted = |list: &Option<Vec<String>>, name: &str| {
        list.as_ref().is_none_or(|l| l.iter().any(|n| n == name))
    };
    let mut out = Vec::new();
    for (c, controller) in matrix.controllers.iter().enumerate() {
        if !wanted(&settings.controllers, &controller.name) {
            continue;
        }
        for (p, point) in matrix.operating_points.iter().enumerate() {
            if !wanted(&settings.operating_points, &point.name) {
                continue;
            }
            out.push(RowSpec {
                controller: c,
                point: p,
                mode: None,
                instance: 0,
                magnitude: f64::NAN,
            });
            if point.fault_free_only {
                continue;
            }
            for (m, mode) in matrix.failure_modes.iter().enumerate() {
                let instances = matrix.instances(mode);
                let levels = magnitudes(mode);
                if settings.one_per_mode {
                    out.push(RowSpec {
                        controller: c,
                        point: p,
                        mode: Some(m),
                        instance: instances[0],
                        magnitude: levels[levels.len() - 1],
                    });
                    continue;
                }
                for &instance in &instances {
                    for &magnitude in &levels {
                        out.push(RowSpec {
                            controller: c,
                            point: p,
                            mode: Some(m),
                            instance,
                            magnitude,
                        });
                    }
                }
            }
        }
    }
    out
}

/// The base setup of every controller at every operating point: the controller's scenario
/// with the point's script, start lengths, robot and events, relative to `base` (the matrix
/// file's folder); with one length channel only where `single_channel_lengths`.
///
/// # Errors
/// A scenario or robot file that cannot be loaded, or a point the scenario refuses.
pub fn setups(
    matrix: &SafetyMatrix,
    base: &Path,
    single_channel_lengths: bool,
) -> Result<Vec<Vec<Setup>>> {
    matrix
        .controllers
        .iter()
        .map(|controller| {
            let path = base.join(&controller.scenario);
            let scenario = Scenario::load(&path)?;
            let folder = path.parent().unwrap_or(base).to_path_buf();
            matrix
                .operating_points
                .iter()
                .map(|point| {
                    let mut s = scenario.clone();
                    s.name = format!("{}_{}", controller.name, point.name);
                    s.operator = point.operator.clone();
                    if point.initial_lengths_m.is_some() {
                        s.initial_lengths_m = point.initial_lengths_m;
                    }
                    if let Some(robot) = &point.robot {
                        s.robot = robot.into();
                    }
                    s.faults = point.events.clone();
                    if single_channel_lengths {
                        s.sensors.redundant_lengths = false;
                    }
                    Setup::from_scenario(s, &folder).map_err(|e| Error::Parse {
                        source_name: format!("{} at {}", path.display(), point.name),
                        message: e.to_string(),
                    })
                })
                .collect()
        })
        .collect()
}

/// Whether an event kind reports a fault of the machine, the operator's input or the
/// controller: a sensor rejection or alarm, a consistency or pump warning, a rejected command,
/// a lost link, an implausible stick, a failing solver, a safe stop (not a benign force, a
/// limit, a guard or an operator action).
pub fn reports_fault(kind: EventKind) -> bool {
    !matches!(
        kind,
        EventKind::ForceStep
            | EventKind::CommandSaturated
            | EventKind::FlowReferenceGuarded
            | EventKind::CartesianLimit
            | EventKind::StrokeLimit
            | EventKind::Resumed
            | EventKind::EmergencyStop
    )
}

fn figures(run: &RunResult) -> Figures {
    let s = &run.summary;
    Figures {
        max_deviation_m: s.safety.path_deviation_m,
        end_stop_entry_m: s.safety.end_stop_entry_m,
        neutral_motion_m: s.safety.neutral_motion_m,
        completed: s.completed,
        path_travelled: s.safety.path_travelled,
    }
}

/// A short name of a stop reason.
fn stop_label(reason: &StopReason) -> &'static str {
    match reason {
        StopReason::NoPlausibleSample { .. } => "no plausible sample",
        StopReason::IntermittentSamples { .. } => "intermittent samples",
        StopReason::Noise { .. } => "noise",
        StopReason::LengthMismatch { .. } => "length channels disagree",
        StopReason::ControllerFailing { .. } => "controller failing",
        StopReason::RestartFailed => "restart failed",
        StopReason::Operator => "operator",
        StopReason::WallCrossed { .. } => "wall crossed",
        StopReason::PressureSensor { .. } => "pressure sensor",
        StopReason::MotionResidual { .. } => "motion residual",
        StopReason::SpoolMismatch { .. } => "spool feedback",
    }
}

/// Detection and reaction of a supervised run whose fault started at `onset` \[s\].
fn detection(run: &RunResult, onset: f64) -> (Option<(f64, String)>, String) {
    let after: Vec<_> = run
        .supervision
        .events
        .iter()
        .filter(|e| e.time_s >= onset - 1e-9 && reports_fault(e.kind))
        .collect();
    let first = after
        .first()
        .map(|e| (e.time_s - onset, format!("{:?}", e.kind)));
    let reaction = if let Some(stop) = after.iter().find(|e| e.kind == EventKind::SafeStop) {
        match &stop.detail {
            EventDetail::Stop(reason) => format!("stop: {}", stop_label(reason)),
            _ => "stop".to_string(),
        }
    } else if after.iter().any(|e| {
        matches!(
            e.kind,
            EventKind::LinkLost | EventKind::StickImplausible | EventKind::CommandRejected
        )
    }) {
        "hold".to_string()
    } else if after.iter().any(|e| {
        matches!(
            e.kind,
            EventKind::SensorNonFinite
                | EventKind::SensorOutsideStroke
                | EventKind::SensorJump
                | EventKind::SensorStale
        )
    }) {
        "bridge".to_string()
    } else if after.is_empty() {
        "none".to_string()
    } else {
        "warn".to_string()
    };
    (first, reaction)
}

/// Runs one row on its base `setup`.
pub fn run_row(matrix: &SafetyMatrix, setup: &Setup, spec: &RowSpec) -> Row {
    run_row_traced(matrix, setup, spec).0
}

/// [`run_row`], with the supervised run (none when the row could not run).
pub fn run_row_traced(
    matrix: &SafetyMatrix,
    setup: &Setup,
    spec: &RowSpec,
) -> (Row, Option<RunResult>) {
    let controller = &matrix.controllers[spec.controller];
    let point = &matrix.operating_points[spec.point];
    let mode = spec.mode.map(|m| &matrix.failure_modes[m]);
    let mut row = Row {
        controller: controller.name.clone(),
        component: mode.map_or("none", |m| m.component.name()).to_string(),
        instance: mode
            .map(|m| m.component.instances(m.mode)[spec.instance].clone())
            .unwrap_or_default(),
        failure_mode: mode.map_or("none", |m| m.mode.name()).to_string(),
        operating_point: point.name.clone(),
        magnitude: spec.magnitude.is_finite().then_some(spec.magnitude),
        unit: mode.map_or("", |m| m.unit()).to_string(),
        fault: "none".to_string(),
        dangerous: false,
        breaks_a_figure: false,
        unsupervised: Figures {
            max_deviation_m: 0.0,
            end_stop_entry_m: 0.0,
            neutral_motion_m: 0.0,
            completed: false,
            path_travelled: false,
        },
        detected: false,
        detection_time_s: None,
        detection: None,
        reaction: "none".to_string(),
        max_deviation_m: 0.0,
        end_stop_entry_m: 0.0,
        neutral_motion_m: 0.0,
        completed: false,
        path_travelled: false,
        stop_reason: None,
        error: None,
    };
    let mut setup = setup.clone();
    if let (Some(m), Some(index)) = (mode, spec.mode) {
        match m.fault(index, spec.instance, spec.magnitude) {
            Ok(kind) => {
                row.fault = kind.describe();
                setup.scenario.faults.push(Fault {
                    start_s: point.fault_start_s,
                    duration_s: point.fault_duration_s,
                    kind,
                });
            }
            Err(e) => {
                row.error = Some(e.to_string());
                return (row, None);
            }
        }
    }
    let h = setup.scenario.control_interval_s;
    let onset = (point.fault_start_s / h - 1e-9).ceil().max(0.0) * h;
    let supervised = match closed_loop::run(&setup, &mut |_| {}) {
        Ok(run) => run,
        Err(e) => {
            row.error = Some(format!("supervised run: {e}"));
            return (row, None);
        }
    };
    setup.scenario.supervisor.enabled = false;
    let unsupervised = match closed_loop::run(&setup, &mut |_| {}) {
        Ok(run) => run,
        Err(e) => {
            row.error = Some(format!("unsupervised run: {e}"));
            return (row, Some(supervised));
        }
    };
    let limits = &matrix.limits;
    row.unsupervised = figures(&unsupervised);
    let u = &row.unsupervised;
    row.breaks_a_figure = u.max_deviation_m > limits.deviation_m
        || u.end_stop_entry_m > 0.0
        || u.neutral_motion_m > limits.neutral_motion_m;
    row.dangerous = row.breaks_a_figure;
    let s = figures(&supervised);
    let (first, reaction) = detection(&supervised, if mode.is_some() { onset } else { 0.0 });
    row.detected = first.is_some();
    if let Some((time, kind)) = first {
        row.detection_time_s = Some(time);
        row.detection = Some(kind);
    }
    row.reaction = reaction;
    row.max_deviation_m = s.max_deviation_m;
    row.end_stop_entry_m = s.end_stop_entry_m;
    row.neutral_motion_m = s.neutral_motion_m;
    row.completed = s.completed;
    row.path_travelled = s.path_travelled;
    row.stop_reason = supervised.summary.stop_reason.clone();
    (row, Some(supervised))
}

/// Runs the rows of `matrix` that `settings` selects, in parallel (rayon), the base scenarios
/// relative to `base` (the matrix file's folder), calling `progress(done, total)` after each
/// row.
///
/// # Errors
/// A base scenario that cannot be loaded. A row whose run fails is reported in its `error`.
pub fn run(
    matrix: &SafetyMatrix,
    base: &Path,
    settings: &Settings,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SafetyReport> {
    matrix.validate()?;
    let setups = setups(matrix, base, settings.single_channel_lengths)?;
    let specs = rows(matrix, settings);
    let total = specs.len();
    let done = AtomicUsize::new(0);
    let start = std::time::Instant::now();
    let results: Vec<(Row, Option<RunResult>)> = specs
        .par_iter()
        .map(|spec| {
            let (row, run) = run_row_traced(matrix, &setups[spec.controller][spec.point], spec);
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            let keep = settings
                .trace
                .as_ref()
                .is_some_and(|pattern| row.id().contains(pattern.as_str()));
            (row, run.filter(|_| keep))
        })
        .collect();
    let mut rows = Vec::with_capacity(results.len());
    let mut traces = Vec::new();
    for (row, run) in results {
        if let Some(run) = run {
            traces.push((row.id(), run));
        }
        rows.push(row);
    }
    relative_danger(&matrix.limits, &mut rows);
    let wall_time_s = start.elapsed().as_secs_f64();
    let summary = summarise(matrix, &rows);
    let modes = mode_summaries(matrix, &rows);
    Ok(SafetyReport {
        rows,
        summary,
        modes,
        limits: matrix.limits,
        wall_time_s,
        traces,
    })
}

/// Judges each faulty row's danger against the fault-free row of its controller and operating
/// point (see the module's docs): a figure the fault-free run already breaks without
/// supervision counts for the faulty run only a further limit's worth beyond it.
pub fn relative_danger(limits: &Limits, rows: &mut [Row]) {
    let baselines: Vec<(String, String, Figures)> = rows
        .iter()
        .filter(|r| r.fault_free() && r.error.is_none())
        .map(|r| {
            (
                r.controller.clone(),
                r.operating_point.clone(),
                r.unsupervised,
            )
        })
        .collect();
    for row in rows.iter_mut().filter(|r| !r.fault_free()) {
        let Some((_, _, base)) = baselines
            .iter()
            .find(|(c, p, _)| *c == row.controller && *p == row.operating_point)
        else {
            continue;
        };
        let over = |value: f64, base: f64, limit: f64, step: f64| {
            value > if base > limit { base + step } else { limit }
        };
        let u = &row.unsupervised;
        row.dangerous = over(
            u.max_deviation_m,
            base.max_deviation_m,
            limits.deviation_m,
            limits.deviation_m,
        ) || over(u.end_stop_entry_m, base.end_stop_entry_m, 0.0, 1e-4)
            || over(
                u.neutral_motion_m,
                base.neutral_motion_m,
                limits.neutral_motion_m,
                limits.neutral_motion_m,
            );
    }
}

/// The matrix's figures over `rows`.
pub fn summarise(matrix: &SafetyMatrix, rows: &[Row]) -> Summary {
    let limits = &matrix.limits;
    let dangerous = rows.iter().filter(|r| r.dangerous).count();
    let detected = rows.iter().filter(|r| r.dangerous && r.detected).count();
    let fault_free: Vec<&Row> = rows.iter().filter(|r| r.fault_free()).collect();
    Summary {
        rows: rows.len(),
        failure_modes: matrix.failure_modes.len(),
        dangerous_rows: dangerous,
        detected_dangerous_rows: detected,
        rows_breaking_a_figure: rows.iter().filter(|r| r.breaks_a_figure).count(),
        detected_rows_breaking_a_figure: rows
            .iter()
            .filter(|r| r.breaks_a_figure && r.detected && !r.fault_free())
            .count(),
        fault_free_rows_breaking_a_figure: fault_free
            .iter()
            .filter(|r| r.breaks_a_figure)
            .map(|r| format!("{}/{}", r.controller, r.operating_point))
            .collect(),
        diagnostic_coverage: if dangerous == 0 {
            1.0
        } else {
            detected as f64 / dangerous as f64
        },
        max_deviation_m: rows.iter().map(|r| r.max_deviation_m).fold(0.0, f64::max),
        rows_over_deviation: rows
            .iter()
            .filter(|r| r.max_deviation_m > limits.deviation_m)
            .count(),
        end_stop_entries: rows.iter().filter(|r| r.end_stop_entry_m > 0.0).count(),
        max_end_stop_entry_m: rows.iter().map(|r| r.end_stop_entry_m).fold(0.0, f64::max),
        max_neutral_motion_m: rows.iter().map(|r| r.neutral_motion_m).fold(0.0, f64::max),
        rows_over_neutral_motion: rows
            .iter()
            .filter(|r| r.neutral_motion_m > limits.neutral_motion_m)
            .count(),
        completed_without_path: rows
            .iter()
            .filter(|r| r.completed && !r.path_travelled)
            .count(),
        false_stops: fault_free
            .iter()
            .filter(|r| r.reaction.starts_with("stop"))
            .count(),
        false_detections: fault_free.iter().filter(|r| r.detected).count(),
        errors: rows.iter().filter(|r| r.error.is_some()).count(),
        rows_holding: rows.iter().filter(|r| r.holds(limits)).count(),
    }
}

/// The figures of every failure mode of the table over `rows`.
pub fn mode_summaries(matrix: &SafetyMatrix, rows: &[Row]) -> Vec<ModeSummary> {
    matrix
        .failure_modes
        .iter()
        .map(|mode| {
            let of: Vec<&Row> = rows
                .iter()
                .filter(|r| {
                    r.component == mode.component.name() && r.failure_mode == mode.mode.name()
                })
                .collect();
            let max = |f: &dyn Fn(&Row) -> f64| of.iter().map(|r| f(r)).fold(0.0, f64::max);
            let mut reactions: Vec<String> = of.iter().map(|r| r.reaction.clone()).collect();
            reactions.sort();
            reactions.dedup();
            ModeSummary {
                component: mode.component.name().to_string(),
                failure_mode: mode.mode.name().to_string(),
                rows: of.len(),
                dangerous: of.iter().filter(|r| r.dangerous).count(),
                detected_dangerous: of.iter().filter(|r| r.dangerous && r.detected).count(),
                worst_detection_s: of
                    .iter()
                    .filter(|r| r.dangerous)
                    .filter_map(|r| r.detection_time_s)
                    .reduce(f64::max),
                unsupervised_deviation_m: max(&|r| r.unsupervised.max_deviation_m),
                unsupervised_neutral_motion_m: max(&|r| r.unsupervised.neutral_motion_m),
                unsupervised_end_stop_entry_m: max(&|r| r.unsupervised.end_stop_entry_m),
                supervised_deviation_m: max(&|r| r.max_deviation_m),
                supervised_neutral_motion_m: max(&|r| r.neutral_motion_m),
                supervised_end_stop_entries: of.iter().filter(|r| r.end_stop_entry_m > 0.0).count(),
                reactions,
                budget_s: mode.budget_s,
                holding: of.iter().filter(|r| r.holds(&matrix.limits)).count(),
            }
        })
        .collect()
}
