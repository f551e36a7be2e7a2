//! The nonlinear hybrid model (eqs 3.1-3.17) as an ODE `dx/dt = f(x, u)` with its analytic
//! Jacobian, for N cylinders on one shared load-sensing pump.
//!
//! State layout (SI): for cylinder `i`, five entries from `CYLINDER_STATES * i`:
//! position x_c \[m\], velocity v_c [m/s], cap-side pressure P_C1 \[Pa\], rod-side pressure P_C2
//! \[Pa\], spool position x_v \[m\]; then the pump: supply pressure P_s \[Pa\] and normalised swash
//! angle alpha_SP [-]. Inputs ([`Inputs`]), all held over a control interval: per cylinder one
//! valve command (x_v,ref \[m\] or Q_v,ref [m^3/s], by [`ValveControl`]), the external force
//! F_ext \[N\] (positive opposes extension) and the offsets of the pressure readings that the
//! flow controller's feed-forward uses \[Pa\]; and optionally the mass matrix of a rigid load on
//! the rods \[kg\] ([`crate::load`]).

use crate::error::{Error, Result};
use crate::load::{check_load_mass, cholesky, cholesky_solve, total_mass};
use crate::params::{HydraulicParameters, LoadSensing, ValveControl};
use serde::{Deserialize, Serialize};

use crate::smooth::{check_root, friction_tanh, gate, signed_root, smoothstep, soft_ramp};

/// The standard atmosphere \[Pa\]: the absolute pressure of the model's zero when no
/// [`crate::params::EntrainedAirParameters::atmospheric_pressure`] is given.
pub const STANDARD_ATMOSPHERE: f64 = 101_325.0;

/// Number of states per cylinder (x_c, v_c, P_C1, P_C2, x_v).
pub const CYLINDER_STATES: usize = 5;
/// Number of pump states (P_s, alpha_SP).
pub const PUMP_STATES: usize = 2;
/// Offset of x_c within a cylinder's block.
pub const POSITION: usize = 0;
/// Offset of v_c within a cylinder's block.
pub const VELOCITY: usize = 1;
/// Offset of P_C1 within a cylinder's block.
pub const CAP_PRESSURE: usize = 2;
/// Offset of P_C2 within a cylinder's block.
pub const ROD_PRESSURE: usize = 3;
/// Offset of x_v within a cylinder's block.
pub const SPOOL: usize = 4;

/// Index into the partial-derivative arrays: d/dP_C1.
const D_P1: usize = 0;
/// d/dP_C2.
const D_P2: usize = 1;
/// d/dx_v.
const D_XV: usize = 2;
/// d/dP_s.
const D_PS: usize = 3;

mod constants;
mod equilibrium;
mod inputs;
#[cfg(test)]
mod tests;

use constants::{CounterbalanceConstants, CylinderConstants, PumpConstants, derive, port_flows};
pub use equilibrium::{Preload, pump_rest};
pub use inputs::{Inputs, PressureSensorOffsets, validate_inputs, validate_pressure_offsets};

/// Algebraic quantities of one cylinder and their partial derivatives with respect to
/// (P_C1, P_C2, x_v, P_s).
#[derive(Debug, Clone, Copy, Default)]
struct CylinderAlgebra {
    cap_flow: f64,
    d_cap_flow: [f64; 4],
    rod_flow: f64,
    d_rod_flow: [f64; 4],
    supply_flow: f64,
    d_supply_flow: [f64; 4],
    load_pressure: f64,
    d_load_pressure: [f64; 4],
    spool_reference: f64,
    d_spool_reference: [f64; 4],
    /// Opening of the counterbalance valve (1 when none is fitted).
    counterbalance_opening: f64,
}

impl CylinderAlgebra {
    /// The counterbalance valve `cb` scales the outflow of the chamber it holds by its
    /// opening (at chamber pressures `p1`, `p2`, tank `pt` and spool `xv`).
    #[inline(always)]
    fn gate_counterbalance<const DERIVATIVES: bool>(
        &mut self,
        cb: &CounterbalanceConstants,
        p1: f64,
        p2: f64,
        pt: f64,
        xv: f64,
    ) {
        let (load, pilot, load_index, pilot_index) = if cb.on_cap {
            (p1, p2, D_P1, D_P2)
        } else {
            (p2, p1, D_P2, D_P1)
        };
        let (w, dw_load, dw_pilot) = cb.opening(load, pilot, pt);
        self.counterbalance_opening = w;
        let draining = if cb.on_cap { xv < 0.0 } else { xv >= 0.0 };
        let (flow, d_flow) = if cb.on_cap {
            (&mut self.cap_flow, &mut self.d_cap_flow)
        } else {
            (&mut self.rod_flow, &mut self.d_rod_flow)
        };
        if draining && *flow < 0.0 {
            let q = *flow;
            if DERIVATIVES {
                for d in d_flow.iter_mut() {
                    *d *= w;
                }
                d_flow[load_index] += q * dw_load;
                d_flow[pilot_index] += q * dw_pilot;
            }
            *flow = q * w;
        }
    }

    /// Closed lock valves: no flow between the section and the chambers, nor its slopes.
    #[inline(always)]
    fn seal(&mut self) {
        self.cap_flow = 0.0;
        self.rod_flow = 0.0;
        self.supply_flow = 0.0;
        self.d_cap_flow = [0.0; 4];
        self.d_rod_flow = [0.0; 4];
        self.d_supply_flow = [0.0; 4];
    }
}

