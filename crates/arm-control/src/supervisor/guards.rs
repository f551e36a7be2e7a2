//! The last line of defence before the valves ([`Supervisor::guard_flows`]): finite, within
//! the valve and pump limits, zero during a safe stop, and the end-stop guard that slows a
//! cylinder towards its stroke end with its meter-out gain.

use super::*;

impl Supervisor {
    /// The last line of defence before the valves, at time `t` \[s\]: a non-finite reference
    /// becomes zero, each reference is clamped to its valve's limits and the set is scaled down
    /// to the pump limit (by more than a relative 1e-9; the MPC's own projection leaves less).
    /// During a safe stop every reference is zero. Returns whether anything was changed.
    pub fn guard_flows(&mut self, t: f64, flows: &mut [f64; N]) -> bool {
        if self.mode == Mode::SafeStop {
            flows.iter_mut().for_each(|u| *u = 0.0);
            return false;
        }
        let mut changed = false;
        for (i, u) in flows.iter_mut().enumerate() {
            if !u.is_finite() {
                *u = 0.0;
                changed = true;
            }
            let clamped = u.clamp(self.limits.flow_lower[i], self.limits.flow_upper[i]);
            if clamped != *u {
                changed = true;
                *u = clamped;
            }
        }
        let total: f64 = flows.iter().map(|u| u.abs()).sum();
        if total > self.limits.pump_flow_limit * (1.0 + 1e-9) {
            let scale = self.limits.pump_flow_limit / total;
            flows.iter_mut().for_each(|u| *u *= scale);
            changed = true;
        }
        changed |= self.guard_end_stops(flows);
        if changed {
            let sent = *flows;
            self.hold(t, EventKind::FlowReferenceGuarded, None, || {
                EventDetail::FlowGuard { flows: sent }
            });
        }
        changed
    }

    /// The end-stop guard: limits each flow reference towards a stroke end so that the
    /// cylinder, commanded `u` over this interval and zero flow after it, comes to rest at least
    /// `end_stop_margin_m` plus four standard deviations of the length noise short of the end.
    /// With the first-order valve of eq 3.26 from its current flow q0 (the model's, fed with the
    /// references sent), the flow after the interval is q1 = q0 + (1 - e^(-h / tau_v)) (u - q0);
    /// the cylinder moves (q0 + q1) h / 2 / A over the interval and q1 tau_v / A while the valve
    /// closes. Where the pressures are measured, that travel is taken [`Self::meter_out_gain`]
    /// times longer: the valve's feed-forward (eq 3.9) sizes the spool for the meter-in drop,
    /// and a starved supply lets the meter-out side pass many times the reference. The limit
    /// never reverses the command (at worst it becomes zero) and needs a finite length (the
    /// screened sample or its prediction). Returns whether a reference was changed.
    pub(super) fn guard_end_stops(&mut self, flows: &mut [f64; N]) -> bool {
        // The length used is a noisy sample: the margin covers four of its standard deviations.
        let margin = self.config.end_stop_margin_m + 4.0 * self.limits.sensors.length_std_m;
        let h = self.h;
        let mut changed = false;
        for (i, u) in flows.iter_mut().enumerate() {
            let l = self.guard_lengths[i];
            if !l.is_finite() || *u == 0.0 {
                continue;
            }
            let m = &self.limits.models[i];
            let tau = m.valve_time_constant;
            let a = self.valve_decay[i];
            let q0 = self.valve_flow[i];
            let lever = 0.5 * h + tau;
            let extending = *u > 0.0;
            let (room, area, capacity) = if extending {
                (
                    self.limits.cylinder_max[i] - margin - l,
                    m.cap_area,
                    self.limits.flow_upper[i],
                )
            } else {
                (
                    l - self.limits.cylinder_min[i] - margin,
                    m.cap_area * m.area_ratio,
                    -self.limits.flow_lower[i],
                )
            };
            // The valve passes up to `gain` times its reference towards the end (and its
            // current flow, where that is towards the end too); starved, nothing goes that way.
            let gain = self.meter_out_gain(i, extending, room * area, capacity, h + tau);
            if gain.is_infinite() {
                *u = 0.0;
                changed = true;
                continue;
            }
            let towards = if extending { q0 > 0.0 } else { q0 < 0.0 };
            let q0 = if towards { gain * q0 } else { q0 };
            if extending {
                let q1_max = (room * area - 0.5 * h * q0) / lever;
                let u_max = ((q1_max - (1.0 - a) * q0) / a / gain).max(0.0);
                if *u > u_max {
                    *u = u_max;
                    changed = true;
                }
            } else {
                let q1_min = -(room * area + 0.5 * h * q0) / lever;
                let u_min = ((q1_min - (1.0 - a) * q0) / a / gain).min(0.0);
                if *u < u_min {
                    *u = u_min;
                    changed = true;
                }
            }
        }
        changed
    }

    /// How many times faster than its valve model cylinder `i` may move towards a stroke end
    /// (`extending` or not) under the measured pressures: the valve's feed-forward (eq 3.9)
    /// opens the spool for the reference over the square root of the meter-in drop (P_s - P_C1
    /// extending, P_s - P_C2 retracting), but when a load or the compressed oil of the meter-in
    /// chamber drives the piston, the meter-out orifice sets the speed, sqrt(P_out / drop) times
    /// the reference (tank at gauge zero). A starved supply (drop at or below zero) makes the
    /// feed-forward open the spool fully for any reference of that sign. Both pressures are
    /// taken four noise deviations on the unsafe side, the supply extrapolated over the
    /// interval where it falls, less the pump-margin alarm's fraction of dP_LS (a supply that
    /// does not hold that margin over the inlet can fall below it within the interval). Returns
    /// 1 when `end_stop_meter_out` is off or without the pressure sensors,
    /// and 1 where even the wide-open valve (`capacity` \[m^3/s\], its flow limit at dP_LS,
    /// scaled to the meter-out drop) could not use up `room_volume` \[m^3\] over `window`
    /// \[s\] (h + tau_v): far from the ends the references are not touched; infinity when
    /// starved near an end (the reference towards it becomes zero).
    pub(super) fn meter_out_gain(
        &self,
        i: usize,
        extending: bool,
        room_volume: f64,
        capacity: f64,
        window: f64,
    ) -> f64 {
        if !self.config.end_stop_meter_out {
            return 1.0;
        }
        let p = &self.guard_pressures;
        let (Some(supply), Some(cap), Some(rod)) = (p.supply, p.cap[i], p.rod[i]) else {
            return 1.0;
        };
        if !(supply.is_finite() && cap.is_finite() && rod.is_finite()) {
            return 1.0;
        }
        let noise = 4.0 * self.limits.sensors.pressure_std_pa;
        // A supply that does not hold the pump's margin over the inlet (the pump-margin
        // alarm's fraction of dP_LS) can fall below it within the interval: starved.
        let starving = self.config.pump_margin_fraction * self.limits.margin_pressure;
        let (inlet, outlet) = if extending { (cap, rod) } else { (rod, cap) };
        let drop = supply - inlet - noise - starving;
        let outlet = (outlet + noise).max(0.0);
        let dp = self.limits.margin_pressure;
        let wide_open = capacity * (outlet.max(dp) / dp).sqrt();
        if room_volume >= wide_open * window {
            return 1.0;
        }
        if drop <= 0.0 {
            return f64::INFINITY;
        }
        (outlet / drop).sqrt().max(1.0)
    }
}
