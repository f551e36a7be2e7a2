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

/// Cylinders.
const N: usize = 4;
/// State dimension of the linear loop.
pub const LOOP_STATES: usize = 19;
// Offsets of the blocks of z (Q, the true flows, at 4, feeds back through the plant only).
const IL: usize = 0;
const ILP: usize = 8;
const II: usize = 12;
const IU: usize = 15;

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
        input_gain.columns_mut(IL, N).copy_from(&through_l);
        input_gain
            .columns_mut(ILP, N)
            .copy_from(&(-(&kq * &a_over_h)));
        let t_i =
            &t_c * DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(ki.as_slice()));
        input_gain.columns_mut(II, 3).copy_from(&(&kr * &t_i));
        input_gain.columns_mut(IU, N).copy_from(&ku);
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
            m[(ILP + i, IL + i)] = 1.0;
        }
        for j in 0..3 {
            m[(II + j, II + j)] = 1.0;
            for i in 0..N {
                m[(II + j, IL + i)] = -self.h * self.jacobian[(j, i)];
            }
        }
        m.rows_mut(IU, N).copy_from(&self.input_gain);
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

/// A simulation check of the decay rate at one grid point.
#[derive(Debug, Clone, Serialize)]
pub struct DecayCheck {
    /// Operating point.
    pub point: String,
    /// The model error.
    pub error: ModelError,
    /// Spectral radius of the linear loop at the map's operating point.
    pub radius: f64,
    /// Spectral radius of the loop linearised at this run's own state at the kick.
    pub radius_at_kick: f64,
    /// Measured factor per interval of the kicked run's difference from the unkicked one
    /// (least-squares slope of its log norm over the window).
    pub measured_factor: f64,
    /// The same fit of the linear loop's prediction over the same window (the loop's transient
    /// included: near-repeated eigenvalues, the three CLIK coordinates', approach rho slowly).
    pub predicted_factor: f64,
    /// Window of the fit: intervals after the kick (from, to).
    pub window: (usize, usize),
    /// The difference's norm at the window's ends \[m\].
    pub difference_m: (f64, f64),
    /// The difference's length norm at every interval after the kick \[m\].
    pub series: Vec<f64>,
    /// The same norm predicted by the linear loop linearised at the kick \[m\].
    pub predicted: Vec<f64>,
    /// Intervals (of both runs, from the start to the window's end) in which a constraint was
    /// active, so that the loop was not the linear one (see [`feasible_error`] for the test).
    pub constrained_intervals: usize,
}

/// Runs the cascade against the true plant of `error` from rest at the point's lengths with
/// its command, twice; the second run's lengths are kicked by `kick` \[m\] after `kick_step`
/// intervals. Fits the decay factor per interval of the difference's length norm over
/// intervals `window` after the kick (stopping early once the difference exceeds 1e-4 m).
///
/// # Errors
/// Controller or plant failures.
pub fn simulate_decay(
    analysis: &Analysis,
    point: &OperatingPoint,
    radius: f64,
    error: &ModelError,
    kick: [f64; N],
    kick_step: usize,
    window: (usize, usize),
) -> Result<DecayCheck> {
    let l0 = Vector4::from(point.lengths);
    let command = Vector3::from(point.command);
    let limits = analysis.limits();
    let quiet = without_supervisor(analysis);
    let analysis = &quiet;
    let mut base = Loop::new(analysis, error, &l0, &l0)?;
    let mut kicked = Loop::new(analysis, error, &l0, &l0)?;
    let mut logs = Vec::new();
    let mut series = Vec::new();
    let mut ends = (f64::NAN, f64::NAN);
    let mut last = window.0;
    let mut radius_at_kick = f64::NAN;
    let mut predicted = Vec::new();
    let mut constrained_intervals = 0;
    for k in 0..kick_step + window.1 {
        if k == kick_step {
            let here = analysis.operating_point(
                "kick",
                Vector4::from(base.plant.lengths()),
                command,
                Some(base.controller.ik()),
            )?;
            let linear = analysis.linearise(&here, 0)?;
            radius_at_kick = linear.spectrum(error)?.radius;
            let m = linear.closed_loop(error)?;
            let mut z = loop_state_of_kick(&kick);
            for _ in 0..=window.1 {
                predicted.push(z.rows(IL, N).norm());
                z = &m * z;
            }
            for (state, dl) in kicked.plant.state.iter_mut().zip(kick) {
                state.position += dl;
            }
        }
        let d = length_difference(&base, &kicked);
        if k >= kick_step {
            series.push(d);
        }
        if k >= kick_step + window.0 {
            if logs.is_empty() {
                ends.0 = d;
            }
            ends.1 = d;
            logs.push(d.ln());
            last = k - kick_step;
            if d > 1e-4 {
                break;
            }
        }
        constrained_intervals += usize::from(!base.step(&command, &limits)?);
        constrained_intervals += usize::from(!kicked.step(&command, &limits)?);
    }
    let slope = least_squares_slope(&logs);
    let predicted_logs: Vec<f64> = predicted
        .iter()
        .skip(window.0)
        .take(logs.len())
        .map(|d| d.ln())
        .collect();
    let predicted_factor = least_squares_slope(&predicted_logs).exp();
    Ok(DecayCheck {
        point: point.name.clone(),
        error: *error,
        radius,
        radius_at_kick,
        measured_factor: slope.exp(),
        predicted_factor,
        window: (window.0, last),
        difference_m: ends,
        series,
        predicted,
        constrained_intervals,
    })
}

