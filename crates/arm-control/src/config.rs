//! The controller's settings: [`ControllerConfig`] holds the control interval, the IK
//! ([`ik_qp::IkConfig`]), the MPC ([`MpcSettings`], thesis section 3.4), the supervisor
//! ([`crate::supervisor::SupervisorConfig`]), the estimator ([`EstimatorKind`]) and the sensors'
//! data sheet ([`SensorSpec`]). Every struct is serde (RON in `scenarios/`), rejects unknown fields
//! and documents its defaults; [`ControllerConfig::validate`] checks every value and names the
//! field.

use ik_qp::IkConfig;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::estimator::EstimatorKind;
pub use crate::measurement::SensorSpec;
use crate::path::TaskPath;
use crate::shaping::CommandShaping;
use crate::supervisor::SupervisorConfig;
use crate::worksite::Worksite;

/// The MPC of section 3.4 in the thesis's terms; SI units, weights as in eqs 4.1-4.2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpcSettings {
    /// Horizon N \[steps\]. Thesis: 10.
    pub horizon: usize,
    /// Q on each cylinder length \[1/m^2\]. Thesis: 1000.
    pub length_weight: f64,
    /// Q on each valve flow \[1/(m^3/s)^2\]. Thesis: 1e6.
    pub flow_weight: f64,
    /// R on each flow reference. Thesis: 1.
    pub input_weight: f64,
    /// S, the move suppression on each flow reference change (eq 3.68). Thesis: 1e6.
    pub rate_weight: f64,
    /// Lambda, the quadratic penalty of the state-box slacks (eq 3.73). Thesis: 1e5.
    pub slack_weight: f64,
    /// Largest flow reference of each valve \[m^3/s\]. `None`: what the valve passes fully open at
    /// the nominal margin, c_d w_a x_v,max sqrt(2 dP_LS / rho).
    pub valve_flow_limit: Option<f64>,
    /// Limit on the sum of |flow references| (eqs 3.63-3.66) \[m^3/s\]. Thesis: Q_p,max = 5e-4.
    pub pump_flow_limit: f64,
    /// The QP solver settings (mpc-core's defaults unless set).
    pub solver: mpc_core::SolverSettings,
}

impl Default for MpcSettings {
    /// The thesis's section 4.2 values.
    fn default() -> Self {
        Self {
            horizon: 10,
            length_weight: 1000.0,
            flow_weight: 1.0e6,
            input_weight: 1.0,
            rate_weight: 1.0e6,
            slack_weight: 1.0e5,
            valve_flow_limit: None,
            pump_flow_limit: 5.0e-4,
            solver: mpc_core::SolverSettings::default(),
        }
    }
}

impl MpcSettings {
    /// Checks every value; the error names the field (`mpc.<field>`).
    pub fn validate(&self) -> Result<()> {
        if self.horizon == 0 {
            return Err(Error::invalid("mpc.horizon", 0.0, "at least 1 step"));
        }
        for (field, v) in [
            ("mpc.length_weight", self.length_weight),
            ("mpc.flow_weight", self.flow_weight),
            ("mpc.input_weight", self.input_weight),
            ("mpc.rate_weight", self.rate_weight),
            ("mpc.slack_weight", self.slack_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(field, v, "a finite weight >= 0"));
            }
        }
        // The QP's Hessian in the inputs is R + S (with S's differences): without either
        // weight it is singular, and the MPC is not well posed.
        if self.input_weight + self.rate_weight <= 0.0 {
            return Err(Error::invalid(
                "mpc.input_weight + mpc.rate_weight",
                self.input_weight + self.rate_weight,
                "> 0 (R + S must be positive definite)",
            ));
        }
        if let Some(limit) = self.valve_flow_limit {
            check_positive("mpc.valve_flow_limit", limit)?;
        }
        check_positive("mpc.pump_flow_limit", self.pump_flow_limit)?;
        self.solver.validate().map_err(|e| Error::Invalid {
            field: "mpc.solver".into(),
            value: f64::NAN,
            expected: e.to_string(),
        })
    }
}

