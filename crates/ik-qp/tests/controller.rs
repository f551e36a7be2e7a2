//! The per-step controller on an analytic planar arm: null-space drift, end stops and walls,
//! CLIK convergence and anti-windup, modes, horizon references, bad input.

mod common;

use common::PlanarArm;
use ik_qp::{
    Binding, ControlMode, CylinderAreas, CylinderKinematics, Error, HorizonMode, IkConfig,
    IkController, LimitKind, TaskReference,
};
use nalgebra::{Vector3, Vector4};
use proptest::prelude::*;

fn areas() -> CylinderAreas {
    CylinderAreas::new(Vector4::repeat(1.963e-3), Vector4::repeat(1.348e-3)).expect("valid areas")
}

fn config() -> IkConfig {
    let mut config = IkConfig::default();
    config.limits.cartesian_min = [0.5, -3.0, -4.0];
    config.limits.cartesian_max = [6.0, 5.0, 4.0];
    config
}

/// Integrate the arm with the references as a perfect plant plus a constant cylinder-velocity
/// bias, `L <- L + h (L_dot_ref + bias)`, under a constant operator command.
fn run(
    arm: &PlanarArm,
    controller: &mut IkController,
    lengths: &mut Vector4<f64>,
    command: Vector3<f64>,
    bias: Vector4<f64>,
    steps: usize,
    mut each: impl FnMut(&ik_qp::IkStep, &Vector4<f64>),
) {
    let h = controller.config().interval;
    for _ in 0..steps {
        let step = controller.step(arm, &command, lengths).expect("valid step");
        each(step, lengths);
        let velocity = step.cylinder_velocity;
        *lengths += (velocity + bias) * h;
    }
}

#[test]
fn planar_arm_jacobian_matches_finite_differences() {
    let arm = PlanarArm::demo();
    let lengths = arm.middle() + Vector4::new(0.05, -0.1, 0.03, 0.02);
    let (_, jacobian) = arm.pose_and_jacobian(&lengths).expect("defined");
    let step = 1e-6;
    for column in 0..4 {
        let mut plus = lengths;
        let mut minus = lengths;
        plus[column] += step;
        minus[column] -= step;
        let difference = (arm.pose(&plus) - arm.pose(&minus)) / (2.0 * step);
        assert!((difference - jacobian.column(column)).norm() < 1e-6);
    }
}

#[test]
fn null_space_objective_keeps_penalised_cylinders_near_the_initial_configuration() {
    let arm = PlanarArm::demo();
    let start = arm.middle();
    let command = Vector3::new(0.15, -0.1, 0.0);
    let mut deviations = Vec::new();
    let mut errors = Vec::new();
    for enabled in [true, false] {
        let mut config = config();
        config.null_space.enabled = enabled;
        let mut controller =
            IkController::new(config, areas(), &arm, &start).expect("valid controller");
        let mut lengths = start;
        let mut max_error = 0.0f64;
        run(
            &arm,
            &mut controller,
            &mut lengths,
            command,
            Vector4::zeros(),
            200,
            |step, _| {
                max_error = max_error.max(step.error.norm());
            },
        );
        let deviation = lengths - start;
        deviations.push(deviation);
        errors.push(max_error);
    }
    let (with, without) = (deviations[0], deviations[1]);
    // The penalised cylinders 1 and 2 (W = 100) move less with the objective than without.
    let penalised = |d: &Vector4<f64>| (d[0].powi(2) + d[1].powi(2)).sqrt();
    assert!(
        penalised(&with) < 0.8 * penalised(&without),
        "with {with} without {without}"
    );
    // ... while the task is tracked as well in both cases.
    assert!(errors[0] < 1e-3 && errors[1] < 1e-3, "errors {errors:?}");
}

#[test]
fn pushing_against_a_cylinder_end_stop_never_passes_the_stroke() {
    let arm = PlanarArm::demo();
    let start = arm.middle();
    let mut config = config();
    config.null_space.enabled = false;
    let mut controller = IkController::new(config, areas(), &arm, &start).expect("valid");
    let mut lengths = start;
    // Full speed outwards and down for 10 s: some cylinder reaches its stop.
    let mut stops = 0usize;
    let (min, max) = (arm.min, arm.max);
    run(
        &arm,
        &mut controller,
        &mut lengths,
        Vector3::new(0.5, -0.5, 0.0),
        Vector4::zeros(),
        1000,
        |step, now| {
            for i in 0..4 {
                assert!(
                    now[i] <= max[i] + 1e-12 && now[i] >= min[i] - 1e-12,
                    "cylinder {i} at {}",
                    now[i]
                );
                assert!(
                    step.length_targets
                        .iter()
                        .all(|t| t[i] <= max[i] + 1e-12 && t[i] >= min[i] - 1e-12)
                );
                if matches!(
                    step.report.cylinders[i],
                    Binding::Upper(LimitKind::Position) | Binding::Lower(LimitKind::Position)
                ) {
                    stops += 1;
                }
            }
        },
    );
    assert!(
        stops > 100,
        "the stroke limit was reached and held ({stops} steps)"
    );
    let final_step = controller.output();
    assert!(final_step.report.saturated.iter().any(|s| *s));
    // Anti-windup: the integral's contribution stays bounded by its limit.
    let bound =
        controller.config().clik.integral_limit[0] / controller.config().clik.integral_gain[0];
    assert!(
        final_step
            .clik_integral
            .iter()
            .all(|v| v.abs() <= bound + 1e-12)
    );
}

