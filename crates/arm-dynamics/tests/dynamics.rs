//! The dynamics against independent truth: energy gradients, finite differences, skew symmetry,
//! power balance, energy conservation of an integrated free swing, and the pendulum.

// A failed unwrap in a test is a failed test with its message.
#![allow(clippy::unwrap_used)]

use arm_dynamics::Dynamics;
use arm_kinematics::{Robot, RobotDescription};
use nalgebra::Vector4;
use proptest::prelude::*;

fn dynamics() -> Dynamics {
    Dynamics::new(&Robot::default_machine())
}

fn in_box(robot: &Robot, unit: [f64; 4]) -> Vector4<f64> {
    let (low, high) = (robot.cylinder_min(), robot.cylinder_max());
    Vector4::from_fn(|i, _| low[i] + unit[i] * (high[i] - low[i]))
}

fn unit4() -> impl Strategy<Value = [f64; 4]> {
    [0.0..=1.0f64, 0.0..=1.0f64, 0.0..=1.0f64, 0.0..=1.0f64]
}

fn rates4(scale: f64) -> impl Strategy<Value = [f64; 4]> {
    [-scale..scale, -scale..scale, -scale..scale, -scale..scale]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn gravity_is_the_gradient_of_the_potential_energy(unit in unit4()) {
        let d = dynamics();
        let q = d.robot().joint_angles(&in_box(d.robot(), unit)).unwrap();
        let g = d.gravity_torques(&q).unwrap();
        let h = 1e-6;
        for k in 0..4 {
            let mut plus = q;
            let mut minus = q;
            plus[k] += h;
            minus[k] -= h;
            let gradient = (d.potential_energy(&plus).unwrap() - d.potential_energy(&minus).unwrap()) / (2.0 * h);
            prop_assert!((g[k] - gradient).abs() < 1e-6 * (1.0 + gradient.abs()), "g[{k}] = {} vs dP/dq = {gradient}", g[k]);
        }
    }

    #[test]
    fn the_inertia_matrix_is_symmetric_positive_definite(unit in unit4()) {
        let d = dynamics();
        let q = d.robot().joint_angles(&in_box(d.robot(), unit)).unwrap();
        let m = d.mass_matrix(&q).unwrap();
        prop_assert!((m - m.transpose()).amax() < 1e-12 * m.amax());
        let eigen = m.symmetric_eigen().eigenvalues;
        prop_assert!(eigen.min() > 0.1, "smallest eigenvalue {}", eigen.min());
    }

    #[test]
    fn the_partials_of_d_match_finite_differences(unit in unit4()) {
        let d = dynamics();
        let q = d.robot().joint_angles(&in_box(d.robot(), unit)).unwrap();
        let partials = d.mass_matrix_partials(&q).unwrap();
        let h = 1e-6;
        for (k, partial) in partials.iter().enumerate() {
            let mut plus = q;
            let mut minus = q;
            plus[k] += h;
            minus[k] -= h;
            let finite = (d.mass_matrix(&plus).unwrap() - d.mass_matrix(&minus).unwrap()) / (2.0 * h);
            // Relative to the size of D: D does not depend on q1 at all (a rigid rotation of the arm).
            let scale = d.mass_matrix(&q).unwrap().amax();
            prop_assert!((partial - finite).amax() < 1e-7 * scale, "dD/dq{}: {partial} vs {finite}", k + 1);
        }
    }

    #[test]
    fn d_dot_minus_two_c_is_skew_symmetric(unit in unit4(), rates in rates4(1.0)) {
        let d = dynamics();
        let q = d.robot().joint_angles(&in_box(d.robot(), unit)).unwrap();
        let qdot = Vector4::from_column_slice(&rates);
        let h = 1e-6;
        // D_dot by finite differences along the motion, independent of the Christoffel symbols.
        let d_dot = (d.mass_matrix(&(q + qdot * h)).unwrap() - d.mass_matrix(&(q - qdot * h)).unwrap()) / (2.0 * h);
        let n = d_dot - d.coriolis_matrix(&q, &qdot).unwrap() * 2.0;
        prop_assert!((n + n.transpose()).amax() < 1e-6 * (1.0 + n.amax()), "N + N^T = {}", n + n.transpose());
        // And C qdot is the Coriolis/centrifugal term of the Lagrangian: D_dot qdot - dK/dq.
        let mut dk = Vector4::zeros();
        for k in 0..4 {
            let mut plus = q;
            let mut minus = q;
            plus[k] += h;
            minus[k] -= h;
            dk[k] = (d.kinetic_energy(&plus, &qdot).unwrap() - d.kinetic_energy(&minus, &qdot).unwrap()) / (2.0 * h);
        }
        let expected = d_dot * qdot - dk;
        let c_qdot = d.coriolis_matrix(&q, &qdot).unwrap() * qdot;
        prop_assert!((c_qdot - expected).amax() < 1e-6 * (1.0 + expected.amax()), "C qdot {c_qdot} vs {expected}");
    }

    #[test]
    fn power_balance_between_joints_and_cylinders(unit in unit4(), rates in rates4(0.5), accelerations in rates4(2.0)) {
        let d = dynamics();
        let robot = d.robot();
        let lengths = in_box(robot, unit);
        let q = robot.joint_angles(&lengths).unwrap();
        let qdot = Vector4::from_column_slice(&rates);
        let tau = d.joint_torques(&q, &qdot, &Vector4::from_column_slice(&accelerations)).unwrap();
        let forces = Dynamics::cylinder_forces(&robot.xi(&lengths).unwrap(), &tau);
        // Cylinder velocities by differencing the inverse map along qdot (no xi involved).
        let h = 1e-6;
        let ldot = (robot.cylinder_lengths(&(q + qdot * h)).unwrap() - robot.cylinder_lengths(&(q - qdot * h)).unwrap()) / (2.0 * h);
        let joint_power = tau.dot(&qdot);
        let cylinder_power = forces.dot(&ldot);
        prop_assert!((joint_power - cylinder_power).abs() < 1e-5 * (1.0 + joint_power.abs()), "{joint_power} W vs {cylinder_power} W");
    }

    #[test]
    fn cylinder_gravity_forces_are_the_gradient_of_the_potential_in_lengths(unit in unit4()) {
        let d = dynamics();
        let robot = d.robot();
        let lengths = in_box(robot, unit);
        let forces = d.gravity_cylinder_forces(&lengths).unwrap();
        let energy = |l: &Vector4<f64>| d.potential_energy(&robot.joint_angles(l).unwrap()).unwrap();
        let h = 1e-6;
        for k in 0..4 {
            let mut plus = lengths;
            let mut minus = lengths;
            plus[k] += h;
            minus[k] -= h;
            let gradient = (energy(&plus) - energy(&minus)) / (2.0 * h);
            prop_assert!((forces[k] - gradient).abs() < 1e-5 * (1.0 + gradient.abs()), "F[{k}] = {} vs dP/dL = {gradient}", forces[k]);
        }
    }

    #[test]
    fn cylinder_space_dynamics_equal_the_mapped_joint_dynamics(unit in unit4(), rates in rates4(0.2), accelerations in rates4(1.0)) {
        let d = dynamics();
        let robot = d.robot();
        let lengths = in_box(robot, unit);
        let ldot = Vector4::from_column_slice(&rates);
        let lddot = Vector4::from_column_slice(&accelerations);
        // Joint motion along the path L(t) = L + t L' + t^2 L''/2, by finite differences of q = f(L):
        // independent of xi and d(xi)/dt.
        let q_at = |t: f64| robot.joint_angles(&(lengths + ldot * t + lddot * (0.5 * t * t))).unwrap();
        let h = 1e-4;
        let (q_minus, q0, q_plus) = (q_at(-h), q_at(0.0), q_at(h));
        let qdot = (q_plus - q_minus) / (2.0 * h);
        let qddot = (q_plus - q0 * 2.0 + q_minus) / (h * h);
        let tau = d.joint_torques(&q0, &qdot, &qddot).unwrap();
        let expected = Dynamics::cylinder_forces(&robot.xi(&lengths).unwrap(), &tau);
        let forces = d.cylinder_forces_full(&lengths, &ldot, &lddot).unwrap();
        prop_assert!((forces - expected).amax() < 1e-4 * (1.0 + expected.amax()), "eq 3.55 {forces} vs xi^T tau {expected}");
        // D_tilde is symmetric positive definite and D_tilde_dot - 2 C_tilde is skew.
        let m = d.cylinder_space(&lengths, &ldot).unwrap();
        prop_assert!(m.mass.symmetric_eigen().eigenvalues.min() > 0.0);
        let hh = 1e-6;
        let m_dot = (d.cylinder_space(&(lengths + ldot * hh), &ldot).unwrap().mass - d.cylinder_space(&(lengths - ldot * hh), &ldot).unwrap().mass) / (2.0 * hh);
        let n = m_dot - m.coriolis * 2.0;
        prop_assert!((n + n.transpose()).amax() < 1e-5 * (1.0 + n.amax()));
    }
}