/// Everything a caller may want to read about one cylinder at an instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CylinderOutputs {
    /// Piston position x_c \[m\].
    pub position: f64,
    /// Piston velocity v_c [m/s].
    pub velocity: f64,
    /// Cap-side pressure P_C1 \[Pa\].
    pub cap_pressure: f64,
    /// Rod-side pressure P_C2 \[Pa\].
    pub rod_pressure: f64,
    /// Spool position x_v \[m\].
    pub spool_position: f64,
    /// Spool reference x_v,ref the valve is following \[m\] (eq 3.5 or 3.10).
    pub spool_reference: f64,
    /// Flow into the cap side Q_C1 [m^3/s] (eq 3.7; its outflow scaled by the
    /// counterbalance valve's opening when one sits in the cap side's line).
    pub cap_flow: f64,
    /// Flow into the rod side Q_C2 [m^3/s] (eq 3.8; likewise for a rod-side counterbalance
    /// valve).
    pub rod_flow: f64,
    /// Signed metered supply flow, the Q_v of the first-order model: +Q_C1 when the spool
    /// connects the cap side to the pump, -Q_C2 when it connects the rod side [m^3/s].
    pub valve_flow: f64,
    /// Pressure this valve section reports to the load-sense line \[Pa\].
    pub load_pressure: f64,
    /// End-stop contact force on the piston (positive pushes towards extension) \[N\].
    pub end_stop_force: f64,
    /// Flow out of the cap side through its port relief valve to tank [m^3/s] (>= 0; 0 when
    /// none is fitted).
    pub cap_relief_flow: f64,
    /// Flow out of the rod side through its port relief valve to tank [m^3/s] (>= 0).
    pub rod_relief_flow: f64,
    /// Flow from tank into the cap side through its anti-cavitation valve [m^3/s] (>= 0).
    pub cap_anti_cavitation_flow: f64,
    /// Flow from tank into the rod side through its anti-cavitation valve [m^3/s] (>= 0).
    pub rod_anti_cavitation_flow: f64,
    /// The cap side is at the cavitation floor ([`HydraulicModel::is_cavitating`]).
    pub cap_cavitating: bool,
    /// The rod side is at the cavitation floor ([`HydraulicModel::is_cavitating`]).
    pub rod_cavitating: bool,
    /// Opening of the counterbalance valve, 0 (closed: the load chamber cannot drain) to 1
    /// (fully open), from the pressures whether or not flow passes
    /// ([`crate::params::CounterbalanceParameters`]); 1 when none is fitted.
    pub counterbalance_opening: f64,
}

impl CylinderOutputs {
    /// Whether either port relief valve passes flow.
    pub fn relieving(&self) -> bool {
        self.cap_relief_flow > 0.0 || self.rod_relief_flow > 0.0
    }

    /// Whether either chamber is at the cavitation floor.
    pub fn cavitating(&self) -> bool {
        self.cap_cavitating || self.rod_cavitating
    }
}

/// Pump quantities at an instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PumpOutputs {
    /// Supply pressure P_s \[Pa\].
    pub supply_pressure: f64,
    /// Normalised swash angle alpha_SP [-].
    pub swash_angle: f64,
    /// Pump flow Q_p [m^3/s] (eq 3.13).
    pub pump_flow: f64,
    /// Consumption Q_sys [m^3/s] (eq 3.15): flow from the pump into the valves.
    pub system_flow: f64,
    /// Sensed load pressure P_LS \[Pa\] (eq 3.14 or the working-port rule).
    pub load_sense_pressure: f64,
}

/// The hydraulic system as an ODE: right-hand side, analytic Jacobian, outputs, rest states.
#[derive(Debug, Clone)]
pub struct HydraulicModel {
    params: HydraulicParameters,
    cylinders: Vec<CylinderConstants>,
    pump: PumpConstants,
}

impl HydraulicModel {
    /// Validates `params` and derives the constants.
    pub fn new(params: HydraulicParameters) -> Result<Self> {
        params.validate()?;
        let (cylinders, pump) = derive(&params);
        Ok(Self {
            params,
            cylinders,
            pump,
        })
    }

    /// The parameters in use.
    pub fn parameters(&self) -> &HydraulicParameters {
        &self.params
    }

    /// Replaces the parameters (for example a fault knob between two control intervals).
    /// The new set is validated first and must keep the number of actuators.
    pub fn set_parameters(&mut self, params: HydraulicParameters) -> Result<()> {
        params.validate()?;
        if params.actuators.len() != self.cylinders.len() {
            return Err(Error::InvalidStructure(format!(
                "the number of actuators cannot change on a model ({} -> {})",
                self.cylinders.len(),
                params.actuators.len()
            )));
        }
        let (cylinders, pump) = derive(&params);
        self.params = params;
        self.cylinders = cylinders;
        self.pump = pump;
        Ok(())
    }

    /// Number of actuators N.
    pub fn actuator_count(&self) -> usize {
        self.cylinders.len()
    }

    /// Length of the state vector, `5 N + 2`.
    pub fn state_len(&self) -> usize {
        CYLINDER_STATES * self.cylinders.len() + PUMP_STATES
    }

    /// Index of P_s in the state vector (alpha_SP follows it).
    pub fn supply_pressure_index(&self) -> usize {
        CYLINDER_STATES * self.cylinders.len()
    }

