//! Settings of the IK: interval, horizon, limits, null-space objective, damping, CLIK, slacks.
//!
//! All values SI. Every struct rejects unknown fields and has documented defaults; call
//! [`IkConfig::validate`] right after loading (the constructors of this crate call it too).

use serde::{Deserialize, Serialize};

use crate::Error;
use crate::mode::{ControlMode, HorizonMode};

/// Everything the IK needs to know that is not the robot or the measurements.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IkConfig {
    /// Control interval h \[s\]. Default 0.01 (100 Hz; the thesis's 10-20 ms range).
    pub interval: f64,
    /// MPC horizon N \[steps\] for the length and flow targets. Default 10 (thesis section 4.2).
    pub horizon: usize,
    /// Control mode (section 3.5). Default all task DOF in the base frame.
    pub mode: ControlMode,
    /// How the horizon references are made. Default: integrate one solve.
    pub horizon_mode: HorizonMode,
    /// Weights (x, z, pitch) of the task rows in the primary cost
    /// `|W_t (J_bar L_dot - x_dot)|^2` \[1, 1, m/rad\]. Default (1, 1, 1): the thesis's unweighted
    /// eq 3.30, where a pitch-rate error of 1 rad/s costs as much as a position-rate error of
    /// 1 m/s. When the three rates cannot all be realised (a cylinder at its end stop, a
    /// velocity limit), the least-squares compromise follows these weights: a small pitch
    /// weight keeps the tool on its path and lets the pitch give.
    pub task_weights: [f64; 3],
    /// Position and velocity limits (eqs 3.27-3.28).
    pub limits: Limits,
    /// The null-space objective (eq 3.31).
    pub null_space: NullSpaceConfig,
    /// Damped least squares near singular configurations (eq 2.34).
    pub damping: Damping,
    /// Closed-loop IK (eq 3.32).
    pub clik: ClikConfig,
    /// Slack penalties of the cartesian rows (eqs 3.71-3.73).
    pub slack: SlackConfig,
    /// Operator reference handling.
    pub reference: ReferenceConfig,
    /// How far outside the stroke box a measured length may lie before it is rejected \[m\].
    /// Default 0.002 (ten standard deviations of the thesis's 0.0002 m sensor noise).
    pub stroke_tolerance: f64,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            interval: 0.01,
            horizon: 10,
            mode: ControlMode::default(),
            horizon_mode: HorizonMode::default(),
            task_weights: [1.0; 3],
            limits: Limits::default(),
            null_space: NullSpaceConfig::default(),
            damping: Damping::default(),
            clik: ClikConfig::default(),
            slack: SlackConfig::default(),
            reference: ReferenceConfig::default(),
            stroke_tolerance: 0.002,
        }
    }
}