/// Push the pitch cylinder into its lower end stop through noisy length measurements (0.2 mm,
/// a fixed xorshift stream made gaussian by the sum of twelve uniforms), with the plant's stop
/// as a hard clamp. Returns the mean commanded velocity of that cylinder over the last 300
/// steps and the lowest horizon length target.
fn pressing_into_a_stop(stroke_margin: f64) -> (f64, f64) {
    let arm = PlanarArm::demo();
    let mut start = arm.middle();
    start[3] = arm.min[3] + 0.003;
    let mut config = config();
    config.limits.stroke_margin = stroke_margin;
    config.null_space.enabled = false;
    let mut controller = IkController::new(config, areas(), &arm, &start).expect("valid");
    let (_, jacobian) = arm.pose_and_jacobian(&start).expect("defined");
    // A pitch rate that retracts cylinder 4.
    let command = Vector3::new(0.0, 0.0, -0.2 * jacobian[(2, 3)].signum());
    let h = controller.config().interval;
    let mut state = 0x9E37_79B9_7F4A_7C15_u64;
    let mut gaussian = move || {
        let mut sum = 0.0;
        for _ in 0..12 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            sum += (state >> 11) as f64 / (1u64 << 53) as f64;
        }
        sum - 6.0
    };
    let mut lengths = start;
    let (mut sum, mut lowest) = (0.0, f64::INFINITY);
    for step in 0..600 {
        let measured = lengths.map(|l| l + 2e-4 * gaussian());
        let out = controller.step(&arm, &command, &measured).expect("valid");
        if step >= 300 {
            sum += out.cylinder_velocity[3];
        }
        lowest = out
            .length_targets
            .iter()
            .map(|t| t[3])
            .fold(lowest, f64::min);
        lengths += out.cylinder_velocity * h;
        lengths[3] = lengths[3].max(arm.min[3]);
    }
    (sum / 300.0, lowest)
}

#[test]
fn a_stroke_margin_keeps_measurement_noise_from_pressing_a_cylinder_into_its_stop() {
    let stop = PlanarArm::demo().min[3];
    // Without a margin the noise is rectified: samples inside allow motion into the stop,
    // samples beyond it forbid motion out, and on average the command pushes into the stop.
    let (pressing, _) = pressing_into_a_stop(0.0);
    assert!(pressing < -1e-4, "mean velocity {pressing} m/s");
    // With 1 mm (5 sigma) the command box ends before the stop: no mean push, and no length
    // target beyond the stop. Inside the margin the bound is the measured length (a dead
    // band, so that a cylinder resting in it is not pushed out), so the noise can leave the
    // cylinder up to the margin inside it, never further.
    let margin = 1e-3;
    let (resting, lowest) = pressing_into_a_stop(margin);
    eprintln!(
        "mean velocity into the stop: {pressing} m/s without, {resting} m/s with the margin; lowest target {lowest}"
    );
    assert!(
        resting.abs() < 0.1 * pressing.abs(),
        "{resting} vs {pressing} m/s"
    );
    assert!(lowest >= stop, "target {lowest}, stop {stop}");

    // A margin that leaves no stroke is refused, naming the field.
    let arm = PlanarArm::demo();
    let mut config = config();
    config.limits.stroke_margin = 0.2;
    let error = IkController::new(config, areas(), &arm, &arm.middle()).expect_err("too wide");
    assert!(
        error.to_string().contains("limits.stroke_margin"),
        "{error}"
    );
}