/// A simulation check of the growth at an unstable grid point (rho > 1): the difference of a
/// kicked run from an unkicked one, fitted over the intervals before either run leaves the
/// region where the loop is the linear one.
#[derive(Debug, Clone, Serialize)]
pub struct GrowthCheck {
    /// Operating point.
    pub point: String,
    /// The model error.
    pub error: ModelError,
    /// Spectral radius of the linear loop at the map's operating point.
    pub radius: f64,
    /// Spectral radius of the loop linearised at this run's own state at the kick.
    pub radius_at_kick: f64,
    /// The argument of that eigenvalue \[rad\] (0: a real mode).
    pub argument_at_kick: f64,
    /// The kick of the second run's lengths \[m\] (+- per cylinder).
    pub kick_m: f64,
    /// Interval of the kick (from the start).
    pub kick_step: usize,
    /// Intervals after the kick for which both runs stayed in the linear region: every
    /// interval unconstrained (see [`feasible_error`] for the test) and every valve flow and
    /// length increment of the sign the linearisation assumed. Capped by the longest window.
    pub linear_intervals: usize,
    /// Why the linear region ended (`None`: it did not within the longest window).
    pub left_by: Option<String>,
    /// Intervals (of either run, before the kick) in which a constraint was active.
    pub constrained_before_kick: usize,
    /// Window of the fit: intervals after the kick (from, to), inside the linear region.
    pub window: (usize, usize),
    /// Measured factor per interval of the difference's length norm (least-squares slope of
    /// its log over the window); NaN when the window is shorter than the fit needs.
    pub measured_factor: f64,
    /// The same fit of the linear loop's prediction (linearised at the kick) over the window.
    pub predicted_factor: f64,
    /// The dominant eigenvalue (modulus, argument \[rad\]) measured from the length
    /// differences over the window by a second-order recurrence fit (see
    /// [`simulate_growth`]): the growth factor per interval without the norm's oscillation.
    pub measured_eigenvalue: (f64, f64),
    /// The same fit of the linear loop's prediction.
    pub predicted_eigenvalue: (f64, f64),
    /// The difference's length norm at every interval after the kick, up to the end of the
    /// linear region \[m\].
    pub series: Vec<f64>,
    /// The same norm predicted by the linear loop \[m\].
    pub predicted: Vec<f64>,
}

/// Shortest fit window of [`simulate_growth`] (intervals): the slow unstable modes of a slow
/// valve turn by 0.03..0.04 rad per interval, so a window of 100 holds more than half a turn.
pub const MIN_GROWTH_WINDOW: usize = 100;