/// Limits in task and cylinder space (eqs 3.27-3.28).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Cartesian box minimum (x, z, pitch) [m, m, rad]. Default (0.5, -2.5, -4.0): a generous box
    /// around the default machine's reachable set (x 0.62..4.88 m, z -1.88..4.87 m, pitch
    /// -2.48..3.55 rad over its stroke box) that keeps the tool in front of the machine; scenarios
    /// set the real one.
    pub cartesian_min: [f64; 3],
    /// Cartesian box maximum (x, z, pitch) [m, m, rad]. Default (6.0, 5.5, 4.0).
    pub cartesian_max: [f64; 3],
    /// Task velocity limit (x, z, pitch) [m/s, m/s, rad/s], symmetric. Default (0.5, 0.5, 0.5).
    pub cartesian_velocity_max: [f64; 3],
    /// Cylinder velocity limit per cylinder [m/s], symmetric. Default 0.2 each: below the 0.25 m/s
    /// at which one 50 mm-bore cylinder (A_C1 = 1.963e-3 m^2) alone takes the whole pump flow
    /// Qp_max = 5e-4 m^3/s.
    pub cylinder_velocity_max: [f64; 4],
    /// Braking time T_b \[s\] over which a position limit becomes a velocity bound:
    /// `(x_max - x) / max(h, T_b)` for the cartesian box and the strokes alike. Default 0, which
    /// gives the thesis's one-interval bound of eq 3.27, `(x_max - x) / h`. That bound assumes the
    /// commanded velocity is realised within one interval; the hydraulics follow their flow
    /// reference with the valve lag tau_v (0.125 s in `scenarios/hydraulics/arm.ron`) and the MPC
    /// adds its own, so an arm driven at full speed into a wall overshoots it by roughly
    /// `v tau_v`. A braking time of the order of that lag makes the bound a velocity damper (the
    /// commanded speed decays as `exp(-t / T_b)` towards the limit), so the wall holds.
    pub braking_time: f64,
    /// Margin kept from each end stop by the commands \[m\]: the QP's stroke bounds and the
    /// horizon's length targets use `[L_min + margin, L_max - margin]` (the measurement check
    /// still uses the true stroke). Default 0 (eq 3.27: the stroke itself). With measurement
    /// noise a command box that ends at the stop rectifies the noise: a sample just inside
    /// allows a small velocity into the stop, one beyond it forbids motion out of it, and the
    /// mean is a flow into the stop, which stalls the cylinder against it until its chamber
    /// reaches the relief pressure (and the load-sensing pump its maximum). A margin of a few
    /// noise standard deviations lets the cylinder rest just off the stop instead.
    pub stroke_margin: f64,
    /// Total-flow budget of the commanded cylinder velocities \[m^3/s\]:
    /// `sum_i A_i(sign L_dot_i) |L_dot_i| <= Q_max`, the pump limit of eq 3.63 seen from the IK.
    /// When the solution asks for more, it is scaled down as a whole (direction kept, so the tool
    /// still moves along the commanded path, only slower) and the task coordinates it no longer
    /// realises are reported saturated. `None` (default): no budget here; the closed-loop
    /// harness fills it from the MPC's pump flow limit.
    pub total_flow_max: Option<f64>,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            cartesian_min: [0.5, -2.5, -4.0],
            cartesian_max: [6.0, 5.5, 4.0],
            cartesian_velocity_max: [0.5, 0.5, 0.5],
            cylinder_velocity_max: [0.2; 4],
            braking_time: 0.0,
            stroke_margin: 0.0,
            total_flow_max: None,
        }
    }
}

/// The secondary objective of eq 3.31.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NullSpaceConfig {
    /// Whether the null-space terms enter the cost. Default true.
    pub enabled: bool,
    /// Diagonal of W, the penalty per cylinder \[1\]. Default (100, 100, 1, 1) (eq 4.3).
    pub weights: [f64; 4],
    /// L_desired \[m\]; `None` (default) takes the initial configuration (thesis section 4.2.1).
    pub desired_lengths: Option<[f64; 4]>,
    /// Gain k [1/s] of the null-space pull `P L_dot = -k (L - L_desired)`. Default 1, which is
    /// what eq 3.31 implies (its `L_dot_* = 2 W (L - L_desired)` carries no gain).
    pub gain: f64,
    /// What the pull descends. Default [`NullSpaceObjective::DesiredLengths`] (eq 3.31).
    pub objective: NullSpaceObjective,
}

/// The secondary objective the null-space term descends: `e_L` of the cost
/// `(P L_dot + k e_L)^T W (P L_dot + k e_L)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub enum NullSpaceObjective {
    /// The thesis's eq 3.31: `e_L = L - L_desired`, the cylinders pulled towards fixed lengths.
    #[default]
    DesiredLengths,
    /// The machine's balance (thesis 6.2, beyond its model): `e_L` is the gradient in L of
    /// `f = (x_com - x_c)^2 / 2`, `(x_com - x_c) d x_com / dL` \[m\], with x_com the centre of
    /// mass of chassis, arm, tool and payload and x_c the middle of the support polygon's chord
    /// through it (`arm_kinematics::balance`). The null space then moves the centre of mass
    /// towards the middle of the polygon, away from the edge it would tip over; the task
    /// velocity is untouched (`P` projects the pull into the null space of the selected rows).
    /// `null_space.desired_lengths` is unused.
    CentreOfMass {
        /// Payload the controller assumes at the tool's centre of mass \[kg\], >= 0.
        payload_kg: f64,
    },
}