    /// Typical magnitudes of the states (0.1 m, 0.1 m/s, 10 MPa, 1 mm, 10 MPa, 1), used by the
    /// integrator to work in variables of order one.
    pub fn state_scales(&self, scales: &mut [f64]) {
        for i in 0..self.cylinders.len() {
            let b = CYLINDER_STATES * i;
            scales[b + POSITION] = 0.1;
            scales[b + VELOCITY] = 0.1;
            scales[b + CAP_PRESSURE] = 1.0e7;
            scales[b + ROD_PRESSURE] = 1.0e7;
            scales[b + SPOOL] = 1.0e-3;
        }
        let p = self.supply_pressure_index();
        scales[p] = 1.0e7;
        scales[p + 1] = 1.0;
    }

    /// Checks a rigid-load mass matrix against this model's piston masses: `N * N` finite
    /// entries (or none: no load), column-major, symmetric within
    /// [`crate::load::LOAD_MASS_SYMMETRY_TOLERANCE`], and `diag(m_p) + M_load` positive
    /// definite. Errors name the entry and the value.
    pub fn validate_load_mass(&self, load_mass: &[f64]) -> Result<()> {
        let n = self.cylinders.len();
        self.check_load_mass_in(load_mass, &mut vec![0.0; n * n])
    }

    /// [`Self::validate_load_mass`] in the caller's `work` buffer (`N * N` entries).
    pub(crate) fn check_load_mass_in(&self, load_mass: &[f64], work: &mut [f64]) -> Result<()> {
        let n = self.cylinders.len();
        check_load_mass(load_mass, |i| self.cylinders[i].mass, n, work)
    }

    /// Checks every input against this model: lengths, finiteness, and the rigid load
    /// ([`Self::validate_load_mass`]). The right-hand side and the Jacobian assume inputs that
    /// pass; with a load whose total mass matrix is not positive definite they return NaN
    /// accelerations (which the integrator reports as a failure).
    pub fn validate_inputs(&self, inputs: &Inputs) -> Result<()> {
        let n = self.cylinders.len();
        validate_inputs(&inputs.valve_commands, &inputs.external_forces, n)?;
        validate_pressure_offsets(&inputs.pressure_offsets, n)?;
        self.validate_load_mass(&inputs.load_mass)
    }

    /// Factorises diag(m_p) + M_load into the scratch; false if it is not positive definite.
    fn load_factor(&self, load_mass: &[f64], scratch: &mut Scratch) -> bool {
        let n = self.cylinders.len();
        total_mass(
            load_mass,
            |i| self.cylinders[i].mass,
            n,
            &mut scratch.mass_factor,
        );
        cholesky(&mut scratch.mass_factor, n).is_ok()
    }

    /// Solves (diag(m_p) + M_load) a = F for the net forces in `scratch.forces`, in place:
    /// the accelerations (NaN if the matrix is not positive definite).
    fn load_solve(&self, load_mass: &[f64], scratch: &mut Scratch) {
        let n = self.cylinders.len();
        if self.load_factor(load_mass, scratch) {
            cholesky_solve(&scratch.mass_factor, n, &mut scratch.forces);
        } else {
            scratch.forces.iter_mut().for_each(|f| *f = f64::NAN);
        }
    }

    /// The inverse of diag(m_p) + M_load into `scratch.mass_inverse`, column-major (NaN if it
    /// is not positive definite).
    fn load_inverse(&self, load_mass: &[f64], scratch: &mut Scratch) {
        let n = self.cylinders.len();
        if self.load_factor(load_mass, scratch) {
            for j in 0..n {
                let column = &mut scratch.mass_inverse[j * n..(j + 1) * n];
                column.iter_mut().for_each(|v| *v = 0.0);
                column[j] = 1.0;
                cholesky_solve(&scratch.mass_factor, n, column);
            }
        } else {
            scratch.mass_inverse.iter_mut().for_each(|v| *v = f64::NAN);
        }
    }

    /// [`Self::algebra`] of cylinder `i` with its inputs of `inputs`.
    #[inline(always)]
    fn cylinder_algebra<const DERIVATIVES: bool>(
        &self,
        i: usize,
        x: &[f64],
        inputs: &Inputs,
    ) -> CylinderAlgebra {
        self.algebra::<DERIVATIVES>(
            i,
            x,
            inputs.valve_commands[i],
            &inputs.pressure_offsets[i],
            inputs.work_lines_locked,
        )
    }

