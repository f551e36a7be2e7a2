//! The tipping guard in the closed loop: randomized reach-outs with heavy tools
//! (`scenarios/square/tipping_guard.ron`'s machine and guard, the direction, speed and payload
//! drawn from a seeded stream; the payload lands at rest before the reach-out). With the guard
//! (and the tool-mass estimator feeding it) the true margin, with the true payload at the tool
//! point, never falls below the set value while the arm reaches out; with the guard off it
//! does in some of the same reach-outs.

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim_harness::arm_kinematics::nalgebra::Vector4;
use sim_harness::closed_loop;
use sim_harness::fault::{Fault, FaultKind};
use sim_harness::operator::{OperatorScript, Segment};
use sim_harness::scenario::Setup;

fn scenario() -> Setup {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/square/tipping_guard.ron");
    Setup::load(&path).expect("scenario")
}

/// A reach-out of `seconds` at `speed` \[m/s\] along `angle` \[rad\] above the forward
/// horizontal with `payload` \[kg\] landing at rest.
fn reach_out(base: &Setup, angle: f64, speed: f64, seconds: f64, payload: f64) -> Setup {
    let mut s = base.clone();
    s.scenario.operator = OperatorScript::Segments(vec![
        Segment {
            duration_s: 2.5,
            velocity: [0.0; 3],
        },
        Segment {
            duration_s: seconds,
            velocity: [speed * angle.cos(), speed * angle.sin(), 0.0],
        },
        Segment {
            duration_s: 1.0,
            velocity: [0.0; 3],
        },
    ]);
    s.scenario.faults = vec![Fault {
        start_s: 0.2,
        duration_s: None,
        kind: FaultKind::ToolLoad { mass_kg: payload },
    }];
    s
}

/// The smallest true margin (the true payload at the tool point) once the reach-out starts
/// (the landing of a payload at rest is no motion to guard) \[m\].
fn motion_margin(setup: &Setup, run: &closed_loop::RunResult) -> f64 {
    run.records
        .iter()
        .filter(|r| r.time >= 2.5)
        .map(|r| {
            setup
                .robot
                .balance_at_tool_point(&Vector4::from(r.lengths), r.payload_kg)
                .expect("balance")
                .margin
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn randomized_heavy_reach_outs_keep_the_set_margin_with_the_guard_and_not_without() {
    let base = scenario();
    let floor = base
        .scenario
        .worksite
        .tipping_guard
        .expect("the scenario's guard")
        .min_margin_m;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut uniform = |low: f64, high: f64| {
        low + (high - low) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    };
    let mut below_without = 0;
    let draws = 8;
    for _ in 0..draws {
        let angle = uniform(-0.3, 0.6);
        let speed = uniform(0.1, 0.3);
        let payload = uniform(50.0, 220.0);
        let guarded = reach_out(&base, angle, speed, 2.0 / speed, payload);
        let mut unguarded = guarded.clone();
        unguarded.scenario.worksite.tipping_guard = None;
        let with = closed_loop::run(&guarded, &mut |_| {}).expect("run");
        let without = closed_loop::run(&unguarded, &mut |_| {}).expect("run");
        let m_with = motion_margin(&guarded, &with);
        let m_without = motion_margin(&unguarded, &without);
        assert!(
            m_with >= floor - 0.01,
            "angle {angle} speed {speed} payload {payload}: margin {m_with} under {floor}"
        );
        assert_eq!(with.summary.safety.safe_stops, 0, "a slow-down, not a stop");
        eprintln!(
            "angle {angle:.2} rad, {speed:.2} m/s, {payload:.0} kg: margin {m_with:.3} m \
             with the guard, {m_without:.3} m without"
        );
        if m_without < floor {
            below_without += 1;
        }
    }
    eprintln!("without the guard {below_without} of {draws} reach-outs fell below {floor} m");
    assert!(
        below_without > 0,
        "the reach-outs test nothing without the guard"
    );
}
