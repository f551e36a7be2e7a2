//! The motion residual: each cylinder's measured motion against a replica of its
//! flow-controlled valve fed with the flows sent and the measured pressures, over a short and a
//! long window (`docs/safety.md`).

use nalgebra::Vector4;

use super::{EventDetail, EventKind, Mode, N, StopReason, Supervisor};

impl Supervisor {
    /// The motion residual at the new sample: per cylinder, the change of the screened length
    /// since the last interval minus the displacement its valve was told to deliver over it
    /// (the first-order valve of eq 3.26 fed with the flows sent), summed over the short and
    /// the long window, with the valve model's path over the long window. The noise of the
    /// sums is that of two samples, whatever the window: the sum of the changes is the change
    /// over the window.
    pub(super) fn motion_residual(&mut self, t: f64, screened: &Vector4<f64>) {
        let len = self.residual_ring.len();
        let slot = self.residual_count % len;
        // Where the valve model cannot be held to its word, the interval counts as nothing: a
        // stop blocks the motion towards it, and a force step rings the linkage. A pump that
        // does not hold its margin cannot give what the valves were told, and lets a load
        // driven cylinder run ahead of its command: then only a fast motion against the command (or
        // without one) counts, which no starved valve gives (its meter-in check valve holds).
        let starved = self.supply_margin.is_finite()
            && self.supply_margin < self.config.pump_margin_fraction * self.limits.margin_pressure;
        for i in 0..N {
            let change = screened[i] - self.previous_screened[i];
            let near_stop = screened[i] - self.limits.cylinder_min[i]
                < self.config.residual_stop_zone_m
                || self.limits.cylinder_max[i] - screened[i] < self.config.residual_stop_zone_m;
            let exempt = t < self.force_exempt_until[i] - 1e-9;
            let commanded = if self.replica_displacement[i].is_finite() {
                self.replica_displacement[i]
            } else {
                self.last_displacement[i]
            };
            let counted = change.is_finite() && !near_stop && !exempt;
            // Signed: the long window's check compares the measured with the commanded motion.
            (self.residual_ring[slot][i], self.commanded_ring[slot][i]) = if counted && !starved {
                (change - commanded, commanded)
            } else if counted {
                let against = if commanded > 0.0 {
                    change.min(0.0)
                } else if commanded < 0.0 {
                    change.max(0.0)
                } else {
                    change
                };
                // Only a runaway (faster than the short window's threshold over that window):
                // a starved cylinder under a heavy load sags slowly against its command.
                let fast = self.config.residual_fast_m / self.residual_short_intervals as f64;
                (if against.abs() > fast { against } else { 0.0 }, 0.0)
            } else {
                (0.0, 0.0)
            };
            self.previous_screened[i] = screened[i];
        }
        self.residual_count += 1;
        let filled = self.residual_count.min(len);
        let short = self.residual_short_intervals.min(filled);
        for i in 0..N {
            let (mut long, mut path, mut near, mut signed) = (0.0, 0.0, 0.0, 0.0);
            for back in 0..filled {
                let k = (self.residual_count - 1 - back) % len;
                long += self.residual_ring[k][i];
                path += self.commanded_ring[k][i].abs();
                signed += self.commanded_ring[k][i];
                if back < short {
                    near += self.residual_ring[k][i];
                }
            }
            self.residual_short[i] = near;
            self.residual_long[i] = long;
            self.commanded_long[i] = path;
            self.commanded_signed_long[i] = signed;
            let recovery = self.recovery_samples.min(filled);
            self.residual_recent[i] = (0..recovery)
                .map(|back| self.residual_ring[(self.residual_count - 1 - back) % len][i])
                .sum();
        }
        if !self.config.enabled || self.mode == Mode::SafeStop {
            return;
        }
        for i in 0..N {
            let slow = self.config.residual_slow_m
                + self.config.residual_slow_fraction * self.commanded_long[i];
            // The long window stops the arm only where the cylinder does not follow its valve
            // (it stands, moves the other way, or much faster): a weak valve that moves the
            // cylinder the right way at a fraction of its flow is the consistency check's
            // warning, and the loop makes up for it.
            let commanded = self.commanded_signed_long[i];
            let ratio = (commanded + self.residual_long[i]) / commanded;
            let follows = commanded != 0.0
                && ratio.is_finite()
                && ratio >= self.config.not_following_ratio
                && ratio <= 1.0 / self.config.not_following_ratio;
            let (residual, window, threshold) =
                if self.residual_short[i].abs() > self.config.residual_fast_m {
                    (
                        self.residual_short[i],
                        self.config.residual_short_s,
                        self.config.residual_fast_m,
                    )
                } else if self.residual_long[i].abs() > slow && !follows {
                    (self.residual_long[i], self.config.residual_long_s, slow)
                } else {
                    continue;
                };
            self.hold(t, EventKind::MotionResidual, Some(i), || {
                EventDetail::Residual {
                    residual_m: residual,
                    window_s: window,
                    threshold_m: threshold,
                }
            });
            self.enter_stop(
                t,
                StopReason::MotionResidual {
                    cylinder: i,
                    residual_m: residual,
                    window_s: window,
                },
            );
            self.residual_stopped = true;
            if self.config.residual_stop_latches
                || t - self.residual_restarted_at < self.config.residual_latch_s
            {
                self.residual_latched = true;
            }
        }
    }

