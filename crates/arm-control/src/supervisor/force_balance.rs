//! The chamber transducers cross-checked against the arm's statics: each cylinder's measured
//! force must carry what the arm's gravity and a payload at the tool ask of it.
//!
//! Per interval, every cylinder with both chamber pressures measured and clear of its stroke
//! ends gives the residual of its force balance (eq 3.51 with a payload, as the tool-mass
//! estimator of `crate::payload` forms it; the piston's 10 kg neglected):
//!
//! ```text
//! r_i = P_C1 A_C1 - P_C2 A_C2 - F_c tanh(k L_dot) - c_v L_dot - F_arm,i(L)
//! ```
//!
//! A payload of mass m at the tool point gives `r = m a(L)` (`a`, the payload regressor at
//! the tool point): the same mass in every cylinder, through each one's lever. So the test
//! takes out of `r` the one-sample weighted least-squares fit of `m a` (whatever the tool
//! weighs, a landing or a lift included) and keeps what no payload explains:
//! `e_i = r_i - m_hat a_i`. A transducer off by `dP` puts `dP A` into one cylinder's balance
//! and only part of it can be fitted away (the part along `a`), so `e` shows it the first
//! interval; a sound machine's `e` is the transducers' noise and what the statics leave out
//! (the arm's own inertia, the pistons' ring after a force step). [`ForceBalance`] computes `e`;
//! [`Supervisor::screen_force_balance`] filters and judges it.

use arm_kinematics::Robot;
use nalgebra::Vector4;

use super::{EventDetail, EventKind, N, PressureCheck, StopReason, Supervisor};
use crate::measurement::Measurement;
use crate::payload::CylinderForces;

/// One interval's force balance (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BalanceResiduals {
    /// The residual `e` of each cylinder \[N\] (NaN where not judged).
    pub force_n: [f64; N],
    /// The leverage of each cylinder in the payload's fit, `w_i a_i^2 / sum w a^2` in [0, 1]:
    /// a transducer's error `d` on cylinder `i` shows as `(1 - leverage_i) d` in its own
    /// residual, so the faulty cylinder is the one whose residual is largest against
    /// `sqrt(1 - leverage)` (the other cylinders see part of it through the fitted payload).
    pub leverage: [f64; N],
}

/// What the force-balance residual knows of the machine (from the nominal hydraulics and the
/// robot file). SI units. Built once; [`ForceBalance::residuals`] allocates nothing.
#[derive(Debug, Clone)]
pub struct ForceBalance {
    robot: Robot,
    cylinders: CylinderForces,
    /// Cylinders closer than this to a stroke end are left out \[m\] (the stop carries load the
    /// pressures do not show).
    end_stop_band_m: f64,
}

impl ForceBalance {
    /// The residual for `robot` with `cylinders` (areas, friction and strokes, as the
    /// tool-mass estimator has them); cylinders within `end_stop_band_m` of a stroke end are
    /// not judged.
    #[must_use]
    pub fn new(robot: &Robot, cylinders: &CylinderForces, end_stop_band_m: f64) -> Self {
        Self {
            robot: robot.clone(),
            cylinders: *cylinders,
            end_stop_band_m,
        }
    }

    /// The residual `e` of each cylinder \[N\] and its leverage (see the module docs) from `measurement`'s
    /// chamber pressures at the estimated `lengths` \[m\] and `velocities` \[m/s\]; NaN where a
    /// cylinder is not judged (a pressure missing or not finite, near a stroke end), and NaN
    /// everywhere when fewer than two cylinders are judged (one cylinder alone cannot tell a
    /// payload from a faulty transducer) or the lengths are outside the kinematics' domain.
    #[must_use]
    pub fn residuals(
        &self,
        measurement: &Measurement,
        lengths: &Vector4<f64>,
        velocities: &Vector4<f64>,
    ) -> BalanceResiduals {
        let none = BalanceResiduals {
            force_n: [f64::NAN; N],
            leverage: [f64::NAN; N],
        };
        let mut out = [f64::NAN; N];
        let mut weights = [0.0; N];
        let (Ok(arm), Ok(regressors)) = (
            self.robot.gravity_cylinder_forces(lengths),
            self.robot.payload_regressors(lengths),
        ) else {
            return none;
        };
        let a = regressors.at_tool_point();
        let (mut aa, mut ar, mut judged) = (0.0, 0.0, 0);
        let (cap, rod) = (&self.cylinders.cap_area, &self.cylinders.rod_area);
        for (i, slot) in out.iter_mut().enumerate() {
            let Some(r) = self.cylinders.residual(
                i,
                measurement,
                lengths[i],
                velocities[i],
                arm[i],
                self.end_stop_band_m,
            ) else {
                continue;
            };
            // Every cylinder's force noise is (A_C1^2 + A_C2^2)^(1/2) sigma_p: weights by it.
            let w = 1.0 / (cap[i].powi(2) + rod[i].powi(2));
            aa += w * a[i] * a[i];
            ar += w * a[i] * r;
            weights[i] = w;
            *slot = r;
            judged += 1;
        }
        if judged < 2 || aa <= 0.0 {
            return none;
        }
        let mass = ar / aa;
        for (i, slot) in out.iter_mut().enumerate() {
            *slot -= mass * a[i];
        }
        BalanceResiduals {
            force_n: out,
            leverage: std::array::from_fn(|i| {
                if out[i].is_finite() {
                    weights[i] * a[i] * a[i] / aa
                } else {
                    f64::NAN
                }
            }),
        }
    }
}

