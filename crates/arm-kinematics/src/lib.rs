//! Kinematics of the four-link hydraulic manipulator: DH forward kinematics (eqs 2.19-2.20), the geometric Jacobian (eq 2.26) and the cylinder-joint linkage maps (eqs 3.33-3.48).
//!
//! This crate is being built; see the open issue "The arm: kinematics and dynamics". It exports nothing yet.
