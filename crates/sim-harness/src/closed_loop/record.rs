//! What a run records: one [`Record`] per control step (plant truth, measurement, controller
//! outputs; `trajectory.csv`), and the supervisor's view ([`SupervisionLog`]: one
//! [`SupervisionRecord`] per step, the events, the intervals each kind held;
//! `supervision.csv`).

use std::path::Path;

use arm_control::StepReport;
use arm_control::supervisor::{Event, EventKind, EventSet, Mode};
use serde::Serialize;

use crate::error::{Error, Result};

/// Number of cylinders of the arm.
const N: usize = 4;

/// Everything recorded at one control step. Positions, lengths and pressures are the true values
/// at the start of the interval; commands are those applied over it. SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Record {
    /// Time at the start of the interval \[s\].
    pub time: f64,
    /// The operator's path: the start pose plus the integral of the command \[m, m, rad\].
    pub reference: [f64; 3],
    /// The tool's true pose \[m, m, rad\].
    pub pose: [f64; 3],
    /// The operator's task-velocity command over the interval \[m/s, m/s, rad/s\].
    pub command: [f64; 3],
    /// The tool's true task velocity, J_bar L_dot \[m/s, m/s, rad/s\].
    pub task_velocity: [f64; 3],
    /// True cylinder lengths \[m\].
    pub lengths: [f64; 4],
    /// Measured cylinder lengths \[m\].
    pub measured_lengths: [f64; 4],
    /// True cylinder velocities \[m/s\].
    pub velocities: [f64; 4],
    /// The IK's cylinder-velocity reference L_dot_ref \[m/s\].
    pub velocity_reference: [f64; 4],
    /// Cylinder-length reference: the initial lengths plus the integral of L_dot_ref \[m\].
    pub length_reference: [f64; 4],
    /// True valve flows (positive into the cap side) \[m^3/s\].
    pub valve_flows: [f64; 4],
    /// Estimated valve flows, the MPC's x_0 \[m^3/s\].
    pub estimated_flows: [f64; 4],
    /// The IK's flow target for the first stage \[m^3/s\].
    pub flow_targets: [f64; 4],
    /// Flow references sent to the valves \[m^3/s\].
    pub flow_references: [f64; 4],
    /// Cap-side chamber pressures P_C1 \[Pa\].
    pub cap_pressures: [f64; 4],
    /// Rod-side chamber pressures P_C2 \[Pa\].
    pub rod_pressures: [f64; 4],
    /// Supply pressure P_s \[Pa\].
    pub supply_pressure: f64,
    /// Load-sense pressure P_LS \[Pa\].
    pub load_sense_pressure: f64,
    /// Pump flow Q_p \[m^3/s\].
    pub pump_flow: f64,
    /// External cylinder forces applied over the interval \[N\].
    pub external_forces: [f64; 4],
    /// Whether the MPC solved (false: its fallback went to the valves; true during a safe stop of
    /// the supervisor, when it does not run and every valve gets zero flow).
    pub mpc_solved: bool,
    /// Largest slack the MPC plan used (state units).
    pub mpc_slack: f64,
    /// Whether the IK solved (false: its safe reference was used; true during a safe stop).
    pub ik_solved: bool,
    /// Whether a cartesian limit of the IK had to give.
    pub ik_relaxed: bool,
    /// Wall time of the IK step \[us\].
    pub ik_us: f64,
    /// Wall time of the MPC step \[us\].
    pub mpc_us: f64,
    /// Wall time of the plant integration \[us\].
    pub plant_us: f64,
    /// Whether a port relief valve was passing flow at the start of the interval.
    pub relieving: bool,
    /// Whether a chamber was at the cavitation floor at the start of the interval.
    pub cavitating: bool,
    /// Hydraulic energy the pump delivered over the interval, `int P_s Q_p dt` \[J\]
    /// (hydro-model's `EnergyMeter`, over the integrator's steps; not in `trajectory.csv`).
    pub pump_energy_j: f64,
    /// Energy lost over the load-sensing margin, `int (P_s - P_LS) Q_sys dt` \[J\].
    pub margin_loss_j: f64,
    /// Energy lost to leakage, pump and cross-piston, `int (c_s P_s^2 + sum c_l dP^2) dt` \[J\].
    pub leakage_loss_j: f64,
    /// Work the oil did on the pistons, `int sum (P_C1 A_C1 - P_C2 A_C2) v dt` \[J\].
    pub piston_work_j: f64,
    /// The true payload on the tool point \[kg\] (`ToolLoad` faults; not in `trajectory.csv`).
    pub payload_kg: f64,
    /// The controller's tool-mass estimate \[kg\] (NaN: estimator off; not in
    /// `trajectory.csv`).
    pub tool_mass_estimate_kg: f64,
}

