//! Speed of the plant integration. Targets (release build on the project machine):
//! the single-actuator 3 s step test under 5 ms, and the four-cylinder system on one pump over
//! 1 s in 20 ms control intervals (inputs changing every interval) under 20 ms. The same
//! four-cylinder second with a coupled rigid load on the rods (a reflected inertia of about
//! 1e3 kg, set anew every interval, as the closed loop's full-dynamics option does) measures
//! the load path; the first two are the no-load path, which the load must not slow down. The
//! last four run the same seconds with `SolverSettings::fast()` (TR-BDF2, looser) and with
//! `SolverSettings::closed_loop()` (ROS34PW2, the scenarios' default: the plant's
//! share of a closed-loop step), compared side by side in one run.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use hydro_model::{HydraulicParameters, Observation, ObservationKind, Simulator, SolverSettings};

/// The flow reference of eq 3.19 for the nominal valve.
fn step_flow() -> f64 {
    0.5 * 0.004 * 0.67 * 2.5e-3 * (2.0 * 20e5 / 850.0f64).sqrt()
}

/// The thesis's step test with the flow-controlled valve, sampling the position every 1 ms
/// as the sensitivity study does.
fn step_test(positions: &mut Vec<f64>) -> f64 {
    positions.clear();
    let mut sim = Simulator::at_rest(
        HydraulicParameters::default(),
        &[0.1],
        &[100.0],
        SolverSettings::default(),
    )
    .expect("valid");
    let mut observe = |o: Observation<'_>| {
        if o.kind == ObservationKind::Sample {
            positions.push(o.state[0]);
        }
    };
    for (length, command) in [(0.5, 0.0), (0.5, step_flow()), (2.0, 0.0)] {
        sim.set_valve_command(0, command).expect("finite");
        sim.advance_observed(length, 1e-3, &mut observe)
            .expect("integrates");
    }
    sim.state()[0]
}

/// Four differently sized cylinders (an arm-like set) on one pump, with light (20 kg) pistons.
fn four_cylinders() -> HydraulicParameters {
    let mut params = arm_like::four_cylinders();
    for a in &mut params.actuators {
        a.cylinder.piston_mass = 20.0;
    }
    params
}

/// 1 s in 50 intervals of 20 ms; every interval sets new flow references and gravity-like
/// forces (zero-order hold), so every interval restarts the solver.
fn four_cylinder_second(
    params: &HydraulicParameters,
    load: Option<&[f64; 16]>,
    settings: SolverSettings,
) -> f64 {
    let base_forces = [40e3, 15e3, -2e3, 3e3];
    let mut sim = Simulator::at_rest(
        params.clone(),
        &[0.3, 0.25, 0.2, 0.15],
        &base_forces,
        settings,
    )
    .expect("valid");
    let mut flows = [0.0; 4];
    let mut forces = [0.0; 4];
    for k in 0..50 {
        let phase = 0.2 * k as f64;
        flows = [
            8e-5 * phase.sin(),
            -5e-5 * phase.cos(),
            4e-5,
            3e-5 * (0.5 * phase).sin(),
        ];
        for (f, base) in forces.iter_mut().zip(base_forces) {
            *f = base * (1.0 + 0.02 * phase.sin());
        }
        sim.set_inputs(&flows, &forces).expect("finite");
        if let Some(load) = load {
            let mut varied = *load;
            varied
                .iter_mut()
                .for_each(|m| *m *= 1.0 + 0.01 * phase.sin());
            sim.set_load_mass(&varied).expect("valid load");
        }
        sim.advance(0.02).expect("integrates");
    }
    black_box(flows);
    sim.state()[0]
}

#[path = "../tests/common/arm_like.rs"]
mod arm_like;
use arm_like::arm_like_load;

fn benches(c: &mut Criterion) {
    let mut group = c.benchmark_group("plant");
    group.sample_size(40);
    let mut positions = Vec::with_capacity(3001);
    group.bench_function("step_test_3s_single_actuator", |b| {
        b.iter(|| black_box(step_test(&mut positions)))
    });
    let params = four_cylinders();
    let default = SolverSettings::default();
    group.bench_function("four_cylinders_1s_in_20ms_intervals", |b| {
        b.iter(|| black_box(four_cylinder_second(&params, None, default)))
    });
    let load = arm_like_load();
    group.bench_function("four_cylinders_1s_in_20ms_intervals_rigid_load", |b| {
        b.iter(|| black_box(four_cylinder_second(&params, Some(&load), default)))
    });
    // the same seconds with the looser TR-BDF2 settings (SolverSettings::fast)
    let fast = SolverSettings::fast();
    group.bench_function("four_cylinders_1s_in_20ms_intervals_fast_settings", |b| {
        b.iter(|| black_box(four_cylinder_second(&params, None, fast)))
    });
    group.bench_function(
        "four_cylinders_1s_in_20ms_intervals_rigid_load_fast_settings",
        |b| b.iter(|| black_box(four_cylinder_second(&params, Some(&load), fast))),
    );
    // and with the closed loop's own (SolverSettings::closed_loop: ROS34PW2)
    let closed_loop = SolverSettings::closed_loop();
    group.bench_function(
        "four_cylinders_1s_in_20ms_intervals_closed_loop_settings",
        |b| b.iter(|| black_box(four_cylinder_second(&params, None, closed_loop))),
    );
    group.bench_function(
        "four_cylinders_1s_in_20ms_intervals_rigid_load_closed_loop_settings",
        |b| b.iter(|| black_box(four_cylinder_second(&params, Some(&load), closed_loop))),
    );
    group.finish();
}

criterion_group!(plant, benches);
criterion_main!(plant);
