//! The inputs the closed loop adds to the plant, against independent truth: a rigid load on
//! the rods (its mass matrix couples the pistons) and the pressure-reading offsets of the
//! flow controller's feed-forward.

use hydro_model::model::{CAP_PRESSURE, CYLINDER_STATES, POSITION, ROD_PRESSURE, VELOCITY};
use hydro_model::{
    ActuatorParameters, HydraulicParameters, Observation, ObservationKind, PressureSensorOffsets,
    Simulator, SolverSettings, ValveControl,
};

#[path = "common/arm_like.rs"]
mod arm_like;
use arm_like::{arm_like_load, four_cylinders};

/// Flow of the thesis's step test (eq 3.19): half opening at the nominal 20 bar margin.
fn step_flow() -> f64 {
    0.5 * 0.004 * 0.67 * 2.5e-3 * (2.0 * 20e5 / 850.0f64).sqrt()
}

/// Tolerances tight enough that differences below are the model's, not the integrator's.
fn tight() -> SolverSettings {
    SolverSettings {
        relative_tolerance: 1e-8,
        position_tolerance: 1e-10,
        velocity_tolerance: 1e-8,
        pressure_tolerance: 0.1,
        ..SolverSettings::default()
    }
}

/// Samples of the full state every `dt` over `duration`.
fn samples(sim: &mut Simulator, duration: f64, dt: f64) -> Vec<(f64, Vec<f64>)> {
    let mut out = Vec::new();
    let mut observe = |o: Observation<'_>| {
        if o.kind == ObservationKind::Sample {
            out.push((o.time, o.state.to_vec()));
        }
    };
    sim.advance_observed(duration, dt, &mut observe)
        .expect("integration");
    out
}

#[test]
fn a_load_on_one_rod_adds_to_its_piston_mass() {
    // N = 1: M_load = [m_L] is a heavier piston, m_p + m_L (eq 3.2 with the summed mass)
    let load = 490.0;
    let mut heavy = HydraulicParameters::default();
    heavy.actuators[0].cylinder.piston_mass += load;
    let mut reference = Simulator::at_rest(heavy, &[0.05], &[3000.0], tight()).expect("sim");
    let mut loaded =
        Simulator::at_rest(HydraulicParameters::default(), &[0.05], &[3000.0], tight())
            .expect("sim");
    loaded.set_load_mass(&[load]).expect("valid load");
    let mut worst = (0.0f64, 0.0f64);
    for command in [step_flow(), -0.5 * step_flow(), 0.0] {
        reference.set_valve_command(0, command).expect("command");
        loaded.set_valve_command(0, command).expect("command");
        let a = samples(&mut reference, 0.4, 1e-3);
        let b = samples(&mut loaded, 0.4, 1e-3);
        for ((_, x), (_, y)) in a.iter().zip(&b) {
            worst.0 = worst.0.max((x[POSITION] - y[POSITION]).abs());
            worst.1 = worst.1.max((x[CAP_PRESSURE] - y[CAP_PRESSURE]).abs());
        }
    }
    assert!(reference.state()[POSITION] > 0.06, "the piston must move");
    assert!(
        worst.0 < 1e-7 && worst.1 < 50.0,
        "position {:e} m, cap pressure {:e} Pa",
        worst.0,
        worst.1
    );
}

