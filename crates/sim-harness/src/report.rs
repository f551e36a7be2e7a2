//! The fault report: [`FaultReport`] turns a run into the figures of `cargo xtask faults` (the
//! maximum position error against the controller's own reference, the time to recover after the
//! fault ends, the worst constraint violation and the number of fallback commands, with what
//! was detected when), and the markdown tables of the closed loop's reports: the pressure,
//! energy and control-mode rows both reports share, the square's case table
//! ([`square_table_row`], beside the thesis's section 4.2 errors) and its whole report
//! ([`square_report`], `cargo xtask square --all`'s `report.md`).

use arm_control::supervisor::{Event, EventKind, Mode};
use serde::Serialize;

use crate::closed_loop::{EnergySummary, PressureSummary, Record, RunResult, Summary};
use crate::fault::Fault;
use crate::scenario::Setup;

/// Number of cylinders of the arm.
const N: usize = 4;

/// Per-kind worst constraint violations of a run (0 when a constraint held).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Violations {
    /// Largest excursion of a true cylinder length beyond \[L_min, L_max\] \[m\].
    pub stroke_m: f64,
    /// Largest excursion of the true tool position beyond the IK's cartesian box (x, z) \[m\].
    pub cartesian_m: f64,
    /// Largest excess of the sum of |flow references| over the pump limit \[m^3/s\].
    pub pump_flow_m3_s: f64,
    /// Largest excess of a flow reference over its valve's limits \[m^3/s\].
    pub valve_flow_m3_s: f64,
    /// Flow references that were not finite (must be 0).
    pub non_finite_flow_references: usize,
}

/// The figures of one fault case (one entry of the fault report).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultReport {
    /// The scenario's name.
    pub case: String,
    /// The scenario's description.
    pub description: String,
    /// The injected faults, described.
    pub faults: Vec<String>,
    /// When the first fault starts and the last one ends \[s\] (`None`: no fault; end `None`:
    /// lasts to the end of the run).
    pub fault_window_s: Option<(f64, Option<f64>)>,
    /// Whether the run reached the end of its script.
    pub completed: bool,
    /// Why it stopped early.
    pub stop_reason: Option<String>,
    /// Largest |controller reference - tool| over the run, x and z and in the XZ plane \[m\].
    pub max_position_error_m: [f64; 3],
    /// Time from the end of the last fault until the controller is back in normal operation
    /// with |reference - tool| below `recovered_error_m` for the rest of the run \[s\]; `None`
    /// if it never is (or the fault lasts to the end).
    pub time_to_recover_s: Option<f64>,
    /// The error bound used for `time_to_recover_s` \[m\].
    pub recovered_error_m: f64,
    /// Worst constraint violations.
    pub worst_violation: Violations,
    /// Control intervals in which the valves got a fallback instead of a solved command.
    pub fallback_commands: usize,
    /// Of these, the intervals of a safe stop.
    pub safe_stop_intervals: usize,
    /// MPC steps that failed.
    pub mpc_failures: usize,
    /// Length samples replaced by a prediction.
    pub rejected_samples: usize,
    /// The detections (kinds that are detections of something wrong), in order of first onset.
    pub detected: Vec<EventKind>,
    /// First detection at or after the fault's start \[s\].
    pub first_detection_s: Option<f64>,
    /// Intervals in which each kind held (kinds that never held are left out).
    pub intervals: Vec<(EventKind, usize)>,
    /// The events (at most 40, then a count of the rest in `events_left_out`).
    pub events: Vec<Event>,
    /// Events not listed.
    pub events_left_out: usize,
    /// The extremes of the chamber and supply pressures and the time at the relief setting or
    /// the cavitation floor (the run's [`PressureSummary`]).
    pub pressures: PressureSummary,
    /// The hydraulic energy of the run (the run's [`EnergySummary`]).
    pub energy: EnergySummary,
}