impl Default for NullSpaceConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            weights: [100.0, 100.0, 1.0, 1.0],
            desired_lengths: None,
            gain: 1.0,
            objective: NullSpaceObjective::DesiredLengths,
        }
    }
}

/// Damped least squares (eq 2.34-2.35): the cost gains `lambda^2 |L_dot|^2`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub enum Damping {
    /// No damping (default, as the thesis's nominal runs; the default machine stays far from
    /// singular configurations over its stroke box).
    #[default]
    Off,
    /// Constant damping `lambda` [1, in units of J_bar's singular values].
    Constant {
        /// lambda.
        lambda: f64,
    },
    /// Damping only near singularities: `lambda^2 = lambda_max^2 (1 - (sigma_min / threshold)^2)`
    /// when the smallest singular value `sigma_min` of the selected `J_bar` is below `threshold`,
    /// else zero.
    Adaptive {
        /// Damping at a singular configuration.
        lambda_max: f64,
        /// The singular value below which damping starts.
        singular_value_threshold: f64,
    },
}

/// The PI task-space feedback of eq 3.32 with anti-windup.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClikConfig {
    /// Whether the feedback is on. Off reproduces the thesis's open-loop IK (section 4.2.2).
    /// Default true.
    pub enabled: bool,
    /// K_p per task coordinate [1/s]. Default (5, 5, 5): a 0.2 s error time constant, well above
    /// the 10 ms interval and slower than the valve and MPC dynamics it sits on.
    pub proportional_gain: [f64; 3],
    /// K_i per task coordinate [1/s^2]. Default (4, 4, 4): with K_p = 5 a damping ratio of 1.25 on
    /// a pure-integrator arm.
    pub integral_gain: [f64; 3],
    /// Bound on the integral's contribution |K_i int e| per coordinate [m/s, m/s, rad/s].
    /// Default (0.5, 0.5, 0.5), the default cartesian velocity limit: the integral may cancel any
    /// disturbance the arm can outrun (leakage under the thesis's Table 3.1 maxima costs a
    /// cylinder some 0.025 m/s, a tenth of a metre per second at the tool); the conditional
    /// integration, not this bound, is what stops windup at a limit.
    pub integral_limit: [f64; 3],
}

impl Default for ClikConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            proportional_gain: [5.0; 3],
            integral_gain: [4.0; 3],
            integral_limit: [0.5; 3],
        }
    }
}

/// Penalty of the cartesian-row slacks `s >= 0` in the solver form (with the 1/2):
/// `1/2 rho s^2 + mu s`. The linear part makes the penalty exact: as long as `mu` exceeds the
/// constraint's multiplier, the slack stays exactly zero whenever the constraints can all hold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlackConfig {
    /// rho [1/(m/s)^2 in cost units]. Default 1e3.
    pub quadratic_weight: f64,
    /// mu [1/(m/s) in cost units]. Default 1e3 (multipliers of the cartesian rows are of the
    /// order of the task velocity error, a few m/s at most).
    pub linear_weight: f64,
}

impl Default for SlackConfig {
    fn default() -> Self {
        Self {
            quadratic_weight: 1e3,
            linear_weight: 1e3,
        }
    }
}

/// How the operator's velocity command becomes the task reference x_ref (this crate integrates
/// it; see [`crate::IkController::step`]). Both pulls apply only with CLIK on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferenceConfig {
    /// The reference may lead the measured pose by at most this much per coordinate
    /// [m, m, rad], so that it does not run away while a limit holds the arm. Default
    /// (0.1, 0.1, 0.2).
    pub leash: [f64; 3],
    /// Whether the reference is kept inside the cartesian box. Default true.
    pub clamp_to_box: bool,
}

