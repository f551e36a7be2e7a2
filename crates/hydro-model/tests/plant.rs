//! Behaviour of the integrated plant against independent truth: closed forms, steady-state
//! balances, volume conservation, limits.

#[path = "common/arm_like.rs"]
mod arm_like;

use hydro_model::model::{CAP_PRESSURE, POSITION, ROD_PRESSURE, SPOOL, VELOCITY};
use hydro_model::{
    ActuatorParameters, CylinderOutputs, Error, HydraulicModel, HydraulicParameters, Inputs,
    LoadSensing, Observation, ObservationKind, PumpOutputs, Scratch, Simulator, SolverSettings,
    ValveControl,
};

/// Flow of the thesis's step test (eq 3.19): half opening at the nominal 20 bar margin.
fn step_flow() -> f64 {
    0.5 * 0.004 * 0.67 * 2.5e-3 * (2.0 * 20e5 / 850.0f64).sqrt()
}

/// One sampled point: time, state and outputs.
struct Point {
    t: f64,
    x: Vec<f64>,
    cylinders: Vec<CylinderOutputs>,
    pump: PumpOutputs,
}

/// Advances `duration` and records samples every `dt` with their outputs.
fn record(sim: &mut Simulator, duration: f64, dt: f64, out: &mut Vec<Point>) {
    let model: HydraulicModel = sim.model().clone();
    let inputs: Inputs = sim.inputs().clone();
    let n = model.actuator_count();
    let mut scratch = Scratch::new(n);
    let mut obs = |o: Observation<'_>| {
        if o.kind == ObservationKind::Sample {
            let mut cylinders = vec![CylinderOutputs::default(); n];
            let mut pump = PumpOutputs::default();
            model.outputs(o.state, &inputs, &mut cylinders, &mut pump, &mut scratch);
            out.push(Point {
                t: o.time,
                x: o.state.to_vec(),
                cylinders,
                pump,
            });
        }
    };
    sim.advance_observed(duration, dt, &mut obs)
        .expect("integration");
}

fn flow_system(force: f64, position: f64) -> Simulator {
    Simulator::at_rest(
        HydraulicParameters::default(),
        &[position],
        &[force],
        SolverSettings::default(),
    )
    .expect("sim")
}

#[test]
fn closed_valve_holds_the_piston_at_rest() {
    for force in [1.0, 100.0, 1.0e4] {
        let mut sim = flow_system(force, 0.2);
        sim.advance(2.0).expect("integration");
        let x = sim.state();
        assert!(
            (x[POSITION] - 0.2).abs() < 1e-9,
            "F = {force}: drifted to {}",
            x[POSITION]
        );
        assert!(x[VELOCITY].abs() < 1e-9);
    }
}

#[test]
fn leakage_drift_matches_the_quasi_static_formula() {
    // Valve closed, chamber pressures unequal but in force balance: cross-piston leakage
    // c_l (P_C1 - P_C2) moves fluid between the chambers. With F_ext constant the force
    // balance P_C1 A_C1 - P_C2 A_C2 = F stays (to first order), and the continuity equations
    // give the drift  v = -c_l dP (A_C1/V_1 + A_C2/V_2) / (A_C1^2/V_1 + A_C2^2/V_2),
    // which is c_l dP / A for equal areas.
    let mut params = HydraulicParameters::default();
    params.actuators[0].cylinder.leakage = 1e-12;
    let c = params.actuators[0].cylinder;
    let force = 1000.0;
    let p2 = 50e5;
    let p1 = (force + p2 * c.rod_side_area) / c.cap_area;
    let model = HydraulicModel::new(params.clone()).expect("model");
    let mut x = vec![0.0; model.state_len()];
    model.rest_state(&[0.15], &[force], &mut x).expect("rest");
    x[CAP_PRESSURE] = p1;
    x[ROD_PRESSURE] = p2;
    let mut sim = Simulator::new(params, &x, SolverSettings::default()).expect("sim");
    sim.set_external_force(0, force).expect("force");
    sim.advance(0.5).expect("settle the initial transient");
    let x = sim.state();
    let v1 = c.dead_volume + c.cap_area * x[POSITION];
    let v2 = c.dead_volume + c.rod_side_area * (c.stroke - x[POSITION]);
    let dp = x[CAP_PRESSURE] - x[ROD_PRESSURE];
    let expected = -c.leakage * dp * (c.cap_area / v1 + c.rod_side_area / v2)
        / (c.cap_area * c.cap_area / v1 + c.rod_side_area * c.rod_side_area / v2);
    let actual = x[VELOCITY];
    assert!(
        expected > 1e-6,
        "the test needs a visible drift: {expected}"
    );
    assert!(
        (actual - expected).abs() < 0.02 * expected.abs(),
        "drift {actual:e} m/s, formula {expected:e} m/s"
    );
}

