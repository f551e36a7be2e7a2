//! The stability and feasibility map of the cascade: the closed-loop eigenvalues of
//! the unconstrained MPC + CLIK loop on the first-order model (eq 3.26) over a grid of model
//! errors, checked against simulations of the same controller code.
//!
//! # The linear loop
//!
//! With no constraint active, every part of the controller is affine in its data, and the loop
//! around the first-order plant is a discrete linear system. Its state (19 numbers) is
//! `z = (L, Q, L_prev, I, u_prev)`: the true cylinder lengths and valve flows (the plant), the
//! finite-difference estimator's last length, the CLIK integral (eq 3.32) and the MPC's last
//! input. One control interval h maps `z` to `M z` (plus a constant that leaves the
//! eigenvalues alone):
//!
//! - estimator: `L_dot = (L - L_prev) / h`, `Q_est = A_c L_dot` (eq 3.24, the controller's areas);
//! - IK ([`ik_qp::IkController::step`], the real code): its length and flow targets over the
//!   horizon, differentiated in `L` (central differences, the pose and Jacobian moving with it)
//!   and in the command (which carries `K_i I`);
//! - MPC: the first input of the unconstrained QP, `u_0 = u_c + K (x_0, u_prev, targets)`, with
//!   `K` exact from the condensed QP that `mpc_core::Mpc::export_qp` writes out
//!   (`-P_uu^-1 dq/dtheta`, the QP's gradient differentiated by unit steps: it is affine), and
//!   checked against the solver on random points ([`GainCheck`]);
//! - the true plant: eq 3.26 with the true valve time constant and piston areas, discretised
//!   exactly (zero-order hold), the CLIK integral `I+ = I + h (x_ref - FK(L))`.
//!
//! The area of eq 3.24 is scheduled on the flow's sign, so the loop is linear only while no
//! flow changes sign: it is linearised at an operating point in motion (a pose and a command
//! along a side of the square, all four flows of fixed sign). Cylinder leakage (a flow
//! `c_l dp` past the piston, `dp` the gravity load pressure) is a constant flow at a pose: it
//! moves the operating point but not `M`, so the eigenvalues do not depend on it; the
//! simulations check that too.
//!
//! # Checks and feasibility
//!
//! - [`simulate_decay`]: the real [`arm_control::CartesianController`] against the true
//!   first-order plant, twice, one run kicked; the difference decays (or grows) at a rate per
//!   interval that is compared with the spectral radius.
//! - [`feasible_error`]: the largest initial task error (the IK's reference offset from the
//!   measured pose at rest) for which the constrained controller's loop stays the unconstrained
//!   one: no MPC slack, every valve command strictly inside its box and the pump limit, no
//!   IK relaxation, no supervisor event, over the transient.

use std::path::Path;

