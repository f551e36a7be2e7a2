use super::*;
use crate::params::ActuatorParameters;
use proptest::prelude::*;

/// Central finite differences of `rhs`, with a step relative to each state's scale.
fn fd_jacobian(model: &HydraulicModel, x: &[f64], u: &Inputs) -> Vec<f64> {
    let n = model.state_len();
    let mut scales = vec![0.0; n];
    model.state_scales(&mut scales);
    let mut scratch = Scratch::new(model.actuator_count());
    let mut jac = vec![0.0; n * n];
    let (mut plus, mut minus) = (vec![0.0; n], vec![0.0; n]);
    for col in 0..n {
        let h = 1e-7 * scales[col];
        let mut xp = x.to_vec();
        xp[col] += h;
        model.rhs(&xp, u, &mut plus, &mut scratch);
        xp[col] -= 2.0 * h;
        model.rhs(&xp, u, &mut minus, &mut scratch);
        for row in 0..n {
            jac[col * n + row] = (plus[row] - minus[row]) / (2.0 * h);
        }
    }
    jac
}

/// Compares analytic and FD Jacobians entry by entry, scaled to order one.
fn assert_jacobian_matches(
    model: &HydraulicModel,
    x: &[f64],
    u: &Inputs,
) -> std::result::Result<(), TestCaseError> {
    let n = model.state_len();
    let mut scales = vec![0.0; n];
    model.state_scales(&mut scales);
    let mut analytic = vec![0.0; n * n];
    model.jacobian(
        x,
        u,
        &mut analytic,
        &mut Scratch::new(model.actuator_count()),
    );
    let numeric = fd_jacobian(model, x, u);
    // The right-hand side's algebra (no slopes) gives the Jacobian's values to the bit.
    for i in 0..model.actuator_count() {
        let (command, offsets) = (u.valve_commands[i], &u.pressure_offsets[i]);
        let values = model.algebra::<false>(i, x, command, offsets, false);
        let full = model.algebra::<true>(i, x, command, offsets, false);
        for (name, v, f) in [
            ("cap flow", values.cap_flow, full.cap_flow),
            ("rod flow", values.rod_flow, full.rod_flow),
            ("supply flow", values.supply_flow, full.supply_flow),
            ("load pressure", values.load_pressure, full.load_pressure),
            (
                "spool reference",
                values.spool_reference,
                full.spool_reference,
            ),
            (
                "counterbalance",
                values.counterbalance_opening,
                full.counterbalance_opening,
            ),
        ] {
            prop_assert_eq!(v.to_bits(), f.to_bits(), "cylinder {}: {}", i, name);
        }
    }
    // Largest scaled entry per row sets the tolerance of that row.
    for row in 0..n {
        let row_max = (0..n)
            .map(|c| (numeric[c * n + row] * scales[c] / scales[row]).abs())
            .fold(0.0f64, f64::max)
            .max(1e-9);
        for col in 0..n {
            let a = analytic[col * n + row] * scales[col] / scales[row];
            let f = numeric[col * n + row] * scales[col] / scales[row];
            prop_assert!(
                (a - f).abs() <= 1e-5 * row_max + 1e-6 * a.abs(),
                "d f[{row}] / d x[{col}]: analytic {a:e}, finite difference {f:e} (row max {row_max:e})"
            );
        }
    }
    Ok(())
}

/// The relief and anti-cavitation settings of the physics tests.
const RELIEF: crate::params::PortValveCharacteristic = crate::params::PortValveCharacteristic {
    cracking_pressure: 2.0e7,
    pressure_override: 2.0e6,
    rated_flow: 1.0e-3,
};
const MAKEUP: crate::params::PortValveCharacteristic = crate::params::PortValveCharacteristic {
    cracking_pressure: 3.0e4,
    pressure_override: 1.0e5,
    rated_flow: 1.0e-3,
};