#[test]
fn flow_controlled_valve_delivers_the_commanded_speed_over_the_load_range() {
    let q = step_flow();
    for force in [1.0, 10.0, 100.0, 1000.0, 10000.0] {
        let mut sim = flow_system(force, 0.02);
        sim.set_valve_command(0, q).expect("command");
        sim.advance(1.8).expect("transient");
        let mut points = Vec::new();
        record(&mut sim, 0.2, 1e-3, &mut points);
        let speed = (points.last().expect("p").x[POSITION] - points[0].x[POSITION])
            / (points.last().expect("p").t - points[0].t);
        let expected = q / 1.963e-3;
        assert!(
            (speed - expected).abs() < 0.02 * expected,
            "F = {force} N: {speed} m/s vs Q/A_C1 = {expected} m/s"
        );
        // the load-sensing pump holds its margin over the working port (working-port rule)
        let p = points.last().expect("p");
        let margin = p.pump.supply_pressure - p.x[CAP_PRESSURE];
        assert!(
            (margin - 20e5).abs() < 0.01 * 20e5,
            "F = {force} N: margin {margin} Pa"
        );
        assert!((p.pump.load_sense_pressure - p.x[CAP_PRESSURE]).abs() < 1.0);
    }
}

#[test]
fn pump_settles_at_load_pressure_plus_margin_with_the_thesis_rule() {
    let mut params = HydraulicParameters::default();
    params.pump.load_sensing = LoadSensing::MaxChamber;
    params.pump.margin_pressure = 25e5;
    let mut sim =
        Simulator::at_rest(params, &[0.02], &[100.0], SolverSettings::default()).expect("sim");
    sim.set_valve_command(0, step_flow()).expect("command");
    sim.advance(2.0).expect("integration");
    let x = sim.state().to_vec();
    let load = x[CAP_PRESSURE].max(x[ROD_PRESSURE]);
    // light load: the rod side's back-pressure is the larger one and drives the pump
    assert!(x[ROD_PRESSURE] > x[CAP_PRESSURE]);
    assert!(
        (x[5] - load - 25e5).abs() < 0.01 * 25e5,
        "P_s {} vs P_LS + margin {}",
        x[5],
        load + 25e5
    );
}

#[test]
fn spool_controlled_valve_follows_the_orifice_equation() {
    let mut params = HydraulicParameters::default();
    params.actuators[0].valve.control = ValveControl::SpoolPosition;
    let mut sim =
        Simulator::at_rest(params, &[0.02], &[1000.0], SolverSettings::default()).expect("sim");
    sim.set_valve_command(0, 0.002).expect("command");
    sim.advance(1.5).expect("integration");
    let (cyl, pump) = sim.outputs();
    let (c, p) = (cyl[0], *pump);
    // steady: Q_C1 = c_d w_a x_v sqrt(2 (P_s - P_C1) / rho), and the piston moves at Q_C1 / A_C1
    let orifice = 0.67
        * 2.5e-3
        * c.spool_position
        * (2.0 * (p.supply_pressure - c.cap_pressure) / 850.0).sqrt();
    assert!(
        (c.cap_flow - orifice).abs() < 1e-9 * orifice.max(1e-12) + 1e-12,
        "{} vs {orifice}",
        c.cap_flow
    );
    assert!((c.spool_position - 0.002).abs() < 1e-6);
    assert!((c.velocity - c.cap_flow / 1.963e-3).abs() < 0.01 * c.velocity);
    // meter-out: Q_C2 = -A_r c_d w_a x_v sqrt(2 P_C2 / rho) and equals -A_C2 v in steady state
    assert!((c.rod_flow + 1.348e-3 * c.velocity).abs() < 0.01 * c.rod_flow.abs());
    assert!((p.system_flow - c.cap_flow).abs() < 1e-15);
}

