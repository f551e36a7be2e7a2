//! The IK QP on plain matrices: pseudo-inverse equivalence, null-space objective, damping,
//! constraints and their relaxation, control-mode selection.

mod common;

use common::matrix_with_singular_values;
use ik_qp::{Binding, Damping, IkConfig, IkInput, IkQp, LimitKind, null_space_projector};
use nalgebra::{Matrix3x4, Matrix4, Vector3, Vector4};
use proptest::prelude::*;

/// A configuration whose limits are far away (so nothing binds), null space off, no damping.
fn unconstrained_config() -> IkConfig {
    let mut config = IkConfig::default();
    config.limits.cartesian_min = [-1e3; 3];
    config.limits.cartesian_max = [1e3; 3];
    config.limits.cartesian_velocity_max = [1e4; 3];
    config.limits.cylinder_velocity_max = [1e4; 4];
    config.null_space.enabled = false;
    config.damping = Damping::Off;
    config
}

fn input(jacobian: Matrix3x4<f64>, task_velocity: Vector3<f64>) -> IkInput {
    IkInput {
        cylinder_jacobian: jacobian,
        pose: Vector3::new(2.0, 1.0, 0.0),
        lengths: Vector4::repeat(1e4),
        cylinder_min: Vector4::repeat(0.0),
        cylinder_max: Vector4::repeat(2e4),
        task_velocity,
        desired_lengths: Vector4::repeat(1e4),
    }
}

