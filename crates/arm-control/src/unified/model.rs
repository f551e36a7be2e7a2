//! The prediction model of the unified MPC: the first-order cylinder model of eq 3.26 (area
//! scheduled on the flow direction, eq 3.24, discretised exactly by eq 2.65) augmented with the
//! tool pose linearised at one point of the horizon, and a constant state that carries the
//! affine terms (the linearisation's offset and the estimated flow disturbance).
//!
//! State layout ([`NX`] = 12): `L_1..4` \[m\], `Q_1..4` \[m^3/s\], the tool pose `y = (x, z,
//! pitch)` \[m, m, rad\], and `1`. For the transition from stage k to k + 1, with the cylinder
//! model `(A_d, B_d)` of the flow pattern expected over that interval and the forward kinematics
//! linearised at `L_bar` (pose `y_bar`, Jacobian `J_bar`, eq 3.48):
//!
//! ```text
//! [L; Q]_{k+1} = A_d [L; Q]_k + B_d u_k + [h w / A_c; 0] 1
//! y_{k+1}      = J_bar L_{k+1} + (y_bar - J_bar L_bar) 1
//! 1_{k+1}      = 1_k
//! ```
//!
//! so `y_{k+1}` is the first-order Taylor expansion of FK(L_{k+1}) at `L_bar`. The pose states
//! at stage k do not enter any transition: they only carry the cost and the cartesian box.

use ik_qp::CylinderKinematics;
use mpc_core::nalgebra::DMatrix;
use nalgebra::{Matrix3x4, Vector3, Vector4};

use crate::error::Result;
use crate::machine::{MachineModel, N};
use crate::mpc_setup::ScheduledModels;

/// Number of states of the unified model.
pub const NX: usize = 2 * N + 4;
/// Index of the first pose state (x); z and pitch follow.
pub const POSE: usize = 2 * N;
/// Index of the constant state.
pub const ONE: usize = 2 * N + 3;

/// The forward kinematics at one point: the pose and `J_bar = d pose / d L`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linearisation {
    /// The lengths it was taken at \[m\].
    pub lengths: Vector4<f64>,
    /// FK(lengths) \[m, m, rad\].
    pub pose: Vector3<f64>,
    /// d pose / d lengths.
    pub jacobian: Matrix3x4<f64>,
}

impl Linearisation {
    /// The linearisation of `kinematics` at `lengths`.
    ///
    /// # Errors
    /// The kinematics' error (lengths outside the linkage's domain).
    pub fn at<K: CylinderKinematics>(kinematics: &K, lengths: &Vector4<f64>) -> Result<Self> {
        let (pose, jacobian) = kinematics.pose_and_jacobian(lengths)?;
        Ok(Self {
            lengths: *lengths,
            pose,
            jacobian,
        })
    }
}

/// The discrete cylinder models for every pattern of flow signs and the stage builder.
#[derive(Debug, Clone)]
pub struct TaskModel {
    models: ScheduledModels,
    /// A_c for each pattern and cylinder \[m^2\].
    area: Vec<Vector4<f64>>,
    h: f64,
}

impl TaskModel {
    /// The 16 discretised models of `machine` at control interval `h` \[s\].
    ///
    /// # Errors
    /// A model that cannot be discretised.
    pub fn new(machine: &MachineModel, h: f64) -> Result<Self> {
        let models = ScheduledModels::new(machine, h)?;
        let area = (0..(1usize << N))
            .map(|pattern| {
                Vector4::from_fn(|i, _| {
                    let m = &machine.models[i];
                    if pattern & (1 << i) != 0 {
                        m.cap_area * m.area_ratio
                    } else {
                        m.cap_area
                    }
                })
            })
            .collect();
        Ok(Self { models, area, h })
    }

    /// The pattern of flow signs (bit i set: cylinder i retracts).
    pub fn pattern(flows: &Vector4<f64>) -> usize {
        ScheduledModels::pattern(flows)
    }

    /// The piston areas A_c of a pattern \[m^2\].
    pub fn areas(&self, pattern: usize) -> &Vector4<f64> {
        &self.area[pattern]
    }

    /// The cylinder lengths one interval after `(lengths, flows)` under the flow reference `u`
    /// and the flow disturbance `w`, with the model of `pattern`.
    pub fn predict_lengths(
        &self,
        pattern: usize,
        lengths: &Vector4<f64>,
        flows: &Vector4<f64>,
        u: &[f64; N],
        w: &Vector4<f64>,
    ) -> Vector4<f64> {
        let (a, b, area) = (
            &self.models.a[pattern],
            &self.models.b[pattern],
            &self.area[pattern],
        );
        Vector4::from_fn(|i, _| {
            let mut next = self.h * w[i] / area[i];
            for j in 0..N {
                next += a[(i, j)] * lengths[j] + a[(i, N + j)] * flows[j] + b[(i, j)] * u[j];
            }
            next
        })
    }

    /// The valve flows one interval after `flows` under the flow reference `u` (the valve's lag
    /// of eq 3.26, the same for every pattern) \[m^3/s\].
    pub fn predict_flows(&self, flows: &Vector4<f64>, u: &[f64; N]) -> Vector4<f64> {
        let (a, b) = (&self.models.a[0], &self.models.b[0]);
        Vector4::from_fn(|i, _| {
            (0..N)
                .map(|j| a[(N + i, N + j)] * flows[j] + b[(N + i, j)] * u[j])
                .sum()
        })
    }

    /// Writes the transition of one stage into `a` (`NX x NX`) and `b` (`NX x N`): the cylinder
    /// model of `pattern`, the disturbance `w` \[m^3/s\], and the pose linearised at `at` (the
    /// expected lengths at the end of the interval). Every entry is written.
    pub fn write_stage(
        &self,
        pattern: usize,
        w: &Vector4<f64>,
        at: &Linearisation,
        a: &mut DMatrix<f64>,
        b: &mut DMatrix<f64>,
    ) {
        let (ad, bd, area) = (
            &self.models.a[pattern],
            &self.models.b[pattern],
            &self.area[pattern],
        );
        a.fill(0.0);
        b.fill(0.0);
        for r in 0..2 * N {
            for c in 0..2 * N {
                a[(r, c)] = ad[(r, c)];
            }
            for c in 0..N {
                b[(r, c)] = bd[(r, c)];
            }
        }
        for i in 0..N {
            a[(i, ONE)] = self.h * w[i] / area[i];
        }
        let jac = &at.jacobian;
        let offset = at.pose - jac * at.lengths;
        for j in 0..3 {
            let row = POSE + j;
            for c in 0..2 * N {
                a[(row, c)] = (0..N).map(|i| jac[(j, i)] * ad[(i, c)]).sum();
            }
            for c in 0..N {
                b[(row, c)] = (0..N).map(|i| jac[(j, i)] * bd[(i, c)]).sum();
            }
            a[(row, ONE)] = offset[j] + (0..N).map(|i| jac[(j, i)] * a[(i, ONE)]).sum::<f64>();
        }
        a[(ONE, ONE)] = 1.0;
    }
}