/// Classical fourth-order Runge-Kutta on (q, qdot) with zero applied torque.
fn integrate(
    d: &Dynamics,
    q: Vector4<f64>,
    qdot: Vector4<f64>,
    step: f64,
    steps: usize,
    mut each: impl FnMut(f64, &Vector4<f64>, &Vector4<f64>),
) {
    let acceleration = |q: &Vector4<f64>, v: &Vector4<f64>| {
        d.joint_accelerations(q, v, &Vector4::zeros()).unwrap()
    };
    let (mut q, mut v) = (q, qdot);
    for n in 0..steps {
        let (k1q, k1v) = (v, acceleration(&q, &v));
        let (k2q, k2v) = (
            v + k1v * (0.5 * step),
            acceleration(&(q + k1q * (0.5 * step)), &(v + k1v * (0.5 * step))),
        );
        let (k3q, k3v) = (
            v + k2v * (0.5 * step),
            acceleration(&(q + k2q * (0.5 * step)), &(v + k2v * (0.5 * step))),
        );
        let (k4q, k4v) = (
            v + k3v * step,
            acceleration(&(q + k3q * step), &(v + k3v * step)),
        );
        q += (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (step / 6.0);
        v += (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (step / 6.0);
        each((n + 1) as f64 * step, &q, &v);
    }
}

#[test]
fn a_free_swinging_arm_without_gravity_conserves_kinetic_energy() {
    let d = dynamics().with_gravity(0.0).unwrap();
    let q0 = d.robot().joint_angles(&d.robot().home_lengths()).unwrap();
    let v0 = Vector4::new(0.4, -0.8, 1.2, -1.5);
    let k0 = d.kinetic_energy(&q0, &v0).unwrap();
    let mut worst: f64 = 0.0;
    let mut moved: f64 = 0.0;
    integrate(&d, q0, v0, 1e-3, 2000, |_, q, v| {
        worst = worst.max((d.kinetic_energy(q, v).unwrap() - k0).abs() / k0);
        moved = moved.max((q - q0).amax());
    });
    assert!(
        moved > 1.0,
        "the arm should swing through large angles (moved {moved} rad)"
    );
    assert!(worst < 1e-7, "relative kinetic-energy drift {worst}");
}

#[test]
fn with_gravity_the_total_energy_is_conserved() {
    let d = dynamics();
    let q0 = d.robot().joint_angles(&d.robot().home_lengths()).unwrap();
    let v0 = Vector4::new(0.2, -0.3, 0.5, -0.4);
    let energy = |q: &Vector4<f64>, v: &Vector4<f64>| {
        d.kinetic_energy(q, v).unwrap() + d.potential_energy(q).unwrap()
    };
    let e0 = energy(&q0, &v0);
    let scale = 300.0 * 9.81 * 1.0; // weight of the arm times a metre
    let mut worst: f64 = 0.0;
    integrate(&d, q0, v0, 5e-4, 2000, |_, q, v| {
        worst = worst.max((energy(q, v) - e0).abs() / scale)
    });
    assert!(worst < 1e-6, "energy drift {worst} of m g (1 m)");
}

/// Only link 1 has mass: the arm is a compound pendulum about joint 1.
fn pendulum() -> (Dynamics, f64, f64, f64) {
    let mut description: RobotDescription = Robot::default_machine().description().clone();
    for link in &mut description.links[1..] {
        link.mass = 0.0;
        link.inertia = 0.0;
    }
    description.tool.mass = 0.0;
    description.tool.inertia = 0.0;
    description.links[0].center_of_mass.across = 0.0;
    let link = description.links[0];
    let robot = Robot::from_description(description).unwrap();
    (
        Dynamics::new(&robot),
        link.mass,
        link.center_of_mass.along,
        link.inertia,
    )
}

#[test]
fn a_single_link_matches_the_pendulum() {
    let (d, m, l, inertia) = pendulum();
    let g0 = d.gravity();
    let pivot_inertia = m * l * l + inertia;
    for q1 in [-1.2, -0.3, 0.0, 0.7] {
        let q = Vector4::new(q1, 0.4, -0.2, 0.1);
        let mass = d.mass_matrix(&q).unwrap();
        assert!((mass[(0, 0)] - pivot_inertia).abs() < 1e-12);
        assert!(
            mass.iter()
                .enumerate()
                .all(|(i, v)| i == 0 || v.abs() < 1e-12)
        );
        // q1 is measured downward from the forward horizontal: P = -m g l sin(q1).
        assert!((d.gravity_torques(&q).unwrap()[0] + m * g0 * l * q1.cos()).abs() < 1e-9);
    }
    // Small oscillations about the hanging position q1 = pi/2: T = 2 pi sqrt(I_pivot / (m g l)).
    let period = 2.0 * std::f64::consts::PI * (pivot_inertia / (m * g0 * l)).sqrt();
    let hanging = std::f64::consts::FRAC_PI_2;
    // One degree of freedom (the massless links make D singular): q1'' = -g_1(q) / D_11(q), RK4.
    let acceleration = |q1: f64| {
        let q = Vector4::new(q1, 0.0, 0.0, 0.0);
        -d.gravity_torques(&q).unwrap()[0] / d.mass_matrix(&q).unwrap()[(0, 0)]
    };
    let (mut q1, mut v1, step) = (hanging + 0.01, 0.0, 1e-3);
    let mut crossings = Vec::new();
    for n in 1..=6000 {
        let previous = q1 - hanging;
        let (k1q, k1v) = (v1, acceleration(q1));
        let (k2q, k2v) = (v1 + 0.5 * step * k1v, acceleration(q1 + 0.5 * step * k1q));
        let (k3q, k3v) = (v1 + 0.5 * step * k2v, acceleration(q1 + 0.5 * step * k2q));
        let (k4q, k4v) = (v1 + step * k3v, acceleration(q1 + step * k3q));
        q1 += step / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
        v1 += step / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        let offset = q1 - hanging;
        if previous > 0.0 && offset <= 0.0 {
            crossings.push(n as f64 * step - step * offset / (offset - previous));
        }
    }
    assert!(crossings.len() >= 3, "{crossings:?}");
    let measured = (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
    assert!(
        (measured - period).abs() / period < 1e-4,
        "period {measured} s vs {period} s"
    );
}

#[test]
fn the_default_machine_holds_its_weight_well_below_the_supply_pressure() {
    let d = dynamics();
    let envelope = d.gravity_envelope(7).unwrap();
    assert_eq!(envelope.samples, 7usize.pow(4));
    // The thesis's cylinder: 280 bar on the rod-side annulus A_C2 = 1.348e-3 m^2 (the smaller area)
    // gives 37.7 kN; the gravity loads stay below 60 % of that everywhere in the box.
    let limit = 0.6 * 280e5 * 1.348e-3;
    for i in 0..4 {
        let worst = envelope.max_compression[i].0.max(envelope.max_tension[i].0);
        assert!(
            worst > 100.0 && worst < limit,
            "cylinder {}: {worst} N",
            i + 1
        );
        let at = envelope.max_compression[i].1;
        if envelope.max_compression[i].0 > 0.0 {
            assert!(
                (d.gravity_cylinder_forces(&at).unwrap()[i] - envelope.max_compression[i].0).abs()
                    < 1e-9
            );
        }
    }
}

#[test]
fn bad_inputs_are_errors() {
    let d = dynamics();
    let q = Vector4::new(0.0, f64::NAN, 0.0, 0.0);
    assert!(
        d.mass_matrix(&q)
            .unwrap_err()
            .to_string()
            .contains("joints[1]")
    );
    assert!(
        d.gravity_cylinder_forces(&Vector4::new(0.01, 1.5, 0.9, 0.8))
            .is_err()
    );
    assert!(d.clone().with_gravity(-1.0).is_err());
    assert!(d.gravity_envelope(1).is_err());
    let massless = {
        let mut description = d.robot().description().clone();
        for link in &mut description.links {
            link.mass = 0.0;
            link.inertia = 0.0;
        }
        description.tool.mass = 0.0;
        description.tool.inertia = 0.0;
        Dynamics::new(&Robot::from_description(description).unwrap())
    };
    assert!(
        massless
            .joint_accelerations(&Vector4::zeros(), &Vector4::zeros(), &Vector4::zeros())
            .is_err()
    );
}