/// The growth check at an unstable grid point. Runs the cascade from rest at the point's
/// lengths with its command, twice, on the model's own plant for `kick_step` intervals (a
/// stable loop: it settles on the steady motion), then switches both plants to the true one of
/// `error` and kicks the second run's lengths by `kick` \[m\] (+-, alternating over the
/// cylinders). A valve's time constant changes nothing at that instant (in steady motion the
/// valve's flow is its command), so the unkicked run carries little of the unstable mode; from
/// rest on the true plant, the start's transient excites it so strongly that a constraint
/// becomes active within a few intervals (the pump limit at a 32 times slower valve), or flows
/// reverse (at an 8 times smaller area).
///
/// Both runs are followed while the loop is the linear one: the first interval in which either
/// run has a constraint active (MPC slack, a valve command at its box or the pump limit, an IK
/// relaxation or failure, a supervisor event) or a valve flow or a length increment of the
/// other sign than the linearisation's ends it, as does a difference above 1e-4 m (an amplitude
/// bound) or `longest` intervals. The loop is affine in that region, so the difference follows
/// the linear loop whatever the unkicked run does. Over the window from `skip` intervals after
/// the kick (the faster modes' share gone) to the end of the region, two fits of the measured
/// difference and, beside each, the same fit of the linear loop's prediction (linearised at the
/// kick): the slope of the log norm (as [`simulate_decay`]; it oscillates with the unstable
/// pair's period, comparable with the window), and the dominant eigenvalue of a second-order
/// recurrence fitted to the four length differences ([`GrowthCheck::measured_eigenvalue`]).
///
/// # Errors
/// Controller or plant failures, or a state at the kick the linearisation refuses.
#[allow(clippy::too_many_arguments)]
pub fn simulate_growth(
    analysis: &Analysis,
    point: &OperatingPoint,
    radius: f64,
    error: &ModelError,
    kick: f64,
    kick_step: usize,
    skip: usize,
    longest: usize,
) -> Result<GrowthCheck> {
    let l0 = Vector4::from(point.lengths);
    let command = Vector3::from(point.command);
    let limits = analysis.limits();
    let quiet = without_supervisor(analysis);
    let analysis = &quiet;
    // On the model's own plant up to the kick (the loop is stable there and settles on the
    // steady motion), then on the true one: a valve's time constant changes nothing at that
    // instant (in steady motion the flow is the command), so the unkicked run carries little
    // of the unstable mode and stays in the linear region long after the kick.
    let mut base = Loop::new(analysis, &ModelError::NONE, &l0, &l0)?;
    let mut kicked = Loop::new(analysis, &ModelError::NONE, &l0, &l0)?;
    let mut constrained_before_kick = 0;
    for _ in 0..kick_step {
        constrained_before_kick += usize::from(!base.step(&command, &limits)?);
        constrained_before_kick += usize::from(!kicked.step(&command, &limits)?);
    }
    let models = true_models(&analysis.machine.models, error);
    for run in [&mut base, &mut kicked] {
        run.plant.models = models;
        run.plant.leakage = error.leakage;
    }
    let here = analysis.operating_point(
        "kick",
        Vector4::from(base.plant.lengths()),
        command,
        Some(base.controller.ik()),
    )?;
    let signs = here.cylinder_velocity.map(f64::signum);
    let linear = analysis.linearise(&here, 0)?;
    let at_kick = linear.spectrum(error)?;
    let m = linear.closed_loop(error)?;
    let kick_vector: [f64; N] = std::array::from_fn(|i| if i % 2 == 0 { kick } else { -kick });
    for (state, dl) in kicked.plant.state.iter_mut().zip(kick_vector) {
        state.position += dl;
    }
    let mut z = loop_state_of_kick(&kick_vector);
    // The signs the linearisation assumed, of the flows and of the length increments.
    let same_signs = |run: &Loop, before: &[f64; N]| -> bool {
        let after = run.plant.lengths();
        (0..N).all(|i| {
            run.plant.state[i].valve_flow * signs[i] > 0.0
                && (after[i] - before[i]) * signs[i] > 0.0
        })
    };
    let mut series = Vec::new();
    let mut predicted = Vec::new();
    let mut measured_vectors: Vec<[f64; N]> = Vec::new();
    let mut predicted_vectors: Vec<[f64; N]> = Vec::new();
    let mut left_by = None;
    for j in 0..=longest {
        let d = length_difference(&base, &kicked);
        series.push(d);
        predicted.push(z.rows(IL, N).norm());
        let (lb, lk) = (base.plant.lengths(), kicked.plant.lengths());
        measured_vectors.push(std::array::from_fn(|i| lk[i] - lb[i]));
        predicted_vectors.push(std::array::from_fn(|i| z[IL + i]));
        if j == longest {
            break;
        }
        if d > 1e-4 {
            left_by = Some(format!(
                "the difference passed 1e-4 m {j} intervals after the kick"
            ));
            break;
        }
        let (before_base, before_kicked) = (base.plant.lengths(), kicked.plant.lengths());
        let inside = base.step(&command, &limits)? & kicked.step(&command, &limits)?;
        if !inside {
            left_by = Some(format!(
                "a constraint became active {j} intervals after the kick"
            ));
            break;
        }
        if !(same_signs(&base, &before_base) && same_signs(&kicked, &before_kicked)) {
            left_by = Some(format!(
                "a flow or a velocity reversed {j} intervals after the kick"
            ));
            break;
        }
        z = &m * z;
    }
    // series[j] for j <= the last interval stepped inside the region is the linear loop's.
    let linear_intervals = series.len() - 1;
    let end = linear_intervals;
    let long_enough = end >= skip + MIN_GROWTH_WINDOW;
    let nan = (f64::NAN, f64::NAN);
    let ((measured_factor, predicted_factor), (measured_eigenvalue, predicted_eigenvalue)) =
        if long_enough {
            let fit = |v: &[f64]| {
                let logs: Vec<f64> = v[skip..=end].iter().map(|d| d.ln()).collect();
                least_squares_slope(&logs).exp()
            };
            (
                (fit(&series), fit(&predicted)),
                (
                    second_order_fit(&measured_vectors[skip..=end]),
                    second_order_fit(&predicted_vectors[skip..=end]),
                ),
            )
        } else {
            (nan, (nan, nan))
        };
    let window = (skip, end);
    Ok(GrowthCheck {
        point: point.name.clone(),
        error: *error,
        radius,
        radius_at_kick: at_kick.radius,
        argument_at_kick: at_kick.argument,
        kick_m: kick,
        kick_step,
        linear_intervals,
        left_by,
        constrained_before_kick,
        window,
        measured_factor,
        predicted_factor,
        measured_eigenvalue,
        predicted_eigenvalue,
        series,
        predicted,
    })
}