    /// Valve flows, load pressure and spool reference of cylinder `i` (eqs 3.6-3.10); the
    /// feed-forward sees the pressures with the reading errors `offsets`. With `DERIVATIVES`
    /// false the partial derivatives stay zero and are not computed (the right-hand side's
    /// case: the values are the same to the bit, without the divisions of the slopes).
    #[inline(always)]
    fn algebra<const DERIVATIVES: bool>(
        &self,
        i: usize,
        x: &[f64],
        command: f64,
        offsets: &PressureSensorOffsets,
        locked: bool,
    ) -> CylinderAlgebra {
        let c = &self.cylinders[i];
        let b = CYLINDER_STATES * i;
        let p1 = x[b + CAP_PRESSURE];
        let p2 = x[b + ROD_PRESSURE];
        let xv = x[b + SPOOL];
        let ps = x[self.supply_pressure_index()];
        let pt = self.pump.tank_pressure;
        let k = c.orifice_gain;
        let ar = c.area_ratio;
        let opening = xv.abs();
        let mut a = CylinderAlgebra::default();

        // Orifice flows of the critically centred valve (eqs 3.6-3.8, sign outside the root).
        if xv >= 0.0 {
            let (psi, dpsi) = check_root(ps - p1, c.transition, c.sqrt_transition);
            let (phi, dphi) = signed_root(p2 - pt, c.transition, c.sqrt_transition);
            a.cap_flow = k * opening * psi;
            a.rod_flow = -ar * k * opening * phi;
            a.supply_flow = a.cap_flow;
            if DERIVATIVES {
                a.d_cap_flow[D_P1] = -k * opening * dpsi;
                a.d_cap_flow[D_PS] = k * opening * dpsi;
                a.d_cap_flow[D_XV] = k * psi;
                a.d_rod_flow[D_P2] = -ar * k * opening * dphi;
                a.d_rod_flow[D_XV] = -ar * k * phi;
                a.d_supply_flow = a.d_cap_flow;
            }
        } else {
            let (phi, dphi) = signed_root(p1 - pt, c.transition, c.sqrt_transition);
            let (psi, dpsi) = check_root(ps - p2, c.transition, c.sqrt_transition);
            a.cap_flow = -k * opening * phi;
            a.rod_flow = ar * k * opening * psi;
            a.supply_flow = a.rod_flow;
            if DERIVATIVES {
                a.d_cap_flow[D_P1] = -k * opening * dphi;
                a.d_cap_flow[D_XV] = k * phi;
                a.d_rod_flow[D_P2] = -ar * k * opening * dpsi;
                a.d_rod_flow[D_PS] = ar * k * opening * dpsi;
                a.d_rod_flow[D_XV] = -ar * k * psi;
                a.d_supply_flow = a.d_rod_flow;
            }
        }

        // Worn spool lands (a fault): each work port leaks from the supply and to tank,
        // whatever the spool does; upstream of a counterbalance valve, which then gates the
        // leak out of the chamber it holds as it gates the metered outflow.
        if c.valve_leakage > 0.0 {
            let g = c.valve_leakage;
            a.cap_flow += g * (ps - p1) - g * (p1 - pt);
            a.rod_flow += g * (ps - p2) - g * (p2 - pt);
            a.supply_flow += g * (ps - p1) + g * (ps - p2);
            if DERIVATIVES {
                a.d_cap_flow[D_P1] -= 2.0 * g;
                a.d_cap_flow[D_PS] += g;
                a.d_rod_flow[D_P2] -= 2.0 * g;
                a.d_rod_flow[D_PS] += g;
                a.d_supply_flow[D_P1] -= g;
                a.d_supply_flow[D_P2] -= g;
                a.d_supply_flow[D_PS] += 2.0 * g;
            }
        }

        // Counterbalance valve: its opening scales the outflow of the chamber it holds (the
        // inflow passes its check valve). The rod side drains for x_v >= 0, the cap side for
        // x_v < 0; the supply side is never gated.
        a.counterbalance_opening = 1.0;
        if let Some(cb) = &c.counterbalance {
            a.gate_counterbalance::<DERIVATIVES>(cb, p1, p2, pt, xv);
        }

        // Closed lock valves seal both chambers from the section: nothing the spool meters,
        // the worn lands leak or the counterbalance valve lets pass reaches them.
        if locked && c.lock_valves {
            a.seal();
        }

        // Load-sense pressure of this section.
        match self.pump.rule {
            LoadSensing::MaxChamber => {
                if p1 >= p2 {
                    a.load_pressure = p1;
                    if DERIVATIVES {
                        a.d_load_pressure[D_P1] = 1.0;
                    }
                } else {
                    a.load_pressure = p2;
                    if DERIVATIVES {
                        a.d_load_pressure[D_P2] = 1.0;
                    }
                }
            }
            LoadSensing::WorkingPort => {
                let (port, port_index, direction) = if xv >= 0.0 {
                    (p1, D_P1, 1.0)
                } else {
                    (p2, D_P2, -1.0)
                };
                let (w, dw) = smoothstep(opening / c.load_sense_opening);
                a.load_pressure = pt + w * (port - pt);
                if DERIVATIVES {
                    a.d_load_pressure[port_index] = w;
                    a.d_load_pressure[D_XV] = dw / c.load_sense_opening * direction * (port - pt);
                }
            }
        }

        // Spool reference: open loop (eq 3.5) or feed-forward flow control (eqs 2.15,
        // 3.9-3.10), branch chosen by the sign of the flow reference, which is constant over an
        // interval. The drop is the measured one: true pressures plus the reading offsets
        // (zero offsets leave the true drop unchanged to the bit).
        match c.control {
            ValveControl::SpoolPosition => {
                a.spool_reference = command.clamp(-c.max_opening, c.max_opening);
            }
            ValveControl::Flow => {
                let (drop, chamber, gain) = if command >= 0.0 {
                    (
                        (ps - p1) + (offsets.supply_pressure - offsets.cap_pressure),
                        D_P1,
                        c.feed_forward_gain,
                    )
                } else {
                    (
                        (ps - p2) + (offsets.supply_pressure - offsets.rod_pressure),
                        D_P2,
                        ar * c.feed_forward_gain,
                    )
                };
                let effective = drop.max(c.feed_forward_epsilon);
                let raw = command / (gain * effective.sqrt());
                if raw.abs() >= c.max_opening {
                    a.spool_reference = raw.signum() * c.max_opening;
                } else {
                    a.spool_reference = raw;
                    if DERIVATIVES && drop > c.feed_forward_epsilon {
                        let d = -0.5 * raw / drop;
                        a.d_spool_reference[D_PS] = d;
                        a.d_spool_reference[chamber] = -d;
                    }
                }
            }
        }
        // A jammed spool goes to its position whatever the reference (a fault).
        if let Some(stuck) = c.stuck_spool {
            a.spool_reference = stuck;
            a.d_spool_reference = [0.0; 4];
        }
        a
    }

