//! Operator look-ahead (thesis sections 5.1.3 and 6.2): a shaping of the operator's command
//! that lets the reference continue in the current direction for a short while, so that the MPC,
//! with the IK solved over the whole horizon, sees a turn coming.
//!
//! The MPC predicts along the command it is given; when the operator turns, the prediction is
//! wrong, and the error of the square is made at its corners. A [`CommandShaping`] is an FIR
//! filter on the accepted command: a pure delay of D intervals convolved with moving averages
//! (each a box of M intervals; one box turns a step of the command into a ramp of bounded
//! acceleration, two bound the jerk). Its taps w_i (i = 0..L-1, sum 1) give the shaped command
//! `c_s[n] = sum_i w_i c[n - i]`. At step n the raw commands up to c\[n\] are known, so the
//! shaped command k steps ahead is known exactly wherever the taps reach no further than the
//! present (every tap i >= k: for a pure delay, k <= D); beyond that the newest command is
//! taken to hold ([`Shaper::horizon`]). The controller hands those N + 1 commands to the IK
//! ([`ik_qp::IkController::step_with_future`], re-solved over the horizon), so the MPC's targets
//! turn where the shaped reference will turn.
//!
//! The cost is responsiveness: the shaping's group delay `sum_i i w_i h`
//! ([`CommandShaping::added_delay_s`]) is reported beside the contour error in every summary.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Longest delay or smoothing window \[s\] (the shaper's history is allocated once, at start).
pub const MAX_SHAPING_S: f64 = 10.0;

/// Most cascaded smoothing windows.
pub const MAX_WINDOWS: usize = 4;

/// A shaping of the operator's command: a pure delay and cascaded moving averages. Default:
/// none (the command passes unchanged, the thesis).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommandShaping {
    /// Pure delay \[s\], rounded to whole control intervals; 0 to [`MAX_SHAPING_S`]. Default 0.
    pub delay_s: f64,
    /// Moving-average windows \[s\], cascaded, each rounded to whole control intervals (a
    /// window of one interval or less does nothing); at most [`MAX_WINDOWS`], each 0 to
    /// [`MAX_SHAPING_S`]. Default none.
    pub smoothing_windows_s: Vec<f64>,
}

/// Whole control intervals of `seconds` at interval `h` (both validated).
fn intervals(seconds: f64, h: f64) -> usize {
    (seconds / h).round() as usize
}

impl CommandShaping {
    /// A pure delay of `delay_s` \[s\].
    pub fn delay(delay_s: f64) -> Self {
        Self {
            delay_s,
            smoothing_windows_s: Vec::new(),
        }
    }

    /// Checks every value; the error names the field (`shaping.<field>`).
    pub fn validate(&self) -> Result<()> {
        let check = |field: String, v: f64| {
            if v.is_finite() && (0.0..=MAX_SHAPING_S).contains(&v) {
                Ok(())
            } else {
                Err(Error::invalid(
                    field,
                    v,
                    format!("a time between 0 and {MAX_SHAPING_S} s"),
                ))
            }
        };
        check("shaping.delay_s".into(), self.delay_s)?;
        if self.smoothing_windows_s.len() > MAX_WINDOWS {
            return Err(Error::invalid(
                "shaping.smoothing_windows_s",
                self.smoothing_windows_s.len() as f64,
                format!("at most {MAX_WINDOWS} windows"),
            ));
        }
        for (i, w) in self.smoothing_windows_s.iter().enumerate() {
            check(format!("shaping.smoothing_windows_s[{i}]"), *w)?;
        }
        Ok(())
    }

    /// The FIR taps w_0..w_(L-1) at control interval `h` \[s\] (validated settings): the delay's
    /// unit impulse at D convolved with each window's box of 1/M. They sum to 1 (a constant
    /// command passes unchanged). `[1]` without shaping.
    pub fn taps(&self, h: f64) -> Vec<f64> {
        let mut taps = vec![0.0; intervals(self.delay_s, h) + 1];
        taps[intervals(self.delay_s, h)] = 1.0;
        for window in &self.smoothing_windows_s {
            let m = intervals(*window, h).max(1);
            let mut next = vec![0.0; taps.len() + m - 1];
            for (i, w) in taps.iter().enumerate() {
                for slot in &mut next[i..i + m] {
                    *slot += w / m as f64;
                }
            }
            taps = next;
        }
        taps
    }

