//! The energy meter against independent truth: a pump at stand-by delivers exactly what its
//! leakage takes (`c_s P_s^2 T`, by hand); in motion the supply node's balance holds (delivered =
//! sent to the valves + pump leakage + the change of the oil's stored energy in the supply
//! volume, `V_s (P_end^2 - P_start^2) / (2 beta)` from the end pressures alone); the pistons take
//! the load's work `F dx` plus friction; at steady motion the margin loss is `Delta P_LS Q`; and
//! metering does not change the trajectory.

use hydro_model::{
    EnergyMeter, HydraulicParameters, Preload, Simulator, SolverSettings, ValveControl,
};

/// Tight tolerances: these tests check the balances, not the integrator's error.
fn tight() -> SolverSettings {
    SolverSettings {
        relative_tolerance: 1e-9,
        pressure_tolerance: 1e-2,
        velocity_tolerance: 1e-9,
        position_tolerance: 1e-10,
        ..SolverSettings::default()
    }
}

/// One Table 3.2 actuator, flow controlled, at rest at 0.1 m with `force` \[N\] on the rod.
fn actuator(force: f64, settings: SolverSettings) -> Simulator {
    let mut params = HydraulicParameters::default();
    params.actuators[0].valve.control = ValveControl::Flow;
    params.actuators[0].cylinder.leakage = 1e-15;
    Simulator::at_equilibrium(
        params,
        &[0.1],
        &[force],
        Preload::LowSide { pressure: 0.0 },
        settings,
    )
    .expect("rest")
}

#[test]
fn a_pump_at_stand_by_delivers_what_its_leakage_takes() {
    let mut sim = actuator(5.0e3, tight());
    let pump = sim.parameters().pump;
    // Closed centre: the sensed pressure is the tank's, P_s = P_t + Delta P_LS, and the pump
    // delivers Q_p = c_s P_s into its own leakage.
    let ps = pump.tank_pressure + pump.margin_pressure;
    let duration = 10.0;
    let by_hand = pump.leakage * ps * ps * duration;
    let mut meter = EnergyMeter::new(&sim);
    for _ in 0..500 {
        meter.advance(&mut sim, duration / 500.0).expect("advance");
    }
    let e = meter.total();
    assert!(
        by_hand > 1.0,
        "the case must deliver something: {by_hand} J"
    );
    assert!(
        (e.pump - by_hand).abs() < 1e-6 * by_hand,
        "{e:?} vs {by_hand}"
    );
    assert!((e.pump_leakage - by_hand).abs() < 1e-6 * by_hand, "{e:?}");
    assert!(e.to_valves.abs() < 1e-6 * by_hand, "{e:?}");
    assert!(e.margin_loss.abs() < 1e-6 * by_hand, "{e:?}");
}

#[test]
fn in_motion_the_supply_node_and_the_piston_balance() {
    let force = 5.0e3;
    let mut sim = actuator(force, tight());
    let params = sim.parameters().clone();
    let (v_s, beta) = (params.pump.volume, params.fluid.bulk_modulus);
    let ps0 = sim.outputs().1.supply_pressure;
    let x0 = sim.outputs().0[0].position;
    let mut meter = EnergyMeter::new(&sim);
    let q = 1.0e-4;
    sim.set_valve_command(0, q).expect("command");
    let h = 0.02;
    let mut last_half = None;
    for k in 0..100 {
        if k == 50 {
            last_half = Some(meter.total());
        }
        meter.advance(&mut sim, h).expect("advance");
    }
    let e = meter.total();
    let (cylinders, pump) = sim.outputs();
    let (ps1, x1, v1) = (
        pump.supply_pressure,
        cylinders[0].position,
        cylinders[0].velocity,
    );
    assert!(x1 - x0 > 0.08, "the piston must move: {} m", x1 - x0);
    // Supply node (eq 3.17 away from its gates, constant beta): the integral of
    // P_s V_s / beta dP_s/dt is V_s (P_1^2 - P_0^2) / (2 beta).
    let stored = v_s * (ps1 * ps1 - ps0 * ps0) / (2.0 * beta);
    // The meter's trapezoidal sums over the tight integrator's steps close this balance to
    // about 2e-9 of the delivered energy (measured: 2e-6 J of 1139 J); 1e-5 leaves room for
    // other step sequences and still catches any missing term (the smallest, the stored
    // energy, is 1e-3 of it).
    let balance = e.pump - (e.to_valves + e.pump_leakage + stored);
    assert!(
        balance.abs() < 1e-5 * e.pump,
        "delivered {} J, valves {} J, leakage {} J, stored {stored} J: off by {balance} J",
        e.pump,
        e.to_valves,
        e.pump_leakage
    );
    // Piston: the load's work plus Coulomb friction (tanh saturated at this speed) plus the
    // piston's kinetic energy; viscous drag (c_v v^2 T, about 0.08 J) is left in the tolerance.
    let c = &params.actuators[0].cylinder;
    let expected = (force + c.coulomb_friction) * (x1 - x0) + 0.5 * c.piston_mass * v1 * v1;
    assert!(
        (e.piston - expected).abs() < 5e-3 * expected,
        "piston {} J, F dx + friction {expected} J",
        e.piston
    );
    // Steady motion over the second second: P_s rides Delta P_LS above the working port, so
    // the margin takes Delta P_LS times the oil that passed (the valve flow q) within 5 %.
    let half = last_half.expect("half");
    let margin = e.margin_loss - half.margin_loss;
    let expected = params.pump.margin_pressure * q * 50.0 * h;
    assert!(
        (margin - expected).abs() < 0.05 * expected,
        "margin loss {margin} J, Delta P_LS Q T {expected} J"
    );
}

#[test]
fn metering_does_not_change_the_trajectory() {
    let settings = SolverSettings::fast();
    let mut plain = actuator(5.0e3, settings);
    let mut metered = actuator(5.0e3, settings);
    let mut meter = EnergyMeter::new(&metered);
    for k in 0..50 {
        let q = if k < 25 { 1.0e-4 } else { -0.5e-4 };
        plain.set_valve_command(0, q).expect("command");
        metered.set_valve_command(0, q).expect("command");
        plain.advance(0.02).expect("advance");
        meter.advance(&mut metered, 0.02).expect("advance");
    }
    assert_eq!(plain.state(), metered.state());
    assert!(meter.total().pump > 0.0);
}
