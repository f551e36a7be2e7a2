//! The closed loop of thesis section 3.5 (Figure 3.4): a [`SimulatedMachine`] (the nonlinear
//! hydraulic plant of four cylinders on one load-sensing pump, driven by gravity on the arm,
//! with its sensors and injected faults) and a [`Controller`] (by default `arm-control`'s
//! [`CartesianController`]: supervisor, estimator, CLIK-QP and MPC), driven by a scripted
//! operator.
//!
//! One control step at time t_k (interval h): the machine's true state and what its sensors
//! deliver; the operator's command for [t_k, t_k + h); the controller's step; the valve command
//! and the loads held on the plant over the interval; the record; the integration over h; the
//! stop rules. Every step is recorded ([`Record`], [`SupervisionLog`]); [`Summary`] holds the
//! figures of merit. The loop allocates nothing per step beyond its records (reserved up front)
//! and the supervisor's events.

pub mod contour;
mod record;
mod site_summary;
mod summary;

pub use record::{
    CSV_COLUMNS, Record, SupervisionLog, SupervisionRecord, csv_header, supervision_csv_header,
    write_csv, write_supervision_csv,
};
pub use site_summary::{TOOL_MASS_FLOOR_KG, TOOL_MASS_SETTLING_S, WorksiteSummary};
pub use summary::{
    EnergySummary, PressureSummary, SafeStopRecord, Safety, Summary, Timing, TimingBreakdown,
    TippingSummary, Xz, commanded_frame_errors, end_stop_entry, in_commanded_frame, neutral_motion,
};

use std::time::Instant;

use arm_control::{CartesianController, Controller, ControllerKind, UnifiedController};
use nalgebra::Vector4;

use crate::error::Result;
use crate::operator::Operator;
use crate::plant::{SimulatedMachine, Truth};
use crate::scenario::Setup;

/// A finished run: every step and the summary.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// One record per control step.
    pub records: Vec<Record>,
    /// The figures of merit.
    pub summary: Summary,
    /// L_desired of the null-space objective \[m\].
    pub desired_lengths: [f64; 4],
    /// What the controller's supervisor saw and did.
    pub supervision: SupervisionLog,
}

/// The cartesian controller of a loaded scenario, started at the machine's first measurement
/// (its IK references at the true start lengths, which a simulation knows).
///
/// # Errors
/// Settings or a start state the controller rejects.
pub fn controller(setup: &Setup, machine: &mut SimulatedMachine) -> Result<CartesianController> {
    let mut controller = CartesianController::new(
        setup.scenario.controller_config(),
        &setup.robot,
        &setup.nominal_hydraulics,
    )?;
    controller.reset_at(&machine.first_measurement(), &setup.initial_lengths)?;
    Ok(controller)
}

/// The controller the scenario selects (`Scenario::controller`: the cascade by default, or the
/// unified task-space MPC), started as [`controller`] starts the cascade.
///
/// # Errors
/// Settings or a start state the controller rejects.
pub fn selected_controller(
    setup: &Setup,
    machine: &mut SimulatedMachine,
) -> Result<Box<dyn Controller>> {
    match &setup.scenario.controller {
        ControllerKind::Cascade => Ok(Box::new(controller(setup, machine)?)),
        ControllerKind::Unified(settings) => {
            let mut unified = UnifiedController::new(
                setup.scenario.controller_config(),
                settings.clone(),
                &setup.robot,
                &setup.nominal_hydraulics,
            )?;
            unified.reset_at(&machine.first_measurement(), &setup.initial_lengths)?;
            Ok(Box::new(unified))
        }
    }
}

/// Runs the scenario to its end (or until a stop criterion) with the controller it selects,
/// calling `progress` with the fraction done after every step.
///
/// # Errors
/// A scenario the plant or the controller rejects, or kinematics outside the linkage domain.
pub fn run(setup: &Setup, progress: &mut dyn FnMut(f64)) -> Result<RunResult> {
    let mut machine = SimulatedMachine::new(setup)?;
    let mut controller = selected_controller(setup, &mut machine)?;
    run_with(setup, &mut machine, controller.as_mut(), progress)
}

