//! The operator's side of the supervisor: the emergency stop and its release, the operator
//! link's checks (telegrams, sequence counter, the second track) and the command the controller
//! accepts (finite, plausible, scaled to the velocity limit, not reversing implausibly often).

use super::*;

impl Supervisor {
    /// The operator's emergency stop (ISO 13850), pressed between control steps: from the next
    /// [`Supervisor::screen`] on, a safe stop (zero flow to every valve, [`StopReason::Operator`],
    /// an [`EventKind::EmergencyStop`] event) that stays latched, whatever the sensors say,
    /// until [`Supervisor::release_operator_stop`]. Pressed while the arm is stopped for another
    /// reason, it latches that stop. Works with the checks switched off too.
    pub fn operator_stop(&mut self) {
        if !self.operator_latched {
            self.operator_pending = true;
        }
        self.operator_latched = true;
    }

    /// Enters the emergency stop pressed since the last step.
    pub(super) fn take_operator_stop(&mut self, t: f64) {
        if self.operator_pending {
            self.operator_pending = false;
            self.hold(t, EventKind::EmergencyStop, None, || {
                EventDetail::Stop(StopReason::Operator)
            });
            self.enter_stop(t, StopReason::Operator);
        }
    }

    /// Releases the operator's emergency stop, only with the operator's `command` neutral
    /// (every component exactly zero): returns whether it was released. A release never starts
    /// motion: the arm restarts as after any safe stop, once the sensors have been plausible
    /// for `recovery_s` (and, with the checks off, at once), at the measured state and with the
    /// joystick neutral.
    pub fn release_operator_stop(&mut self, command: &Vector3<f64>) -> bool {
        if !(self.operator_latched || self.residual_latched) || command.iter().any(|v| *v != 0.0) {
            return false;
        }
        self.operator_latched = false;
        self.residual_latched = false;
        self.residual_restarted_at = f64::NEG_INFINITY;
        self.operator_pending = false;
        true
    }

    /// Whether the operator's emergency stop is latched.
    pub fn operator_stop_latched(&self) -> bool {
        self.operator_latched
    }

    /// Whether a repeated motion-residual stop is latched (see
    /// [`SupervisorConfig::residual_latch_s`]): the arm stays stopped until
    /// [`Supervisor::release_operator_stop`], the operator's reset.
    pub fn fault_stop_latched(&self) -> bool {
        self.residual_latched
    }

    /// The operator link's checks at time `t` \[s\], where the command carries their channels
    /// (see [`crate::OperatorCommand`]): returns the stick reading the controller may use,
    /// zero while the link is lost or frozen (its telegram counter stood still for more than
    /// `link_timeout_s`) or the two tracks of a stick disagree. A lost link is restored once
    /// the counter moves again with every stick reading neutral; an implausible stick once its
    /// tracks agree again. Call it once per
    /// step, after [`Supervisor::screen`]. Off with the supervisor's checks (`enabled`).
    pub fn screen_link(&mut self, t: f64, command: &crate::OperatorCommand) -> Vector3<f64> {
        let reading = Vector3::from(command.velocity);
        if !self.config.enabled {
            return reading;
        }
        let neutral = reading.iter().all(|v| *v == 0.0);
        match command.sequence {
            Some(sequence) => {
                if self.link_sequence == Some(sequence) {
                    self.link_silent_s += self.h;
                } else {
                    self.link_silent_s = 0.0;
                    self.link_sequence = Some(sequence);
                }
                if self.link_silent_s > self.config.link_timeout_s + 1e-9 {
                    self.link_lost = true;
                } else if self.link_lost && self.link_silent_s == 0.0 && neutral {
                    self.link_lost = false;
                }
            }
            None => {
                self.link_sequence = None;
                self.link_silent_s = 0.0;
                self.link_lost = false;
            }
        }
        if self.link_lost {
            let (sequence, silent) = (self.link_sequence.unwrap_or(0), self.link_silent_s);
            self.hold(t, EventKind::LinkLost, None, || EventDetail::Link {
                sequence,
                silent_s: silent,
            });
        }
        let limit = self.limits.cartesian_velocity_max;
        let fraction = self.config.stick_mismatch_fraction;
        // A NaN reading is the command check's (rejected there), not a stick fault.
        self.stick_fault = command
            .redundant
            .is_some_and(|r| (0..3).any(|j| (reading[j] - r[j]).abs() > fraction * limit[j]));
        if self.stick_fault {
            let raw = command.velocity;
            let redundant = command.redundant.unwrap_or([f64::NAN; 3]);
            self.hold(t, EventKind::StickImplausible, None, || {
                EventDetail::Stick {
                    command: raw,
                    redundant,
                }
            });
        }
        if self.link_lost || self.stick_fault {
            Vector3::zeros()
        } else {
            reading
        }
    }

    /// The operator command the controller accepts at time `t` \[s\]: zero during a safe stop;
    /// zero if a component is not finite or beyond `command_plausible_factor` times the
    /// cartesian velocity limit (a corrupted message must not move the arm); scaled down, keeping
    /// its direction, if it exceeds the limit.
    pub fn accept_command(&mut self, t: f64, command: &Vector3<f64>) -> Vector3<f64> {
        let limit = self.limits.cartesian_velocity_max;
        if self.mode == Mode::SafeStop {
            return Vector3::zeros();
        }
        let factor = self.config.command_plausible_factor;
        let reversing = self.command_reversals(command);
        let implausible = reversing
            || (0..3).any(|j| !command[j].is_finite() || command[j].abs() > factor * limit[j]);
        let raw = [command[0], command[1], command[2]];
        if implausible {
            self.hold(t, EventKind::CommandRejected, None, || {
                EventDetail::CommandRejected {
                    command: raw,
                    factor,
                    limit,
                }
            });
            return Vector3::zeros();
        }
        let scale = (0..3)
            .map(|j| {
                if command[j].abs() > limit[j] {
                    limit[j] / command[j].abs()
                } else {
                    1.0
                }
            })
            .fold(1.0, f64::min);
        if scale < 1.0 {
            self.hold(t, EventKind::CommandSaturated, None, || {
                EventDetail::CommandSaturated {
                    command: raw,
                    limit,
                    scale,
                }
            });
            return command * scale;
        }
        *command
    }

    /// Whether the operator's `command` reverses implausibly often: more than
    /// `max_command_reversals` sign changes of one component (beyond a tenth of its velocity
    /// limit) within `rejection_window_s`, which no hand on a stick makes (a fast operator
    /// reverses a stick every few tenths of a second; a broken remote or a corrupted link every
    /// interval). Held until the window holds no more reversals than that.
    pub(super) fn command_reversals(&mut self, command: &Vector3<f64>) -> bool {
        let limit = self.limits.cartesian_velocity_max;
        let len = self.reversal_history.len();
        let slot = self.command_steps % len;
        let mut reversed = [false; 3];
        for j in 0..3 {
            let v = command[j];
            if v.is_finite() && v.abs() > 0.1 * limit[j] {
                let sign = v.signum();
                reversed[j] = self.command_sign[j] == -sign;
                self.command_sign[j] = sign;
            }
        }
        self.reversal_history[slot] = reversed;
        self.command_steps += 1;
        (0..3).any(|j| {
            self.reversal_history.iter().filter(|r| r[j]).count()
                > self.config.max_command_reversals
        })
    }
}
