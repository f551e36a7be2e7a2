//! The unified task-space MPC: reference generation and reference tracking solved
//! by one MPC, the thesis's open question of section 5 ("Can the reference tracking and
//! reference generation problems be combined and solved by one MPC?").
//!
//! [`UnifiedController`] replaces the CLIK-QP (eqs 3.27-3.32) and the cylinder MPC
//! (eqs 3.57-3.77) of [`crate::CartesianController`] by one QP per control step over the
//! cylinder states of the first-order model (eq 3.26, area scheduled on the flow direction,
//! eq 3.24), whose cost is the tool's task-space tracking error over the horizon:
//!
//! ```text
//! min  sum_{k=1}^{N} (y_k - r_k)' W_task (y_k - r_k) + (L_k - L_d)' W_sec (L_k - L_d) + w_q |Q_k|^2
//!    + sum_{k=0}^{N-1} u_k' R u_k + (u_k - u_{k-1})' S (u_k - u_{k-1}) + slack penalties
//! s.t. the cylinder model, y_k = FK(L_bar_k) + J_bar(L_bar_k) (L_k - L_bar_k)   (eq 3.48)
//!      L_min + margin <= L_k <= L_max - margin,  flow and cylinder-velocity box on Q_k (soft)
//!      cartesian box on y_k (soft),  valve box on u_k,  sum_i |u_k,i| <= Q_p,max   (hard)
//! ```
//!
//! with `r_k = x_ref + k h x_dot_cmd` (the operator's command integrated over the horizon, the
//! reference kept in the cartesian box and on the IK's leash of the measured pose), or on a
//! predefined path ([`crate::path`]) the path's own future, `r_k = path(t + k h)`. The forward
//! kinematics is nonlinear in the lengths, so the QP is a real-time iteration (one QP per step,
//! no SQP loop): every stage's kinematics is linearised around the previous step's prediction,
//! shifted by one stage and moved by the difference between the estimate and what was
//! predicted for now; the flow pattern of each stage's cylinder model comes from the same
//! prediction. `mpc-core` solves it unchanged: the linearised pose and a constant state are
//! states of the augmented model ([`model`]), so the time-varying stage structure it already
//! has carries the output cost, its affine offset and the cartesian box.
//!
//! Integral action is a disturbance model: each cylinder's velocity is `(Q + w) / A_c` with a
//! constant flow offset `w` (gravity-driven leakage, a valve's bias, model error), estimated from
//! the one-step prediction error of the lengths and used in the prediction, so the MPC plans the
//! flow that cancels it and a constant bias leaves no steady error.
//!
//! The safety is the cascade's, written once: [`UnifiedPlanner`] runs inside the same
//! [`Supervised`] wrapper (the supervisor screens every sample, bridges, stops and restarts;
//! the flow guard makes every command finite and admissible), and the MPC's fallback (zero
//! flow) goes out when a solve fails.

pub mod config;
pub mod model;
pub mod selected;

use std::time::Instant;

use arm_kinematics::Robot;
use hydro_model::HydraulicParameters;
use ik_qp::{Binding, ConstraintReport, ControlMode, CylinderKinematics, LimitKind};
use mpc_core::nalgebra::DMatrix;
use mpc_core::{INFINITE_BOUND, Limits, Mpc, MpcConfig, SlackPenalty, Weight};
use nalgebra::{Vector3, Vector4};

pub use config::{ControllerKind, UnifiedSettings};
pub use model::{Linearisation, NX, ONE, POSE, TaskModel};
pub use selected::SelectedController;

use crate::config::ControllerConfig;
#[cfg(doc)]
use crate::controller::Controller;
use crate::error::{Error, Result};
use crate::estimator::Estimate;
use crate::machine::{MachineModel, N};
use crate::measurement::Measurement;
use crate::path::PathPlan;
use crate::supervised::{Plan, PlanInput, Planner, Supervised};

/// Distance from an end stop within which a cylinder's flow-disturbance estimate is frozen
/// \[m\]: against the stop the model's prediction error is the stop's force, not a bias.
const STOP_ZONE: f64 = 0.003;

/// Slack of the plan above which the step reports a soft limit as given (state units).
const RELAXED_SLACK: f64 = 1e-9;

