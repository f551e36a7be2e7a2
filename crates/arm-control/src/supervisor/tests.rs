use hydro_model::{FirstOrderModel, HydraulicParameters};
use nalgebra::{Vector3, Vector4};
use proptest::prelude::*;

use super::*;

fn limits() -> MachineLimits {
    let params = HydraulicParameters {
        actuators: vec![HydraulicParameters::default().actuators[0]; N],
        ..HydraulicParameters::default()
    };
    let models = std::array::from_fn(|i| FirstOrderModel::from_actuator(&params.actuators[i]));
    MachineLimits {
        cylinder_min: Vector4::repeat(1.0),
        cylinder_max: Vector4::repeat(1.5),
        stroke_tolerance: 0.002,
        models,
        flow_lower: [-3e-4; N],
        flow_upper: [4.5e-4; N],
        pump_flow_limit: 5e-4,
        cartesian_velocity_max: [0.5, 0.5, 0.5],
        margin_pressure: 20e5,
        sensors: SensorSpec::thesis(),
        valve_gains: [0.0; N],
        max_openings: [4e-3; N],
        pressure_max: 300e5,
    }
}

fn supervisor() -> Supervisor {
    Supervisor::new(&SupervisorConfig::default(), limits(), 0.02).expect("supervisor")
}

fn at_rest(l: f64) -> Estimate {
    Estimate {
        lengths: Vector4::repeat(l),
        velocities: Vector4::zeros(),
    }
}

fn outcome(time: f64) -> StepOutcome<'static> {
    StepOutcome {
        time,
        ik_reference: Vector3::zeros(),
        ik_solved: true,
        mpc_solved: true,
        report: None,
        supply_pressure: Some(100e5),
        load_sense_pressure: Some(80e5),
    }
}

#[test]
fn samples_are_screened() {
    let mut s = supervisor();
    let rest = at_rest(1.2);
    let zero = Vector3::zeros();
    // A plausible sample passes as it is.
    let ok = s.screen(0.0, &Vector4::repeat(1.2001), &rest, &zero);
    assert_eq!(ok.lengths, Vector4::repeat(1.2001));
    s.finish_step(&outcome(0.0), &[0.0; N]);
    assert!(s.events().is_empty());
    // NaN, outside the stroke and a 50 mm jump are replaced by the model's length.
    let bad = Vector4::new(f64::NAN, 1.6, 1.25, 1.2002);
    let out = s.screen(0.02, &bad, &rest, &zero);
    assert!(out.lengths.iter().all(|v| v.is_finite()));
    assert!((out.lengths[0] - 1.2001).abs() < 1e-12, "{}", out.lengths);
    assert!((out.lengths[2] - 1.2001).abs() < 1e-12);
    assert_eq!(out.lengths[3], 1.2002);
    s.finish_step(&outcome(0.02), &[0.0; N]);
    let kinds: Vec<EventKind> = s.events().iter().map(|e| e.kind).collect();
    assert_eq!(
        kinds,
        [
            EventKind::SensorNonFinite,
            EventKind::SensorOutsideStroke,
            EventKind::SensorJump
        ]
    );
    assert_eq!(s.status().rejected, [true, true, true, false]);
    assert!(s.status().held.contains(EventKind::SensorJump));
}

#[test]
fn a_repeated_sample_is_stale_only_while_the_cylinder_moves() {
    let mut s = supervisor();
    let moving = Estimate {
        lengths: Vector4::repeat(1.2),
        velocities: Vector4::new(0.05, 0.0, 0.0, 0.0),
    };
    let zero = Vector3::zeros();
    let first = Vector4::new(1.201, 1.2, 1.2, 1.2);
    s.screen(0.0, &first, &moving, &zero);
    s.finish_step(&outcome(0.0), &[0.0; N]);
    let out = s.screen(0.02, &first, &moving, &zero);
    s.finish_step(&outcome(0.02), &[0.0; N]);
    // Cylinder 1 should have moved 1 mm: its repeated sample is stale; the others rest.
    assert_eq!(s.status().rejected, [true, false, false, false]);
    assert!((out.lengths[0] - 1.201).abs() < 1e-12);
}

