//! Generic sensitivity analysis: OAT and Morris screening (thesis eqs 2.58-2.60, 3.20-3.22).
//!
//! This crate is being built; see the open issue "Sensitivity analysis". It exports nothing yet.