/// The dominant eigenvalue (modulus, argument \[rad\]) of a sequence of vectors that follows a
/// second-order recurrence `x_{k+1} = p1 x_k + p2 x_{k-1}` (one real or a complex pair of
/// eigenvalues dominating it): `p1`, `p2` by least squares over every component and step, the
/// root of `z^2 - p1 z - p2` of largest modulus. Unlike the slope of the log norm, it is not
/// biased by the norm's oscillation under a complex pair. NaN for fewer than 3 vectors or a
/// singular fit.
fn second_order_fit(x: &[[f64; N]]) -> (f64, f64) {
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for w in x.windows(3) {
        for i in 0..N {
            let (u, v, y) = (w[1][i], w[0][i], w[2][i]);
            a11 += u * u;
            a12 += u * v;
            a22 += v * v;
            b1 += u * y;
            b2 += v * y;
        }
    }
    let det = a11 * a22 - a12 * a12;
    let singular = det.abs() <= 1e-14 * (a11 * a22).abs() || !det.is_finite();
    if x.len() < 3 || singular {
        return (f64::NAN, f64::NAN);
    }
    let p1 = (b1 * a22 - b2 * a12) / det;
    let p2 = (a11 * b2 - a12 * b1) / det;
    let disc = p1 * p1 + 4.0 * p2;
    if disc < 0.0 {
        let modulus = (-p2).sqrt();
        (modulus, (p1 / (2.0 * modulus)).clamp(-1.0, 1.0).acos())
    } else {
        let r = (p1.abs() + disc.sqrt()) / 2.0;
        (r, if p1 < 0.0 { std::f64::consts::PI } else { 0.0 })
    }
}

/// The analysis with the supervisor off: the loop analysed is CLIK + MPC, and the supervisor's
/// fault checks, which would stop an arm whose valves disagree with their model, are off in the
/// simulation checks (the guards stay on).
fn without_supervisor(analysis: &Analysis) -> Analysis {
    let mut quiet = analysis.clone();
    quiet.config.supervisor.enabled = false;
    quiet
}