impl FaultReport {
    /// The figures of `result`, a run of `setup`; `recovered_error_m` \[m\] is the error below
    /// which the arm counts as tracking again.
    pub fn new(setup: &Setup, result: &RunResult, recovered_error_m: f64) -> Self {
        let scenario = &setup.scenario;
        let log = &result.supervision;
        let records: &[Record] = &result.records;
        let window = fault_window(&scenario.faults);
        let mut max_error = [0.0f64; 3];
        let mut errors = Vec::with_capacity(records.len());
        for (r, s) in records.iter().zip(&log.records) {
            let dx = s.controller_reference[0] - r.pose[0];
            let dz = s.controller_reference[1] - r.pose[1];
            let e = dx.hypot(dz);
            max_error[0] = max_error[0].max(dx.abs());
            max_error[1] = max_error[1].max(dz.abs());
            max_error[2] = max_error[2].max(e);
            errors.push(e);
        }
        let time_to_recover = match window {
            Some((_, Some(end))) => {
                // The last interval that is not yet recovered, after the end.
                let bad = records
                    .iter()
                    .zip(&log.records)
                    .zip(&errors)
                    .rposition(|((r, s), e)| {
                        r.time >= end - 1e-9
                            && (s.mode == Mode::SafeStop || e.is_nan() || *e > recovered_error_m)
                    });
                let first_after = records.iter().position(|r| r.time >= end - 1e-9);
                match (first_after, bad) {
                    (None, _) => None,
                    (Some(_), None) => Some(0.0),
                    (Some(_), Some(b)) if b + 1 < records.len() => Some(records[b + 1].time - end),
                    _ => None,
                }
            }
            _ => None,
        };
        let v = worst_violation(setup, records);

        let mut detected: Vec<EventKind> = Vec::new();
        for e in &log.events {
            if e.kind.is_detection() && !detected.contains(&e.kind) {
                detected.push(e.kind);
            }
        }
        let start = window.map_or(f64::INFINITY, |w| w.0);
        let first_detection_s = log
            .events
            .iter()
            .find(|e| e.kind.is_detection() && e.time_s >= start - 1e-9)
            .map(|e| e.time_s);
        const LISTED: usize = 40;
        Self {
            case: scenario.name.clone(),
            description: scenario.description.clone(),
            faults: scenario
                .faults
                .iter()
                .map(|f| {
                    format!(
                        "{} from {:.2} s{}",
                        f.kind.describe(),
                        f.start_s,
                        f.duration_s
                            .map_or_else(|| " to the end".to_owned(), |d| format!(" for {d:.2} s"))
                    )
                })
                .collect(),
            fault_window_s: window,
            completed: result.summary.completed,
            stop_reason: result.summary.stop_reason.clone(),
            max_position_error_m: max_error,
            time_to_recover_s: time_to_recover,
            recovered_error_m,
            worst_violation: v,
            fallback_commands: log.records.iter().filter(|s| s.fallback).count(),
            safe_stop_intervals: log
                .records
                .iter()
                .filter(|s| s.mode == Mode::SafeStop)
                .count(),
            mpc_failures: result.summary.solver_failures,
            rejected_samples: log
                .records
                .iter()
                .map(|s| s.rejected.iter().filter(|r| **r).count())
                .sum(),
            detected,
            first_detection_s,
            intervals: log
                .intervals
                .iter()
                .filter(|(_, n)| *n > 0)
                .copied()
                .collect(),
            events: log.events.iter().take(LISTED).cloned().collect(),
            events_left_out: log.events.len().saturating_sub(LISTED),
            pressures: result.summary.pressures,
            energy: result.summary.energy,
        }
    }
}

/// From the earliest fault's start to the latest one's end (`None`: one lasts to the end of the
/// run); `None` without faults.
fn fault_window(faults: &[Fault]) -> Option<(f64, Option<f64>)> {
    faults.iter().fold(None, |acc, f| {
        let end = f.duration_s.map(|d| f.start_s + d);
        match acc {
            None => Some((f.start_s, end)),
            Some((s, e)) => Some((
                f64::min(s, f.start_s),
                match (e, end) {
                    (Some(a), Some(b)) => Some(f64::max(a, b)),
                    _ => None,
                },
            )),
        }
    })
}

/// The worst constraint violations over the run's records (each zero when never violated):
/// stroke, cartesian box, pump flow and valve flow, with a count of non-finite flow references.
fn worst_violation(setup: &Setup, records: &[Record]) -> Violations {
    let scenario = &setup.scenario;
    let (l_min, l_max) = (setup.robot.cylinder_min(), setup.robot.cylinder_max());
    let limits = &scenario.ik.limits;
    let mut v = Violations::default();
    let mut flow_lower = [0.0; N];
    let mut flow_upper = [0.0; N];
    for i in 0..N {
        let capacity = scenario
            .mpc
            .valve_flow_limit
            .unwrap_or_else(|| arm_control::valve_capacity(&setup.nominal_hydraulics, i));
        let ratio = setup.nominal_hydraulics.actuators[i].cylinder.area_ratio();
        flow_lower[i] = -ratio * capacity;
        flow_upper[i] = capacity;
    }
    for r in records {
        for i in 0..N {
            v.stroke_m = v
                .stroke_m
                .max(l_min[i] - r.lengths[i])
                .max(r.lengths[i] - l_max[i]);
            let u = r.flow_references[i];
            if u.is_finite() {
                v.valve_flow_m3_s = v
                    .valve_flow_m3_s
                    .max(flow_lower[i] * (1.0 + 1e-12) - u)
                    .max(u - flow_upper[i] * (1.0 + 1e-12));
            } else {
                v.non_finite_flow_references += 1;
            }
        }
        for j in 0..2 {
            v.cartesian_m = v
                .cartesian_m
                .max(limits.cartesian_min[j] - r.pose[j])
                .max(r.pose[j] - limits.cartesian_max[j]);
        }
        let total: f64 = r.flow_references.iter().map(|u| u.abs()).sum();
        v.pump_flow_m3_s = v
            .pump_flow_m3_s
            .max(total - scenario.mpc.pump_flow_limit * (1.0 + 1e-9));
    }
    v.stroke_m = v.stroke_m.max(0.0);
    v.cartesian_m = v.cartesian_m.max(0.0);
    v.pump_flow_m3_s = v.pump_flow_m3_s.max(0.0);
    v.valve_flow_m3_s = v.valve_flow_m3_s.max(0.0);
    v
}