    /// The group delay of the shaping, `h sum_i i w_i` \[s\]: how much later than the operator
    /// the reference moves (a delay of D intervals adds D h, a window of M intervals (M - 1) h / 2).
    pub fn added_delay_s(&self, h: f64) -> f64 {
        self.taps(h)
            .iter()
            .enumerate()
            .map(|(i, w)| i as f64 * w * h)
            .sum()
    }

    /// Whether the command is shaped at all (some tap other than w_0 = 1).
    pub fn is_active(&self, h: f64) -> bool {
        self.taps(h).len() > 1
    }
}

/// The shaping of a [`CommandShaping`] at run time: the taps, the history of the accepted
/// commands (a ring), and the shaped commands over the horizon. Allocated once; nothing per step.
#[derive(Debug, Clone)]
pub struct Shaper {
    taps: Vec<f64>,
    /// The last L commands, `history[(head + L - j) % L]` = c[n - j].
    history: Vec<Vector3<f64>>,
    head: usize,
    horizon: Vec<Vector3<f64>>,
}

impl Shaper {
    /// The shaper of `shaping` (validated) at interval `h` \[s\] for a horizon of `horizon`
    /// steps, at rest (every past command zero).
    pub fn new(shaping: &CommandShaping, h: f64, horizon: usize) -> Self {
        let taps = shaping.taps(h);
        Self {
            history: vec![Vector3::zeros(); taps.len()],
            taps,
            head: 0,
            horizon: vec![Vector3::zeros(); horizon + 1],
        }
    }

    /// Back at rest: every past command zero.
    pub fn reset(&mut self) {
        self.history.iter_mut().for_each(|c| *c = Vector3::zeros());
        self.head = 0;
    }

    /// Takes the newest accepted command c\[n\] \[m/s, m/s, rad/s\].
    pub fn push(&mut self, command: &Vector3<f64>) {
        self.head = (self.head + 1) % self.history.len();
        self.history[self.head] = *command;
    }

    /// c\[n - j\]: the command j steps ago (j < L).
    fn past(&self, j: usize) -> Vector3<f64> {
        let l = self.history.len();
        self.history[(self.head + l - j % l) % l]
    }

    /// The shaped command k steps ahead of the newest, `sum_i w_i c[n + k - i]`, the commands
    /// after c\[n\] taken equal to it.
    pub fn shaped(&self, k: usize) -> Vector3<f64> {
        self.taps
            .iter()
            .enumerate()
            .map(|(i, w)| *w * self.past(i.saturating_sub(k)))
            .sum()
    }