    /// End-stop force on the piston and its derivatives in (x_c, v_c); see
    /// [`crate::params::EndStopParameters`].
    #[inline(always)]
    fn end_stop(c: &CylinderConstants, x: f64, v: f64) -> (f64, f64, f64) {
        let (mut force, mut d_x, mut d_v) = (0.0, 0.0, 0.0);
        let lower = -x;
        if lower > 0.0 {
            let (r, dr) = soft_ramp(lower, c.stop_transition);
            let (w, dw) = smoothstep(lower / c.stop_transition);
            let dw = dw / c.stop_transition;
            // penetration rate is -v
            let f = c.stop_stiffness * r - c.stop_damping * w * v;
            if f > 0.0 {
                force += f;
                d_x -= c.stop_stiffness * dr - c.stop_damping * dw * v;
                d_v -= c.stop_damping * w;
            }
        }
        let upper = x - c.stroke;
        if upper > 0.0 {
            let (r, dr) = soft_ramp(upper, c.stop_transition);
            let (w, dw) = smoothstep(upper / c.stop_transition);
            let dw = dw / c.stop_transition;
            let g = c.stop_stiffness * r + c.stop_damping * w * v;
            if g > 0.0 {
                force -= g;
                d_x -= c.stop_stiffness * dr + c.stop_damping * dw * v;
                d_v -= c.stop_damping * w;
            }
        }
        (force, d_x, d_v)
    }

    /// Chamber volumes (eqs 3.3-3.4 denominators), floored at 1 % of V_0 so that wild Newton
    /// iterates far outside the stroke cannot divide by zero; returns whether each is floored.
    fn volumes(c: &CylinderConstants, x: f64) -> (f64, bool, f64, bool) {
        let v1 = c.dead_volume + c.cap_area * x;
        let v2 = c.dead_volume + c.rod_area * (c.stroke - x);
        (
            v1.max(c.volume_floor),
            v1 < c.volume_floor,
            v2.max(c.volume_floor),
            v2 < c.volume_floor,
        )
    }

    /// The sensed load pressure P_LS and the cylinder that sets it (None: the tank).
    fn load_sense(&self, algebra: &[CylinderAlgebra]) -> (f64, Option<usize>) {
        let mut best = self.load_sense_start();
        for (i, a) in algebra.iter().enumerate() {
            Self::load_sense_step(&mut best, i, a.load_pressure);
        }
        best
    }

    /// [`Self::load_sense`] before the first cylinder.
    fn load_sense_start(&self) -> (f64, Option<usize>) {
        match self.pump.rule {
            LoadSensing::WorkingPort => (self.pump.tank_pressure, None),
            LoadSensing::MaxChamber => (f64::NEG_INFINITY, None),
        }
    }

    /// [`Self::load_sense`]'s step for cylinder `i` with load pressure `p`.
    fn load_sense_step(best: &mut (f64, Option<usize>), i: usize, p: f64) {
        if p > best.0 {
            *best = (p, Some(i));
        }
    }

    /// Right-hand side `dx/dt = f(x, u)` of eqs 3.1-3.17 (with the regularisations of this
    /// crate), written into `dx`. `x` and `dx` have [`Self::state_len`] entries;
    /// `scratch` needs [`Self::actuator_count`] entries and is overwritten.
    pub fn rhs(&self, x: &[f64], inputs: &Inputs, dx: &mut [f64], scratch: &mut Scratch) {
        let coupled = inputs.has_load();
        let law = &self.pump.bulk_modulus;
        let pt = self.pump.tank_pressure;
        let mut system_flow = 0.0;
        // the cylinders' algebra is used where it is computed (kept in registers, without
        // its derivatives), the load-sensing maximum taken as it goes
        let mut load_sense = self.load_sense_start();
        for (i, c) in self.cylinders.iter().enumerate() {
            let b = CYLINDER_STATES * i;
            let a = &self.cylinder_algebra::<false>(i, x, inputs);
            Self::load_sense_step(&mut load_sense, i, a.load_pressure);
            let (pos, vel) = (x[b + POSITION], x[b + VELOCITY]);
            let (p1, p2, xv) = (x[b + CAP_PRESSURE], x[b + ROD_PRESSURE], x[b + SPOOL]);
            let (v1, _, v2, _) = Self::volumes(c, pos);
            let (stop, _, _) = Self::end_stop(c, pos, vel);
            let leak = c.leakage * (p1 - p2);
            // eq 3.1
            dx[b + POSITION] = vel;
            // eq 3.2 plus the end stop; with a rigid load the net forces are kept for the
            // coupled solve below
            let force = p1 * c.cap_area
                - p2 * c.rod_area
                - c.coulomb * friction_tanh(c.k_tanh * vel)
                - c.viscous * vel
                - inputs.external_forces[i]
                + stop;
            dx[b + VELOCITY] = force * c.inverse_mass;
            if coupled {
                scratch.forces[i] = force;
            }
            // eqs 3.3-3.4, with the port valves' flows and the pressure-dependent modulus when
            // they are modelled
            let mut net1 = a.cap_flow - leak - c.cap_area * vel;
            let mut net2 = a.rod_flow + leak + c.rod_area * vel;
            if c.relief.is_some() || c.anti_cavitation.is_some() {
                let (relief1, makeup1, _) = port_flows(c, p1, pt);
                let (relief2, makeup2, _) = port_flows(c, p2, pt);
                net1 += makeup1 - relief1;
                net2 += makeup2 - relief2;
            }
            let (beta1, _) = law.at(p1);
            let (beta2, _) = law.at(p2);
            dx[b + CAP_PRESSURE] = beta1 / v1 * net1;
            dx[b + ROD_PRESSURE] = beta2 / v2 * net2;
            // eq 3.5
            dx[b + SPOOL] = (a.spool_reference - xv) * c.inverse_time_constant;
            system_flow += a.supply_flow;
        }
        if coupled {
            // (diag(m_p) + M_load) dv/dt = F, for all cylinders at once
            self.load_solve(&inputs.load_mass, scratch);
            for (i, acceleration) in scratch.forces.iter().enumerate() {
                dx[CYLINDER_STATES * i + VELOCITY] = *acceleration;
            }
        }
        let (ps_index, alpha_index) = (
            self.supply_pressure_index(),
            self.supply_pressure_index() + 1,
        );
        let (ps, alpha) = (x[ps_index], x[alpha_index]);
        let p = &self.pump;
        let (load, _) = load_sense;
        // eq 3.16 with a smooth saturation gate
        let raw_swash = (load + p.margin - ps) / (p.time_constant * p.margin);
        let (g_alpha, _) = if raw_swash > 0.0 {
            gate(p.max_swash - alpha, p.swash_band)
        } else {
            gate(alpha - p.min_swash, p.swash_band)
        };
        dx[alpha_index] = raw_swash * g_alpha;
        // eqs 3.13, 3.15, 3.17 with a smooth saturation gate
        let (beta_s, _) = law.at(ps);
        let raw_pressure = beta_s / p.volume * (p.full_flow * alpha - system_flow - p.leakage * ps);
        let (g_p, _) = if raw_pressure > 0.0 {
            gate(p.max_pressure - ps, p.pressure_band)
        } else {
            gate(ps - p.tank_pressure, p.pressure_band)
        };
        dx[ps_index] = raw_pressure * g_p;
    }

