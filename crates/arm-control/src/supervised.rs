//! One supervisor around any planner: [`Supervised`] owns the plumbing every controller of the
//! arm shares (screening the samples, bridging and restarting, the estimator, accepting the
//! operator's command, the flow guard, the supervisor's bookkeeping and the step's report) and
//! delegates only the variable part, turning an estimate and an accepted command into valve
//! flows, to a [`Planner`]: the CLIK-QP + MPC cascade ([`crate::cascade::CascadePlanner`]) or
//! the unified task-space MPC ([`crate::unified::UnifiedPlanner`]). Every safety function is
//! written once and covers both (the framework-owns-the-plumbing pattern of Drake's
//! `VectorSystem`).
//!
//! One [`Controller::step`], in this order (thesis section 3.5, Figure 3.4, with the supervisor
//! of `docs/faults.md` and `docs/safety.md` around it):
//! 1. the supervisor screens the measurement (a rejected sample is bridged by the valve model,
//!    or the arm stops) and, after a safe stop, the estimator and the planner restart at the
//!    measured state once every sensor is plausible again;
//! 2. the estimator gives lengths and velocities; the valve flows are estimated as
//!    A_c(sign) L_dot (eq 3.24);
//! 3. the operator's command is screened ([`Supervisor::accept_command`]);
//! 4. the planner turns estimate and command into valve flows ([`Planner::plan`]), or leaves
//!    them at zero while the supervisor holds the arm;
//! 5. the flow guard makes the command finite and admissible ([`Supervisor::guard_flows`]),
//!    the planner sees what was sent ([`Planner::commit`]) and the supervisor closes the
//!    interval ([`Supervisor::finish_step`]).

use std::time::Instant;

use arm_kinematics::Robot;
use ik_qp::{ConstraintReport, ControlMode};
use nalgebra::{Vector3, Vector4};

use crate::config::ControllerConfig;
use crate::controller::{Controller, StepReport};
use crate::error::{Error, Result};
use crate::estimator::{BuiltinEstimator, Estimate, Estimator};
use crate::machine::{MachineModel, N};
use crate::measurement::{Measurement, OperatorCommand, ValveCommand};
use crate::payload::{CylinderForces, ToolMassEstimator};
use crate::supervisor::{
    ChamberPressures, Event, ForceBalance, MachineLimits, Mode, StepOutcome, StopReason, Supervisor,
};
use crate::wall_check::WallCheck;
use crate::worksite::Wall;

/// Cylinders closer than this to a stroke end are left out of the force balance \[m\]: the end
/// stop carries load the pressures do not show (as the tool-mass estimator's band).
const FORCE_BALANCE_END_STOP_BAND_M: f64 = 0.005;

/// What a planner is given in one control interval.
#[derive(Debug, Clone, Copy)]
pub struct PlanInput<'a> {
    /// Time of the interval \[s\].
    pub time: f64,
    /// The machine's measurement as it arrived.
    pub measurement: &'a Measurement,
    /// The estimate after this interval's (screened) sample.
    pub estimate: &'a Estimate,
    /// The estimated valve flows A_c(sign) L_dot \[m^3/s\].
    pub estimated_flows: &'a Vector4<f64>,
    /// The operator's command as the supervisor accepted it \[m/s, m/s, rad/s\].
    pub accepted: Vector3<f64>,
    /// Whether the supervisor holds the arm (the planner does not run its solvers; the flows
    /// stay zero).
    pub stopped: bool,
    /// The tool-mass estimator's payload at the tool point \[kg\], where it runs and feeds the
    /// planner (`None`: the masses of the settings).
    pub tool_mass_kg: Option<f64>,
}

/// What a planner did in one control interval.
#[derive(Debug, Clone, Copy)]
pub struct Plan {
    /// The task reference the planner tracked this interval \[m, m, rad\] (where the
    /// supervisor holds the arm when it stops).
    pub reference: Vector3<f64>,
    /// The command the run is scored against \[m/s, m/s, rad/s\]: the accepted one, or a
    /// predefined path's motion over the interval.
    pub accepted: Vector3<f64>,
    /// Whether the reference generation (the IK, or the unified MPC's kinematics) succeeded
    /// (true while stopped).
    pub ik_solved: bool,
    /// Whether the MPC solved (true while stopped).
    pub mpc_solved: bool,
    /// Largest slack the MPC plan used.
    pub mpc_slack: f64,
    /// Whether a soft limit had to give.
    pub relaxed: bool,
    /// The cylinder-velocity reference \[m/s\] (zero while stopped).
    pub velocity_reference: Vector4<f64>,
    /// The flow target of the first stage \[m^3/s\] (zero while stopped).
    pub flow_target: Vector4<f64>,
    /// Wall time of the reference generation \[us\].
    pub ik_us: f64,
}