#[test]
fn volumes_balance_the_integrated_flows() {
    volume_balance(hydro_model::IntegrationMethod::TrBdf2);
}

#[test]
fn volumes_balance_the_integrated_flows_with_the_rosenbrock_method() {
    // the crate's own integrator, sampled through its Hermite dense output
    volume_balance(hydro_model::IntegrationMethod::Ros34Pw2);
}

fn volume_balance(method: hydro_model::IntegrationMethod) {
    // Continuity (eqs 3.3, 3.4, 3.17) integrated over a whole step test: the net flow into each
    // chamber equals its volume change plus its compression term, and the pump's net
    // delivery equals the compression of its own volume.
    let params = HydraulicParameters::default();
    let c = params.actuators[0].cylinder;
    let (beta, vs, cs) = (
        params.fluid.bulk_modulus,
        params.pump.volume,
        params.pump.leakage,
    );
    // tight tolerances: this checks the model's continuity, not the integrator's error
    let tight = SolverSettings {
        method,
        relative_tolerance: 1e-8,
        pressure_tolerance: 0.1,
        velocity_tolerance: 1e-8,
        ..SolverSettings::default()
    };
    let mut sim = Simulator::at_rest(params, &[0.1], &[1000.0], tight).expect("sim");
    let dt = 1e-4;
    let mut points = Vec::new();
    let first = {
        let x = sim.state().to_vec();
        let (cyl, pump) = sim.outputs();
        Point {
            t: 0.0,
            x,
            cylinders: cyl.to_vec(),
            pump: *pump,
        }
    };
    points.push(first);
    record(&mut sim, 0.1, dt, &mut points);
    sim.set_valve_command(0, step_flow()).expect("command");
    record(&mut sim, 0.5, dt, &mut points);
    sim.set_valve_command(0, -0.6 * step_flow())
        .expect("command");
    record(&mut sim, 0.4, dt, &mut points);
    sim.set_valve_command(0, 0.0).expect("command");
    record(&mut sim, 0.5, dt, &mut points);

    let (mut cap_in, mut cap_compression, mut rod_in, mut rod_compression) = (0.0, 0.0, 0.0, 0.0);
    let (mut pump_net, mut pump_compression) = (0.0, 0.0);
    for w in points.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let h = b.t - a.t;
        let leak = |p: &Point| c.leakage * (p.x[CAP_PRESSURE] - p.x[ROD_PRESSURE]);
        cap_in += 0.5 * h * (a.cylinders[0].cap_flow - leak(a) + b.cylinders[0].cap_flow - leak(b));
        rod_in += 0.5 * h * (a.cylinders[0].rod_flow + leak(a) + b.cylinders[0].rod_flow + leak(b));
        let v1 = |p: &Point| c.dead_volume + c.cap_area * p.x[POSITION];
        let v2 = |p: &Point| c.dead_volume + c.rod_side_area * (c.stroke - p.x[POSITION]);
        cap_compression += 0.5 * (v1(a) + v1(b)) / beta * (b.x[CAP_PRESSURE] - a.x[CAP_PRESSURE]);
        rod_compression += 0.5 * (v2(a) + v2(b)) / beta * (b.x[ROD_PRESSURE] - a.x[ROD_PRESSURE]);
        let net = |p: &Point| p.pump.pump_flow - p.pump.system_flow - cs * p.pump.supply_pressure;
        pump_net += 0.5 * h * (net(a) + net(b));
        pump_compression += vs / beta * (b.pump.supply_pressure - a.pump.supply_pressure);
    }
    let (start, end) = (&points[0], points.last().expect("points"));
    let displacement = end.x[POSITION] - start.x[POSITION];
    let cap_volume_change = c.cap_area * displacement;
    let rod_volume_change = -c.rod_side_area * displacement;
    let moved = c.cap_area * (0.25f64 * 0.1).max(displacement.abs());
    assert!(
        displacement.abs() > 1e-3,
        "the piston must move: {displacement}"
    );
    assert!(
        (cap_in - cap_volume_change - cap_compression).abs() < 1e-5 * moved,
        "cap: in {cap_in:e}, dV {cap_volume_change:e}, compression {cap_compression:e}"
    );
    assert!(
        (rod_in - rod_volume_change - rod_compression).abs() < 1e-5 * moved,
        "rod: in {rod_in:e}, dV {rod_volume_change:e}, compression {rod_compression:e}"
    );
    assert!(
        (pump_net - pump_compression).abs() < 1e-5 * moved,
        "pump: net {pump_net:e}, compression {pump_compression:e}"
    );
}