/// Runs the scenario's operator script on `machine` with `controller` (started), calling
/// `progress` with the fraction done after every step.
///
/// # Errors
/// As [`run`].
pub fn run_with(
    setup: &Setup,
    machine: &mut SimulatedMachine,
    controller: &mut dyn Controller,
    progress: &mut dyn FnMut(f64),
) -> Result<RunResult> {
    let scenario = &setup.scenario;
    let h = scenario.control_interval_s;
    let operator = Operator::new(&scenario.operator)?;
    let steps = scenario.steps()?;
    let mut records = Vec::with_capacity(steps);
    let mut supervision = SupervisionLog::with_capacity(steps);
    let mut stepper = Stepper::new(setup)?;
    let mut stop_reason = None;
    let mut integration_failed = false;
    let mut script = Vec::with_capacity(steps);
    // The operator's intended path: the integral of the script's command (not of what the
    // controller accepted), restarted where the arm truly stands after a safe stop.
    let mut intended = Scoring::new(setup)?;
    let mut intended_path = Vec::with_capacity(steps);
    let mut was_held = false;
    // The operator's whole scripted path in the x/z plane (for the path fraction travelled).
    let script_path: f64 = (0..steps)
        .map(|k| {
            let v = operator.command(k as f64 * h, h);
            v[0].hypot(v[1]) * h
        })
        .sum();
    let loop_start = Instant::now();

    for k in 0..steps {
        let t = k as f64 * h;
        let command = operator.command(t, h);
        script.push(command.into());
        let interval = stepper.step(machine, controller, command, Some(&mut supervision))?;
        // After a safe stop, or a hold of the operator's command (rejected, a lost link), the
        // operator steers on from where the arm stands.
        let report = controller.report();
        let script_moves = command.iter().any(|v| *v != 0.0);
        let held = report.supervisor.mode == arm_control::supervisor::Mode::SafeStop
            || (script_moves && report.accepted_command.iter().all(|v| *v == 0.0));
        if report.resumed || (was_held && !held) {
            intended.restart_at(machine.robot(), &interval.record.lengths)?;
        }
        was_held = held;
        intended_path.push([intended.reference[0], intended.reference[1]]);
        intended.integrate(&command.into(), h);
        records.push(interval.record);
        progress((k + 1) as f64 / steps as f64);
        if interval.stop_reason.is_some() {
            stop_reason = interval.stop_reason;
            integration_failed = interval.plant_failed;
            break;
        }
    }
    let wall = loop_start.elapsed().as_secs_f64();
    let desired = Vector4::from(controller.desired_lengths());
    let mut summary = summary::summarise(setup, &records, &desired, wall, stop_reason, steps);
    summary.integration_failed = integration_failed;
    summary::add_safety(
        setup,
        &mut summary,
        &records,
        &supervision,
        &script,
        &intended_path,
        script_path,
    );
    Ok(RunResult {
        records,
        summary,
        desired_lengths: desired.into(),
        supervision,
    })
}

/// One control interval of the closed loop, the same for a scripted run ([`run_with`]) and a
/// live one (the operator station): the machine's true state and what its sensors deliver, the
/// operator's command (through the machine's fault injector), the controller's step, the valve
/// command and loads held over the interval, the record with its references, the integration
/// over h, and the stop rules of [`crate::scenario::StopCriteria`].
#[derive(Debug)]
pub struct Stepper {
    h: f64,
    k: usize,
    scoring: Scoring,
    failure_streak: usize,
    stop: crate::scenario::StopCriteria,
}

/// What one interval of [`Stepper::step`] did.
#[derive(Debug, Clone)]
pub struct Interval {
    /// The record of the interval (its references filled in).
    pub record: Record,
    /// Why the run must stop after this interval (the plant's integration failed, too many
    /// failed controller steps, a position error past the stop limit), or `None`.
    pub stop_reason: Option<String>,
    /// Whether that reason is the plant's integration failing (a failure of the simulation).
    pub plant_failed: bool,
}

impl Stepper {
    /// The stepper of a loaded scenario at its first interval (k = 0).
    ///
    /// # Errors
    /// Start lengths outside the linkage domain.
    pub fn new(setup: &Setup) -> Result<Self> {
        Ok(Self {
            h: setup.scenario.control_interval_s,
            k: 0,
            scoring: Scoring::new(setup)?,
            failure_streak: 0,
            stop: setup.scenario.stop.clone(),
        })
    }

    /// The index k of the next interval (the number of intervals run).
    pub fn next_index(&self) -> usize {
        self.k
    }

    /// The start time t_k = k h of the next interval \[s\].
    pub fn next_time(&self) -> f64 {
        self.k as f64 * self.h
    }

    /// The operator's path (the scoring reference) restarts at the pose of `lengths` \[m\]: after
    /// a safe stop, or when a live session rebuilds its controller.
    ///
    /// # Errors
    /// Lengths outside the linkage domain.
    pub fn restart_reference_at(
        &mut self,
        robot: &arm_kinematics::Robot,
        lengths: &[f64; 4],
    ) -> Result<()> {
        self.scoring.restart_at(robot, lengths)
    }

