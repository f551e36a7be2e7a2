//! The scripted operator: task-space velocity commands over time, as two joysticks would give them.
//!
//! The thesis's test (section 3.5, Figure 4.10) drives a square in the XZ plane at constant speed along
//! each side, starting in the lower left corner and going counter-clockwise (seen with x to the right
//! and z up). [`OperatorScript::Square`] is that case; [`OperatorScript::Segments`] is any
//! piecewise-constant profile. Commands are (x_dot, z_dot, pitch_dot) in m/s, m/s, rad/s.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use arm_control::path::{PathPlan, TaskPath};

use crate::error::Error;

/// The default limit on the number of control intervals of one run: 100 000, 33 minutes of
/// machine time at the scenarios' h = 20 ms (the shipped scenarios take at most a few
/// thousand). [`OperatorScript::steps`] checks it before anything is allocated.
pub const DEFAULT_MAX_STEPS: usize = 100_000;

/// One piece of a piecewise-constant command profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// How long the command is held \[s\]; positive.
    pub duration_s: f64,
    /// The task-space velocity command (x_dot \[m/s\], z_dot \[m/s\], pitch_dot \[rad/s\]).
    pub velocity: [f64; 3],
}

/// A scripted operator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum OperatorScript {
    /// A square in the XZ plane: still for `hold_start_s`, then the four sides at `speed_m_s`, then
    /// still for `hold_end_s`. The start is the lower left corner; `counter_clockwise = true` goes
    /// +x, +z, -x, -z (the thesis), `false` goes +z, +x, -z, -x. Pitch is held (zero pitch rate).
    Square {
        /// Side length \[m\]; positive.
        side_m: f64,
        /// Tool speed along each side \[m/s\]; positive.
        speed_m_s: f64,
        /// Time at rest before the first side \[s\]; non-negative.
        hold_start_s: f64,
        /// Time at rest after the last side \[s\]; non-negative.
        hold_end_s: f64,
        /// Direction of travel (the thesis: counter-clockwise).
        counter_clockwise: bool,
    },
    /// Any piecewise-constant profile, in order; the command is zero after the last segment.
    Segments(Vec<Segment>),
    /// A predefined path (waypoints with speeds, `arm_control::path`) instead of joystick
    /// commands: the controller follows it from its start pose, knowing its future (the
    /// scenario's controller gets it as `ControllerConfig::path`); the command of each interval
    /// is the path's motion over it, (p(t + h) - p(t)) / h, so that the operator's path the run
    /// is scored against is the path itself at every step. The run lasts until its last hold
    /// ends.
    Path(TaskPath),
}

impl OperatorScript {
    /// A piecewise-constant script from `(duration [s], velocity (x, z, pitch))` pairs, in order.
    pub fn from_segments(list: &[(f64, [f64; 3])]) -> Self {
        Self::Segments(
            list.iter()
                .map(|&(duration_s, velocity)| Segment {
                    duration_s,
                    velocity,
                })
                .collect(),
        )
    }