/// [`system`] with entrained air and port valves on every actuator.
fn physical_system(n: usize, control: ValveControl, rule: LoadSensing) -> HydraulicModel {
    let mut params = system(n, control, rule).parameters().clone();
    params.fluid.entrained_air = Some(crate::params::EntrainedAirParameters {
        air_fraction: 0.005,
        polytropic_index: 1.4,
        atmospheric_pressure: 101_325.0,
        cavitation_pressure: 1.0e4,
    });
    for (i, a) in params.actuators.iter_mut().enumerate() {
        a.port_valves.relief = Some(RELIEF);
        a.port_valves.anti_cavitation = Some(MAKEUP);
        a.counterbalance = Some(counterbalance(if i % 2 == 0 {
            crate::params::Chamber::Cap
        } else {
            crate::params::Chamber::Rod
        }));
    }
    HydraulicModel::new(params).expect("valid")
}

/// A counterbalance valve: 150 bar setting, pilot ratio 4, fully open 10 bar beyond.
fn counterbalance(chamber: crate::params::Chamber) -> crate::params::CounterbalanceParameters {
    crate::params::CounterbalanceParameters {
        chamber,
        setting: 150.0e5,
        pilot_ratio: 4.0,
        band: 10.0e5,
    }
}

fn system(n: usize, control: ValveControl, rule: LoadSensing) -> HydraulicModel {
    let mut params = HydraulicParameters::default();
    params.pump.load_sensing = rule;
    params.actuators = (0..n)
        .map(|i| {
            let mut a = ActuatorParameters::default();
            a.valve.control = control;
            a.cylinder.stroke = 0.3 + 0.05 * i as f64;
            a
        })
        .collect();
    HydraulicModel::new(params).expect("valid")
}

/// A symmetric positive semidefinite `n x n` load `10^decades B B^T` [kg] from the entries
/// of a 3 x 3 `B` (its leading block), column-major.
fn random_load(n: usize, b: &[f64], decades: f64) -> Vec<f64> {
    let scale = 10f64.powf(decades);
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            m[j * n + i] = scale * (0..n).map(|k| b[i * 3 + k] * b[j * 3 + k]).sum::<f64>();
        }
    }
    m
}

/// Distance of `v` from the kinks of the piecewise definitions, relative to `width`.
fn away(v: f64, kink: f64, width: f64) -> bool {
    (v - kink).abs() > 1e-4 * width
}