#[test]
fn stop_after_the_prediction_budget_and_restart_in_neutral() {
    let mut s = supervisor();
    let rest = at_rest(1.2);
    let zero = Vector3::zeros();
    let push = Vector3::new(0.1, 0.0, 0.0);
    let nan = Vector4::new(f64::NAN, 1.2, 1.2, 1.2);
    let mut t = 0.0;
    let mut stopped_at = None;
    for _ in 0..10 {
        s.screen(t, &nan, &rest, &push);
        s.finish_step(&outcome(t), &[0.0; N]);
        if s.is_stopped() && stopped_at.is_none() {
            stopped_at = Some(t);
            let stop = s.events().iter().find(|e| e.kind == EventKind::SafeStop);
            assert!(
                matches!(
                    stop.map(|e| e.detail),
                    Some(EventDetail::Stop(StopReason::NoPlausibleSample {
                        cylinder: 0,
                        ..
                    }))
                ),
                "{stop:?}"
            );
        }
        t += 0.02;
    }
    // 0.1 s of predictions are bridged; the sixth rejected sample stops the arm.
    assert!((stopped_at.expect("stops") - 0.1).abs() < 1e-9);
    let mut good = Vector4::repeat(1.2);
    let mut resumed_at = None;
    for k in 0..60 {
        good[0] = 1.2 + 1e-5 * f64::from(k % 3);
        let command = if t < 1.0 { push } else { zero };
        let out = s.screen(t, &good, &rest, &command);
        s.finish_step(&outcome(t), &[0.0; N]);
        if out.resumed {
            resumed_at = Some(t);
            break;
        }
        t += 0.02;
    }
    // Sensors good again from 0.2 s: plausible for 0.5 s by 0.7 s, but the operator holds
    // the joystick until 1.0 s: the restart waits for neutral.
    assert!((resumed_at.expect("resumes") - 1.0).abs() < 1e-9);
}

#[test]
fn commands_are_rejected_or_saturated() {
    let mut s = supervisor();
    let nan = s.accept_command(0.0, &Vector3::new(f64::NAN, 0.1, 0.0));
    assert_eq!(nan, Vector3::zeros());
    let huge = s.accept_command(0.0, &Vector3::new(1e9, 0.0, 0.0));
    assert_eq!(huge, Vector3::zeros());
    // 1.5 times the limit in x: scaled to the limit, direction kept.
    let fast = s.accept_command(0.0, &Vector3::new(0.75, 0.3, 0.0));
    assert!(
        (fast - Vector3::new(0.5, 0.2, 0.0)).norm() < 1e-12,
        "{fast}"
    );
    let fine = Vector3::new(0.5, -0.5, 0.1);
    assert_eq!(s.accept_command(0.0, &fine), fine);
}

#[test]
fn a_pump_margin_without_pressure_sensors_is_not_evaluated() {
    let mut s = supervisor();
    let rest = at_rest(1.2);
    s.screen(0.0, &Vector4::repeat(1.2), &rest, &Vector3::zeros());
    let mut o = outcome(0.0);
    o.supply_pressure = None;
    s.finish_step(&o, &[2e-4, 0.0, 0.0, 0.0]);
    assert!(s.status().supply_margin_pa.is_nan());
    assert!(!s.status().held.contains(EventKind::PumpSaturated));
}

#[test]
fn an_oversized_consistency_window_is_refused_before_it_is_allocated() {
    let config = SupervisorConfig {
        consistency_window_s: 1e12,
        ..SupervisorConfig::default()
    };
    let e = Supervisor::new(&config, limits(), 0.02).expect_err("refused");
    assert!(
        e.to_string().contains("supervisor.consistency_window_s"),
        "{e}"
    );
}

