//! The physics a hydraulics engineer expects beyond the thesis, against independent truth: a
//! machine at rest in static equilibrium stays at rest; entrained air bounds a chamber's
//! pressure below by the cavitation floor while the chamber's mass balance holds; port relief
//! and anti-cavitation valves pass the flows their characteristics say, with the energy
//! balance of the steady state; a counterbalance valve opens at its pilot ratio, holds a load
//! the pump cannot pilot it to lower, and lowers an overrunning load without cavitation.

use hydro_model::model::{CAP_PRESSURE, POSITION, ROD_PRESSURE, SPOOL, VELOCITY};
use hydro_model::{
    ActuatorParameters, Chamber, CounterbalanceParameters, CylinderOutputs, EntrainedAirParameters,
    HydraulicModel, HydraulicParameters, Inputs, LoadSensing, Observation, ObservationKind,
    PortValveCharacteristic, Preload, PumpOutputs, Scratch, Simulator, SolverSettings,
    ValveControl,
};

/// 0.5 % free air, adiabatic, cavitation at 0.1 bar absolute.
const AIR: EntrainedAirParameters = EntrainedAirParameters {
    air_fraction: 0.005,
    polytropic_index: 1.4,
    atmospheric_pressure: 101_325.0,
    cavitation_pressure: 1.0e4,
};
/// Port relief: 250 bar, 60 L/min at 20 bar above.
const RELIEF: PortValveCharacteristic = PortValveCharacteristic {
    cracking_pressure: 250.0e5,
    pressure_override: 20.0e5,
    rated_flow: 1.0e-3,
};
/// Anti-cavitation: opens 0.3 bar below tank, 60 L/min at 1 bar beyond.
const MAKEUP: PortValveCharacteristic = PortValveCharacteristic {
    cracking_pressure: 0.3e5,
    pressure_override: 1.0e5,
    rated_flow: 1.0e-3,
};

/// The arm's four actuators (Table 3.2 cylinders, the strokes of scenarios/hydraulics/arm.ron)
/// with the cross-piston leakage `leakage`, optionally with entrained air and port valves.
fn arm(leakage: f64, physics: bool, rule: LoadSensing) -> HydraulicParameters {
    let mut p = HydraulicParameters {
        actuators: [0.56, 0.56, 0.4, 0.325]
            .iter()
            .map(|&stroke| {
                let mut a = ActuatorParameters::default();
                a.cylinder.stroke = stroke;
                a.cylinder.leakage = leakage;
                if physics {
                    a.port_valves.relief = Some(RELIEF);
                    a.port_valves.anti_cavitation = Some(MAKEUP);
                    a.counterbalance = Some(counterbalance(Chamber::Cap));
                }
                a
            })
            .collect(),
        ..HydraulicParameters::default()
    };
    p.pump.load_sensing = rule;
    if physics {
        p.fluid.entrained_air = Some(AIR);
    }
    p
}

/// Samples (time, state, cylinder outputs) of a run.
type Trace = Vec<(f64, Vec<f64>, Vec<CylinderOutputs>)>;

/// Samples of the state every `dt` over `duration`, with outputs.
fn samples(sim: &mut Simulator, duration: f64, dt: f64) -> Trace {
    let model: HydraulicModel = sim.model().clone();
    let inputs: Inputs = sim.inputs().clone();
    let n = model.actuator_count();
    let mut scratch = Scratch::new(n);
    let mut out = Vec::new();
    let mut observe = |o: Observation<'_>| {
        if o.kind == ObservationKind::Sample {
            let mut cylinders = vec![CylinderOutputs::default(); n];
            let mut pump = PumpOutputs::default();
            model.outputs(o.state, &inputs, &mut cylinders, &mut pump, &mut scratch);
            out.push((o.time, o.state.to_vec(), cylinders));
        }
    };
    sim.advance_observed(duration, dt, &mut observe)
        .expect("integration");
    out
}