#[test]
fn pushing_against_a_cartesian_wall_at_full_speed_stops_at_the_wall() {
    let arm = PlanarArm::demo();
    let start = arm.middle();
    let start_pose = arm.pose(&start);
    let mut config = config();
    let wall = start_pose[0] + 0.2;
    config.limits.cartesian_max[0] = wall;
    let maximum_speed = config.limits.cartesian_velocity_max[0];
    let mut controller = IkController::new(config, areas(), &arm, &start).expect("valid");
    let mut lengths = start;
    let mut max_x = f64::NEG_INFINITY;
    let mut held = 0usize;
    run(
        &arm,
        &mut controller,
        &mut lengths,
        Vector3::new(maximum_speed, 0.0, 0.0),
        Vector4::zeros(),
        300,
        |step, now| {
            max_x = max_x.max(arm.pose(now)[0]);
            if step.report.task[0] == Binding::Upper(LimitKind::Position) {
                held += 1;
            }
            assert_eq!(step.report.relaxed, [0.0; 3]);
        },
    );
    // Linearisation over one interval at 0.5 m/s overshoots by O(h^2 v^2 / R): micrometres.
    assert!(max_x <= wall + 1e-4, "x reached {max_x}, wall {wall}");
    assert!(held > 100, "held at the wall for {held} steps");
    // The integral did not wind up against the wall: reversing leaves it within a few steps.
    let integral_x = controller.clik().integral()[0];
    assert!(integral_x.abs() < 0.01, "integral {integral_x}");
    let before = arm.pose(&lengths)[0];
    run(
        &arm,
        &mut controller,
        &mut lengths,
        Vector3::new(-maximum_speed, 0.0, 0.0),
        Vector4::zeros(),
        20,
        |_, _| {},
    );
    let after = arm.pose(&lengths)[0];
    assert!(before - after > 0.05, "moved back by {}", before - after);
}

/// Drive x at full speed into a wall through a plant that follows the cylinder-velocity
/// references with a first-order lag `tau` (as the valves and the MPC do); return how far x got
/// past the wall and the number of steps the limit was reported active.
fn overshoot_through_a_lag(braking_time: f64, tau: f64) -> (f64, usize) {
    let arm = PlanarArm::demo();
    let start = arm.middle();
    let mut config = config();
    let wall = arm.pose(&start)[0] + 0.15;
    config.limits.cartesian_max[0] = wall;
    config.limits.braking_time = braking_time;
    let speed = config.limits.cartesian_velocity_max[0];
    let h = config.interval;
    let mut controller = IkController::new(config, areas(), &arm, &start).expect("valid");
    let mut lengths = start;
    let mut actual = Vector4::zeros();
    let mut max_x = f64::NEG_INFINITY;
    let mut held = 0;
    for _ in 0..400 {
        let step = controller
            .step(&arm, &Vector3::new(speed, 0.0, 0.0), &lengths)
            .expect("valid step");
        if step.report.task[0] == Binding::Upper(LimitKind::Position) {
            held += 1;
        }
        actual += (step.cylinder_velocity - actual) * (h / tau);
        lengths += actual * h;
        max_x = max_x.max(arm.pose(&lengths)[0]);
    }
    (max_x - wall, held)
}

#[test]
fn a_braking_time_of_the_plant_lag_keeps_a_lagging_arm_at_the_wall() {
    let tau = 0.15;
    // The one-interval bound of eq 3.27 assumes the velocity is realised at once: through the lag
    // the arm runs well past the wall before the recovery pulls it back.
    let (one_interval, _) = overshoot_through_a_lag(0.0, tau);
    assert!(one_interval > 0.01, "overshoot {one_interval}");
    // A braking time of four lags makes the approach critically damped (tau T s^2 + T s + 1).
    let (braked, held) = overshoot_through_a_lag(4.0 * tau, tau);
    assert!(braked < 1e-3, "overshoot {braked} with T_b = 4 tau");
    assert!(held > 100, "the position limit was active for {held} steps");
    // In between the overshoot falls as the damping ratio 0.5 sqrt(T_b / tau) grows.
    let overshoots: Vec<f64> = [1.0, 2.0, 3.0]
        .iter()
        .map(|n| overshoot_through_a_lag(n * tau, tau).0)
        .collect();
    eprintln!("overshoot for T_b = 0, 1, 2, 3 tau: {one_interval} {overshoots:?}");
    assert!(
        overshoots.windows(2).all(|w| w[1] < w[0]) && overshoots[0] < one_interval,
        "{one_interval} {overshoots:?}"
    );
}