/// The `mpc-core` configuration of the unified MPC (the state layout of [`model`]).
pub fn mpc_config(
    config: &ControllerConfig,
    settings: &UnifiedSettings,
    machine: &MachineModel,
) -> MpcConfig {
    let mpc = &config.mpc;
    let limits = &config.ik.limits;
    let margin = limits.stroke_margin;
    let mut lower = vec![-INFINITE_BOUND; NX];
    let mut upper = vec![INFINITE_BOUND; NX];
    let mut weight = vec![0.0; NX];
    let null_space = &config.ik.null_space;
    for i in 0..N {
        lower[i] = machine.stroke_min[i] + margin;
        upper[i] = machine.stroke_max[i] - margin;
        let v = limits.cylinder_velocity_max[i];
        let model = &machine.models[i];
        lower[N + i] = machine.flow_lower[i].max(-model.cap_area * model.area_ratio * v);
        upper[N + i] = machine.flow_upper[i].min(model.cap_area * v);
        if null_space.enabled {
            weight[i] = settings.secondary_weight * null_space.weights[i];
        }
        weight[N + i] = settings.flow_weight;
    }
    lower[POSE..ONE].copy_from_slice(&limits.cartesian_min);
    upper[POSE..ONE].copy_from_slice(&limits.cartesian_max);
    weight[POSE..ONE].copy_from_slice(&settings.task_weight);
    let mut scale = vec![1.0; NX];
    for i in 0..ONE {
        scale[i] = lower[i].abs().max(upper[i].abs());
    }
    MpcConfig {
        horizon: mpc.horizon,
        state_weight: Weight::Diagonal(weight),
        terminal_weight: None,
        input_weight: Weight::Scalar(mpc.input_weight),
        input_rate_weight: Weight::Scalar(mpc.rate_weight),
        state_limits: Some(Limits::new(lower, upper)),
        input_limits: Some(Limits::new(
            machine.flow_lower.to_vec(),
            machine.flow_upper.to_vec(),
        )),
        total_input_limit: Some(mpc.pump_flow_limit),
        state_slack: SlackPenalty {
            quadratic: Some(Weight::Scalar(mpc.slack_weight)),
            ..SlackPenalty::default()
        },
        state_scale: Some(scale),
        ..MpcConfig::new(NX, N)
    }
}

/// The unified task-space MPC controller (see the module docs): the shared supervisor and
/// estimator around the [`UnifiedPlanner`], over any kinematics `K` (the arm's [`Robot`] on a
/// machine; a stand-in in tests). Built once ([`UnifiedController::new`]), started at the
/// measured state ([`Controller::reset`]), then one [`Controller::step`] per interval; a step
/// allocates nothing.
pub type UnifiedController<K = Robot> = Supervised<UnifiedPlanner<K>>;

/// What a plan leaves for [`Planner::commit`], after the flow guard.
#[derive(Debug, Clone, Copy)]
struct Pending {
    first_pattern: usize,
    lengths: Vector4<f64>,
    flows: Vector4<f64>,
    kinematics_ok: bool,
    stopped: bool,
    position: Vector3<f64>,
    velocity: Vector3<f64>,
}

/// The unified task-space MPC as a [`Planner`] (see the module docs).
#[derive(Debug)]
pub struct UnifiedPlanner<K: CylinderKinematics = Robot> {
    config: ControllerConfig,
    settings: UnifiedSettings,
    kinematics: K,
    machine: MachineModel,
    model: TaskModel,
    mpc: Mpc,
    next_input: [f64; N],
    constraint_report: ConstraintReport,
    /// The integrated task reference x_ref \[m, m, rad\].
    reference: Vector3<f64>,
    desired: Vector4<f64>,
    /// The estimated flow offset w of each cylinder \[m^3/s\].
    disturbance: Vector4<f64>,
    /// The lengths the model predicted for the next sample, if it did.
    predicted: Option<Vector4<f64>>,
    /// Whether the MPC's last plan is the previous step's (to shift).
    plan_valid: bool,
    /// The model's valve flows now \[m^3/s\] (the Q of the start state).
    valve_flows: Vector4<f64>,
    stage_a: DMatrix<f64>,
    stage_b: DMatrix<f64>,
    targets: Vec<f64>,
    x0: Vec<f64>,
    bar_lengths: Vec<Vector4<f64>>,
    bar_flows: Vec<Vector4<f64>>,
    /// The last QP's solver iterations (0 when no QP ran).
    qp_iterations: u32,
    pending: Pending,
    /// The task reference of every stage of the horizon, `r_1 .. r_N`.
    future: Vec<Vector3<f64>>,
    /// A predefined path ([`crate::path`]), compiled at the pose the controller starts at: the
    /// stages' references are then the path's own future, not the command extrapolated.
    path_plan: Option<PathPlan>,
    /// Time along the predefined path \[s\] (it advances while the arm is not stopped).
    path_time: f64,
}

