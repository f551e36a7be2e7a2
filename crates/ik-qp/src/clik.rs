//! Closed-loop IK: the PI task-space feedback of eq 3.32, with anti-windup.
//!
//! Eq 3.32 reads `q_dot_ref = J(x_dot_ref + K_p e + K_i int e)`; the `J` there stands for the
//! inverse kinematics (the QP of eq 3.31), not the forward Jacobian: the corrected task velocity
//! `x_dot_c = x_dot_ref + K_p e + K_i int e` replaces `x_dot` in the QP's linear term.
//!
//! Anti-windup (conditional integration): the integral of coordinate `j` is frozen while the QP
//! reports that coordinate saturated (a limit held the arm so the commanded task velocity was not
//! realised) and the error pushes further into the limit (`e_j` and the unrealised velocity
//! `x_dot_c - J_bar L_dot` have the same sign); it still integrates when the error would unwind it.
//! The integral's contribution is also bounded, `|K_i int e| <= integral_limit`.

use nalgebra::Vector3;

use crate::config::ClikConfig;

/// Wrap an angle to (-pi, pi] \[rad\].
pub fn wrap_angle(angle: f64) -> f64 {
    let wrapped = angle.rem_euclid(std::f64::consts::TAU);
    if wrapped > std::f64::consts::PI {
        wrapped - std::f64::consts::TAU
    } else {
        wrapped
    }
}

/// The task-space error `e = x_ref - x` [m, m, rad], with the pitch difference wrapped to
/// (-pi, pi] (eq 3.32).
pub fn task_error(reference: &Vector3<f64>, pose: &Vector3<f64>) -> Vector3<f64> {
    let mut error = reference - pose;
    error[2] = wrap_angle(error[2]);
    error
}

/// The CLIK state: gains and the error integral.
#[derive(Debug, Clone, PartialEq)]
pub struct Clik {
    enabled: bool,
    proportional_gain: Vector3<f64>,
    integral_gain: Vector3<f64>,
    integral_limit: Vector3<f64>,
    integral: Vector3<f64>,
}

impl Clik {
    /// A CLIK with zero integral.
    pub fn new(config: &ClikConfig) -> Self {
        Self {
            enabled: config.enabled,
            proportional_gain: Vector3::from(config.proportional_gain),
            integral_gain: Vector3::from(config.integral_gain),
            integral_limit: Vector3::from(config.integral_limit),
            integral: Vector3::zeros(),
        }
    }

    /// Whether the feedback is on.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// The error integral `int e dt` [m s, m s, rad s].
    pub fn integral(&self) -> &Vector3<f64> {
        &self.integral
    }

    /// Zero the integral.
    pub fn reset(&mut self) {
        self.integral = Vector3::zeros();
    }

    /// The feedback `K_p e + K_i int e` [m/s, m/s, rad/s] (eq 3.32); zero when disabled.
    pub fn feedback(&self, error: &Vector3<f64>) -> Vector3<f64> {
        if !self.enabled {
            return Vector3::zeros();
        }
        self.proportional_gain.component_mul(error)
            + self.integral_gain.component_mul(&self.integral)
    }

    /// Integrate the error over one interval `h` \[s\], with conditional integration against
    /// windup: coordinate `j` is frozen when `saturated[j]` and `error[j] * unrealised[j] > 0`,
    /// where `unrealised = x_dot_c - J_bar L_dot`. Coordinates with `selection[j] == 0` (not
    /// controlled in the current mode) are held at zero.
    pub fn integrate(
        &mut self,
        error: &Vector3<f64>,
        unrealised: &Vector3<f64>,
        saturated: &[bool; 3],
        selection: &Vector3<f64>,
        interval: f64,
    ) {
        if !self.enabled {
            self.integral = Vector3::zeros();
            return;
        }
        for j in 0..3 {
            if selection[j] == 0.0 {
                self.integral[j] = 0.0;
                continue;
            }
            let winding = saturated[j] && error[j] * unrealised[j] > 0.0;
            if !winding {
                self.integral[j] += error[j] * interval;
            }
            if self.integral_gain[j] > 0.0 {
                let bound = self.integral_limit[j] / self.integral_gain[j];
                self.integral[j] = self.integral[j].clamp(-bound, bound);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_maps_into_half_open_interval() {
        use std::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.1 - 2.0 * PI) - 0.1).abs() < 1e-12);
        let error = task_error(
            &Vector3::new(0.0, 0.0, PI - 0.1),
            &Vector3::new(0.0, 0.0, -PI + 0.1),
        );
        assert!((error[2] + 0.2).abs() < 1e-12);
    }

    #[test]
    fn integral_freezes_only_while_winding() {
        let mut clik = Clik::new(&ClikConfig::default());
        let selection = Vector3::new(1.0, 1.0, 1.0);
        let error = Vector3::new(0.01, -0.01, 0.01);
        // Coordinate 0 saturated and winding, 1 saturated but unwinding, 2 free.
        let unrealised = Vector3::new(0.05, 0.05, 0.0);
        clik.integrate(&error, &unrealised, &[true, true, false], &selection, 0.01);
        assert_eq!(clik.integral()[0], 0.0);
        assert!((clik.integral()[1] + 1e-4).abs() < 1e-15);
        assert!((clik.integral()[2] - 1e-4).abs() < 1e-15);
    }

    #[test]
    fn integral_contribution_is_bounded() {
        let mut clik = Clik::new(&ClikConfig::default());
        let selection = Vector3::new(1.0, 1.0, 0.0);
        for _ in 0..100_000 {
            clik.integrate(
                &Vector3::new(1.0, -1.0, 1.0),
                &Vector3::zeros(),
                &[false; 3],
                &selection,
                0.01,
            );
        }
        let contribution = clik.feedback(&Vector3::zeros());
        assert!((contribution[0] - 0.5).abs() < 1e-12);
        assert!((contribution[1] + 0.5).abs() < 1e-12);
        assert_eq!(contribution[2], 0.0);
    }
}