#[test]
fn symmetric_motion_of_two_coupled_pistons_carries_the_summed_row() {
    // Two identical cylinders with identical inputs and M_load = [[a, c], [c, a]] move
    // together, v_1 = v_2, so each obeys (m_p + a + c) dv/dt = F: a single cylinder with that
    // mass on a pump with half the displacement, volume and leakage (its continuity equation
    // divided by two). The coupling c enters with its sign: c = 0 would be visibly different.
    let (a, c) = (300.0, 250.0);
    let pair = HydraulicParameters {
        actuators: vec![ActuatorParameters::default(); 2],
        ..HydraulicParameters::default()
    };
    let mut single = HydraulicParameters::default();
    single.actuators[0].cylinder.piston_mass += a + c;
    single.pump.displacement *= 0.5;
    single.pump.volume *= 0.5;
    single.pump.leakage *= 0.5;
    let force = 2000.0;
    let mut coupled =
        Simulator::at_rest(pair.clone(), &[0.05, 0.05], &[force; 2], tight()).expect("sim");
    coupled.set_load_mass(&[a, c, c, a]).expect("valid");
    let mut uncoupled = Simulator::at_rest(pair, &[0.05, 0.05], &[force; 2], tight()).expect("sim");
    uncoupled.set_load_mass(&[a, 0.0, 0.0, a]).expect("valid");
    let mut reference = Simulator::at_rest(single, &[0.05], &[force], tight()).expect("sim");
    let (mut worst, mut coupling_effect) = (0.0f64, 0.0f64);
    for command in [step_flow(), 0.0] {
        coupled
            .set_inputs(&[command; 2], &[force; 2])
            .expect("inputs");
        uncoupled
            .set_inputs(&[command; 2], &[force; 2])
            .expect("inputs");
        reference.set_valve_command(0, command).expect("command");
        let x = samples(&mut coupled, 0.5, 1e-3);
        let y = samples(&mut reference, 0.5, 1e-3);
        let z = samples(&mut uncoupled, 0.5, 1e-3);
        for (((_, x), (_, y)), (_, z)) in x.iter().zip(&y).zip(&z) {
            worst = worst
                .max((x[POSITION] - y[POSITION]).abs())
                .max((x[CYLINDER_STATES + POSITION] - y[POSITION]).abs());
            coupling_effect = coupling_effect.max((z[VELOCITY] - y[VELOCITY]).abs());
        }
    }
    assert!(worst < 1e-7, "coupled pair vs single cylinder: {worst:e} m");
    assert!(
        coupling_effect > 1e-3,
        "the off-diagonal mass must matter: {coupling_effect:e} m/s"
    );
}

/// Net force on each piston at state `x` [N]: hydraulic minus friction, drag and external
/// force, plus the end stop (eq 3.2's numerator).
fn net_forces(
    params: &HydraulicParameters,
    x: &[f64],
    external: &[f64],
    stops: &[f64],
) -> Vec<f64> {
    params
        .actuators
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let c = a.cylinder;
            let b = CYLINDER_STATES * i;
            let v = x[b + VELOCITY];
            x[b + CAP_PRESSURE] * c.cap_area
                - x[b + ROD_PRESSURE] * c.rod_side_area
                - c.coulomb_friction * (c.friction_smoothing * v).tanh()
                - c.viscous_damping * v
                - external[i]
                + stops[i]
        })
        .collect()
}

