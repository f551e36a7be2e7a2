//! The unified controller's own settings ([`UnifiedSettings`]) and the choice between it and the
//! cascade ([`ControllerKind`]). Everything else (horizon, rate and slack weights, valve and pump
//! limits, the solver, the cartesian box, the stroke margin, the null-space target) comes from
//! the [`crate::ControllerConfig`] the cascade reads, so that the two controllers of one scenario
//! differ only in how they are built.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Which controller a scenario runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub enum ControllerKind {
    /// The CLIK-QP + cylinder MPC cascade of thesis section 3.5 ([`crate::CartesianController`]).
    /// The default: every scenario without the field runs it.
    #[default]
    Cascade,
    /// One task-space MPC over the cylinder states, solved by real-time iteration
    /// ([`crate::unified::UnifiedController`]).
    Unified(UnifiedSettings),
}

/// The settings of the unified task-space MPC that the cascade has no counterpart for (SI units).
///
/// The cost over stages k = 1..N is
/// `sum_k (y_k - r_k)' W_task (y_k - r_k) + (L_k - L_d)' W_sec (L_k - L_d) + Q_k' w_q Q_k`
/// plus the MPC's `R` and `S` on the flow references, with `y_k` the tool pose (x, z, pitch)
/// linearised stage by stage, `r_k` the operator's command integrated over the horizon, `L_d`
/// the null-space target and `W_sec = secondary_weight * ik.null_space.weights` (when the IK's
/// null-space objective is enabled).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UnifiedSettings {
    /// `W_task`: weight of the tool's tracking error (x, z, pitch) \[1/m^2, 1/m^2, 1/rad^2\].
    /// Default (3000, 3000, 300), tuned on the nominal square against the thesis's move
    /// suppression S = 1e6: ten times more makes the plan chatter against the pump limit, three
    /// times less tracks no better (docs/unified-mpc.md).
    pub task_weight: [f64; 3],
    /// Scale of the secondary (null-space) cost on the cylinder lengths \[1/m^2\] per unit of
    /// `ik.null_space.weights`. Default 0.1 (with the thesis's weights 100, 100, 1, 1: 10 on the
    /// boom and the first arm cylinder), small against `task_weight`, so it only acts in the
    /// redundant direction.
    pub secondary_weight: f64,
    /// `w_q`: weight on the predicted valve flows \[1/(m^3/s)^2\]. Default 0.
    pub flow_weight: f64,
    /// Gain of the flow-disturbance estimate per control interval \[-\], in \[0, 1\]: each step the
    /// estimated offset w of each cylinder (L_dot = (Q + w) / A_c) moves by this fraction of the
    /// one-step prediction error A_c (L_measured - L_predicted) / h. It is the integral action
    /// that removes the steady error of gravity and leakage. 0 disables it. Default 0.05 (a
    /// time constant of 20 intervals).
    pub disturbance_gain: f64,
    /// Largest estimated flow offset, as a fraction of each valve's flow limit \[-\]. Default 0.3.
    pub disturbance_limit: f64,
    // The open-loop comparison.
    /// The unified counterpart of the cascade's open-loop IK (`ik.clik.enabled: false`, thesis
    /// section 4.2.2): every QP starts from the lengths the controller's own model predicted
    /// for this step (from the last start state and the command sent) instead of the measured
    /// ones, so the measured pose feeds nothing back; the measurement still goes to the
    /// supervisor, and a restart after a safe stop starts again at the measured lengths. The
    /// disturbance model, whose input is the measured prediction error, must then be off
    /// (`disturbance_gain: 0`). Default false (docs/unified-mpc.md argues the choice).
    pub open_loop: bool,
}

impl Default for UnifiedSettings {
    fn default() -> Self {
        Self {
            task_weight: [3000.0, 3000.0, 300.0],
            secondary_weight: 0.1,
            flow_weight: 0.0,
            disturbance_gain: 0.05,
            disturbance_limit: 0.3,
            open_loop: false,
        }
    }
}

impl UnifiedSettings {
    /// Checks every value; the error names the field (`controller.<field>`).
    pub fn validate(&self) -> Result<()> {
        for (j, w) in self.task_weight.iter().enumerate() {
            if !(w.is_finite() && *w >= 0.0) {
                return Err(Error::invalid(
                    format!("controller.task_weight[{j}]"),
                    *w,
                    "a finite weight >= 0",
                ));
            }
        }
        if self.task_weight.iter().all(|w| *w == 0.0) {
            return Err(Error::invalid(
                "controller.task_weight",
                0.0,
                "at least one positive weight",
            ));
        }
        for (field, v) in [
            ("controller.secondary_weight", self.secondary_weight),
            ("controller.flow_weight", self.flow_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(field, v, "a finite weight >= 0"));
            }
        }
        for (field, v) in [
            ("controller.disturbance_gain", self.disturbance_gain),
            ("controller.disturbance_limit", self.disturbance_limit),
        ] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(Error::invalid(field, v, "a number in [0, 1]"));
            }
        }
        if self.open_loop && self.disturbance_gain != 0.0 {
            return Err(Error::invalid(
                "controller.disturbance_gain",
                self.disturbance_gain,
                "0 with `open_loop: true` (the open loop measures no prediction error to estimate a disturbance from)",
            ));
        }
        Ok(())
    }
}