/// The supervisor's view of one control step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SupervisionRecord {
    /// Time at the start of the interval \[s\].
    pub time: f64,
    /// The controller's mode over the interval.
    pub mode: Mode,
    /// Whether an injected fault was active (from the injector, for the report only: the
    /// controller never sees it).
    pub fault_active: bool,
    /// Length samples rejected (replaced by the estimator's prediction).
    pub rejected: [bool; 4],
    /// The lengths the controller used \[m\].
    pub estimated_lengths: [f64; 4],
    /// The command that reached the controller \[m/s, m/s, rad/s\] (may be NaN).
    pub operator_command: [f64; 3],
    /// The command the controller accepted \[m/s, m/s, rad/s\].
    pub accepted_command: [f64; 3],
    /// The task reference the controller tracked \[m, m, rad\]: the IK's, or where the arm was to
    /// stand during a safe stop.
    pub controller_reference: [f64; 3],
    /// Whether the valves got a fallback (safe stop, failed IK or MPC) instead of a solved
    /// command.
    pub fallback: bool,
    /// Measured over commanded displacement of each cylinder over the consistency window (NaN
    /// when not evaluated).
    pub flow_ratio: [f64; 4],
    /// Innovation RMS of each length sensor \[m\].
    pub innovation_rms: [f64; 4],
    /// Measured supply pressure minus load-sense pressure \[Pa\].
    pub supply_margin_pa: f64,
    /// The motion residual of each cylinder over the supervisor's short window \[m\].
    pub residual_short_m: [f64; 4],
    /// The motion residual over the long window \[m\].
    pub residual_long_m: [f64; 4],
    /// The valve model's path over the long window \[m\].
    pub commanded_long_m: [f64; 4],
    /// The force balance of each cylinder's chamber transducers, low-passed \[N\] (NaN where
    /// not judged).
    pub force_residual_n: [f64; 4],
    /// Each valve's spool against where its replica drives it, a fraction of x_v,max (NaN
    /// where not judged).
    pub spool_mismatch: [f64; 4],
}

/// Everything the supervisor recorded in one run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SupervisionLog {
    /// One record per control step.
    pub records: Vec<SupervisionRecord>,
    /// The onsets of every condition, in time order.
    pub events: Vec<Event>,
    /// For each [`EventKind`] (in [`EventKind::ALL`] order), the number of control intervals in
    /// which it held.
    pub intervals: Vec<(EventKind, usize)>,
}

impl SupervisionLog {
    /// The number of intervals in which `kind` held.
    pub fn count(&self, kind: EventKind) -> usize {
        self.intervals
            .iter()
            .find(|(k, _)| *k == kind)
            .map_or(0, |(_, n)| *n)
    }

    /// The first event of `kind`, if any.
    pub fn first(&self, kind: EventKind) -> Option<&Event> {
        self.events.iter().find(|e| e.kind == kind)
    }

    /// An empty log with room for `steps` records.
    pub fn with_capacity(steps: usize) -> Self {
        Self {
            records: Vec::with_capacity(steps),
            events: Vec::new(),
            intervals: EventKind::ALL.iter().map(|k| (*k, 0)).collect(),
        }
    }