impl Supervised<UnifiedPlanner<Robot>> {
    /// The unified controller of `config` and `settings` for the arm `robot` with the
    /// hydraulics `hydraulics` (nominal: the first-order models and valve limits come from them).
    ///
    /// # Errors
    /// Settings outside their domain (the error names the field), or a robot and hydraulics
    /// that do not describe one machine.
    pub fn new(
        config: ControllerConfig,
        settings: UnifiedSettings,
        robot: &Robot,
        hydraulics: &HydraulicParameters,
    ) -> Result<Self> {
        config.validate()?;
        let machine = MachineModel::new(robot, hydraulics, &config.mpc)?;
        Self::with_kinematics(config, settings, machine, robot.clone())?.with_worksite(robot)
    }
}

impl<K: CylinderKinematics> Supervised<UnifiedPlanner<K>> {
    /// The unified controller over the kinematics `kinematics` and the machine model
    /// `machine` (whose strokes must be the kinematics'), at the kinematics' home: the lengths
    /// halfway along every stroke until [`Controller::reset`].
    ///
    /// # Errors
    /// As [`UnifiedController::new`].
    pub fn with_kinematics(
        config: ControllerConfig,
        settings: UnifiedSettings,
        machine: MachineModel,
        kinematics: K,
    ) -> Result<Self> {
        let middle = (machine.stroke_min + machine.stroke_max) * 0.5;
        let planner = UnifiedPlanner::new(config, settings, machine, kinematics)?;
        Self::with_planner(planner, middle)
    }

    /// The unified controller's own settings.
    pub fn settings(&self) -> &UnifiedSettings {
        &self.planner().settings
    }

    /// The MPC (its last plan: [`Mpc::last_solution`], states in the layout of [`model`]).
    pub fn mpc(&self) -> &Mpc {
        &self.planner().mpc
    }

    /// The estimated flow offset of each cylinder \[m^3/s\] (the integral action).
    pub fn disturbance(&self) -> &Vector4<f64> {
        &self.planner().disturbance
    }

    /// The solver iterations of the last step's QP (0 when none ran: stopped, or the data
    /// refused); for the time-per-step analysis (docs/unified-mpc.md).
    pub fn qp_iterations(&self) -> u32 {
        self.planner().qp_iterations
    }

    /// The integrated task reference x_ref for the next step \[m, m, rad\].
    pub fn reference(&self) -> &Vector3<f64> {
        &self.planner().reference
    }
}

impl<K: CylinderKinematics> UnifiedPlanner<K> {
    /// The unified MPC of `config` and `settings` over the kinematics `kinematics` and the
    /// machine model `machine` (whose strokes must be the kinematics'), at the lengths halfway
    /// along every stroke until [`Planner::start`].
    ///
    /// # Errors
    /// Settings outside their domain (the field named), or kinematics whose strokes are not
    /// the machine's.
    pub fn new(
        config: ControllerConfig,
        settings: UnifiedSettings,
        machine: MachineModel,
        kinematics: K,
    ) -> Result<Self> {
        config.validate()?;
        settings.validate()?;
        let h = config.control_interval_s;
        let horizon = config.mpc.horizon;
        let (kmin, kmax) = (kinematics.cylinder_min(), kinematics.cylinder_max());
        for i in 0..N {
            if (kmin[i] - machine.stroke_min[i]).abs() > 1e-9
                || (kmax[i] - machine.stroke_max[i]).abs() > 1e-9
            {
                return Err(Error::Machine(format!(
                    "cylinder {}: the kinematics' stroke [{}, {}] m is not the machine's [{}, {}] m",
                    i + 1,
                    kmin[i],
                    kmax[i],
                    machine.stroke_min[i],
                    machine.stroke_max[i]
                )));
            }
        }
        let mpc = Mpc::new(
            mpc_config(&config, &settings, &machine),
            config.mpc.solver.clone(),
        )?;
        let model = TaskModel::new(&machine, h)?;
        let middle = (machine.stroke_min + machine.stroke_max) * 0.5;
        Ok(Self {
            settings,
            kinematics,
            model,
            mpc,
            next_input: [0.0; N],
            constraint_report: ConstraintReport::default(),
            reference: Vector3::zeros(),
            desired: middle,
            disturbance: Vector4::zeros(),
            predicted: None,
            plan_valid: false,
            valve_flows: Vector4::zeros(),
            stage_a: DMatrix::zeros(NX, NX),
            stage_b: DMatrix::zeros(NX, N),
            targets: vec![0.0; NX * horizon],
            x0: vec![0.0; NX],
            bar_lengths: vec![middle; horizon + 1],
            bar_flows: vec![Vector4::zeros(); horizon + 1],
            qp_iterations: 0,
            pending: Pending {
                first_pattern: 0,
                lengths: middle,
                flows: Vector4::zeros(),
                kinematics_ok: false,
                stopped: true,
                position: Vector3::zeros(),
                velocity: Vector3::zeros(),
            },
            future: vec![Vector3::zeros(); horizon],
            path_plan: None,
            path_time: 0.0,
            machine,
            config,
        })
    }