proptest! {
    #[test]
    fn guarded_flows_are_always_admissible(
        flows in prop::array::uniform4(prop_oneof![
            Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY), -1.0f64..1.0,
            -1e-3f64..1e-3,
        ])
    ) {
        let mut s = supervisor();
        let l = limits();
        let mut u = flows;
        s.guard_flows(0.0, &mut u);
        let total: f64 = u.iter().map(|v| v.abs()).sum();
        prop_assert!(total <= l.pump_flow_limit * (1.0 + 1e-9));
        for i in 0..N {
            prop_assert!(u[i].is_finite());
            prop_assert!(u[i] >= l.flow_lower[i] && u[i] <= l.flow_upper[i]);
        }
    }

    #[test]
    fn accepted_commands_are_finite_and_within_the_limit(
        command in prop::array::uniform3(prop_oneof![
            Just(f64::NAN), Just(f64::INFINITY), -1e12f64..1e12, -2.0f64..2.0,
        ])
    ) {
        let mut s = supervisor();
        let v = s.accept_command(0.0, &Vector3::from(command));
        for j in 0..3 {
            prop_assert!(v[j].is_finite() && v[j].abs() <= 0.5 * (1.0 + 1e-12));
        }
    }

    #[test]
    fn screened_lengths_are_always_finite(
        samples in prop::collection::vec(prop::array::uniform4(prop_oneof![
            Just(f64::NAN), Just(f64::INFINITY), -10.0f64..10.0, 1.0f64..1.5,
        ]), 1..40)
    ) {
        let mut s = supervisor();
        let mut estimate = at_rest(1.2);
        for (k, y) in samples.iter().enumerate() {
            let t = k as f64 * 0.02;
            let out = s.screen(t, &Vector4::from(*y), &estimate, &Vector3::zeros());
            prop_assert!(out.lengths.iter().all(|v| v.is_finite()), "{}", out.lengths);
            estimate.lengths = out.lengths;
            s.finish_step(&outcome(t), &[0.0; N]);
            prop_assert!(s.events().len() <= MAX_EVENTS_PER_STEP);
        }
    }
}

#[test]
fn alternating_impossible_samples_stop_the_arm_though_none_is_consecutive() {
    let mut s = supervisor();
    let rest = at_rest(1.2);
    let zero = Vector3::zeros();
    let mut stop = None;
    for k in 0..20 {
        let t = f64::from(k) * 0.02;
        // Every other sample of cylinder 1 jumps 50 mm: each rejection is followed by an
        // accepted sample, so no run of rejections reaches the 0.1 s bridging limit.
        let mut y = Vector4::repeat(1.2);
        if k % 2 == 0 {
            y[0] = 1.25;
        }
        s.screen(t, &y, &rest, &zero);
        s.finish_step(&outcome(t), &[0.0; N]);
        if stop.is_none() {
            stop = s
                .events()
                .iter()
                .find(|e| e.kind == EventKind::SafeStop)
                .map(|e| (e.time_s, e.detail));
        }
    }
    let (time, detail) = stop.expect("stops");
    // The third jump within 0.2 s (samples 0, 2, 4) stops the arm.
    assert!((time - 0.08).abs() < 1e-9, "{time}");
    assert!(
        matches!(
            detail,
            EventDetail::Stop(StopReason::IntermittentSamples { cylinder: 0, .. })
        ),
        "{detail:?}"
    );
}

#[test]
fn two_spikes_within_the_window_are_bridged_without_a_stop() {
    let mut s = supervisor();
    let rest = at_rest(1.2);
    let zero = Vector3::zeros();
    for k in 0..20 {
        let t = f64::from(k) * 0.02;
        let mut y = Vector4::repeat(1.2);
        if k == 3 || k == 5 {
            y[0] = 1.25;
        }
        s.screen(t, &y, &rest, &zero);
        s.finish_step(&outcome(t), &[0.0; N]);
        assert!(!s.is_stopped(), "stopped at {t}: {:?}", s.events());
    }
}