    /// Analytic Jacobian `df/dx` written into `jac`, column-major with leading dimension
    /// [`Self::state_len`] (the layout of a nalgebra `DMatrix`). Every entry is overwritten.
    pub fn jacobian(&self, x: &[f64], inputs: &Inputs, jac: &mut [f64], scratch: &mut Scratch) {
        let n_states = self.state_len();
        jac.iter_mut().for_each(|v| *v = 0.0);
        let mut set = |row: usize, col: usize, value: f64| jac[col * n_states + row] += value;
        let n = self.cylinders.len();
        for i in 0..n {
            scratch.algebra[i] = self.cylinder_algebra::<true>(i, x, inputs);
        }
        let coupled = inputs.has_load();
        let law = &self.pump.bulk_modulus;
        let pt = self.pump.tank_pressure;
        let ps_index = self.supply_pressure_index();
        let alpha_index = ps_index + 1;
        let p = &self.pump;
        let mut system_flow = 0.0;
        let mut d_system_flow_d_ps = 0.0;
        for (i, c) in self.cylinders.iter().enumerate() {
            let b = CYLINDER_STATES * i;
            let a = scratch.algebra[i];
            let (pos, vel) = (x[b + POSITION], x[b + VELOCITY]);
            let (p1, p2) = (x[b + CAP_PRESSURE], x[b + ROD_PRESSURE]);
            let (v1, floored1, v2, floored2) = Self::volumes(c, pos);
            let (_, stop_dx, stop_dv) = Self::end_stop(c, pos, vel);
            let leak = c.leakage * (p1 - p2);
            // velocity row
            set(b, b + VELOCITY, 1.0);
            let sech2 = 1.0 - friction_tanh(c.k_tanh * vel).powi(2);
            let d_force_d_velocity = -c.coulomb * c.k_tanh * sech2 - c.viscous + stop_dv;
            if coupled {
                // dF_i / d(x_c, v_c, P_C1, P_C2); the rows follow from the mass matrix below
                scratch.force_partials[i] = [stop_dx, d_force_d_velocity, c.cap_area, -c.rod_area];
            } else {
                set(b + VELOCITY, b + POSITION, stop_dx / c.mass);
                set(b + VELOCITY, b + VELOCITY, d_force_d_velocity / c.mass);
                set(b + VELOCITY, b + CAP_PRESSURE, c.cap_area / c.mass);
                set(b + VELOCITY, b + ROD_PRESSURE, -c.rod_area / c.mass);
            }
            // port valves (net inflow and its slope in the chamber's own pressure)
            let mut net1 = a.cap_flow - leak - c.cap_area * vel;
            let mut net2 = a.rod_flow + leak + c.rod_area * vel;
            let (mut d_port1, mut d_port2) = (0.0, 0.0);
            if c.relief.is_some() || c.anti_cavitation.is_some() {
                let (relief1, makeup1, d1) = port_flows(c, p1, pt);
                let (relief2, makeup2, d2) = port_flows(c, p2, pt);
                net1 += makeup1 - relief1;
                net2 += makeup2 - relief2;
                d_port1 = d1;
                d_port2 = d2;
            }
            let (beta1, d_beta1) = law.at(p1);
            let (beta2, d_beta2) = law.at(p2);
            // cap pressure row
            if !floored1 {
                set(
                    b + CAP_PRESSURE,
                    b + POSITION,
                    -beta1 * net1 * c.cap_area / (v1 * v1),
                );
            }
            set(b + CAP_PRESSURE, b + VELOCITY, -beta1 * c.cap_area / v1);
            set(
                b + CAP_PRESSURE,
                b + CAP_PRESSURE,
                beta1 / v1 * (a.d_cap_flow[D_P1] - c.leakage),
            );
            if d_beta1 != 0.0 || d_port1 != 0.0 {
                set(
                    b + CAP_PRESSURE,
                    b + CAP_PRESSURE,
                    d_beta1 / v1 * net1 + beta1 / v1 * d_port1,
                );
            }
            set(
                b + CAP_PRESSURE,
                b + ROD_PRESSURE,
                beta1 / v1 * (a.d_cap_flow[D_P2] + c.leakage),
            );
            set(b + CAP_PRESSURE, b + SPOOL, beta1 / v1 * a.d_cap_flow[D_XV]);
            set(b + CAP_PRESSURE, ps_index, beta1 / v1 * a.d_cap_flow[D_PS]);
            // rod pressure row
            if !floored2 {
                set(
                    b + ROD_PRESSURE,
                    b + POSITION,
                    beta2 * net2 * c.rod_area / (v2 * v2),
                );
            }
            set(b + ROD_PRESSURE, b + VELOCITY, beta2 * c.rod_area / v2);
            set(
                b + ROD_PRESSURE,
                b + CAP_PRESSURE,
                beta2 / v2 * (a.d_rod_flow[D_P1] + c.leakage),
            );
            set(
                b + ROD_PRESSURE,
                b + ROD_PRESSURE,
                beta2 / v2 * (a.d_rod_flow[D_P2] - c.leakage),
            );
            if d_beta2 != 0.0 || d_port2 != 0.0 {
                set(
                    b + ROD_PRESSURE,
                    b + ROD_PRESSURE,
                    d_beta2 / v2 * net2 + beta2 / v2 * d_port2,
                );
            }
            set(b + ROD_PRESSURE, b + SPOOL, beta2 / v2 * a.d_rod_flow[D_XV]);
            set(b + ROD_PRESSURE, ps_index, beta2 / v2 * a.d_rod_flow[D_PS]);
            // spool row
            let inv_tau = 1.0 / c.time_constant;
            set(
                b + SPOOL,
                b + CAP_PRESSURE,
                a.d_spool_reference[D_P1] * inv_tau,
            );
            set(
                b + SPOOL,
                b + ROD_PRESSURE,
                a.d_spool_reference[D_P2] * inv_tau,
            );
            set(b + SPOOL, b + SPOOL, -inv_tau);
            set(b + SPOOL, ps_index, a.d_spool_reference[D_PS] * inv_tau);
            system_flow += a.supply_flow;
            d_system_flow_d_ps += a.d_supply_flow[D_PS];
        }

        if coupled {
            // dv_i/dt = sum_j [(diag(m_p) + M_load)^-1]_ij F_j, and F_j depends on cylinder j's
            // states only
            self.load_inverse(&inputs.load_mass, scratch);
            for i in 0..n {
                for j in 0..n {
                    let w = scratch.mass_inverse[j * n + i];
                    let partials = scratch.force_partials[j];
                    let (row, col) = (CYLINDER_STATES * i + VELOCITY, CYLINDER_STATES * j);
                    set(row, col + POSITION, w * partials[0]);
                    set(row, col + VELOCITY, w * partials[1]);
                    set(row, col + CAP_PRESSURE, w * partials[2]);
                    set(row, col + ROD_PRESSURE, w * partials[3]);
                }
            }
        }
        let (ps, alpha) = (x[ps_index], x[alpha_index]);
        let (load, leader) = self.load_sense(&scratch.algebra[..n]);
        // swash row (eq 3.16)
        let raw_swash = (load + p.margin - ps) / (p.time_constant * p.margin);
        let (g_alpha, d_g_alpha) = if raw_swash > 0.0 {
            let (g, dg) = gate(p.max_swash - alpha, p.swash_band);
            (g, -dg)
        } else {
            gate(alpha - p.min_swash, p.swash_band)
        };
        let k_swash = g_alpha / (p.time_constant * p.margin);
        set(alpha_index, alpha_index, raw_swash * d_g_alpha);
        set(alpha_index, ps_index, -k_swash);
        if let Some(l) = leader {
            let b = CYLINDER_STATES * l;
            let d = scratch.algebra[l].d_load_pressure;
            set(alpha_index, b + CAP_PRESSURE, k_swash * d[D_P1]);
            set(alpha_index, b + ROD_PRESSURE, k_swash * d[D_P2]);
            set(alpha_index, b + SPOOL, k_swash * d[D_XV]);
        }
        // supply pressure row (eq 3.17)
        let (beta_s, d_beta_s) = law.at(ps);
        let net_s = p.full_flow * alpha - system_flow - p.leakage * ps;
        let raw_pressure = beta_s / p.volume * net_s;
        let (g_p, d_g_p) = if raw_pressure > 0.0 {
            let (g, dg) = gate(p.max_pressure - ps, p.pressure_band);
            (g, -dg)
        } else {
            gate(ps - p.tank_pressure, p.pressure_band)
        };
        let k_p = beta_s / p.volume * g_p;
        set(
            ps_index,
            ps_index,
            k_p * (-d_system_flow_d_ps - p.leakage) + raw_pressure * d_g_p,
        );
        if d_beta_s != 0.0 {
            set(ps_index, ps_index, d_beta_s / p.volume * net_s * g_p);
        }
        set(ps_index, alpha_index, k_p * p.full_flow);
        for i in 0..n {
            let b = CYLINDER_STATES * i;
            let d = scratch.algebra[i].d_supply_flow;
            set(ps_index, b + CAP_PRESSURE, -k_p * d[D_P1]);
            set(ps_index, b + ROD_PRESSURE, -k_p * d[D_P2]);
            set(ps_index, b + SPOOL, -k_p * d[D_XV]);
        }
    }