    /// Advances the valve replica of the motion residual over the interval with the flow
    /// references `applied` \[m^3/s\]: each valve's flow-controlled feed-forward (eq 3.9: the
    /// spool reference for the reference flow over the root of the measured meter-in drop,
    /// limited to x_v,max), its spool lagging that reference with tau_v (eq 3.5), and the
    /// meter-in flow of the mean opening over the measured drop (eqs 3.6-3.8), over the piston
    /// area: the displacement the valve gives. Unlike the first-order valve of eq 3.26, which
    /// lags the flow, it lags the spool, so it knows that a valve dithered between extending
    /// and retracting passes another mean flow than its mean reference, that a fully open
    /// valve saturates at a low drop, and that a starved supply passes nothing. Without the
    /// pressures (or its gain) a cylinder has no replica (NaN): the first-order model counts.
    pub(super) fn advance_replica(&mut self, applied: &[f64; N]) {
        let (cap, rod, supply) = self.replica_pressures;
        for i in 0..N {
            let gain = self.limits.valve_gains[i];
            let m = &self.limits.models[i];
            let ar = m.area_ratio;
            if !(gain > 0.0 && supply.is_finite() && cap[i].is_finite() && rod[i].is_finite()) {
                self.replica_displacement[i] = f64::NAN;
                continue;
            }
            let u = applied[i];
            let (drop, g) = if u >= 0.0 {
                (supply - cap[i], gain)
            } else {
                (supply - rod[i], ar * gain)
            };
            let max = self.limits.max_openings[i];
            let reference = (u / (g * drop.max(1e-6).sqrt())).clamp(-max, max);
            let x0 = self.replica_spool[i];
            let x1 = x0 + self.valve_decay[i] * (reference - x0);
            self.replica_spool[i] = x1;
            let x = 0.5 * (x0 + x1);
            self.replica_displacement[i] = if x >= 0.0 {
                gain * x * (supply - cap[i]).max(0.0).sqrt() * self.h / m.cap_area
            } else {
                -ar * gain * (-x) * (supply - rod[i]).max(0.0).sqrt() * self.h / (m.cap_area * ar)
            };
        }
    }

    /// Forgets the motion residual's history (a restart).
    pub(super) fn reset_residual(&mut self) {
        self.residual_ring.iter_mut().for_each(|r| *r = [0.0; N]);
        self.commanded_ring.iter_mut().for_each(|r| *r = [0.0; N]);
        self.residual_count = 0;
        self.previous_screened = [f64::NAN; N];
        self.residual_short = [0.0; N];
        self.residual_long = [0.0; N];
        self.commanded_long = [0.0; N];
        self.residual_recent = [0.0; N];
    }
}