#[test]
fn the_load_conserves_energy_kinetic_energy_equals_the_work_of_the_net_forces() {
    // d/dt (1/2 v^T (diag(m_p) + M_load) v) = v^T F for a symmetric mass matrix: at every
    // sample of a run with every cylinder moving differently, the change of the kinetic energy
    // of pistons and load equals the integrated power of the net forces so far (trapezoid on
    // 0.1 ms samples).
    let params = four_cylinders();
    let load = arm_like_load();
    let forces = [20e3, 8e3, -1e3, 2e3];
    let mut sim =
        Simulator::at_rest(params.clone(), &[0.3, 0.25, 0.2, 0.15], &forces, tight()).expect("sim");
    sim.set_load_mass(&load).expect("valid load");
    let mass = |i: usize, j: usize| {
        load[j * 4 + i]
            + if i == j {
                params.actuators[i].cylinder.piston_mass
            } else {
                0.0
            }
    };
    let kinetic = |x: &[f64]| {
        let v = |i: usize| x[CYLINDER_STATES * i + VELOCITY];
        0.5 * (0..4)
            .flat_map(|i| (0..4).map(move |j| (i, j)))
            .map(|(i, j)| v(i) * mass(i, j) * v(j))
            .sum::<f64>()
    };
    let (mut work, mut peak, mut energy_start, mut worst) = (0.0, 0.0f64, None, 0.0f64);
    let mut previous: Option<(f64, f64)> = None;
    let model = sim.model().clone();
    let mut cylinders = vec![hydro_model::CylinderOutputs::default(); 4];
    let mut pump = hydro_model::PumpOutputs::default();
    let mut scratch = hydro_model::Scratch::new(4);
    for flows in [
        [8e-5, -5e-5, 4e-5, 3e-5],
        [-4e-5, 6e-5, -3e-5, 2e-5],
        [0.0; 4],
    ] {
        sim.set_inputs(&flows, &forces).expect("inputs");
        let inputs = sim.inputs().clone();
        let mut observe = |o: Observation<'_>| {
            if o.kind != ObservationKind::Sample {
                return;
            }
            model.outputs(o.state, &inputs, &mut cylinders, &mut pump, &mut scratch);
            let stops: Vec<f64> = cylinders.iter().map(|c| c.end_stop_force).collect();
            let f = net_forces(&params, o.state, &forces, &stops);
            let power: f64 = (0..4)
                .map(|i| f[i] * o.state[CYLINDER_STATES * i + VELOCITY])
                .sum();
            if let Some((t, p)) = previous {
                work += 0.5 * (o.time - t) * (p + power);
            }
            previous = Some((o.time, power));
            let energy = kinetic(o.state);
            let start = *energy_start.get_or_insert(energy);
            worst = worst.max((energy - start - work).abs());
            peak = peak.max(energy);
        };
        sim.advance_observed(0.3, 1e-4, &mut observe)
            .expect("integration");
    }
    assert!(
        peak > 0.05,
        "the load must move: peak kinetic energy {peak} J"
    );
    assert!(
        worst < 1e-4 * peak,
        "kinetic energy change and work differ by up to {worst:e} J (peak {peak:e} J)"
    );
}

#[test]
fn a_heavy_coupled_load_still_moves_at_the_commanded_speeds() {
    // The flow-controlled valves meter the flow whatever the inertia: after the transient each
    // piston moves at Q_i / A_i (cap side extending, annulus retracting), the load only slows
    // the start. This is the closed loop's full-dynamics case (reflected inertia of 1e3 kg on
    // 10 kg pistons), which a lagged inertial force cannot integrate.
    let params = four_cylinders();
    let forces = [20e3, 8e3, -1e3, 2e3];
    let flows = [8e-5, -5e-5, 4e-5, 3e-5];
    let mut sim = Simulator::at_rest(
        params.clone(),
        &[0.3, 0.25, 0.2, 0.15],
        &forces,
        SolverSettings::default(),
    )
    .expect("sim");
    sim.set_load_mass(&arm_like_load()).expect("valid load");
    for _ in 0..75 {
        // 20 ms intervals, the load held and re-set every interval as the harness does
        sim.set_load_mass(&arm_like_load()).expect("valid load");
        sim.set_inputs(&flows, &forces).expect("inputs");
        sim.advance(0.02).expect("integration");
    }
    assert_eq!(
        sim.statistics().restarts,
        1,
        "re-setting the same load must not restart"
    );
    let (cylinders, _) = sim.outputs();
    for (i, (c, q)) in cylinders.iter().zip(flows).enumerate() {
        let cap = params.actuators[i].cylinder.cap_area;
        let area = if q > 0.0 { cap } else { 0.6 * cap };
        assert!(
            (c.velocity - q / area).abs() < 0.02 * (q / area).abs(),
            "cylinder {i}: {} vs {} m/s",
            c.velocity,
            q / area
        );
    }
}