#[test]
fn end_stops_hold_the_piston_within_a_fraction_of_a_millimetre() {
    for (start, command) in [(0.3, 3e-4), (0.05, -3e-4)] {
        let mut sim = flow_system(5000.0, start);
        sim.set_valve_command(0, command).expect("command");
        let mut points = Vec::new();
        record(&mut sim, 3.0, 1e-3, &mut points);
        let worst = points
            .iter()
            .map(|p| (-p.x[POSITION]).max(p.x[POSITION] - 0.35))
            .fold(f64::MIN, f64::max);
        assert!(worst > 0.0, "the piston must reach the stop");
        assert!(worst < 2e-4, "penetration {worst} m");
        let end = points.last().expect("p");
        assert!(
            end.x[VELOCITY].abs() < 1e-4,
            "still moving at the stop: {}",
            end.x[VELOCITY]
        );
        // pushing into the stop drives the pump to its limit, which holds
        let max_ps = points
            .iter()
            .map(|p| p.pump.supply_pressure)
            .fold(f64::MIN, f64::max);
        assert!(
            max_ps <= 280e5 + 1e3,
            "P_s {max_ps}: the saturation must hold within the solver tolerance"
        );
        assert!(
            max_ps > 270e5,
            "the blocked piston should saturate the pump: {max_ps}"
        );
        assert!(end.cylinders[0].end_stop_force.abs() > 1000.0);
    }
}

#[test]
fn swash_and_pressure_saturations_hold() {
    // A pump capped at 30 % of its displacement cannot feed a 42 % demand: alpha stays at the
    // cap, the flow-controlled valve saturates, the piston moves at the pump's flow.
    let mut params = HydraulicParameters::default();
    params.pump.displacement_limit = 0.3;
    let mut sim = Simulator::at_rest(params.clone(), &[0.02], &[100.0], SolverSettings::default())
        .expect("sim");
    sim.set_valve_command(0, step_flow()).expect("command");
    let mut points = Vec::new();
    record(&mut sim, 1.5, 1e-3, &mut points);
    let max_alpha = points
        .iter()
        .map(|p| p.pump.swash_angle)
        .fold(f64::MIN, f64::max);
    assert!(
        max_alpha <= 0.3 + 1e-5 && max_alpha > 0.299,
        "alpha {max_alpha}"
    );
    let end = points.last().expect("p");
    let pump_flow = 0.3 * params.pump.full_displacement_flow();
    assert!(
        (end.x[VELOCITY] - pump_flow / 1.963e-3).abs() < 0.02 * end.x[VELOCITY],
        "{}",
        end.x[VELOCITY]
    );
    assert!(points.iter().all(|p| p.pump.supply_pressure >= -1.0));

    // alpha_min > 0: the idle pump climbs to P_s,max and stays there (eq 3.17's saturation)
    let mut params = HydraulicParameters::default();
    params.pump.min_swash_angle = 0.02;
    let model = HydraulicModel::new(params.clone()).expect("model");
    let mut x = vec![0.0; model.state_len()];
    model.rest_state(&[0.1], &[100.0], &mut x).expect("rest");
    assert_eq!((x[5], x[6]), (280e5, 0.02));
    x[5] = 20e5; // start at the margin: the minimum flow has nowhere to go
    let mut sim = Simulator::new(params, &x, SolverSettings::default()).expect("sim");
    sim.set_external_force(0, 100.0).expect("force");
    let mut points = Vec::new();
    record(&mut sim, 0.5, 1e-4, &mut points);
    let max_ps = points
        .iter()
        .map(|p| p.pump.supply_pressure)
        .fold(f64::MIN, f64::max);
    let min_alpha = points
        .iter()
        .map(|p| p.pump.swash_angle)
        .fold(f64::MAX, f64::min);
    assert!(max_ps <= 280e5 + 1e3 && max_ps > 279e5, "P_s {max_ps}");
    assert!(min_alpha >= 0.02 - 1e-5, "alpha {min_alpha}");
}