/// The linear loop's state for a kick of the true lengths by `kick` \[m\] (nothing else moved).
fn loop_state_of_kick(kick: &[f64; N]) -> nalgebra::DVector<f64> {
    let mut z = nalgebra::DVector::zeros(LOOP_STATES);
    for i in 0..N {
        z[IL + i] = kick[i];
    }
    z
}

/// The norm of the difference between two runs' true lengths \[m\].
fn length_difference(a: &Loop, b: &Loop) -> f64 {
    a.plant
        .lengths()
        .iter()
        .zip(b.plant.lengths())
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn least_squares_slope(y: &[f64]) -> f64 {
    let n = y.len() as f64;
    if y.len() < 2 {
        return f64::NAN;
    }
    let mean_x = (n - 1.0) / 2.0;
    let mean_y = y.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (i, v) in y.iter().enumerate() {
        let dx = i as f64 - mean_x;
        sxy += dx * (v - mean_y);
        sxx += dx * dx;
    }
    sxy / sxx
}

/// The feasibility of one grid point.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Feasibility {
    /// The largest initial task error \[m\] (the IK's reference `s` from the measured pose, in
    /// x and in z, the smaller of the two) for which the loop stays unconstrained over
    /// `intervals` (see [`feasible_error`]); 0 if even the smallest tried is not.
    pub error_m: f64,
    /// Intervals watched after the start.
    pub intervals: usize,
}

/// Bisection for the largest initial task error (the IK's reference offset by `s` along
/// x and along z from the pose at `lengths`, the arm at rest, no command) for which the
/// constrained controller stays unconstrained at every one of `intervals` intervals: no MPC
/// slack, every valve command strictly inside its box and the pump limit, nothing relaxed in
/// the IK, no supervisor event. Searched in 1e-5..0.3 m to 2 %.
///
/// # Errors
/// Controller or plant failures.
pub fn feasible_error(
    analysis: &Analysis,
    lengths: &Vector4<f64>,
    error: &ModelError,
    intervals: usize,
) -> Result<Feasibility> {
    let robot = &analysis.setup.robot;
    let (_, jacobian) = robot.pose_and_jacobian(lengths)?;
    let pinv: Matrix4x3<f64> = jacobian.transpose()
        * (jacobian * jacobian.transpose())
            .try_inverse()
            .ok_or_else(|| invalid("task Jacobian", f64::NAN, "full rank"))?;
    let limits = analysis.limits();
    let zero = Vector3::zeros();
    let (cmin, cmax) = (robot.cylinder_min(), robot.cylinder_max());
    let mut smallest: f64 = f64::INFINITY;
    for direction in [Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0)] {
        let stays = |s: f64| -> Result<bool> {
            let ik_lengths = lengths + pinv * direction * s;
            for i in 0..N {
                if ik_lengths[i] <= cmin[i] || ik_lengths[i] >= cmax[i] {
                    return Ok(false);
                }
            }
            let mut run = Loop::new(analysis, error, lengths, &ik_lengths)?;
            for _ in 0..intervals {
                if !run.step(&zero, &limits)? {
                    return Ok(false);
                }
            }
            Ok(true)
        };
        let (mut lo, mut hi) = (1e-5, 0.3);
        if !stays(lo)? {
            smallest = 0.0;
            continue;
        }
        if stays(hi)? {
            smallest = smallest.min(hi);
            continue;
        }
        while hi / lo > 1.02 {
            let mid = (lo * hi).sqrt();
            if stays(mid)? {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        smallest = smallest.min(lo);
    }
    Ok(Feasibility {
        error_m: smallest,
        intervals,
    })
}

/// Settings of [`map`].
#[derive(Debug, Clone, Serialize)]
pub struct MapSettings {
    /// Points per axis of the tau ratio x area ratio grid (log-spaced).
    pub grid: usize,
    /// tau_v,true / tau_v,model from .. to.
    pub tau_range: (f64, f64),
    /// A_true / A_model from .. to.
    pub area_range: (f64, f64),
    /// Leakage coefficients c_l \[m^3/(Pa s)\] (the leakage axis; 0 first).
    pub leakages: Vec<f64>,
    /// Intervals watched by the feasibility search.
    pub feasibility_intervals: usize,
    /// Intervals watched by each decay check after its kick (from, to).
    pub decay_window: (usize, usize),
    /// Seed of the gain check's points.
    pub seed: u64,
    /// Intervals on the model's own plant before each growth check's switch and kick.
    pub growth_kick_step: usize,
    /// Window of each growth check's fit after the kick (from, longest to).
    pub growth_window: (usize, usize),
}

impl Default for MapSettings {
    /// A 9 x 9 grid over tau ratios 1/4..64 and area ratios 1/8..8 (ratio 1 on both), Table
    /// 3.1's leakage decades, 150 intervals (3 s at 20 ms) of feasibility, decay windows of
    /// intervals 50..300 after the kick, growth checks kicked after 100 intervals (2 s) and
    /// fitted from 50 to at most 400 intervals after the kick.
    fn default() -> Self {
        Self {
            grid: 9,
            tau_range: (0.25, 64.0),
            area_range: (0.125, 8.0),
            leakages: vec![0.0, 1e-13, 1e-12, 1e-11],
            feasibility_intervals: 150,
            decay_window: (50, 300),
            seed: 19,
            growth_kick_step: 100,
            growth_window: (50, 400),
        }
    }
}

/// One grid point of the map.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct MapPoint {
    /// Index of the operating point.
    pub point: usize,
    /// The model error.
    pub error: ModelError,
    /// The loop's dominant eigenvalue.
    pub spectrum: Spectrum,
    /// The feasibility (at the first operating point's pose only).
    pub feasibility: Option<Feasibility>,
}

