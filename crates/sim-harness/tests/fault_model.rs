//! The fault model behaves as each kind's documentation states: the readings the sensors deliver
//! against the truth (closed forms: an offset, a rate, a scale, a frozen value, a repeated
//! sample, a noise level), the plant a fault edits (a jammed, reversed, slow or leaking valve, a
//! leaking piston, a pump whose pressure collapses), and the operator link (a held telegram, a
//! frozen or stuck stick reading). The machine runs open loop here, with chosen valve commands,
//! so that nothing but the fault acts.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use sim_harness::fault::{Fault, FaultKind, PressureFailure, PressureSensorId};
use sim_harness::plant::SimulatedMachine;
use sim_harness::scenario::Setup;

const H: f64 = 0.02;

fn base() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/faults/baseline.ron")
}

/// The fault cases' base machine with `faults`, the sensors' noise at `length_std` \[m\] and
/// `pressure_std` \[Pa\].
fn setup(faults: Vec<Fault>, length_std: f64, pressure_std: f64) -> Setup {
    let mut setup = Setup::load(&base()).expect("baseline");
    setup.scenario.sensors.length_std_m = length_std;
    setup.scenario.sensors.pressure_std_pa = pressure_std;
    setup.scenario.faults = faults;
    setup.scenario.validate().expect("valid");
    setup
}

fn from(start_s: f64, kind: FaultKind) -> Fault {
    Fault {
        start_s,
        duration_s: None,
        kind,
    }
}

/// What one open-loop interval gave: the truth, the measurement, the plant's outputs.
struct Sample {
    truth: sim_harness::plant::Truth,
    measured: sim_harness::arm_control::Measurement,
    spool: [f64; 4],
    spool_reference: [f64; 4],
}

/// Runs `steps` intervals with the valve commands `flows(k)`.
fn run(setup: &Setup, steps: usize, flows: impl Fn(usize) -> [f64; 4]) -> Vec<Sample> {
    let mut machine = SimulatedMachine::new(setup).expect("machine");
    let mut out = Vec::with_capacity(steps);
    for k in 0..steps {
        let truth = machine.begin_step(k).expect("step");
        let measured = machine.observe(k, &truth);
        machine.apply(k, &truth, &flows(k)).expect("apply");
        let (cylinders, _) = machine.plant_outputs();
        out.push(Sample {
            truth,
            measured,
            spool: std::array::from_fn(|i| cylinders[i].spool_position),
            spool_reference: std::array::from_fn(|i| cylinders[i].spool_reference),
        });
        machine.advance(H).expect("advance");
    }
    out
}

#[test]
fn length_sensor_bias_drift_and_gain_read_as_stated() {
    let zero = Setup::load(&base()).expect("baseline").robot.cylinder_min();
    let setup = setup(
        vec![
            from(
                0.2,
                FaultKind::SensorBias {
                    cylinder: 1,
                    offset_m: 0.005,
                },
            ),
            from(
                0.2,
                FaultKind::SensorDrift {
                    cylinder: 2,
                    rate_m_s: -0.002,
                },
            ),
            from(
                0.2,
                FaultKind::SensorGain {
                    cylinder: 3,
                    gain: 1.05,
                },
            ),
        ],
        0.0,
        0.0,
    );
    let samples = run(&setup, 50, |_| [0.0; 4]);
    for (k, s) in samples.iter().enumerate() {
        let truth = s.truth.lengths;
        let m = s.measured.lengths;
        let active = k >= 10;
        let since = (k as f64 - 10.0).max(0.0) * H;
        let expected = [
            truth[0] + if active { 0.005 } else { 0.0 },
            truth[1] - if active { 0.002 * since } else { 0.0 },
            if active {
                zero[2] + 1.05 * (truth[2] - zero[2])
            } else {
                truth[2]
            },
            truth[3],
        ];
        for i in 0..4 {
            assert!(
                (m[i] - expected[i]).abs() < 1e-12,
                "k = {k}, sensor {}: {} vs {}",
                i + 1,
                m[i],
                expected[i]
            );
        }
    }
}

fn pressure(sensor: PressureSensorId, failure: PressureFailure) -> Fault {
    from(0.2, FaultKind::PressureSensor { sensor, failure })
}

