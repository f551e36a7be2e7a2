//! Predefined task paths (thesis section 5.1.3: "a complete predefined task trajectory"): the
//! tool's path given as waypoints with speeds instead of joystick commands, for automated tasks
//! (a drilling pattern). The controller then knows the future: the IK is solved over the whole
//! horizon at the true future references ([`ik_qp::HorizonMode::Resolve`]) and the MPC tracks
//! them.
//!
//! A [`TaskPath`] is a list of [`Waypoint`]s, each an offset (x, z, pitch) from the pose the
//! path starts at. The tool moves in a straight line in (x, z, pitch) from one waypoint to the
//! next, starting and ending each move at rest with a trapezoidal speed profile (the linear
//! speed at most the waypoint's `speed_m_s`, the pitch rate at most its `pitch_rate_rad_s`, the
//! accelerations at most the path's), and holds each waypoint for its `hold_s`. Stopping at
//! every waypoint keeps the path's geometry exact (no corner is cut) and every velocity
//! continuous. [`PathPlan`] is the compiled path: [`PathPlan::sample`] gives the reference at any
//! time without allocating.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Most waypoints a path may have (the plan is allocated once, at start).
pub const MAX_WAYPOINTS: usize = 100_000;

fn default_pitch_rate() -> f64 {
    0.2
}

/// One waypoint of a [`TaskPath`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// The pose to reach, as an offset from the pose the path starts at (x \[m\], z \[m\],
    /// pitch \[rad\]).
    pub offset: [f64; 3],
    /// Largest linear (x/z) speed of the move to this waypoint \[m/s\]; positive.
    pub speed_m_s: f64,
    /// Largest pitch rate of the move \[rad/s\]; positive. Default 0.2.
    #[serde(default = "default_pitch_rate")]
    pub pitch_rate_rad_s: f64,
    /// Time held at the waypoint once reached \[s\]; non-negative. Default 0.
    #[serde(default)]
    pub hold_s: f64,
}

fn default_acceleration() -> f64 {
    0.5
}

fn default_pitch_acceleration() -> f64 {
    1.0
}

/// A predefined path of the tool: waypoints reached in order, each move from rest to rest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskPath {
    /// Time at rest at the start pose before the first move \[s\]; non-negative. Default 0.
    #[serde(default)]
    pub hold_start_s: f64,
    /// The waypoints, in order; at least one.
    pub waypoints: Vec<Waypoint>,
    /// Largest linear acceleration of a move \[m/s^2\]; positive. Default 0.5 (0.1 m/s is
    /// reached in 0.2 s over 10 mm).
    #[serde(default = "default_acceleration")]
    pub acceleration_m_s2: f64,
    /// Largest pitch acceleration of a move \[rad/s^2\]; positive. Default 1.0.
    #[serde(default = "default_pitch_acceleration")]
    pub pitch_acceleration_rad_s2: f64,
}

fn positive(field: String, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(field, v, "a finite positive number"))
    }
}

fn non_negative(field: String, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(field, v, "a finite number >= 0"))
    }
}

impl TaskPath {
    /// Checks every number and the number of waypoints; `prefix` names the path in errors
    /// (`path`, `operator.Path`).
    pub fn validate(&self, prefix: &str) -> Result<()> {
        non_negative(format!("{prefix}.hold_start_s"), self.hold_start_s)?;
        if self.waypoints.is_empty() || self.waypoints.len() > MAX_WAYPOINTS {
            return Err(Error::invalid(
                format!("{prefix}.waypoints"),
                self.waypoints.len() as f64,
                format!("between 1 and {MAX_WAYPOINTS} waypoints"),
            ));
        }
        positive(
            format!("{prefix}.acceleration_m_s2"),
            self.acceleration_m_s2,
        )?;
        positive(
            format!("{prefix}.pitch_acceleration_rad_s2"),
            self.pitch_acceleration_rad_s2,
        )?;
        for (i, w) in self.waypoints.iter().enumerate() {
            for (j, v) in w.offset.iter().enumerate() {
                if !v.is_finite() {
                    return Err(Error::invalid(
                        format!("{prefix}.waypoints[{i}].offset[{j}]"),
                        *v,
                        "a finite number",
                    ));
                }
            }
            positive(format!("{prefix}.waypoints[{i}].speed_m_s"), w.speed_m_s)?;
            positive(
                format!("{prefix}.waypoints[{i}].pitch_rate_rad_s"),
                w.pitch_rate_rad_s,
            )?;
            non_negative(format!("{prefix}.waypoints[{i}].hold_s"), w.hold_s)?;
        }
        let duration = PathPlan::new(self, Vector3::zeros()).duration();
        if !duration.is_finite() {
            return Err(Error::invalid(
                format!("{prefix}.waypoints"),
                duration,
                "a finite total duration",
            ));
        }
        Ok(())
    }
}