#[test]
fn interval_splitting_restarts_cleanly() {
    // The same inputs held over 1 s, in one interval or in 50 intervals of 20 ms, and a run
    // where the inputs change every 20 ms against a tight-tolerance reference.
    let q = step_flow();
    let mut one = flow_system(100.0, 0.05);
    one.set_valve_command(0, q).expect("command");
    one.advance(1.0).expect("one interval");
    let mut many = flow_system(100.0, 0.05);
    many.set_valve_command(0, q).expect("command");
    for _ in 0..50 {
        many.advance(0.02).expect("interval");
    }
    assert_eq!(
        many.statistics().restarts,
        1,
        "unchanged inputs must not restart"
    );
    assert!((one.state()[POSITION] - many.state()[POSITION]).abs() < 1e-6);

    let tight = SolverSettings {
        relative_tolerance: 1e-9,
        pressure_tolerance: 0.01,
        position_tolerance: 1e-10,
        ..SolverSettings::default()
    };
    let schedule = |k: usize| q * (0.3 * k as f64).sin();
    let mut results = Vec::new();
    for settings in [SolverSettings::default(), tight] {
        let mut sim =
            Simulator::at_rest(HydraulicParameters::default(), &[0.15], &[500.0], settings)
                .expect("sim");
        for k in 0..50 {
            sim.set_inputs(&[schedule(k)], &[500.0 + 10.0 * k as f64])
                .expect("inputs");
            sim.advance(0.02).expect("interval");
        }
        assert_eq!(sim.statistics().restarts, 50);
        results.push(sim.state()[POSITION]);
    }
    assert!(
        (results[0] - results[1]).abs() < 2e-6,
        "default {} vs tight {}",
        results[0],
        results[1]
    );
}

#[test]
fn failures_are_errors_and_the_simulator_recovers() {
    let settings = SolverSettings {
        max_steps_per_interval: 3,
        ..SolverSettings::default()
    };
    let mut sim = Simulator::at_rest(HydraulicParameters::default(), &[0.1], &[100.0], settings)
        .expect("sim");
    sim.set_valve_command(0, step_flow()).expect("command");
    let err = sim.advance(0.5).expect_err("must be rejected");
    assert!(matches!(err, Error::Integration { .. }), "{err}");
    // the last accepted state is kept and the simulator can go on in small pieces
    let t = sim.time();
    assert_eq!(t, 0.0);
    sim.advance(1e-5).expect("a tiny interval needs few steps");
    assert!(sim.time() > t);

    let err = sim
        .set_valve_command(0, f64::NAN)
        .expect_err("must be rejected");
    assert!(err.to_string().contains("valve_commands[0]"), "{err}");
    let err = sim
        .set_external_force(3, 1.0)
        .expect_err("must be rejected");
    assert!(err.to_string().contains("external_forces[3]"), "{err}");
    let err = sim
        .set_inputs(&[0.0, 0.0], &[0.0])
        .expect_err("must be rejected");
    assert!(err.to_string().contains("valve_commands"), "{err}");
}

#[test]
fn simulators_can_move_between_threads() {
    fn is_send<T: Send>() {}
    is_send::<Simulator>();
    is_send::<HydraulicModel>();
    is_send::<Error>();
}

#[test]
fn fault_knobs_change_between_intervals() {
    let q = step_flow();
    let mut sim = flow_system(100.0, 0.02);
    sim.set_valve_command(0, q).expect("command");
    sim.advance(1.0).expect("healthy");
    let healthy = sim.state()[VELOCITY];
    sim.update_parameters(|p| p.actuators[0].valve.area_fraction = 0.5)
        .expect("fault");
    sim.advance(1.0).expect("faulty");
    let faulty = sim.state()[VELOCITY];
    assert!(
        (faulty - 0.5 * healthy).abs() < 0.03 * healthy,
        "half-area valve: {faulty} vs {healthy}"
    );
    let err = sim
        .update_parameters(|p| p.pump.displacement_limit = -1.0)
        .expect_err("must be rejected");
    assert!(err.to_string().contains("pump.displacement_limit"), "{err}");
    assert_eq!(
        sim.parameters().pump.displacement_limit,
        1.0,
        "a rejected change leaves the parameters"
    );
    let err = sim
        .update_parameters(|p| p.actuators.push(ActuatorParameters::default()))
        .expect_err("must be rejected");
    assert!(matches!(err, Error::InvalidStructure(_)), "{err}");
}