    /// Appends the controller's step `report` (its supervisor's view), the step's `events`, and
    /// whether an injected fault was active.
    pub fn push(&mut self, report: &StepReport, events: &[Event], fault_active: bool) {
        let s = &report.supervisor;
        self.records.push(SupervisionRecord {
            time: report.time_s,
            mode: s.mode,
            fault_active,
            rejected: s.rejected,
            estimated_lengths: report.estimated_lengths,
            operator_command: report.operator_command,
            accepted_command: report.accepted_command,
            controller_reference: s.controller_reference,
            fallback: s.fallback,
            flow_ratio: s.flow_ratio,
            innovation_rms: s.innovation_rms,
            supply_margin_pa: s.supply_margin_pa,
            residual_short_m: s.residual_short_m,
            residual_long_m: s.residual_long_m,
            commanded_long_m: s.commanded_long_m,
            force_residual_n: s.force_residual_n,
            spool_mismatch: s.spool_mismatch,
        });
        self.events.extend_from_slice(events);
        count(&mut self.intervals, s.held);
    }
}

fn count(intervals: &mut [(EventKind, usize)], held: EventSet) {
    for (kind, n) in intervals.iter_mut() {
        if held.contains(*kind) {
            *n += 1;
        }
    }
}

/// Column names of [`write_csv`], in order (SI units, suffix gives the unit).
pub fn csv_header() -> Vec<String> {
    let mut h: Vec<String> = vec!["time_s".into()];
    let xyz = |p: &str, units: [&str; 3]| {
        ["x", "z", "pitch"]
            .iter()
            .zip(units)
            .map(|(c, u)| format!("{p}_{c}_{u}"))
            .collect::<Vec<_>>()
    };
    h.extend(xyz("reference", ["m", "m", "rad"]));
    h.extend(xyz("pose", ["m", "m", "rad"]));
    h.extend(xyz("command", ["m_s", "m_s", "rad_s"]));
    h.extend(xyz("task_velocity", ["m_s", "m_s", "rad_s"]));
    let per_cylinder = |p: &str, unit: &str| {
        (1..=4)
            .map(|i| format!("{p}{i}_{unit}"))
            .collect::<Vec<_>>()
    };
    h.extend(per_cylinder("length", "m"));
    h.extend(per_cylinder("measured_length", "m"));
    h.extend(per_cylinder("length_reference", "m"));
    h.extend(per_cylinder("velocity", "m_s"));
    h.extend(per_cylinder("velocity_reference", "m_s"));
    h.extend(per_cylinder("valve_flow", "m3_s"));
    h.extend(per_cylinder("estimated_flow", "m3_s"));
    h.extend(per_cylinder("flow_target", "m3_s"));
    h.extend(per_cylinder("flow_reference", "m3_s"));
    h.extend(per_cylinder("cap_pressure", "pa"));
    h.extend(per_cylinder("rod_pressure", "pa"));
    h.extend(
        [
            "supply_pressure_pa",
            "load_sense_pressure_pa",
            "pump_flow_m3_s",
        ]
        .map(String::from),
    );
    h.extend(per_cylinder("external_force", "n"));
    h.extend(
        [
            "mpc_solved",
            "mpc_slack",
            "ik_solved",
            "ik_relaxed",
            "ik_us",
            "mpc_us",
            "plant_us",
        ]
        .map(String::from),
    );
    h
}

impl Record {
    /// The record's values in the order of [`csv_header`] (flags as 0 or 1): one row of
    /// `trajectory.csv`, and one element of each column of the Python module's trajectory.
    pub fn csv_values(&self) -> Vec<f64> {
        let mut row = Vec::with_capacity(CSV_COLUMNS);
        row.push(self.time);
        for v in [self.reference, self.pose, self.command, self.task_velocity] {
            row.extend(v);
        }
        for v in [
            self.lengths,
            self.measured_lengths,
            self.length_reference,
            self.velocities,
            self.velocity_reference,
            self.valve_flows,
            self.estimated_flows,
            self.flow_targets,
            self.flow_references,
            self.cap_pressures,
            self.rod_pressures,
        ] {
            row.extend(v);
        }
        row.extend([
            self.supply_pressure,
            self.load_sense_pressure,
            self.pump_flow,
        ]);
        row.extend(self.external_forces);
        row.extend([
            f64::from(u8::from(self.mpc_solved)),
            self.mpc_slack,
            f64::from(u8::from(self.ik_solved)),
            f64::from(u8::from(self.ik_relaxed)),
            self.ik_us,
            self.mpc_us,
            self.plant_us,
        ]);
        row
    }
}