#[test]
fn the_total_flow_budget_scales_the_solution_and_keeps_its_direction() {
    let arm = PlanarArm::demo();
    let start = arm.middle();
    let command = Vector3::new(0.4, -0.3, 0.0);
    let free = {
        let mut controller = IkController::new(config(), areas(), &arm, &start).expect("valid");
        controller
            .step(&arm, &command, &start)
            .expect("valid")
            .clone()
    };
    assert_eq!(free.report.flow_scaled, None);
    let flow =
        |velocity: &Vector4<f64>| -> f64 { areas().flow(velocity).iter().map(|q| q.abs()).sum() };
    let free_flow = flow(&free.cylinder_velocity);
    assert!(free_flow > 1e-4, "free flow {free_flow}");

    // A generous budget changes nothing.
    let mut generous = config();
    generous.limits.total_flow_max = Some(2.0 * free_flow);
    let mut controller = IkController::new(generous, areas(), &arm, &start).expect("valid");
    let step = controller.step(&arm, &command, &start).expect("valid");
    assert_eq!(step.cylinder_velocity, free.cylinder_velocity);
    assert_eq!(step.report.flow_scaled, None);

    // A budget of half the demand: the flow fits, the task velocity is the free one halved.
    let budget = 0.5 * free_flow;
    let mut tight = config();
    tight.limits.total_flow_max = Some(budget);
    tight.horizon_mode = HorizonMode::Resolve;
    let mut controller = IkController::new(tight, areas(), &arm, &start).expect("valid");
    let mut lengths = start;
    let h = controller.config().interval;
    for index in 0..50 {
        let step = controller.step(&arm, &command, &lengths).expect("valid");
        assert!(flow(&step.cylinder_velocity) <= budget * (1.0 + 1e-12));
        for target in &step.flow_targets {
            let total: f64 = target.iter().map(|q| q.abs()).sum();
            assert!(
                total <= budget * (1.0 + 1e-9),
                "horizon flow {total} > {budget}"
            );
        }
        let scale = step.report.flow_scaled.expect("the budget binds");
        assert!(scale > 0.0 && scale < 1.0);
        assert_eq!(step.report.saturated[..2], [true, true]);
        if index == 0 {
            assert!((scale - 0.5).abs() < 1e-12, "scale {scale}");
            let expected = free.task_velocity * 0.5;
            assert!(
                (step.task_velocity - expected).norm() < 1e-12,
                "{} vs {expected}",
                step.task_velocity
            );
        }
        lengths += step.cylinder_velocity * h;
    }
    // The integral did not wind up while the pump was the limit (anti-windup).
    let integral = controller.clik().integral();
    assert!(integral.norm() < 1e-3, "integral {integral}");
}

#[test]
fn a_small_pitch_weight_keeps_the_path_when_the_pitch_cylinder_is_at_its_end_stop() {
    let arm = PlanarArm::demo();
    let mut start = arm.middle();
    start[3] = arm.max[3];
    // Pitch rate for which the pitch cylinder would have to extend past its stroke.
    let (_, jacobian) = arm.pose_and_jacobian(&start).expect("defined");
    let pitch_rate = 0.5 * jacobian[(2, 3)].signum();
    let command = Vector3::new(0.0, 0.0, pitch_rate);
    let position_rate = |pitch_weight: f64| {
        let mut config = config();
        config.task_weights = [1.0, 1.0, pitch_weight];
        let mut controller = IkController::new(config, areas(), &arm, &start).expect("valid");
        let step = controller.step(&arm, &command, &start).expect("valid");
        assert_eq!(
            step.report.cylinders[3],
            Binding::Upper(LimitKind::Position)
        );
        assert!(step.report.saturated[2], "pitch not realised");
        // The unrealised pitch comes from the other three cylinders as far as the weights let it.
        assert!(step.task_velocity[2] * pitch_rate > 0.0);
        (
            step.task_velocity[0].hypot(step.task_velocity[1]),
            step.task_velocity[2],
        )
    };
    let (unweighted, unweighted_pitch) = position_rate(1.0);
    let (weighted, weighted_pitch) = position_rate(0.1);
    // Unweighted, the least-squares compromise moves the tool off its path at a good fraction
    // of the pitch rate; with the pitch weighted 0.1 the path error rate drops by about w^2.
    assert!(
        unweighted > 0.05,
        "{unweighted} m/s off the path unweighted"
    );
    assert!(
        weighted < unweighted / 20.0,
        "{weighted} vs {unweighted} m/s"
    );
    assert!(weighted_pitch.abs() < unweighted_pitch.abs());
}