#[test]
fn a_machine_at_rest_stays_at_rest_with_closed_valves() {
    // Loads of the arm: the heavy-tool case (a 250 kg tool: 18.9 kN on the boom, which equal
    // pressures would hold at 307 bar in both chambers), pulling loads on cylinders 3 and 4,
    // and no load. Preload: the return side at tank pressure. Cross-piston leakage at the
    // Table 3.1 minimum, 1e-15 m^3/(Pa s) (a sound seal; the nominal 1e-13 creeps, see the
    // leakage test), with and without entrained air, port valves and counterbalance valves,
    // both load-sensing rules.
    let positions = [0.3, 0.25, 0.2, 0.15];
    for forces in [
        [18.9e3, 9.0e3, -3.0e3, 2.5e3],
        [30.0e3, -12.0e3, 5.0e3, -1.5e3],
        [0.0; 4],
    ] {
        for physics in [false, true] {
            for rule in [LoadSensing::WorkingPort, LoadSensing::MaxChamber] {
                let params = arm(1e-15, physics, rule);
                let preload = Preload::LowSide { pressure: 0.0 };
                let mut sim = Simulator::at_equilibrium(
                    params,
                    &positions,
                    &forces,
                    preload,
                    SolverSettings::default(),
                )
                .expect("a machine at rest");
                let start = sim.state().to_vec();
                // no chamber above the supply limit, none below tank
                for i in 0..4 {
                    for k in [CAP_PRESSURE, ROD_PRESSURE] {
                        assert!((0.0..=280e5).contains(&start[5 * i + k]), "{start:?}");
                    }
                }
                let ps = sim.model().supply_pressure_index();
                let trace = samples(&mut sim, 2.0, 0.01);
                let mut worst_pressure = 0.0f64;
                let mut worst_position = 0.0f64;
                for (_, x, _) in &trace {
                    for i in 0..4 {
                        let b = 5 * i;
                        worst_position =
                            worst_position.max((x[b + POSITION] - start[b + POSITION]).abs());
                        for k in [CAP_PRESSURE, ROD_PRESSURE] {
                            worst_pressure = worst_pressure.max((x[b + k] - start[b + k]).abs());
                        }
                    }
                    worst_pressure = worst_pressure.max((x[ps] - start[ps]).abs());
                }
                assert!(
                    worst_pressure < 1e5 && worst_position < 1e-4,
                    "forces {forces:?}, physics {physics}, {rule:?}: pressures moved {worst_pressure} Pa, positions {worst_position} m"
                );
            }
        }
    }
}

#[test]
fn the_thesis_leakage_makes_a_realistic_rest_creep_as_the_leakage_formula_says() {
    // With the nominal c_l = 1e-13 only equal pressures are leak-free; the low-side preload
    // creeps at the quasi-static leakage drift (docs/hydraulics.md quotes the figure).
    let params = arm(1e-13, false, LoadSensing::WorkingPort);
    let c = params.actuators[0].cylinder;
    let force = 18.9e3;
    let mut sim = Simulator::at_equilibrium(
        params.clone(),
        &[0.3, 0.25, 0.2, 0.15],
        &[force, 0.0, 0.0, 0.0],
        Preload::LowSide { pressure: 0.0 },
        SolverSettings::default(),
    )
    .expect("rest");
    sim.advance(1.0).expect("creep");
    let x = sim.state();
    let v1 = c.dead_volume + c.cap_area * x[POSITION];
    let v2 = c.dead_volume + c.rod_side_area * (c.stroke - x[POSITION]);
    let dp = x[CAP_PRESSURE] - x[ROD_PRESSURE];
    let formula = -c.leakage * dp * (c.cap_area / v1 + c.rod_side_area / v2)
        / (c.cap_area * c.cap_area / v1 + c.rod_side_area * c.rod_side_area / v2);
    assert!(
        (x[VELOCITY] - formula).abs() < 0.03 * formula.abs() && formula < -1e-4,
        "creep {} m/s, formula {formula} m/s",
        x[VELOCITY]
    );
    // equal pressures do not creep
    let mut sim = Simulator::at_equilibrium(
        params,
        &[0.3, 0.25, 0.2, 0.15],
        &[force, 0.0, 0.0, 0.0],
        Preload::EqualPressures,
        SolverSettings::default(),
    )
    .expect("rest");
    sim.advance(2.0).expect("hold");
    assert!((sim.state()[POSITION] - 0.3).abs() < 1e-9);
}

/// One cylinder, valve closed, at rest with no load, then pulled out by `force` (< 0).
fn pulled(physics: PulledCase, force: f64) -> Simulator {
    let mut params = HydraulicParameters::default();
    params.actuators[0].cylinder.leakage = 1e-15;
    if physics.air {
        params.fluid.entrained_air = Some(AIR);
    }
    if physics.valves {
        params.actuators[0].port_valves.relief = Some(RELIEF);
        params.actuators[0].port_valves.anti_cavitation = Some(MAKEUP);
    }
    let mut sim = Simulator::at_equilibrium(
        params,
        &[0.1],
        &[0.0],
        Preload::LowSide { pressure: 5.0e5 },
        tight(),
    )
    .expect("rest");
    sim.set_external_force(0, force).expect("force");
    sim
}