/// The number of columns of [`csv_header`] and [`Record::csv_values`].
pub const CSV_COLUMNS: usize = 1 + 4 * 3 + 11 * N + 3 + N + 7;

/// Writes the records as CSV (header [`csv_header`], rows [`Record::csv_values`]), numbers in
/// full precision (Rust's shortest round-trip form; flags as `0` and `1`).
pub fn write_csv(records: &[Record], path: &Path) -> Result<()> {
    let io = |e: std::io::Error| Error::writing(path, &e);
    let csv_err = |e: csv::Error| Error::writing(path, &e);
    let mut w = csv::Writer::from_path(path).map_err(csv_err)?;
    w.write_record(csv_header()).map_err(csv_err)?;
    for r in records {
        w.write_record(r.csv_values().iter().map(f64::to_string))
            .map_err(csv_err)?;
    }
    w.flush().map_err(io)?;
    Ok(())
}

/// Column names of [`write_supervision_csv`] (SI units).
pub fn supervision_csv_header() -> Vec<String> {
    let mut h: Vec<String> = ["time_s", "safe_stop", "fault_active"]
        .map(String::from)
        .to_vec();
    let per = |p: &str, unit: &str| (1..=N).map(|i| format!("{p}{i}{unit}")).collect::<Vec<_>>();
    h.extend(per("rejected", ""));
    h.extend(per("estimated_length", "_m"));
    for (p, units) in [
        ("operator_command", ["m_s", "m_s", "rad_s"]),
        ("accepted_command", ["m_s", "m_s", "rad_s"]),
        ("controller_reference", ["m", "m", "rad"]),
    ] {
        h.extend(
            ["x", "z", "pitch"]
                .iter()
                .zip(units)
                .map(|(c, u)| format!("{p}_{c}_{u}")),
        );
    }
    h.push("fallback".into());
    h.extend(per("flow_ratio", ""));
    h.extend(per("innovation_rms", "_m"));
    h.push("supply_margin_pa".into());
    h.extend(per("residual_short", "_m"));
    h.extend(per("residual_long", "_m"));
    h.extend(per("commanded_long", "_m"));
    h.extend(per("force_residual", "_n"));
    h.extend(per("spool_mismatch", ""));
    h
}