/// One move of a plan: from `from` to `to` along a trapezoidal profile of the path parameter
/// s in \[0, 1\], then a hold.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Move {
    start: f64,
    from: Vector3<f64>,
    to: Vector3<f64>,
    /// Acceleration of s \[1/s^2\] and its peak rate \[1/s\] (zero for a move of zero length).
    acceleration: f64,
    peak: f64,
    /// Time to the peak rate and whole time of the move \[s\].
    ramp: f64,
    duration: f64,
    /// The end of the hold after it \[s\].
    end: f64,
}

impl Move {
    /// s and ds/dt at `tau` \[s\] after the start of the move.
    fn profile(&self, tau: f64) -> (f64, f64) {
        if self.duration <= 0.0 || tau >= self.duration {
            return (1.0, 0.0);
        }
        let tau = tau.max(0.0);
        let (a, ramp) = (self.acceleration, self.ramp);
        if tau < ramp {
            (0.5 * a * tau * tau, a * tau)
        } else if tau <= self.duration - ramp {
            (0.5 * a * ramp * ramp + self.peak * (tau - ramp), self.peak)
        } else {
            let rest = self.duration - tau;
            (1.0 - 0.5 * a * rest * rest, a * rest)
        }
    }
}

/// A [`TaskPath`] compiled at its start pose: the reference (pose and velocity, base frame) at
/// any time, from rest at the start to rest at the last waypoint.
#[derive(Debug, Clone, PartialEq)]
pub struct PathPlan {
    start: Vector3<f64>,
    moves: Vec<Move>,
}

impl PathPlan {
    /// The plan of `path` (validated by the caller: [`TaskPath::validate`]) starting at the
    /// pose `start` (x \[m\], z \[m\], pitch \[rad\]).
    pub fn new(path: &TaskPath, start: Vector3<f64>) -> Self {
        let mut moves = Vec::with_capacity(path.waypoints.len());
        let mut t = path.hold_start_s;
        let mut from = Vector3::zeros();
        for w in &path.waypoints {
            let to = Vector3::from(w.offset);
            let d = to - from;
            let linear = d[0].hypot(d[1]);
            let angular = d[2].abs();
            // Limits on ds/dt and d2s/dt2 from each part of the move that has a length.
            let (mut peak, mut acceleration) = (f64::INFINITY, f64::INFINITY);
            if linear > 0.0 {
                peak = peak.min(w.speed_m_s / linear);
                acceleration = acceleration.min(path.acceleration_m_s2 / linear);
            }
            if angular > 0.0 {
                peak = peak.min(w.pitch_rate_rad_s / angular);
                acceleration = acceleration.min(path.pitch_acceleration_rad_s2 / angular);
            }
            let (ramp, duration) = if linear > 0.0 || angular > 0.0 {
                if peak * peak / acceleration >= 1.0 {
                    // Triangular: the peak rate is never reached.
                    let ramp = (1.0 / acceleration).sqrt();
                    peak = acceleration * ramp;
                    (ramp, 2.0 * ramp)
                } else {
                    let ramp = peak / acceleration;
                    (ramp, 1.0 / peak + ramp)
                }
            } else {
                (peak, acceleration) = (0.0, 0.0);
                (0.0, 0.0)
            };
            let end = t + duration + w.hold_s;
            moves.push(Move {
                start: t,
                from,
                to,
                acceleration,
                peak,
                ramp,
                duration,
                end,
            });
            t = end;
            from = to;
        }
        Self { start, moves }
    }