use arm_control::hydro_model::{FirstOrderModel, FirstOrderState, write_block_diagonal};
use arm_control::ik_qp::{CylinderKinematics, IkController};
use arm_control::mpc_core::nalgebra::DMatrix;
use arm_control::mpc_core::{Mpc, discretize_zoh};
use arm_control::{
    CartesianController, Controller, ControllerConfig, MachineModel, Measurement, OperatorCommand,
    mpc_setup,
};
use arm_dynamics::Dynamics;
use nalgebra::{Matrix3x4, Matrix4x3, Vector3, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::scenario::Setup;

mod checks;
mod feasibility;
mod map;

pub use checks::*;
pub use feasibility::*;
pub use map::*;

/// Cylinders.
const N: usize = 4;
/// State dimension of the linear loop.
pub const LOOP_STATES: usize = 19;
// Offsets of the blocks of z = (L, Q, L_prev, I, u_prev) (Q, the true flows, at 4, feeds back
// through the plant only).
/// Offset of the true cylinder lengths L in z.
const LENGTHS: usize = 0;
/// Offset of the estimator's previous lengths L_prev in z.
const PREVIOUS_LENGTHS: usize = 8;
/// Offset of the CLIK integral I (x, z, pitch) in z.
const CLIK_INTEGRAL: usize = 12;
/// Offset of the MPC's previous input u_prev in z.
const PREVIOUS_INPUT: usize = 15;

/// Where the loop is linearised: a pose and the operator's command there.
#[derive(Debug, Clone, Serialize)]
pub struct OperatingPoint {
    /// Name (for files and tables).
    pub name: String,
    /// Cylinder lengths \[m\].
    pub lengths: [f64; N],
    /// The operator's task velocity \[m/s, m/s, rad/s\].
    pub command: [f64; 3],
    /// The cylinder velocities the IK asks for there \[m/s\] (their signs schedule the areas).
    pub cylinder_velocity: [f64; N],
    /// The IK's state there (reference, CLIK integral, null-space target): the loop's.
    #[serde(skip)]
    ik: IkController,
}

/// A model error: the plant's parameters over the controller's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ModelError {
    /// tau_v,true / tau_v,model (all four valves).
    pub tau_ratio: f64,
    /// A_true / A_model (both chambers of all four cylinders).
    pub area_ratio: f64,
    /// Cylinder leakage c_l \[m^3/(Pa s)\] (all four cylinders; the controller models none).
    pub leakage: f64,
}

impl ModelError {
    /// No error.
    pub const NONE: Self = Self {
        tau_ratio: 1.0,
        area_ratio: 1.0,
        leakage: 0.0,
    };
}

/// The check of the MPC gain against the solver.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct GainCheck {
    /// Random points compared.
    pub points: usize,
    /// Largest |u_gain - u_solver| / max(|u_solver|_inf, 1e-9 m^3/s) over them.
    pub max_relative_error: f64,
}

/// The controller's side of the linear loop at one operating point (independent of the
/// plant's errors).
#[derive(Debug, Clone)]
pub struct LinearController {
    /// The operating point.
    pub point: OperatingPoint,
    h: f64,
    /// d u_0 / d z (4 x 19), the plant's columns (Q) zero.
    input_gain: DMatrix<f64>,
    /// The task Jacobian J_bar at the point (3 x 4).
    jacobian: Matrix3x4<f64>,
    /// The flow signs (+1 extend, -1 retract).
    signs: [f64; N],
    models: [FirstOrderModel; N],
    /// The check of the MPC gain against the solver.
    pub gain_check: GainCheck,
}

/// The controller's view of the machine, built once per analysis.
#[derive(Debug, Clone)]
pub struct Analysis {
    /// The scenario's files.
    pub setup: Setup,
    /// The controller's settings.
    pub config: ControllerConfig,
    /// The controller's model of the machine.
    pub machine: MachineModel,
}

fn invalid(field: &str, value: f64, expected: &str) -> Error {
    Error::invalid(field.to_owned(), value, expected.to_owned())
}

impl Analysis {
    /// The analysis of the scenario at `path` (its robot, hydraulics, IK and MPC settings).
    ///
    /// # Errors
    /// The scenario's errors, or a controller that is not the cascade with finite differences.
    pub fn load(path: &Path) -> Result<Self> {
        let setup = Setup::load(path)?;
        let config = setup.scenario.controller_config();
        if config.estimator != arm_control::estimator::EstimatorKind::FiniteDifference {
            return Err(invalid(
                "estimator",
                f64::NAN,
                "FiniteDifference (the linear loop models the thesis's estimator)",
            ));
        }
        if setup.scenario.controller != arm_control::ControllerKind::default() {
            return Err(invalid(
                "controller",
                f64::NAN,
                "the cascade (CLIK-QP + MPC)",
            ));
        }
        let machine = MachineModel::new(&setup.robot, &setup.nominal_hydraulics, &config.mpc)?;
        Ok(Self {
            setup,
            config,
            machine,
        })
    }

    fn h(&self) -> f64 {
        self.config.control_interval_s
    }