/// Writes the supervision records as CSV (header [`supervision_csv_header`]).
pub fn write_supervision_csv(log: &SupervisionLog, path: &Path) -> Result<()> {
    let err = |e: csv::Error| Error::writing(path, &e);
    let mut w = csv::Writer::from_path(path).map_err(err)?;
    w.write_record(supervision_csv_header()).map_err(err)?;
    let mut row: Vec<String> = Vec::new();
    for r in &log.records {
        row.clear();
        row.push(r.time.to_string());
        row.push(u8::from(r.mode == Mode::SafeStop).to_string());
        row.push(u8::from(r.fault_active).to_string());
        row.extend(r.rejected.iter().map(|b| u8::from(*b).to_string()));
        row.extend(r.estimated_lengths.iter().map(f64::to_string));
        for v in [
            r.operator_command,
            r.accepted_command,
            r.controller_reference,
        ] {
            row.extend(v.iter().map(f64::to_string));
        }
        row.push(u8::from(r.fallback).to_string());
        row.extend(r.flow_ratio.iter().map(f64::to_string));
        row.extend(r.innovation_rms.iter().map(f64::to_string));
        row.push(r.supply_margin_pa.to_string());
        for v in [
            r.residual_short_m,
            r.residual_long_m,
            r.commanded_long_m,
            r.force_residual_n,
            r.spool_mismatch,
        ] {
            row.extend(v.iter().map(f64::to_string));
        }
        w.write_record(&row).map_err(err)?;
    }
    w.flush().map_err(|e| Error::writing(path, &e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A record whose every value is distinct, so a column written in the wrong place shows.
    fn record() -> Record {
        let v = |base: f64| -> [f64; 4] { std::array::from_fn(|i| base + i as f64) };
        let t = |base: f64| -> [f64; 3] { std::array::from_fn(|i| base + i as f64) };
        Record {
            time: 0.5,
            reference: t(10.0),
            pose: t(20.0),
            command: t(30.0),
            task_velocity: t(40.0),
            lengths: v(100.0),
            measured_lengths: v(110.0),
            velocities: v(120.0),
            velocity_reference: v(130.0),
            length_reference: v(140.0),
            valve_flows: v(150.0),
            estimated_flows: v(160.0),
            flow_targets: v(170.0),
            flow_references: v(180.0),
            cap_pressures: v(190.0),
            rod_pressures: v(200.0),
            supply_pressure: 300.0,
            load_sense_pressure: 301.0,
            pump_flow: 302.0,
            external_forces: v(310.0),
            mpc_solved: true,
            mpc_slack: 0.25,
            ik_solved: false,
            ik_relaxed: true,
            ik_us: 1.5,
            mpc_us: 2.5,
            plant_us: 3.5,
            relieving: false,
            cavitating: false,
            pump_energy_j: 400.0,
            margin_loss_j: 401.0,
            leakage_loss_j: 402.0,
            piston_work_j: 403.0,
            payload_kg: 0.0,
            tool_mass_estimate_kg: f64::NAN,
        }
    }

    #[test]
    fn csv_values_follow_the_header() {
        let header = csv_header();
        let values = record().csv_values();
        assert_eq!(header.len(), CSV_COLUMNS);
        assert_eq!(values.len(), CSV_COLUMNS);
        let at = |name: &str| {
            let i = header.iter().position(|h| h == name).expect(name);
            values[i]
        };
        assert_eq!(at("time_s"), 0.5);
        assert_eq!(at("reference_pitch_rad"), 12.0);
        assert_eq!(at("task_velocity_x_m_s"), 40.0);
        // The header lists length_reference before velocity; the record holds velocities first.
        assert_eq!(at("length_reference1_m"), 140.0);
        assert_eq!(at("velocity1_m_s"), 120.0);
        assert_eq!(at("velocity_reference4_m_s"), 133.0);
        assert_eq!(at("rod_pressure4_pa"), 203.0);
        assert_eq!(at("pump_flow_m3_s"), 302.0);
        assert_eq!(at("external_force2_n"), 311.0);
        assert_eq!(at("mpc_solved"), 1.0);
        assert_eq!(at("ik_solved"), 0.0);
        assert_eq!(at("ik_relaxed"), 1.0);
        assert_eq!(at("plant_us"), 3.5);
    }

    #[test]
    fn csv_writes_flags_as_digits_and_numbers_in_full() -> Result<()> {
        let dir = std::env::temp_dir().join(format!("record-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(|e| Error::writing(&dir, &e))?;
        let path = dir.join("trajectory.csv");
        let mut r = record();
        r.mpc_slack = 0.1 + 0.2;
        write_csv(&[r], &path)?;
        let text = std::fs::read_to_string(&path).map_err(|e| Error::writing(&path, &e))?;
        let _ = std::fs::remove_dir_all(&dir);
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some(csv_header().join(",").as_str()));
        let row: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
        assert_eq!(row.len(), CSV_COLUMNS);
        assert_eq!(row[0], "0.5");
        assert_eq!(
            row[CSV_COLUMNS - 7..],
            ["1", "0.30000000000000004", "0", "1", "1.5", "2.5", "3.5"]
        );
        Ok(())
    }
}