/// The map: operating points, gain checks, grid, simulation checks.
#[derive(Debug, Clone, Serialize)]
pub struct StabilityMap {
    /// The settings.
    pub settings: MapSettings,
    /// The operating points (the first is the scenario's start pose).
    pub points: Vec<OperatingPoint>,
    /// The MPC gain's check at each point.
    pub gain_checks: Vec<GainCheck>,
    /// Grid axes.
    pub tau_ratios: Vec<f64>,
    /// Grid axes.
    pub area_ratios: Vec<f64>,
    /// Every grid point (point, tau, area, leakage).
    pub grid: Vec<MapPoint>,
    /// Largest |rho(c_l) - rho(0)| over the leakage axis (the eigenvalues do not depend on it).
    pub leakage_radius_change: f64,
    /// The simulation checks.
    pub decay_checks: Vec<DecayCheck>,
    /// The growth checks at unstable grid points (see [`map`]).
    pub growth_checks: Vec<GrowthCheck>,
    /// Every eigenvalue (modulus, argument) of the loop without model error, per point.
    pub nominal_eigenvalues: Vec<Vec<(f64, f64)>>,
}

fn log_spaced(range: (f64, f64), n: usize) -> Vec<f64> {
    if n == 1 {
        return vec![(range.0 * range.1).sqrt()];
    }
    (0..n)
        .map(|i| range.0 * (range.1 / range.0).powf(i as f64 / (n - 1) as f64))
        .collect()
}

/// Intervals into a side at which it is linearised (0.5 s at 20 ms: the start of the side's
/// motion has settled).
pub const LEAD: usize = 25;

