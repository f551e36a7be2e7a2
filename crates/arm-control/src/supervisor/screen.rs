//! The length sensors' screening of [`Supervisor::screen`]: each sample checked and replaced by a
//! prediction where rejected, the chamber pressures' force steps, the noise and valve-consistency
//! checks, and the restart of a stopped arm once every check allows it.

use super::*;

impl Supervisor {
    /// Checks the lengths delivered at time `t` \[s\] against the estimate of the previous
    /// interval `previous` (lengths and velocities at t - h), and returns what the estimator may
    /// use. A sample is rejected when it is not finite, lies outside the stroke by more than the
    /// tolerance, lies further from the prediction `L + h L_dot` than a cylinder can move
    /// (`speed_margin` times its fastest speed, per interval since the last accepted sample, plus
    /// `noise_gate_sigmas` standard deviations of the innovation), or repeats the previous sample
    /// exactly while the cylinder was expected to move. Too long a run of rejections, or a
    /// cylinder that does not follow its valve, stops the arm; during a stop, the arm restarts
    /// (`resumed`) once every sensor has been plausible for `recovery_s`.
    ///
    /// Without chamber pressure sensors: [`Supervisor::screen_with_pressures`] with none.
    pub fn screen(
        &mut self,
        t: f64,
        measured: &Vector4<f64>,
        previous: &Estimate,
        command: &Vector3<f64>,
    ) -> Screened {
        self.screen_with_pressures(t, measured, &ChamberPressures::NONE, previous, command)
    }

    /// [`Supervisor::screen`] with the chamber pressures measured at `t`, where fitted: a cap-
    /// or rod-side pressure that changed by more than `force_step_pa` since the last interval
    /// is a force on the machine ([`EventKind::ForceStep`]), and the noise check leaves that
    /// cylinder's innovations out for `force_step_s` (its ringing is motion, not sensor noise).
    pub fn screen_with_pressures(
        &mut self,
        t: f64,
        measured: &Vector4<f64>,
        pressures: &ChamberPressures,
        previous: &Estimate,
        command: &Vector3<f64>,
    ) -> Screened {
        for row in &mut self.held_now {
            *row = [false; N + 1];
        }
        self.events.clear();
        self.resumed = false;
        self.guard_lengths = [measured[0], measured[1], measured[2], measured[3]];
        self.take_pressures(pressures);
        self.take_operator_stop(t);
        if !self.config.enabled {
            // Only the operator's emergency stop stops an unsupervised arm: released, it
            // restarts at once (with a neutral joystick, as any restart).
            let resume = self.mode == Mode::SafeStop
                && !self.operator_latched
                && command.iter().all(|v| *v == 0.0);
            if resume {
                self.mode = Mode::Normal;
                self.resumed = true;
                let stopped = t - self.stop_since;
                self.hold(t, EventKind::Resumed, None, || EventDetail::Resumed {
                    stopped_s: stopped,
                });
            }
            self.step += 1;
            return Screened {
                lengths: *measured,
                resumed: self.resumed,
            };
        }
        self.force_steps(t, pressures);
        self.check_pressures(t, pressures);
        let mut screened = *measured;
        let mut accepted = [false; N];
        let slot = self.step % self.rejection_history.len();
        for i in 0..N {
            let (length, ok) = self.screen_sample(t, i, measured[i], previous, slot);
            screened[i] = length;
            accepted[i] = ok;
        }
        self.consistency(t, &screened, &accepted);
        self.motion_residual(t, &screened);
        self.guard_lengths = [screened[0], screened[1], screened[2], screened[3]];

        self.restart_when_plausible(t, measured, command);
        self.step += 1;
        Screened {
            lengths: screened,
            resumed: self.resumed,
        }
    }

    /// Takes the interval's pressure samples: the guard's copy (its supply extrapolated when
    /// falling) and the readings the replica channels are compared with.
    fn take_pressures(&mut self, pressures: &ChamberPressures) {
        self.guard_pressures = *pressures;
        // The supply the guard counts on: a falling supply extrapolated over one interval (a
        // saturated load-sensing pump swings it by tens of bar per interval); no sample this
        // interval: unknown, and the guard falls back to its valve model.
        let supply = pressures.supply.filter(|p| p.is_finite());
        let last = self.last_supply;
        self.guard_pressures.supply = supply.map(|now| {
            if last.is_finite() {
                (2.0 * now - last).min(now)
            } else {
                now
            }
        });
        self.last_supply = supply.unwrap_or(f64::NAN);
        let read = |p: Option<f64>| p.filter(|v| v.is_finite()).unwrap_or(f64::NAN);
        self.replica_pressures = (
            pressures.cap.map(read),
            pressures.rod.map(read),
            read(pressures.supply),
        );
    }

