//! A machine at rest: the rest and static-equilibrium states of the plant ([`Preload`]) and the
//! pump's idle point ([`pump_rest`]).

use super::*;

impl HydraulicModel {
    /// A rest state: every piston at `positions[i]` and still, spools centred, chamber
    /// pressures in equilibrium with `forces[i]`, pump at its idle equilibrium. Written into
    /// `x` ([`Self::state_len`] entries).
    ///
    /// With cross-piston leakage the only leak-free rest has equal chamber pressures,
    /// P_C1 = P_C2 = F_ext / (A_C1 - A_C2). For a pulling load (that pressure below P_t) the cap
    /// side is set to P_t and the rod side carries the load, P_C2 = (P_t A_C1 - F_ext) / A_C2;
    /// leakage then lets the piston creep slowly. The pump rests where eq 3.16 is still:
    /// P_s = P_LS + Delta P_LS with alpha_SP = c_s P_s / Q_full, unless a swash limit binds
    /// (see [`pump_rest`]).
    pub fn rest_state(&self, positions: &[f64], forces: &[f64], x: &mut [f64]) -> Result<()> {
        let n = self.cylinders.len();
        for (name, values) in [("positions", positions), ("forces", forces)] {
            if values.len() != n {
                return Err(Error::InvalidInput {
                    field: name.to_owned(),
                    value: values.len() as f64,
                    reason: "length must equal the number of actuators",
                });
            }
            if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(Error::InvalidInput {
                    field: format!("{name}[{i}]"),
                    value: *v,
                    reason: "must be finite",
                });
            }
        }
        let pt = self.pump.tank_pressure;
        let mut load = match self.pump.rule {
            LoadSensing::WorkingPort => pt,
            LoadSensing::MaxChamber => f64::NEG_INFINITY,
        };
        for (i, c) in self.cylinders.iter().enumerate() {
            let position = positions[i];
            if !(0.0..=c.stroke).contains(&position) {
                return Err(Error::InvalidInput {
                    field: format!("positions[{i}]"),
                    value: position,
                    reason: "must lie within the stroke [0, x_c,max]",
                });
            }
            let equal = forces[i] / (c.cap_area - c.rod_area);
            let (p1, p2) = if equal >= pt {
                (equal, equal)
            } else {
                (pt, (pt * c.cap_area - forces[i]) / c.rod_area)
            };
            let b = CYLINDER_STATES * i;
            x[b + POSITION] = position;
            x[b + VELOCITY] = 0.0;
            x[b + CAP_PRESSURE] = p1;
            x[b + ROD_PRESSURE] = p2;
            x[b + SPOOL] = 0.0;
            if self.pump.rule == LoadSensing::MaxChamber {
                load = load.max(p1).max(p2);
            }
        }
        let (ps, alpha) = pump_rest(&self.params.pump, load);
        let index = self.supply_pressure_index();
        x[index] = ps;
        x[index + 1] = alpha;
        Ok(())
    }

    /// The state of the machine at rest with its valves closed (static equilibrium): every
    /// piston at `positions[i]` \[m\] and still, every spool centred, the chamber pressures
    /// balancing the external forces `forces[i]` \[N\] (gravity through the linkage, tool,
    /// payload) as `preload` says, and the pump at its stand-by equilibrium for the sensed
    /// pressure ([`pump_rest`]: P_t + Delta P_LS with working-port load sensing and closed
    /// spools; the highest chamber pressure + Delta P_LS with the thesis's rule). Written into
    /// `x` ([`Self::state_len`] entries).
    ///
    /// The force balance `P_C1 A_C1 - P_C2 A_C2 = F_ext` holds to rounding; with
    /// [`Preload::EqualPressures`] this is [`Self::rest_state`] for pushing loads. Errors, naming
    /// the entry: lengths or non-finite values; a position outside `[0, x_c,max]`; a preload
    /// below the cavitation floor ([`Self::cavitation_floor`]) or opening an anti-cavitation
    /// valve; a load whose holding pressure would open the port relief valve (the machine
    /// cannot hold it at rest) or lies below the cavitation floor.
    pub fn equilibrium_state(
        &self,
        positions: &[f64],
        forces: &[f64],
        preload: Preload,
        x: &mut [f64],
    ) -> Result<()> {
        let low = match preload {
            Preload::EqualPressures => None,
            Preload::LowSide { pressure } => {
                if !pressure.is_finite() {
                    return Err(Error::InvalidInput {
                        field: "preload.pressure".into(),
                        value: pressure,
                        reason: "must be finite",
                    });
                }
                Some(pressure)
            }
        };
        self.rest_state(positions, forces, x)?;
        let pt = self.pump.tank_pressure;
        let mut load = match self.pump.rule {
            LoadSensing::WorkingPort => pt,
            LoadSensing::MaxChamber => f64::NEG_INFINITY,
        };
        for (i, c) in self.cylinders.iter().enumerate() {
            let b = CYLINDER_STATES * i;
            if let Some(pressure) = low {
                let (p1, p2) = if forces[i] >= pressure * (c.cap_area - c.rod_area) {
                    ((forces[i] + pressure * c.rod_area) / c.cap_area, pressure)
                } else {
                    (pressure, (pressure * c.cap_area - forces[i]) / c.rod_area)
                };
                x[b + CAP_PRESSURE] = p1;
                x[b + ROD_PRESSURE] = p2;
            }
            for (chamber, index) in [("cap", CAP_PRESSURE), ("rod", ROD_PRESSURE)] {
                let p = x[b + index];
                let (relief, makeup, _) = port_flows(c, p, pt);
                let floor = self.cavitation_floor().unwrap_or(f64::NEG_INFINITY);
                let reason = if relief > 0.0 {
                    Some(
                        "the holding pressure opens the port relief valve: the machine cannot hold this load at rest",
                    )
                } else if makeup > 0.0 {
                    Some(
                        "a chamber pressure this far below tank opens the anti-cavitation valve: not a rest state",
                    )
                } else if p <= floor {
                    Some("a chamber pressure at or below the cavitation floor: not a rest state")
                } else {
                    None
                };
                if let Some(reason) = reason {
                    return Err(Error::InvalidInput {
                        field: format!("forces[{i}] ({chamber} side at {p} Pa)"),
                        value: forces[i],
                        reason,
                    });
                }
            }
            if self.pump.rule == LoadSensing::MaxChamber {
                load = load.max(x[b + CAP_PRESSURE]).max(x[b + ROD_PRESSURE]);
            }
        }
        let (ps, alpha) = pump_rest(&self.params.pump, load);
        let index = self.supply_pressure_index();
        x[index] = ps;
        x[index + 1] = alpha;
        Ok(())
    }
}