impl Supervisor {
    /// The force balance of each cylinder at `t` \[s\] (`residuals` from
    /// [`ForceBalance::residuals`], `None` where the controller has no model for it; after
    /// [`Supervisor::screen_with_pressures`] in the same interval): each residual, low-passed
    /// over `force_balance_window_s`, beyond `force_balance_n` (raised by
    /// `force_balance_ring_fraction` of a force step for `pressure_ring_s` after it) in two
    /// intervals in a row is a chamber transducer that does not read its cylinder's load
    /// ([`EventKind::PressureSensorFault`], [`PressureCheck::ForceBalance`], reported on the
    /// cylinder whose residual is largest against `sqrt(1 - leverage)`, the cap side's
    /// index): the valves' feed-forward reads those transducers, so the arm stops, and
    /// restarts only once the balance has held again for `recovery_s`. A cylinder not judged
    /// this interval (NaN) is not counted, and its filter starts again.
    pub fn screen_force_balance(&mut self, t: f64, residuals: Option<&BalanceResiduals>) {
        let limit = self.config.force_balance_n;
        let Some(residuals) = residuals.filter(|_| self.config.enabled) else {
            self.force_residual = [f64::NAN; N];
            self.force_balance_run = [0; N];
            return;
        };
        // A force step rings the linkage on the oil for `pressure_ring_s`: the ring is not a
        // payload, so the threshold allows a fraction of the step meanwhile.
        if self.held_now[EventKind::ForceStep.index()]
            .iter()
            .any(|b| *b)
        {
            let (force, until) = self.ring_force;
            let carried = if t < until - 1e-9 { force } else { 0.0 };
            self.ring_force = (
                carried.max(self.step_force),
                t + self.config.pressure_ring_s,
            );
        }
        let ring = if t < self.ring_force.1 - 1e-9 {
            self.config.force_balance_ring_fraction * self.ring_force.0
        } else {
            0.0
        };
        let limit = limit + ring;
        let alpha = if self.config.force_balance_window_s > 0.0 {
            (self.h / self.config.force_balance_window_s).min(1.0)
        } else {
            1.0
        };
        let mut failing = false;
        // Isolation: the cylinder whose residual is largest against its share of a
        // transducer's error.
        let mut suspect = None::<(usize, f64)>;
        for i in 0..N {
            let e = residuals.force_n[i];
            if !e.is_finite() {
                self.force_residual[i] = f64::NAN;
                self.force_balance_run[i] = 0;
                continue;
            }
            let filtered = &mut self.force_residual[i];
            *filtered = if filtered.is_finite() {
                *filtered + alpha * (e - *filtered)
            } else {
                e
            };
            let value = *filtered;
            let score = value.abs() / (1.0 - residuals.leverage[i]).max(1e-6).sqrt();
            if suspect.is_none_or(|(_, s)| score > s) {
                suspect = Some((i, score));
            }
            if value.abs() <= limit {
                self.force_balance_run[i] = 0;
                continue;
            }
            self.force_balance_run[i] += 1;
            // Both chamber transducers of the cylinder are suspect: neither counts as plausible
            // for a restart while the balance fails.
            self.pressure_plausible[i] = 0;
            self.pressure_plausible[N + i] = 0;
            failing |= self.force_balance_run[i] >= 2;
        }
        let Some((i, _)) = suspect.filter(|_| failing) else {
            return;
        };
        let value = self.force_residual[i];
        self.hold(t, EventKind::PressureSensorFault, Some(i), || {
            EventDetail::ForceBalance {
                residual_n: value,
                limit_n: limit,
            }
        });
        self.enter_stop(
            t,
            StopReason::PressureSensor {
                sensor: i,
                check: PressureCheck::ForceBalance,
            },
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix4, Vector4};

    const CAP: f64 = 0.001963;
    const ROD: f64 = 0.001348;
    const FRICTION: [f64; 3] = [31.6, 31.6, 1000.0];

    fn balance(robot: &Robot) -> ForceBalance {
        let (low, high) = (robot.cylinder_min(), robot.cylinder_max());
        let cylinders = CylinderForces {
            cap_area: [CAP; N],
            rod_area: [ROD; N],
            friction: [FRICTION; N],
            stroke: std::array::from_fn(|i| [low[i], high[i]]),
        };
        ForceBalance::new(robot, &cylinders, 0.005)
    }

    /// The chamber pressures of a cylinder moving at `v` that carries the arm and `payload`
    /// at the tool point: the force balance with friction put on the cap side over a fixed
    /// rod-side pressure.
    fn pressures(robot: &Robot, l: &Vector4<f64>, v: &Vector4<f64>, payload: f64) -> Measurement {
        let arm = robot.gravity_cylinder_forces(l).expect("forces");
        let a = robot
            .payload_regressors(l)
            .expect("regressors")
            .at_tool_point();
        let rod = 20e5;
        let mut m = Measurement::lengths((*l).into());
        for i in 0..N {
            let [fc, cv, k] = FRICTION;
            let force = arm[i] + payload * a[i] + fc * (k * v[i]).tanh() + cv * v[i];
            m.cap_pressures[i] = Some((force + rod * ROD) / CAP);
            m.rod_pressures[i] = Some(rod);
        }
        m
    }

    #[test]
    fn a_payload_balances_and_a_biased_transducer_shows_through_the_projection() {
        let robot = Robot::default_machine();
        let b = balance(&robot);
        let l = Vector4::new(1.2, 1.5, 1.0, 0.7);
        let v = Vector4::new(0.05, -0.02, 0.03, 0.0);
        // Any payload, moving or not, balances: the fit takes it out exactly.
        for payload in [0.0, 180.0, 500.0] {
            let r = b.residuals(&pressures(&robot, &l, &v, payload), &l, &v);
            for e in r.force_n {
                assert!(e.abs() < 1e-6, "{payload} kg: {:?}", r.force_n);
            }
            let sum: f64 = r.leverage.iter().sum();
            assert!((sum - 1.0).abs() < 1e-12, "{:?}", r.leverage);
        }
        // 20 bar too much on cylinder 3's cap side: e = (I - P) d, with P the projection
        // onto the regressor (equal weights: equal areas), built here from its definition.
        let a = robot
            .payload_regressors(&l)
            .expect("regressors")
            .at_tool_point();
        let p: Matrix4<f64> = a * a.transpose() / a.norm_squared();
        let error = Vector4::new(0.0, 0.0, 20e5 * CAP, 0.0);
        let expected = (Matrix4::identity() - p) * error;
        let mut m = pressures(&robot, &l, &v, 250.0);
        m.cap_pressures[2] = m.cap_pressures[2].map(|x| x + 20e5);
        let r = b.residuals(&m, &l, &v);
        for i in 0..N {
            assert!(
                (r.force_n[i] - expected[i]).abs() < 1e-6,
                "{:?} vs {expected:?}",
                r.force_n
            );
            assert!((r.leverage[i] - p[(i, i)]).abs() < 1e-12);
        }
        // The faulty cylinder has the largest residual against sqrt(1 - leverage).
        let score = |i: usize| r.force_n[i].abs() / (1.0 - r.leverage[i]).sqrt();
        assert!((0..N).filter(|i| *i != 2).all(|i| score(i) < score(2)));
    }

    #[test]
    fn cylinders_near_a_stroke_end_or_without_pressures_are_not_judged() {
        let robot = Robot::default_machine();
        let b = balance(&robot);
        let mut l = Vector4::new(1.2, 1.5, 1.0, 0.7);
        l[3] = robot.cylinder_max()[3] - 0.001;
        let v = Vector4::zeros();
        let r = b.residuals(&pressures(&robot, &l, &v, 100.0), &l, &v);
        assert!(r.force_n[3].is_nan() && r.leverage[3].is_nan());
        assert!(
            r.force_n[..3].iter().all(|e| e.abs() < 1e-6),
            "{:?}",
            r.force_n
        );
        // One cylinder left cannot tell a payload from a transducer: nothing is judged.
        let mut m = pressures(&robot, &l, &v, 100.0);
        m.cap_pressures[0] = None;
        m.rod_pressures[1] = Some(f64::NAN);
        let r = b.residuals(&m, &l, &v);
        assert!(r.force_n.iter().all(|e| e.is_nan()), "{:?}", r.force_n);
    }
}