prop_compose! {
    fn cylinder_state()(x in -2e-5f64..0.35002, v in -0.3f64..0.3, p1 in -5e5f64..2.6e7, p2 in -5e5f64..2.6e7,
                        xv in -4e-3f64..4e-3) -> [f64; 5] {
        [x, v, p1, p2, xv]
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn jacobian_matches_finite_differences(
        cylinders in prop::collection::vec(cylinder_state(), 1..4),
        ps in 1e5f64..2.79e7,
        alpha in 0.0f64..1.0,
        commands in prop::collection::vec(-3e-4f64..3e-4, 3),
        forces in prop::collection::vec(-2e4f64..2e4, 3),
        flow_control in any::<bool>(),
        working_port in any::<bool>(),
        load in prop::option::of((prop::collection::vec(-1.0f64..1.0, 9), 0.0f64..3.5)),
        offsets in prop::collection::vec((-5e5f64..5e5, -5e5f64..5e5, -5e5f64..5e5), 3),
        physics in any::<bool>(),
    ) {
        let n = cylinders.len();
        let control = if flow_control { ValveControl::Flow } else { ValveControl::SpoolPosition };
        let rule = if working_port { LoadSensing::WorkingPort } else { LoadSensing::MaxChamber };
        let model = if physics { physical_system(n, control, rule) } else { system(n, control, rule) };
        if physics {
            // entrained air, relief and anti-cavitation valves: stay off their kinks and
            // above the cavitation floor's soft region (where the modulus falls steeply)
            let floor = model.cavitation_floor().expect("air");
            for c in &cylinders {
                for p in [c[2], c[3]] {
                    prop_assume!(p > floor + 3e4);
                    for kink in [RELIEF.cracking_pressure, RELIEF.cracking_pressure + 0.1 * RELIEF.pressure_override,
                                 -MAKEUP.cracking_pressure, -MAKEUP.cracking_pressure - 0.1 * MAKEUP.pressure_override] {
                        prop_assume!(away(p, kink, 1e5));
                    }
                }
            }
            // the counterbalance valves' opening band edges (cap side on even cylinders)
            for (i, c) in cylinders.iter().enumerate() {
                let cb = counterbalance(crate::params::Chamber::Cap);
                let (load, pilot) = if i % 2 == 0 { (c[2], c[3]) } else { (c[3], c[2]) };
                let s = load + cb.pilot_ratio * pilot - cb.setting;
                prop_assume!(away(s, 0.0, 1e6) && away(s, cb.band, 1e6));
            }
        }
        let mut x: Vec<f64> = cylinders.iter().flatten().copied().collect();
        x.push(ps);
        x.push(alpha);
        let scale = if flow_control { 1.0 } else { 4e-3 / 3e-4 };
        let pressure_offsets: Vec<_> = offsets[..n]
            .iter()
            .map(|&(s, c, r)| PressureSensorOffsets { supply_pressure: s, cap_pressure: c, rod_pressure: r })
            .collect();
        let u = Inputs {
            valve_commands: commands[..n].iter().map(|c| c * scale).collect(),
            external_forces: forces[..n].to_vec(),
            load_mass: load.map(|(b, decades)| random_load(n, &b, decades)).unwrap_or_default(),
            pressure_offsets,
            work_lines_locked: false,
        };
        model.validate_inputs(&u).expect("valid inputs");
        // Stay off the kinks (the Jacobian is one-sided there): spool sign, orifice
        // transitions, end-stop edges, saturation bands, max() switches.
        let pt = 2e4;
        for (i, c) in cylinders.iter().enumerate() {
            let stroke = 0.3 + 0.05 * i as f64;
            prop_assume!(away(c[4], 0.0, 4e-3) && away(c[4].abs(), 5e-5, 5e-5));
            for dp in [ps - c[2], ps - c[3], c[2], c[3]] {
                prop_assume!(away(dp.abs(), pt, pt) && away(dp, 0.0, pt));
            }
            // the feed-forward's measured drops (its epsilon clamp)
            let o = u.pressure_offsets[i];
            for dp in [ps - c[2] + o.supply_pressure - o.cap_pressure, ps - c[3] + o.supply_pressure - o.rod_pressure] {
                prop_assume!(away(dp, 0.0, pt));
            }
            prop_assume!(away(c[0], 0.0, 1e-5) && away(c[0], -1e-5, 1e-5));
            prop_assume!(away(c[0], stroke, 1e-5) && away(c[0], stroke + 1e-5, 1e-5));
            prop_assume!(away(c[2], c[3], 1e5));
            prop_assume!(away(c[1], 0.0, 1e-2));
        }
        prop_assume!(away(alpha, 1.0, 1e-4) && away(alpha, 1.0 - 1e-4, 1e-4) && away(alpha, 1e-4, 1e-4));
        // spool-reference saturation, and the max over the load-sense pressures
        let mut scratch = Scratch::new(n);
        let mut loads = Vec::new();
        for i in 0..n {
            let a = model.algebra::<false>(i, &x, u.valve_commands[i], &u.pressure_offsets[i], false);
            prop_assume!(away(a.spool_reference.abs(), 4e-3, 4e-3));
            loads.push(a.load_pressure);
        }
        loads.push(0.0);
        loads.sort_by(f64::total_cmp);
        if loads.len() > 1 {
            prop_assume!(away(loads[loads.len() - 1], loads[loads.len() - 2], 1e5));
        }
        let mut dx = vec![0.0; model.state_len()];
        model.rhs(&x, &u, &mut dx, &mut scratch);
        // the signs of the saturated rates decide the gate branch: keep them clear of zero
        let ps_i = model.supply_pressure_index();
        prop_assume!(dx[ps_i].abs() > 1e3 || (ps > 1e4 && ps < 2.799e7));
        assert_jacobian_matches(&model, &x, &u)?;
    }
}

#[test]
fn jacobian_matches_with_relieving_and_cavitating_chambers() {
    // a chamber through its relief valve, one sucking through its anti-cavitation valve at
    // low absolute pressure, with entrained air
    let model = physical_system(1, ValveControl::Flow, LoadSensing::WorkingPort);
    let u = Inputs {
        valve_commands: vec![1.0e-4],
        external_forces: vec![-3.0e4],
        ..Inputs::zeros(1)
    };
    for x in [
        [0.12, -0.05, -0.6e5, 2.1e7, 1.0e-3, 34.0e5, 0.42],
        [0.12, 0.05, 2.05e7, -0.5e5, -1.0e-3, 25.0e5, 0.3],
        [0.2, 0.01, 0.5e5, 1.0e5, 2.0e-3, 25.0e5, 0.3],
    ] {
        assert_jacobian_matches(&model, &x, &u).expect("matches");
    }
}

#[test]
fn jacobian_matches_with_a_modulating_counterbalance_valve() {
    // the load chamber draining through a partly open counterbalance valve (s inside its
    // 10 bar band), cap-side valve lowering (x_v < 0) and rod-side valve (x_v > 0), both
    // valve controls
    for control in [ValveControl::Flow, ValveControl::SpoolPosition] {
        let model = physical_system(2, control, LoadSensing::WorkingPort);
        let command = if control == ValveControl::Flow {
            1.0e-4
        } else {
            2.0e-3
        };
        let u = Inputs {
            valve_commands: vec![-command, command],
            external_forces: vec![2.0e4, -1.2e4],
            ..Inputs::zeros(2)
        };
        // cylinder 0: p1 = 110 bar, p2 = 11.5 bar: s = 110 + 46 - 150 = 6 bar;
        // cylinder 1: p2 = 120 bar, p1 = 8.5 bar: s = 120 + 34 - 150 = 4 bar
        let x = [
            0.12, -0.02, 110.0e5, 11.5e5, -1.5e-3, 0.2, 0.01, 8.5e5, 120.0e5, 1.2e-3, 40.0e5, 0.5,
        ];
        let mut cylinders = vec![CylinderOutputs::default(); 2];
        let mut pump = PumpOutputs::default();
        model.outputs(&x, &u, &mut cylinders, &mut pump, &mut Scratch::new(2));
        assert!((cylinders[0].counterbalance_opening - smoothstep(0.6).0).abs() < 1e-12);
        assert!((cylinders[1].counterbalance_opening - smoothstep(0.4).0).abs() < 1e-12);
        assert_jacobian_matches(&model, &x, &u).expect("matches");
    }
}

#[test]
fn jacobian_matches_at_the_nominal_operating_point() {
    // extending with the flow-controlled valve, mid-stroke: no kink nearby
    let model = system(1, ValveControl::Flow, LoadSensing::WorkingPort);
    let x = [0.12, 0.11, 14.0e5, 20.0e5, 2.0e-3, 34.0e5, 0.42];
    let u = Inputs {
        valve_commands: vec![2.3e-4],
        external_forces: vec![100.0],
        ..Inputs::zeros(1)
    };
    assert_jacobian_matches(&model, &x, &u).expect("matches");
    // the same against an end stop and with the pump saturated
    let x = [0.35 + 3e-5, -0.01, 2.7e7, 1.0e5, 3.9e-3, 2.8e7 - 3e3, 0.9];
    assert_jacobian_matches(&model, &x, &u).expect("matches");
}

#[test]
fn jacobian_matches_with_a_leaking_and_a_jammed_valve() {
    // the fault knobs: worn spool lands on both cylinders, the second spool jammed open
    let base = system(2, ValveControl::Flow, LoadSensing::WorkingPort);
    let mut params = base.parameters().clone();
    for a in &mut params.actuators {
        a.valve.internal_leakage = 2e-12;
    }
    params.actuators[1].valve.stuck_spool = Some(0.6);
    let model = HydraulicModel::new(params).expect("model");
    let u = Inputs {
        valve_commands: vec![1.5e-4, -1.0e-4],
        external_forces: vec![800.0, -500.0],
        ..Inputs::zeros(2)
    };
    for x in [
        [
            0.12, 0.05, 60.0e5, 20.0e5, 1.5e-3, 0.2, -0.02, 30.0e5, 90.0e5, 1.0e-3, 110.0e5, 0.5,
        ],
        [
            0.15, -0.01, 80.0e5, 35.0e5, -1.2e-3, 0.1, 0.03, 70.0e5, 15.0e5, 2.2e-3, 120.0e5, 0.6,
        ],
    ] {
        assert_jacobian_matches(&model, &x, &u).expect("matches");
        // the jammed spool follows its own position, not the reference
        let mut cylinders = vec![CylinderOutputs::default(); 2];
        let mut pump = PumpOutputs::default();
        model.outputs(&x, &u, &mut cylinders, &mut pump, &mut Scratch::new(2));
        assert_eq!(cylinders[1].spool_reference, 0.6 * 4e-3);
    }
}

#[test]
fn worn_spool_lands_leak_from_the_supply_into_each_port_and_from_each_port_to_tank() {
    // Closed form: with the spool centred no orifice passes flow, so each port's net flow
    // is the leakage alone, c (P_s - P) - c (P - P_t), and the supply gives c (P_s - P) to
    // each; a healthy valve passes nothing.
    let healthy = system(1, ValveControl::SpoolPosition, LoadSensing::WorkingPort);
    let mut params = healthy.parameters().clone();
    let c = 3e-12;
    params.actuators[0].valve.internal_leakage = c;
    let worn = HydraulicModel::new(params).expect("model");
    let (p1, p2, ps) = (90.0e5, 20.0e5, 120.0e5);
    let x = [0.1, 0.0, p1, p2, 0.0, ps, 0.3];
    let pt = worn.parameters().pump.tank_pressure;
    let u = Inputs::zeros(1);
    let a = healthy.algebra::<false>(0, &x, 0.0, &u.pressure_offsets[0], false);
    assert_eq!((a.cap_flow, a.rod_flow, a.supply_flow), (0.0, 0.0, 0.0));
    let a = worn.algebra::<false>(0, &x, 0.0, &u.pressure_offsets[0], false);
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-15 * y.abs().max(1e-9);
    assert!(
        close(a.cap_flow, c * (ps - p1) - c * (p1 - pt)),
        "{}",
        a.cap_flow
    );
    assert!(
        close(a.rod_flow, c * (ps - p2) - c * (p2 - pt)),
        "{}",
        a.rod_flow
    );
    assert!(close(a.supply_flow, c * (ps - p1) + c * (ps - p2)));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(100))]
    /// With a rigid load the accelerations satisfy (diag(m_p) + M_load) a = F, with F the
    /// net forces of the uncoupled model (m_p a_uncoupled), checked as a residual with
    /// nalgebra; every other state derivative is the uncoupled one, to the bit.
    #[test]
    fn coupled_accelerations_solve_the_mass_matrix_equation(
        cylinders in prop::collection::vec(cylinder_state(), 1..4),
        ps in 1e5f64..2.79e7,
        commands in prop::collection::vec(-3e-4f64..3e-4, 3),
        forces in prop::collection::vec(-2e4f64..2e4, 3),
        b in prop::collection::vec(-1.0f64..1.0, 9),
        decades in 0.0f64..3.5,
    ) {
        let n = cylinders.len();
        let model = system(n, ValveControl::Flow, LoadSensing::WorkingPort);
        let mut x: Vec<f64> = cylinders.iter().flatten().copied().collect();
        x.extend([ps, 0.4]);
        let mut u = Inputs::zeros(n);
        u.valve_commands.copy_from_slice(&commands[..n]);
        u.external_forces.copy_from_slice(&forces[..n]);
        let (mut free, mut coupled) = (vec![0.0; x.len()], vec![0.0; x.len()]);
        model.rhs(&x, &u, &mut free, &mut Scratch::new(n));
        u.load_mass = random_load(n, &b, decades);
        model.rhs(&x, &u, &mut coupled, &mut Scratch::new(n));
        let mass = |i: usize| model.parameters().actuators[i].cylinder.piston_mass;
        let total = nalgebra::DMatrix::from_column_slice(n, n, &u.load_mass)
            + nalgebra::DMatrix::from_fn(n, n, |i, j| if i == j { mass(i) } else { 0.0 });
        let a = nalgebra::DVector::from_fn(n, |i, _| coupled[CYLINDER_STATES * i + VELOCITY]);
        let f = nalgebra::DVector::from_fn(n, |i, _| mass(i) * free[CYLINDER_STATES * i + VELOCITY]);
        let residual = (&total * &a - &f).amax();
        let scale = f.amax() + (&total * &a).amax();
        prop_assert!(residual <= 1e-11 * scale.max(1e-300), "residual {residual:e} of {scale:e}");
        for k in 0..x.len() {
            if k % CYLINDER_STATES != VELOCITY || k >= CYLINDER_STATES * n {
                prop_assert_eq!(free[k].to_bits(), coupled[k].to_bits(), "state {}", k);
            }
        }
    }
}

