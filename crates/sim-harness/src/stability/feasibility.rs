//! How large an initial task error the constrained controller takes while its loop stays the
//! unconstrained one ([`feasible_error`]).

use super::*;

/// The feasibility of one grid point.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Feasibility {
    /// The largest initial task error \[m\] (the IK's reference `s` from the measured pose, in
    /// x and in z, the smaller of the two) for which the loop stays unconstrained over
    /// `intervals` (see [`feasible_error`]); 0 if even the smallest tried is not.
    pub error_m: f64,
    /// Intervals watched after the start.
    pub intervals: usize,
}

/// Bisection for the largest initial task error (the IK's reference offset by `s` along
/// x and along z from the pose at `lengths`, the arm at rest, no command) for which the
/// constrained controller stays unconstrained at every one of `intervals` intervals: no MPC
/// slack, every valve command strictly inside its box and the pump limit, nothing relaxed in
/// the IK, no supervisor event. Searched in 1e-5..0.3 m to 2 %.
///
/// # Errors
/// Controller or plant failures.
pub fn feasible_error(
    analysis: &Analysis,
    lengths: &Vector4<f64>,
    error: &ModelError,
    intervals: usize,
) -> Result<Feasibility> {
    let robot = &analysis.setup.robot;
    let (_, jacobian) = robot.pose_and_jacobian(lengths)?;
    let pinv: Matrix4x3<f64> = jacobian.transpose()
        * (jacobian * jacobian.transpose())
            .try_inverse()
            .ok_or_else(|| invalid("task Jacobian", f64::NAN, "full rank"))?;
    let limits = analysis.limits();
    let zero = Vector3::zeros();
    let (cmin, cmax) = (robot.cylinder_min(), robot.cylinder_max());
    let mut smallest: f64 = f64::INFINITY;
    for direction in [Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0)] {
        let stays = |s: f64| -> Result<bool> {
            let ik_lengths = lengths + pinv * direction * s;
            for i in 0..N {
                if ik_lengths[i] <= cmin[i] || ik_lengths[i] >= cmax[i] {
                    return Ok(false);
                }
            }
            let mut run = Loop::new(analysis, error, lengths, &ik_lengths)?;
            for _ in 0..intervals {
                if !run.step(&zero, &limits)? {
                    return Ok(false);
                }
            }
            Ok(true)
        };
        let (mut lo, mut hi) = (1e-5, 0.3);
        if !stays(lo)? {
            smallest = 0.0;
            continue;
        }
        if stays(hi)? {
            smallest = smallest.min(hi);
            continue;
        }
        while hi / lo > 1.02 {
            let mid = (lo * hi).sqrt();
            if stays(mid)? {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        smallest = smallest.min(lo);
    }
    Ok(Feasibility {
        error_m: smallest,
        intervals,
    })
}
