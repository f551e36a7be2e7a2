//! Speed of the dynamics that run several times per control step. Targets: g(q) and the
//! gravity cylinder forces F_ext = xi^T g under 2 microseconds each.

// A failed unwrap in a benchmark setup is a broken benchmark.
#![allow(clippy::unwrap_used, missing_docs)]

use std::hint::black_box;

use arm_dynamics::Dynamics;
use arm_kinematics::Robot;
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector4;

fn dynamics(c: &mut Criterion) {
    let d = Dynamics::new(&Robot::default_machine());
    let lengths = d.robot().home_lengths();
    let joints = d.robot().joint_angles(&lengths).unwrap();
    let rates = Vector4::new(0.05, -0.03, 0.08, -0.06);
    let accelerations = Vector4::new(0.2, -0.1, 0.3, 0.1);
    c.bench_function("gravity_torques g(q)", |b| {
        b.iter(|| d.gravity_torques(black_box(&joints)).unwrap())
    });
    c.bench_function("gravity_cylinder_forces F_ext = xi^T g(f(L))", |b| {
        b.iter(|| d.gravity_cylinder_forces(black_box(&lengths)).unwrap())
    });
    c.bench_function("mass_matrix D(q)", |b| {
        b.iter(|| d.mass_matrix(black_box(&joints)).unwrap())
    });
    c.bench_function("joint_torques D qdd + C qd + g", |b| {
        b.iter(|| {
            d.joint_torques(
                black_box(&joints),
                black_box(&rates),
                black_box(&accelerations),
            )
            .unwrap()
        })
    });
    c.bench_function("cylinder_space D~, C~, g~ (eq 3.55)", |b| {
        b.iter(|| {
            d.cylinder_space(black_box(&lengths), black_box(&rates))
                .unwrap()
        })
    });
}

criterion_group!(benches, dynamics);
criterion_main!(benches);