#[test]
fn feed_forward_uses_the_measured_drop() {
    // eq 3.10 with the measured drop: x_v,ref = Q / (c_d w_a sqrt(2 dP_meas / rho)) while
    // extending (cap sensor), Q / (A_r c_d w_a sqrt(2 dP_meas / rho)) while retracting
    // (rod sensor); the flows and every other derivative are unchanged
    let model = system(1, ValveControl::Flow, LoadSensing::WorkingPort);
    let x = [0.12, 0.05, 14.0e5, 18.0e5, 1.0e-3, 34.0e5, 0.42];
    let v = model.parameters().actuators[0].valve;
    let gain = v.discharge_coefficient * v.area_gradient * (2.0 / 850.0f64).sqrt();
    let ratio = model.parameters().actuators[0].cylinder.area_ratio();
    let offsets = PressureSensorOffsets {
        supply_pressure: 1.5e5,
        cap_pressure: -0.5e5,
        rod_pressure: 3.0e5,
    };
    for (q, expected) in [
        (
            1.0e-4,
            1.0e-4 / (gain * (34.0e5f64 - 14.0e5 + 1.5e5 + 0.5e5).sqrt()),
        ),
        (
            -1.0e-4,
            -1.0e-4 / (ratio * gain * (34.0e5f64 - 18.0e5 + 1.5e5 - 3.0e5).sqrt()),
        ),
    ] {
        let mut u = Inputs::zeros(1);
        u.valve_commands[0] = q;
        let mut clean = vec![0.0; 7];
        model.rhs(&x, &u, &mut clean, &mut Scratch::new(1));
        u.pressure_offsets[0] = offsets;
        let mut measured = vec![0.0; 7];
        model.rhs(&x, &u, &mut measured, &mut Scratch::new(1));
        let reference = measured[SPOOL] * v.time_constant + x[SPOOL];
        assert!(
            (reference - expected).abs() < 1e-12 * expected.abs(),
            "Q = {q}: x_v,ref {reference} vs {expected}"
        );
        for k in (0..7).filter(|k| *k != SPOOL) {
            assert_eq!(clean[k].to_bits(), measured[k].to_bits(), "state {k}");
        }
    }
}

