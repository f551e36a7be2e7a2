//! The nonlinear hydraulic plant of a demolition-robot arm: double-acting cylinders, critically
//! centred 4-way valves (spool-position or flow controlled) and one shared load-sensing
//! variable-displacement pump, as a stiff ODE with an analytic Jacobian; its integration with
//! diffsol (TR-BDF2 by default, BDF and ESDIRK3(4) selectable) or with the crate's own
//! Rosenbrock-W method ROS34PW2 (what the closed loop uses, [`SolverSettings::closed_loop`]; see
//! [`IntegrationMethod`]); and the first-order control model used by the MPC.
//!
//! # Main types
//! - [`HydraulicParameters`] (with [`FluidParameters`], [`PumpParameters`], and per actuator
//!   [`CylinderParameters`] + [`ValveParameters`]): serde/RON, SI units, validated with errors
//!   that name the field. `Default` is the thesis's single actuator (Table 3.2 constants, Table
//!   3.1 nominal values). The nine Table 3.1 plant parameters by their study names
//!   ([`TABLE_3_1_PARAMETERS`], [`HydraulicParameters::set_table_3_1`] /
//!   [`HydraulicParameters::get_table_3_1`], on every actuator at once).
//! - [`HydraulicModel`]: right-hand side [`HydraulicModel::rhs`], analytic Jacobian
//!   [`HydraulicModel::jacobian`], outputs (flows, sensed pressure, end-stop forces), rest
//!   states. N cylinders on one pump; state layout in [`model`].
//! - [`Inputs`], held over a control interval: valve commands, external forces, the offsets of
//!   the pressure readings of the flow controller's feed-forward ([`PressureSensorOffsets`]),
//!   and optionally the mass matrix of a rigid load on the rods ([`load`]).
//! - [`Simulator`]: holds a running plant; set valve commands and external forces
//!   ([`Simulator::set_inputs`]), pressure-reading offsets ([`Simulator::set_pressure_offsets`])
//!   and a rigid load ([`Simulator::set_load_mass`]); integrate a control interval with them held
//!   ([`Simulator::advance`], [`Simulator::advance_observed`] for sampled trajectories), read
//!   [`Simulator::state`] and [`Simulator::outputs`], change parameters between intervals
//!   ([`Simulator::update_parameters`], revalidated). A failed integration is an
//!   [`Error::Integration`] value, never a panic.
//! - [`EnergyMeter`] ([`energy`]): the pump's delivered energy `int P_s Q_p dt` and where it
//!   goes (load-sensing margin, leakage, pistons; [`PowerFlows`]), integrated over the
//!   integrator's accepted steps (thesis 6.2, energy as a cost).
//! - [`FirstOrderModel`]: eqs 3.24-3.26 as continuous (A_c, B_c) with the area scheduled on the
//!   flow sign, and its exact hybrid solution.
//!
//! # Thesis equations implemented
//! - 3.1-3.4: piston motion with tanh Coulomb friction and viscous drag, chamber pressures with
//!   dead volume V_0 and cross-piston leakage ([`HydraulicModel::rhs`]); plus mechanical end
//!   stops at 0 and x_c,max (not in the thesis, see [`EndStopParameters`]). With a rigid load
//!   on the rods, eq 3.2 of all cylinders becomes one coupled system
//!   `(diag(m_p) + M_load) dv/dt = F` ([`load`]; the cylinder-space form of eq 3.55 with the
//!   load's inertia D~ as M_load and its other terms in F_ext).
//! - 3.5-3.8: first-order spool and the orifice flows of the critically centred valve, with the
//!   sign outside the square root (`docs/thesis-corrections.md`) and a C1 regularisation below a small transition
//!   pressure ([`smooth::signed_root`]); the supply orifice has a load-holding check valve
//!   ([`smooth::check_root`]), the chamber side of eq 3.15's `max(Q, 0)`.
//! - 2.15, 3.9-3.10: feed-forward flow control, branch selected by the sign of the flow
//!   reference, from the measured pressure drop (true pressures plus [`PressureSensorOffsets`],
//!   the sensor noise of section 3.5).
//! - 3.11-3.17: swash-plate dynamics, pump flow with V_d per revolution
//!   (Q_p = V_d omega_s / (2 pi) alpha_SP), load sensing ([`LoadSensing`]), Q_sys, and the
//!   saturations of 3.16-3.17 as smooth gates ([`smooth::gate`]) instead of events.
//! - 3.24-3.26: the first-order control model ([`first_order`]).
//!
//! # Features
//! - `simulator` (default): the plant ([`model`], [`fluid`], [`load`], [`smooth`], [`simulator`]; needs
//!   diffsol). Without it the crate holds only the parameters and the first-order control model,
//!   which is what a controller embeds (`arm-control` depends on it that way, so no integrator
//!   reaches a machine's controller).
//!
//! # Beyond the thesis (off by default: the defaults are the thesis's model)
//! - [`HydraulicModel::equilibrium_state`] / [`Simulator::at_equilibrium`]: a machine at rest
//!   with closed valves, the chamber pressures balancing each load with a stated [`Preload`].
//! - [`EntrainedAirParameters`] ([`fluid`]): a pressure-dependent effective bulk modulus that
//!   bounds every pressure below by the cavitation floor.
//! - [`PortValveParameters`]: port relief and anti-cavitation valves per work port; their
//!   flows and the cavitation flags are in [`CylinderOutputs`].
//! - [`CounterbalanceParameters`]: a counterbalance (load-holding) valve in one work line per
//!   cylinder, opened by the load and the opposite line's pilot pressure (thesis 5.1.1 names
//!   it as missing); its opening is [`CylinderOutputs::counterbalance_opening`].
//! - [`ActuatorParameters::lock_valves`] and [`Inputs::work_lines_locked`]
//!   ([`Simulator::set_work_lines_locked`]): lock valves in both work lines that, closed by a
//!   safe stop, seal the chambers from the valve section whatever its spool does.
//! - [`SolverSettings::closed_loop`]: the closed loop's integration settings (ROS34PW2 at the
//!   default's position accuracy, about half its cost); [`SolverSettings::fast`]: TR-BDF2 with
//!   pressures to 0.1 bar only, about four times fewer steps.
//!
//! The modelling choices the thesis leaves open (P_LS rule, alpha_min, dead volumes, initial
//! state, regularisations) are argued in `docs/hydraulics.md`.

