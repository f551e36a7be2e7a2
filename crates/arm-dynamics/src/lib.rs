//! Euler-Lagrange rigid-body dynamics of the manipulator (eqs 2.40-2.57) and the equivalent cylinder forces (eqs 3.49-3.56).
//!
//! This crate is being built; see the open issue "The arm: kinematics and dynamics". It exports nothing yet.