#[test]
fn inputs_are_checked_against_the_model() {
    let model = system(2, ValveControl::Flow, LoadSensing::WorkingPort);
    let mut u = Inputs::zeros(2);
    model.validate_inputs(&u).expect("zeros");
    u.pressure_offsets[1].rod_pressure = f64::INFINITY;
    let e = model.validate_inputs(&u).expect_err("infinite");
    assert!(
        e.to_string().contains("pressure_offsets[1].rod_pressure"),
        "{e}"
    );
    let mut u = Inputs::zeros(2);
    u.pressure_offsets.pop();
    assert!(
        u.validate(2)
            .expect_err("short")
            .to_string()
            .contains("pressure_offsets")
    );
    let mut u = Inputs::zeros(2);
    u.load_mass = vec![100.0, 30.0, 31.0, 100.0];
    let e = u.validate(2).expect_err("asymmetric");
    assert!(e.to_string().contains("load_mass[(0, 1)]"), "{e}");
    u.load_mass = vec![100.0, 300.0, 300.0, 100.0];
    u.validate(2)
        .expect("symmetric: Inputs alone cannot see the piston masses");
    let e = model.validate_inputs(&u).expect_err("indefinite");
    assert!(e.to_string().contains("positive definite"), "{e}");
    // an indefinite load makes the right-hand side NaN, which the integrator rejects
    let mut x = vec![0.0; model.state_len()];
    model
        .rest_state(&[0.1, 0.1], &[100.0, 100.0], &mut x)
        .expect("rest");
    let mut dx = vec![0.0; model.state_len()];
    model.rhs(&x, &u, &mut dx, &mut Scratch::new(2));
    assert!(dx[VELOCITY].is_nan());
}