fn singular_values() -> impl Strategy<Value = [f64; 3]> {
    // Well conditioned (all order 1-20) or near singular (smallest down to 1e-3).
    prop_oneof![
        (1.0f64..20.0, 1.0f64..20.0, 1.0f64..20.0).prop_map(|(a, b, c)| [a, b, c]),
        (1.0f64..20.0, 0.5f64..5.0, 1e-3f64..1e-2).prop_map(|(a, b, c)| [a, b, c]),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Without active constraints or null-space term the QP returns J_bar^+ x_dot, computed
    /// independently by nalgebra's SVD pseudo-inverse.
    #[test]
    fn unconstrained_solution_is_the_pseudo_inverse(
        (sigma, task_weights) in prop_oneof![
            (singular_values(), Just([1.0; 3])),
            // Weights multiply the singular values of the weighted J_bar; keep its condition
            // number where a relative 1e-7 comparison is meaningful.
            (
                (1.0f64..20.0, 1.0f64..20.0, 1.0f64..20.0).prop_map(|(a, b, c)| [a, b, c]),
                proptest::array::uniform3(0.1f64..5.0),
            ),
        ],
        seeds in proptest::collection::vec(-1.0f64..1.0, 25),
        velocity in proptest::array::uniform3(-0.5f64..0.5),
    ) {
        let jacobian = matrix_with_singular_values(sigma, &seeds);
        let task_velocity = Vector3::from(velocity);
        // Task weights only choose the compromise when the task cannot be met; a full-rank
        // J_bar meets it exactly, so the solution is J_bar^+ x_dot for any weights.
        let mut config = unconstrained_config();
        config.task_weights = task_weights;
        let mut qp = IkQp::new(&config).expect("valid config");
        let solution = *qp.solve(&input(jacobian, task_velocity)).expect("solves");
        let reference = jacobian.pseudo_inverse(1e-12).expect("pseudo-inverse") * task_velocity;
        prop_assert!(!solution.report.any_active());
        prop_assert!((solution.cylinder_velocity - reference).norm() <= 1e-7 * (1.0 + reference.norm()),
            "qp {} vs pinv {}", solution.cylinder_velocity, reference);
        // The residual of a backward-stable solve scales with |J_bar| |L_dot|, which reaches 1e4
        // in the near-singular class (sigma_min 1e-3): an absolute bound would test rounding.
        let residual = (jacobian * solution.cylinder_velocity - task_velocity).norm();
        let scale = 1.0 + jacobian.norm() * solution.cylinder_velocity.norm();
        prop_assert!(residual <= 1e-11 * scale, "residual {} at scale {}", residual, scale);
    }

    /// With the null-space term the task velocity is unchanged and the W-weighted deviation from
    /// L_desired decreases faster than with the minimum-norm solution (the sign check of
    /// eqs 2.37 / 3.31): d/dt (e^T W e) = 2 e^T W L_dot.
    #[test]
    fn null_space_term_keeps_the_task_and_descends_the_penalty(
        sigma in singular_values(),
        seeds in proptest::collection::vec(-1.0f64..1.0, 25),
        velocity in proptest::array::uniform3(-0.5f64..0.5),
        deviation in proptest::array::uniform4(-0.1f64..0.1),
    ) {
        let jacobian = matrix_with_singular_values(sigma, &seeds);
        let task_velocity = Vector3::from(velocity);
        let mut data = input(jacobian, task_velocity);
        data.desired_lengths = data.lengths - Vector4::from(deviation);
        let weights = Matrix4::from_diagonal(&Vector4::new(100.0, 100.0, 1.0, 1.0));

        let mut config = unconstrained_config();
        let without = *IkQp::new(&config).expect("valid").solve(&data).expect("solves");
        config.null_space.enabled = true;
        let with = *IkQp::new(&config).expect("valid").solve(&data).expect("solves");

        prop_assert!((jacobian * with.cylinder_velocity - task_velocity).norm() < 1e-7);
        let e = Vector4::from(deviation);
        let rate_without = e.dot(&(weights * without.cylinder_velocity));
        let rate_with = e.dot(&(weights * with.cylinder_velocity));
        // Near-singular cases have |L_dot| ~ 1e3 and solve through J^T J (condition ~1e8):
        // compare at the rounding level of the terms, not absolutely.
        let rounding = 1e-9 * (1.0 + weights.norm() * e.norm() * without.cylinder_velocity.norm());
        prop_assert!(rate_with <= rate_without + rounding, "with {} without {}", rate_with, rate_without);
        // The null-space component is the W-weighted least-squares pull of eq 3.31 (k = 1):
        // n = argmin_{n in N(J)} (n + e)^T W (n + e).
        let (projector, _, _) = null_space_projector(&jacobian);
        let null_part = projector * with.cylinder_velocity;
        // gamma = 1e-6 max(W), the tie-breaking regulariser.
        let gamma = 1e-4;
        let reduced = projector * (weights + Matrix4::identity() * gamma) * projector
            + Matrix4::identity() - projector;
        // (nalgebra's closed-form 4x4 inverse loses digits on ill-conditioned matrices: use LU.)
        let expected = -reduced.lu().solve(&(projector * weights * e)).expect("invertible");
        prop_assert!((null_part - expected).norm() < 1e-6 * (1.0 + expected.norm()),
            "null part {} expected {}", null_part, expected);
    }

    /// Constraints hold for random commands and configurations: the cylinder stroke and velocity
    /// bounds always (hard), the cartesian rows up to the reported relaxation, and with no
    /// relaxation at all whenever standing still is feasible (exact penalty).
    #[test]
    fn constraints_hold_or_report_relaxation(
        sigma in singular_values(),
        seeds in proptest::collection::vec(-1.0f64..1.0, 25),
        velocity in proptest::array::uniform3(-2.0f64..2.0),
        fraction in proptest::array::uniform4(-0.02f64..1.02),
        pose_fraction in proptest::array::uniform3(-0.05f64..1.05),
        null_space in any::<bool>(),
    ) {
        let jacobian = matrix_with_singular_values(sigma, &seeds);
        let mut config = IkConfig::default();
        config.null_space.enabled = null_space;
        let h = config.interval;
        let (cart_min, cart_max) = (Vector3::from(config.limits.cartesian_min), Vector3::from(config.limits.cartesian_max));
        let cylinder_min = Vector4::new(1.0, 0.9, 0.7, 0.5);
        let cylinder_max = Vector4::new(1.5, 1.4, 1.1, 0.8);
        let lengths = cylinder_min + (cylinder_max - cylinder_min).component_mul(&Vector4::from(fraction));
        let pose = cart_min + (cart_max - cart_min).component_mul(&Vector3::from(pose_fraction));
        let data = IkInput {
            cylinder_jacobian: jacobian,
            pose,
            lengths,
            cylinder_min,
            cylinder_max,
            task_velocity: Vector3::from(velocity),
            desired_lengths: (cylinder_min + cylinder_max) * 0.5,
        };
        let mut qp = IkQp::new(&config).expect("valid");
        let solution = *qp.solve(&data).expect("always solvable");
        let v = solution.cylinder_velocity;
        let tolerance = 1e-9;
        for i in 0..4 {
            let limit = config.limits.cylinder_velocity_max[i];
            prop_assert!(v[i].abs() <= limit + tolerance, "cylinder {} velocity {}", i, v[i]);
            let next = lengths[i] + h * v[i];
            // Never further past the stroke than now, and inside it whenever reachable.
            prop_assert!(next <= cylinder_max[i].max(lengths[i]) + tolerance);
            prop_assert!(next >= cylinder_min[i].min(lengths[i]) - tolerance);
            if lengths[i] <= cylinder_max[i] + h * limit && lengths[i] >= cylinder_min[i] - h * limit {
                prop_assert!(next <= cylinder_max[i] + tolerance && next >= cylinder_min[i] - tolerance);
            }
        }
        let task = jacobian * v;
        let inside = (0..4).all(|i| lengths[i] >= cylinder_min[i] && lengths[i] <= cylinder_max[i])
            && (0..3).all(|j| pose[j] >= cart_min[j] && pose[j] <= cart_max[j]);
        for j in 0..3 {
            let limit = config.limits.cartesian_velocity_max[j];
            let upper = ((cart_max[j] - pose[j]) / h).min(limit).max(-limit);
            let lower = ((cart_min[j] - pose[j]) / h).max(-limit).min(limit);
            let excess = (task[j] - upper).max(lower - task[j]).max(0.0);
            prop_assert!(excess <= solution.report.relaxed[j] + 1e-7,
                "task {} exceeds by {} but reported {}", j, excess, solution.report.relaxed[j]);
            if inside {
                prop_assert_eq!(solution.report.relaxed[j], 0.0);
            }
        }
    }

    /// Damped least squares (eq 2.35): (J^T J + lambda^2 I)^-1 J^T x_dot when nothing binds.
    #[test]
    fn constant_damping_is_eq_2_35(
        sigma in singular_values(),
        seeds in proptest::collection::vec(-1.0f64..1.0, 25),
        velocity in proptest::array::uniform3(-0.5f64..0.5),
        lambda in 0.01f64..1.0,
    ) {
        let jacobian = matrix_with_singular_values(sigma, &seeds);
        let task_velocity = Vector3::from(velocity);
        let mut config = unconstrained_config();
        config.damping = Damping::Constant { lambda };
        let solution = *IkQp::new(&config).expect("valid").solve(&input(jacobian, task_velocity)).expect("solves");
        let normal = jacobian.transpose() * jacobian + Matrix4::identity() * lambda * lambda;
        let expected = normal.lu().solve(&(jacobian.transpose() * task_velocity)).expect("invertible");
        prop_assert!((solution.cylinder_velocity - expected).norm() < 1e-8 * (1.0 + expected.norm()), "dls {} expected {} report {:?}", solution.cylinder_velocity, expected, solution.report);
        // The DLS bound |L_dot| <= |x_dot| / (2 lambda).
        prop_assert!(solution.cylinder_velocity.norm() <= task_velocity.norm() / (2.0 * lambda) + 1e-12);
    }
}

#[test]
fn adaptive_damping_acts_only_near_singularities() {
    let seeds: Vec<f64> = (0..25)
        .map(|i| ((i * 7919) % 23) as f64 / 11.5 - 1.0)
        .collect();
    let task_velocity = Vector3::new(0.1, -0.2, 0.05);
    let mut config = unconstrained_config();
    config.damping = Damping::Adaptive {
        lambda_max: 0.1,
        singular_value_threshold: 0.05,
    };
    let mut qp = IkQp::new(&config).expect("valid");
    let regular = matrix_with_singular_values([10.0, 5.0, 1.0], &seeds);
    let solution = *qp.solve(&input(regular, task_velocity)).expect("solves");
    assert_eq!(solution.damping, 0.0);
    let singular = matrix_with_singular_values([10.0, 5.0, 1e-4], &seeds);
    let solution = *qp.solve(&input(singular, task_velocity)).expect("solves");
    assert!(
        solution.damping > 0.9 * 0.01,
        "damping {}",
        solution.damping
    );
    assert!((solution.smallest_singular_value - 1e-4).abs() < 1e-9);
    // Undamped, the near-singular direction would ask for |x_dot| / 1e-4 ~ 1e3 m/s.
    assert!(solution.cylinder_velocity.norm() < task_velocity.norm() / (2.0 * 0.099));
}

#[test]
fn pitch_free_mode_drops_the_pitch_row() {
    let seeds: Vec<f64> = (0..25)
        .map(|i| ((i * 104_729) % 31) as f64 / 15.5 - 1.0)
        .collect();
    let jacobian = matrix_with_singular_values([8.0, 3.0, 1.5], &seeds);
    let mut config = unconstrained_config();
    config.mode = ik_qp::ControlMode::LinearPitchFree;
    let task_velocity = Vector3::new(0.2, -0.1, 0.7);
    let solution = *IkQp::new(&config)
        .expect("valid")
        .solve(&input(jacobian, task_velocity))
        .expect("solves");
    // x and z are realised exactly; the pitch command is ignored: the minimum-norm solution of
    // the 2x4 system.
    let reduced = jacobian.fixed_rows::<2>(0).into_owned();
    let expected = reduced.pseudo_inverse(1e-12).expect("pinv") * task_velocity.fixed_rows::<2>(0);
    assert!((solution.cylinder_velocity - expected).norm() < 1e-9);
    let mut selected = jacobian;
    selected.set_row(2, &nalgebra::RowVector4::zeros());
    let (_, _, rank) = null_space_projector(&selected);
    assert_eq!(rank, 2);
}

#[test]
fn conflicting_limits_relax_the_cartesian_row_not_the_stroke() {
    // Cylinder 0 alone moves x, and it is at its upper stop; the pose is past the cartesian
    // minimum in x so the box demands +x motion: only the cartesian row can give.
    let mut jacobian = Matrix3x4::zeros();
    jacobian[(0, 0)] = 5.0;
    jacobian[(1, 1)] = 5.0;
    jacobian[(2, 2)] = 2.0;
    jacobian[(2, 3)] = 1.0;
    let config = IkConfig::default();
    let mut data = input(jacobian, Vector3::zeros());
    data.cylinder_min = Vector4::repeat(0.5);
    data.cylinder_max = Vector4::repeat(1.5);
    data.lengths = Vector4::new(1.5, 1.0, 1.0, 1.0);
    data.pose = Vector3::new(config.limits.cartesian_min[0] - 0.001, 1.0, 0.0);
    let solution = *IkQp::new(&config)
        .expect("valid")
        .solve(&data)
        .expect("solves");
    assert!(
        solution.cylinder_velocity[0] <= 1e-12,
        "{}",
        solution.cylinder_velocity
    );
    assert_eq!(
        solution.report.cylinders[0],
        Binding::Upper(LimitKind::Position)
    );
    // The box asks for 0.001 / h = 0.1 m/s in +x; nothing is possible, so it gives by 0.1.
    assert!(
        (solution.report.relaxed[0] - 0.1).abs() < 1e-9,
        "{:?}",
        solution.report
    );
    assert_eq!(solution.report.task[0], Binding::Lower(LimitKind::Position));
    assert!(solution.report.any_relaxed());
}
