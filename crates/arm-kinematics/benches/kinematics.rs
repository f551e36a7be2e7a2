//! Speed of the maps that run several times per control step. Target: forward kinematics
//! + J + xi + J_bar for one configuration under 2 microseconds.

// A failed unwrap in a benchmark setup is a broken benchmark.
#![allow(clippy::unwrap_used, missing_docs)]

use std::hint::black_box;

use arm_kinematics::Robot;
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector4;

fn kinematics(c: &mut Criterion) {
    let robot = Robot::default_machine();
    let lengths = robot.home_lengths();
    let joints = robot.joint_angles(&lengths).unwrap();
    let rates = Vector4::new(0.05, -0.03, 0.08, -0.06);
    c.bench_function("evaluate (q, pose, xi, J, J_bar)", |b| {
        b.iter(|| robot.evaluate(black_box(&lengths)).unwrap())
    });
    c.bench_function("joint_angles q = f(L)", |b| {
        b.iter(|| robot.joint_angles(black_box(&lengths)).unwrap())
    });
    c.bench_function("cylinder_lengths L = f^-1(q)", |b| {
        b.iter(|| robot.cylinder_lengths(black_box(&joints)).unwrap())
    });
    c.bench_function("xi_rate d(xi)/dt", |b| {
        b.iter(|| {
            robot
                .xi_rate(black_box(&lengths), black_box(&rates))
                .unwrap()
        })
    });
}

criterion_group!(benches, kinematics);
criterion_main!(benches);
