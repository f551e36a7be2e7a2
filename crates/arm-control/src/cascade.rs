//! The cascade of thesis section 3.5 as a [`Planner`]: the CLIK-QP ([`ik_qp::IkController`],
//! eqs 3.27-3.32) integrates the operator's command and returns L_dot_ref with the length and
//! flow targets over the horizon; the MPC (`mpc-core`, eqs 3.57-3.77) tracks those targets from
//! the estimated state (projected onto the stroke) with the first-order model of eq 3.26
//! scheduled stage by stage on the flow direction; its first input, or its fallback, is the
//! command. [`CartesianController`] is this planner inside the shared supervisor
//! ([`Supervised`]).

use std::time::Instant;

use arm_kinematics::Robot;
use hydro_model::HydraulicParameters;
use ik_qp::{
    ConstraintReport, ControlMode, EXTRA_ROWS, ExtraRow, HorizonMode, IkConfig, IkController,
    TaskReference,
};
use nalgebra::Vector4;

use crate::config::{ControllerConfig, MAX_HORIZON};
use crate::error::Result;
use crate::machine::{MachineModel, N};
use crate::measurement::Measurement;
use crate::mpc_setup::CylinderMpc;
use crate::path::PathPlan;
use crate::shaping::Shaper;
use crate::supervised::{Plan, PlanInput, Planner, Supervised};
use crate::worksite::{Wall, tipping_row, wall_rows};

/// The cartesian controller of thesis section 3.5: the shared supervisor and estimator around
/// the CLIK-QP + MPC cascade. Built once ([`CartesianController::new`]), started at the
/// measured state ([`crate::Controller::reset`]), then one [`crate::Controller::step`] per
/// interval.
pub type CartesianController = Supervised<CascadePlanner>;

/// The CLIK-QP + MPC cascade (see the module docs).
#[derive(Debug)]
pub struct CascadePlanner {
    config: ControllerConfig,
    robot: Robot,
    machine: MachineModel,
    ik: IkController,
    desired: Vector4<f64>,
    mpc: CylinderMpc,
    /// The compiled path (`config.path` at the start pose) and the time along it \[s\] (it
    /// advances only while the arm runs).
    plan: Option<PathPlan>,
    path_time: f64,
    /// The horizon's references, N + 1 of them (allocated once).
    references: Vec<TaskReference>,
    /// The operator look-ahead: the shaping of the accepted command (`None`: unshaped).
    shaper: Option<Shaper>,
}

/// The IK settings the controller runs: the configured ones, sharing the MPC's pump budget
/// unless they give their own.
fn ik_config(config: &ControllerConfig) -> IkConfig {
    // A command that asks for more total flow than the pump gives is slowed down along its
    // direction by the IK, instead of being cut by the MPC's flow constraint in a way that bends
    // the path.
    let mut ik = config.ik.clone();
    if ik.limits.total_flow_max.is_none() {
        ik.limits.total_flow_max = Some(config.mpc.pump_flow_limit);
    }
    // A known future is only seen by the MPC if the IK is solved at every stage of the horizon.
    if config.path.is_some() || config.shaping.is_active(config.control_interval_s) {
        ik.horizon_mode = HorizonMode::Resolve;
    }
    ik
}

impl CascadePlanner {
    /// The cascade of `config` for the arm `robot` and the machine model `machine`, at the
    /// robot's home lengths. Allocates every buffer a step needs.
    ///
    /// # Errors
    /// IK or MPC settings outside their domain (the field named).
    pub fn new(config: ControllerConfig, robot: &Robot, machine: MachineModel) -> Result<Self> {
        let h = config.control_interval_s;
        let home = robot.home_lengths();
        let ik = IkController::new(ik_config(&config), machine.areas, robot, &home)?;
        let mpc = CylinderMpc::new(&config.mpc, &machine, h, config.sensors.length_std_m)?;
        debug_assert!(config.mpc.horizon <= MAX_HORIZON);
        Ok(Self {
            desired: *ik.desired_lengths(),
            robot: robot.clone(),
            machine,
            ik,
            mpc,
            plan: None,
            path_time: 0.0,
            references: vec![TaskReference::default(); config.mpc.horizon + 1],
            shaper: config
                .shaping
                .is_active(h)
                .then(|| Shaper::new(&config.shaping, h, config.mpc.horizon)),
            config,
        })
    }

    /// The IK (its last output holds the horizon targets).
    pub fn ik(&self) -> &IkController {
        &self.ik
    }

    /// The work-site rows of the IK at the estimated `lengths`: the tipping guard's (with the
    /// estimated payload where the estimator feeds it) and the walls'.
    fn set_worksite_rows(&mut self, lengths: &Vector4<f64>, payload: Option<f64>) {
        let worksite = &self.config.worksite;
        let mut rows = [ExtraRow::default(); EXTRA_ROWS];
        let mut count = 0;
        if let Some(guard) = &worksite.tipping_guard
            && let Some((row, _)) = tipping_row(
                guard,
                &self.robot,
                lengths,
                payload.unwrap_or(guard.payload_kg),
            )
        {
            rows[0] = row;
            count = 1;
        }
        count += wall_rows(worksite, &self.robot, lengths, &mut rows[count..]);
        self.ik.set_extra_rows(&rows[..count]);
    }
}

impl Planner for CascadePlanner {
    fn config(&self) -> &ControllerConfig {
        &self.config
    }

    fn machine(&self) -> &MachineModel {
        &self.machine
    }

