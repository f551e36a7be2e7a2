//! The tool's mass read off the cylinder pressures ([`ToolMassEstimator`]): a payload meter that
//! runs online from the [`crate::Measurement`] (chamber pressures and lengths) and the arm
//! model, at rest and while the arm moves.
//!
//! Each interval, every cylinder whose two chamber pressures are measured gives its force
//! balance (eq 3.51 with an external payload; the piston's own inertia, 10 kg, is neglected):
//!
//! ```text
//! P_C1 A_C1 - P_C2 A_C2 - F_fric(L_dot) - F_arm(L) = m (a(L) + s b(L)) + noise
//! F_fric = F_c tanh(k L_dot) + c_v L_dot          (the nominal friction model of the hydraulics)
//! F_arm  = d/dL sum_b m_b g z_b(L)                (links and the robot file's tool)
//! ```
//!
//! with `a`, `b` the payload regressors of `arm_kinematics::balance::PayloadRegressors`: a
//! point mass m at `s` along the tool from joint 4. The mass is the weighted least-squares fit
//! of the four residuals on the regressor at the tool point (s = r_4, where the machine's
//! attachment carries it), each cylinder weighted by the inverse variance of its force noise,
//! `(A_C1^2 + A_C2^2) sigma_p^2` (0.5 bar: about 100 N); the sums are forgotten exponentially
//! over `time_constant_s`. A change of tool is detected by a CUSUM test on the standardised
//! one-sample residual of the fit: the sums then restart, so the estimate reaches a new mass
//! within a few tenths of a second instead of several time constants. The centre of mass along
//! the tool (s) comes from the two-parameter fit (m, m s) over the same sums, reported only
//! where it is observable: the payload's standard error of s below `observable_std_m`.
//!
//! A cylinder within `end_stop_band_m` of a stroke end is left out (its end stop carries load
//! the pressures do not show), and nothing is updated without all pressures of at least one
//! cylinder.

use arm_kinematics::Robot;
use nalgebra::{Matrix2, Vector2, Vector4};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::measurement::Measurement;

const N: usize = 4;

/// What the estimator knows of the cylinders (from the nominal hydraulics; the controller's
/// `MachineModel` has them all). SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CylinderForces {
    /// Cap-side areas A_C1 \[m^2\].
    pub cap_area: [f64; N],
    /// Rod-side areas A_C2 \[m^2\].
    pub rod_area: [f64; N],
    /// Friction (F_c \[N\], c_v \[N s/m\], k_tanh \[s/m\]) per cylinder.
    pub friction: [[f64; 3]; N],
    /// Stroke minimum and maximum L \[m\].
    pub stroke: [[f64; 2]; N],
}

impl CylinderForces {
    /// Cylinder `i`'s force balance \[N\]: `P_C1 A_C1 - P_C2 A_C2 - F_fric(L_dot) - arm`, with
    /// the pressures of `measurement`, its `velocity` \[m/s\] and `arm` the arm's own weight on
    /// it (`Robot::gravity_cylinder_forces`). `None` where it is not judged: a pressure missing
    /// or not finite, the velocity not finite, or `length` \[m\] within `band` \[m\] of a stroke
    /// end (the end stop carries load the pressures do not show). The tool-mass estimator and
    /// the supervisor's force balance both read this.
    #[must_use]
    pub fn residual(
        &self,
        i: usize,
        measurement: &Measurement,
        length: f64,
        velocity: f64,
        arm: f64,
        band: f64,
    ) -> Option<f64> {
        let (Some(p1), Some(p2)) = (measurement.cap_pressures[i], measurement.rod_pressures[i])
        else {
            return None;
        };
        let [low, high] = self.stroke[i];
        if !(p1.is_finite() && p2.is_finite() && velocity.is_finite())
            || length < low + band
            || length > high - band
        {
            return None;
        }
        let [coulomb, viscous, smoothing] = self.friction[i];
        let friction = coulomb * (smoothing * velocity).tanh() + viscous * velocity;
        Some(p1 * self.cap_area[i] - p2 * self.rod_area[i] - friction - arm)
    }
}

