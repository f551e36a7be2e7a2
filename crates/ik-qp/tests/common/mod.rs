//! Test helpers: an analytic planar arm (independent of `arm-kinematics`), random Jacobians and a
//! Clarabel reference solver.
#![allow(dead_code)]

use ik_qp::{CylinderKinematics, Error};
use nalgebra::{Matrix3x4, SMatrix, SVector, Vector3, Vector4};

/// A planar 4R chain whose joint angles are affine in the cylinder lengths,
/// `q_i = offset_i + (L_i - L_mid_i) / lever_i`. Pose: x = sum a_i cos(theta_i),
/// z = -sum a_i sin(theta_i), pitch = theta_4, theta_i = q_1 + ... + q_i: joint axes along +y, a
/// positive angle turns a link downward, as in `arm-kinematics`. The Jacobian is written
/// out by hand (not by finite differences) and checked against them in the tests.
#[derive(Debug, Clone)]
pub struct PlanarArm {
    pub links: [f64; 4],
    pub offsets: [f64; 4],
    pub levers: [f64; 4],
    pub min: Vector4<f64>,
    pub max: Vector4<f64>,
}

impl PlanarArm {
    /// A DXR-like arm: 2.0 + 1.6 + 0.8 + 0.4 m links, cylinder strokes of 0.4-0.5 m.
    pub fn demo() -> Self {
        Self {
            links: [2.0, 1.6, 0.8, 0.4],
            offsets: [-0.6, 1.2, 0.6, 0.3],
            levers: [0.25, 0.25, 0.2, 0.15],
            min: Vector4::new(1.0, 0.9, 0.7, 0.5),
            max: Vector4::new(1.5, 1.4, 1.1, 0.8),
        }
    }

    pub fn middle(&self) -> Vector4<f64> {
        (self.min + self.max) * 0.5
    }

    pub fn joints(&self, lengths: &Vector4<f64>) -> Vector4<f64> {
        let mid = self.middle();
        Vector4::from_fn(|i, _| self.offsets[i] + (lengths[i] - mid[i]) / self.levers[i])
    }

    pub fn pose(&self, lengths: &Vector4<f64>) -> Vector3<f64> {
        let q = self.joints(lengths);
        let mut theta = 0.0;
        let mut pose = Vector3::zeros();
        for i in 0..4 {
            theta += q[i];
            pose[0] += self.links[i] * theta.cos();
            pose[1] -= self.links[i] * theta.sin();
        }
        pose[2] = theta;
        pose
    }

    pub fn jacobian(&self, lengths: &Vector4<f64>) -> Matrix3x4<f64> {
        let q = self.joints(lengths);
        let mut thetas = [0.0; 4];
        let mut theta = 0.0;
        for i in 0..4 {
            theta += q[i];
            thetas[i] = theta;
        }
        let mut jacobian = Matrix3x4::zeros();
        for column in 0..4 {
            for (link, theta) in thetas.iter().enumerate().skip(column) {
                jacobian[(0, column)] -= self.links[link] * theta.sin();
                jacobian[(1, column)] -= self.links[link] * theta.cos();
            }
            jacobian[(2, column)] = 1.0;
            for row in 0..3 {
                jacobian[(row, column)] /= self.levers[column];
            }
        }
        jacobian
    }
}

impl CylinderKinematics for PlanarArm {
    fn cylinder_min(&self) -> Vector4<f64> {
        self.min
    }
    fn cylinder_max(&self) -> Vector4<f64> {
        self.max
    }
    fn pose_and_jacobian(
        &self,
        lengths: &Vector4<f64>,
    ) -> Result<(Vector3<f64>, Matrix3x4<f64>), Error> {
        Ok((self.pose(lengths), self.jacobian(lengths)))
    }
}

/// A 3x4 matrix with the given singular values and random orthonormal singular vectors
/// (from `seed` numbers in [-1, 1]).
pub fn matrix_with_singular_values(singular: [f64; 3], seeds: &[f64]) -> Matrix3x4<f64> {
    let a = nalgebra::Matrix3::from_fn(|r, c| seeds[3 * r + c]);
    let b = nalgebra::Matrix4::from_fn(|r, c| seeds[9 + 4 * r + c]);
    let u = a.qr().q();
    let v = b.qr().q();
    let mut sigma = Matrix3x4::zeros();
    for i in 0..3 {
        sigma[(i, i)] = singular[i];
    }
    u * sigma * v.transpose()
}

/// Solve `min 1/2 z^T H z + f^T z, A z <= b` with Clarabel (interior point) as independent truth.
pub fn clarabel_solve<const N: usize, const M: usize>(
    hessian: &SMatrix<f64, N, N>,
    linear: &SVector<f64, N>,
    matrix: &SMatrix<f64, M, N>,
    bound: &SVector<f64, M>,
) -> Option<SVector<f64, N>> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
    };
    let dense_h: Vec<Vec<f64>> = (0..N)
        .map(|r| (0..N).map(|c| hessian[(r, c)]).collect())
        .collect();
    let dense_a: Vec<Vec<f64>> = (0..M)
        .map(|r| (0..N).map(|c| matrix[(r, c)]).collect())
        .collect();
    let p = CscMatrix::from(&dense_h).to_triu();
    let a = CscMatrix::from(&dense_a);
    let q: Vec<f64> = linear.iter().copied().collect();
    let b: Vec<f64> = bound.iter().copied().collect();
    let cones = [NonnegativeConeT(M)];
    // Tight tolerances first; on a degenerate problem (many constraints active at once, the
    // random point on several boundaries) Clarabel may stall there, and 1e-9 is still far
    // tighter than the comparisons need.
    for tolerance in [1e-12, 1e-9] {
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .tol_gap_abs(tolerance)
            .tol_gap_rel(tolerance)
            .tol_feas(tolerance)
            .build()
            .ok()?;
        let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).ok()?;
        solver.solve();
        if matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) {
            return Some(SVector::from_iterator(solver.solution.x.iter().copied()));
        }
    }
    None
}