/// The operating points of the scenario's square: each side linearised [`LEAD`] intervals
/// after its first corner, moving along it, at the loop's state there (the cascade run on the
/// nominal plant from the start). A
/// scenario that is not a square gives its start pose moving +x at 0.1 m/s.
///
/// # Errors
/// Controller, IK or plant failures.
pub fn square_points(analysis: &Analysis) -> Result<Vec<OperatingPoint>> {
    let start = analysis.setup.initial_lengths;
    let (side, speed, ccw) = match &analysis.setup.scenario.operator {
        crate::operator::OperatorScript::Square {
            side_m,
            speed_m_s,
            counter_clockwise,
            ..
        } => (*side_m, *speed_m_s, *counter_clockwise),
        _ => {
            return Ok(vec![analysis.operating_point(
                "start +x",
                start,
                Vector3::new(0.1, 0.0, 0.0),
                None,
            )?]);
        }
    };
    let sides: [(&str, Vector3<f64>); 4] = if ccw {
        [
            ("+x", Vector3::new(speed, 0.0, 0.0)),
            ("+z", Vector3::new(0.0, speed, 0.0)),
            ("-x", Vector3::new(-speed, 0.0, 0.0)),
            ("-z", Vector3::new(0.0, -speed, 0.0)),
        ]
    } else {
        [
            ("+z", Vector3::new(0.0, speed, 0.0)),
            ("+x", Vector3::new(speed, 0.0, 0.0)),
            ("-z", Vector3::new(0.0, -speed, 0.0)),
            ("-x", Vector3::new(-speed, 0.0, 0.0)),
        ]
    };
    let limits = analysis.limits();
    let mut run = Loop::new(analysis, &ModelError::NONE, &start, &start)?;
    let steps = (side / speed / analysis.h()).round() as usize;
    let lead = LEAD.min(steps);
    let mut points = Vec::new();
    for (k, (name, command)) in sides.iter().enumerate() {
        for _ in 0..lead {
            run.step(command, &limits)?;
        }
        let lengths = Vector4::from(run.plant.lengths());
        let label = if k == 0 {
            format!("side 1 {name}")
        } else {
            format!("side {} {name}", k + 1)
        };
        let ik = run.controller.ik().clone();
        points.push(analysis.operating_point(&label, lengths, *command, Some(&ik))?);
        for _ in lead..steps {
            run.step(command, &limits)?;
        }
    }
    Ok(points)
}