/// Head of the markdown table of [`pressure_table_row`] (bar and seconds: a report's units).
pub const PRESSURE_TABLE_HEAD: &str = "| case | chamber pressure min / max [bar] | supply pressure min / max [bar] | at relief [s] | at cavitation floor [s] |\n|---|---|---|---|---|";

/// One row of the pressure table of a report: `case` and the figures of `p` in bar and
/// seconds.
pub fn pressure_table_row(case: &str, p: &PressureSummary) -> String {
    const BAR: f64 = 1e-5;
    format!(
        "| {case} | {:.1} / {:.1} | {:.1} / {:.1} | {:.2} | {:.2} |",
        p.min_chamber_pa * BAR,
        p.max_chamber_pa * BAR,
        p.min_supply_pa * BAR,
        p.max_supply_pa * BAR,
        p.time_at_relief_s,
        p.time_at_cavitation_floor_s,
    )
}

/// Head of the markdown table of [`energy_table_row`] (kJ and m: a report's units).
pub const ENERGY_TABLE_HEAD: &str = "| case | pump delivered [kJ] | load-sensing margin loss [kJ] (% of delivered) | leakage loss [kJ] | work on the pistons [kJ] | tool path [m] | delivered per metre of path [kJ/m] |\n|---|---|---|---|---|---|---|";

/// One row of the energy table of a report: `case` and the figures of `e` in kJ and metres.
pub fn energy_table_row(case: &str, e: &EnergySummary) -> String {
    const KJ: f64 = 1e-3;
    let share = if e.pump_energy_j > 0.0 {
        format!("{:.0} %", 100.0 * e.margin_loss_j / e.pump_energy_j)
    } else {
        "-".to_owned()
    };
    format!(
        "| {case} | {:.2} | {:.2} ({share}) | {:.4} | {:.2} | {:.2} | {} |",
        e.pump_energy_j * KJ,
        e.margin_loss_j * KJ,
        e.leakage_loss_j * KJ,
        e.piston_work_j * KJ,
        e.tool_path_m,
        e.pump_energy_per_metre_j_m
            .map_or_else(|| "-".to_owned(), |v| format!("{:.2}", v * KJ)),
    )
}

/// Head of the markdown table of [`mode_table_row`] (mm and degrees: a report's units).
pub const MODE_TABLE_HEAD: &str = "| case | control mode | errors scored in | pitch min / max [deg] | closest to an end stop, cylinders 1/2/3/4 [mm] |\n|---|---|---|---|---|";

/// One row of the control-mode table of a report (thesis section 3.5): the run's mode, the
/// frame its errors are scored in (the one the operator commands in), the range of the true
/// pitch and each cylinder's smallest distance from its end stops.
pub fn mode_table_row(s: &crate::closed_loop::Summary) -> String {
    const MM: f64 = 1e3;
    let m = &s.min_stroke_margin_m;
    format!(
        "| {} | {:?} | {} frame | {:.1} / {:.1} | {:.1} / {:.1} / {:.1} / {:.1} |",
        s.case,
        s.control_mode,
        s.error_frame,
        s.pitch_range_rad[0].to_degrees(),
        s.pitch_range_rad[1].to_degrees(),
        m[0] * MM,
        m[1] * MM,
        m[2] * MM,
        m[3] * MM,
    )
}

/// The thesis's results (section 4.2) that a square case is compared with: max |error| in x
/// and z \[m\] and where the thesis gives them.
pub fn thesis_square_errors(case: &str) -> Option<(f64, f64, &'static str)> {
    match case {
        "nominal" => Some((0.0059, 0.0061, "Fig 4.11a")),
        "noise" => Some((0.0067, 0.0070, "Fig 4.11b")),
        "open_loop_ik" => Some((0.0089, 0.0263, "section 4.2.2")),
        _ => None,
    }
}