    /// The shaped commands now and over the horizon, `shaped(0..=N)`.
    pub fn horizon(&mut self) -> &[Vector3<f64>] {
        for k in 0..self.horizon.len() {
            self.horizon[k] = self.shaped(k);
        }
        &self.horizon
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: f64 = 0.02;

    #[test]
    fn taps_and_group_delays_are_those_of_the_filters() {
        assert_eq!(CommandShaping::default().taps(H), vec![1.0]);
        assert!(!CommandShaping::default().is_active(H));
        // 60 ms: three intervals.
        assert_eq!(
            CommandShaping::delay(0.06).taps(H),
            vec![0.0, 0.0, 0.0, 1.0]
        );
        assert!((CommandShaping::delay(0.06).added_delay_s(H) - 0.06).abs() < 1e-12);
        // A box of 5 intervals: 1/5 each, group delay 2 h; two boxes: a triangle over 9 taps,
        // group delay 4 h; with a 2-interval delay in front, 6 h.
        let one = CommandShaping {
            delay_s: 0.0,
            smoothing_windows_s: vec![0.1],
        };
        assert_eq!(one.taps(H), vec![0.2; 5]);
        assert!((one.added_delay_s(H) - 2.0 * H).abs() < 1e-12);
        let two = CommandShaping {
            delay_s: 0.04,
            smoothing_windows_s: vec![0.1, 0.1],
        };
        let taps = two.taps(H);
        let triangle = [1.0, 2.0, 3.0, 4.0, 5.0, 4.0, 3.0, 2.0, 1.0].map(|v| v / 25.0);
        assert_eq!(taps.len(), 11);
        assert_eq!(&taps[..2], &[0.0, 0.0]);
        for (a, b) in taps[2..].iter().zip(triangle) {
            assert!((a - b).abs() < 1e-15);
        }
        assert!((two.added_delay_s(H) - 6.0 * H).abs() < 1e-12);
        assert!((taps.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn a_delayed_command_is_known_exactly_inside_the_delay() {
        // Four intervals of delay; the operator turns from +x to +z at step 10.
        let mut shaper = Shaper::new(&CommandShaping::delay(0.08), H, 10);
        let x = Vector3::new(0.1, 0.0, 0.0);
        let z = Vector3::new(0.0, 0.1, 0.0);
        let command = |n: usize| if n < 10 { x } else { z };
        for n in 0..12 {
            shaper.push(&command(n));
            let horizon = shaper.horizon().to_vec();
            // Shaped now: c[n - 4] (zero before the start).
            let expected_now = if n >= 4 {
                command(n - 4)
            } else {
                Vector3::zeros()
            };
            assert_eq!(horizon[0], expected_now, "n = {n}");
            // Inside the delay the future is exact: c[n + k - 4] for k <= 4; beyond, c[n] held.
            for (k, shaped) in horizon.iter().enumerate() {
                let index = n + k;
                let expected = if index < 4 {
                    Vector3::zeros()
                } else if k <= 4 {
                    command(index - 4)
                } else {
                    command(n)
                };
                assert_eq!(*shaped, expected, "n = {n}, k = {k}");
            }
        }
        // At n = 11 the shaped command still goes +x for 2 more steps, then +z: the turn is
        // in the horizon 4 steps before the reference makes it.
        assert_eq!(shaper.horizon()[1], x);
        assert_eq!(shaper.horizon()[3], z);
        shaper.reset();
        assert_eq!(shaper.horizon()[0], Vector3::zeros());
    }

    #[test]
    fn a_moving_average_ramps_a_step_and_keeps_a_constant() {
        let shaping = CommandShaping {
            delay_s: 0.0,
            smoothing_windows_s: vec![0.08],
        };
        let mut shaper = Shaper::new(&shaping, H, 3);
        let v = Vector3::new(0.0, 0.0, 0.2);
        // A step from rest: 1/4, 2/4, 3/4, then the command.
        for (n, fraction) in [0.25, 0.5, 0.75, 1.0, 1.0].iter().enumerate() {
            shaper.push(&v);
            assert!((shaper.shaped(0) - v * *fraction).norm() < 1e-15, "n = {n}");
        }
        // The step's ramp seen ahead: after one push the horizon is 1/4, 2/4, 3/4, 1.
        shaper.reset();
        shaper.push(&v);
        let ahead: Vec<f64> = shaper.horizon().iter().map(|c| c[2] / 0.2).collect();
        for (a, b) in ahead.iter().zip([0.25, 0.5, 0.75, 1.0]) {
            assert!((a - b).abs() < 1e-12, "{ahead:?}");
        }
    }

    #[test]
    fn bad_settings_are_named() {
        let msg = CommandShaping::delay(-0.1)
            .validate()
            .map_err(|e| e.to_string());
        assert!(msg.err().is_some_and(|m| m.contains("shaping.delay_s")));
        let msg = CommandShaping {
            delay_s: 0.0,
            smoothing_windows_s: vec![0.1, f64::NAN],
        }
        .validate()
        .map_err(|e| e.to_string());
        assert!(
            msg.err()
                .is_some_and(|m| m.contains("smoothing_windows_s[1]"))
        );
        let msg = CommandShaping::delay(1e6)
            .validate()
            .map_err(|e| e.to_string());
        assert!(msg.err().is_some_and(|m| m.contains("10 s")));
        let many = CommandShaping {
            delay_s: 0.0,
            smoothing_windows_s: vec![0.1; 5],
        };
        assert!(many.validate().is_err());
        assert!(CommandShaping::delay(0.1).validate().is_ok());
    }
}
