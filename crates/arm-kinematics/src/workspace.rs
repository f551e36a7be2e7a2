//! The reachable workspace and position-level inverse kinematics.
//!
//! [`sample_box`] maps a regular grid over the cylinder box to tool poses (the reachable set that
//! `cargo xtask workspace` plots). [`solve_pose`] finds cylinder lengths for a tool pose by damped
//! Gauss-Newton steps on J_bar (eq 3.48) with a null-space pull towards preferred lengths; it is meant
//! for setting up initial conditions and checking reachability, not for the control loop (that is the
//! job of the constrained QP in `ik-qp`).

use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};

use crate::{Error, Robot};

/// One configuration of the sampled cylinder box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorkspaceSample {
    /// Cylinder lengths \[m\].
    pub lengths: Vector4<f64>,
    /// Joint angles \[rad\].
    pub joints: Vector4<f64>,
    /// Tool pose (x, z, pitch) [m, m, rad].
    pub pose: Vector3<f64>,
}

/// Evaluates a regular grid of `per_axis` lengths per cylinder (both stroke ends included), that is
/// `per_axis^4` configurations, in lexicographic order (cylinder 4 fastest).
///
/// # Errors
/// [`Error::Invalid`] when `per_axis < 2`; a linkage error cannot occur for a validated robot (the
/// whole box is checked on loading) but is passed on if it does.
pub fn sample_box(robot: &Robot, per_axis: usize) -> Result<Vec<WorkspaceSample>, Error> {
    if per_axis < 2 {
        return Err(Error::invalid(
            "per_axis",
            per_axis,
            "at least 2 samples per cylinder are needed",
        ));
    }
    let (low, high) = (robot.cylinder_min(), robot.cylinder_max());
    let value = |i: usize, k: usize| low[i] + (high[i] - low[i]) * k as f64 / (per_axis - 1) as f64;
    let mut samples = Vec::with_capacity(per_axis.pow(4));
    for k1 in 0..per_axis {
        for k2 in 0..per_axis {
            for k3 in 0..per_axis {
                for k4 in 0..per_axis {
                    let lengths =
                        Vector4::new(value(0, k1), value(1, k2), value(2, k3), value(3, k4));
                    let joints = robot.joint_angles(&lengths)?;
                    samples.push(WorkspaceSample {
                        lengths,
                        joints,
                        pose: robot.task_pose(&joints),
                    });
                }
            }
        }
    }
    Ok(samples)
}

/// Options of [`solve_pose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveOptions {
    /// Stop when |pose error| (x, z in m, pitch in rad, one norm over the three) is below this. Default 1e-10.
    pub tolerance: f64,
    /// Iteration limit. Default 200.
    pub max_iterations: usize,
    /// Damping lambda of the least-squares step (eq 2.35 in cylinder space) [-]. Default 1e-3.
    pub damping: f64,
    /// Gain of the null-space pull towards the preferred lengths per iteration, in (0, 1]. Default 0.5.
    pub null_space_gain: f64,
    /// Weights W of the cylinder motion in the minimum-norm step: a cylinder with a larger weight moves
    /// less (as the null-space weight of eq 2.37). Positive. Default all 1.
    pub weights: Vector4<f64>,
}

impl Default for SolveOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-10,
            max_iterations: 200,
            damping: 1e-3,
            null_space_gain: 0.5,
            weights: Vector4::repeat(1.0),
        }
    }
}