#[test]
fn the_end_stop_guard_brings_the_cylinder_to_rest_short_of_its_end() {
    let l = limits();
    let m = l.models[0];
    let tau = m.valve_time_constant;
    let h = 0.02;
    // Independent truth: the first-order valve of eq 3.26 integrated in fine steps, the guarded
    // command held for one interval and zero after it; where does the cylinder come to rest?
    let rest_after = |length: f64, q0: f64, u: f64| {
        let (mut x, mut q, dt) = (length, q0, 1e-5);
        let mut t = 0.0;
        while t < h + 20.0 * tau {
            let r = if t < h { u } else { 0.0 };
            x += q / m.scheduled_area(q) * dt;
            q += (r - q) / tau * dt;
            t += dt;
        }
        x
    };
    let margin = SupervisorConfig::default().end_stop_margin_m + 4.0 * l.sensors.length_std_m;
    // Cases the valve can meet without reversing (its closing alone coasts v (h + tau_v)).
    for (gap, speed) in [(0.03, 0.2), (0.01, 0.05), (0.005, 0.02), (0.002, 0.0)] {
        // The checks off (a valve model fed without the cylinder moving would stop the arm);
        // the guard is always on.
        let config = SupervisorConfig {
            enabled: false,
            ..SupervisorConfig::default()
        };
        let mut s = Supervisor::new(&config, limits(), h).expect("supervisor");
        let length = l.cylinder_max[0] - gap;
        let q0 = speed * m.cap_area;
        // Run the valve model up to q0 with a steady reference, then screen at `length`.
        for k in 0..200 {
            let t = f64::from(k) * h;
            s.screen(t, &Vector4::repeat(1.2), &at_rest(1.2), &Vector3::zeros());
            s.finish_step(&outcome(t), &[q0, 0.0, 0.0, 0.0]);
        }
        let mut y = Vector4::repeat(1.2);
        y[0] = length;
        let estimate = Estimate {
            lengths: y,
            velocities: Vector4::new(speed, 0.0, 0.0, 0.0),
        };
        s.screen(4.0, &y, &estimate, &Vector3::zeros());
        let mut u = [4.5e-4, 0.0, 0.0, 0.0];
        s.guard_flows(4.0, &mut u);
        let end = rest_after(length, q0, u[0]);
        assert!(u[0] >= 0.0, "the guard never reverses: {}", u[0]);
        assert!(
            end <= l.cylinder_max[0] - margin + 1e-4,
            "gap {gap}, {speed} m/s: rests {} mm short of the end, u = {}",
            (l.cylinder_max[0] - end) * 1e3,
            u[0]
        );
        // Far enough from the end the full command passes.
        if gap >= 0.03 {
            assert!(u[0] > 1e-4, "{}", u[0]);
        }
    }
}

/// The lengths and chamber pressures of a cylinder that rings after a force step: from `onset`,
/// cylinder 1 alternates +-3 mm about its rest length for five intervals (the linkage on the
/// oil's stiffness near half the sampling rate, as a 200 kg payload landing on the tool of the
/// default machine rings it), and, with `pressure_step`, its cap pressure steps by 95 bar at
/// the onset and stays. Returns the events of the run.
fn ring(pressures: bool, pressure_step: bool) -> Vec<Event> {
    let mut s = supervisor();
    let rest = at_rest(1.2);
    let zero = Vector3::zeros();
    let onset = 10;
    let mut events = Vec::new();
    for k in 0..40 {
        let t = f64::from(k) * 0.02;
        let mut y = Vector4::repeat(1.2);
        if (onset..onset + 5).contains(&k) {
            y[0] += if k % 2 == 0 { 3e-3 } else { -3e-3 };
        }
        let cap = if pressure_step && k >= onset {
            160e5
        } else {
            65e5
        };
        // A transducer with noise never repeats a reading: a 0.3 bar dither.
        let d = if k % 2 == 0 { 0.3e5 } else { -0.3e5 };
        let p = ChamberPressures {
            load_sense: None,
            cap: [
                Some(cap + d),
                Some(65e5 + d),
                Some(65e5 + d),
                Some(65e5 + d),
            ],
            rod: [Some(2e5 + d); N],
            supply: None,
        };
        let p = if pressures { p } else { ChamberPressures::NONE };
        s.screen_with_pressures(t, &y, &p, &rest, &zero);
        s.finish_step(&outcome(t), &[0.0; N]);
        events.extend_from_slice(s.events());
    }
    events
}

#[test]
fn a_force_step_rings_the_cylinder_without_a_noise_alarm() {
    // Control: the same ring without a pressure step is length noise as far as any sample
    // statistic can tell, and stops the arm (so the exemption below is what keeps it going).
    for (pressures, label) in [(false, "no pressure sensors"), (true, "steady pressures")] {
        let events = ring(pressures, false);
        assert!(
            events.iter().any(|e| e.kind == EventKind::SensorNoisy),
            "{label}: {events:?}"
        );
        assert!(events.iter().any(|e| e.kind == EventKind::SafeStop));
        assert!(!events.iter().any(|e| e.kind == EventKind::ForceStep));
    }
    // With the cap pressure stepping 95 bar as the ring starts: one force step on cylinder 1 at
    // the onset, no noise alarm, no stop.
    let events = ring(true, true);
    let steps: Vec<&Event> = events
        .iter()
        .filter(|e| e.kind == EventKind::ForceStep)
        .collect();
    assert_eq!(steps.len(), 1, "{events:?}");
    assert_eq!(steps[0].cylinder, Some(1));
    assert!((steps[0].time_s - 0.2).abs() < 1e-9, "{}", steps[0].time_s);
    match steps[0].detail {
        EventDetail::ForceStep {
            cap_change_pa,
            rod_change_pa,
            exempt_s,
        } => {
            // 95 bar and the dither's change (0.6 bar) between the two samples.
            assert!((cap_change_pa - 95.6e5).abs() < 1.0, "{cap_change_pa}");
            assert!((rod_change_pa.abs() - 0.6e5).abs() < 1.0, "{rod_change_pa}");
            assert_eq!(exempt_s, 0.2);
        }
        other => panic!("{other:?}"),
    }
    assert!(
        !events
            .iter()
            .any(|e| matches!(e.kind, EventKind::SensorNoisy | EventKind::SafeStop)),
        "{events:?}"
    );
}