#[test]
fn clik_converges_under_a_velocity_bias_and_the_integral_removes_the_steady_error() {
    let arm = PlanarArm::demo();
    let start = arm.middle();
    let bias = Vector4::new(0.004, -0.003, 0.002, 0.003);
    let steps = 1500;
    let final_error = |enabled: bool, integral_gain: f64| {
        let mut config = config();
        config.clik.enabled = enabled;
        config.clik.integral_gain = [integral_gain; 3];
        let mut controller = IkController::new(config, areas(), &arm, &start).expect("valid");
        let target = arm.pose(&start) + Vector3::new(0.05, -0.03, 0.02);
        controller.set_reference(TaskReference {
            position: target,
            velocity: Vector3::zeros(),
        });
        let mut lengths = start;
        run(
            &arm,
            &mut controller,
            &mut lengths,
            Vector3::zeros(),
            bias,
            steps,
            |_, _| {},
        );
        target - arm.pose(&lengths)
    };
    let pi = final_error(true, 4.0);
    let p_only = final_error(true, 0.0);
    let open = final_error(false, 0.0);
    // PI: converges to the fixed target despite the bias.
    assert!(pi.norm() < 1e-4, "PI error {pi}");
    // P only: a steady error of about J_bar bias / K_p remains.
    let (_, jacobian) = arm.pose_and_jacobian(&start).expect("defined");
    let predicted = (jacobian * bias).norm() / 5.0;
    assert!(
        p_only.norm() > 0.3 * predicted && p_only.norm() > 10.0 * pi.norm(),
        "P error {p_only}, predicted ~{predicted}"
    );
    // Open loop: the target offset is never corrected and the bias drifts the arm further.
    assert!(open.norm() > 0.05, "open-loop error {open}");
}

#[test]
fn tool_frame_command_moves_along_the_tool_axes() {
    let arm = PlanarArm::demo();
    let start = arm.middle();
    let mut config = config();
    config.mode = ControlMode::ToolFrame;
    let mut controller = IkController::new(config, areas(), &arm, &start).expect("valid");
    let pitch = arm.pose(&start)[2];
    let step = controller
        .step(&arm, &Vector3::new(0.1, 0.0, 0.0), &start)
        .expect("valid");
    // Along the last link: (cos p, -sin p) with pitch positive downward.
    let expected = Vector3::new(0.1 * pitch.cos(), -0.1 * pitch.sin(), 0.0);
    assert!(
        (step.task_velocity - expected).norm() < 1e-9,
        "{} vs {}",
        step.task_velocity,
        expected
    );
    let step = controller
        .step(&arm, &Vector3::new(0.0, 0.1, 0.05), &start)
        .expect("valid");
    let pitch = step.reference.position[2];
    let expected = Vector3::new(0.1 * pitch.sin(), 0.1 * pitch.cos(), 0.05);
    assert!((step.reference.velocity - expected).norm() < 1e-12);
}

#[test]
fn pitch_free_mode_tracks_position_and_lets_pitch_float() {
    let arm = PlanarArm::demo();
    let start = arm.middle();
    let mut config = config();
    config.mode = ControlMode::LinearPitchFree;
    let mut controller = IkController::new(config, areas(), &arm, &start).expect("valid");
    let mut lengths = start;
    let start_pose = arm.pose(&start);
    let command = Vector3::new(0.1, 0.1, 0.3);
    run(
        &arm,
        &mut controller,
        &mut lengths,
        command,
        Vector4::zeros(),
        100,
        |step, _| {
            assert_eq!(step.error[2], 0.0);
            assert_eq!(step.clik_integral[2], 0.0);
        },
    );
    let moved = arm.pose(&lengths) - start_pose;
    assert!(
        (moved[0] - 0.1).abs() < 1e-3 && (moved[1] - 0.1).abs() < 1e-3,
        "moved {moved}"
    );
    // The pitch command was ignored: pitch changed only through the null-space motion.
    assert!((moved[2] - 0.3).abs() > 0.1, "pitch moved {}", moved[2]);
}

#[test]
fn integrated_horizon_targets_and_flows_use_the_area_by_direction() {
    let arm = PlanarArm::demo();
    let start = arm.middle();
    let config = config();
    let h = config.interval;
    let mut controller = IkController::new(config, areas(), &arm, &start).expect("valid");
    let step = controller
        .step(&arm, &Vector3::new(0.1, 0.05, 0.0), &start)
        .expect("valid");
    let velocity = step.cylinder_velocity;
    assert!(velocity.iter().any(|v| *v > 0.0) && velocity.iter().any(|v| *v < 0.0));
    assert_eq!(step.length_targets.len(), 10);
    for (k, (target, flow)) in step
        .length_targets
        .iter()
        .zip(&step.flow_targets)
        .enumerate()
    {
        let expected = start + velocity * ((k + 1) as f64 * h);
        assert!((target - expected).norm() < 1e-12);
        for i in 0..4 {
            let area = if velocity[i] > 0.0 {
                1.963e-3
            } else {
                1.348e-3
            };
            assert!((flow[i] - area * velocity[i]).abs() < 1e-12);
        }
    }
}

/// A linear arm: pose = (L_1, L_2, L_3), cylinder 4 moves nothing. The IK is then known in
/// closed form (L_dot = (x_dot, 0)), which isolates the horizon logic.
struct LinearArm;