#[derive(Clone, Copy)]
struct PulledCase {
    air: bool,
    valves: bool,
}

/// Tight tolerances: these tests check the model's balances, not the integrator's error.
fn tight() -> SolverSettings {
    SolverSettings {
        relative_tolerance: 1e-9,
        pressure_tolerance: 1e-2,
        velocity_tolerance: 1e-9,
        position_tolerance: 1e-10,
        ..SolverSettings::default()
    }
}

#[test]
fn a_closed_cylinder_pulled_by_its_load_cavitates_but_never_below_the_floor() {
    // A 20 kN pull on a closed cylinder: the rod side compresses to carry it (148 bar), the
    // piston moves out some millimetres, and the cap side's oil must fill a larger volume.
    // With the thesis's constant bulk modulus the cap side goes to a negative absolute
    // pressure (hundreds of bar below zero); with entrained air it stops at the cavitation
    // floor, and the chamber's mass balance holds:
    //   integral of the net inflow = A_C1 dx + integral of V / beta(P) dP.
    let thesis = {
        let mut sim = pulled(
            PulledCase {
                air: false,
                valves: false,
            },
            -20.0e3,
        );
        sim.advance(0.5).expect("pull");
        sim.state()[CAP_PRESSURE]
    };
    assert!(thesis < -50.0e5, "the thesis's oil reaches {thesis} Pa");

    let mut sim = pulled(
        PulledCase {
            air: true,
            valves: false,
        },
        -20.0e3,
    );
    let model = sim.model().clone();
    let floor = model.cavitation_floor().expect("air");
    let c = model.parameters().actuators[0].cylinder;
    let start = sim.state().to_vec();
    let trace = samples(&mut sim, 0.5, 2e-5);
    let lowest = trace
        .iter()
        .map(|(_, x, _)| x[CAP_PRESSURE])
        .fold(f64::INFINITY, f64::min);
    assert!(
        lowest >= floor - 1.0,
        "lowest {lowest} Pa, floor {floor} Pa"
    );
    assert!(
        lowest < 0.9 * floor,
        "the cap side must reach the floor: {lowest}"
    );
    assert!(trace.last().expect("samples").2[0].cap_cavitating);
    let end = &trace.last().expect("samples").1;
    let moved = end[POSITION] - start[POSITION];
    assert!(moved > 1e-3, "moved {moved} m");

    // mass balance of the cap side: no valve flow (closed), leakage only
    let (mut inflow, mut compression) = (0.0, 0.0);
    let volume = |x: &[f64]| c.dead_volume + c.cap_area * x[POSITION];
    let mut previous: (f64, &[f64]) = (0.0, &start);
    for (t, x, _) in &trace {
        let (t0, x0) = previous;
        let h = t - t0;
        let leak = |x: &[f64]| c.leakage * (x[CAP_PRESSURE] - x[ROD_PRESSURE]);
        inflow -= 0.5 * h * (leak(x0) + leak(x));
        // integral of V / beta dP along the interval, pressure and volume linear in time
        let pieces = 16;
        for k in 0..pieces {
            let s = (k as f64 + 0.5) / pieces as f64;
            let p = x0[CAP_PRESSURE] + s * (x[CAP_PRESSURE] - x0[CAP_PRESSURE]);
            let v = volume(x0) + s * (volume(x) - volume(x0));
            compression +=
                v / model.bulk_modulus(p).0 * (x[CAP_PRESSURE] - x0[CAP_PRESSURE]) / pieces as f64;
        }
        previous = (*t, x);
    }
    let displaced = c.cap_area * moved;
    assert!(
        (inflow - displaced - compression).abs() < 1e-4 * displaced,
        "inflow {inflow:e}, A dx {displaced:e}, compression {compression:e}"
    );
}