/// How the chamber pressures of a machine at rest share a load
/// ([`HydraulicModel::equilibrium_state`]). A closed valve traps both chambers, so the rest
/// state is one equation (the force balance `P_C1 A_C1 - P_C2 A_C2 = F_ext`) in two pressures:
/// the preload is the second equation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Preload {
    /// Both chambers at `F_ext / (A_C1 - A_C2)`: the one split that cross-piston leakage leaves
    /// still (the rest state of [`HydraulicModel::rest_state`]), but it puts both chambers of a
    /// heavily loaded cylinder at several times the load pressure (190 bar on the arm's boom).
    EqualPressures,
    /// The chamber that does not carry the load is at `pressure` \[Pa\], the other balances the
    /// load: what a closed-centre valve leaves when it centres after a motion (the return side
    /// was connected to tank, the load side holds the load). A pushing load
    /// (`F_ext >= pressure (A_C1 - A_C2)`) is carried by the cap side,
    /// `P_C1 = (F_ext + pressure A_C2) / A_C1`; a pulling one by the rod side,
    /// `P_C2 = (pressure A_C1 - F_ext) / A_C2`. docs/hydraulics.md argues the choice of the tank
    /// pressure.
    LowSide {
        /// Pressure of the chamber that does not carry the load \[Pa\].
        pressure: f64,
    },
}

/// Idle equilibrium (P_s, alpha_SP) of the pump for a sensed load pressure with no valve
/// flow: P_s = P_LS + Delta P_LS held by alpha_SP = c_s P_s / Q_full, if that angle lies in
/// [alpha_min, limit]. If the leakage cannot absorb alpha_min's flow, the pressure climbs to
/// P_s,max (eq 3.17's upper saturation) with alpha_SP = alpha_min; if the pump cannot feed its
/// leakage at the target, it settles at alpha_SP = limit with P_s = limit Q_full / c_s.
pub fn pump_rest(pump: &crate::params::PumpParameters, load_pressure: f64) -> (f64, f64) {
    let full = pump.full_displacement_flow();
    let target = (load_pressure + pump.margin_pressure).min(pump.max_supply_pressure);
    let needed = pump.leakage * target / full;
    if needed < pump.min_swash_angle {
        (pump.max_supply_pressure, pump.min_swash_angle)
    } else if needed > pump.displacement_limit {
        (
            pump.displacement_limit * full / pump.leakage,
            pump.displacement_limit,
        )
    } else if load_pressure + pump.margin_pressure > pump.max_supply_pressure {
        // eq 3.16 still pushes alpha up: it sits at its limit while P_s is held at P_s,max
        (pump.max_supply_pressure, pump.displacement_limit)
    } else {
        (target, needed)
    }
}