impl Default for ReferenceConfig {
    fn default() -> Self {
        Self {
            leash: [0.1, 0.1, 0.2],
            clamp_to_box: true,
        }
    }
}

fn invalid(field: String, value: impl std::fmt::Display, reason: &'static str) -> Error {
    Error::InvalidConfig {
        field,
        value: value.to_string(),
        reason,
    }
}

fn check_positive(field: &str, values: &[f64]) -> Result<(), Error> {
    for (index, value) in values.iter().enumerate() {
        if !(value.is_finite() && *value > 0.0) {
            return Err(invalid(
                format!("{field}[{index}]"),
                value,
                "must be positive and finite",
            ));
        }
    }
    Ok(())
}

fn check_non_negative(field: &str, values: &[f64]) -> Result<(), Error> {
    for (index, value) in values.iter().enumerate() {
        if !(value.is_finite() && *value >= 0.0) {
            return Err(invalid(
                format!("{field}[{index}]"),
                value,
                "must be non-negative and finite",
            ));
        }
    }
    Ok(())
}

impl IkConfig {
    /// Parse a RON text and validate it.
    ///
    /// # Errors
    /// [`Error::Parse`] with the parser's position, or [`Error::InvalidConfig`].
    pub fn from_ron_str(text: &str) -> Result<Self, Error> {
        let config: IkConfig = config_io::from_ron_str(text, "<IK configuration>")?;
        config.validate()?;
        Ok(config)
    }