/// The steady state of a cylinder pulled out through its rod-side relief valve, from the valve
/// characteristics and the force balance alone (independent of the ODE), by bisection on the
/// piston speed: returns (P_C1, P_C2, v, relief flow, make-up flow).
fn relief_steady_state(force: f64, a: &ActuatorParameters) -> (f64, f64, f64, f64, f64) {
    let c = a.cylinder;
    let state = |v: f64| {
        // the rod side's relief passes the displaced flow and the leakage, the make-up valve
        // feeds the cap side (two unknown pressures: solve the leakage coupling by iteration)
        let (mut p1, mut p2) = (0.0, 0.0);
        let (mut q_relief, mut q_makeup) = (0.0, 0.0);
        for _ in 0..50 {
            let leak = c.leakage * (p1 - p2);
            q_makeup = c.cap_area * v + leak;
            p1 = -(MAKEUP.cracking_pressure + q_makeup / MAKEUP.gradient());
            q_relief = c.rod_side_area * v + leak;
            p2 = RELIEF.cracking_pressure + q_relief / RELIEF.gradient();
        }
        // net force on the piston at that speed
        let net = p1 * c.cap_area
            - p2 * c.rod_side_area
            - force
            - c.coulomb_friction * (c.friction_smoothing * v).tanh()
            - c.viscous_damping * v;
        (net, p1, p2, q_relief, q_makeup)
    };
    let (mut lo, mut hi) = (1e-6, 1.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if state(mid).0 > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let v = 0.5 * (lo + hi);
    let (_, p1, p2, q_relief, q_makeup) = state(v);
    (p1, p2, v, q_relief, q_makeup)
}

#[test]
fn the_relief_valve_caps_the_pressure_with_the_flow_it_must_pass() {
    // 34.4 kN pulling a closed cylinder: 255 bar would be needed on the rod side, above the 250
    // bar relief. The relief opens and the piston runs out (at about 0.15 m/s) at the speed
    // whose displaced flow the relief passes at that pressure; the anti-cavitation valve feeds
    // the cap side.
    let force = -34.4e3;
    let mut sim = pulled(
        PulledCase {
            air: true,
            valves: true,
        },
        force,
    );
    let params = sim.parameters().actuators[0];
    sim.advance(0.3).expect("run out");
    let x = sim.state().to_vec();
    let (cylinders, _) = sim.outputs();
    let out = cylinders[0];
    let (p1, p2, v, q_relief, q_makeup) = relief_steady_state(force, &params);
    assert!(
        p2 > RELIEF.cracking_pressure + 0.1 * RELIEF.pressure_override,
        "{p2}"
    );
    assert!(
        (x[ROD_PRESSURE] - p2).abs() < 1e-4 * p2,
        "rod side {} Pa, characteristic {p2} Pa",
        x[ROD_PRESSURE]
    );
    assert!((x[VELOCITY] - v).abs() < 1e-4 * v, "{} vs {v}", x[VELOCITY]);
    assert!((out.rod_relief_flow - q_relief).abs() < 1e-4 * q_relief);
    assert!((out.cap_anti_cavitation_flow - q_makeup).abs() < 1e-4 * q_makeup);
    assert!(
        (x[CAP_PRESSURE] - p1).abs() < 10.0,
        "{} vs {p1}",
        x[CAP_PRESSURE]
    );
    assert!(
        out.relieving()
            && !out.cap_cavitating
            && x[CAP_PRESSURE] > -MAKEUP.cracking_pressure - MAKEUP.pressure_override
    );
    // energy balance of the steady state: the load's power is dissipated in the relief, the
    // make-up valve, the leakage and the friction
    let c = params.cylinder;
    let load_power = -force * x[VELOCITY];
    let leak = c.leakage * (x[ROD_PRESSURE] - x[CAP_PRESSURE]);
    let dissipated = x[ROD_PRESSURE] * out.rod_relief_flow
        + (0.0 - x[CAP_PRESSURE]) * out.cap_anti_cavitation_flow
        + (x[ROD_PRESSURE] - x[CAP_PRESSURE]) * leak
        + c.coulomb_friction * (c.friction_smoothing * x[VELOCITY]).tanh() * x[VELOCITY]
        + c.viscous_damping * x[VELOCITY] * x[VELOCITY];
    assert!(
        (load_power - dissipated).abs() < 1e-4 * load_power,
        "load {load_power} W, dissipated {dissipated} W"
    );
}

#[test]
fn new_parameters_default_to_the_thesis_and_are_checked() {
    // files without the new fields (the thesis's arm, arm_thesis.ron) parse to the thesis's model
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scenarios/hydraulics/arm_thesis.ron"
    ))
    .expect("arm_thesis.ron");
    let p = HydraulicParameters::from_ron_str(&text, "arm_thesis.ron").expect("parses");
    assert!(p.fluid.entrained_air.is_none());
    assert!(
        p.actuators
            .iter()
            .all(|a| a.port_valves == Default::default() && a.counterbalance.is_none())
    );
    // a round trip with every new field set
    let on = arm(1e-13, true, LoadSensing::MaxChamber);
    let text = ron::ser::to_string(&on).expect("serialise");
    assert_eq!(
        HydraulicParameters::from_ron_str(&text, "on.ron").expect("parses"),
        on
    );
    // bad values name the field
    for (edit, field) in [
        (
            Box::new(|p: &mut HydraulicParameters| {
                p.fluid.entrained_air.as_mut().expect("air").air_fraction = 1.5
            }) as Box<dyn Fn(&mut HydraulicParameters)>,
            "fluid.entrained_air.air_fraction",
        ),
        (
            Box::new(|p: &mut HydraulicParameters| {
                p.fluid
                    .entrained_air
                    .as_mut()
                    .expect("air")
                    .polytropic_index = 2.0
            }),
            "fluid.entrained_air.polytropic_index",
        ),
        (
            Box::new(|p: &mut HydraulicParameters| {
                p.fluid
                    .entrained_air
                    .as_mut()
                    .expect("air")
                    .cavitation_pressure = 2.0e5
            }),
            "fluid.entrained_air.cavitation_pressure",
        ),
        (
            Box::new(|p: &mut HydraulicParameters| {
                p.actuators[2]
                    .port_valves
                    .relief
                    .as_mut()
                    .expect("relief")
                    .rated_flow = -1.0
            }),
            "actuators[2].port_valves.relief.rated_flow",
        ),
        (
            Box::new(|p: &mut HydraulicParameters| {
                p.actuators[1]
                    .port_valves
                    .anti_cavitation
                    .as_mut()
                    .expect("makeup")
                    .cracking_pressure = f64::NAN
            }),
            "actuators[1].port_valves.anti_cavitation.cracking_pressure",
        ),
        (
            Box::new(|p: &mut HydraulicParameters| {
                p.actuators[3]
                    .counterbalance
                    .as_mut()
                    .expect("counterbalance")
                    .pilot_ratio = 0.0
            }),
            "actuators[3].counterbalance.pilot_ratio",
        ),
        (
            Box::new(|p: &mut HydraulicParameters| {
                p.actuators[0]
                    .counterbalance
                    .as_mut()
                    .expect("counterbalance")
                    .band = f64::INFINITY
            }),
            "actuators[0].counterbalance.band",
        ),
    ] {
        let mut p = on.clone();
        edit(&mut p);
        let e = p.validate().expect_err("rejected").to_string();
        assert!(e.contains(field), "{e}");
    }
}