#[test]
fn pressure_sensors_fail_as_stated_and_reach_the_valve_where_it_reads_them() {
    let setup = setup(
        vec![
            pressure(PressureSensorId::Cap(1), PressureFailure::Stuck),
            pressure(
                PressureSensorId::Rod(2),
                PressureFailure::Bias { offset_pa: 20e5 },
            ),
            pressure(PressureSensorId::Cap(3), PressureFailure::NonFinite),
            pressure(
                PressureSensorId::Supply,
                PressureFailure::Dropout { every: 2 },
            ),
            pressure(
                PressureSensorId::LoadSense,
                PressureFailure::Noise { std_pa: 10e5 },
            ),
        ],
        0.0,
        0.0,
    );
    // Cylinder 1 moving (its cap pressure changes), cylinder 3 extending (its feed-forward
    // reads the cap side).
    let samples = run(&setup, 400, |_| [1e-4, 0.0, 1e-4, 0.0]);
    let stuck = samples[10].measured.cap_pressures[0].expect("fitted");
    let mut load_sense_error = Vec::new();
    for (k, s) in samples.iter().enumerate().skip(10) {
        let m = &s.measured;
        assert_eq!(m.cap_pressures[0], Some(stuck), "k = {k}");
        let rod = m.rod_pressures[1].expect("fitted");
        assert!(
            (rod - s.truth.rod_pressures[1] - 20e5).abs() < 1e-6,
            "k = {k}: {rod} {}",
            s.truth.rod_pressures[1]
        );
        assert!(m.cap_pressures[2].expect("fitted").is_nan());
        // The supply's dropped samples repeat the previous one delivered.
        if (k - 10) % 2 == 1 {
            assert_eq!(m.supply_pressure, samples[k - 1].measured.supply_pressure);
        } else {
            assert_eq!(m.supply_pressure, Some(s.truth.supply_pressure));
        }
        load_sense_error.push(m.load_sense_pressure.expect("fitted") - s.truth.load_sense_pressure);
    }
    // The truth moved while the stuck sensor did not.
    assert!((samples[399].truth.cap_pressures[0] - stuck).abs() > 1e5);
    // 390 samples of 10 bar noise: the sample standard deviation within 10 %.
    let n = load_sense_error.len() as f64;
    let mean = load_sense_error.iter().sum::<f64>() / n;
    let std = (load_sense_error
        .iter()
        .map(|e| (e - mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    assert!((std - 10e5).abs() < 1e5, "{std}");
    // Cylinder 3's valve reads its failed cap transducer as 0 Pa: its feed-forward sizes the
    // spool for the drop P_s - 0 (eq 3.9), x_ref = Q / (c_d w_a sqrt(2 / rho) sqrt(P_s)).
    let v = &setup.plant_hydraulics.actuators[2].valve;
    let rho = setup.plant_hydraulics.fluid.density;
    let gain = v.discharge_coefficient * v.area_gradient * (2.0 / rho).sqrt();
    let s = &samples[200];
    let expected = 1e-4 / (gain * s.truth.supply_pressure.sqrt());
    assert!(
        (s.spool_reference[2] - expected).abs() < 1e-3 * expected,
        "{} vs {expected}",
        s.spool_reference[2]
    );
}

#[test]
fn a_jammed_valve_moves_its_cylinder_without_a_command_and_a_reversed_one_the_wrong_way() {
    let setup = setup(
        vec![
            from(
                0.2,
                FaultKind::ValveStuck {
                    cylinder: 2,
                    position: 0.3,
                },
            ),
            from(0.2, FaultKind::ValveReversed { cylinder: 3 }),
        ],
        0.0,
        0.0,
    );
    let samples = run(&setup, 60, |_| [0.0, 0.0, 1e-4, 0.0]);
    let max_opening = setup.plant_hydraulics.actuators[1].valve.max_opening;
    let last = &samples[59];
    // The spool went to its jammed position at its time constant (1 s = 8 time constants).
    assert!((last.spool[1] - 0.3 * max_opening).abs() < 1e-3 * max_opening);
    assert!(
        last.truth.velocities[1] > 0.01,
        "{}",
        last.truth.velocities[1]
    );
    // Commanded to extend, the reversed valve retracts its cylinder.
    assert!(last.spool_reference[2] < 0.0);
    assert!(
        last.truth.velocities[2] < -0.01,
        "{}",
        last.truth.velocities[2]
    );
    assert!(samples[9].truth.velocities[2] >= -1e-4);
}

#[test]
fn a_slow_valve_follows_its_reference_with_the_time_constant_times_the_factor() {
    // A step of the flow reference at rest: the spool follows x_ref (1 - e^(-t / (k tau))).
    let setup = setup(
        vec![from(
            0.0,
            FaultKind::ValveSlow {
                cylinder: 1,
                factor: 4.0,
            },
        )],
        0.0,
        0.0,
    );
    let tau = 4.0 * setup.plant_hydraulics.actuators[0].valve.time_constant;
    let samples = run(&setup, 40, |_| [5e-5, 0.0, 0.0, 0.0]);
    // The spool reference moves with the pressures; compare the spool with the lag of its
    // own reference over one interval, x(t + h) = x(t) + (1 - e^(-h / tau)) (x_ref - x(t)),
    // which holds to the reference's change within the interval.
    let decay = 1.0 - (-H / tau).exp();
    for k in 5..39 {
        let (x0, x1, r) = (
            samples[k].spool[0],
            samples[k + 1].spool[0],
            samples[k].spool_reference[0],
        );
        let predicted = x0 + decay * (r - x0);
        assert!(
            (x1 - predicted).abs() < 0.05 * (x1 - x0).abs() + 1e-9,
            "k = {k}: {x1} vs {predicted}"
        );
    }
}

#[test]
fn worn_spool_lands_let_a_closed_valve_sink_its_load_and_a_piston_leak_only_creeps() {
    // The boom (cylinder 1) holds the arm on its cap side at rest. With the lands worn, the cap
    // side loses c (P - P_t) to tank and gains c (P_s - P): net outflow while P > (P_s + P_t) / 2.
    let leaky_valve = setup(
        vec![from(
            0.0,
            FaultKind::ValveLeak {
                cylinder: 1,
                conductance: 2e-12,
            },
        )],
        0.0,
        0.0,
    );
    let leaky_seal = setup(
        vec![from(
            0.0,
            FaultKind::CylinderLeak {
                cylinder: 1,
                leakage: 2e-12,
            },
        )],
        0.0,
        0.0,
    );
    let healthy = setup(vec![], 0.0, 0.0);
    let steps = 200;
    let valve = run(&leaky_valve, steps, |_| [0.0; 4]);
    let seal = run(&leaky_seal, steps, |_| [0.0; 4]);
    let sound = run(&healthy, steps, |_| [0.0; 4]);
    let moved = |s: &[Sample]| s[steps - 1].truth.lengths[0] - s[0].truth.lengths[0];
    let s0 = &valve[0].truth;
    assert!(s0.cap_pressures[0] > 0.5 * (s0.supply_pressure + 0.0));
    // The worn valve sinks the boom steadily (more than 10 mm in 2 s), the sound one holds.
    assert!(moved(&valve) < -0.01, "{}", moved(&valve));
    assert!(moved(&sound).abs() < 1e-4, "{}", moved(&sound));
    // A leaking piston in a blocked differential cylinder creeps only until the rod side has
    // taken up the difference of the areas (a few mm), then holds.
    // A leaking piston in a blocked differential cylinder creeps only until the rod side has
    // taken up the difference of the areas: the rod side's pressure rises towards the
    // intensified F / (A_C1 - A_C2) and the creep slows down; the worn valve's does not.
    let peak = seal
        .iter()
        .map(|s| s.truth.velocities[0].abs())
        .fold(0.0, f64::max);
    let late = seal[steps - 1].truth.velocities[0].abs();
    assert!(late < 0.5 * peak, "{late} vs {peak}");
    assert!(
        seal.windows(2)
            .skip(5)
            .all(|w| w[1].truth.rod_pressures[0] > w[0].truth.rod_pressures[0])
    );
    let valve_late = valve[steps - 1].truth.velocities[0].abs();
    assert!(valve_late > 2.0 * late, "{valve_late} vs {late}");
}

#[test]
fn a_collapsed_pump_pressure_caps_the_supply() {
    let setup = setup(
        vec![from(0.0, FaultKind::PumpPressure { fraction: 0.3 })],
        0.0,
        0.0,
    );
    let p_max = setup.plant_hydraulics.pump.max_supply_pressure;
    let band = setup.plant_hydraulics.pump.pressure_saturation_band;
    // Drive the boom up against the arm's weight, which needs more than 30 % of P_s,max.
    let samples = run(&setup, 100, |_| [2e-4, 0.0, 0.0, 0.0]);
    let highest = samples
        .iter()
        .map(|s| s.truth.supply_pressure)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(highest <= 0.3 * p_max + 10.0 * band, "{highest}");
    assert!(highest > 0.25 * p_max, "{highest}");
}

#[test]
fn the_operator_link_faults_hold_freeze_and_stick_as_stated() {
    let setup = setup(
        vec![
            Fault {
                start_s: 0.2,
                duration_s: Some(0.2),
                kind: FaultKind::LinkLost,
            },
            Fault {
                start_s: 0.6,
                duration_s: Some(0.2),
                kind: FaultKind::CommandFrozen,
            },
            Fault {
                start_s: 1.0,
                duration_s: Some(0.2),
                kind: FaultKind::StickStuck {
                    velocity: [0.0, 0.2, 0.0],
                },
            },
        ],
        0.0,
        0.0,
    );
    let mut machine = SimulatedMachine::new(&setup).expect("machine");
    // The operator deflects x a little more every interval, and releases from 0.7 s on.
    let stick = |k: usize| {
        if k < 35 {
            Vector3::new(0.001 * k as f64, 0.0, 0.0)
        } else {
            Vector3::zeros()
        }
    };
    let mut delivered = Vec::new();
    for k in 0..70 {
        delivered.push(machine.operator_command(k, stick(k)));
    }
    for (k, c) in delivered.iter().enumerate() {
        match k {
            10..20 => {
                // The last telegram before the loss, counter included.
                assert_eq!(*c, delivered[9], "k = {k}");
            }
            30..40 => {
                assert_eq!(c.velocity, delivered[29].velocity, "k = {k}");
                assert_eq!(c.sequence, Some(k as u64));
                assert_eq!(c.redundant, Some(<[f64; 3]>::from(stick(k))));
            }
            50..60 => {
                assert_eq!(c.velocity, [0.0, 0.2, 0.0]);
                assert_eq!(c.sequence, Some(k as u64));
                assert_eq!(c.redundant, Some([0.0; 3]));
            }
            _ => {
                assert_eq!(c.velocity, <[f64; 3]>::from(stick(k)), "k = {k}");
                assert_eq!(c.sequence, Some(k as u64));
            }
        }
    }
}