    /// The control mode whose frame the operator's commands are integrated in from now on
    /// (a live session that switches mode; a scripted run keeps its scenario's `ik.mode`).
    pub fn set_mode(&mut self, mode: ik_qp::ControlMode) {
        self.scoring.mode = mode;
    }

    /// Runs interval k with the operator's `command` (x_dot, z_dot, pitch_dot) \[m/s, m/s,
    /// rad/s\], appending the supervisor's view to `supervision` when given.
    ///
    /// # Errors
    /// A fault the plant rejects, kinematics outside the linkage domain, or solver limits the
    /// controller rejects. A failed integration is a stop reason, not an error.
    pub fn step(
        &mut self,
        machine: &mut SimulatedMachine,
        controller: &mut dyn Controller,
        command: nalgebra::Vector3<f64>,
        supervision: Option<&mut SupervisionLog>,
    ) -> Result<Interval> {
        let (k, h) = (self.k, self.h);
        let t = k as f64 * h;
        let truth = machine.begin_step(k)?;
        if let Some((time_limit, iterations)) = machine.solver_limits_change(k) {
            controller.set_solver_limits(time_limit, iterations)?;
        }
        let measurement = machine.observe(k, &truth);
        let command = machine.operator_command(k, command);
        let sent = *controller.step(t, &measurement, &command);
        let flows = sent.flows;
        // The safe stop's second channel: the machine's lock valves, where it has them.
        machine.set_work_lines_locked(sent.lock_work_lines);
        let report = *controller.report();
        if report.resumed {
            // After a safe stop the operator's path restarts where the arm truly stands (not
            // where a faulty sensor says it stands).
            self.scoring
                .restart_at(machine.robot(), &truth.lengths.into())?;
        }
        let forces = machine.apply(k, &truth, &flows)?;
        if let Some(log) = supervision {
            log.push(&report, controller.events(), machine.fault_active(k));
        }
        let mut record = Record::new(t, &truth, &measurement.lengths, &report, &forces);
        record.payload_kg = machine.payload_kg(k);
        self.scoring.advance(&mut record, &report, h);

        let plant_start = Instant::now();
        let advanced = machine.advance(h);
        record.plant_us = plant_start.elapsed().as_secs_f64() * 1e6;
        let energy = machine.interval_energy();
        record.pump_energy_j = energy.pump;
        record.margin_loss_j = energy.margin_loss;
        record.leakage_loss_j = energy.pump_leakage + energy.cylinder_leakage;
        record.piston_work_j = energy.piston;
        self.k += 1;

        let plant_failed = advanced.is_err();
        let stop_reason = if let Err(e) = advanced {
            Some(format!(
                "the plant's integration failed at t = {:.3} s: {e}",
                t + h
            ))
        } else {
            self.failure_streak = if report.mpc_solved && report.ik_solved {
                0
            } else {
                self.failure_streak + 1
            };
            let error =
                (record.reference[0] - record.pose[0]).hypot(record.reference[1] - record.pose[1]);
            if self.failure_streak >= self.stop.max_failure_streak {
                Some(format!(
                    "{} consecutive failed controller steps at t = {t:.3} s",
                    self.failure_streak
                ))
            } else if error > self.stop.max_position_error_m {
                Some(format!(
                    "position error {error:.3} m exceeds stop.max_position_error_m = {} m at t = {t:.3} s",
                    self.stop.max_position_error_m
                ))
            } else {
                None
            }
        };
        Ok(Interval {
            record,
            stop_reason,
            plant_failed,
        })
    }
}

/// What the run is scored against (thesis section 4.2): the operator's path, the start pose
/// plus the integral of the accepted command in the frame of the control mode (kept inside the
/// IK's cartesian box when the scenario says so), and the cylinder-length reference, the start
/// lengths plus the integral of L_dot_ref.
///
/// The command is turned into the base frame as the IK turns it (thesis section 3.5,
/// [`ik_qp::ControlMode::command_to_base`]): in tool-frame mode rotated by the path's own pitch
/// before it is integrated, so a constant command at a constant pitch is a straight line along
/// the tilted tool axis and a pitch rate bends it into an arc; in pitch-free mode the pitch is
/// not commanded and the path's pitch is the tool's (nothing to score).
#[derive(Debug)]
struct Scoring {
    reference: nalgebra::Vector3<f64>,
    length_reference: Vector4<f64>,
    clamp: Option<([f64; 3], [f64; 3])>,
    mode: ik_qp::ControlMode,
}