/// The map of `settings` at `points`: the spectral radius at every grid point, the leakage
/// axis, the feasibility at the first point's pose, decay checks by simulation at the first
/// point (no error, the smallest and largest tau ratio, the grid's last stable and first
/// unstable tau ratio at area ratio 1, both area extremes, and the largest leakage), and
/// growth checks ([`simulate_growth`]) at the grid's first unstable and largest tau ratio at
/// area ratio 1 (when unstable), at the point farthest from a flow reversal (the largest
/// smallest |L_dot|). Unstable area ratios get none: the plant's area cannot be switched in
/// steady motion without a jump of L_dot = Q / A, and from rest their flows reverse at once.
///
/// # Errors
/// A grid of zero points or non-positive ranges, or a failure of a linearisation or a run.
pub fn map(
    analysis: &Analysis,
    points: &[OperatingPoint],
    settings: &MapSettings,
) -> Result<StabilityMap> {
    if settings.grid == 0 || settings.grid > 200 {
        return Err(invalid(
            "grid",
            settings.grid as f64,
            "1..=200 points per axis",
        ));
    }
    for (field, (a, b)) in [
        ("tau_range", settings.tau_range),
        ("area_range", settings.area_range),
    ] {
        if !(a > 0.0 && b >= a && b.is_finite()) {
            return Err(invalid(field, a, "0 < from <= to, finite"));
        }
    }
    if points.is_empty() {
        return Err(invalid("points", 0.0, "at least one operating point"));
    }
    let tau_ratios = log_spaced(settings.tau_range, settings.grid);
    let area_ratios = log_spaced(settings.area_range, settings.grid);
    let mut linear = Vec::with_capacity(points.len());
    for (k, point) in points.iter().enumerate() {
        linear.push(analysis.linearise(point, settings.seed + k as u64)?);
    }
    let start = Vector4::from(points[0].lengths);
    let mut grid = Vec::new();
    let mut leakage_radius_change: f64 = 0.0;
    for (p, lin) in linear.iter().enumerate() {
        for &tau_ratio in &tau_ratios {
            for &area_ratio in &area_ratios {
                let mut base = f64::NAN;
                for &leakage in &settings.leakages {
                    let error = ModelError {
                        tau_ratio,
                        area_ratio,
                        leakage,
                    };
                    let spectrum = lin.spectrum(&error)?;
                    if base.is_nan() {
                        base = spectrum.radius;
                    }
                    leakage_radius_change =
                        leakage_radius_change.max((spectrum.radius - base).abs());
                    let feasibility = (p == 0 && leakage == settings.leakages[0])
                        .then(|| {
                            feasible_error(analysis, &start, &error, settings.feasibility_intervals)
                        })
                        .transpose()?;
                    grid.push(MapPoint {
                        point: p,
                        error,
                        spectrum,
                        feasibility,
                    });
                }
            }
        }
    }

    // Decay checks at the first point.
    let radius_at = |error: &ModelError| linear[0].spectrum(error);
    let mut errors = vec![ModelError::NONE];
    let at_unit_area: Vec<(f64, f64)> = tau_ratios
        .iter()
        .map(|&t| {
            let e = ModelError {
                tau_ratio: t,
                ..ModelError::NONE
            };
            radius_at(&e).map(|s| (t, s.radius))
        })
        .collect::<Result<_>>()?;
    let mut push = |e: ModelError| {
        if !errors.contains(&e) {
            errors.push(e);
        }
    };
    let with_tau = |t: f64| ModelError {
        tau_ratio: t,
        ..ModelError::NONE
    };
    push(with_tau(tau_ratios[0]));
    if let Some((t, _)) = at_unit_area.iter().rev().find(|(_, r)| *r < 1.0) {
        push(with_tau(*t));
    }
    if let Some((t, _)) = at_unit_area.iter().find(|(_, r)| *r > 1.0) {
        push(with_tau(*t));
    }
    push(with_tau(tau_ratios[tau_ratios.len() - 1]));
    let along_area: Vec<(f64, f64)> = area_ratios
        .iter()
        .map(|&a| {
            let e = ModelError {
                area_ratio: a,
                ..ModelError::NONE
            };
            radius_at(&e).map(|s| (a, s.radius))
        })
        .collect::<Result<_>>()?;
    // The last stable and first unstable area ratio below 1 (the boundary on the small side).
    let below: Vec<&(f64, f64)> = along_area.iter().filter(|(a, _)| *a < 1.0).collect();
    if let Some(((a0, _), (a1, _))) = below
        .windows(2)
        .find(|w| (w[0].1 - 1.0) * (w[1].1 - 1.0) < 0.0)
        .map(|w| (*w[0], *w[1]))
    {
        for a in [a0, a1] {
            push(ModelError {
                area_ratio: a,
                ..ModelError::NONE
            });
        }
    }
    for a in [area_ratios[0], area_ratios[area_ratios.len() - 1]] {
        push(ModelError {
            area_ratio: a,
            ..ModelError::NONE
        });
    }
    if let Some(&leak) = settings.leakages.iter().rev().find(|l| **l > 0.0) {
        push(ModelError {
            leakage: leak,
            ..ModelError::NONE
        });
    }
    let kick = [1e-6, -1e-6, 1e-6, -1e-6];
    let mut decay_checks = Vec::new();
    for error in &errors {
        let radius = radius_at(error)?.radius;
        decay_checks.push(simulate_decay(
            analysis,
            &points[0],
            radius,
            error,
            kick,
            LEAD,
            settings.decay_window,
        )?);
    }
    // Growth checks at the unstable tau ratios, at the point farthest from a flow reversal.
    let smallest_speed = |p: &OperatingPoint| {
        p.cylinder_velocity
            .iter()
            .fold(f64::INFINITY, |m, v| m.min(v.abs()))
    };
    let steady = (0..points.len())
        .max_by(|&a, &b| smallest_speed(&points[a]).total_cmp(&smallest_speed(&points[b])))
        .unwrap_or(0);
    let mut unstable_taus: Vec<f64> = Vec::new();
    if let Some((t, _)) = at_unit_area.iter().find(|(_, r)| *r > 1.0) {
        unstable_taus.push(*t);
    }
    if let Some(&(t, r)) = at_unit_area.last()
        && r > 1.0
        && !unstable_taus.contains(&t)
    {
        unstable_taus.push(t);
    }
    let mut growth_checks = Vec::new();
    for t in unstable_taus {
        let error = with_tau(t);
        growth_checks.push(simulate_growth(
            analysis,
            &points[steady],
            linear[steady].spectrum(&error)?.radius,
            &error,
            1e-8,
            settings.growth_kick_step,
            settings.growth_window.0,
            settings.growth_window.1,
        )?);
    }
    Ok(StabilityMap {
        settings: settings.clone(),
        points: points.to_vec(),
        gain_checks: linear.iter().map(|l| l.gain_check).collect(),
        tau_ratios,
        area_ratios,
        grid,
        leakage_radius_change,
        decay_checks,
        growth_checks,
        nominal_eigenvalues: linear
            .iter()
            .map(|l| l.eigenvalues(&ModelError::NONE))
            .collect::<Result<_>>()?,
    })
}