    /// Fills the per-cylinder and pump outputs (flows, forces, sensed pressure) at state `x`.
    /// `cylinders` needs [`Self::actuator_count`] entries.
    pub fn outputs(
        &self,
        x: &[f64],
        inputs: &Inputs,
        cylinders: &mut [CylinderOutputs],
        pump: &mut PumpOutputs,
        scratch: &mut Scratch,
    ) {
        let n = self.cylinders.len();
        let mut system_flow = 0.0;
        for (i, c) in self.cylinders.iter().enumerate() {
            let a = self.cylinder_algebra::<true>(i, x, inputs);
            scratch.algebra[i] = a;
            let b = CYLINDER_STATES * i;
            let (stop, _, _) = Self::end_stop(c, x[b + POSITION], x[b + VELOCITY]);
            let xv = x[b + SPOOL];
            let pt = self.pump.tank_pressure;
            let (p1, p2) = (x[b + CAP_PRESSURE], x[b + ROD_PRESSURE]);
            let (cap_relief_flow, cap_anti_cavitation_flow, _) = port_flows(c, p1, pt);
            let (rod_relief_flow, rod_anti_cavitation_flow, _) = port_flows(c, p2, pt);
            cylinders[i] = CylinderOutputs {
                position: x[b + POSITION],
                velocity: x[b + VELOCITY],
                cap_pressure: x[b + CAP_PRESSURE],
                rod_pressure: x[b + ROD_PRESSURE],
                spool_position: xv,
                spool_reference: a.spool_reference,
                cap_flow: a.cap_flow,
                rod_flow: a.rod_flow,
                valve_flow: if xv >= 0.0 {
                    a.supply_flow
                } else {
                    -a.supply_flow
                },
                load_pressure: a.load_pressure,
                end_stop_force: stop,
                cap_relief_flow,
                rod_relief_flow,
                cap_anti_cavitation_flow,
                rod_anti_cavitation_flow,
                cap_cavitating: self.is_cavitating(p1),
                rod_cavitating: self.is_cavitating(p2),
                counterbalance_opening: a.counterbalance_opening,
            };
            system_flow += a.supply_flow;
        }
        let ps_index = self.supply_pressure_index();
        let (load, _) = self.load_sense(&scratch.algebra[..n]);
        *pump = PumpOutputs {
            supply_pressure: x[ps_index],
            swash_angle: x[ps_index + 1],
            pump_flow: self.pump.full_flow * x[ps_index + 1],
            system_flow,
            load_sense_pressure: load,
        };
    }