    /// Screens cylinder `i`'s length sample `y` at `t` against the previous estimate: returns
    /// the length the estimator may use (the sample, or the valve model's bridge) and whether
    /// the sample was accepted. `slot` is this interval's place in the rejection history.
    fn screen_sample(
        &mut self,
        t: f64,
        i: usize,
        y: f64,
        previous: &Estimate,
        slot: usize,
    ) -> (f64, bool) {
        let h = self.h;
        let (low, high) = (
            self.limits.cylinder_min[i] - self.limits.stroke_tolerance,
            self.limits.cylinder_max[i] + self.limits.stroke_tolerance,
        );
        let predicted = previous.lengths[i] + previous.velocities[i] * h;
        let expected_motion = previous.velocities[i]
            .abs()
            .max((self.valve_flow[i] / self.area(i, self.valve_flow[i])).abs())
            * h;
        let rejection = if !y.is_finite() {
            Some(Rejection::NonFinite)
        } else if y < low || y > high {
            Some(Rejection::OutsideStroke)
        } else if (y - predicted).abs() > self.gate(i, self.rejected_run[i]) {
            Some(Rejection::Jump)
        } else if y == self.last_raw[i] && expected_motion > self.config.stale_min_motion_m {
            Some(Rejection::Stale)
        } else {
            None
        };
        // Plausibility for a restart: finite, in the stroke, close to the previous sample,
        // and alive (changing) if the fault was a frozen value.
        let rest_gate = self.gate(i, 0);
        let plausible = y.is_finite()
            && (low..=high).contains(&y)
            && self.last_raw[i].is_finite()
            && (y - self.last_raw[i]).abs() <= rest_gate
            && !(self.needs_liveness[i] && y == self.last_raw[i]);
        self.plausible_run[i] = if plausible {
            self.plausible_run[i] + 1
        } else {
            0
        };
        // 0: accepted, 1: rejected, 2: rejected as a value no cylinder can produce (a jump
        // or outside the stroke).
        let class = match rejection {
            None => 0u8,
            Some(Rejection::Jump | Rejection::OutsideStroke) => 2,
            Some(_) => 1,
        };
        let old = self.rejection_history[slot][i];
        self.rejections_in_window[i] -= usize::from(old > 0);
        self.jumps_in_window[i] -= usize::from(old == 2);
        self.rejection_history[slot][i] = class;
        self.rejections_in_window[i] += usize::from(class > 0);
        self.jumps_in_window[i] += usize::from(class == 2);
        let length = match rejection {
            Some(r) => {
                if !self.model_length[i].is_finite() {
                    self.model_length[i] = previous.lengths[i];
                }
                self.bridge_sample(t, i, y, r, (low, high), predicted);
                self.model_length[i]
            }
            None => {
                self.accept_sample(t, i, y, predicted);
                y
            }
        };
        self.last_raw[i] = y;
        let rms = self.innovation_ms[i].sqrt();
        if rms > self.config.noise_alarm_factor * self.nominal_innovation {
            let nominal = self.nominal_innovation;
            self.hold(t, EventKind::SensorNoisy, Some(i), || EventDetail::Noise {
                innovation_rms_m: rms,
                nominal_m: nominal,
            });
            self.enter_stop(
                t,
                StopReason::Noise {
                    cylinder: i,
                    ratio: rms / nominal,
                },
            );
        }
        (length, rejection.is_none())
    }