#[test]
fn a_stepping_pressure_sensor_cannot_hide_length_noise() {
    // Length noise of 2 mm on cylinder 1 from 0.2 s while its cap pressure sensor jumps by
    // 40 bar every interval (a broken pressure sensor): each exemption lasts 0.2 s and the next
    // may start only 0.2 s after it ended, so the noise alarm still fires, in the first
    // unexempted stretch.
    let mut s = supervisor();
    let rest = at_rest(1.2);
    let zero = Vector3::zeros();
    let mut noise_state = 7u64;
    let mut stop = None;
    let mut noisy = None;
    let mut force_steps = 0;
    for k in 0..60 {
        let t = f64::from(k) * 0.02;
        let mut y = Vector4::repeat(1.2);
        if k >= 10 {
            // A deterministic pseudo-random sequence, uniform on [-1, 1], scaled to 2 mm std.
            noise_state = noise_state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (noise_state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
            y[0] += u * 2e-3 * 3f64.sqrt();
        }
        let cap = if k % 2 == 0 { 60e5 } else { 100e5 };
        let d = if k % 2 == 0 { 0.3e5 } else { -0.3e5 };
        let p = ChamberPressures {
            load_sense: None,
            cap: [Some(cap), Some(65e5 + d), Some(65e5 + d), Some(65e5 + d)],
            rod: [Some(2e5 + d); N],
            supply: None,
        };
        s.screen_with_pressures(t, &y, &p, &rest, &zero);
        s.finish_step(&outcome(t), &[0.0; N]);
        if noisy.is_none() && s.events().iter().any(|e| e.kind == EventKind::SensorNoisy) {
            noisy = Some(t);
        }
        force_steps += s
            .events()
            .iter()
            .filter(|e| e.kind == EventKind::ForceStep)
            .count();
        if stop.is_none() {
            stop = s
                .events()
                .iter()
                .find(|e| e.kind == EventKind::SafeStop)
                .map(|e| e.time_s);
        }
    }
    assert!(force_steps >= 2, "{force_steps}");
    let stop = stop.expect("the noise stops the arm");
    // Exempt from 0.02 s to 0.22 s (the first step), free until 0.42 s: the length noise
    // alarm fires within a few intervals of 0.22 s (the stepping transducer is reported on its
    // own too: a pressure that jumps 40 bar every interval is noisy).
    assert!(stop < 0.42, "stopped at {stop}");
    let noisy = noisy.expect("the length noise is reported");
    assert!(noisy < 0.42, "length noise reported at {noisy}");
}

#[test]
fn the_force_step_settings_are_checked() {
    for (field, config) in [
        (
            "supervisor.force_step_pa",
            SupervisorConfig {
                force_step_pa: 0.0,
                ..SupervisorConfig::default()
            },
        ),
        (
            "supervisor.force_step_s",
            SupervisorConfig {
                force_step_s: f64::NAN,
                ..SupervisorConfig::default()
            },
        ),
    ] {
        let error = config.validate().expect_err(field).to_string();
        assert!(error.contains(field), "{error}");
    }
}

#[test]
fn the_end_stop_guard_takes_the_valves_meter_out_gain() {
    // Cylinder 1 retracting towards its lower end, the valve model at rest (q0 = 0). The
    // meter-in side is the rod (P_s - P_C2), the meter-out the cap (P_C1 to tank).
    let l = limits();
    let h = 0.02;
    let sigma = 4.0 * l.sensors.pressure_std_pa;
    let starving = 0.5 * l.margin_pressure;
    let config = SupervisorConfig {
        enabled: false,
        ..SupervisorConfig::default()
    };
    // `history`: supply samples screened before the last one, each with (cap, rod).
    let guarded = |gap: f64, u: f64, history: &[f64], supply: Option<f64>, cap: f64, rod: f64| {
        let mut s = Supervisor::new(&config, limits(), h).expect("supervisor");
        let mut y = Vector4::repeat(1.2);
        y[0] = l.cylinder_min[0] + gap;
        let pressures = |p: Option<f64>| ChamberPressures {
            load_sense: None,
            cap: [Some(cap); N],
            rod: [Some(rod); N],
            supply: p,
        };
        let mut t = 0.0;
        for p in history {
            s.screen_with_pressures(
                t,
                &y,
                &pressures(Some(*p)),
                &at_rest(1.2),
                &Vector3::zeros(),
            );
            s.finish_step(&outcome(t), &[0.0; N]);
            t += h;
        }
        s.screen_with_pressures(t, &y, &pressures(supply), &at_rest(1.2), &Vector3::zeros());
        let mut flows = [u, 0.0, 0.0, 0.0];
        s.guard_flows(t, &mut flows);
        flows[0]
    };
    let u = -1e-5;
    // Without pressure sensors, or with a supply well above the rod side: the valve model's
    // bound alone, which a small reference 5 mm off the end meets.
    assert_eq!(guarded(0.005, u, &[], None, 40e5, 20e5), u);
    assert_eq!(guarded(0.005, u, &[], Some(150e5), 40e5, 20e5), u);
    // A supply below the rod side's 90 bar (the feed-forward of eq 3.9 would open the spool
    // fully): nothing goes towards the end.
    assert_eq!(guarded(0.005, u, &[], Some(85e5), 20e5, 90e5), 0.0);
    // Nor when the supply holds less than half the pump's margin over the rod side (it can fall
    // below it within the interval), nor when, falling, it would reach that within the next
    // interval (125 bar after 150: 100 bar extrapolated, less than 90 + 2 + 10 bar).
    let thin = 90e5 + sigma + 0.9 * starving;
    assert_eq!(guarded(0.005, u, &[], Some(thin), 20e5, 90e5), 0.0);
    assert_eq!(guarded(0.005, u, &[150e5], Some(125e5), 20e5, 90e5), 0.0);
    // Rising, or falling slowly, it passes.
    assert_eq!(guarded(0.005, u, &[100e5], Some(125e5), 20e5, 90e5), u);
    assert_eq!(guarded(0.005, u, &[130e5], Some(125e5), 20e5, 90e5), u);
    // Far from the end even the wide-open valve cannot reach it before closing: untouched.
    assert_eq!(guarded(0.2, u, &[], Some(85e5), 20e5, 90e5), u);
    // A meter-out drop four times the meter-in one (after the noise and starvation
    // allowances): the cylinder may move twice as fast as the reference, and the bound on a
    // large reference 3 mm off the end halves (q0 = 0, so it is linear in the room).
    let (supply, rod) = (60e5, 10e5);
    let cap = 4.0 * (supply - rod - sigma - starving) - sigma;
    let big = -2e-4;
    let model = guarded(0.003, big, &[], None, cap, rod);
    assert!(
        model > big && model < 0.0,
        "the model's bound binds: {model}"
    );
    let with_gain = guarded(0.003, big, &[], Some(supply), cap, rod);
    assert!(
        (with_gain - 0.5 * model).abs() < 1e-12,
        "{with_gain} against {model} / 2"
    );
    // Off, the guard trusts its valve model as before.
    let off = SupervisorConfig {
        enabled: false,
        end_stop_meter_out: false,
        ..SupervisorConfig::default()
    };
    let mut s = Supervisor::new(&off, limits(), h).expect("supervisor");
    let mut y = Vector4::repeat(1.2);
    y[0] = l.cylinder_min[0] + 0.005;
    let starved = ChamberPressures {
        load_sense: None,
        cap: [Some(20e5); N],
        rod: [Some(90e5); N],
        supply: Some(85e5),
    };
    s.screen_with_pressures(0.0, &y, &starved, &at_rest(1.2), &Vector3::zeros());
    let mut flows = [u, 0.0, 0.0, 0.0];
    s.guard_flows(0.0, &mut flows);
    assert_eq!(flows[0], u);
}

#[test]
fn the_emergency_stop_latches_until_released_in_neutral_and_the_release_starts_nothing() {
    for enabled in [true, false] {
        let config = SupervisorConfig {
            enabled,
            ..SupervisorConfig::default()
        };
        let mut s = Supervisor::new(&config, limits(), 0.02).expect("supervisor");
        let rest = at_rest(1.2);
        let zero = Vector3::zeros();
        let push = Vector3::new(0.1, 0.0, 0.0);
        let mut t = 0.0;
        let mut k = 0;
        let mut step = |s: &mut Supervisor, t: &mut f64, command: &Vector3<f64>| {
            // A live sensor: its samples change by its noise.
            k += 1;
            let y = 1.2 + 1e-5 * f64::from(k % 2);
            s.screen(*t, &Vector4::repeat(y), &rest, command);
            let accepted = s.accept_command(*t, command);
            let mut flows = [1e-4; N];
            s.guard_flows(*t, &mut flows);
            s.finish_step(&outcome(*t), &flows);
            *t += 0.02;
            (accepted, flows)
        };
        step(&mut s, &mut t, &push);
        assert!(!s.is_stopped());
        s.operator_stop();
        assert!(s.operator_stop_latched());
        // From the next step on: zero flow, the operator's reason, and its own event.
        let (accepted, flows) = step(&mut s, &mut t, &push);
        assert!(s.is_stopped(), "enabled = {enabled}");
        assert_eq!(flows, [0.0; N]);
        assert_eq!(accepted, Vector3::zeros());
        let kinds: Vec<EventKind> = s.events().iter().map(|e| e.kind).collect();
        assert!(kinds.contains(&EventKind::EmergencyStop), "{kinds:?}");
        let stop = s.events().iter().find(|e| e.kind == EventKind::SafeStop);
        assert!(matches!(
            stop.map(|e| e.detail),
            Some(EventDetail::Stop(StopReason::Operator))
        ));
        // Latched: healthy sensors and a neutral stick for 2 s do not restart it.
        for _ in 0..100 {
            let (_, flows) = step(&mut s, &mut t, &zero);
            assert_eq!(flows, [0.0; N]);
        }
        assert!(s.is_stopped());
        // The release is refused with a deflected stick, accepted in neutral.
        assert!(!s.release_operator_stop(&push));
        assert!(s.operator_stop_latched());
        assert!(s.release_operator_stop(&zero));
        assert!(!s.operator_stop_latched());
        // A deflected stick after the release does not restart the arm...
        for _ in 0..50 {
            let (_, flows) = step(&mut s, &mut t, &push);
            assert_eq!(flows, [0.0; N]);
        }
        assert!(s.is_stopped());
        // ...a neutral one does, at the measured state.
        step(&mut s, &mut t, &zero);
        assert!(!s.is_stopped(), "enabled = {enabled}");
        assert!(s.events().iter().any(|e| e.kind == EventKind::Resumed));
    }
}

#[test]
fn a_silent_link_and_a_stick_reading_its_second_track_disagrees_with_hold_the_arm() {
    use crate::OperatorCommand;
    let mut s = supervisor();
    let rest = at_rest(1.2);
    let push = [0.1, 0.0, 0.0];
    let zero = [0.0; 3];
    let mut t = 0.0;
    let step = |s: &mut Supervisor, t: &mut f64, c: &OperatorCommand| {
        s.screen(*t, &Vector4::repeat(1.2), &rest, &Vector3::from(c.velocity));
        let reading = s.screen_link(*t, c);
        s.finish_step(&outcome(*t), &[0.0; N]);
        *t += 0.02;
        (reading, s.events().to_vec())
    };
    // Telegrams 0..20 arrive; then the counter stands at 19 with the stick held.
    for k in 0..20 {
        let (reading, events) = step(&mut s, &mut t, &OperatorCommand::with_link(push, k, push));
        assert_eq!(reading, Vector3::from(push));
        assert!(events.is_empty());
    }
    let mut lost_after = None;
    for n in 1..=20 {
        let (reading, events) = step(&mut s, &mut t, &OperatorCommand::with_link(push, 19, push));
        if events.iter().any(|e| e.kind == EventKind::LinkLost) {
            lost_after = Some(n);
        }
        if lost_after.is_some() {
            assert_eq!(reading, Vector3::zeros(), "held after {n}");
        } else {
            assert_eq!(reading, Vector3::from(push));
        }
    }
    // 0.2 s of silence is ten intervals: the eleventh repeat is the loss.
    assert_eq!(lost_after, Some(11));
    // Back with a deflected stick: still held; with a neutral one: restored.
    let (reading, _) = step(&mut s, &mut t, &OperatorCommand::with_link(push, 20, push));
    assert_eq!(reading, Vector3::zeros());
    let (reading, _) = step(&mut s, &mut t, &OperatorCommand::with_link(zero, 21, zero));
    assert_eq!(reading, Vector3::zeros());
    let (reading, events) = step(&mut s, &mut t, &OperatorCommand::with_link(push, 22, push));
    assert_eq!(reading, Vector3::from(push));
    assert!(events.is_empty());
    // A reading the second track disagrees with (stuck deflected, the stick released): held,
    // with its event; a disagreement within 5 % of the limit (0.025 m/s) is not a fault.
    let (reading, events) = step(&mut s, &mut t, &OperatorCommand::with_link(push, 23, zero));
    assert_eq!(reading, Vector3::zeros());
    assert!(events.iter().any(|e| e.kind == EventKind::StickImplausible));
    let close = [0.12, 0.0, 0.0];
    let (reading, events) = step(&mut s, &mut t, &OperatorCommand::with_link(close, 24, push));
    assert_eq!(reading, Vector3::from(close));
    assert!(events.is_empty());
    // Without the link's channels nothing is checked.
    let (reading, _) = step(&mut s, &mut t, &OperatorCommand::new(push));
    assert_eq!(reading, Vector3::from(push));
}

#[test]
fn two_length_channels_that_disagree_stop_the_arm_until_they_agree() {
    let mut s = supervisor();
    let rest = at_rest(1.2);
    let mut t = 0.0;
    let mut step = |s: &mut Supervisor, second: Option<[f64; 4]>| {
        s.screen(t, &Vector4::repeat(1.2), &rest, &Vector3::zeros());
        s.screen_length_channels(t, &Vector4::repeat(1.2), second.as_ref());
        s.finish_step(&outcome(t), &[0.0; N]);
        t += 0.02;
        (s.mode(), s.events().to_vec())
    };
    // Channels within 1.5 mm (and a single interval beyond) are not a fault.
    for _ in 0..10 {
        let (mode, events) = step(&mut s, Some([1.2, 1.2014, 1.1986, 1.2]));
        assert_eq!(mode, Mode::Normal);
        assert!(events.is_empty(), "{events:?}");
    }
    let (mode, events) = step(&mut s, Some([1.2, 1.2, 1.205, 1.2]));
    assert_eq!(mode, Mode::Normal);
    assert!(events.is_empty());
    // Cylinder 2's second channel 3.5 mm off in two intervals in a row: a stop naming it.
    let (mode, _) = step(&mut s, Some([1.2, 1.2035, 1.2, 1.2]));
    assert_eq!(mode, Mode::Normal);
    let (mode, events) = step(&mut s, Some([1.2, 1.2035, 1.2, 1.2]));
    assert_eq!(mode, Mode::SafeStop);
    let mismatch = events
        .iter()
        .find(|e| e.kind == EventKind::SensorMismatch)
        .expect("mismatch event");
    assert_eq!(mismatch.cylinder, Some(2));
    assert!(events.iter().any(|e| matches!(
        e.detail,
        EventDetail::Stop(StopReason::LengthMismatch { cylinder: 1, .. })
    )));
    // No restart while they disagree, however long; once they agree, after recovery_s.
    for _ in 0..50 {
        let (mode, _) = step(&mut s, Some([1.2, 1.2035, 1.2, 1.2]));
        assert_eq!(mode, Mode::SafeStop);
    }
    let mut restarted = None;
    for n in 0..50 {
        let (mode, _) = step(&mut s, Some([1.2; 4]));
        if mode == Mode::Normal {
            restarted = Some(n);
            break;
        }
    }
    assert!(restarted.is_some_and(|n| n >= 20), "{restarted:?}");
    // Without the second channel nothing is checked.
    let (mode, events) = step(&mut s, None);
    assert_eq!(mode, Mode::Normal);
    assert!(events.is_empty());
}