    /// Checks every number; the error names the field and the value.
    pub fn validate(&self) -> Result<(), Error> {
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::invalid(
                    format!("operator.{field}"),
                    v,
                    "a finite positive number",
                ))
            }
        };
        let non_negative = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::invalid(
                    format!("operator.{field}"),
                    v,
                    "a finite number >= 0",
                ))
            }
        };
        match self {
            Self::Square {
                side_m,
                speed_m_s,
                hold_start_s,
                hold_end_s,
                ..
            } => {
                positive("side_m", *side_m)?;
                positive("speed_m_s", *speed_m_s)?;
                non_negative("hold_start_s", *hold_start_s)?;
                non_negative("hold_end_s", *hold_end_s)
            }
            Self::Segments(segments) => {
                if segments.is_empty() {
                    return Err(Error::invalid(
                        "operator.Segments",
                        0.0,
                        "at least one segment",
                    ));
                }
                for (i, s) in segments.iter().enumerate() {
                    positive(&format!("Segments[{i}].duration_s"), s.duration_s)?;
                    for (j, v) in s.velocity.iter().enumerate() {
                        if !v.is_finite() {
                            return Err(Error::invalid(
                                format!("operator.Segments[{i}].velocity[{j}]"),
                                *v,
                                "a finite number",
                            ));
                        }
                    }
                }
                Ok(())
            }
            Self::Path(path) => path.validate("operator.Path").map_err(Error::from),
        }?;
        let total = self.duration();
        if !total.is_finite() {
            return Err(Error::invalid(
                "operator",
                total,
                "a finite total duration (the sum of the segments' duration_s, or of the square's sides and holds)",
            ));
        }
        Ok(())
    }

    /// The number of control intervals of length `h` \[s\] the script lasts, the closed loop's
    /// step count round(duration / h), checked against `max_steps` before anything is
    /// allocated: a denormal interval or segments of 1e300 s are an error naming
    /// `control_interval_s`, the count and the limit, not an allocation that fails.
    pub fn steps(&self, h: f64, max_steps: usize) -> Result<usize, Error> {
        self.validate()?;
        if !(h.is_finite() && h > 0.0) {
            return Err(Error::invalid(
                "control_interval_s",
                h,
                "a finite positive number",
            ));
        }
        let duration = self.duration();
        let steps = (duration / h).round();
        if steps.is_nan() || steps > max_steps as f64 {
            return Err(Error::invalid(
                "control_interval_s",
                h,
                format!(
                    "an interval that divides the operator's {} s into at most {max_steps} control intervals; it gives {}",
                    crate::error::number(duration),
                    crate::error::number(steps)
                ),
            ));
        }
        // A whole number in [0, max_steps]: the cast is exact.
        Ok(steps as usize)
    }

    /// The script as segments (none for a predefined path, which is no piecewise-constant
    /// profile).
    pub fn segments(&self) -> Vec<Segment> {
        match self {
            Self::Segments(s) => s.clone(),
            Self::Path(_) => Vec::new(),
            Self::Square {
                side_m,
                speed_m_s,
                hold_start_s,
                hold_end_s,
                counter_clockwise,
            } => {
                let side_time = side_m / speed_m_s;
                let v = *speed_m_s;
                let directions: [[f64; 3]; 4] = if *counter_clockwise {
                    [[v, 0.0, 0.0], [0.0, v, 0.0], [-v, 0.0, 0.0], [0.0, -v, 0.0]]
                } else {
                    [[0.0, v, 0.0], [v, 0.0, 0.0], [0.0, -v, 0.0], [-v, 0.0, 0.0]]
                };
                let mut out = Vec::with_capacity(6);
                if *hold_start_s > 0.0 {
                    out.push(Segment {
                        duration_s: *hold_start_s,
                        velocity: [0.0; 3],
                    });
                }
                out.extend(directions.iter().map(|d| Segment {
                    duration_s: side_time,
                    velocity: *d,
                }));
                if *hold_end_s > 0.0 {
                    out.push(Segment {
                        duration_s: *hold_end_s,
                        velocity: [0.0; 3],
                    });
                }
                out
            }
        }
    }

    /// Total duration of the script \[s\] (finite for a validated script).
    pub fn duration(&self) -> f64 {
        match self {
            Self::Path(path) => PathPlan::new(path, Vector3::zeros()).duration(),
            _ => self.segments().iter().map(|s| s.duration_s).sum(),
        }
    }

    /// The predefined path, if the script is one.
    pub fn path(&self) -> Option<&TaskPath> {
        match self {
            Self::Path(path) => Some(path),
            _ => None,
        }
    }
}

/// The script compiled for fast lookup during a run.
#[derive(Debug, Clone)]
pub struct Operator {
    /// Segment end times \[s\], ascending.
    ends: Vec<f64>,
    /// Segment commands.
    velocities: Vec<Vector3<f64>>,
    /// A predefined path, compiled at the origin (only its motion matters here).
    plan: Option<PathPlan>,
}

impl Operator {
    /// Compiles a validated script.
    pub fn new(script: &OperatorScript) -> Result<Self, Error> {
        script.validate()?;
        let mut t = 0.0;
        let mut ends = Vec::new();
        let mut velocities = Vec::new();
        for s in script.segments() {
            t += s.duration_s;
            ends.push(t);
            velocities.push(Vector3::from(s.velocity));
        }
        let plan = script.path().map(|p| PathPlan::new(p, Vector3::zeros()));
        Ok(Self {
            ends,
            velocities,
            plan,
        })
    }

    /// Total duration \[s\].
    pub fn duration(&self) -> f64 {
        match &self.plan {
            Some(plan) => plan.duration(),
            None => self.ends.last().copied().unwrap_or(0.0),
        }
    }