#[test]
fn equilibrium_balances_each_load_by_hand() {
    // hand calculation with A_C1 = 1.963e-3, A_C2 = 1.348e-3 m^2 and the low side at 2 bar:
    // F = 20 kN pushing: P_C1 = (20e3 + 2e5 1.348e-3) / 1.963e-3 = 103.26 bar, P_C2 = 2 bar;
    // F = -8 kN pulling: P_C2 = (2e5 1.963e-3 + 8e3) / 1.348e-3 = 62.260 bar, P_C1 = 2 bar
    for rule in [LoadSensing::WorkingPort, LoadSensing::MaxChamber] {
        for model in [
            system(3, ValveControl::Flow, rule),
            physical_system(3, ValveControl::Flow, rule),
        ] {
            let forces = [20.0e3, -8.0e3, 0.0];
            let mut x = vec![0.0; model.state_len()];
            model
                .equilibrium_state(
                    &[0.1, 0.2, 0.05],
                    &forces,
                    Preload::LowSide { pressure: 2.0e5 },
                    &mut x,
                )
                .expect("rest");
            let expected = [
                (103.2582e5, 2.0e5),
                (2.0e5, 62.25964e5),
                // no load: 2 bar on both sides would push with 2e5 (A_C1 - A_C2) = 123 N,
                // so the rod side holds it: (2e5 1.963e-3) / 1.348e-3 = 2.912 bar
                (2.0e5, 2.912463e5),
            ];
            for (i, (p1, p2)) in expected.iter().enumerate() {
                let b = CYLINDER_STATES * i;
                assert!(
                    (x[b + CAP_PRESSURE] - p1).abs() < 1e2,
                    "{i}: {}",
                    x[b + CAP_PRESSURE]
                );
                assert!(
                    (x[b + ROD_PRESSURE] - p2).abs() < 1e2,
                    "{i}: {}",
                    x[b + ROD_PRESSURE]
                );
                // the force balance to rounding, spool and piston still
                let balance = x[b + CAP_PRESSURE] * 1.963e-3 - x[b + ROD_PRESSURE] * 1.348e-3;
                assert!((balance - forces[i]).abs() < 1e-9 * 2e4, "{balance}");
                assert_eq!((x[b + VELOCITY], x[b + SPOOL]), (0.0, 0.0));
            }
            let ps = x[model.supply_pressure_index()];
            let standby = match rule {
                LoadSensing::WorkingPort => 20.0e5,
                LoadSensing::MaxChamber => 103.2582e5 + 20.0e5,
            };
            assert!((ps - standby).abs() < 1e2, "{ps}");
            // every derivative vanishes except the leakage creep
            let u = Inputs {
                external_forces: forces.to_vec(),
                ..Inputs::zeros(3)
            };
            let mut dx = vec![0.0; model.state_len()];
            model.rhs(&x, &u, &mut dx, &mut Scratch::new(3));
            for i in 0..3 {
                let b = CYLINDER_STATES * i;
                assert!(
                    dx[b + VELOCITY].abs() < 1e-9 && dx[b + SPOOL] == 0.0,
                    "{dx:?}"
                );
            }
            assert!(
                dx[model.supply_pressure_index() + 1].abs() < 1e-12,
                "{dx:?}"
            );
        }
    }
}

