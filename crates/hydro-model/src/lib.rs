//! Nonlinear hybrid hydraulic model of cylinders, valves and a load-sensing pump (thesis eqs 3.1-3.17) and the first-order control model (eqs 3.24-3.26).
//!
//! This crate is being built; see the open issue "The workspace, and the nonlinear hydraulic plant". It exports nothing yet.