    /// The unified controller's own settings.
    pub fn settings(&self) -> &UnifiedSettings {
        &self.settings
    }

    /// The start state: the estimated lengths projected onto the stroke, and the valve flows of
    /// the model's own valve (the flows are not measured: the model's valve lag driven by the
    /// commands sent carries them without the noise of a differentiated length, and the
    /// disturbance w takes up what it misses), a flow into an end stop set to zero there.
    ///
    /// A length inside the stroke margin (between an end stop and the box the plan keeps to,
    /// `limits.stroke_margin`) starts the plan on the box's edge, as the cascade's IK bounds a
    /// cylinder there by its own length: no plan further towards the stop, and no push out of
    /// the band either, so a cylinder resting on its stop (a parked machine) stays there with
    /// the sticks neutral instead of being driven a margin off it through the task error.
    /// The third value is the lengths as they are (on the stroke, not on the box): the planner
    /// moves the task references by the difference of the two poses, so the plan holds the tool
    /// where it is.
    ///
    /// Open loop ([`UnifiedSettings::open_loop`]): the lengths are the model's prediction for
    /// this step, while there is one (the measured lengths at the start and after a stop).
    fn start_state(&self, estimate: &Estimate) -> (Vector4<f64>, Vector4<f64>, Vector4<f64>) {
        let mut flows = self.valve_flows;
        let mut lengths = match (self.settings.open_loop, self.predicted) {
            (true, Some(predicted)) => predicted,
            _ => estimate.lengths,
        };
        let margin = self.config.ik.limits.stroke_margin;
        let mut band = lengths;
        for i in 0..N {
            let (min, max) = (self.machine.stroke_min[i], self.machine.stroke_max[i]);
            lengths[i] = lengths[i].clamp(min, max);
            if (lengths[i] <= min && flows[i] < 0.0) || (lengths[i] >= max && flows[i] > 0.0) {
                flows[i] = 0.0;
            }
            band[i] = lengths[i].clamp(min + margin, max - margin);
        }
        (band, flows, lengths)
    }

    /// The integral action: the flow offset moves by a fraction of the one-step prediction
    /// error (frozen near an end stop and bounded).
    fn update_disturbance(&mut self, lengths: &Vector4<f64>) {
        let Some(predicted) = self.predicted else {
            return;
        };
        let h = self.config.control_interval_s;
        let gain = self.settings.disturbance_gain;
        for i in 0..N {
            let (min, max) = (self.machine.stroke_min[i], self.machine.stroke_max[i]);
            if lengths[i] < min + STOP_ZONE || lengths[i] > max - STOP_ZONE {
                continue;
            }
            let error = lengths[i] - predicted[i];
            let model = &self.machine.models[i];
            let area = if error >= 0.0 {
                model.cap_area
            } else {
                model.cap_area * model.area_ratio
            };
            let bound = self.settings.disturbance_limit * self.machine.flow_upper[i];
            self.disturbance[i] =
                (self.disturbance[i] + gain * area * error / h).clamp(-bound, bound);
        }
    }