/// The settings of the tool-mass estimator (`ControllerConfig::tool_mass`; `None`: off).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ToolMassSettings {
    /// Time constant of the exponential forgetting \[s\]. Default 0.5 s.
    pub time_constant_s: f64,
    /// The CUSUM test's drift, in standard deviations of one sample's residual. Default 0.5.
    pub change_drift: f64,
    /// The CUSUM test's threshold, in standard deviations. Default 12.
    pub change_threshold: f64,
    /// Cylinders closer than this to a stroke end are left out \[m\]. Default 5 mm.
    pub end_stop_band_m: f64,
    /// The centre of mass along the tool is reported when its standard error is below this
    /// \[m\]. Default 0.05 m.
    pub observable_std_m: f64,
    /// The mass assumed until the first estimate \[kg\]. Default 0.
    pub initial_kg: f64,
    /// Feed the estimate to what uses the tool's mass in the controller (the centre-of-mass
    /// null-space objective, the tipping guard). Default true.
    pub feed: bool,
}

impl Default for ToolMassSettings {
    fn default() -> Self {
        Self {
            time_constant_s: 0.5,
            change_drift: 0.5,
            change_threshold: 12.0,
            end_stop_band_m: 0.005,
            observable_std_m: 0.05,
            initial_kg: 0.0,
            feed: true,
        }
    }
}

impl ToolMassSettings {
    /// Checks every value; the error names the field (`tool_mass.<field>`).
    pub fn validate(&self) -> Result<()> {
        for (field, v, low) in [
            ("tool_mass.time_constant_s", self.time_constant_s, 1e-3),
            ("tool_mass.change_threshold", self.change_threshold, 1e-3),
            ("tool_mass.observable_std_m", self.observable_std_m, 1e-6),
        ] {
            if !(v.is_finite() && v >= low && v <= 1e6) {
                return Err(Error::invalid(field, v, format!("between {low} and 1e6")));
            }
        }
        for (field, v) in [
            ("tool_mass.change_drift", self.change_drift),
            ("tool_mass.end_stop_band_m", self.end_stop_band_m),
            ("tool_mass.initial_kg", self.initial_kg),
        ] {
            if !(v.is_finite() && (0.0..=1e6).contains(&v)) {
                return Err(Error::invalid(field, v, "between 0 and 1e6"));
            }
        }
        Ok(())
    }
}

/// The estimator's output after one interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolMassEstimate {
    /// The payload's mass at the tool point, beyond the robot file's tool \[kg\], >= 0.
    pub mass_kg: f64,
    /// Its standard error \[kg\] (infinite before the first sample).
    pub std_kg: f64,
    /// The payload's centre of mass along the tool from joint 4 \[m\], where observable.
    pub along_m: Option<f64>,
    /// Whether a change of tool was detected in this interval (the sums restarted).
    pub changed: bool,
}

/// The online tool-mass estimator (see the module docs). Built once; a step allocates nothing.
#[derive(Debug, Clone)]
pub struct ToolMassEstimator {
    settings: ToolMassSettings,
    robot: Robot,
    cylinders: CylinderForces,
    force_std: [f64; N],
    /// The two-parameter normal equations (m, m s) and the one-parameter ones, forgotten.
    normal: Matrix2<f64>,
    right: Vector2<f64>,
    sum_aa: f64,
    sum_ay: f64,
    cusum_high: f64,
    cusum_low: f64,
    estimate: ToolMassEstimate,
}

impl ToolMassEstimator {
    /// The estimator for `robot` with the cylinders `cylinders` (areas and friction of the
    /// nominal hydraulics) and pressure sensors of standard deviation `pressure_std_pa` \[Pa\]
    /// (0 is taken as 0.1 bar: the weights only need the ratio between cylinders).
    ///
    /// # Errors
    /// Settings outside their domain.
    pub fn new(
        settings: ToolMassSettings,
        robot: &Robot,
        cylinders: &CylinderForces,
        pressure_std_pa: f64,
    ) -> Result<Self> {
        settings.validate()?;
        let cap = cylinders.cap_area;
        let rod = cylinders.rod_area;
        let sigma = if pressure_std_pa > 0.0 {
            pressure_std_pa
        } else {
            1e4
        };
        let mut estimator = Self {
            settings,
            robot: robot.clone(),
            cylinders: *cylinders,
            force_std: std::array::from_fn(|i| sigma * cap[i].hypot(rod[i])),
            normal: Matrix2::zeros(),
            right: Vector2::zeros(),
            sum_aa: 0.0,
            sum_ay: 0.0,
            cusum_high: 0.0,
            cusum_low: 0.0,
            estimate: ToolMassEstimate {
                mass_kg: settings.initial_kg,
                std_kg: f64::INFINITY,
                along_m: None,
                changed: false,
            },
        };
        estimator.reset();
        Ok(estimator)
    }

