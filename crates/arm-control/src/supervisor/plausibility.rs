//! The plausibility of the pressure transducers (finite, in range, live, not noisy outside a
//! force step's ring), the force steps that ring the linkage, and the cross-check of a
//! length measurement's two channels (`docs/safety.md`).

use nalgebra::Vector4;

use super::{
    ChamberPressures, EventDetail, EventKind, N, PRESSURE_FLOOR_PA, PressureCheck, StopReason,
    Supervisor,
};

impl Supervisor {
    /// Finds the force steps of this interval in the chamber pressures and starts the noise
    /// check's exemption of each cylinder that had one.
    pub(super) fn force_steps(&mut self, t: f64, pressures: &ChamberPressures) {
        let sides = [pressures.cap, pressures.rod];
        let mut steps = [0.0f64; N];
        for i in 0..N {
            let mut change = [f64::NAN; 2];
            for (side, measured) in sides.iter().enumerate() {
                let now = measured[i].filter(|p| p.is_finite()).unwrap_or(f64::NAN);
                change[side] = now - self.last_pressures[side][i];
                self.last_pressures[side][i] = now;
            }
            let model = &self.limits.models[i];
            let force = change[0] * model.cap_area - change[1] * model.cap_area * model.area_ratio;
            if force.is_finite() {
                steps[i] = force.abs();
            }
            // A NaN change (no sensor, or no previous sample) is no step.
            let step = change.iter().any(|d| d.abs() > self.config.force_step_pa);
            // A new exemption starts no sooner than `force_step_s` after the last one ended.
            let exempt = self.config.force_step_s;
            let next_from = self.force_exempt_until[i] + exempt;
            if step && exempt > 0.0 && t >= next_from - 1e-9 {
                self.force_exempt_until[i] = t + exempt;
                self.hold(t, EventKind::ForceStep, Some(i), || {
                    EventDetail::ForceStep {
                        cap_change_pa: change[0],
                        rod_change_pa: change[1],
                        exempt_s: exempt,
                    }
                });
            }
        }
        // A payload loads every cylinder that carries it (both booms always), a transducer's
        // step only its own: the second-largest step is the payload's.
        steps.sort_unstable_by(|a, b| b.total_cmp(a));
        self.step_force = steps[1];
    }

    /// The pressure transducers' plausibility at time `t` \[s\]: each fitted reading must be
    /// finite and inside [`PRESSURE_FLOOR_PA`, 1.1 times the reliefs' setting]; it must not
    /// repeat exactly for `pressure_stale_intervals` intervals in a row (a transducer with
    /// noise never does; only checked where the noise is specified); and a chamber
    /// transducer's second-difference level (time constant `noise_window_s`) must stay below
    /// `pressure_noise_alarm_pa`, outside the force-step exemption of its cylinder. A failure
    /// stops the arm: the valves' feed-forward reads the chamber transducers, so a failed one
    /// makes its valve deliver another flow than it is told. A transducer counts as plausible
    /// again once it has passed every check for `recovery_s`.
    pub(super) fn check_pressures(&mut self, t: f64, pressures: &ChamberPressures) {
        let readings = pressures.readings();
        if self.held_now[EventKind::ForceStep.index()]
            .iter()
            .any(|b| *b)
        {
            self.pressure_ring_until = t + self.config.pressure_ring_s;
        }
        let alpha = (self.h / self.config.noise_window_s).min(1.0);
        let stale_checked = self.limits.sensors.pressure_std_pa > 0.0;
        for (k, reading) in readings.iter().enumerate() {
            let Some(p) = *reading else {
                self.pressure_plausible[k] = usize::MAX;
                continue;
            };
            let last = self.pressure_last[0][k];
            let before = self.pressure_last[1][k];
            self.pressure_last[1][k] = last;
            self.pressure_last[0][k] = p;
            self.pressure_repeats[k] = if p == last {
                self.pressure_repeats[k] + 1
            } else {
                0
            };
            let cylinder = (k < 2 * N).then_some(k % N);
            // The linkage rings on the oil for a few tenths of a second after a force step
            // (a payload landing): its chambers' second differences are motion, not noise.
            // A force on the tool rings every chamber, not only those whose pressure stepped.
            let exempt = cylinder.is_some() && t < self.pressure_ring_until - 1e-9;
            if k < 2 * N && p.is_finite() && last.is_finite() && before.is_finite() && !exempt {
                let d2 = p - 2.0 * last + before;
                self.pressure_ms[k] += alpha * (d2 * d2 - self.pressure_ms[k]);
            }
            let check = if !p.is_finite() {
                Some(PressureCheck::NonFinite)
            } else if p < PRESSURE_FLOOR_PA || p > 1.1 * self.limits.pressure_max {
                Some(PressureCheck::OutsideRange)
            } else if stale_checked
                && self.pressure_repeats[k] >= self.config.pressure_stale_intervals
            {
                Some(PressureCheck::Stale)
            } else if self.pressure_ms[k].sqrt() > self.config.pressure_noise_alarm_pa {
                Some(PressureCheck::Noisy)
            } else {
                None
            };
            let Some(check) = check else {
                self.pressure_plausible[k] = self.pressure_plausible[k].saturating_add(1);
                continue;
            };
            self.pressure_plausible[k] = 0;
            if !self.config.enabled {
                continue;
            }
            self.hold(t, EventKind::PressureSensorFault, cylinder, || {
                EventDetail::Pressure {
                    sensor: k,
                    reading_pa: p,
                    check,
                }
            });
            self.enter_stop(t, StopReason::PressureSensor { sensor: k, check });
        }
    }