    /// The linearisation trajectory: the last plan shifted by one stage and moved by the
    /// difference between the start state and what the plan predicted for now; the start state
    /// held over the horizon when there is no plan.
    fn linearisation_trajectory(&mut self, lengths: &Vector4<f64>, flows: &Vector4<f64>) {
        let horizon = self.config.mpc.horizon;
        self.bar_lengths[0] = *lengths;
        self.bar_flows[0] = *flows;
        if self.plan_valid {
            let plan = self.mpc.last_solution();
            let predicted_now = Vector4::from_fn(|i, _| plan.state(1)[i]);
            let shift = lengths - predicted_now;
            for k in 1..=horizon {
                let state = plan.state((k + 1).min(horizon));
                self.bar_lengths[k] = Vector4::from_fn(|i, _| state[i]) + shift;
                self.bar_flows[k] = Vector4::from_fn(|i, _| state[N + i]);
            }
        } else {
            for k in 1..=horizon {
                self.bar_lengths[k] = *lengths;
                self.bar_flows[k] = *flows;
            }
        }
        for bar in &mut self.bar_lengths {
            for i in 0..N {
                bar[i] = bar[i].clamp(self.machine.stroke_min[i], self.machine.stroke_max[i]);
            }
        }
    }

    /// Models, references and start state of one QP, every stage's task reference moved by
    /// `offset` (the plan's start pose less the true one, see [`Self::start_state`]). Returns the
    /// pattern of the first stage.
    fn set_data(
        &mut self,
        start: &Linearisation,
        flows: &Vector4<f64>,
        position: &Vector3<f64>,
        velocity: &Vector3<f64>,
        offset: &Vector3<f64>,
    ) -> Result<usize, mpc_core::Error> {
        let horizon = self.config.mpc.horizon;
        let h = self.config.control_interval_s;
        let limits = &self.config.ik.limits;
        let pitch_free = self.config.ik.mode == ControlMode::LinearPitchFree;
        if self.path_plan.is_none() {
            // The operator's command integrated over the horizon.
            for (k, future) in self.future.iter_mut().enumerate() {
                for j in 0..3 {
                    future[j] = position[j] + (k + 1) as f64 * h * velocity[j];
                }
            }
        }
        let mut first_pattern = 0;
        for k in 0..horizon {
            let at =
                Linearisation::at(&self.kinematics, &self.bar_lengths[k + 1]).unwrap_or(*start);
            let pattern = TaskModel::pattern(&self.bar_flows[k + 1]);
            if k == 0 {
                first_pattern = pattern;
            }
            self.model.write_stage(
                pattern,
                &self.disturbance,
                &at,
                &mut self.stage_a,
                &mut self.stage_b,
            );
            self.mpc.set_stage_model(k, &self.stage_a, &self.stage_b)?;
            let row = &mut self.targets[k * NX..(k + 1) * NX];
            row[..N].copy_from_slice(self.desired.as_slice());
            row[N..POSE].fill(0.0);
            for j in 0..3 {
                let target = self.future[k][j] + offset[j];
                row[POSE + j] = target.clamp(limits.cartesian_min[j], limits.cartesian_max[j]);
            }
            if pitch_free {
                row[POSE + 2] = at.pose[2];
            }
            row[ONE] = 1.0;
        }
        self.mpc.set_reference_trajectory(&self.targets)?;
        self.x0[..N].copy_from_slice(start.lengths.as_slice());
        self.x0[N..POSE].copy_from_slice(flows.as_slice());
        self.x0[POSE..ONE].copy_from_slice(start.pose.as_slice());
        self.x0[ONE] = 1.0;
        Ok(first_pattern)
    }

    /// Which limits the plan holds the first stage at, in the IK's terms (for the supervisor's
    /// limit events).
    fn plan_report(&mut self) {
        let plan = self.mpc.last_solution();
        let state = plan.state(1);
        let limits = &self.config.ik.limits;
        let tolerance = 1e-4;
        let mut report = ConstraintReport::default();
        for j in 0..3 {
            let y = state[POSE + j];
            report.task[j] = if y >= limits.cartesian_max[j] - tolerance {
                Binding::Upper(LimitKind::Position)
            } else if y <= limits.cartesian_min[j] + tolerance {
                Binding::Lower(LimitKind::Position)
            } else {
                Binding::Free
            };
        }
        let margin = limits.stroke_margin;
        for i in 0..N {
            let l = state[i];
            report.cylinders[i] = if l >= self.machine.stroke_max[i] - margin - tolerance {
                Binding::Upper(LimitKind::Position)
            } else if l <= self.machine.stroke_min[i] + margin + tolerance {
                Binding::Lower(LimitKind::Position)
            } else {
                Binding::Free
            };
        }
        self.constraint_report = report;
    }
}