    /// Forgets everything: back to the initial mass.
    pub fn reset(&mut self) {
        self.normal = Matrix2::zeros();
        self.right = Vector2::zeros();
        self.sum_aa = 0.0;
        self.sum_ay = 0.0;
        self.cusum_high = 0.0;
        self.cusum_low = 0.0;
        self.estimate = ToolMassEstimate {
            mass_kg: self.settings.initial_kg,
            std_kg: f64::INFINITY,
            along_m: None,
            changed: false,
        };
    }

    /// The settings.
    pub fn settings(&self) -> &ToolMassSettings {
        &self.settings
    }

    /// The last estimate.
    pub fn estimate(&self) -> &ToolMassEstimate {
        &self.estimate
    }

    /// One interval of `h` \[s\]: the measurement's pressures at the estimated `lengths` \[m\]
    /// and `velocities` \[m/s\]. A measurement without usable pressures, or lengths outside the
    /// kinematics' domain, leave the estimate as it was.
    pub fn update(
        &mut self,
        measurement: &Measurement,
        lengths: &Vector4<f64>,
        velocities: &Vector4<f64>,
        h: f64,
    ) -> &ToolMassEstimate {
        self.estimate.changed = false;
        let (Ok(arm), Ok(regressors)) = (
            self.robot.gravity_cylinder_forces(lengths),
            self.robot.payload_regressors(lengths),
        ) else {
            return &self.estimate;
        };
        let at_tool = regressors.at_tool_point();
        let r4 = regressors.tool_length;
        // This interval's weighted sums, one- and two-parameter.
        let mut aa = 0.0;
        let mut ay = 0.0;
        let mut normal = Matrix2::zeros();
        let mut right = Vector2::zeros();
        let mut used = 0;
        for i in 0..N {
            let Some(residual) = self.cylinders.residual(
                i,
                measurement,
                lengths[i],
                velocities[i],
                arm[i],
                self.settings.end_stop_band_m,
            ) else {
                continue;
            };
            let w = 1.0 / (self.force_std[i] * self.force_std[i]);
            aa += w * at_tool[i] * at_tool[i];
            ay += w * at_tool[i] * residual;
            let phi = Vector2::new(regressors.at_joint[i], regressors.per_metre[i]);
            normal += phi * phi.transpose() * w;
            right += phi * (w * residual);
            used += 1;
        }
        if used == 0 || aa <= 0.0 {
            return &self.estimate;
        }
        // The change test: this sample's own mass against the running estimate, in standard
        // deviations of one sample.
        if self.sum_aa > 0.0 {
            let sample = ay / aa;
            let z = (sample - self.sum_ay / self.sum_aa) * aa.sqrt();
            let drift = self.settings.change_drift;
            self.cusum_high = (self.cusum_high + z - drift).max(0.0);
            self.cusum_low = (self.cusum_low - z - drift).max(0.0);
            if self.cusum_high > self.settings.change_threshold
                || self.cusum_low > self.settings.change_threshold
            {
                self.normal = Matrix2::zeros();
                self.right = Vector2::zeros();
                self.sum_aa = 0.0;
                self.sum_ay = 0.0;
                self.cusum_high = 0.0;
                self.cusum_low = 0.0;
                self.estimate.changed = true;
            }
        }
        let forget = (-h / self.settings.time_constant_s).exp();
        self.sum_aa = self.sum_aa * forget + aa;
        self.sum_ay = self.sum_ay * forget + ay;
        self.normal = self.normal * forget + normal;
        self.right = self.right * forget + right;
        self.estimate.mass_kg = (self.sum_ay / self.sum_aa).max(0.0);
        // The variance of a window of the same weight (forgetting makes the effective one
        // slightly larger).
        self.estimate.std_kg = (1.0 / self.sum_aa).sqrt();
        self.estimate.along_m = self.centre_along(r4);
        &self.estimate
    }