#[test]
fn equilibrium_rejects_what_a_machine_cannot_hold() {
    let model = physical_system(2, ValveControl::Flow, LoadSensing::WorkingPort);
    let mut x = vec![0.0; model.state_len()];
    let low = Preload::LowSide { pressure: 0.0 };
    // 41 kN on the cap side is 209 bar: above the 200 bar relief of the test valves
    let e = model
        .equilibrium_state(&[0.1, 0.1], &[1.0e3, 41.0e3], low, &mut x)
        .expect_err("relief opens");
    assert!(
        e.to_string().contains("forces[1] (cap side") && e.to_string().contains("relief"),
        "{e}"
    );
    // a preload that opens the anti-cavitation valve, or lies below the cavitation floor
    let e = model
        .equilibrium_state(
            &[0.1, 0.1],
            &[1.0e3, 1.0e3],
            Preload::LowSide { pressure: -0.5e5 },
            &mut x,
        )
        .expect_err("make-up opens");
    assert!(e.to_string().contains("anti-cavitation"), "{e}");
    let e = model
        .equilibrium_state(
            &[0.1, 0.1],
            &[0.0, 0.0],
            Preload::LowSide { pressure: f64::NAN },
            &mut x,
        )
        .expect_err("nan");
    assert!(e.to_string().contains("preload.pressure"), "{e}");
    let plain = system(1, ValveControl::Flow, LoadSensing::WorkingPort);
    let mut air = plain.parameters().clone();
    air.fluid.entrained_air = physical_system(1, ValveControl::Flow, LoadSensing::WorkingPort)
        .parameters()
        .fluid
        .entrained_air;
    let air = HydraulicModel::new(air).expect("valid");
    let mut x = vec![0.0; air.state_len()];
    let e = air
        .equilibrium_state(
            &[0.1],
            &[0.0],
            Preload::LowSide { pressure: -1.0e5 },
            &mut x,
        )
        .expect_err("below the floor");
    assert!(e.to_string().contains("cavitation floor"), "{e}");
    // the thesis's model takes any pressure; equal pressures is the old rest state
    let mut y = vec![0.0; plain.state_len()];
    plain.rest_state(&[0.1], &[5.0e3], &mut y).expect("rest");
    let mut z = vec![0.0; plain.state_len()];
    plain
        .equilibrium_state(&[0.1], &[5.0e3], Preload::EqualPressures, &mut z)
        .expect("rest");
    assert_eq!(y, z);
}