    fn fresh_ik(&self, start: &Vector4<f64>) -> Result<IkController> {
        // The controller's own IK settings (the pump budget shared as in the controller).
        let mut ik = self.config.ik.clone();
        if ik.limits.total_flow_max.is_none() {
            ik.limits.total_flow_max = Some(self.config.mpc.pump_flow_limit);
        }
        Ok(IkController::new(
            ik,
            self.machine.areas,
            &self.setup.robot,
            start,
        )?)
    }

    /// The operating point at `lengths` moving with `command`, the IK in the state `ik` (a
    /// running controller's, or a fresh one at the lengths): the IK's cylinder velocities there.
    ///
    /// # Errors
    /// An IK failure, or a cylinder velocity too small to fix its flow's sign (|L_dot| < 1e-4 m/s).
    pub fn operating_point(
        &self,
        name: &str,
        lengths: Vector4<f64>,
        command: Vector3<f64>,
        ik: Option<&IkController>,
    ) -> Result<OperatingPoint> {
        let ik = match ik {
            Some(ik) => ik.clone(),
            None => self.fresh_ik(&lengths)?,
        };
        let step = ik
            .clone()
            .step(&self.setup.robot, &command, &lengths)?
            .clone();
        let velocity = step.cylinder_velocity;
        for i in 0..N {
            if velocity[i].abs() < 1e-4 {
                return Err(invalid(
                    &format!("operating point {name}: cylinder velocity [{i}]"),
                    velocity[i],
                    "|L_dot| >= 1e-4 m/s, so that the flow's sign is fixed",
                ));
            }
        }
        Ok(OperatingPoint {
            name: name.to_owned(),
            lengths: lengths.into(),
            command: command.into(),
            cylinder_velocity: velocity.into(),
            ik,
        })
    }

    /// The IK's horizon targets (stage k: lengths then flows, the MPC's reference order) at
    /// measured `lengths` with operator command `command`, one step of a copy of `ik` (the
    /// integral's feedback K_i I is linear in I and enters as the command does).
    fn ik_targets(
        &self,
        ik: &IkController,
        lengths: &Vector4<f64>,
        command: &Vector3<f64>,
    ) -> Result<Vec<f64>> {
        let mut ik = ik.clone();
        let step = ik.step(&self.setup.robot, command, lengths)?;
        if step.report.any_active() || step.report.any_relaxed() || step.horizon_relaxed {
            return Err(invalid(
                "operating point",
                f64::NAN,
                "a point where no IK constraint is active",
            ));
        }
        let mut out = Vec::with_capacity(2 * N * step.length_targets.len());
        for (l, q) in step.length_targets.iter().zip(&step.flow_targets) {
            out.extend_from_slice(l.as_slice());
            out.extend_from_slice(q.as_slice());
        }
        Ok(out)
    }