/// Counterbalance valve of the tests: 140 bar setting (1.37 times the 20 kN load's 101.9 bar),
/// pilot ratio 4, fully open 8 bar beyond.
fn counterbalance(chamber: Chamber) -> CounterbalanceParameters {
    CounterbalanceParameters {
        chamber,
        setting: 140.0e5,
        pilot_ratio: 4.0,
        band: 8.0e5,
    }
}

/// One spool-controlled cylinder (Table 3.2, leak-tight seal) with entrained air, with or
/// without a counterbalance valve in its cap-side line.
fn boom(with_counterbalance: bool) -> HydraulicParameters {
    let mut params = HydraulicParameters::default();
    params.fluid.entrained_air = Some(AIR);
    let a = &mut params.actuators[0];
    a.cylinder.leakage = 1e-15;
    a.valve.control = ValveControl::SpoolPosition;
    if with_counterbalance {
        a.counterbalance = Some(counterbalance(Chamber::Cap));
    }
    params
}

/// Outputs of `model` at state `x` with spool command `command` and force `force`.
fn outputs_at(model: &HydraulicModel, x: &[f64], command: f64, force: f64) -> CylinderOutputs {
    let u = Inputs {
        valve_commands: vec![command],
        external_forces: vec![force],
        ..Inputs::zeros(1)
    };
    let mut cylinders = vec![CylinderOutputs::default()];
    let mut pump = PumpOutputs::default();
    model.outputs(x, &u, &mut cylinders, &mut pump, &mut Scratch::new(1));
    cylinders[0]
}