impl<K: CylinderKinematics> Planner for UnifiedPlanner<K> {
    fn config(&self) -> &ControllerConfig {
        &self.config
    }

    fn machine(&self) -> &MachineModel {
        &self.machine
    }

    fn start(&mut self, measurement: &Measurement, reference_lengths: &Vector4<f64>) -> Result<()> {
        let measured = Vector4::from(measurement.lengths);
        for (i, l) in measured.iter().chain(reference_lengths.iter()).enumerate() {
            if !l.is_finite() {
                let field = if i < N {
                    format!("measurement.lengths[{i}]")
                } else {
                    format!("reference_lengths[{}]", i - N)
                };
                return Err(Error::invalid(field, *l, "a finite length to start from"));
            }
        }
        let (pose, _) = self.kinematics.pose_and_jacobian(reference_lengths)?;
        self.reference = pose;
        // A predefined path starts at the pose the controller starts at.
        self.path_plan = self
            .config
            .path
            .as_ref()
            .map(|path| PathPlan::new(path, pose));
        self.path_time = 0.0;
        self.desired = match self.config.ik.null_space.desired_lengths {
            Some(desired) => Vector4::from(desired),
            None => *reference_lengths,
        };
        self.mpc = Mpc::new(
            mpc_config(&self.config, &self.settings, &self.machine),
            self.config.mpc.solver.clone(),
        )?;
        self.disturbance = Vector4::zeros();
        self.predicted = None;
        self.plan_valid = false;
        self.valve_flows = Vector4::zeros();
        Ok(())
    }

    fn restart(&mut self, measured: &Vector4<f64>) -> Result<()> {
        // Restart after a safe stop: reference and prediction at the measured state.
        self.plan_valid = false;
        self.predicted = None;
        let (pose, _) = self.kinematics.pose_and_jacobian(measured)?;
        self.reference = pose;
        Ok(())
    }

