//! The MPC of thesis section 3.4 for the four cylinders: the `mpc-core` problem built from
//! [`MpcSettings`], the first-order models of eq 3.26 discretised once for every pattern of flow
//! directions (area scheduling, eq 3.24), the start state projected onto what a cylinder can
//! do, and the fallback when a solve fails.

use ik_qp::IkStep;
use mpc_core::nalgebra::DMatrix;
use mpc_core::{Limits, Mpc, MpcConfig, SlackPenalty, SolverSettings, Weight};
use nalgebra::Vector4;

use crate::config::MpcSettings;
use crate::error::{Error, Result};
use crate::machine::{MachineModel, N};

/// The discrete first-order models of the four cylinders for every pattern of flow signs
/// (bit i set: cylinder i retracts, area A_C2), discretised once (eqs 2.63-2.65).
/// Shared by the cascade's MPC set-up and the unified MPC's task model.
#[derive(Debug, Clone)]
pub(crate) struct ScheduledModels {
    /// A of each pattern.
    pub(crate) a: Vec<DMatrix<f64>>,
    /// B of each pattern.
    pub(crate) b: Vec<DMatrix<f64>>,
}

impl ScheduledModels {
    /// The 16 discretised models of `machine` at control interval `h` \[s\].
    pub(crate) fn new(machine: &MachineModel, h: f64) -> Result<Self> {
        let mut a = Vec::with_capacity(1 << N);
        let mut b = Vec::with_capacity(1 << N);
        let mut a_c = DMatrix::zeros(2 * N, 2 * N);
        let mut b_c = DMatrix::zeros(2 * N, N);
        for pattern in 0..(1usize << N) {
            let flows: [f64; N] =
                std::array::from_fn(|i| if pattern & (1 << i) != 0 { -1.0 } else { 1.0 });
            hydro_model::write_block_diagonal(&machine.models, &flows, &mut a_c, &mut b_c)?;
            let (ad, bd) = mpc_core::discretize_zoh(&a_c, &b_c, h)?;
            a.push(ad);
            b.push(bd);
        }
        Ok(Self { a, b })
    }

    /// The pattern of flow signs (bit i set: cylinder i retracts).
    pub(crate) fn pattern(flows: &Vector4<f64>) -> usize {
        (0..N)
            .filter(|&i| flows[i] < 0.0)
            .fold(0, |p, i| p | (1 << i))
    }
}

/// The `mpc-core` configuration of the cylinder MPC: state (L_1..4, Q_1..4), input the four
/// flow references; Q = diag(length weight x4, flow weight x4), R, S, soft stroke and flow box
/// (Lambda), hard valve box, pump limit on the sum of |u| (eqs 3.57-3.77).
pub fn mpc_config(settings: &MpcSettings, machine: &MachineModel) -> MpcConfig {
    let mut lower = vec![0.0; 2 * N];
    let mut upper = vec![0.0; 2 * N];
    for i in 0..N {
        lower[i] = machine.stroke_min[i];
        upper[i] = machine.stroke_max[i];
        lower[N + i] = machine.flow_lower[i];
        upper[N + i] = machine.flow_upper[i];
    }
    let mut state_weight = vec![settings.length_weight; N];
    state_weight.extend(std::iter::repeat_n(settings.flow_weight, N));
    MpcConfig {
        horizon: settings.horizon,
        state_weight: Weight::Diagonal(state_weight),
        terminal_weight: None,
        input_weight: Weight::Scalar(settings.input_weight),
        input_rate_weight: Weight::Scalar(settings.rate_weight),
        state_limits: Some(Limits::new(lower, upper)),
        input_limits: Some(Limits::new(
            machine.flow_lower.to_vec(),
            machine.flow_upper.to_vec(),
        )),
        total_input_limit: Some(settings.pump_flow_limit),
        state_slack: SlackPenalty {
            quadratic: Some(Weight::Scalar(settings.slack_weight)),
            ..SlackPenalty::default()
        },
        ..MpcConfig::new(2 * N, N)
    }
}

/// The cylinder MPC with its buffers, built once.
#[derive(Debug)]
pub(crate) struct CylinderMpc {
    mpc: Mpc,
    settings: SolverSettings,
    /// The input `solve_into` writes, apart from the previous one it reads.
    next_input: [f64; N],
    scheduled: ScheduledModels,
    targets: Vec<f64>,
    x0: Vec<f64>,
    stroke_min: Vector4<f64>,
    stroke_max: Vector4<f64>,
    /// Within this distance of a stop a flow into it is taken as the length noise's \[m\].
    stop_band: f64,
    horizon: usize,
}