impl CylinderKinematics for LinearArm {
    fn cylinder_min(&self) -> Vector4<f64> {
        Vector4::repeat(1.0)
    }
    fn cylinder_max(&self) -> Vector4<f64> {
        Vector4::repeat(2.0)
    }
    fn pose_and_jacobian(
        &self,
        lengths: &Vector4<f64>,
    ) -> Result<(Vector3<f64>, nalgebra::Matrix3x4<f64>), Error> {
        Ok((
            lengths.fixed_rows::<3>(0).into_owned(),
            nalgebra::Matrix3x4::identity(),
        ))
    }
}

#[test]
fn horizon_targets_stop_at_the_stroke() {
    let arm = LinearArm;
    // Cylinder 1 is 2 mm from its upper stop, extending at 0.15 m/s (1.5 mm per interval).
    let start = Vector4::new(2.0 - 0.002, 1.5, 1.5, 1.5);
    let mut config = config();
    config.null_space.enabled = false;
    config.limits.cartesian_min = [0.0; 3];
    config.limits.cartesian_max = [3.0; 3];
    let mut controller = IkController::new(config, areas(), &arm, &start).expect("valid");
    let step = controller
        .step(&arm, &Vector3::new(0.15, -0.1, 0.0), &start)
        .expect("valid");
    assert!((step.cylinder_velocity - Vector4::new(0.15, -0.1, 0.0, 0.0)).norm() < 1e-9);
    // Targets: 1.5 mm, then the remaining 0.5 mm, then held at the stop.
    assert!((step.length_targets[0][0] - (2.0 - 0.0005)).abs() < 1e-12);
    assert!(
        step.length_targets[1..]
            .iter()
            .all(|t| (t[0] - 2.0).abs() < 1e-12)
    );
    // Flows: A_C1 L_dot, then the partial step, then zero; the retracting cylinder uses A_C2.
    assert!((step.flow_targets[0][0] - 1.963e-3 * 0.15).abs() < 1e-12);
    assert!((step.flow_targets[1][0] - 1.963e-3 * 0.05).abs() < 1e-9);
    assert!(step.flow_targets[2..].iter().all(|q| q[0] == 0.0));
    assert!(
        step.flow_targets
            .iter()
            .all(|q| (q[1] + 1.348e-3 * 0.1).abs() < 1e-12)
    );
}

#[test]
fn resolving_the_horizon_follows_a_curved_trajectory_better_than_integrating() {
    let arm = PlanarArm::demo();
    let start = arm.middle();
    let h = IkConfig::default().interval;
    let start_pose = arm.pose(&start);
    // A circle of radius 0.3 m at 0.25 m/s, starting where the arm is.
    let radius = 0.3;
    let omega = 0.25 / radius;
    let trajectory: Vec<TaskReference> = (0..=10)
        .map(|k| {
            let angle = omega * k as f64 * h * 6.0; // fast turn to make curvature visible
            let centre = start_pose + Vector3::new(-radius, 0.0, 0.0);
            TaskReference {
                position: centre + Vector3::new(radius * angle.cos(), radius * angle.sin(), 0.0),
                velocity: Vector3::new(
                    -radius * omega * 6.0 * angle.sin(),
                    radius * omega * 6.0 * angle.cos(),
                    0.0,
                ),
            }
        })
        .collect();
    let mut errors = Vec::new();
    for mode in [HorizonMode::Integrate, HorizonMode::Resolve] {
        let mut config = config();
        config.horizon_mode = mode;
        config.limits.cartesian_velocity_max = [2.0; 3];
        config.limits.cylinder_velocity_max = [1.0; 4];
        let mut controller = IkController::new(config, areas(), &arm, &start).expect("valid");
        let step = controller
            .step_tracking(&arm, &trajectory, &start)
            .expect("valid");
        let end = arm.pose(&step.length_targets[9]);
        errors.push((end - trajectory[10].position).norm());
    }
    assert!(
        errors[1] < 0.5 * errors[0],
        "integrate {} resolve {}",
        errors[0],
        errors[1]
    );
}