    /// The effective bulk modulus of the oil at the (gauge) pressure `p` \[Pa\] and its
    /// derivative in `p` ([`crate::fluid`]; constant without entrained air).
    pub fn bulk_modulus(&self, p: f64) -> (f64, f64) {
        self.pump.bulk_modulus.at(p)
    }

    /// The lowest pressure a chamber can reach, the cavitation pressure as a gauge pressure
    /// \[Pa\]; `None` for the thesis's constant bulk modulus, which bounds nothing.
    pub fn cavitation_floor(&self) -> Option<f64> {
        self.pump.bulk_modulus.cavitation_floor()
    }

    /// Whether a chamber at the (gauge) pressure `p` is at the cavitation floor: with entrained
    /// air, when its free air is at less than a tenth of its atmospheric partial pressure
    /// (`p < floor + 0.1 (p_atm - p_cav)`: the bubbles have grown at least fivefold, the
    /// chamber is filling with vapour and air); with the constant modulus, when `p` is below
    /// the vapour pressure of a standard atmosphere, -101325 Pa (an absolute pressure below
    /// zero, which oil cannot have).
    pub fn is_cavitating(&self, p: f64) -> bool {
        match self.cavitation_floor() {
            Some(floor) => p < 0.9 * floor,
            None => p < -STANDARD_ATMOSPHERE,
        }
    }
}

/// Per-evaluation scratch space, allocated once per model size.
#[derive(Debug, Clone)]
pub struct Scratch {
    algebra: Vec<CylinderAlgebra>,
    /// Net piston forces, then the coupled accelerations (rigid load only).
    forces: Vec<f64>,
    /// Cholesky factor of diag(m_p) + M_load (rigid load only).
    mass_factor: Vec<f64>,
    /// Inverse of diag(m_p) + M_load (rigid load, Jacobian only).
    mass_inverse: Vec<f64>,
    /// dF_i / d(x_c, v_c, P_C1, P_C2) (rigid load, Jacobian only).
    force_partials: Vec<[f64; 4]>,
}

impl Scratch {
    /// Scratch space for a model with `actuators` actuators.
    pub fn new(actuators: usize) -> Self {
        Self {
            algebra: vec![CylinderAlgebra::default(); actuators],
            forces: vec![0.0; actuators],
            mass_factor: vec![0.0; actuators * actuators],
            mass_inverse: vec![0.0; actuators * actuators],
            force_partials: vec![[0.0; 4]; actuators],
        }
    }
}
