//! One IK solve (4 cylinder velocities + 3 slacks, all 17 constraint rows) with the QP structure
//! built once and only its data updated per step; and one full controller step (FK + Jacobian of
//! the default machine, CLIK, QP, horizon of 10).
//!
//! Target: one IK solve under 30 us.

use arm_kinematics::Robot;
use criterion::{Criterion, criterion_group, criterion_main};
use ik_qp::{
    CylinderAreas, CylinderKinematics, HorizonMode, IkConfig, IkController, IkInput, IkQp,
};
use nalgebra::{Matrix3x4, Vector3, Vector4};
use std::hint::black_box;

/// A representative J_bar of a 4-5 m arm (rows x, z, pitch; columns cylinders 1-4).
fn jacobian() -> Matrix3x4<f64> {
    Matrix3x4::new(
        -6.1, -9.8, -3.9, -1.2, //
        11.4, 4.2, 2.7, 1.6, //
        2.9, 5.3, 6.8, 7.4,
    )
}

fn input(lengths: Vector4<f64>, pose: Vector3<f64>, task_velocity: Vector3<f64>) -> IkInput {
    IkInput {
        cylinder_jacobian: jacobian(),
        pose,
        lengths,
        cylinder_min: Vector4::new(1.0, 0.9, 0.7, 0.5),
        cylinder_max: Vector4::new(1.5, 1.4, 1.1, 0.8),
        task_velocity,
        desired_lengths: Vector4::new(1.25, 1.15, 0.9, 0.65),
    }
}

fn bench(c: &mut Criterion) {
    let config = IkConfig::default();
    let mut qp = IkQp::new(&config).expect("valid default config");
    let free = input(
        Vector4::new(1.26, 1.14, 0.92, 0.64),
        Vector3::new(3.0, 1.0, 0.2),
        Vector3::new(0.1, -0.05, 0.0),
    );
    c.bench_function("ik_qp/solve/free", |b| {
        b.iter(|| *qp.solve(black_box(&free)).expect("solves"))
    });
    // Cylinder 2 at its stop, the tool at the cartesian x maximum, a command past both and past
    // the velocity limits: several bounds active and a cartesian row relaxed.
    let mut limited = input(
        Vector4::new(1.26, 1.4, 0.92, 0.64),
        Vector3::new(config.limits.cartesian_max[0], 1.0, 0.2),
        Vector3::new(0.8, 0.7, -0.6),
    );
    limited.desired_lengths = Vector4::new(1.0, 0.9, 1.1, 0.8);
    let solution = *qp.solve(&limited).expect("solves");
    assert!(solution.report.any_active());
    c.bench_function("ik_qp/solve/limited", |b| {
        b.iter(|| *qp.solve(black_box(&limited)).expect("solves"))
    });
}

/// A full controller step on the default machine: forward kinematics and J_bar at the measured
/// lengths, CLIK, the QP, the horizon of 10 (integrated, or re-solved with 9 more kinematics
/// evaluations and QPs).
fn bench_controller(c: &mut Criterion) {
    let robot = Robot::default_machine();
    let start = robot.home_lengths();
    let areas = CylinderAreas::new(Vector4::repeat(1.963e-3), Vector4::repeat(1.348e-3))
        .expect("valid areas");
    c.bench_function("ik_qp/default_machine/evaluate", |b| {
        b.iter(|| robot.pose_and_jacobian(black_box(&start)).expect("valid"))
    });
    for (name, horizon_mode) in [
        ("integrate", HorizonMode::Integrate),
        ("resolve", HorizonMode::Resolve),
    ] {
        let config = IkConfig {
            horizon_mode,
            ..IkConfig::default()
        };
        let mut controller =
            IkController::new(config, areas, &robot, &start).expect("valid controller");
        let command = Vector3::new(0.1, 0.05, 0.0);
        c.bench_function(&format!("ik_qp/default_machine/step_{name}"), |b| {
            b.iter(|| {
                let step = controller
                    .step(&robot, black_box(&command), &start)
                    .expect("valid");
                step.cylinder_velocity
            })
        });
    }
}

criterion_group!(benches, bench, bench_controller);
criterion_main!(benches);