#[test]
fn four_cylinders_share_one_pump() {
    let params = HydraulicParameters {
        actuators: (0..4)
            .map(|i| {
                let mut a = ActuatorParameters::default();
                a.cylinder.stroke = [0.6, 0.5, 0.45, 0.35][i];
                a.cylinder.cap_area = [7.85e-3, 4.9e-3, 3.1e-3, 1.963e-3][i];
                a.cylinder.rod_side_area = 0.6 * a.cylinder.cap_area;
                a.cylinder.piston_mass = 20.0;
                a
            })
            .collect(),
        ..HydraulicParameters::default()
    };
    let forces = [40e3, 15e3, -2e3, 3e3];
    let mut sim = Simulator::at_rest(
        params,
        &[0.3, 0.25, 0.2, 0.15],
        &forces,
        SolverSettings::default(),
    )
    .expect("sim");
    let flows = [8e-5, -5e-5, 4e-5, 3e-5];
    sim.set_inputs(&flows, &forces).expect("inputs");
    sim.advance(1.5).expect("integration");
    let x = sim.state().to_vec();
    let (cyl, pump) = sim.outputs();
    // each valve delivers its own flow on the shared pump
    for (i, (c, q)) in cyl.iter().zip(flows).enumerate() {
        let area = if q > 0.0 {
            [7.85e-3, 4.9e-3, 3.1e-3, 1.963e-3][i]
        } else {
            0.6 * [7.85e-3, 4.9e-3, 3.1e-3, 1.963e-3][i]
        };
        assert!(
            (c.velocity - q / area).abs() < 0.03 * (q / area).abs(),
            "cylinder {i}: {} vs {}",
            c.velocity,
            q / area
        );
        assert!(
            (c.valve_flow - q).abs() < 0.03 * q.abs(),
            "cylinder {i} valve flow {}",
            c.valve_flow
        );
    }
    // Q_sys is the sum of the supplied flows, P_LS the highest working port, P_s the margin above it
    let total: f64 = flows.iter().map(|q| q.abs()).sum();
    assert!((pump.system_flow - total).abs() < 0.03 * total);
    let highest = cyl.iter().map(|c| c.load_pressure).fold(f64::MIN, f64::max);
    assert_eq!(pump.load_sense_pressure, highest);
    assert!(
        (x[20] - highest - 20e5).abs() < 0.02 * 20e5,
        "P_s {} vs {}",
        x[20],
        highest + 20e5
    );
    assert!(x[SPOOL].abs() > 0.0);
}

mod random_operation {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(12))]
        /// Whatever the (finite, in-range) commands and loads, interval after interval: the
        /// integration succeeds, the piston stays within its stroke (end stops), the supply
        /// pressure within [P_t, P_s,max] and the swash angle within [0, 1], up to the solver's
        /// tolerance: never past the smooth saturation bands (0.1 bar in P_s, 1e-4 in alpha).
        #[test]
        fn random_commands_keep_the_plant_within_its_limits(
            commands in prop::collection::vec((-3.5e-4f64..3.5e-4, -2.0e4f64..2.0e4), 8),
            start in 0.02f64..0.33,
            spool in any::<bool>(),
        ) {
            let mut params = HydraulicParameters::default();
            if spool {
                params.actuators[0].valve.control = ValveControl::SpoolPosition;
            }
            let mut sim = Simulator::at_rest(params, &[start], &[commands[0].1.abs()], SolverSettings::default())
                .expect("sim");
            let mut worst = (0.0f64, f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for (command, force) in commands {
                let command = if spool { command / 3.5e-4 * 0.004 } else { command };
                sim.set_inputs(&[command], &[force]).expect("inputs");
                let mut observe = |o: Observation<'_>| {
                    let x = o.state;
                    worst.0 = worst.0.max((-x[POSITION]).max(x[POSITION] - 0.35));
                    worst.1 = worst.1.min(x[5]);
                    worst.2 = worst.2.max(x[5]);
                    worst.3 = worst.3.min(x[6]);
                    worst.4 = worst.4.max(x[6]);
                };
                sim.advance_observed(0.05, 1e-2, &mut observe).expect("integration");
            }
            prop_assert!(worst.0 < 2e-4, "penetration {}", worst.0);
            prop_assert!(worst.1 > -1e4 && worst.2 < 280e5 + 1e4, "P_s in [{}, {}]", worst.1, worst.2);
            // the integrator may step past a limit by its tolerance (rtol 1e-5), not past the band
            prop_assert!(worst.3 > -1e-4 && worst.4 < 1.0 + 1e-4, "alpha in [{}, {}]", worst.3, worst.4);
        }
    }
}