    /// When the last hold ends \[s\].
    pub fn duration(&self) -> f64 {
        self.moves.last().map_or(0.0, |m| m.end)
    }

    /// The pose the path starts at (x \[m\], z \[m\], pitch \[rad\]).
    pub fn start(&self) -> Vector3<f64> {
        self.start
    }

    /// The reference at time `t` \[s\] after the path started: pose (x \[m\], z \[m\], pitch
    /// \[rad\]) and velocity (x/z \[m/s\], pitch \[rad/s\]). At rest at the start pose before the
    /// first move and at the last waypoint after the end.
    pub fn sample(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let i = self.moves.partition_point(|m| m.end <= t);
        let Some(m) = self.moves.get(i) else {
            let last = self.moves.last().map_or(Vector3::zeros(), |m| m.to);
            return (self.start + last, Vector3::zeros());
        };
        if t < m.start {
            return (self.start + m.from, Vector3::zeros());
        }
        let (s, rate) = m.profile(t - m.start);
        let d = m.to - m.from;
        (self.start + m.from + d * s, d * rate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn waypoint(offset: [f64; 3], speed_m_s: f64) -> Waypoint {
        Waypoint {
            offset,
            speed_m_s,
            pitch_rate_rad_s: 0.2,
            hold_s: 0.0,
        }
    }

    #[test]
    fn a_move_follows_the_trapezoid_of_its_limits() {
        // 0.8 m at 0.1 m/s with 0.5 m/s^2: 0.2 s ramps over 10 mm each, 8.2 s in all
        // (0.8 / 0.1 + 0.1 / 0.5).
        let path = TaskPath {
            hold_start_s: 0.5,
            waypoints: vec![waypoint([0.8, 0.0, 0.0], 0.1)],
            acceleration_m_s2: 0.5,
            pitch_acceleration_rad_s2: 1.0,
        };
        path.validate("path").expect("valid");
        let start = Vector3::new(1.0, 2.0, 0.3);
        let plan = PathPlan::new(&path, start);
        assert!((plan.duration() - 8.7).abs() < 1e-12);
        let (p, v) = plan.sample(0.3);
        assert_eq!((p, v), (start, Vector3::zeros()));
        // In the ramp: x = a t^2 / 2, v = a t.
        let (p, v) = plan.sample(0.6);
        assert!((p[0] - 1.0 - 0.25 * 0.01).abs() < 1e-12 && (v[0] - 0.05).abs() < 1e-12);
        // At cruise: 10 mm after the ramp plus 0.1 m/s.
        let (p, v) = plan.sample(0.5 + 4.0);
        assert!((p[0] - 1.0 - 0.01 - 0.1 * 3.8).abs() < 1e-12, "{p}");
        assert!((v[0] - 0.1).abs() < 1e-12 && v[1] == 0.0 && v[2] == 0.0);
        // Symmetric about the middle, at rest at the end.
        let (p, _) = plan.sample(0.5 + 8.2 - 0.1);
        assert!((p[0] - 1.0 - (0.8 - 0.25 * 0.01)).abs() < 1e-12);
        assert_eq!(
            plan.sample(100.0),
            (start + Vector3::new(0.8, 0.0, 0.0), Vector3::zeros())
        );
    }

    #[test]
    fn pitch_and_short_moves_take_their_own_limits() {
        // A pure pitch move of 0.1 rad with 1 rad/s^2: triangular, 2 sqrt(0.1) s, peak
        // sqrt(0.1) rad/s under its 0.5 rad/s. Then a hold, then a diagonal of 5 mm (triangular at 0.5 m/s^2).
        let path = TaskPath {
            hold_start_s: 0.0,
            waypoints: vec![
                Waypoint {
                    offset: [0.0, 0.0, 0.1],
                    speed_m_s: 0.1,
                    pitch_rate_rad_s: 0.5,
                    hold_s: 1.0,
                },
                waypoint([0.003, 0.004, 0.1], 0.1),
            ],
            acceleration_m_s2: 0.5,
            pitch_acceleration_rad_s2: 1.0,
        };
        let plan = PathPlan::new(&path, Vector3::zeros());
        let pitch_time = 2.0 * 0.1f64.sqrt();
        let diagonal_time = 2.0 * (0.005f64 / 0.5).sqrt();
        assert!((plan.duration() - pitch_time - 1.0 - diagonal_time).abs() < 1e-12);
        let (p, v) = plan.sample(0.5 * pitch_time);
        assert!((p[2] - 0.05).abs() < 1e-12 && (v[2] - 0.1f64.sqrt()).abs() < 1e-12);
        let (p, v) = plan.sample(pitch_time + 0.5);
        assert_eq!((p, v), (Vector3::new(0.0, 0.0, 0.1), Vector3::zeros()));
        // The diagonal keeps its direction: z/x = 4/3 at every sample.
        let (p, v) = plan.sample(pitch_time + 1.0 + 0.3 * diagonal_time);
        assert!((p[1] * 3.0 - p[0] * 4.0).abs() < 1e-15 && (v[1] * 3.0 - v[0] * 4.0).abs() < 1e-15);
    }

    #[test]
    fn positions_are_the_integral_of_the_velocities() {
        let path = TaskPath {
            hold_start_s: 0.2,
            waypoints: vec![
                waypoint([0.2, 0.0, 0.0], 0.1),
                waypoint([0.2, 0.1, -0.05], 0.05),
                waypoint([0.0, 0.0, 0.0], 0.2),
            ],
            acceleration_m_s2: 0.3,
            pitch_acceleration_rad_s2: 0.5,
        };
        let plan = PathPlan::new(&path, Vector3::new(0.5, -0.2, 0.1));
        let dt = 1e-4;
        let n = (plan.duration() / dt).ceil() as usize + 10;
        let mut p = plan.start();
        for k in 0..n {
            // Trapezoidal rule over one small step.
            let (_, v0) = plan.sample(k as f64 * dt);
            let (_, v1) = plan.sample((k + 1) as f64 * dt);
            p += (v0 + v1) * (0.5 * dt);
            if k % 1000 == 0 {
                let (q, _) = plan.sample((k + 1) as f64 * dt);
                assert!((p - q).norm() < 1e-6, "{p} {q} at {k}");
            }
        }
        assert!((p - plan.start()).norm() < 1e-6, "the path closes: {p}");
    }

    #[test]
    fn bad_paths_are_named() {
        let mut path = TaskPath {
            hold_start_s: 0.0,
            waypoints: vec![waypoint([0.1, 0.0, 0.0], 0.1)],
            acceleration_m_s2: 0.5,
            pitch_acceleration_rad_s2: 1.0,
        };
        path.waypoints[0].speed_m_s = 0.0;
        let msg = path
            .validate("operator.Path")
            .map_err(|e| e.to_string())
            .err();
        assert!(
            msg.as_deref()
                .is_some_and(|m| m.contains("operator.Path.waypoints[0].speed_m_s")),
            "{msg:?}"
        );
        path.waypoints[0].speed_m_s = 0.1;
        path.waypoints[0].offset[2] = f64::NAN;
        let msg = path.validate("path").map_err(|e| e.to_string()).err();
        assert!(
            msg.as_deref().is_some_and(|m| m.contains("offset[2]")),
            "{msg:?}"
        );
        path.waypoints.clear();
        assert!(path.validate("path").is_err());
        // A hold so long that the duration overflows.
        path.waypoints = vec![
            Waypoint {
                hold_s: f64::MAX,
                ..waypoint([0.0; 3], 0.1)
            };
            2
        ];
        let msg = path.validate("path").map_err(|e| e.to_string()).err();
        assert!(
            msg.as_deref()
                .is_some_and(|m| m.contains("finite total duration")),
            "{msg:?}"
        );
    }
}