impl Scoring {
    fn new(setup: &Setup) -> Result<Self> {
        let ik = &setup.scenario.ik;
        Ok(Self {
            reference: setup.robot.evaluate(&setup.initial_lengths)?.pose,
            length_reference: setup.initial_lengths,
            clamp: ik
                .reference
                .clamp_to_box
                .then_some((ik.limits.cartesian_min, ik.limits.cartesian_max)),
            mode: ik.mode,
        })
    }

    fn restart_at(&mut self, robot: &arm_kinematics::Robot, lengths: &[f64; 4]) -> Result<()> {
        self.reference = robot.evaluate(&Vector4::from(*lengths))?.pose;
        Ok(())
    }

    /// Writes the references of this step into `record`, then integrates them over `h`.
    fn advance(&mut self, record: &mut Record, report: &arm_control::StepReport, h: f64) {
        if self.mode == ik_qp::ControlMode::LinearPitchFree {
            // The pitch is free: the path's pitch is where the tool points.
            self.reference[2] = record.pose[2];
        }
        record.reference = self.reference.into();
        record.length_reference = self.length_reference.into();
        self.length_reference += Vector4::from(report.velocity_reference) * h;
        self.integrate(&report.accepted_command, h);
    }

    /// Integrates the accepted `command` (in the mode's frame) over `h` into the operator's
    /// path, turned into the base frame at the path's pitch now, as the IK integrates its own.
    fn integrate(&mut self, command: &[f64; 3], h: f64) {
        self.reference += integrated_command(self.mode, command, self.reference[2]) * h;
        if let Some((low, high)) = self.clamp {
            // The operator's path as the controller accepts it: inside the IK's cartesian box.
            for j in 0..3 {
                self.reference[j] = self.reference[j].clamp(low[j], high[j]);
            }
        }
    }
}

/// The base-frame rate of the operator's path for the accepted `command` in `mode`'s frame at
/// the path's pitch `pitch` \[rad\]: the command itself in all-DOF mode (the run's path as it
/// always was), rotated by the pitch in tool-frame mode, its pitch rate dropped in pitch-free
/// mode.
fn integrated_command(
    mode: ik_qp::ControlMode,
    command: &[f64; 3],
    pitch: f64,
) -> nalgebra::Vector3<f64> {
    let command = nalgebra::Vector3::from(*command);
    match mode {
        ik_qp::ControlMode::AllTaskDof => command,
        _ => mode.command_to_base(&command, pitch),
    }
}

