//! A rigid mechanical load carried by the piston rods, described by its mass matrix in
//! piston coordinates.
//!
//! A load whose kinetic energy is `T = 1/2 v^T M_load v` (v the N piston velocities, `M_load`
//! symmetric positive semidefinite, N x N, in kg) couples the pistons: eq 3.2 of every
//! cylinder becomes one linear system for all the accelerations,
//!
//! ```text
//! (diag(m_p) + M_load) dv/dt = F_hyd - F_frict - F_drag - F_ext + F_stop,
//! ```
//!
//! with F_hyd = P_C1 A_C1 - P_C2 A_C2, F_frict = F_c tanh(k_tanh v_c), F_drag = c_v v_c and the
//! end-stop force F_stop (positive pushes towards extension) of each cylinder. Velocity-dependent
//! and conservative forces of the load (its Coriolis, centrifugal and gravity terms) are not part
//! of `M_load`: they go into F_ext. `M_load = 0` is eq 3.2 exactly (the no-load path, which
//! this crate computes without any coupling).
//!
//! The matrix is an input held over a control interval, like the external forces
//! ([`crate::Simulator::set_load_mass`]); it is stored column-major (the layout of nalgebra
//! matrices, and since the matrix is symmetric, row-major is the same).
//!
//! The small dense Cholesky factorisation here (N is a handful) works in caller-provided
//! buffers, so the right-hand side and the Jacobian allocate nothing.

use crate::error::{Error, Result};

/// Largest accepted asymmetry of a load mass matrix, relative to the largest diagonal entry of
/// `diag(m_p) + M_load`: `|M_ij - M_ji| <= 1e-9 max_k (m_p,k + M_kk)`. A matrix assembled as
/// `xi^T D xi` in floating point is symmetric to about 1e-15 of that; only the lower triangle is
/// used.
pub const LOAD_MASS_SYMMETRY_TOLERANCE: f64 = 1.0e-9;

/// Smallest accepted Cholesky pivot of `diag(m_p) + M_load`, relative to the diagonal entry it
/// belongs to (a condition number up to about 1e12 is accepted).
pub const LOAD_MASS_PIVOT_TOLERANCE: f64 = 1.0e-12;

/// Writes `diag(masses) + load` into `total` (column-major `n x n`, lower triangle from the
/// lower triangle of `load`; the upper triangle is not written).
pub(crate) fn total_mass(load: &[f64], mass: impl Fn(usize) -> f64, n: usize, total: &mut [f64]) {
    for col in 0..n {
        for row in col..n {
            total[col * n + row] = load[col * n + row];
        }
        total[col * n + col] += mass(col);
    }
}

/// Cholesky factorisation `A = L L^T` in place of the lower triangle of the column-major
/// `n x n` matrix `a` (the upper triangle is neither read nor written). On failure returns the
/// index of the first pivot that is not positive relative to its diagonal entry
/// ([`LOAD_MASS_PIVOT_TOLERANCE`]) and the pivot's value [kg].
pub(crate) fn cholesky(a: &mut [f64], n: usize) -> std::result::Result<(), (usize, f64)> {
    for j in 0..n {
        let diagonal = a[j * n + j];
        let mut pivot = diagonal;
        for k in 0..j {
            pivot -= a[k * n + j] * a[k * n + j];
        }
        let positive = pivot.is_finite() && pivot > LOAD_MASS_PIVOT_TOLERANCE * diagonal.abs();
        if !positive {
            return Err((j, pivot));
        }
        let root = pivot.sqrt();
        a[j * n + j] = root;
        for i in (j + 1)..n {
            let mut s = a[j * n + i];
            for k in 0..j {
                s -= a[k * n + i] * a[k * n + j];
            }
            a[j * n + i] = s / root;
        }
    }
    Ok(())
}

/// Solves `L L^T y = b` in place with the factor of [`cholesky`].
pub(crate) fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    // forward: L z = b
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    // backward: L^T y = z
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in (i + 1)..n {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

/// Checks the shape of a load mass matrix for `n` cylinders without allocating: `n * n`
/// entries (or none: no load), all finite, and symmetric within
/// [`LOAD_MASS_SYMMETRY_TOLERANCE`] of `scale` [kg]. Errors name the entry
/// (`load_mass[(row, col)]`) and the value.
pub(crate) fn check_load_shape(load: &[f64], n: usize, scale: f64) -> Result<()> {
    if load.is_empty() {
        return Ok(());
    }
    if load.len() != n * n {
        return Err(Error::InvalidInput {
            field: "load_mass".into(),
            value: load.len() as f64,
            reason: "length must be 0 (no load) or actuators^2 (column-major N x N)",
        });
    }
    if let Some((k, v)) = load.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(Error::InvalidInput {
            field: format!("load_mass[({}, {})]", k % n, k / n),
            value: *v,
            reason: "must be finite",
        });
    }
    for col in 0..n {
        for row in (col + 1)..n {
            let (lower, upper) = (load[col * n + row], load[row * n + col]);
            if (lower - upper).abs() > LOAD_MASS_SYMMETRY_TOLERANCE * scale {
                return Err(Error::InvalidInput {
                    field: format!("load_mass[({col}, {row})]"),
                    value: upper,
                    reason: "must equal its transpose entry load_mass[(row, col)] (the mass matrix is symmetric)",
                });
            }
        }
    }
    Ok(())
}