impl CylinderMpc {
    /// The MPC of `settings` for `machine` at control interval `h` \[s\], whose length
    /// sensors have noise `length_std` \[m\].
    pub(crate) fn new(
        settings: &MpcSettings,
        machine: &MachineModel,
        h: f64,
        length_std: f64,
    ) -> Result<Self> {
        let config = mpc_config(settings, machine);
        let mpc = Mpc::new(config, settings.solver.clone()).map_err(scenario_field)?;
        Ok(Self {
            mpc,
            settings: settings.solver.clone(),
            next_input: [0.0; N],
            scheduled: ScheduledModels::new(machine, h)?,
            targets: vec![0.0; 2 * N * settings.horizon],
            x0: vec![0.0; 2 * N],
            stroke_min: machine.stroke_min,
            stroke_max: machine.stroke_max,
            stop_band: 4.0 * length_std,
            horizon: settings.horizon,
        })
    }

    /// Forces the solver's wall-clock and iteration limits (`None`: the configured ones); the
    /// next solve starts cold, as on a freshly built controller.
    pub(crate) fn set_solver_limits(
        &mut self,
        time_limit: Option<f64>,
        max_iterations: Option<u32>,
    ) -> Result<()> {
        self.mpc
            .set_time_limit(time_limit.or(self.settings.time_limit))?;
        self.mpc
            .set_max_iterations(max_iterations.unwrap_or(self.settings.max_iterations))?;
        self.mpc.forget_previous_solution();
        Ok(())
    }

    /// One solve: the IK's length and flow targets as references over the horizon, each stage's
    /// model scheduled on the sign of its flow target, the start state (`lengths`, `flows`)
    /// projected onto the stroke, and the last applied input `applied`, which is overwritten
    /// with the first input, or with the MPC's fallback if the solve fails. Returns whether it
    /// solved and the largest slack the plan used.
    pub(crate) fn solve(
        &mut self,
        ik: &IkStep,
        lengths: &Vector4<f64>,
        flows: &Vector4<f64>,
        applied: &mut [f64; N],
    ) -> (bool, f64) {
        if self.set_data(ik, lengths, flows).is_err() {
            let fallback = self.mpc.fallback_input(applied.as_slice());
            applied.copy_from_slice(fallback);
            return (false, 0.0);
        }
        // `solve_into` writes the first input or, on any failure, the fallback: finite and
        // admissible either way.
        let info = self
            .mpc
            .solve_into(&self.x0, applied.as_slice(), &mut self.next_input);
        *applied = self.next_input;
        if info.error.is_none() {
            (true, info.max_slack)
        } else {
            (false, 0.0)
        }
    }

    /// Models, references and start state of one solve.
    fn set_data(
        &mut self,
        ik: &IkStep,
        lengths: &Vector4<f64>,
        flows: &Vector4<f64>,
    ) -> Result<(), mpc_core::Error> {
        for stage in 0..self.horizon {
            let flow_targets = &ik.flow_targets[stage];
            let length_targets = &ik.length_targets[stage];
            let pattern = ScheduledModels::pattern(flow_targets);
            self.mpc.set_stage_model(
                stage,
                &self.scheduled.a[pattern],
                &self.scheduled.b[pattern],
            )?;
            let row = &mut self.targets[stage * 2 * N..(stage + 1) * 2 * N];
            row[..N].copy_from_slice(length_targets.as_slice());
            row[N..].copy_from_slice(flow_targets.as_slice());
        }
        // The MPC starts from the estimate projected onto what a cylinder can do: the true
        // length cannot lie outside the stroke, and a cylinder on its end stop cannot move
        // further into it, so a sample beyond a stop, or a flow into it estimated there, is
        // noise. Unprojected, a cylinder resting on its stop with 0.2 mm of noise shows the
        // MPC a predicted stroke violation every few samples, and the slack penalty answers
        // each with a flow spike away from the stop (up to 27 L/min in the `end_stop` fault
        // case). A cylinder at rest on its stop shows a finite-difference flow into it half of
        // the time (the noise of two samples over one interval): within four standard
        // deviations of the length noise of the stop, a flow into it is taken as that noise.
        for i in 0..N {
            let length = lengths[i].clamp(self.stroke_min[i], self.stroke_max[i]);
            let mut flow = flows[i];
            if (length <= self.stroke_min[i] + self.stop_band && flow < 0.0)
                || (length >= self.stroke_max[i] - self.stop_band && flow > 0.0)
            {
                flow = 0.0;
            }
            self.x0[i] = length;
            self.x0[N + i] = flow;
        }
        self.mpc.set_reference_trajectory(&self.targets)
    }
}

/// An MPC refused as too large names the scenario's field, `mpc.horizon` (the MPC's own
/// `horizon`); every other MPC error is passed on.
pub(crate) fn scenario_field(error: mpc_core::Error) -> Error {
    match error {
        mpc_core::Error::TooLarge {
            field: "horizon",
            value,
            resource,
            estimate,
            limit,
        } => Error::invalid(
            "mpc.horizon",
            value as f64,
            format!(
                "a horizon the MPC can hold: it needs about {estimate:.3e} of {resource}, above \
                 the limit {limit:.3e} (mpc.solver.memory_limit, mpc.solver.work_limit)"
            ),
        ),
        other => Error::Mpc(other),
    }
}