    /// A rejected sample `y` of cylinder `i` (for reason `r`; the stroke's bounds `(low, high)`
    /// with their tolerance, the `predicted` length): the valve model carries the length on
    /// from the model's last length (the caller seeds it from the estimate where it has none),
    /// the event is raised, and too long or too dense a run of rejections stops the arm.
    fn bridge_sample(
        &mut self,
        t: f64,
        i: usize,
        y: f64,
        r: Rejection,
        (low, high): (f64, f64),
        predicted: f64,
    ) {
        let h = self.h;
        // Carry on with the model: the last length plus what the valve was told to
        // deliver over the interval (eq 3.26's first-order valve).
        self.model_length[i] += self.last_displacement[i];
        self.rejected[i] = true;
        self.rejected_run[i] += 1;
        // One bridged sample leaves the prediction as good as a measured one (one
        // interval of the valve model); from two on, the next two innovations carry
        // the model's error rather than the sensor's noise.
        if self.rejected_run[i] >= 2 {
            self.since_gap[i] = 0;
        }
        if r == Rejection::Stale {
            self.needs_liveness[i] = true;
        }
        let last = self.last_raw[i];
        self.hold(t, r.kind(), Some(i), || match r {
            Rejection::NonFinite => EventDetail::Sample { length_m: y },
            Rejection::OutsideStroke => EventDetail::OutsideStroke {
                length_m: y,
                low_m: low,
                high_m: high,
            },
            Rejection::Jump => EventDetail::Jump {
                length_m: y,
                from_prediction_m: y - predicted,
            },
            Rejection::Stale => EventDetail::Stale {
                length_m: y,
                previous_m: last,
            },
        });
        let bridged = self.rejected_run[i] as f64 * h;
        // Rejections need not be consecutive to leave the estimator on the model:
        // an intermittent fault (large noise) alternates rejected and accepted
        // samples. More than the bridging budget rejected within the rejection
        // window stops the arm too.
        // Impossible values are the stronger sign: more than `max_jumps_in_window`
        // of them within the window is a broken sensor, not a glitch.
        let in_window = self.rejections_in_window[i] as f64 * h;
        if self.mode == Mode::Normal
            && (in_window > self.config.max_prediction_s + 1e-9
                || self.jumps_in_window[i] > self.config.max_jumps_in_window)
            && bridged <= self.config.max_prediction_s + 1e-9
        {
            self.enter_stop(
                t,
                StopReason::IntermittentSamples {
                    cylinder: i,
                    rejected_s: in_window,
                    window_s: self.config.rejection_window_s,
                    last: r,
                },
            );
        }
        if bridged > self.config.max_prediction_s + 1e-9 {
            self.enter_stop(
                t,
                StopReason::NoPlausibleSample {
                    cylinder: i,
                    bridged_s: bridged,
                    last: r,
                },
            );
        }
    }

    /// An accepted sample `y` of cylinder `i`: the model restarts from it and its innovation
    /// against the `predicted` length feeds the noise level.
    fn accept_sample(&mut self, t: f64, i: usize, y: f64, predicted: f64) {
        let h = self.h;
        self.rejected[i] = false;
        self.rejected_run[i] = 0;
        self.model_length[i] = y;
        if self.step == 0 {
            self.innovation_ms[i] = self.nominal_innovation.powi(2);
        }
        // The first two samples after a gap carry the prediction's error, not the
        // sensor's noise.
        if self.since_gap[i] >= 2 && t >= self.force_exempt_until[i] - 1e-9 {
            // The prediction L + h L_dot assumes constant velocity; the valve model
            // knows how the commanded flow changed over the interval (eq 3.26), so
            // its change of displacement is the acceleration's part, which fast
            // motion would otherwise report as noise.
            let innovation = y - predicted - self.displacement_change[i];
            let alpha = (h / self.config.noise_window_s).min(1.0);
            self.innovation_ms[i] += alpha * (innovation * innovation - self.innovation_ms[i]);
        }
        self.since_gap[i] = self.since_gap[i].saturating_add(1);
    }