#[cfg(feature = "simulator")]
mod arrowhead;
#[cfg(feature = "simulator")]
pub mod energy;
pub mod error;
pub mod first_order;
#[cfg(feature = "simulator")]
pub mod fluid;
#[cfg(feature = "simulator")]
pub mod load;
#[cfg(feature = "simulator")]
pub mod model;
pub mod params;
#[cfg(feature = "simulator")]
mod rosenbrock;

/// The integrator's dense kernels, for the benchmark that compares them with faer's
/// (`benches/factorisations.rs`); not part of the crate's interface.
#[cfg(feature = "simulator")]
#[doc(hidden)]
pub mod kernels {
    pub use crate::rosenbrock::{lu_factor, lu_solve};
}
#[cfg(feature = "simulator")]
pub mod simulator;
#[cfg(feature = "simulator")]
pub mod smooth;

#[cfg(feature = "simulator")]
pub use energy::{Energies, EnergyMeter, PowerFlows};
pub use error::{Error, Result};
pub use first_order::{FirstOrderModel, FirstOrderState, write_block_diagonal};
#[cfg(feature = "simulator")]
pub use model::{
    CylinderOutputs, HydraulicModel, Inputs, Preload, PressureSensorOffsets, PumpOutputs, Scratch,
    pump_rest,
};
pub use params::{
    ActuatorParameters, Chamber, CounterbalanceParameters, CylinderParameters, EndStopParameters,
    EntrainedAirParameters, FluidParameters, HydraulicParameters, LoadSensing,
    PortValveCharacteristic, PortValveParameters, PumpParameters, TABLE_3_1_PARAMETERS,
    ValveControl, ValveParameters,
};
#[cfg(feature = "simulator")]
pub use simulator::{
    IntegrationMethod, Observation, ObservationKind, Simulator, SimulatorStatistics, SolverSettings,
};
