//! Closed-loop simulation of the hydraulic arm: scenarios, plant, sensors, controller, metrics and
//! result files.
//!
//! This crate composes the others; `xtask` reaches every library of the workspace through the
//! re-exports below, so the command line depends on this crate and `sensitivity` only.
//!
//! The closed loop itself is being built (see the open issue "The closed loop").

pub use arm_dynamics;
pub use arm_kinematics;
pub use hydro_model;
pub use ik_qp;
pub use mpc_core;
pub use sensitivity;

pub mod error;
pub mod estimator;
pub mod operator;
pub mod sensors;

pub use error::Error;