/// Everything the cartesian controller is configured with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Control interval h \[s\].
    pub control_interval_s: f64,
    /// The IK (ik-qp settings). Its `interval` and `horizon` must equal `control_interval_s` and
    /// `mpc.horizon`. Without `limits.total_flow_max`, the IK shares the MPC's pump limit.
    #[serde(default)]
    pub ik: IkConfig,
    /// The MPC. Default: the thesis's section 4.2.
    #[serde(default)]
    pub mpc: MpcSettings,
    /// Fault detection and safe stop. Default: [`SupervisorConfig::default`].
    #[serde(default)]
    pub supervisor: SupervisorConfig,
    /// Length and velocity estimation. Default: finite differences (the thesis).
    #[serde(default)]
    pub estimator: EstimatorKind,
    /// The sensors' nominal noise. Default: none (exact sensors).
    #[serde(default)]
    pub sensors: SensorSpec,
    // The operator look-ahead and predefined paths.
    /// A shaping of the operator's command (a delay, moving averages; [`crate::shaping`]) whose
    /// known future the IK is solved at over the whole horizon (ignored on a predefined path,
    /// which is followed as it is). Default: none.
    #[serde(default)]
    pub shaping: CommandShaping,
    /// A predefined path of the tool ([`crate::path`]): the controller follows it from the pose
    /// it starts at, with the IK re-solved over the whole horizon at the path's future
    /// references, and ignores the joystick's motion (the joystick still has to be neutral for a
    /// restart after a safe stop). Default `None`: the operator's joystick drives the arm.
    #[serde(default)]
    pub path: Option<TaskPath>,
    /// The work-site functions (the tool's mass from the pressures; [`crate::worksite`]).
    /// Default: all off.
    #[serde(default)]
    pub worksite: Worksite,
}

/// Most control steps the horizon may span (the IK and MPC buffers are sized by it).
pub const MAX_HORIZON: usize = 1000;

fn check_positive(field: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(field, value, "a finite positive number"))
    }
}

impl ControllerConfig {
    /// The thesis's settings at control interval `h` \[s\] (IK interval set to match).
    pub fn thesis(h: f64) -> Self {
        Self {
            control_interval_s: h,
            ik: IkConfig {
                interval: h,
                ..IkConfig::default()
            },
            mpc: MpcSettings::default(),
            supervisor: SupervisorConfig::default(),
            estimator: EstimatorKind::default(),
            sensors: SensorSpec::default(),
            shaping: CommandShaping::default(),
            path: None,
            worksite: Worksite::default(),
        }
    }

    /// Checks every value and the consistency between the parts; the error names the field.
    pub fn validate(&self) -> Result<()> {
        check_positive("control_interval_s", self.control_interval_s)?;
        // A denormal or tiny interval makes every rate in the controller overflow.
        if self.control_interval_s < 1e-6 {
            return Err(Error::invalid(
                "control_interval_s",
                self.control_interval_s,
                "at least 1e-6 s",
            ));
        }
        self.sensors.validate()?;
        self.estimator.validate()?;
        self.ik.validate().map_err(|e| Error::Invalid {
            field: "ik".into(),
            value: f64::NAN,
            expected: e.to_string(),
        })?;
        if (self.ik.interval - self.control_interval_s).abs() > 1e-12 * self.control_interval_s {
            return Err(Error::invalid(
                "ik.interval",
                self.ik.interval,
                format!(
                    "the control interval control_interval_s = {}",
                    self.control_interval_s
                ),
            ));
        }
        self.mpc.validate()?;
        if self.mpc.horizon > MAX_HORIZON {
            return Err(Error::invalid(
                "mpc.horizon",
                self.mpc.horizon as f64,
                format!("at most {MAX_HORIZON} steps"),
            ));
        }
        if self.ik.horizon != self.mpc.horizon {
            return Err(Error::invalid(
                "ik.horizon",
                self.ik.horizon as f64,
                format!("the MPC horizon mpc.horizon = {}", self.mpc.horizon),
            ));
        }
        self.supervisor.validate()?;
        self.shaping.validate()?;
        if let Some(path) = &self.path {
            path.validate("path")?;
        }
        self.worksite.validate()
    }
}