    /// The two channels of the length measurement at `t` \[s\], where the machine has the
    /// second (`redundant`; after [`Supervisor::screen_with_pressures`] in the same interval):
    /// a cylinder whose channels disagree by more than `length_mismatch_m` in two intervals in
    /// a row ([`EventKind::SensorMismatch`]) stops the arm, and the arm restarts only once
    /// every cylinder's channels agree. A non-finite channel is the finite check's.
    pub fn screen_length_channels(
        &mut self,
        t: f64,
        measured: &Vector4<f64>,
        redundant: Option<&[f64; 4]>,
    ) {
        let Some(second) = redundant.filter(|_| self.config.enabled) else {
            self.mismatch_run = [0; N];
            self.channels_agree_run = usize::MAX;
            return;
        };
        if self.channels_agree_run == usize::MAX {
            // The second channel appears: it has agreed as long as the arm has run.
            self.channels_agree_run = self.recovery_samples;
        }
        self.channels_agree_run = self.channels_agree_run.saturating_add(1);
        for i in 0..N {
            let (a, b) = (measured[i], second[i]);
            let differ =
                a.is_finite() && b.is_finite() && (a - b).abs() > self.config.length_mismatch_m;
            if !differ {
                self.mismatch_run[i] = 0;
                continue;
            }
            self.channels_agree_run = 0;
            self.mismatch_run[i] += 1;
            if self.mismatch_run[i] >= 2 {
                self.hold(t, EventKind::SensorMismatch, Some(i), || {
                    EventDetail::Channels {
                        first_m: a,
                        second_m: b,
                    }
                });
                self.enter_stop(
                    t,
                    StopReason::LengthMismatch {
                        cylinder: i,
                        difference_m: a - b,
                    },
                );
            }
        }
    }

    /// The valves' spool positions at `t` \[s\], where they report them (`spools`; after
    /// [`Supervisor::screen_with_pressures`] in the same interval), against the valve replica
    /// of the motion residual (where each spool's reference has driven it): a spool further
    /// than `spool_mismatch_fraction` of its largest opening from it in two intervals in a row
    /// ([`EventKind::SpoolMismatch`]) stops the arm, latched until the operator's reset (a
    /// valve that does not follow its reference is broken). A cylinder without a replica (no
    /// pressures) or a non-finite reading is not judged.
    pub fn screen_spools(&mut self, t: f64, spools: Option<&[f64; 4]>) {
        let Some(spools) = spools.filter(|_| self.config.enabled) else {
            self.spool_mismatch_run = [0; N];
            self.spool_mismatch = [f64::NAN; N];
            return;
        };
        for i in 0..N {
            let (measured, expected) = (spools[i], self.replica_spool[i]);
            let limit = self.config.spool_mismatch_fraction * self.limits.max_openings[i];
            let judged = measured.is_finite()
                && self.replica_displacement[i].is_finite()
                && limit.is_finite();
            self.spool_mismatch[i] = if judged {
                (measured - expected) / self.limits.max_openings[i]
            } else {
                f64::NAN
            };
            if !(judged && (measured - expected).abs() > limit) {
                self.spool_mismatch_run[i] = 0;
                continue;
            }
            self.spool_mismatch_run[i] += 1;
            if self.spool_mismatch_run[i] >= 2 {
                self.hold(t, EventKind::SpoolMismatch, Some(i), || {
                    EventDetail::Channels {
                        first_m: measured,
                        second_m: expected,
                    }
                });
                self.enter_stop(
                    t,
                    StopReason::SpoolMismatch {
                        cylinder: i,
                        measured_m: measured,
                        expected_m: expected,
                    },
                );
                self.residual_latched = true;
            }
        }
    }
}