    /// The controller's linear map at `point` (see the module docs); `seed` draws the points of
    /// the gain check.
    ///
    /// # Errors
    /// IK, MPC or kinematics failures at the point, or an active constraint there.
    pub fn linearise(&self, point: &OperatingPoint, seed: u64) -> Result<LinearController> {
        let h = self.h();
        let robot = &self.setup.robot;
        let l0 = Vector4::from(point.lengths);
        let command = Vector3::from(point.command);
        let (_, jacobian) = robot.pose_and_jacobian(&l0)?;
        let signs: [f64; N] = std::array::from_fn(|i| point.cylinder_velocity[i].signum());
        let models = self.machine.models;
        let area = |i: usize| models[i].scheduled_area(signs[i]);

        // IK targets and their derivatives (central differences, the real IK code).
        let targets = self.ik_targets(&point.ik, &l0, &command)?;
        let nt = targets.len();
        let eps_l = 1e-6;
        let mut t_l = DMatrix::zeros(nt, N);
        for j in 0..N {
            let mut plus = l0;
            plus[j] += eps_l;
            let mut minus = l0;
            minus[j] -= eps_l;
            let tp = self.ik_targets(&point.ik, &plus, &command)?;
            let tm = self.ik_targets(&point.ik, &minus, &command)?;
            for r in 0..nt {
                t_l[(r, j)] = (tp[r] - tm[r]) / (2.0 * eps_l);
            }
        }
        let eps_c = 1e-4;
        let mut t_c = DMatrix::zeros(nt, 3);
        for j in 0..3 {
            let mut plus = command;
            plus[j] += eps_c;
            let mut minus = command;
            minus[j] -= eps_c;
            let tp = self.ik_targets(&point.ik, &l0, &plus)?;
            let tm = self.ik_targets(&point.ik, &l0, &minus)?;
            for r in 0..nt {
                t_c[(r, j)] = (tp[r] - tm[r]) / (2.0 * eps_c);
            }
        }

        // The MPC at the point: every stage scheduled on the motion's signs.
        let mut mpc = self.mpc_at(&signs)?;
        let x0: Vec<f64> = (0..2 * N)
            .map(|r| {
                if r < N {
                    l0[r]
                } else {
                    area(r - N) * point.cylinder_velocity[r - N]
                }
            })
            .collect();
        let u_prev: Vec<f64> = (0..N).map(|i| targets[N + i]).collect();
        let (u_const, theta0, gain) = mpc_gain(&mut mpc, &x0, &u_prev, &targets)?;
        let gain_check = check_gain(&mut mpc, &theta0, &u_const, &gain, seed)?;

        // Compose d u_0 / d z.
        let ki = Vector3::from(self.config.ik.clik.integral_gain);
        let kx = gain.columns(0, N).into_owned();
        let kq = gain.columns(N, N).into_owned();
        let ku = gain.columns(2 * N, N).into_owned();
        let kr = gain.columns(3 * N, nt).into_owned();
        let a_over_h = DMatrix::from_fn(N, N, |r, c| if r == c { area(r) / h } else { 0.0 });
        let mut input_gain = DMatrix::zeros(N, LOOP_STATES);
        let through_l = &kx + &kq * &a_over_h + &kr * &t_l;
        input_gain.columns_mut(LENGTHS, N).copy_from(&through_l);
        input_gain
            .columns_mut(PREVIOUS_LENGTHS, N)
            .copy_from(&(-(&kq * &a_over_h)));
        let t_i =
            &t_c * DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(ki.as_slice()));
        input_gain
            .columns_mut(CLIK_INTEGRAL, 3)
            .copy_from(&(&kr * &t_i));
        input_gain.columns_mut(PREVIOUS_INPUT, N).copy_from(&ku);
        Ok(LinearController {
            point: point.clone(),
            h,
            input_gain,
            jacobian,
            signs,
            models,
            gain_check,
        })
    }

    /// The cascade's MPC (arm-control's configuration) with every stage's model scheduled on
    /// `signs`.
    fn mpc_at(&self, signs: &[f64; N]) -> Result<Mpc> {
        let config = mpc_setup::mpc_config(&self.config.mpc, &self.machine);
        let mut mpc = Mpc::new(config, self.config.mpc.solver.clone())?;
        let (ad, bd) = discrete_pair(&self.machine.models, signs, self.h())?;
        for stage in 0..self.config.mpc.horizon {
            mpc.set_stage_model(stage, &ad, &bd)?;
        }
        Ok(mpc)
    }
}

/// The exact discrete pair of eq 3.26 for four cylinders with flows of sign `signs`.
fn discrete_pair(
    models: &[FirstOrderModel; N],
    signs: &[f64; N],
    h: f64,
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let mut a = DMatrix::zeros(2 * N, 2 * N);
    let mut b = DMatrix::zeros(2 * N, N);
    write_block_diagonal(models, signs, &mut a, &mut b)?;
    Ok(discretize_zoh(&a, &b, h)?)
}