#[test]
fn known_future_commands_reach_the_horizon_and_a_constant_future_is_the_plain_step() {
    // A command known to turn from +x to +z four steps ahead (a delayed operator command): with
    // the horizon re-solved, the last length target lands where the future commands lead
    // (4 h of x, then 6 h of z), not where holding the present command leads (10 h of x),
    // 6 h |x - z| away.
    let arm = PlanarArm::demo();
    let start = arm.middle();
    let mut config = config();
    config.horizon_mode = HorizonMode::Resolve;
    let h = config.interval;
    let x = Vector3::new(0.3, 0.0, 0.0);
    let z = Vector3::new(0.0, 0.3, 0.0);
    let apart = 6.0 * h * (x - z).norm();
    let future: Vec<Vector3<f64>> = (0..=10).map(|k| if k < 4 { x } else { z }).collect();
    let mut shaped = IkController::new(config.clone(), areas(), &arm, &start).expect("valid");
    let pose = arm.pose(&start);
    let step = shaped
        .step_with_future(&arm, &future, &start)
        .expect("valid")
        .clone();
    // The reference k steps ahead: the start pose plus h times the sum of commands[0..k].
    let ahead = pose + (x * 4.0 + z * 6.0) * h;
    let end = arm.pose(&step.length_targets[9]);
    assert!((end - ahead).norm() < 0.1 * apart, "{end} {ahead}");
    let mut plain = IkController::new(config.clone(), areas(), &arm, &start).expect("valid");
    let held = plain.step(&arm, &x, &start).expect("valid").clone();
    let held_end = arm.pose(&held.length_targets[9]);
    assert!(
        (held_end - (pose + x * 10.0 * h)).norm() < 0.1 * apart,
        "{held_end}"
    );
    assert!(
        (end - held_end).norm() > 0.8 * apart,
        "the turn is seen: {end} {held_end}"
    );
    // The present is the same either way: same reference, same first solution.
    assert_eq!(step.cylinder_velocity, held.cylinder_velocity);
    // A future that holds the present command is exactly the plain step.
    let mut constant = IkController::new(config, areas(), &arm, &start).expect("valid");
    let same = constant
        .step_with_future(&arm, &[x; 11], &start)
        .expect("valid")
        .clone();
    // (To rounding: the references ahead are summed step by step instead of extrapolated.)
    let largest = |a: &[Vector4<f64>], b: &[Vector4<f64>]| {
        a.iter()
            .zip(b)
            .map(|(p, q)| (p - q).amax())
            .fold(0.0, f64::max)
    };
    assert!(largest(&same.length_targets, &held.length_targets) < 1e-12);
    assert!(largest(&same.flow_targets, &held.flow_targets) < 1e-12);
    assert_eq!(constant.reference(), plain.reference());
    assert!(matches!(
        constant.step_with_future(&arm, &[], &start),
        Err(Error::EmptyReference)
    ));
    let mut bad = future;
    bad[5][1] = f64::NAN;
    assert!(constant.step_with_future(&arm, &bad, &start).is_err());
}

#[test]
fn bad_input_gives_an_error_and_the_safe_reference() {
    let arm = PlanarArm::demo();
    let start = arm.middle();
    let mut controller = IkController::new(config(), areas(), &arm, &start).expect("valid");
    let valid = controller
        .step(&arm, &Vector3::new(0.1, 0.0, 0.0), &start)
        .expect("valid")
        .valid;
    assert!(valid);

    let error = controller
        .step(&arm, &Vector3::new(f64::NAN, 0.0, 0.0), &start)
        .expect_err("NaN");
    assert!(
        matches!(
            error,
            Error::NonFinite {
                field: "command",
                index: 0,
                ..
            }
        ),
        "{error}"
    );
    let safe = controller.output();
    assert!(!safe.valid);
    assert_eq!(safe.cylinder_velocity, Vector4::zeros());
    assert!(safe.flow_targets.iter().all(|q| *q == Vector4::zeros()));
    assert!(safe.length_targets.iter().all(|l| *l == start));

    let mut measured = start;
    measured[2] = f64::INFINITY;
    let error = controller
        .step(&arm, &Vector3::zeros(), &measured)
        .expect_err("inf");
    assert!(error.to_string().contains("measured_lengths[2]"), "{error}");

    let mut outside = start;
    outside[1] = arm.max[1] + 0.01;
    let error = controller
        .step(&arm, &Vector3::zeros(), &outside)
        .expect_err("outside");
    assert!(
        matches!(error, Error::OutsideStroke { cylinder: 1, .. }),
        "{error}"
    );
    assert!(!controller.output().valid);
    // A measurement just outside (noise) is accepted and pulled back in.
    let mut noisy = start;
    noisy[1] = arm.max[1] + 0.0005;
    let step = controller
        .step(&arm, &Vector3::zeros(), &noisy)
        .expect("within tolerance");
    assert!(step.length_targets[0][1] <= arm.max[1] + 1e-12);

    assert!(matches!(
        controller.step_tracking(&arm, &[], &start),
        Err(Error::EmptyReference)
    ));
    assert!(
        CylinderAreas::new(Vector4::new(1e-3, 0.0, 1e-3, 1e-3), Vector4::repeat(1e-3)).is_err()
    );

    // A configured L_desired outside the stroke is refused, naming the field.
    let mut bad = config();
    let middle = arm.middle();
    bad.null_space.desired_lengths = Some([middle[0], arm.max[1] + 0.1, middle[2], middle[3]]);
    let error = IkController::new(bad, areas(), &arm, &start).expect_err("outside the stroke");
    assert!(
        error.to_string().contains("null_space.desired_lengths[1]"),
        "{error}"
    );
    assert!(
        controller
            .set_desired_lengths(&Vector4::repeat(f64::NAN))
            .is_err()
    );
    assert!(controller.set_desired_lengths(&middle).is_ok());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// From random configurations and random commands up to twice the limits, the closed loop
    /// never leaves the stroke box and the references respect the cylinder velocity limit.
    #[test]
    fn random_commands_respect_stroke_and_velocity_limits(
        fraction in proptest::array::uniform4(0.0f64..1.0),
        command in proptest::array::uniform3(-1.0f64..1.0),
        mode in prop_oneof![Just(ControlMode::AllTaskDof), Just(ControlMode::LinearPitchFree), Just(ControlMode::ToolFrame)],
        horizon_mode in prop_oneof![Just(HorizonMode::Integrate), Just(HorizonMode::Resolve)],
    ) {
        let arm = PlanarArm::demo();
        let start = arm.min + (arm.max - arm.min).component_mul(&Vector4::from(fraction));
        let mut config = config();
        config.mode = mode;
        config.horizon_mode = horizon_mode;
        let limit = config.limits.cylinder_velocity_max[0];
        let mut controller = IkController::new(config, areas(), &arm, &start).expect("valid");
        let mut lengths = start;
        let h = controller.config().interval;
        for _ in 0..100 {
            let step = controller.step(&arm, &Vector3::from(command), &lengths).expect("valid");
            for i in 0..4 {
                prop_assert!(step.cylinder_velocity[i].abs() <= limit + 1e-9);
                for target in &step.length_targets {
                    prop_assert!(target[i] <= arm.max[i] + 1e-9 && target[i] >= arm.min[i] - 1e-9);
                }
            }
            lengths += step.cylinder_velocity * h;
            for i in 0..4 {
                prop_assert!(lengths[i] <= arm.max[i] + 1e-9 && lengths[i] >= arm.min[i] - 1e-9);
            }
        }
    }
}

