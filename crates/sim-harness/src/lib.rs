//! Closed-loop simulation of the hydraulic arm: scenarios, plant, sensors, controller, metrics and result files.
//!
//! This crate is being built; see the open issue "The closed loop". It exports nothing yet.