    fn plan(&mut self, input: &PlanInput<'_>, flows: &mut [f64; N]) -> Plan {
        let stopped = input.stopped;
        let mut accepted = input.accepted;
        // The task reference and the linearisation along the shifted prediction.
        let lin_start = Instant::now();
        let (lengths, _, _) = self.start_state(input.estimate);
        if stopped {
            self.predicted = None;
            self.plan_valid = false;
        } else {
            self.update_disturbance(&lengths);
        }
        let (lengths, start_flows, true_lengths) = self.start_state(input.estimate);
        let start = Linearisation::at(&self.kinematics, &lengths);
        // The pose of the plan's start (a length in the stroke margin on the box's edge) less
        // the pose of the lengths as they are: the task references move by it.
        let offset = match &start {
            Ok(start) if true_lengths != lengths => self
                .kinematics
                .pose_and_jacobian(&true_lengths)
                .map_or(Vector3::zeros(), |(pose, _)| start.pose - pose),
            _ => Vector3::zeros(),
        };
        let limits = &self.config.ik.limits;
        let leash = &self.config.ik.reference.leash;
        let mut position = self.reference;
        let mut velocity = Vector3::zeros();
        if let Ok(start) = &start {
            let pose = start.pose - offset;
            if self.config.ik.mode == ControlMode::LinearPitchFree {
                position[2] = pose[2];
            }
            for j in 0..3 {
                if self.config.ik.reference.clamp_to_box {
                    position[j] =
                        position[j].clamp(limits.cartesian_min[j], limits.cartesian_max[j]);
                }
                position[j] = position[j].clamp(pose[j] - leash[j], pose[j] + leash[j]);
            }
            velocity = self.config.ik.mode.command_to_base(&accepted, position[2]);
        }
        if let (Some(plan), false) = (&self.path_plan, stopped) {
            // A predefined path: the reference now and over the horizon is the path's own;
            // what the run is scored against is the path's motion over this interval.
            let h = self.config.control_interval_s;
            let (now, now_velocity) = plan.sample(self.path_time);
            let (next, _) = plan.sample(self.path_time + h);
            for (k, future) in self.future.iter_mut().enumerate() {
                *future = plan.sample(self.path_time + (k + 1) as f64 * h).0;
            }
            position = now;
            velocity = now_velocity;
            accepted = (next - now) / h;
            self.path_time += h;
        }
        let kinematics_ok = start.is_ok();
        let lin_us = lin_start.elapsed().as_secs_f64() * 1e6;

        // The QP.
        let mut first_pattern = 0;
        self.qp_iterations = 0;
        let (mpc_solved, mpc_slack) = match (&start, stopped) {
            (_, true) => (true, 0.0),
            (Ok(start), false) => {
                self.linearisation_trajectory(&start.lengths, &start_flows);
                match self.set_data(start, &start_flows, &position, &velocity, &offset) {
                    Ok(pattern) => {
                        first_pattern = pattern;
                        let info = self.mpc.solve_into(&self.x0, flows, &mut self.next_input);
                        *flows = self.next_input;
                        self.qp_iterations = info.iterations;
                        (info.error.is_none(), info.max_slack)
                    }
                    Err(_) => {
                        let fallback = self.mpc.fallback_input(flows);
                        flows.copy_from_slice(fallback);
                        (false, 0.0)
                    }
                }
            }
            (Err(_), false) => {
                let fallback = self.mpc.fallback_input(flows);
                flows.copy_from_slice(fallback);
                (false, 0.0)
            }
        };
        self.plan_valid = mpc_solved && !stopped;
        if self.plan_valid {
            self.plan_report();
        } else {
            self.constraint_report = ConstraintReport::default();
        }
        let h = self.config.control_interval_s;
        let (velocity_reference, flow_target) = if self.plan_valid {
            let state = self.mpc.last_solution().state(1);
            (
                Vector4::from_fn(|i, _| (state[i] - lengths[i]) / h),
                Vector4::from_fn(|i, _| state[N + i]),
            )
        } else {
            (Vector4::zeros(), Vector4::zeros())
        };
        self.pending = Pending {
            first_pattern,
            lengths,
            flows: start_flows,
            kinematics_ok,
            stopped,
            position,
            velocity,
        };
        Plan {
            reference: position,
            accepted,
            ik_solved: stopped || kinematics_ok,
            mpc_solved,
            mpc_slack,
            // A soft limit of the plan (stroke, flow, cartesian box) gave: the unified
            // counterpart of a relaxed IK row. Rounding-sized slacks do not count.
            relaxed: !stopped && mpc_slack > RELAXED_SLACK,
            velocity_reference,
            flow_target,
            ik_us: lin_us,
        }
    }

    fn constraint_report(&self) -> &ConstraintReport {
        &self.constraint_report
    }

    fn commit(&mut self, _input: &PlanInput<'_>, applied: &[f64; N]) {
        let p = self.pending;
        self.predicted = (!p.stopped && p.kinematics_ok).then(|| {
            self.model.predict_lengths(
                p.first_pattern,
                &p.lengths,
                &p.flows,
                applied,
                &self.disturbance,
            )
        });
        self.valve_flows = self.model.predict_flows(&p.flows, applied);
        if !p.stopped {
            self.reference = p.position + p.velocity * self.config.control_interval_s;
        }
    }

    fn desired_lengths(&self) -> [f64; N] {
        self.desired.into()
    }

    /// The control mode (thesis section 3.5): how the operator's command maps to the task
    /// reference (pitch held, pitch free, or the command in the tool frame).
    fn mode(&self) -> ControlMode {
        self.config.ik.mode
    }

    /// Switches the control mode from the next step on (the task reference stays where it is).
    fn set_mode(&mut self, mode: ControlMode) {
        self.config.ik.mode = mode;
    }

    fn set_solver_limits(
        &mut self,
        time_limit_s: Option<f64>,
        max_iterations: Option<u32>,
    ) -> Result<()> {
        let settings = &self.config.mpc.solver;
        self.mpc
            .set_time_limit(time_limit_s.or(settings.time_limit))?;
        self.mpc
            .set_max_iterations(max_iterations.unwrap_or(settings.max_iterations))?;
        self.mpc.forget_previous_solution();
        self.plan_valid = false;
        Ok(())
    }

    fn set_walls(&mut self, walls: Vec<crate::worksite::Wall>) {
        // No wall rows in the unified MPC's QP yet: the walls reach the supervisor's check.
        self.config.worksite.walls = walls;
    }
}