impl Record {
    /// The record of one step: the truth at its start, the measured lengths, what the
    /// controller did and the external forces applied; references and plant time are filled
    /// in by the loop.
    fn new(
        time: f64,
        truth: &Truth,
        measured: &[f64; 4],
        report: &arm_control::StepReport,
        forces: &Vector4<f64>,
    ) -> Self {
        Self {
            time,
            reference: [0.0; 3],
            pose: truth.pose.into(),
            command: report.accepted_command,
            task_velocity: truth.task_velocity.into(),
            lengths: truth.lengths.into(),
            measured_lengths: *measured,
            velocities: truth.velocities.into(),
            velocity_reference: report.velocity_reference,
            length_reference: [0.0; 4],
            valve_flows: truth.valve_flows.into(),
            estimated_flows: report.estimated_flows,
            flow_targets: report.flow_targets,
            flow_references: report.flow_references,
            cap_pressures: truth.cap_pressures.into(),
            rod_pressures: truth.rod_pressures.into(),
            supply_pressure: truth.supply_pressure,
            load_sense_pressure: truth.load_sense_pressure,
            pump_flow: truth.pump_flow,
            external_forces: (*forces).into(),
            mpc_solved: report.mpc_solved,
            mpc_slack: report.mpc_slack,
            ik_solved: report.ik_solved,
            ik_relaxed: report.ik_relaxed,
            ik_us: report.ik_us,
            mpc_us: report.mpc_us,
            plant_us: 0.0,
            relieving: truth.relieving,
            cavitating: truth.cavitating,
            pump_energy_j: 0.0,
            margin_loss_j: 0.0,
            leakage_loss_j: 0.0,
            piston_work_j: 0.0,
            payload_kg: 0.0,
            tool_mass_estimate_kg: report.tool_mass_kg,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ik_qp::ControlMode;
    use nalgebra::Vector3;

    fn scoring(mode: ControlMode, start: Vector3<f64>) -> Scoring {
        Scoring {
            reference: start,
            length_reference: Vector4::zeros(),
            clamp: None,
            mode,
        }
    }

    #[test]
    fn a_constant_tool_frame_command_at_constant_pitch_is_a_straight_line_along_the_tilted_axes() {
        // Closed form: at pitch p the tool axes are x_tool = (cos p, -sin p), z_tool =
        // (sin p, cos p), so (u, w) held for T moves the path by T (u x_tool + w z_tool).
        let (p, u, w) = (0.45_f64, 0.1, -0.04);
        let start = Vector3::new(3.1, 0.2, p);
        let mut path = scoring(ControlMode::ToolFrame, start);
        let (h, steps) = (0.02, 400);
        for _ in 0..steps {
            path.integrate(&[u, w, 0.0], h);
        }
        let t = h * steps as f64;
        let expected = Vector3::new(
            start[0] + t * (u * p.cos() + w * p.sin()),
            start[1] + t * (-u * p.sin() + w * p.cos()),
            p,
        );
        assert!(
            (path.reference - expected).norm() < 1e-12,
            "{} vs {expected}",
            path.reference
        );
        // The base-frame integral of the same command would be 0.8 m off this line's end.
        let mut base = scoring(ControlMode::AllTaskDof, start);
        for _ in 0..steps {
            base.integrate(&[u, w, 0.0], h);
        }
        assert!((base.reference - expected).norm() > 0.02);
        // The error of a tool standing on the base-frame point, in the tool frame: the
        // difference of the two paths along the tool's axes.
        let d = expected - base.reference;
        let e = in_commanded_frame(ControlMode::ToolFrame, [d[0], d[1]], p);
        let along = [
            d[0] * p.cos() - d[1] * p.sin(),
            d[0] * p.sin() + d[1] * p.cos(),
        ];
        assert!((e[0] - along[0]).abs() < 1e-15 && (e[1] - along[1]).abs() < 1e-15);
        assert!((e[0].hypot(e[1]) - d[0].hypot(d[1])).abs() < 1e-15);
    }

    #[test]
    fn a_tool_frame_command_with_a_pitch_rate_integrates_to_the_arc() {
        // u along the tool's x axis while the pitch turns at omega: d(x, z)/dt = u (cos p,
        // -sin p) with p = p0 + omega t, so x = x0 + u/omega (sin p - sin p0) and z = z0 +
        // u/omega (cos p - cos p0), an arc of radius u / omega. Forward Euler (the IK's and the
        // path's integration) is within h/2 T u omega of it.
        let (p0, u, omega) = (0.3_f64, 0.1, 0.4);
        let start = Vector3::new(3.0, 0.5, p0);
        let (h, steps) = (0.001, 3000);
        let mut path = scoring(ControlMode::ToolFrame, start);
        let mut worst = 0.0_f64;
        for k in 1..=steps {
            path.integrate(&[u, 0.0, omega], h);
            let t = k as f64 * h;
            let p = p0 + omega * t;
            let exact = [
                start[0] + u / omega * (p.sin() - p0.sin()),
                start[1] + u / omega * (p.cos() - p0.cos()),
            ];
            worst = worst.max((path.reference[0] - exact[0]).hypot(path.reference[1] - exact[1]));
            assert!((path.reference[2] - p).abs() < 1e-12);
        }
        let bound = h / 2.0 * (steps as f64 * h) * u * omega;
        assert!(worst <= bound, "{worst} > {bound}");
        // The base-frame integral of the same command (a straight line along base x) ends far
        // from the arc's end.
        let mut base = scoring(ControlMode::AllTaskDof, start);
        for _ in 0..steps {
            base.integrate(&[u, 0.0, omega], h);
        }
        let gap = (base.reference - path.reference).xy().norm();
        assert!(gap > 100.0 * bound, "{gap}");
    }

    #[test]
    fn the_pitch_free_path_drops_the_pitch_rate_and_the_all_dof_path_is_the_plain_integral() {
        let start = Vector3::new(3.1, 0.2, 0.5);
        let mut free = scoring(ControlMode::LinearPitchFree, start);
        let mut all = scoring(ControlMode::AllTaskDof, start);
        for _ in 0..100 {
            free.integrate(&[0.1, -0.05, 0.3], 0.02);
            all.integrate(&[0.1, -0.05, 0.3], 0.02);
        }
        let expected = Vector3::new(3.1 + 0.2, 0.2 - 0.1, 0.5);
        assert!(
            (free.reference - expected).norm() < 1e-12,
            "{}",
            free.reference
        );
        assert!((all.reference - (expected + Vector3::new(0.0, 0.0, 0.6))).norm() < 1e-12);
    }
}