    /// Check every value against its domain.
    ///
    /// # Errors
    /// [`Error::InvalidConfig`] naming the first offending field and its value.
    pub fn validate(&self) -> Result<(), Error> {
        if !(self.interval.is_finite() && self.interval > 0.0 && self.interval <= 1.0) {
            return Err(invalid(
                "interval".into(),
                self.interval,
                "must be in (0, 1] s",
            ));
        }
        if self.horizon == 0 || self.horizon > 1000 {
            return Err(invalid(
                "horizon".into(),
                self.horizon,
                "must be in 1..=1000 steps",
            ));
        }
        check_positive("task_weights", &self.task_weights)?;
        let limits = &self.limits;
        for j in 0..3 {
            let (low, high) = (limits.cartesian_min[j], limits.cartesian_max[j]);
            if !low.is_finite() {
                return Err(invalid(
                    format!("limits.cartesian_min[{j}]"),
                    low,
                    "must be finite",
                ));
            }
            if !(high.is_finite() && high > low) {
                return Err(invalid(
                    format!("limits.cartesian_max[{j}]"),
                    high,
                    "must be finite and above limits.cartesian_min",
                ));
            }
        }
        check_positive(
            "limits.cartesian_velocity_max",
            &limits.cartesian_velocity_max,
        )?;
        check_positive(
            "limits.cylinder_velocity_max",
            &limits.cylinder_velocity_max,
        )?;
        if !(limits.braking_time.is_finite() && (0.0..=10.0).contains(&limits.braking_time)) {
            return Err(invalid(
                "limits.braking_time".into(),
                limits.braking_time,
                "must be in [0, 10] s",
            ));
        }
        if !(limits.stroke_margin.is_finite() && limits.stroke_margin >= 0.0) {
            return Err(invalid(
                "limits.stroke_margin".into(),
                limits.stroke_margin,
                "must be non-negative and finite",
            ));
        }
        if let Some(flow) = limits.total_flow_max
            && !(flow.is_finite() && flow > 0.0)
        {
            return Err(invalid(
                "limits.total_flow_max".into(),
                flow,
                "must be positive and finite",
            ));
        }
        check_non_negative("null_space.weights", &self.null_space.weights)?;
        if let Some(desired) = &self.null_space.desired_lengths {
            check_positive("null_space.desired_lengths", desired)?;
        }
        check_non_negative("null_space.gain", &[self.null_space.gain])?;
        if let NullSpaceObjective::CentreOfMass { payload_kg } = self.null_space.objective
            && !(payload_kg.is_finite() && payload_kg >= 0.0)
        {
            return Err(invalid(
                "null_space.objective.CentreOfMass.payload_kg".into(),
                payload_kg,
                "must be non-negative and finite",
            ));
        }
        match self.damping {
            Damping::Off => {}
            Damping::Constant { lambda } => check_non_negative("damping.lambda", &[lambda])?,
            Damping::Adaptive {
                lambda_max,
                singular_value_threshold,
            } => {
                check_non_negative("damping.lambda_max", &[lambda_max])?;
                check_positive(
                    "damping.singular_value_threshold",
                    &[singular_value_threshold],
                )?;
            }
        }
        check_non_negative("clik.proportional_gain", &self.clik.proportional_gain)?;
        check_non_negative("clik.integral_gain", &self.clik.integral_gain)?;
        check_non_negative("clik.integral_limit", &self.clik.integral_limit)?;
        check_positive("slack.quadratic_weight", &[self.slack.quadratic_weight])?;
        check_non_negative("slack.linear_weight", &[self.slack.linear_weight])?;
        check_positive("reference.leash", &self.reference.leash)?;
        check_non_negative("stroke_tolerance", &[self.stroke_tolerance])?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_round_trip_through_ron() {
        let config = IkConfig::default();
        config.validate().expect("defaults are valid");
        let text = ron::to_string(&config).expect("serialises");
        assert_eq!(IkConfig::from_ron_str(&text).expect("parses"), config);
    }

    #[test]
    fn partial_file_takes_defaults() {
        let config =
            IkConfig::from_ron_str("(interval: 0.02, null_space: (weights: (1, 1, 1, 1)))")
                .expect("parses");
        assert_eq!(config.interval, 0.02);
        assert_eq!(config.null_space.weights, [1.0; 4]);
        assert_eq!(config.horizon, 10);
    }

    #[test]
    fn unknown_field_is_rejected() {
        let error = IkConfig::from_ron_str("(intervall: 0.02)").expect_err("unknown field");
        assert!(error.to_string().contains("intervall"), "{error}");
    }

    #[test]
    fn bad_value_names_field_and_value() {
        let error =
            IkConfig::from_ron_str("(limits: (cylinder_velocity_max: (0.2, 0.2, -0.1, 0.2)))")
                .expect_err("negative limit");
        let message = error.to_string();
        assert!(
            message.contains("limits.cylinder_velocity_max[2]"),
            "{message}"
        );
        assert!(message.contains("-0.1"), "{message}");

        let mut config = IkConfig::default();
        config.limits.cartesian_max[1] = config.limits.cartesian_min[1];
        assert!(
            config
                .validate()
                .expect_err("empty box")
                .to_string()
                .contains("cartesian_max[1]")
        );
        let mut config = IkConfig::default();
        config.task_weights[2] = 0.0;
        let message = config.validate().expect_err("zero weight").to_string();
        assert!(message.contains("task_weights[2]"), "{message}");
        let mut config = IkConfig::default();
        config.limits.braking_time = -0.1;
        let message = config.validate().expect_err("negative").to_string();
        assert!(
            message.contains("limits.braking_time") && message.contains("-0.1"),
            "{message}"
        );
        let mut config = IkConfig::default();
        config.limits.total_flow_max = Some(0.0);
        let message = config.validate().expect_err("zero budget").to_string();
        assert!(message.contains("limits.total_flow_max"), "{message}");
        let config = IkConfig {
            interval: f64::NAN,
            ..IkConfig::default()
        };
        assert!(
            config
                .validate()
                .expect_err("nan")
                .to_string()
                .contains("interval")
        );
    }
}