#[test]
fn the_counterbalance_valve_opens_at_its_pilot_ratio() {
    // Closed form: the valve in the cap-side line opens when P_C1 + R P_C2 = p_set, i.e. at
    // the pilot pressure P_C2* = (p_set - P_C1) / R, and is fully open R times faster in the
    // pilot than in the load: at P_C2* + band / R. Below P_C2* the cap side cannot drain
    // however far the spool is open; the inflow (x_v > 0) is never restricted.
    let with = HydraulicModel::new(boom(true)).expect("valid");
    let without = HydraulicModel::new(boom(false)).expect("valid");
    let cb = counterbalance(Chamber::Cap);
    let lowering = -2.0e-3;
    for p1 in [60.0e5, 101.9e5, 139.0e5] {
        let pilot = cb.opening_pilot_pressure(p1);
        assert!((pilot - (140.0e5 - p1) / 4.0).abs() < 1e-6);
        let state = |p2: f64, xv: f64| vec![0.2, 0.0, p1, p2, xv, 30.0e5, 0.3];
        // just below: closed, no outflow, the chamber only loses its leakage
        let x = state(pilot - 1.0e3, lowering);
        let held = outputs_at(&with, &x, lowering, 2.0e4);
        let free = outputs_at(&without, &x, lowering, 2.0e4);
        assert_eq!(held.counterbalance_opening, 0.0);
        assert_eq!(held.cap_flow, 0.0);
        assert!(
            free.cap_flow < -1e-5,
            "the spool would drain {}",
            free.cap_flow
        );
        assert_eq!(held.rod_flow, free.rod_flow);
        let u = Inputs {
            valve_commands: vec![lowering],
            external_forces: vec![2.0e4],
            ..Inputs::zeros(1)
        };
        let mut dx = vec![0.0; with.state_len()];
        with.rhs(&x, &u, &mut dx, &mut Scratch::new(1));
        let c = with.parameters().actuators[0].cylinder;
        let v1 = c.dead_volume + c.cap_area * x[POSITION];
        let leak = c.leakage * (x[CAP_PRESSURE] - x[ROD_PRESSURE]);
        let dp1 = with.bulk_modulus(p1).0 / v1 * -leak;
        assert!(
            (dx[CAP_PRESSURE] - dp1).abs() <= 1e-12 * dp1.abs(),
            "{}",
            dx[CAP_PRESSURE]
        );
        // half way through the band (smoothstep(1/2) = 1/2) and fully open
        for (p2, w) in [
            (pilot + 0.5 * cb.band / 4.0, 0.5),
            (pilot + cb.band / 4.0, 1.0),
        ] {
            let x = state(p2, lowering);
            let a = outputs_at(&with, &x, lowering, 2.0e4);
            let b = outputs_at(&without, &x, lowering, 2.0e4);
            assert!((a.counterbalance_opening - w).abs() < 1e-12);
            assert!((a.cap_flow - w * b.cap_flow).abs() <= 1e-12 * b.cap_flow.abs());
        }
        // filling the cap side (x_v > 0, supply above it) passes the check valve at any
        // pilot pressure
        let mut x = state(pilot - 1.0e3, 2.0e-3);
        x[5] = p1 + 20.0e5;
        let a = outputs_at(&with, &x, 2.0e-3, 2.0e4);
        let b = outputs_at(&without, &x, 2.0e-3, 2.0e4);
        assert!(a.cap_flow > 0.0 && a.cap_flow == b.cap_flow);
    }
    // the rod-side valve, mirrored: a pulling load on the rod side, piloted by the cap side
    let mut params = boom(false);
    params.actuators[0].counterbalance = Some(counterbalance(Chamber::Rod));
    let rod = HydraulicModel::new(params).expect("valid");
    let p2 = 110.0e5;
    let pilot = cb.opening_pilot_pressure(p2);
    let x = |p1: f64| vec![0.2, 0.0, p1, p2, 2.0e-3, 30.0e5, 0.3];
    let below = outputs_at(&rod, &x(pilot - 1.0e3), 2.0e-3, -1.2e4);
    assert_eq!((below.counterbalance_opening, below.rod_flow), (0.0, 0.0));
    let open = outputs_at(&rod, &x(pilot + cb.band / 4.0), 2.0e-3, -1.2e4);
    let free = outputs_at(&without, &x(pilot + cb.band / 4.0), 2.0e-3, -1.2e4);
    assert!(open.counterbalance_opening == 1.0 && open.rod_flow == free.rod_flow);
    assert!(open.rod_flow < 0.0);
}

/// A 20 kN load (a 2039 kg mass under gravity) resting on the cap side of the boom at
/// x = 0.2 m, valve closed, return side at tank; then the spool is opened to lower it
/// (x_v,ref = -2 mm of 4 mm): the simulator, ready to run.
fn lowering(params: HydraulicParameters) -> Simulator {
    let force = 20.0e3;
    let mut sim = Simulator::at_equilibrium(
        params,
        &[0.2],
        &[force],
        Preload::LowSide { pressure: 0.0 },
        SolverSettings::default(),
    )
    .expect("rest");
    sim.set_load_mass(&[force / 9.81]).expect("load");
    sim.set_inputs(&[-2.0e-3], &[force]).expect("inputs");
    sim
}

/// [`lowering`] run: the trace sampled every 1 ms over `duration`.
fn lower(params: HydraulicParameters, duration: f64) -> (HydraulicModel, Trace) {
    let mut sim = lowering(params);
    let model = sim.model().clone();
    (model, samples(&mut sim, duration, 1e-3))
}