/// One row of the square's case table ([`SQUARE_TABLE_HEAD`]): the case's errors in mm next to
/// the thesis's, the flows in L/min, the solve times in us.
pub fn square_table_row(s: &Summary) -> String {
    const MM: f64 = 1e3;
    const L_MIN: f64 = 6e4;
    let thesis = thesis_square_errors(&s.case).map_or_else(
        || "-".to_owned(),
        |(x, z, _)| format!("{:.1} / {:.1}", x * MM, z * MM),
    );
    format!(
        "| {} | {} | {:.2} / {:.2} | {} | {:.2} / {:.2} | {:.3} / {:.3} | {:.0} / {:.0} / {:.0} / {:.0} | {:.2} | {:.2} | {} | {:.0} / {:.0} / {:.0} | {:.1} | {:.2} / {:.2} | {:.0} |",
        s.case,
        if s.completed {
            "yes".to_owned()
        } else {
            format!("no: {}", s.stop_reason.clone().unwrap_or_default())
        },
        s.max_abs_position_error_m.x * MM,
        s.max_abs_position_error_m.z * MM,
        thesis,
        s.rms_position_error_m.x * MM,
        s.rms_position_error_m.z * MM,
        s.max_abs_velocity_error_m_s.x,
        s.max_abs_velocity_error_m_s.z,
        s.max_length_deviation_m[0] * MM,
        s.max_length_deviation_m[1] * MM,
        s.max_length_deviation_m[2] * MM,
        s.max_length_deviation_m[3] * MM,
        s.max_sum_abs_flow_m3_s * L_MIN,
        s.flow_reference_total_variation_m3_s * L_MIN,
        s.solver_failures,
        s.timing_us.ik.p50,
        s.timing_us.mpc.p50,
        s.timing_us.plant.p50,
        s.real_time_factor,
        s.max_contour_error_m * MM,
        s.rms_contour_error_m * MM,
        s.added_delay_s * 1e3,
    )
}

/// Head of the markdown table of [`square_table_row`] (mm, L/min, us: a report's units).
pub const SQUARE_TABLE_HEAD: &str = "| case | completed | max error x / z [mm] | thesis x / z [mm] | RMS error x / z [mm] | max velocity error x / z [m/s] | max deviation from L_desired 1/2/3/4 [mm] | max sum of flows [L/min] | flow reference total variation [L/min] | MPC failures | median time IK / MPC / plant [us] | real-time factor | contour error max / RMS [mm] | added delay [ms] |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|";

/// The report of `cargo xtask square --all` in markdown: the case table, the pressure, energy
/// and control-mode tables, then per case how it ended and its figures (`cases`: each case's
/// summary and the names of its figures, in its folder named after the case). `earlier` is the
/// paragraph naming the case folders of an earlier run (empty when there are none).
pub fn square_report(cases: &[(&Summary, &[String])], earlier: &str) -> String {
    let mut text = String::from(
        "# Square trajectory: every case\n\nWritten by `cargo xtask square --all`. Errors are the largest |operator reference - tool| over the run; the thesis's numbers are from its section 4.2. The contour error is the distance from the tool to the path the operator commanded, whatever the timing along it; the added delay is what a command shaping costs in responsiveness.\n\n",
    );
    if !earlier.is_empty() {
        text.push_str(earlier);
        text.push('\n');
    }
    let table = |text: &mut String, head: &str, row: &dyn Fn(&Summary) -> String| {
        text.push_str(head);
        text.push('\n');
        for (s, _) in cases {
            text.push_str(&row(s));
            text.push('\n');
        }
    };
    table(&mut text, SQUARE_TABLE_HEAD, &square_table_row);
    text.push_str("\nPlant pressures (true, sampled at every control interval):\n\n");
    table(&mut text, PRESSURE_TABLE_HEAD, &|s| {
        pressure_table_row(&s.case, &s.pressures)
    });
    text.push_str("\nHydraulic energy (integrated by the plant over its own steps; `energy` in each summary.json):\n\n");
    table(&mut text, ENERGY_TABLE_HEAD, &|s| {
        energy_table_row(&s.case, &s.energy)
    });
    text.push_str("\nControl modes (thesis section 3.5): the frame the errors above are scored in, the one the operator commands in; the true pitch and how close each cylinder came to its end stops:\n\n");
    table(&mut text, MODE_TABLE_HEAD, &mode_table_row);
    for (s, figures) in cases {
        text.push_str(&format!(
            "\n## {}\n\n{}\n\n",
            s.case,
            s.stop_reason.as_deref().unwrap_or("Completed.")
        ));
        for f in figures.iter() {
            text.push_str(&format!("![{f}]({}/{f})\n", s.case));
        }
    }
    text
}
