//! The active-set QP solver against Clarabel (interior point) and against the KKT conditions.

mod common;

use ik_qp::{DenseQp, QpError};
use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;

const N: usize = 7;
const M: usize = 17;

/// A random strictly convex, feasible QP: H = B B^T + 0.1 I, rows random, b = A z0 + margin with
/// some margins zero (degenerate, active at z0) and some negative-free.
fn random_qp(
    entries: &[f64],
    margins: &[f64],
) -> (
    SMatrix<f64, N, N>,
    SVector<f64, N>,
    SMatrix<f64, M, N>,
    SVector<f64, M>,
) {
    let b_matrix = SMatrix::<f64, N, N>::from_fn(|r, c| entries[r * N + c]);
    let hessian = b_matrix * b_matrix.transpose() + SMatrix::<f64, N, N>::identity() * 0.1;
    let linear = SVector::<f64, N>::from_fn(|r, _| 5.0 * entries[N * N + r]);
    let matrix = SMatrix::<f64, M, N>::from_fn(|r, c| entries[N * N + N + r * N + c]);
    let point = SVector::<f64, N>::from_fn(|r, _| entries[N * N + N + M * N + r]);
    let bound = matrix * point + SVector::<f64, M>::from_fn(|r, _| margins[r].max(0.0));
    (hessian, linear, matrix, bound)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn matches_clarabel_and_satisfies_kkt(
        entries in proptest::collection::vec(-1.0f64..1.0, N * N + N + M * N + N),
        margins in proptest::collection::vec(-0.5f64..1.0, M),
    ) {
        let (hessian, linear, matrix, bound) = random_qp(&entries, &margins);
        let mut qp = DenseQp::<N, M>::new();
        *qp.hessian_mut() = hessian;
        *qp.linear_cost_mut() = linear;
        *qp.constraint_matrix_mut() = matrix;
        *qp.constraint_bound_mut() = bound;
        let z = *qp.solve().expect("feasible strictly convex QP");
        let multipliers = *qp.multipliers();

        // KKT: stationarity, primal feasibility, dual feasibility, complementarity.
        let stationarity = hessian * z + linear + matrix.transpose() * multipliers;
        let scale = 1.0 + linear.norm() + (hessian * z).norm();
        prop_assert!(stationarity.norm() < 1e-8 * scale, "stationarity {}", stationarity.norm());
        let residual = matrix * z - bound;
        for row in 0..M {
            prop_assert!(residual[row] < 1e-8 * (1.0 + bound[row].abs()), "row {} violated by {}", row, residual[row]);
            prop_assert!(multipliers[row] >= 0.0);
            prop_assert!((multipliers[row] * residual[row]).abs() < 1e-7 * scale);
        }

        // Same minimiser as the interior-point solver.
        let reference = common::clarabel_solve(&hessian, &linear, &matrix, &bound).expect("clarabel solves");
        let objective = |v: &SVector<f64, N>| 0.5 * v.dot(&(hessian * v)) + linear.dot(v);
        prop_assert!((objective(&z) - objective(&reference)).abs() < 1e-6 * (1.0 + objective(&z).abs()),
            "objective {} vs clarabel {}", objective(&z), objective(&reference));
        prop_assert!((z - reference).norm() < 1e-4 * (1.0 + z.norm()), "z {} vs clarabel {}", z, reference);
    }

    #[test]
    fn infeasible_pairs_are_detected(
        entries in proptest::collection::vec(-1.0f64..1.0, N * N + N + M * N + N),
        gap in 0.01f64..1.0,
    ) {
        let margins = vec![0.5; M];
        let (hessian, linear, mut matrix, mut bound) = random_qp(&entries, &margins);
        // Row 1 is the negation of row 0 with a bound that leaves a gap: a^T z <= b0 and
        // a^T z >= b0 + gap cannot both hold.
        let row0 = matrix.row(0).into_owned();
        matrix.set_row(1, &(-row0));
        bound[1] = -(bound[0] + gap);
        let mut qp = DenseQp::<N, M>::new();
        *qp.hessian_mut() = hessian;
        *qp.linear_cost_mut() = linear;
        *qp.constraint_matrix_mut() = matrix;
        *qp.constraint_bound_mut() = bound;
        let infeasible = matches!(qp.solve(), Err(QpError::Infeasible { .. }));
        prop_assert!(infeasible);
    }
}

#[test]
fn repeated_solves_reuse_the_structure() {
    // Box-constrained least squares, closed form by clamping: min |z - c|^2/2, -1 <= z <= 1.
    let mut qp = DenseQp::<3, 6>::new();
    *qp.hessian_mut() = SMatrix::identity();
    for i in 0..3 {
        qp.constraint_matrix_mut()[(i, i)] = 1.0;
        qp.constraint_matrix_mut()[(3 + i, i)] = -1.0;
    }
    qp.constraint_bound_mut().fill(1.0);
    for step in 0..50 {
        let centre = SVector::<f64, 3>::new(
            (step as f64 * 0.37).sin() * 2.0,
            (step as f64 * 0.11).cos() * 0.5,
            -1.5 + step as f64 * 0.06,
        );
        *qp.linear_cost_mut() = -centre;
        let z = *qp.solve().expect("box is feasible");
        for i in 0..3 {
            assert!((z[i] - centre[i].clamp(-1.0, 1.0)).abs() < 1e-12);
        }
    }
}