#[test]
fn pitch_free_with_a_cylinder_at_its_stop_keeps_x_z_when_the_task_rows_outweigh_the_null_space() {
    // Pitch free (S = diag(1, 1, 0)): x and z from four cylinders, a two-dimensional null space.
    // With cylinder 4 at its lower stop and a command whose minimum-norm solution retracts it,
    // cylinders 1-3 can still make x and z, but only with motion the null-space term prices:
    // the stop breaks the split of L_dot into task and null-space parts, and the QP trades the
    // task (rows weighted W_t^2) against the null-space term (W) at those prices. With the
    // thesis's unit task weights and W = diag(100, 100, 1, 100) the null space wins and the
    // tool leaves its path; rows weighted 1000 (W_t^2 a hundred times max W) keep it.
    let arm = PlanarArm::demo();
    let mut start = arm.middle();
    start[3] = arm.min[3];
    let (_, jacobian) = arm.pose_and_jacobian(&start).expect("defined");
    // The x/z motion of cylinder 4 alone retracting at 0.05 m/s.
    let retract = jacobian.column(3) * -0.05;
    let command = Vector3::new(retract[0], retract[1], 0.0);
    assert!(command.norm() > 0.005, "{command}");
    let path_rate_error = |task_weight: f64| {
        let mut config = config();
        config.mode = ControlMode::LinearPitchFree;
        config.null_space.weights = [100.0, 100.0, 1.0, 100.0];
        config.task_weights = [task_weight, task_weight, 0.1];
        // Cylinders 1 and 2 50 mm from their desired lengths, as after a stretch of path.
        let desired = start + Vector4::new(0.05, -0.05, 0.0, 0.0);
        config.null_space.desired_lengths = Some(desired.into());
        let mut controller = IkController::new(config, areas(), &arm, &start).expect("valid");
        let step = controller.step(&arm, &command, &start).expect("valid");
        assert_eq!(
            step.report.cylinders[3],
            Binding::Lower(LimitKind::Position),
            "cylinder 4 held at its stop"
        );
        let realised = step.task_velocity;
        (realised[0] - command[0]).hypot(realised[1] - command[1])
    };
    let (unit, heavy) = (path_rate_error(1.0), path_rate_error(1000.0));
    // 1 mm/s off the path is 10 mm in 10 s, which the CLIK feedback then fights.
    assert!(
        unit > 1e-3,
        "unit task weights: {:.2} mm/s off the path",
        unit * 1e3
    );
    assert!(
        heavy < unit / 100.0,
        "task rows 1000: {:.4} mm/s, unit: {:.2} mm/s",
        heavy * 1e3,
        unit * 1e3
    );
}
