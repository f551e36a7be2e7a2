//! Whether faer pays for the plant's dense linear algebra (used where it
//! measurably pays, or the reason why not stated). With a rigid load on the rods the iteration matrix
//! `I - h gamma J` of ROS34PW2 is a dense 22 x 22 matrix, factorised once per step size and
//! solved four times per step: that is what the integrator's own partial-pivoting LU
//! (`hydro_model::kernels`) does on every rigid-load step. Compared side by side in one run, on
//! the plant's own matrix (four cylinders, an arm-like load, at rest, scaled as the integrator
//! scales it, h = 1 ms), each with its buffers allocated once:
//!
//! - `own`: `kernels::lu_factor` and four `kernels::lu_solve`;
//! - `faer`: `faer::linalg::lu::partial_pivoting` (`lu_in_place`, four `solve_in_place` of one
//!   column each, as the stages come one after the other), scratch from a `MemBuffer`;
//! - `nalgebra`: `nalgebra::LU` (allocates its copy; for reference).
//!
//! The header prints the largest difference between the three solutions.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::lu::partial_pivoting::{factor, solve};
use faer::{Mat, MatRef, Par};
use hydro_model::{HydraulicModel, Inputs, kernels, model::Scratch};

#[path = "../tests/common/arm_like.rs"]
mod arm_like;

/// gamma of ROS34PW2.
const GAMMA: f64 = 4.358_665_215_084_59e-1;

/// The scaled iteration matrix (column-major) of the four-cylinder plant with an arm-like
/// rigid load, at rest, for h = 1 ms.
fn iteration_matrix() -> (Vec<f64>, usize) {
    let params = arm_like::four_cylinders();
    let model = HydraulicModel::new(params).expect("valid parameters");
    let n = model.state_len();
    let forces = [40e3, 15e3, -2e3, 3e3];
    let mut x = vec![0.0; n];
    model
        .rest_state(&[0.3, 0.25, 0.2, 0.15], &forces, &mut x)
        .expect("rest state");
    let mut inputs = Inputs::zeros(4);
    inputs.external_forces.copy_from_slice(&forces);
    inputs.valve_commands = vec![3e-5, -2e-5, 1e-5, 2e-5];
    inputs.load_mass = arm_like::arm_like_load().to_vec();
    let mut jac = vec![0.0; n * n];
    model.jacobian(&x, &inputs, &mut jac, &mut Scratch::new(4));
    let mut scales = vec![0.0; n];
    model.state_scales(&mut scales);
    let h = 1e-3;
    let mut w = vec![0.0; n * n];
    for c in 0..n {
        for r in 0..n {
            w[c * n + r] = -h * GAMMA * jac[c * n + r] * scales[c] / scales[r];
        }
        w[c * n + c] += 1.0;
    }
    (w, n)
}

/// Four right-hand sides, as the four stages of a step bring them.
fn right_hand_sides(n: usize) -> [Vec<f64>; 4] {
    std::array::from_fn(|s| (0..n).map(|i| ((i + 7 * s) as f64 * 0.37).sin()).collect())
}

struct Own {
    lu: Vec<f64>,
    pivots: Vec<usize>,
    x: [Vec<f64>; 4],
}

impl Own {
    fn step(&mut self, w: &[f64], n: usize, rhs: &[Vec<f64>; 4]) -> f64 {
        self.lu.copy_from_slice(w);
        assert!(kernels::lu_factor(&mut self.lu, &mut self.pivots, n));
        for (x, b) in self.x.iter_mut().zip(rhs) {
            x.copy_from_slice(b);
            kernels::lu_solve(&self.lu, &self.pivots, n, x);
        }
        self.x[3][0]
    }
}

struct Faer {
    lu: Mat<f64>,
    perm: Vec<usize>,
    perm_inv: Vec<usize>,
    stack: MemBuffer,
    x: [Mat<f64>; 4],
}

impl Faer {
    fn new(n: usize) -> Self {
        let req = factor::lu_in_place_scratch::<usize, f64>(n, n, Par::Seq, Default::default())
            .or(solve::solve_in_place_scratch::<usize, f64>(n, 1, Par::Seq));
        Self {
            lu: Mat::zeros(n, n),
            perm: vec![0; n],
            perm_inv: vec![0; n],
            stack: MemBuffer::new(req),
            x: std::array::from_fn(|_| Mat::zeros(n, 1)),
        }
    }

    fn step(&mut self, w: &[f64], n: usize, rhs: &[Vec<f64>; 4]) -> f64 {
        self.lu
            .as_mut()
            .copy_from(MatRef::from_column_major_slice(w, n, n));
        let stack = MemStack::new(&mut self.stack);
        let (_, perm) = factor::lu_in_place(
            self.lu.as_mut(),
            &mut self.perm,
            &mut self.perm_inv,
            Par::Seq,
            stack,
            Default::default(),
        );
        for (x, b) in self.x.iter_mut().zip(rhs) {
            x.as_mut()
                .copy_from(MatRef::from_column_major_slice(b, n, 1));
            solve::solve_in_place(
                self.lu.as_ref(),
                self.lu.as_ref(),
                perm,
                x.as_mut(),
                Par::Seq,
                MemStack::new(&mut self.stack),
            );
        }
        self.x[3][(0, 0)]
    }
}

fn nalgebra_step(w: &[f64], n: usize, rhs: &[Vec<f64>; 4], x: &mut [Vec<f64>; 4]) -> f64 {
    let lu = nalgebra::DMatrix::from_column_slice(n, n, w).lu();
    for (x, b) in x.iter_mut().zip(rhs) {
        let mut v = nalgebra::DVector::from_column_slice(b);
        assert!(lu.solve_mut(&mut v));
        x.copy_from_slice(v.as_slice());
    }
    x[3][0]
}

fn benches(c: &mut Criterion) {
    let (w, n) = iteration_matrix();
    let rhs = right_hand_sides(n);
    let mut own = Own {
        lu: vec![0.0; n * n],
        pivots: vec![0; n],
        x: std::array::from_fn(|_| vec![0.0; n]),
    };
    let mut faer = Faer::new(n);
    let mut na = std::array::from_fn(|_| vec![0.0; n]);
    own.step(&w, n, &rhs);
    faer.step(&w, n, &rhs);
    nalgebra_step(&w, n, &rhs, &mut na);
    let mut worst: f64 = 0.0;
    for s in 0..4 {
        for i in 0..n {
            let scale = 1.0 + own.x[s][i].abs();
            worst = worst
                .max((own.x[s][i] - faer.x[s][(i, 0)]).abs() / scale)
                .max((own.x[s][i] - na[s][i]).abs() / scale);
        }
    }
    println!(
        "factorisations: the plant's {n} x {n} rigid-load iteration matrix, one LU and four solves \
         per iteration; largest relative difference between the three solutions {worst:.1e}"
    );
    let mut group = c.benchmark_group("factorisations");
    group.bench_function("own_lu_22", |b| {
        b.iter(|| black_box(own.step(black_box(&w), n, &rhs)))
    });
    group.bench_function("faer_lu_22", |b| {
        b.iter(|| black_box(faer.step(black_box(&w), n, &rhs)))
    });
    group.bench_function("nalgebra_lu_22", |b| {
        b.iter(|| black_box(nalgebra_step(black_box(&w), n, &rhs, &mut na)))
    });
    group.finish();
}

criterion_group!(group, benches);
criterion_main!(group);
