//! Constrained differential inverse kinematics in cylinder space with a null-space objective and closed-loop (CLIK) feedback (eqs 2.27-2.39, 3.27-3.32).
//!
//! This crate is being built; see the open issue "ik-qp". It exports nothing yet.