    /// Restarts a stopped arm at `t` \[s\] once every check allows it: every length and
    /// pressure sensor plausible for `recovery_s`, no motion unlike the closed valves after a
    /// motion-residual stop, the length channels in agreement, no latch (the emergency stop, a
    /// repeated fault stop), and, unless `restart` is automatic, the joystick neutral.
    pub(super) fn restart_when_plausible(
        &mut self,
        t: f64,
        measured: &Vector4<f64>,
        command: &Vector3<f64>,
    ) {
        let sensors_clear = [
            EventKind::SensorNoisy,
            EventKind::SensorNonFinite,
            EventKind::SensorOutsideStroke,
            EventKind::SensorJump,
            EventKind::SensorStale,
        ]
        .iter()
        .all(|k| !self.held_now[k.index()].iter().any(|b| *b));
        // After a motion-residual stop, nothing may still move unlike its (closed) valve.
        let residual_clear = !self.residual_stopped
            || self
                .residual_recent
                .iter()
                .all(|r| r.abs() < self.config.residual_restart_m);
        if self.mode == Mode::SafeStop
            && !self.operator_latched
            && !self.residual_latched
            && self.channels_agree_run >= self.recovery_samples
            && t - self.stop_since >= self.config.recovery_s - 1e-9
            && sensors_clear
            && residual_clear
            && self
                .pressure_plausible
                .iter()
                .all(|&n| n >= self.recovery_samples)
            && self
                .plausible_run
                .iter()
                .all(|&n| n >= self.recovery_samples)
            && (self.config.restart == Restart::Automatic || command.iter().all(|v| *v == 0.0))
        {
            self.mode = Mode::Normal;
            self.resumed = true;
            self.rejected_run = [0; N];
            self.rejection_history.iter_mut().for_each(|r| *r = [0; N]);
            self.rejections_in_window = [0; N];
            self.jumps_in_window = [0; N];
            self.failure_run = 0;
            self.needs_liveness = [false; N];
            self.steps_since_reset = 0;
            self.low_margin_time = 0.0;
            self.model_length = [measured[0], measured[1], measured[2], measured[3]];
            self.since_gap = [0; N];
            self.reset_residual();
            if self.residual_stopped {
                self.residual_restarted_at = t;
            }
            self.residual_stopped = false;
            let stopped = t - self.stop_since;
            self.hold(t, EventKind::Resumed, None, || EventDetail::Resumed {
                stopped_s: stopped,
            });
        }
    }

    /// The valve-consistency check at the new sample: measured over commanded displacement of
    /// each cylinder over the last `consistency_window_s`, evaluated when the valve commanded at
    /// least `consistency_min_motion_m` in one direction throughout (a reversing valve is not
    /// compared: the valve's response to it is not linear) and both ends of the window are
    /// accepted samples. A condition is reported when it held for a tenth of the window.
    pub(super) fn consistency(&mut self, t: f64, screened: &Vector4<f64>, accepted: &[bool; N]) {
        let slots = self.window + 1;
        let now = self.steps_since_reset % slots;
        self.screened_history[now] =
            std::array::from_fn(|i| if accepted[i] { screened[i] } else { f64::NAN });
        self.flow_ratio = [f64::NAN; N];
        if self.mode == Mode::SafeStop || self.steps_since_reset < self.window {
            self.consistency_run = [(0, 0); N];
            return;
        }
        let then = (self.steps_since_reset - self.window) % slots;
        let persist = (self.window / 10).max(1);
        for i in 0..N {
            let expected: f64 = self.displacement_history.iter().map(|d| d[i]).sum();
            let one_way = self
                .displacement_history
                .iter()
                .all(|d| d[i] * expected > 0.0);
            let measured = self.screened_history[now][i] - self.screened_history[then][i];
            if !measured.is_finite()
                || !one_way
                || expected.abs() < self.config.consistency_min_motion_m
            {
                self.consistency_run[i] = (0, 0);
                continue;
            }
            let ratio = measured / expected;
            self.flow_ratio[i] = ratio;
            // 1: not following, 2: weak, 3: fast, 0: consistent.
            let class = if ratio < self.config.not_following_ratio {
                1
            } else if ratio < self.config.weak_actuator_ratio {
                2
            } else if ratio > 1.0 / self.config.weak_actuator_ratio {
                3
            } else {
                0
            };
            let run = &mut self.consistency_run[i];
            *run = if class == run.0 {
                (class, run.1 + 1)
            } else {
                (class, 1)
            };
            if class == 0 || run.1 < persist {
                continue;
            }
            let window = self.config.consistency_window_s;
            let kind = match class {
                1 => EventKind::NotFollowingValve,
                2 => EventKind::ActuatorWeak,
                _ => EventKind::ActuatorFast,
            };
            self.hold(t, kind, Some(i), || EventDetail::Consistency {
                measured_m: measured,
                commanded_m: expected,
                window_s: window,
                ratio,
            });
        }
    }
}
