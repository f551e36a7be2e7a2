//! Constrained differential inverse kinematics in cylinder space, with a null-space objective and
//! closed-loop (CLIK) feedback, for the four-link hydraulic manipulator (thesis sections 2.2.3-2.2.6
//! and 3.3.1).
//!
//! Every control interval the operator's task-velocity command (x, z, pitch rates), the measured
//! cylinder lengths and the task reference become the cylinder-velocity reference `L_dot_ref`,
//! plus, for the MPC horizon, cylinder-length targets and valve-flow targets `Q = A_c L_dot`.
//!
//! Main types:
//! * [`IkController`]: the per-step controller of the closed loop (reference integration, CLIK,
//!   QP, horizon references), allocation-free per step;
//! * [`IkQp`]: the QP itself on plain matrices (`J_bar`, pose, lengths, limits, task velocity);
//! * [`DenseQp`]: the small dense QP solver (Goldfarb-Idnani dual active set) underneath;
//! * [`IkConfig`]: the settings, with documented defaults; [`ControlMode`], [`HorizonMode`];
//! * [`CylinderKinematics`]: what the IK needs from the arm (stroke box, pose, `J_bar`),
//!   implemented for [`arm_kinematics::Robot`].
//!
//! Thesis equations implemented: 2.30 (pseudo-inverse, [`pseudo_inverse`]), 2.31 (QP form of the
//! solver), 2.33 and 3.30 (task cost, factor convention corrected), 2.34-2.35 (damped least
//! squares, [`Damping`]), 2.36-2.39 and 3.31 (null-space projector and secondary objective, sign
//! checked), 3.27-3.29 (position and velocity limits in both spaces, merged into intervals),
//! 3.71-3.73 (slack relaxation of the cartesian rows), 3.32 (CLIK PI feedback, with anti-windup,
//! [`Clik`]), and the reference generation and control modes of section 3.5. Beyond the thesis,
//! each off by default: task-row weights ([`IkConfig::task_weights`]), a braking time for the
//! position limits ([`Limits::braking_time`]), a margin from the end stops
//! ([`Limits::stroke_margin`]) and a total-flow budget ([`Limits::total_flow_max`]), which keep a
//! lagging, noisy, pump-limited arm at its limits. The formulation, the
//! corrected factors and signs, the infeasibility handling and the anti-windup are derived in
//! `docs/ik.md`.
//!
//! Units are SI throughout: lengths m, angles rad, velocities m/s and rad/s, areas m^2, flows
//! m^3/s.

mod clik;
mod config;
mod controller;
mod error;
mod formulation;
mod kinematics;
mod mode;
mod qp;

pub use clik::{Clik, task_error, wrap_angle};
pub use config::{
    ClikConfig, Damping, IkConfig, Limits, NullSpaceConfig, NullSpaceObjective, ReferenceConfig,
    SlackConfig,
};
pub use controller::{CylinderAreas, CylinderKinematics, IkController, IkStep, TaskReference};
pub use error::Error;
pub use formulation::{
    Binding, ConstraintReport, EXTRA_ROWS, ExtraRow, IkInput, IkQp, IkSolution, LimitKind, ROWS,
    VARIABLES, damping_factor, null_space_projector, pseudo_inverse,
};
pub use mode::{ControlMode, HorizonMode};
pub use qp::{DenseQp, QpError};