/// The unconstrained first input as an affine map of theta = (x0, u_prev, targets):
/// `u_0 = u_const + gain (theta - theta0)`, from the exported condensed QP.
fn mpc_gain(
    mpc: &mut Mpc,
    x0: &[f64],
    u_prev: &[f64],
    targets: &[f64],
) -> Result<(Vec<f64>, Vec<f64>, DMatrix<f64>)> {
    let (n, m) = (x0.len(), u_prev.len());
    let mut theta0 = x0.to_vec();
    theta0.extend_from_slice(u_prev);
    theta0.extend_from_slice(targets);
    let first_input_and_gradient = |mpc: &mut Mpc, theta: &[f64]| -> Result<_> {
        mpc.set_reference_trajectory(&theta[n + m..])?;
        let qp = mpc.export_qp(&theta[..n], &theta[n..n + m])?;
        Ok(qp)
    };
    let qp0 = first_input_and_gradient(mpc, &theta0)?;
    let nu = m * mpc.horizon();
    // The inputs' block of the Hessian; the slacks are coupled to the inputs only through the
    // constraints, which the unconstrained loop leaves out.
    let p_uu = qp0.hessian.view((0, 0), (nu, nu)).into_owned();
    let coupling = qp0.hessian.view((0, nu), (nu, qp0.variables() - nu)).amax();
    if coupling > 0.0 {
        return Err(invalid(
            "mpc: hessian input-slack block",
            coupling,
            "0 (inputs and slacks decoupled in the cost)",
        ));
    }
    let chol = p_uu
        .clone()
        .cholesky()
        .ok_or_else(|| invalid("mpc: hessian", f64::NAN, "positive definite"))?;
    let solve_first = |q: &nalgebra::DVector<f64>| -> Vec<f64> {
        let z = chol.solve(&(-q.rows(0, nu).into_owned()));
        (0..m).map(|i| z[i] * qp0.variable_scale[i]).collect()
    };
    let u_const = solve_first(&qp0.gradient);
    let mut gain = DMatrix::zeros(m, theta0.len());
    for j in 0..theta0.len() {
        // The gradient is affine in theta: a unit step gives its column exactly (to rounding).
        let mut theta = theta0.clone();
        theta[j] += 1.0;
        let qp = first_input_and_gradient(mpc, &theta)?;
        let dq = &qp.gradient - &qp0.gradient;
        let du = solve_first(&dq);
        for i in 0..m {
            gain[(i, j)] = du[i];
        }
    }
    mpc.set_reference_trajectory(&theta0[n + m..])?;
    Ok((u_const, theta0, gain))
}

/// Compares the gain with the solver (`Mpc::solve_into`, the configured backend) at random
/// points near `theta0`: lengths +-2 mm, flows +-2 % of the point's, inputs and targets likewise.
fn check_gain(
    mpc: &mut Mpc,
    theta0: &[f64],
    u_const: &[f64],
    gain: &DMatrix<f64>,
    seed: u64,
) -> Result<GainCheck> {
    let (n, m) = (mpc.state_dimension(), mpc.input_dimension());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let points = 20;
    let mut worst: f64 = 0.0;
    let mut u = vec![0.0; m];
    for _ in 0..points {
        let theta: Vec<f64> = theta0
            .iter()
            .enumerate()
            .map(|(j, v)| {
                let is_length = (j < n && j < N) || (j >= n + m && (j - n - m) % (2 * N) < N);
                let spread = if is_length { 2e-3 } else { 0.02 * v.abs() };
                v + spread * (2.0 * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64) - 1.0)
            })
            .collect();
        mpc.set_reference_trajectory(&theta[n + m..])?;
        let info = mpc.solve_into(&theta[..n], &theta[n..n + m], &mut u);
        if let Some(error) = info.error {
            return Err(invalid(
                &format!("mpc solve at a gain-check point: {error}"),
                f64::NAN,
                "a solved QP",
            ));
        }
        let mut scale: f64 = 1e-9;
        let mut diff: f64 = 0.0;
        for i in 0..m {
            let mut predicted = u_const[i];
            for (j, t) in theta.iter().enumerate() {
                predicted += gain[(i, j)] * (t - theta0[j]);
            }
            scale = scale.max(u[i].abs());
            diff = diff.max((predicted - u[i]).abs());
        }
        worst = worst.max(diff / scale);
    }
    mpc.set_reference_trajectory(&theta0[n + m..])?;
    Ok(GainCheck {
        points,
        max_relative_error: worst,
    })
}