/// Integral over the trace of the cap side's valve outflow, leakage and compression against
/// its displaced volume: `inflow - A_C1 dx - integral of V / beta dP`, relative to `scale`.
fn cap_mass_balance(
    model: &HydraulicModel,
    start: &[f64],
    trace: &Trace,
    start_flow: f64,
) -> (f64, f64) {
    let c = model.parameters().actuators[0].cylinder;
    let volume = |x: &[f64]| c.dead_volume + c.cap_area * x[POSITION];
    let leak = |x: &[f64]| c.leakage * (x[CAP_PRESSURE] - x[ROD_PRESSURE]);
    let (mut inflow, mut compression) = (0.0, 0.0);
    let mut previous: (f64, &[f64], f64) = (0.0, start, start_flow);
    for (t, x, out) in trace {
        let (t0, x0, q0) = previous;
        let h = t - t0;
        inflow += 0.5 * h * (q0 - leak(x0) + out[0].cap_flow - leak(x));
        let pieces = 16;
        for k in 0..pieces {
            let s = (k as f64 + 0.5) / pieces as f64;
            let p = x0[CAP_PRESSURE] + s * (x[CAP_PRESSURE] - x0[CAP_PRESSURE]);
            let v = volume(x0) + s * (volume(x) - volume(x0));
            compression +=
                v / model.bulk_modulus(p).0 * (x[CAP_PRESSURE] - x0[CAP_PRESSURE]) / pieces as f64;
        }
        previous = (*t, x, out[0].cap_flow);
    }
    let end = &trace.last().expect("samples").1;
    let displaced = c.cap_area * (end[POSITION] - start[POSITION]);
    (inflow - displaced - compression, displaced)
}

#[test]
fn a_counterbalance_valve_holds_the_load_when_the_pump_cannot_pilot_it() {
    // A dead engine: the pump reaches 4 bar at most (stand-by margin 2 bar; the rod side
    // rings a little above it as the trapped cap side springs back). The operator
    // opens the spool to lower the boom. The valve opens only at the pilot pressure
    // (p_set - F / A_C1) / (R + A_C2 / A_C1) = (140 - 101.9) / (4 + 0.687) = 8.13 bar, which
    // the pump cannot give: the valve stays closed, no oil leaves the cap side, and the piston
    // moves only as the trapped oil compresses (the cap side's mass balance with no valve
    // flow). Without the valve the boom falls through its stroke.
    let weak = |mut p: HydraulicParameters| {
        p.pump.margin_pressure = 2.0e5;
        p.pump.max_supply_pressure = 4.0e5;
        p
    };
    let cb = counterbalance(Chamber::Cap);
    let c = boom(true).actuators[0].cylinder;
    let pilot =
        (cb.setting - 20.0e3 / c.cap_area) / (cb.pilot_ratio + c.rod_side_area / c.cap_area);
    assert!((pilot - 8.13e5).abs() < 0.01e5, "{pilot}");
    let (model, trace) = lower(weak(boom(true)), 2.0);
    let start = {
        let mut x = vec![0.0; model.state_len()];
        model
            .equilibrium_state(
                &[0.2],
                &[20.0e3],
                Preload::LowSide { pressure: 0.0 },
                &mut x,
            )
            .expect("rest");
        x
    };
    let highest_pilot = trace
        .iter()
        .map(|(_, x, _)| x[ROD_PRESSURE])
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(highest_pilot < pilot, "{highest_pilot}");
    assert!(
        trace
            .iter()
            .all(|(_, _, o)| o[0].counterbalance_opening == 0.0 && o[0].cap_flow == 0.0)
    );
    let end = &trace.last().expect("samples").1;
    let moved = end[POSITION] - start[POSITION];
    assert!(moved.abs() < 2e-4, "moved {moved} m");
    let (residual, displaced) = cap_mass_balance(&model, &start, &trace, 0.0);
    assert!(
        residual.abs() < 1e-3 * displaced.abs(),
        "residual {residual:e} of {displaced:e}"
    );
    let (_, free) = lower(weak(boom(false)), 2.0);
    let fallen = free.last().expect("samples").1[POSITION] - start[POSITION];
    assert!(
        fallen < -0.1,
        "without the valve the boom falls: {fallen} m"
    );
}

