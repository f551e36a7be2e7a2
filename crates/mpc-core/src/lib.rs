//! Embeddable linear model predictive control (thesis sections 2.4 and 3.4).
//!
//! This crate is being built; see the open issue "mpc-core". It exports nothing yet.