/// Cylinder lengths inside the stroke box that put the tool at `target` (x, z, pitch), starting from
/// `start` and, among the solutions (one redundant degree of freedom), drifting towards `preferred`.
///
/// Each iteration takes a damped least-squares step on the task error (eq 2.35 with J_bar) plus the
/// null-space projection (eq 2.36) of a pull towards `preferred`; a step that leaves the linkage
/// domain is halved. The result is checked against the stroke box at the end.
///
/// # Errors
/// [`Error::NonFinite`] for non-finite input; [`Error::NoConvergence`] when the target is not reached;
/// [`Error::OutsideStroke`] when it is reached only outside the stroke box.
pub fn solve_pose(
    robot: &Robot,
    target: &Vector3<f64>,
    start: &Vector4<f64>,
    preferred: &Vector4<f64>,
    options: &SolveOptions,
) -> Result<Vector4<f64>, Error> {
    for (name, values) in [
        ("target", target.as_slice()),
        ("start", start.as_slice()),
        ("preferred", preferred.as_slice()),
    ] {
        if let Some((i, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Error::NonFinite {
                name: format!("{name}[{i}]"),
                value,
            });
        }
    }
    if let Some((i, &value)) = options
        .weights
        .iter()
        .enumerate()
        .find(|(_, w)| !(w.is_finite() && **w > 0.0))
    {
        return Err(Error::invalid(
            format!("weights[{i}]"),
            value,
            "cylinder weights must be positive and finite",
        ));
    }
    let inverse_weights = Matrix4::from_diagonal(&options.weights.map(|w| 1.0 / w));
    let mut lengths = *start;
    let mut state = robot.evaluate(&lengths)?;
    let mut residual = (target - state.pose).norm();
    for _ in 0..options.max_iterations {
        if residual < options.tolerance {
            break;
        }
        let j = state.cylinder_jacobian;
        // Weighted minimum-norm step: argmin dL^T W dL + lambda^-2 |J_bar dL - e|^2.
        let wjt = inverse_weights * j.transpose();
        let jwjt = j * wjt;
        let damped = jwjt + Matrix3::identity() * options.damping.powi(2);
        let (Some(damped_inverse), Some(inverse)) = (damped.try_inverse(), jwjt.try_inverse())
        else {
            return Err(Error::NoConvergence {
                residual,
                iterations: options.max_iterations,
            });
        };
        let step = wjt * (damped_inverse * (target - state.pose));
        let projector = Matrix4::identity() - wjt * inverse * j;
        let mut delta = step + projector * (preferred - lengths) * options.null_space_gain;
        // Halve a step that leaves the linkage domain or increases the task error.
        let mut accepted = false;
        for _ in 0..30 {
            if let Ok(next) = robot.evaluate(&(lengths + delta)) {
                let next_residual = (target - next.pose).norm();
                if next_residual <= residual.max(options.tolerance) * (1.0 + 1e-9) + 1e-12 {
                    lengths += delta;
                    state = next;
                    residual = next_residual;
                    accepted = true;
                    break;
                }
            }
            delta *= 0.5;
        }
        if !accepted {
            break;
        }
    }
    if residual >= options.tolerance {
        return Err(Error::NoConvergence {
            residual,
            iterations: options.max_iterations,
        });
    }
    if !robot.contains(&lengths, 0.0) {
        return Err(Error::OutsideStroke {
            lengths: [lengths[0], lengths[1], lengths[2], lengths[3]],
        });
    }
    Ok(lengths)
}

/// Cylinder lengths along a square in the XZ plane (see [`trace_square`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SquareTrace {
    /// The tool poses visited: the corner, then `points_per_side` points per side (x, z, pitch)
    /// [m, m, rad]; the last equals the first.
    pub poses: Vec<Vector3<f64>>,
    /// The cylinder lengths at each pose \[m\].
    pub lengths: Vec<Vector4<f64>>,
    /// Per cylinder, the smallest distance to either stroke end along the square \[m\].
    pub min_margin: Vector4<f64>,
}

/// Traces a square of side `side` \[m\] in the XZ plane at constant pitch, starting at the tool pose of
/// `start` as its lower-left corner and running counter-clockwise (+x, +z, -x, -z), as the thesis's
/// square trajectory. Every point is solved by [`solve_pose`] from the previous one, drifting
/// towards `start` in the null space with the weights of `options`.
///
/// # Errors
/// [`Error::Invalid`] for a non-positive side or fewer than one point per side; the errors of
/// [`solve_pose`] where the square leaves the reachable set.
pub fn trace_square(
    robot: &Robot,
    start: &Vector4<f64>,
    side: f64,
    points_per_side: usize,
    options: &SolveOptions,
) -> Result<SquareTrace, Error> {
    if !(side.is_finite() && side > 0.0) {
        return Err(Error::invalid(
            "side",
            side,
            "the square's side must be a positive length [m]",
        ));
    }
    if points_per_side == 0 {
        return Err(Error::invalid(
            "points_per_side",
            points_per_side,
            "at least one point per side",
        ));
    }
    let corner = robot.task_pose(&robot.joint_angles(start)?);
    let mut poses = vec![corner];
    let mut lengths = vec![*start];
    let (low, high) = (robot.cylinder_min(), robot.cylinder_max());
    let margin = |l: &Vector4<f64>| Vector4::from_fn(|i, _| (l[i] - low[i]).min(high[i] - l[i]));
    let mut min_margin = margin(start);
    let offsets = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)];
    let mut current = *start;
    for k in 0..4 {
        let (from, to) = (offsets[k], offsets[k + 1]);
        for n in 1..=points_per_side {
            let t = n as f64 / points_per_side as f64;
            let target = Vector3::new(
                corner.x + side * (from.0 + t * (to.0 - from.0)),
                corner.y + side * (from.1 + t * (to.1 - from.1)),
                corner.z,
            );
            current = solve_pose(robot, &target, &current, start, options)?;
            min_margin = min_margin.inf(&margin(&current));
            poses.push(target);
            lengths.push(current);
        }
    }
    Ok(SquareTrace {
        poses,
        lengths,
        min_margin,
    })
}