/// A square-like closed-loop run of the four-cylinder arm: four legs of constant flow
/// references with reversals at the corners, small per-interval variations as a controller
/// gives, gravity-like forces and an arm-like rigid load, 20 ms intervals. Returns the
/// cylinder positions at the end of every interval.
fn square_like(settings: SolverSettings, seconds: f64) -> Vec<[f64; 4]> {
    let params = HydraulicParameters {
        actuators: [0.56, 0.56, 0.4, 0.325]
            .iter()
            .map(|&stroke| {
                let mut a = ActuatorParameters::default();
                a.cylinder.stroke = stroke;
                a
            })
            .collect(),
        pump: hydro_model::PumpParameters {
            load_sensing: LoadSensing::MaxChamber,
            ..Default::default()
        },
        ..HydraulicParameters::default()
    };
    let forces = [11.7e3, 6.0e3, -1.5e3, 1.2e3];
    let load = arm_like::arm_like_load();
    let legs = [
        [6e-5, -4e-5, 3e-5, -2e-5],
        [-3e-5, 5e-5, 4e-5, 1e-5],
        [-6e-5, 4e-5, -3e-5, 2e-5],
        [3e-5, -5e-5, -4e-5, -1e-5],
    ];
    let mut sim =
        Simulator::at_rest(params, &[0.25, 0.25, 0.2, 0.15], &forces, settings).expect("rest");
    let intervals = (seconds / 0.02).round() as usize;
    let mut out = Vec::with_capacity(intervals);
    for k in 0..intervals {
        let leg = legs[(k * 4 / intervals).min(3)];
        let wobble = 1.0 + 0.05 * (0.7 * k as f64).sin();
        let flows: Vec<f64> = leg.iter().map(|q| q * wobble).collect();
        let f: Vec<f64> = forces
            .iter()
            .map(|f| f * (1.0 + 0.01 * (0.3 * k as f64).cos()))
            .collect();
        sim.set_inputs(&flows, &f).expect("inputs");
        sim.set_load_mass(&load).expect("load");
        sim.advance(0.02).expect("advance");
        let x = sim.state();
        out.push(std::array::from_fn(|i| x[5 * i + POSITION]));
    }
    out
}

#[test]
fn closed_loop_settings_track_a_tight_reference() {
    // The looser settings (SolverSettings::fast, SolverSettings::closed_loop) against a
    // tight-tolerance reference: the worst cylinder-position difference stays within that of
    // the default settings' order (a few micrometres; 20 um is the bound, a tenth of the
    // 0.2 mm sensor noise; the closed loop's own settings keep the default's 5 um).
    let tight = SolverSettings {
        method: hydro_model::IntegrationMethod::Esdirk34,
        relative_tolerance: 1e-9,
        position_tolerance: 1e-11,
        velocity_tolerance: 1e-9,
        pressure_tolerance: 1e-2,
        ..SolverSettings::default()
    };
    let seconds = 2.0;
    let reference = square_like(tight, seconds);
    for (name, settings, bound) in [
        ("default", SolverSettings::default(), 2e-5),
        ("fast", SolverSettings::fast(), 2e-5),
        // the closed loop's own: the default's accuracy (2.8 um here)
        ("closed_loop", SolverSettings::closed_loop(), 5e-6),
    ] {
        let run = square_like(settings, seconds);
        let worst = run
            .iter()
            .zip(&reference)
            .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
            .fold(0.0f64, f64::max);
        assert!(worst < bound, "{name}: worst position difference {worst} m");
    }
}