#[test]
fn rest_state_is_an_equilibrium() {
    for rule in [LoadSensing::WorkingPort, LoadSensing::MaxChamber] {
        for force in [1.0, 100.0, 1.0e4, -500.0] {
            let model = system(1, ValveControl::Flow, rule);
            let mut x = vec![0.0; model.state_len()];
            model.rest_state(&[0.1], &[force], &mut x).expect("rest");
            let mut dx = vec![0.0; model.state_len()];
            let u = Inputs {
                valve_commands: vec![0.0],
                external_forces: vec![force],
                ..Inputs::zeros(1)
            };
            model.rhs(&x, &u, &mut dx, &mut Scratch::new(1));
            assert!(dx[1].abs() < 1e-9, "acceleration {} for F = {force}", dx[1]);
            assert!(
                dx[4] == 0.0 && dx[5].abs() < 1e-3 && dx[6].abs() < 1e-12,
                "{dx:?}"
            );
            if force >= 0.0 {
                // equal pressures: no leakage, pressures still
                assert!(dx[2].abs() < 1e-6 && dx[3].abs() < 1e-6, "{dx:?}");
            }
            if rule == LoadSensing::WorkingPort {
                assert!(
                    (x[5] - 20e5).abs() < 1e-6,
                    "idle pump at the margin: {}",
                    x[5]
                );
            }
        }
    }
}