#[test]
fn no_load_and_zero_offsets_are_todays_plant_to_the_bit() {
    let params = four_cylinders();
    let forces = [20e3, 8e3, -1e3, 2e3];
    let run = |touch: bool| {
        let mut sim = Simulator::at_rest(
            params.clone(),
            &[0.3, 0.25, 0.2, 0.15],
            &forces,
            SolverSettings::default(),
        )
        .expect("sim");
        for k in 0..10 {
            if touch {
                sim.set_load_mass(&[0.0; 16]).expect("zero load");
                sim.set_pressure_offsets(&[PressureSensorOffsets::default(); 4])
                    .expect("zero offsets");
            }
            let q = 5e-5 * (0.5 * k as f64).sin();
            sim.set_inputs(&[q, -q, 0.5 * q, 2e-5], &forces)
                .expect("inputs");
            sim.advance(0.02).expect("integration");
        }
        assert!(sim.load_mass().is_empty(), "an all-zero load is no load");
        (sim.state().to_vec(), sim.statistics())
    };
    let (untouched, untouched_stats) = run(false);
    let (touched, touched_stats) = run(true);
    assert_eq!(untouched_stats, touched_stats);
    for (a, b) in untouched.iter().zip(&touched) {
        assert_eq!(a.to_bits(), b.to_bits());
    }
}

#[test]
fn bad_loads_are_rejected_naming_the_entry_and_nothing_changes() {
    let mut sim = Simulator::at_rest(
        four_cylinders(),
        &[0.1; 4],
        &[1e3; 4],
        SolverSettings::default(),
    )
    .expect("sim");
    let good = arm_like_load();
    sim.set_load_mass(&good).expect("valid");
    let mut asymmetric = good;
    asymmetric[1] += 1.0;
    let e = sim.set_load_mass(&asymmetric).expect_err("asymmetric");
    assert!(e.to_string().contains("load_mass[(0, 1)]"), "{e}");
    let mut nan = good;
    nan[14] = f64::NAN;
    let e = sim.set_load_mass(&nan).expect_err("nan");
    assert!(e.to_string().contains("load_mass[(2, 3)]"), "{e}");
    let e = sim.set_load_mass(&good[..9]).expect_err("3 x 3");
    assert!(
        e.to_string().contains("load_mass") && e.to_string().contains('9'),
        "{e}"
    );
    let mut indefinite = good;
    indefinite[0] = -500.0;
    let e = sim.set_load_mass(&indefinite).expect_err("indefinite");
    assert!(e.to_string().contains("positive definite"), "{e}");
    assert_eq!(
        sim.load_mass(),
        good.as_slice(),
        "rejections keep the held load"
    );
    let e = sim
        .set_pressure_offsets(&[PressureSensorOffsets::default(); 3])
        .expect_err("length");
    assert!(e.to_string().contains("pressure_offsets"), "{e}");

    // a slightly negative load entry that the piston mass covers, until the mass shrinks
    let mut single = Simulator::at_rest(
        HydraulicParameters::default(),
        &[0.1],
        &[100.0],
        SolverSettings::default(),
    )
    .expect("sim");
    single
        .set_load_mass(&[-5.0])
        .expect("10 kg - 5 kg is still a mass");
    let e = single
        .update_parameters(|p| p.actuators[0].cylinder.piston_mass = 4.0)
        .expect_err("4 kg - 5 kg is not");
    assert!(e.to_string().contains("load_mass"), "{e}");
    assert_eq!(single.parameters().actuators[0].cylinder.piston_mass, 10.0);
}

