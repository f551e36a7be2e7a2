//! Closed-loop simulation of the hydraulic arm: scenarios, plant, sensors, controller, metrics and
//! result files.
//!
//! This crate composes the others; `xtask` reaches every library of the workspace through the
//! re-exports below, so the command line depends on this crate and `sensitivity` only.
//!
//! Modules:
//! - [`step`]: the thesis's open-loop step test of one actuator (eqs 3.18-3.19) with the
//!   spool-controlled, flow-controlled and first-order models, and its metrics (rise time,
//!   eq 3.23 RMSE, plausibility), as used by `cargo xtask step` and the sensitivity study.
//! - [`study`]: the hydraulic sensitivity study (sections 3.1.2-3.1.3, Table 3.1, eqs
//!   3.20-3.23): the step test as a model over the ten Table 3.1 parameters, OAT for both
//!   valve variants and Morris screening, as used by `cargo xtask oat` and `cargo xtask morris`.
//!
//! The closed loop itself is being built (see the open issue "The closed loop").

pub use arm_dynamics;
pub use arm_kinematics;
pub use hydro_model;
pub use ik_qp;
pub use mpc_core;
pub use sensitivity;

pub mod closed_loop;
pub mod error;
pub mod estimator;
pub mod operator;
pub mod scenario;
pub mod sensors;
pub mod step;
pub mod study;

pub use error::Error;
