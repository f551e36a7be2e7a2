//! Whether faer pays for the active set's Cholesky factorisation. On a step whose stage models changed, the active set
//! refactorises the condensed Hessian: for the thesis problem 40 x 40 (4 inputs, N = 10; also
//! measured at N = 20 and 30, beyond the 64 variables where the supports' version applies),
//! stage-major, and block sparse, because each input moves only its own cylinder (variables
//! `4 k + i` and `4 l + j` couple only if `i == j`). Compared side by side in one run, each
//! with its buffers allocated once:
//!
//! - `own_supports`: `kernels::cholesky_by_supports`, the one the active set uses (skips the
//!   products of rows with disjoint supports, bit for bit the dense factor);
//! - `own_dense`: `kernels::cholesky`, the dense left-looking factorisation the active set
//!   takes beyond 64 variables (column updates skipped where the multiplier is zero);
//! - `faer`: `faer::linalg::cholesky::llt::factor::cholesky_in_place`, scratch from a
//!   `MemBuffer` (beyond its recursion threshold of 64 it still allocates inside, about 490
//!   allocations per factorisation at 80 variables, measured with the allocation test's
//!   counter);
//! - `nalgebra`: `nalgebra::Cholesky` (allocates its copy; for reference).
//!
//! The matrix has the condensed Hessian's form for a first-order cylinder per input: a
//! length weight on the integrated flow (`Gamma' Q Gamma`), the input weight and the move
//! suppression's tridiagonal. The header prints the largest difference between the factors.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor;
use faer::{Mat, MatRef, Par};
use mpc_core::kernels;
use nalgebra::DMatrix;

const INPUTS: usize = 4;

/// A condensed-Hessian-like SPD matrix, stage-major over four decoupled inputs, for a
/// horizon of `horizon` stages.
fn hessian(horizon: usize) -> DMatrix<f64> {
    let size = INPUTS * horizon;
    DMatrix::from_fn(size, size, |r, c| {
        let (k, i) = (r / INPUTS, r % INPUTS);
        let (l, j) = (c / INPUTS, c % INPUTS);
        if i != j {
            return 0.0;
        }
        // Gamma' Q Gamma of an integrator with a lagging flow: the length at stage t sees
        // the input of stage k by 1 - 0.2^(t - k + 1)
        let w = 1.0 + 0.3 * i as f64;
        let gamma = |t: usize, k: usize| 1.0 - 0.2_f64.powi((t - k + 1) as i32);
        let mut v: f64 = (k.max(l)..horizon)
            .map(|t| w * gamma(t, k) * gamma(t, l))
            .sum();
        // the input weight and the move suppression's (u_k - u_{k-1})^2
        if k == l {
            v += 1.0 + 2.0 * 3.0;
        } else if k.abs_diff(l) == 1 {
            v -= 3.0;
        }
        v
    })
}

/// `h` copied into `l` and factorised there by faer (`false`: not positive definite).
fn faer_cholesky(h: &DMatrix<f64>, l: &mut Mat<f64>, buffer: &mut MemBuffer) -> bool {
    let size = h.nrows();
    l.as_mut()
        .copy_from(MatRef::from_column_major_slice(h.as_slice(), size, size));
    factor::cholesky_in_place(
        l.as_mut(),
        Default::default(),
        Par::Seq,
        MemStack::new(buffer),
        Default::default(),
    )
    .is_ok()
}

fn benches(c: &mut Criterion) {
    let mut group = c.benchmark_group("factorisations");
    for horizon in [10, 20, 30] {
        bench_horizon(&mut group, horizon);
    }
    group.finish();
}

/// The four (three beyond 64 variables, where the active set takes the dense factorisation)
/// factorisations of the Hessian for `horizon` stages.
fn bench_horizon(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    horizon: usize,
) {
    let h = hessian(horizon);
    let size = h.nrows();
    let mut own = h.clone();
    let mut bits = vec![0_u64; size];
    let mut dense = h.clone();
    let mut faer_l = Mat::<f64>::zeros(size, size);
    let mut buffer = MemBuffer::new(factor::cholesky_in_place_scratch::<f64>(
        size,
        Par::Seq,
        Default::default(),
    ));
    // one factorisation each, compared
    own.copy_from(&h);
    let supports = size <= 64;
    if supports {
        assert!(kernels::cholesky_by_supports(&mut own, &mut bits).is_ok());
    } else {
        assert!(kernels::cholesky(&mut own).is_ok());
    }
    dense.copy_from(&h);
    assert!(kernels::cholesky(&mut dense).is_ok());
    assert!(
        faer_cholesky(&h, &mut faer_l, &mut buffer),
        "positive definite"
    );
    let na = h.clone().cholesky().expect("positive definite");
    let mut worst: f64 = 0.0;
    let mut differs_from_dense = 0;
    for col in 0..size {
        for row in col..size {
            let v = own[(row, col)];
            differs_from_dense += usize::from(v.to_bits() != dense[(row, col)].to_bits());
            worst = worst
                .max((v - faer_l[(row, col)]).abs())
                .max((v - na.l()[(row, col)]).abs());
        }
    }
    let supports_note = if supports {
        format!("; the supports' factor differs from the dense one in {differs_from_dense} entries")
    } else {
        String::new()
    };
    println!(
        "factorisations: a {size} x {size} condensed Hessian ({INPUTS} decoupled inputs x N = \
         {horizon}); largest difference between the factors {worst:.1e}{supports_note}"
    );
    if supports {
        group.bench_function(format!("own_supports_chol_{size}"), |b| {
            b.iter(|| {
                own.copy_from(black_box(&h));
                black_box(kernels::cholesky_by_supports(&mut own, &mut bits))
            })
        });
    }
    group.bench_function(format!("own_dense_chol_{size}"), |b| {
        b.iter(|| {
            dense.copy_from(black_box(&h));
            black_box(kernels::cholesky(&mut dense))
        })
    });
    group.bench_function(format!("faer_chol_{size}"), |b| {
        b.iter(|| black_box(faer_cholesky(black_box(&h), &mut faer_l, &mut buffer)))
    });
    group.bench_function(format!("nalgebra_chol_{size}"), |b| {
        b.iter(|| black_box(black_box(&h).clone().cholesky().is_some()))
    });
}

criterion_group!(group, benches);
criterion_main!(group);