    /// The command held over the control interval that starts at `t` \[s\] (on a predefined path,
    /// its motion over the interval divided by `h`): the segment containing `t + h/2`, so that an interval straddling a segment boundary by rounding gets the segment that
    /// covers most of it. Zero after the end.
    pub fn command(&self, t: f64, h: f64) -> Vector3<f64> {
        if let Some(plan) = &self.plan {
            return (plan.sample(t + h).0 - plan.sample(t).0) / h;
        }
        let mid = t + 0.5 * h;
        let i = self.ends.partition_point(|&end| end <= mid);
        self.velocities
            .get(i)
            .copied()
            .unwrap_or_else(Vector3::zeros)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> OperatorScript {
        OperatorScript::Square {
            side_m: 0.5,
            speed_m_s: 0.1,
            hold_start_s: 1.0,
            hold_end_s: 2.0,
            counter_clockwise: true,
        }
    }

    #[test]
    fn square_closes_and_goes_counter_clockwise() -> Result<(), Error> {
        let op = Operator::new(&square())?;
        assert!((op.duration() - 23.0).abs() < 1e-12);
        let h = 0.01;
        let steps = (op.duration() / h).round() as usize;
        let mut p = Vector3::zeros();
        let mut max_x: f64 = 0.0;
        let mut first_move = None;
        for k in 0..steps {
            let v = op.command(k as f64 * h, h);
            if first_move.is_none() && v.norm() > 0.0 {
                first_move = Some(v);
            }
            p += v * h;
            max_x = max_x.max(p.x);
        }
        // Lower left corner first along +x (counter-clockwise with z up), back to the start.
        let first = first_move.ok_or_else(|| Error::invalid("test", 0.0, "a move"))?;
        assert!(first.x > 0.0 && first.y == 0.0);
        assert!(p.norm() < 1e-9, "square does not close: {p}");
        assert!((max_x - 0.5).abs() < 1e-9);
        Ok(())
    }

    #[test]
    fn bad_numbers_are_named() {
        let bad = OperatorScript::Square {
            side_m: -1.0,
            speed_m_s: 0.1,
            hold_start_s: 0.0,
            hold_end_s: 0.0,
            counter_clockwise: true,
        };
        let msg = bad
            .validate()
            .map_err(|e| e.to_string())
            .err()
            .unwrap_or_default();
        assert!(
            msg.contains("operator.side_m") && msg.contains("-1"),
            "{msg}"
        );
        let nan = OperatorScript::Segments(vec![Segment {
            duration_s: 1.0,
            velocity: [0.0, f64::NAN, 0.0],
        }]);
        let msg = nan
            .validate()
            .map_err(|e| e.to_string())
            .err()
            .unwrap_or_default();
        assert!(msg.contains("velocity[1]"), "{msg}");
    }

    #[test]
    fn step_counts_are_bounded_before_anything_is_allocated() -> Result<(), Error> {
        // 23 s at 10 ms.
        assert_eq!(square().steps(0.01, DEFAULT_MAX_STEPS)?, 2300);
        assert_eq!(square().steps(0.01, 2300)?, 2300);
        let over = square().steps(0.01, 2299).map_err(|e| e.to_string());
        let msg = over.err().unwrap_or_default();
        assert!(
            msg.contains("control_interval_s") && msg.contains("2299") && msg.contains("2300"),
            "{msg}"
        );
        // A denormal interval and segments of 1e300 s: counts no integer holds, refused.
        let denormal = square()
            .steps(5e-324, DEFAULT_MAX_STEPS)
            .map_err(|e| e.to_string());
        let msg = denormal.err().unwrap_or_default();
        assert!(msg.contains("5e-324") && msg.contains("inf"), "{msg}");
        let long = OperatorScript::Segments(vec![Segment {
            duration_s: 1e300,
            velocity: [0.0; 3],
        }]);
        let msg = long
            .steps(0.02, DEFAULT_MAX_STEPS)
            .map_err(|e| e.to_string())
            .err()
            .unwrap_or_default();
        assert!(msg.contains("1e300 s") && msg.contains("5e301"), "{msg}");
        // Segments whose sum overflows are refused by the validation itself.
        let overflow = OperatorScript::Segments(vec![
            Segment {
                duration_s: f64::MAX,
                velocity: [0.0; 3],
            };
            2
        ]);
        let msg = overflow
            .validate()
            .map_err(|e| e.to_string())
            .err()
            .unwrap_or_default();
        assert!(msg.contains("finite total duration"), "{msg}");
        assert!(square().steps(f64::NAN, 10).is_err() && square().steps(-0.01, 10).is_err());
        Ok(())
    }

    #[test]
    fn command_is_zero_after_the_end() -> Result<(), Error> {
        let op = Operator::new(&OperatorScript::Segments(vec![Segment {
            duration_s: 0.1,
            velocity: [1.0, 2.0, 3.0],
        }]))?;
        assert_eq!(op.command(0.0, 0.01), Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(op.command(0.2, 0.01), Vector3::zeros());
        Ok(())
    }
}