    /// s = (m s) / m from the two-parameter fit, with its standard error by the delta method;
    /// `None` where the fit is singular or s is not observable to `observable_std_m`.
    fn centre_along(&self, tool_length: f64) -> Option<f64> {
        let inverse = self.normal.try_inverse()?;
        let theta = inverse * self.right;
        // theta = (m, m s): F = m a + (m s) b.
        let (m, ms) = (theta[0], theta[1]);
        if m <= 0.0 {
            return None;
        }
        let s = ms / m;
        let gradient = Vector2::new(-s / m, 1.0 / m);
        let variance = (gradient.transpose() * inverse * gradient)[(0, 0)];
        (variance.is_finite() && variance.sqrt() < self.settings.observable_std_m)
            .then_some(s.clamp(-tool_length, 2.0 * tool_length))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hydro_model::HydraulicParameters;

    fn machine(robot: &Robot) -> CylinderForces {
        let text = include_str!("../../../scenarios/hydraulics/arm.ron");
        let hydraulics = HydraulicParameters::from_ron_str(text, "arm.ron").expect("hydraulics");
        let c = |i: usize| &hydraulics.actuators[i].cylinder;
        let (min, max) = (robot.cylinder_min(), robot.cylinder_max());
        CylinderForces {
            cap_area: std::array::from_fn(|i| c(i).cap_area),
            rod_area: std::array::from_fn(|i| c(i).rod_side_area),
            friction: std::array::from_fn(|i| {
                [
                    c(i).coulomb_friction,
                    c(i).viscous_damping,
                    c(i).friction_smoothing,
                ]
            }),
            stroke: std::array::from_fn(|i| [min[i], max[i]]),
        }
    }

    /// The chamber pressures that hold `payload` at `along` on the tool at rest: the force
    /// balance F = F_arm + m (a + s b) put on the cap side over a fixed rod-side pressure.
    fn pressures(
        robot: &Robot,
        machine: &CylinderForces,
        lengths: &Vector4<f64>,
        payload: f64,
        along: f64,
    ) -> Measurement {
        let arm = robot.gravity_cylinder_forces(lengths).expect("forces");
        let r = robot.payload_regressors(lengths).expect("regressors");
        let rod = 20e5;
        let mut m = Measurement::lengths((*lengths).into());
        for i in 0..N {
            let force = arm[i] + payload * (r.at_joint[i] + along * r.per_metre[i]);
            let a1 = machine.cap_area[i];
            let a2 = machine.rod_area[i];
            m.cap_pressures[i] = Some((force + rod * a2) / a1);
            m.rod_pressures[i] = Some(rod);
        }
        m
    }

    #[test]
    fn the_force_balance_of_a_payload_at_rest_gives_its_mass_and_its_place() {
        let robot = Robot::default_machine();
        let machine = machine(&robot);
        let r4 = robot.link_lengths()[3];
        let mut estimator =
            ToolMassEstimator::new(ToolMassSettings::default(), &robot, &machine, 0.5e5)
                .expect("estimator");
        // Two poses: the place along the tool needs more than one (at one pose the four
        // cylinders see m and m s through different levers, but two poses make it well posed).
        let poses = [robot.home_lengths(), Vector4::new(1.2, 1.5, 1.0, 0.7)];
        for k in 0..200 {
            let lengths = poses[k % 2];
            let m = pressures(&robot, &machine, &lengths, 180.0, r4);
            estimator.update(&m, &lengths, &Vector4::zeros(), 0.02);
        }
        let e = estimator.estimate();
        assert!((e.mass_kg - 180.0).abs() < 1e-6, "{e:?}");
        let along = e.along_m.expect("observable without noise");
        assert!((along - r4).abs() < 1e-6, "{along} vs {r4}");
        // A change of tool: detected, and the new mass within a few intervals.
        let mut changed = false;
        for k in 0..25 {
            let lengths = poses[k % 2];
            let m = pressures(&robot, &machine, &lengths, 20.0, r4);
            changed |= estimator
                .update(&m, &lengths, &Vector4::zeros(), 0.02)
                .changed;
        }
        assert!(changed);
        assert!((estimator.estimate().mass_kg - 20.0).abs() < 1e-6);
        // No pressures: nothing changes.
        let before = *estimator.estimate();
        let lengths = robot.home_lengths();
        estimator.update(
            &Measurement::lengths(lengths.into()),
            &lengths,
            &Vector4::zeros(),
            0.02,
        );
        assert_eq!(before.mass_kg, estimator.estimate().mass_kg);
    }

    #[test]
    fn bad_settings_name_the_field() {
        let settings = ToolMassSettings {
            time_constant_s: -1.0,
            ..ToolMassSettings::default()
        };
        let e = settings.validate().expect_err("negative").to_string();
        assert!(e.contains("tool_mass.time_constant_s"), "{e}");
    }
}