/// The true plant of a model error: the controller's models with tau and the areas scaled.
fn true_models(models: &[FirstOrderModel; N], error: &ModelError) -> [FirstOrderModel; N] {
    std::array::from_fn(|i| FirstOrderModel {
        cap_area: models[i].cap_area * error.area_ratio,
        area_ratio: models[i].area_ratio,
        valve_time_constant: models[i].valve_time_constant * error.tau_ratio,
    })
}

/// The eigenvalues of one closed loop.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Spectrum {
    /// The spectral radius max |lambda|.
    pub radius: f64,
    /// Its eigenvalue's argument \[rad\] (0: a real mode).
    pub argument: f64,
}

impl LinearController {
    /// The closed-loop matrix M (19 x 19) against the true plant of `error`.
    ///
    /// # Errors
    /// A plant the discretisation rejects.
    pub fn closed_loop(&self, error: &ModelError) -> Result<DMatrix<f64>> {
        let (ad, bd) = discrete_pair(&true_models(&self.models, error), &self.signs, self.h)?;
        let mut m = DMatrix::zeros(LOOP_STATES, LOOP_STATES);
        m.view_mut((0, 0), (2 * N, 2 * N)).copy_from(&ad);
        let plant_input = &bd * &self.input_gain;
        let mut top = m.rows_mut(0, 2 * N);
        top += plant_input;
        for i in 0..N {
            m[(PREVIOUS_LENGTHS + i, LENGTHS + i)] = 1.0;
        }
        for j in 0..3 {
            m[(CLIK_INTEGRAL + j, CLIK_INTEGRAL + j)] = 1.0;
            for i in 0..N {
                m[(CLIK_INTEGRAL + j, LENGTHS + i)] = -self.h * self.jacobian[(j, i)];
            }
        }
        m.rows_mut(PREVIOUS_INPUT, N).copy_from(&self.input_gain);
        Ok(m)
    }

    /// The eigenvalues (modulus, argument \[rad\]) of the loop against the true plant of
    /// `error`, largest modulus first.
    ///
    /// # Errors
    /// As [`LinearController::closed_loop`].
    pub fn eigenvalues(&self, error: &ModelError) -> Result<Vec<(f64, f64)>> {
        let m = self.closed_loop(error)?;
        let mut out: Vec<(f64, f64)> = m
            .complex_eigenvalues()
            .iter()
            .map(|l| (l.norm(), l.arg()))
            .collect();
        out.sort_by(|a, b| b.0.total_cmp(&a.0));
        Ok(out)
    }

    /// The spectral radius of the loop against the true plant of `error` (nalgebra's real
    /// Schur form).
    ///
    /// # Errors
    /// As [`LinearController::closed_loop`].
    pub fn spectrum(&self, error: &ModelError) -> Result<Spectrum> {
        let m = self.closed_loop(error)?;
        let eigenvalues = m.complex_eigenvalues();
        let mut best = Spectrum {
            radius: 0.0,
            argument: 0.0,
        };
        for lambda in eigenvalues.iter() {
            let r = lambda.norm();
            if r > best.radius {
                best = Spectrum {
                    radius: r,
                    argument: lambda.arg().abs(),
                };
            }
        }
        if !best.radius.is_finite() {
            return Err(invalid("closed-loop eigenvalues", best.radius, "finite"));
        }
        Ok(best)
    }
}