/// Checks a load mass matrix for `n` cylinders with piston masses `mass(i)` without
/// allocating: the shape of [`check_load_shape`] (symmetry relative to the largest diagonal
/// entry of `diag(m_p) + M_load`), and `diag(m_p) + M_load` positive definite. `work` needs
/// `n * n` entries and is overwritten.
pub(crate) fn check_load_mass(
    load: &[f64],
    mass: impl Fn(usize) -> f64,
    n: usize,
    work: &mut [f64],
) -> Result<()> {
    if load.is_empty() {
        return Ok(());
    }
    let scale = if load.len() == n * n {
        (0..n)
            .map(|i| (mass(i) + load[i * n + i]).abs())
            .fold(0.0f64, f64::max)
    } else {
        0.0
    };
    check_load_shape(load, n, scale)?;
    total_mass(load, &mass, n, work);
    cholesky(work, n).map_err(|(k, pivot)| Error::InvalidInput {
        field: format!("load_mass (pivot {k} of diag(piston_mass) + load_mass)"),
        value: pivot,
        reason: "diag(piston_mass) + load_mass must be positive definite",
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        /// The factorisation and the solve agree with nalgebra's Cholesky on random SPD
        /// matrices of the sizes in use.
        #[test]
        fn cholesky_solves_like_nalgebra(
            n in 1usize..6,
            entries in prop::collection::vec(-1.0f64..1.0, 36),
            rhs in prop::collection::vec(-1e4f64..1e4, 6),
            spread in 0.0f64..6.0,
        ) {
            let b = DMatrix::from_fn(n, n, |i, j| entries[i * 6 + j] * 10f64.powf(spread * i as f64 / 6.0));
            let a = &b * b.transpose() + DMatrix::identity(n, n);
            let mut factor = a.as_slice().to_vec();
            cholesky(&mut factor, n).expect("positive definite");
            let mut x = rhs[..n].to_vec();
            cholesky_solve(&factor, n, &mut x);
            let reference = a.clone().cholesky().expect("spd").solve(&nalgebra::DVector::from_column_slice(&rhs[..n]));
            let scale = reference.amax().max(1e-300);
            for i in 0..n {
                prop_assert!((x[i] - reference[i]).abs() <= 1e-9 * scale, "{i}: {} vs {}", x[i], reference[i]);
            }
        }
    }

    #[test]
    fn load_checks_name_the_entry() {
        let mut work = [0.0; 4];
        let masses = |_| 10.0;
        check_load_mass(&[], masses, 2, &mut work).expect("no load");
        check_load_mass(&[1e3, 2e2, 2e2, 5e2], masses, 2, &mut work).expect("spd");
        let e = check_load_mass(&[1.0, 2.0, 3.0], masses, 2, &mut work).expect_err("length");
        assert!(e.to_string().contains("load_mass"), "{e}");
        let e = check_load_mass(&[1.0, 2.0, f64::NAN, 3.0], masses, 2, &mut work).expect_err("nan");
        assert!(e.to_string().contains("load_mass[(0, 1)]"), "{e}");
        let e = check_load_mass(&[1e3, 2e2, 2.1e2, 5e2], masses, 2, &mut work).expect_err("asym");
        assert!(
            e.to_string().contains("load_mass[(0, 1)]") && e.to_string().contains("210"),
            "{e}"
        );
        // within the tolerance: accepted
        check_load_mass(&[1e3, 2e2, 2e2 + 1e-9, 5e2], masses, 2, &mut work).expect("rounding");
        // indefinite: the masses cannot make it positive definite
        let e = check_load_mass(&[1e3, 2e3, 2e3, 1e3], masses, 2, &mut work).expect_err("indef");
        assert!(e.to_string().contains("positive definite"), "{e}");
        // a slightly negative load entry that the piston mass still covers is accepted
        check_load_mass(&[-5.0, 0.0, 0.0, 0.0], masses, 2, &mut work).expect("m_p covers it");
        let e = check_load_mass(&[-10.0, 0.0, 0.0, 0.0], masses, 2, &mut work).expect_err("zero");
        assert!(e.to_string().contains("pivot 0"), "{e}");
    }
}