/// The part of a controller that differs between the cascade and the unified MPC: how an
/// estimate and an accepted command become valve flows. [`Supervised`] runs it inside the
/// shared supervisor.
pub trait Planner {
    /// The controller's settings (the planner's copy: a mode switch is the planner's).
    fn config(&self) -> &ControllerConfig;

    /// The controller's model of the machine.
    fn machine(&self) -> &MachineModel;

    /// Starts at `measurement` with the task reference (and the null-space target, unless
    /// configured) at `reference_lengths` \[m\].
    ///
    /// # Errors
    /// A start state the planner cannot use (a length that is not finite, a pose outside the
    /// kinematics' domain).
    fn start(&mut self, measurement: &Measurement, reference_lengths: &Vector4<f64>) -> Result<()>;

    /// Restarts at the measured lengths after a safe stop, with the solvers' previous plans
    /// forgotten.
    ///
    /// # Errors
    /// Lengths the planner cannot restart at: the arm then stays stopped.
    fn restart(&mut self, measured: &Vector4<f64>) -> Result<()>;

    /// One interval: writes the valve flows into `flows` (which holds the last applied ones),
    /// or leaves them while `input.stopped` (the guard zeroes them).
    fn plan(&mut self, input: &PlanInput<'_>, flows: &mut [f64; N]) -> Plan;

    /// The limits the last plan holds, in the IK's terms (the supervisor's limit events).
    fn constraint_report(&self) -> &ConstraintReport;

    /// After the flow guard: the flows `applied` that were sent this interval.
    fn commit(&mut self, input: &PlanInput<'_>, applied: &[f64; N]);

    /// The cylinder lengths the secondary (null-space) objective pulls towards \[m\].
    fn desired_lengths(&self) -> [f64; N];

    /// The control mode (thesis section 3.5).
    fn mode(&self) -> ControlMode;

    /// Switches the control mode (the reference stays where it is).
    fn set_mode(&mut self, mode: ControlMode);

    /// Forces the solver's limits (see [`Controller::set_solver_limits`]).
    ///
    /// # Errors
    /// Limits the solver rejects.
    fn set_solver_limits(
        &mut self,
        time_limit_s: Option<f64>,
        max_iterations: Option<u32>,
    ) -> Result<()>;

    /// Replaces the virtual walls of its settings (`worksite.walls`, validated by
    /// [`Supervised::set_walls`]); the next plan uses them, everything else stays.
    fn set_walls(&mut self, walls: Vec<Wall>);
}

/// A controller of the arm: the shared supervisor and estimator around a [`Planner`] (see the
/// module docs). Built once, started at the measured state ([`Controller::reset`] or
/// [`Supervised::reset_at`]), then one [`Controller::step`] per interval; a step allocates
/// nothing.
#[derive(Debug)]
pub struct Supervised<P: Planner> {
    limits: MachineLimits,
    planner: P,
    estimator: BuiltinEstimator,
    estimate: Estimate,
    supervisor: Supervisor,
    started: bool,
    applied: [f64; N],
    output: ValveCommand,
    report: StepReport,
    tool_mass: Option<ToolMassEstimator>,
    /// The arm's model for the walls' check (`None`: built without
    /// [`Supervised::with_worksite`], so no walls).
    wall_robot: Option<Robot>,
    /// The chamber transducers' cross-check against the arm's statics (`None`: built without
    /// the arm's model).
    force_balance: Option<ForceBalance>,
    wall_check: WallCheck,
}

/// What the supervisor knows of the machine under `config`.
pub(crate) fn machine_limits(config: &ControllerConfig, machine: &MachineModel) -> MachineLimits {
    MachineLimits {
        cylinder_min: machine.stroke_min,
        cylinder_max: machine.stroke_max,
        stroke_tolerance: config.ik.stroke_tolerance,
        models: machine.models,
        flow_lower: machine.flow_lower,
        flow_upper: machine.flow_upper,
        pump_flow_limit: config.mpc.pump_flow_limit,
        cartesian_velocity_max: config.ik.limits.cartesian_velocity_max,
        margin_pressure: machine.margin_pressure,
        sensors: config.sensors,
        valve_gains: machine.valve_gains,
        max_openings: machine.max_openings,
        pressure_max: machine.pressure_max,
    }
}

impl<P: Planner> Supervised<P> {
    /// `planner` inside the supervisor and estimator of its settings, not started (its
    /// estimate at `start_lengths` \[m\] until [`Supervised::reset_at`]).
    ///
    /// # Errors
    /// Supervisor or estimator settings outside their domain (the field named).
    pub fn with_planner(planner: P, start_lengths: Vector4<f64>) -> Result<Self> {
        let config = planner.config();
        let h = config.control_interval_s;
        let limits = machine_limits(config, planner.machine());
        let supervisor = Supervisor::new(&config.supervisor, limits.clone(), h)?;
        let estimator = config.estimator.build()?;
        Ok(Self {
            limits,
            planner,
            estimator,
            estimate: Estimate {
                lengths: start_lengths,
                velocities: Vector4::zeros(),
            },
            supervisor,
            started: false,
            applied: [0.0; N],
            output: ValveCommand::default(),
            report: StepReport::stopped(0.0, [0.0; 3]),
            tool_mass: None,
            wall_robot: None,
            force_balance: None,
            wall_check: WallCheck::new(),
        })
    }

    /// Builds the work-site functions of the settings that need the arm's model (the
    /// tool-mass estimator) for `robot`.
    ///
    /// # Errors
    /// Settings outside their domain.
    pub(crate) fn with_worksite(mut self, robot: &Robot) -> Result<Self> {
        let config = self.planner.config();
        let m = self.planner.machine();
        let cylinders = CylinderForces {
            cap_area: std::array::from_fn(|i| m.models[i].cap_area),
            rod_area: std::array::from_fn(|i| m.models[i].cap_area * m.models[i].area_ratio),
            friction: m.friction,
            stroke: std::array::from_fn(|i| [m.stroke_min[i], m.stroke_max[i]]),
        };
        self.tool_mass = match config.worksite.tool_mass {
            Some(settings) => Some(ToolMassEstimator::new(
                settings,
                robot,
                &cylinders,
                config.sensors.pressure_std_pa,
            )?),
            None => None,
        };
        // Kept with no walls too: walls may be set at run time (`set_walls`).
        self.wall_robot = Some(robot.clone());
        self.force_balance = Some(ForceBalance::new(
            robot,
            &cylinders,
            FORCE_BALANCE_END_STOP_BAND_M,
        ));
        Ok(self)
    }

    /// Replaces the virtual walls (`worksite.walls`) at run time, as an operator placing or
    /// clearing a wall does, keeping every other state (the estimate, the planner's references
    /// and solvers, the supervisor and its latches, the tool-mass estimate): the IK's wall
    /// rows use the new walls from the next step on, and the crossing check starts afresh
    /// against them. A point already past a new wall by more than `wall_stop_depth_m` stops
    /// the arm at the next step, so a caller places a wall clear of the arm.
    ///
    /// # Errors
    /// Walls the settings refuse (more than [`crate::worksite::MAX_WALLS`], a degenerate one:
    /// the field named), or walls for a controller built without the arm's model; the walls
    /// are then unchanged.
    pub fn set_walls(&mut self, walls: Vec<Wall>) -> Result<()> {
        let mut worksite = self.planner.config().worksite.clone();
        worksite.walls = walls;
        worksite.validate()?;
        if self.wall_robot.is_none() && !worksite.walls.is_empty() {
            return Err(Error::invalid(
                "worksite.walls",
                worksite.walls.len() as f64,
                "no walls: this controller was built without the arm's model for their check",
            ));
        }
        self.planner.set_walls(worksite.walls);
        self.wall_check = WallCheck::new();
        Ok(())
    }

    /// The tool-mass estimator, where the settings switch it on.
    pub fn tool_mass(&self) -> Option<&ToolMassEstimator> {
        self.tool_mass.as_ref()
    }

    /// The settings.
    pub fn config(&self) -> &ControllerConfig {
        self.planner.config()
    }

    /// The controller's model of the machine.
    pub fn machine(&self) -> &MachineModel {
        self.planner.machine()
    }

    /// The supervisor (mode, status, thresholds).
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// The planner inside the supervisor.
    pub fn planner(&self) -> &P {
        &self.planner
    }

    /// The control mode of thesis section 3.5.
    pub fn mode(&self) -> ControlMode {
        self.planner.mode()
    }

    /// Switches the control mode (the reference stays where it is).
    pub fn set_mode(&mut self, mode: ControlMode) {
        self.planner.set_mode(mode);
    }

    /// Starts at `measurement`, with the planner's references, its null-space target (unless
    /// configured) and its integrals taken at `reference_lengths` \[m\] instead of the measured
    /// lengths. A simulation that knows the true start state uses it to keep a noise sample out
    /// of the controller's references; a machine calls [`Controller::reset`].
    ///
    /// # Errors
    /// As [`Controller::reset`].
    pub fn reset_at(
        &mut self,
        measurement: &Measurement,
        reference_lengths: &Vector4<f64>,
    ) -> Result<()> {
        self.started = false;
        self.output = ValveCommand::default();
        self.applied = [0.0; N];
        self.report = StepReport::stopped(0.0, [0.0; 3]);
        let measured = Vector4::from(measurement.lengths);
        for (i, l) in measured.iter().enumerate() {
            if !l.is_finite() {
                return Err(Error::invalid(
                    format!("measurement.lengths[{i}]"),
                    *l,
                    "a finite length to start from",
                ));
            }
        }
        self.planner.start(measurement, reference_lengths)?;
        // A latched emergency stop, or a latched repeated fault stop, survives a restart of
        // the controller (as the emergency stop: the operator's reset releases it).
        let latched =
            self.supervisor.operator_stop_latched() || self.supervisor.fault_stop_latched();
        let config = self.planner.config();
        self.supervisor = Supervisor::new(
            &config.supervisor,
            self.limits.clone(),
            config.control_interval_s,
        )?;
        if latched {
            self.supervisor.operator_stop();
        }
        self.estimator.reset(&measured);
        self.estimate = Estimate {
            lengths: measured,
            velocities: Vector4::zeros(),
        };
        if let Some(tool_mass) = &mut self.tool_mass {
            tool_mass.reset();
        }
        self.started = true;
        Ok(())
    }

    fn stopped_output(&mut self, t: f64, command: &OperatorCommand) -> &ValveCommand {
        self.output = ValveCommand {
            flows: [0.0; N],
            lock_work_lines: true,
        };
        self.report = StepReport::stopped(t, command.velocity);
        &self.output
    }
}

impl<P: Planner> Controller for Supervised<P> {
    fn reset(&mut self, measurement: &Measurement) -> Result<()> {
        let lengths = Vector4::from(measurement.lengths);
        self.reset_at(measurement, &lengths)
    }

    fn step(
        &mut self,
        t: f64,
        measurement: &Measurement,
        command: &OperatorCommand,
    ) -> &ValveCommand {
        if !self.started {
            return self.stopped_output(t, command);
        }
        let h = self.planner.config().control_interval_s;
        let measured = Vector4::from(measurement.lengths);
        let raw_command = Vector3::from(command.velocity);

        // 1-2. The supervisor's plausibility checks, a restart, and the estimator.
        let screened = self.supervisor.screen_with_pressures(
            t,
            &measured,
            &ChamberPressures::of(measurement),
            &self.estimate,
            &raw_command,
        );
        self.supervisor.screen_length_channels(
            t,
            &measured,
            measurement.redundant_lengths.as_ref(),
        );
        self.supervisor
            .screen_spools(t, measurement.spool_positions.as_ref());
        let mut resumed = screened.resumed;
        if resumed {
            // Restart after a safe stop: estimator and planner at the measured state.
            self.estimator.reset(&measured);
            if self.planner.restart(&measured).is_err() {
                self.supervisor.enter_stop(t, StopReason::RestartFailed);
                resumed = false;
            }
        }
        self.estimate = self.estimator.update(&screened.lengths, h).0;
        let balance = self.force_balance.as_ref().map(|b| {
            b.residuals(
                measurement,
                &self.estimate.lengths,
                &self.estimate.velocities,
            )
        });
        self.supervisor.screen_force_balance(t, balance.as_ref());
        let estimated_flows = self.planner.machine().areas.flow(&self.estimate.velocities);
        let tool_mass = self.tool_mass.as_mut().map(|estimator| {
            *estimator.update(
                measurement,
                &self.estimate.lengths,
                &self.estimate.velocities,
                h,
            )
        });

        // The virtual walls: a crossing stops the arm.
        if let Some(robot) = &self.wall_robot
            && !self.planner.config().worksite.walls.is_empty()
            && let Some((wall, depth_m)) = self.wall_check.check(
                &self.planner.config().worksite,
                robot,
                &self.estimate.lengths,
            )
        {
            self.supervisor
                .enter_stop(t, StopReason::WallCrossed { wall, depth_m });
        }

        // 3. The operator's command, screened: the link's own checks, then the values.
        let reading = self.supervisor.screen_link(t, command);
        let accepted = self.supervisor.accept_command(t, &reading);
        let stopped = self.supervisor.is_stopped();

        // 4. The planner (unless the supervisor holds the arm).
        let input = PlanInput {
            time: t,
            measurement,
            estimate: &self.estimate,
            estimated_flows: &estimated_flows,
            accepted,
            stopped,
            tool_mass_kg: tool_mass
                .filter(|_| self.tool_mass.as_ref().is_some_and(|e| e.settings().feed))
                .map(|e| e.mass_kg),
        };
        let mpc_start = Instant::now();
        let plan = self.planner.plan(&input, &mut self.applied);
        // 5. Last line of defence: nothing non-finite or out of limits reaches a valve (zero
        // flow during a safe stop).
        self.supervisor.guard_flows(t, &mut self.applied);
        let mpc_us = (mpc_start.elapsed().as_secs_f64() * 1e6 - plan.ik_us).max(0.0);
        self.planner.commit(&input, &self.applied);
        self.supervisor.finish_step(
            &StepOutcome {
                time: t,
                ik_reference: plan.reference,
                ik_solved: plan.ik_solved,
                mpc_solved: plan.mpc_solved,
                report: (!stopped).then_some(self.planner.constraint_report()),
                supply_pressure: measurement.supply_pressure,
                load_sense_pressure: measurement.load_sense_pressure,
            },
            &self.applied,
        );
        let e = &self.estimate;
        self.report = StepReport {
            time_s: t,
            resumed,
            estimated_lengths: e.lengths.into(),
            estimated_velocities: e.velocities.into(),
            estimated_flows: estimated_flows.into(),
            operator_command: command.velocity,
            accepted_command: plan.accepted.into(),
            velocity_reference: plan.velocity_reference.into(),
            flow_targets: plan.flow_target.into(),
            flow_references: self.applied,
            ik_solved: plan.ik_solved,
            ik_relaxed: plan.relaxed,
            mpc_solved: plan.mpc_solved,
            mpc_slack: plan.mpc_slack,
            supervisor: *self.supervisor.status(),
            ik_us: plan.ik_us,
            mpc_us,
            tool_mass_kg: tool_mass.map_or(f64::NAN, |e| e.mass_kg),
            tool_mass_along_m: tool_mass.and_then(|e| e.along_m).unwrap_or(f64::NAN),
        };
        self.output = ValveCommand {
            flows: self.applied,
            lock_work_lines: self.supervisor.status().mode == Mode::SafeStop,
        };
        &self.output
    }

    fn report(&self) -> &StepReport {
        &self.report
    }

    fn events(&self) -> &[Event] {
        self.supervisor.events()
    }

    fn desired_lengths(&self) -> [f64; N] {
        self.planner.desired_lengths()
    }

    fn set_solver_limits(
        &mut self,
        time_limit_s: Option<f64>,
        max_iterations: Option<u32>,
    ) -> Result<()> {
        self.planner.set_solver_limits(time_limit_s, max_iterations)
    }

    fn operator_stop(&mut self) {
        self.supervisor.operator_stop();
    }

    fn release_operator_stop(&mut self, command: &OperatorCommand) -> bool {
        self.supervisor
            .release_operator_stop(&Vector3::from(command.velocity))
    }

    fn operator_stop_latched(&self) -> bool {
        self.supervisor.operator_stop_latched()
    }
}