/// The first-order plant with a model error and leakage, stepped exactly (eq 3.26 with the
/// area switched at a flow reversal), and the cylinder forces of gravity for the leakage.
struct TruePlant {
    models: [FirstOrderModel; N],
    state: [FirstOrderState; N],
    leakage: f64,
    dynamics: Dynamics,
}

impl TruePlant {
    fn step(&mut self, u: &[f64; N], h: f64) -> Result<()> {
        // Leakage past the piston: c_l dp with dp = F / A_C1 the gravity load pressure (the
        // load pushing the piston in for F > 0), a flow the valve's does not reach the piston
        // with; constant over the interval.
        let lengths = Vector4::from_fn(|i, _| self.state[i].position);
        let forces = if self.leakage > 0.0 {
            self.dynamics.gravity_cylinder_forces(&lengths)?
        } else {
            Vector4::zeros()
        };
        for i in 0..N {
            let before = self.state[i];
            let mut next = self.models[i].step_exact(before, u[i], h);
            let leak = self.leakage * forces[i] / self.models[i].cap_area;
            next.position -= h * leak / self.models[i].scheduled_area(next.valve_flow);
            self.state[i] = next;
        }
        Ok(())
    }

    fn lengths(&self) -> [f64; N] {
        std::array::from_fn(|i| self.state[i].position)
    }
}

/// One closed loop: the real cascade controller against the true first-order plant.
struct Loop {
    controller: CartesianController,
    plant: TruePlant,
    h: f64,
    t: f64,
}

impl Loop {
    fn new(
        analysis: &Analysis,
        error: &ModelError,
        lengths: &Vector4<f64>,
        ik_lengths: &Vector4<f64>,
    ) -> Result<Self> {
        let mut controller = CartesianController::new(
            analysis.config.clone(),
            &analysis.setup.robot,
            &analysis.setup.nominal_hydraulics,
        )?;
        let start: [f64; N] = (*lengths).into();
        controller.reset_at(&Measurement::lengths(start), ik_lengths)?;
        let models = true_models(&analysis.machine.models, error);
        Ok(Self {
            controller,
            plant: TruePlant {
                models,
                state: std::array::from_fn(|i| FirstOrderState {
                    position: lengths[i],
                    valve_flow: 0.0,
                }),
                leakage: error.leakage,
                dynamics: Dynamics::new(&analysis.setup.robot),
            },
            h: analysis.h(),
            t: 0.0,
        })
    }

    /// One interval; returns whether the constrained controller stayed unconstrained (no slack,
    /// commands strictly inside the valve box and the pump limit, no IK relaxation, no event,
    /// both solvers solved).
    fn step(&mut self, command: &Vector3<f64>, limits: &Limits) -> Result<bool> {
        let measurement = Measurement::lengths(self.plant.lengths());
        let operator = OperatorCommand::new((*command).into());
        let flows = self.controller.step(self.t, &measurement, &operator).flows;
        let report = self.controller.report();
        let mut inside = report.mpc_solved
            && report.ik_solved
            && !report.ik_relaxed
            && report.mpc_slack == 0.0
            && self.controller.events().is_empty();
        let tol = 1e-9;
        let mut total = 0.0;
        for (i, q) in flows.iter().enumerate() {
            inside &= *q < limits.upper[i] * (1.0 - tol) && *q > limits.lower[i] * (1.0 - tol);
            total += q.abs();
        }
        inside &= total < limits.pump * (1.0 - tol);
        self.plant.step(&flows, self.h)?;
        self.t += self.h;
        Ok(inside)
    }
}

struct Limits {
    lower: [f64; N],
    upper: [f64; N],
    pump: f64,
}

impl Analysis {
    fn limits(&self) -> Limits {
        Limits {
            lower: self.machine.flow_lower,
            upper: self.machine.flow_upper,
            pump: self.config.mpc.pump_flow_limit,
        }
    }
}