/// Steady delivered flow and true drop of one flow-controlled valve holding `command` with
/// `offsets`, after `settle` seconds.
fn steady_flow(
    command: f64,
    offsets: PressureSensorOffsets,
    control: ValveControl,
) -> (f64, f64, Vec<f64>) {
    let mut params = HydraulicParameters::default();
    params.actuators[0].valve.control = control;
    let start = if command >= 0.0 { 0.02 } else { 0.33 };
    let mut sim = Simulator::at_rest(params, &[start], &[1000.0], tight()).expect("sim");
    sim.set_pressure_offsets(&[offsets]).expect("offsets");
    sim.set_valve_command(0, command).expect("command");
    sim.advance(1.5).expect("integration");
    let x = sim.state().to_vec();
    let (cylinders, pump) = sim.outputs();
    let c = cylinders[0];
    let drop = if command >= 0.0 {
        pump.supply_pressure - c.cap_pressure
    } else {
        pump.supply_pressure - c.rod_pressure
    };
    (c.valve_flow, drop, x)
}

#[test]
fn a_pressure_reading_offset_changes_the_flow_as_the_orifice_equation_predicts() {
    // The feed-forward opens the spool for Q_ref at the measured drop dP + e; the orifice then
    // passes Q = c_d w_a x_v sqrt(2 dP / rho) at the true drop, so Q = Q_ref sqrt(dP / (dP + e))
    // (the same with A_r on the rod side).
    let q = step_flow();
    let (clean, _, _) = steady_flow(q, PressureSensorOffsets::default(), ValveControl::Flow);
    assert!((clean - q).abs() < 1e-3 * q, "no offset: {clean} vs {q}");
    for (command, offsets) in [
        (
            q,
            PressureSensorOffsets {
                supply_pressure: 1.5e5,
                cap_pressure: -1.5e5,
                rod_pressure: 40e5,
            },
        ),
        (
            q,
            PressureSensorOffsets {
                supply_pressure: -4e5,
                cap_pressure: 0.0,
                rod_pressure: 0.0,
            },
        ),
        (
            -0.6 * q,
            PressureSensorOffsets {
                supply_pressure: 0.5e5,
                cap_pressure: 40e5,
                rod_pressure: 3.5e5,
            },
        ),
    ] {
        let (flow, drop, _) = steady_flow(command, offsets, ValveControl::Flow);
        let error = offsets.supply_pressure
            - if command >= 0.0 {
                offsets.cap_pressure
            } else {
                offsets.rod_pressure
            };
        let expected = command * (drop / (drop + error)).sqrt();
        assert!(
            (flow - command).abs() > 0.02 * command.abs(),
            "the offset must matter: {flow} vs {command}"
        );
        assert!(
            (flow - expected).abs() < 1e-3 * expected.abs(),
            "offset {offsets:?}: flow {flow:e}, orifice equation {expected:e} (true drop {drop:e} Pa)"
        );
    }
}

#[test]
fn pressure_offsets_enter_only_the_feed_forward() {
    let odd = PressureSensorOffsets {
        supply_pressure: 3e5,
        cap_pressure: -2e5,
        rod_pressure: 1e5,
    };
    // retracting: the cap reading is not used, so its offset changes nothing, to the bit
    let cap_only = PressureSensorOffsets {
        cap_pressure: 30e5,
        ..PressureSensorOffsets::default()
    };
    let (_, _, a) = steady_flow(
        -step_flow(),
        PressureSensorOffsets::default(),
        ValveControl::Flow,
    );
    let (_, _, b) = steady_flow(-step_flow(), cap_only, ValveControl::Flow);
    assert!(a.iter().zip(&b).all(|(a, b)| a.to_bits() == b.to_bits()));
    // a spool-position-controlled valve measures nothing
    let (_, _, a) = steady_flow(
        2e-3,
        PressureSensorOffsets::default(),
        ValveControl::SpoolPosition,
    );
    let (_, _, b) = steady_flow(2e-3, odd, ValveControl::SpoolPosition);
    assert!(a.iter().zip(&b).all(|(a, b)| a.to_bits() == b.to_bits()));
    // a closed flow valve stays closed: Q_ref = 0 opens nothing whatever the readings
    let (flow, _, x) = steady_flow(0.0, odd, ValveControl::Flow);
    assert_eq!(flow, 0.0);
    assert!((x[POSITION] - 0.02).abs() < 1e-9);
}