#[test]
fn a_counterbalance_valve_lowers_an_overrunning_load_without_cavitation() {
    // With the pump able to pilot it, the same command lowers the boom. Without the valve
    // the load overruns the meter-in flow: the rod side sits at the cavitation floor and the
    // piston runs at the speed the meter-out orifice alone sets, v = -k x_v sqrt(P_C1 - P_t)
    // / A_C1 (eq 3.7, closed form). With the valve the cap side drains only while the rod
    // side holds the pilot pressure: the rod side never cavitates and the boom comes down
    // slower. (It comes down in a limit cycle, the classic counterbalance oscillation of a
    // valve without pilot damping, see docs/hydraulics.md; only what does not depend on it is
    // asserted.)
    let cb = counterbalance(Chamber::Cap);
    let (model, free) = lower(boom(false), 0.6);
    let floor = model.cavitation_floor().expect("air");
    let (_, x, out) = free.last().expect("samples");
    assert!(out[0].rod_cavitating && x[ROD_PRESSURE] < 0.9 * floor);
    let v = model.parameters().actuators[0].valve;
    let k = v.discharge_coefficient * v.area_gradient * v.area_fraction * (2.0f64 / 850.0).sqrt();
    let c = model.parameters().actuators[0].cylinder;
    let runaway = -k * x[SPOOL].abs() * x[CAP_PRESSURE].sqrt() / c.cap_area;
    assert!(
        (x[VELOCITY] - runaway).abs() < 0.01 * runaway.abs(),
        "{} vs {runaway}",
        x[VELOCITY]
    );

    let (_, held) = lower(boom(true), 0.6);
    let first_open = held
        .iter()
        .position(|(_, _, o)| o[0].counterbalance_opening > 0.0)
        .expect("the valve opens");
    // closed until the load and the pilot reach the setting
    for (_, x, o) in &held[..first_open] {
        assert!(o[0].cap_flow == 0.0);
        assert!(x[CAP_PRESSURE] + cb.pilot_ratio * x[ROD_PRESSURE] <= cb.setting);
    }
    let lowest = held
        .iter()
        .map(|(_, x, _)| x[ROD_PRESSURE])
        .fold(f64::INFINITY, f64::min);
    assert!(
        held.iter().all(|(_, _, o)| !o[0].rod_cavitating) && lowest > 0.5 * floor,
        "rod side down to {lowest} Pa"
    );
    let start = held[0].1[POSITION];
    let with_valve = held.last().expect("samples").1[POSITION] - start;
    let without = free.last().expect("samples").1[POSITION] - start;
    assert!(
        with_valve < -0.02 && with_valve > 0.75 * without,
        "{with_valve} vs {without}"
    );
}

/// One spool-controlled boom cylinder (Table 3.2, leak-tight seal, entrained air) with lock
/// valves in its work lines, its spool jammed open to lower, and worn lands.
fn jammed_boom() -> HydraulicParameters {
    let mut params = boom(false);
    let a = &mut params.actuators[0];
    a.lock_valves = true;
    a.valve.stuck_spool = Some(-2.0e-3);
    a.valve.internal_leakage = 1e-11;
    params
}

#[test]
fn closed_lock_valves_hold_a_load_whatever_the_spool_does() {
    // A jammed spool opened to lower and worn lands: open lock valves let the 20 kN load fall
    // through the stroke; closed, they seal both chambers from the section, so no flow passes
    // between the spool and the cylinder (asserted to the bit), the piston moves only as the
    // trapped oil compresses (the cap side's mass balance with no valve flow), and the
    // chambers' pressures carry the load.
    let (_, open) = lower(jammed_boom(), 1.0);
    let start = open.first().expect("samples").1[POSITION];
    let fallen = open.last().expect("samples").1[POSITION] - start;
    assert!(
        fallen < -0.05,
        "open lock valves: the boom falls {fallen} m"
    );

    let force = 20.0e3;
    let mut sim = lowering(jammed_boom());
    sim.set_work_lines_locked(true);
    let model = sim.model().clone();
    let x0 = sim.state().to_vec();
    let trace = samples(&mut sim, 1.0, 1e-3);
    assert!(
        trace
            .iter()
            .all(|(_, _, o)| o[0].cap_flow == 0.0 && o[0].rod_flow == 0.0)
    );
    let end = &trace.last().expect("samples").1;
    let moved = end[POSITION] - x0[POSITION];
    assert!(moved.abs() < 2e-4, "locked: moved {moved} m");
    let (residual, displaced) = cap_mass_balance(&model, &x0, &trace, 0.0);
    assert!(
        residual.abs() <= 1e-3 * displaced.abs().max(1e-9),
        "residual {residual:e} of {displaced:e}"
    );
    let c = model.parameters().actuators[0].cylinder;
    let held = end[CAP_PRESSURE] * c.cap_area - end[ROD_PRESSURE] * c.rod_side_area;
    assert!(
        (held - force).abs() < 0.02 * force,
        "{held} N against {force} N"
    );
}