    fn start(&mut self, _measurement: &Measurement, ik_lengths: &Vector4<f64>) -> Result<()> {
        self.ik = IkController::new(
            ik_config(&self.config),
            self.machine.areas,
            &self.robot,
            ik_lengths,
        )?;
        self.desired = *self.ik.desired_lengths();
        // A predefined path starts at the pose the IK starts at.
        self.plan = self
            .config
            .path
            .as_ref()
            .map(|path| PathPlan::new(path, self.ik.reference().position));
        self.path_time = 0.0;
        if let Some(shaper) = &mut self.shaper {
            shaper.reset();
        }
        self.mpc = CylinderMpc::new(
            &self.config.mpc,
            &self.machine,
            self.config.control_interval_s,
            self.config.sensors.length_std_m,
        )?;
        Ok(())
    }

    fn restart(&mut self, measured: &Vector4<f64>) -> Result<()> {
        // The look-ahead restarts at rest too.
        if let Some(shaper) = &mut self.shaper {
            shaper.reset();
        }
        self.ik.reset(&self.robot, measured)?;
        self.ik.set_desired_lengths(&self.desired)?;
        Ok(())
    }

    fn plan(&mut self, input: &PlanInput<'_>, flows: &mut [f64; N]) -> Plan {
        let h = self.config.control_interval_s;
        let stopped = input.stopped;
        let lengths = &input.estimate.lengths;
        let mut accepted = input.accepted;
        if let Some(payload) = input.tool_mass_kg {
            self.ik.set_payload(payload);
        }
        if self.config.worksite.constrains() && !stopped {
            self.set_worksite_rows(lengths, input.tool_mass_kg);
        }
        let ik_start = Instant::now();
        let ik_solved = if stopped {
            true
        } else if let Some(plan) = &self.plan {
            // A predefined path: its true references over the horizon; what the operator's
            // path is scored against is the path's motion over this interval.
            for (k, reference) in self.references.iter_mut().enumerate() {
                let (position, velocity) = plan.sample(self.path_time + k as f64 * h);
                *reference = TaskReference { position, velocity };
            }
            let (now, _) = plan.sample(self.path_time);
            let (next, _) = plan.sample(self.path_time + h);
            accepted = (next - now) / h;
            self.path_time += h;
            self.ik
                .step_tracking(&self.robot, &self.references, lengths)
                .is_ok()
        } else if let Some(shaper) = &mut self.shaper {
            // The operator look-ahead: the shaped command now and its future over the horizon
            // (the accepted, unshaped command stays what the run is scored against).
            shaper.push(&accepted);
            self.ik
                .step_with_future(&self.robot, shaper.horizon(), lengths)
                .is_ok()
        } else {
            self.ik.step(&self.robot, &accepted, lengths).is_ok()
        };
        let ik_us = ik_start.elapsed().as_secs_f64() * 1e6;
        let ik_out = self.ik.output();
        let (velocity_reference, flow_target) = if stopped {
            (Vector4::zeros(), Vector4::zeros())
        } else {
            (ik_out.cylinder_velocity, ik_out.flow_targets[0])
        };
        let (mpc_solved, mpc_slack) = if stopped {
            (true, 0.0)
        } else {
            self.mpc
                .solve(ik_out, lengths, input.estimated_flows, flows)
        };
        Plan {
            reference: ik_out.reference.position,
            accepted,
            ik_solved,
            mpc_solved,
            mpc_slack,
            relaxed: !stopped && ik_out.report.any_relaxed(),
            velocity_reference,
            flow_target,
            ik_us,
        }
    }

    fn constraint_report(&self) -> &ConstraintReport {
        &self.ik.output().report
    }

    fn commit(&mut self, _input: &PlanInput<'_>, _applied: &[f64; N]) {}

    fn desired_lengths(&self) -> [f64; N] {
        self.desired.into()
    }

    fn mode(&self) -> ControlMode {
        self.ik.mode()
    }

    fn set_mode(&mut self, mode: ControlMode) {
        self.ik.set_mode(mode);
    }

    fn set_solver_limits(
        &mut self,
        time_limit_s: Option<f64>,
        max_iterations: Option<u32>,
    ) -> Result<()> {
        self.mpc.set_solver_limits(time_limit_s, max_iterations)
    }

    fn set_walls(&mut self, walls: Vec<Wall>) {
        self.config.worksite.walls = walls;
        if !self.config.worksite.constrains() {
            // No row left: the thesis's QP again (plan sets rows only while some are due).
            self.ik.set_extra_rows(&[]);
        }
    }
}

impl Supervised<CascadePlanner> {
    /// The controller of `config` for the arm `robot` with the hydraulics `hydraulics` (the
    /// nominal parameters of its four actuators: the first-order models and valve limits come
    /// from them). Allocates every buffer a step needs. Start it with [`crate::Controller::reset`].
    ///
    /// # Errors
    /// Settings outside their domain (the error names the field), or a robot and hydraulics
    /// that do not describe one machine.
    pub fn new(
        config: ControllerConfig,
        robot: &Robot,
        hydraulics: &HydraulicParameters,
    ) -> Result<Self> {
        config.validate()?;
        let machine = MachineModel::new(robot, hydraulics, &config.mpc)?;
        let home = robot.home_lengths();
        Self::with_planner(CascadePlanner::new(config, robot, machine)?, home)?.with_worksite(robot)
    }

    /// The IK (its last output holds the horizon targets).
    pub fn ik(&self) -> &IkController {
        self.planner().ik()
    }
}
