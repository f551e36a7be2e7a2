//! The unified task-space MPC against independent truth: its stage matrices against
//! finite differences of the forward kinematics, its input against a hand-built finite-horizon
//! LQR when no constraint is active and the kinematics is linear, and its closed loop against a
//! constant flow bias (no steady error).

mod common;

use arm_control::arm_kinematics::Robot;
use arm_control::ik_qp::{CylinderKinematics, Error as IkError};
use arm_control::mpc_core::nalgebra::{DMatrix, DVector};
use arm_control::mpc_core::{Backend, SolverSettings};
use arm_control::path::{PathPlan, TaskPath, Waypoint};
use arm_control::unified::{Linearisation, NX, ONE, POSE, TaskModel};
use arm_control::{
    Controller, ControllerConfig, MachineModel, OperatorCommand, UnifiedController,
    UnifiedSettings, ValveCommand,
};
use common::{H, StandIn, config, hydraulics};
use nalgebra::{Matrix3x4, Vector3, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A uniform sample in `[low, high)`.
fn uniform(rng: &mut ChaCha8Rng, low: f64, high: f64) -> f64 {
    low + (high - low) * (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// The cylinder lengths one interval after `x = (L, Q)` under `u` and the flow offset `w`, from
/// the discrete stage matrix rows (what the stage's pose rows are composed with).
fn next_lengths(a: &DMatrix<f64>, b: &DMatrix<f64>, x: &[f64; 8], u: &[f64; 4]) -> Vector4<f64> {
    Vector4::from_fn(|i, _| {
        a[(i, ONE)]
            + (0..8).map(|j| a[(i, j)] * x[j]).sum::<f64>()
            + (0..4).map(|j| b[(i, j)] * u[j]).sum::<f64>()
    })
}

#[test]
fn stage_pose_rows_are_the_derivative_of_the_forward_kinematics() {
    let robot = Robot::default_machine();
    let machine = MachineModel::new(&robot, &hydraulics(), &config().mpc).expect("machine");
    let model = TaskModel::new(&machine, H).expect("model");
    let (min, max) = (robot.cylinder_min(), robot.cylinder_max());
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let (mut a, mut b) = (DMatrix::zeros(NX, NX), DMatrix::zeros(NX, 4));
    let mut checked = 0;
    while checked < 25 {
        let lengths =
            Vector4::from_fn(|i, _| min[i] + (max[i] - min[i]) * uniform(&mut rng, 0.1, 0.9));
        let x: [f64; 8] = std::array::from_fn(|j| {
            if j < 4 {
                lengths[j]
            } else {
                uniform(&mut rng, -1.5e-4, 1.5e-4)
            }
        });
        let u: [f64; 4] = std::array::from_fn(|_| uniform(&mut rng, -2e-4, 2e-4));
        let w = Vector4::from_fn(|_, _| uniform(&mut rng, -2e-5, 2e-5));
        let flows = Vector4::from_fn(|i, _| x[4 + i]);
        let pattern = TaskModel::pattern(&flows);
        // The lengths expected at the end of the interval, where the stage is linearised.
        let at_lengths = model.predict_lengths(pattern, &lengths, &flows, &u, &w);
        let Ok(at) = Linearisation::at(&robot, &at_lengths) else {
            continue;
        };
        model.write_stage(pattern, &w, &at, &mut a, &mut b);
        assert!((next_lengths(&a, &b, &x, &u) - at_lengths).norm() < 1e-12);
        // At the linearisation point the pose rows give the pose itself.
        let pose_of = |x: &[f64; 8], u: &[f64; 4]| -> Vector3<f64> {
            Vector3::from_fn(|r, _| {
                a[(POSE + r, ONE)]
                    + (0..8).map(|j| a[(POSE + r, j)] * x[j]).sum::<f64>()
                    + (0..4).map(|j| b[(POSE + r, j)] * u[j]).sum::<f64>()
            })
        };
        let fk = |l: &Vector4<f64>| robot.evaluate(l).expect("inside the domain").pose;
        assert!((pose_of(&x, &u) - fk(&at_lengths)).norm() < 1e-10);
        // Each column against a central difference of FK(L_next(x, u)).
        for j in 0..12 {
            let eps = if j < 4 { 1e-6 } else { 1e-9 };
            let (mut xp, mut xm, mut up, mut um) = (x, x, u, u);
            if j < 8 {
                xp[j] += eps;
                xm[j] -= eps;
            } else {
                up[j - 8] += eps;
                um[j - 8] -= eps;
            }
            let difference = (fk(&next_lengths(&a, &b, &xp, &up))
                - fk(&next_lengths(&a, &b, &xm, &um)))
                / (2.0 * eps);
            let column = Vector3::from_fn(|r, _| {
                if j < 8 {
                    a[(POSE + r, j)]
                } else {
                    b[(POSE + r, j - 8)]
                }
            });
            let scale = difference.norm().max(1e-3);
            assert!(
                (column - difference).norm() <= 1e-5 * scale,
                "column {j} at {lengths:?}: matrix {column:?}, finite difference {difference:?}"
            );
        }
        checked += 1;
    }
}

/// A linear stand-in for the forward kinematics: pose = C L + d.
#[derive(Debug, Clone)]
struct LinearKinematics {
    c: Matrix3x4<f64>,
    d: Vector3<f64>,
    min: Vector4<f64>,
    max: Vector4<f64>,
}

impl CylinderKinematics for LinearKinematics {
    fn cylinder_min(&self) -> Vector4<f64> {
        self.min
    }
    fn cylinder_max(&self) -> Vector4<f64> {
        self.max
    }
    fn pose_and_jacobian(
        &self,
        lengths: &Vector4<f64>,
    ) -> Result<(Vector3<f64>, Matrix3x4<f64>), IkError> {
        Ok((self.c * lengths + self.d, self.c))
    }
}

/// Settings under which no limit binds: wide valve, pump, velocity and cartesian limits.
fn unconstrained_config() -> ControllerConfig {
    let mut config = config();
    config.mpc.valve_flow_limit = Some(0.05);
    config.mpc.pump_flow_limit = 1.0;
    config.ik.limits.cylinder_velocity_max = [100.0; 4];
    config.ik.limits.cartesian_min = [-20.0; 3];
    config.ik.limits.cartesian_max = [20.0; 3];
    config.ik.limits.cartesian_velocity_max = [1.0; 3];
    config
}

/// The finite-horizon LQR of the unified cost on the first-order model, built by hand: each
/// cylinder's exact discrete model, Q' = e Q + (1 - e) u and
/// L' = L + tau (1 - e) Q / A + (h - tau (1 - e)) u / A with e = exp(-h / tau), the
/// predictions stacked, and the normal equations of the weighted least-squares problem solved
/// by Cholesky. Returns u_0.
#[allow(clippy::too_many_arguments)]
fn hand_built_lqr(
    machine: &MachineModel,
    kin: &LinearKinematics,
    weights: (&[f64; 3], &[f64; 4], f64, f64, f64),
    horizon: usize,
    x0: (&Vector4<f64>, &Vector4<f64>),
    u_prev: &[f64; 4],
    references: &[Vector3<f64>],
    desired: &Vector4<f64>,
) -> [f64; 4] {
    let (task, secondary, flow_w, r_w, s_w) = weights;
    let n_u = 4 * horizon;
    // Rows: per stage 3 pose, 4 lengths, 4 flows; per input 4 R rows and 4 S rows.
    let rows = horizon * 11 + 2 * n_u;
    let mut m = DMatrix::<f64>::zeros(rows, n_u);
    let mut rhs = DVector::<f64>::zeros(rows);
    // Free response and input effects, per cylinder (the cylinders are independent).
    let mut row = 0;
    for k in 1..=horizon {
        // Lengths and flows at stage k: L_k = L_free + sum_j G_L[k-1-j] u_j.
        let mut l_free = Vector4::zeros();
        let mut q_free = Vector4::zeros();
        let mut gl = vec![[0.0; 4]; k]; // gl[j][i]: d L_k,i / d u_j,i
        let mut gq = vec![[0.0; 4]; k];
        for i in 0..4 {
            let model = &machine.models[i];
            let (tau, area) = (model.valve_time_constant, model.cap_area);
            let e = (-H / tau).exp();
            let (mut l, mut q) = (x0.0[i], x0.1[i]);
            for _ in 0..k {
                l += tau * (1.0 - e) / area * q;
                q *= e;
            }
            l_free[i] = l;
            q_free[i] = q;
            for (j, (gl_j, gq_j)) in gl.iter_mut().zip(gq.iter_mut()).enumerate() {
                // u_j acts from step j on: its effect after (k - j) steps.
                let (mut l, mut q) = ((H - tau * (1.0 - e)) / area, 1.0 - e);
                for _ in j + 1..k {
                    l += tau * (1.0 - e) / area * q;
                    q *= e;
                }
                gl_j[i] = l;
                gq_j[i] = q;
            }
        }
        for r in 0..3 {
            let sw = task[r].sqrt();
            for j in 0..k {
                for i in 0..4 {
                    m[(row, 4 * j + i)] = sw * kin.c[(r, i)] * gl[j][i];
                }
            }
            rhs[row] = sw * (references[k - 1][r] - (kin.c * l_free + kin.d)[r]);
            row += 1;
        }
        for i in 0..4 {
            let sw = secondary[i].sqrt();
            for j in 0..k {
                m[(row, 4 * j + i)] = sw * gl[j][i];
            }
            rhs[row] = sw * (desired[i] - l_free[i]);
            row += 1;
        }
        for i in 0..4 {
            let sw = flow_w.sqrt();
            for j in 0..k {
                m[(row, 4 * j + i)] = sw * gq[j][i];
            }
            rhs[row] = -sw * q_free[i];
            row += 1;
        }
    }
    for j in 0..n_u {
        m[(row, j)] = r_w.sqrt();
        row += 1;
    }
    for k in 0..horizon {
        for i in 0..4 {
            m[(row, 4 * k + i)] = s_w.sqrt();
            if k == 0 {
                rhs[row] = s_w.sqrt() * u_prev[i];
            } else {
                m[(row, 4 * (k - 1) + i)] = -s_w.sqrt();
            }
            row += 1;
        }
    }
    let normal = m.transpose() * &m;
    let solution = normal
        .cholesky()
        .expect("positive definite")
        .solve(&(m.transpose() * rhs));
    std::array::from_fn(|i| solution[i])
}

fn lqr_case(backend: Backend) {
    let robot = Robot::default_machine();
    let mut config = unconstrained_config();
    config.mpc.solver = SolverSettings {
        backend,
        tolerance: 1e-10,
        ..SolverSettings::default()
    };
    let mut machine = MachineModel::new(&robot, &hydraulics(), &config.mpc).expect("machine");
    // One area per cylinder: the model is then the same for either flow direction, linear.
    for model in &mut machine.models {
        model.area_ratio = 1.0;
    }
    for i in 0..4 {
        machine.flow_lower[i] = -machine.flow_upper[i];
    }
    let kin = LinearKinematics {
        c: Matrix3x4::new(
            1.2, -0.4, 0.3, 0.1, 0.5, 1.1, -0.6, 0.2, 0.3, -0.8, 1.5, 2.0,
        ),
        d: Vector3::new(0.4, -1.0, 0.2),
        min: robot.cylinder_min(),
        max: robot.cylinder_max(),
    };
    let settings = UnifiedSettings {
        disturbance_gain: 0.0,
        flow_weight: 1e3,
        ..UnifiedSettings::default()
    };
    let mut controller = UnifiedController::with_kinematics(
        config.clone(),
        settings.clone(),
        machine.clone(),
        kin.clone(),
    )
    .expect("controller");
    // Mid-stroke, so that no stroke limit comes near over the run.
    let start: [f64; 4] = ((robot.cylinder_min() + robot.cylinder_max()) * 0.5).into();
    let mut plant = StandIn::at(start);
    for model in &mut plant.models {
        model.area_ratio = 1.0;
    }
    controller.reset(&plant.measure()).expect("starts");
    let desired = Vector4::from(start);
    let secondary: [f64; 4] =
        std::array::from_fn(|i| settings.secondary_weight * config.ik.null_space.weights[i]);
    let horizon = config.mpc.horizon;
    let command = Vector3::new(0.05, -0.03, 0.02);
    let mut reference = kin.c * desired + kin.d;
    let mut u_prev = [0.0; 4];
    let mut largest_difference: f64 = 0.0;
    for step in 0..30 {
        // The controller's model valve equals the stand-in's (same lag): x0 = (L, Q) exactly.
        let lengths = Vector4::from(plant.lengths);
        let flows = Vector4::from(plant.flows);
        let references: Vec<Vector3<f64>> = (1..=horizon)
            .map(|k| reference + command * (k as f64 * H))
            .collect();
        let expected = hand_built_lqr(
            &machine,
            &kin,
            (
                &settings.task_weight,
                &secondary,
                settings.flow_weight,
                config.mpc.input_weight,
                config.mpc.rate_weight,
            ),
            horizon,
            (&lengths, &flows),
            &u_prev,
            &references,
            &desired,
        );
        let out = *controller.step(
            step as f64 * H,
            &plant.measure(),
            &OperatorCommand::new(command.into()),
        );
        assert!(controller.report().mpc_solved, "step {step}");
        assert!(controller.report().mpc_slack < 1e-9, "no soft limit binds");
        let scale = expected.iter().fold(0.0_f64, |m, u| m.max(u.abs()));
        assert!(scale > 1e-6, "the command moves the arm");
        for i in 0..4 {
            let difference = (out.flows[i] - expected[i]).abs() / scale;
            largest_difference = largest_difference.max(difference);
            assert!(
                difference < 1e-5,
                "step {step}, valve {i}: controller {:?}, LQR {expected:?}",
                out.flows
            );
        }
        // The stand-in integrates the first-order model in small steps, not exactly: carry
        // the model's exact valve state to keep x0 identical to the controller's.
        plant.run(&out, H);
        for i in 0..4 {
            let e = (-H / machine.models[i].valve_time_constant).exp();
            plant.flows[i] = e * flows[i] + (1.0 - e) * out.flows[i];
        }
        u_prev = out.flows;
        reference += command * H;
    }
    assert!(largest_difference < 1e-5);
}

#[test]
fn unconstrained_with_linear_kinematics_it_is_the_hand_built_lqr() {
    lqr_case(Backend::ActiveSet);
    lqr_case(Backend::Riccati);
}

/// The stand-in machine with a constant flow offset on every cylinder (leakage, a valve bias):
/// L' = (Q + b) / A.
/// The settings with the motion residual's stop out of the way: a constant flow bias is the
/// disturbance these tests put on the stand-in (the integral action's job), which the
/// supervisor would rightly report as a cylinder that does not do what its valve is told.
fn biased_config() -> arm_control::ControllerConfig {
    let mut config = config();
    config.supervisor.residual_fast_m = 1.0;
    config.supervisor.residual_slow_m = 1.0;
    config
}

fn biased_run(gain: f64, bias: [f64; 4]) -> (f64, [f64; 4]) {
    let robot = Robot::default_machine();
    let settings = UnifiedSettings {
        disturbance_gain: gain,
        ..UnifiedSettings::default()
    };
    let mut controller = UnifiedController::new(biased_config(), settings, &robot, &hydraulics())
        .expect("controller");
    let mut plant = StandIn::at(robot.home_lengths().into());
    controller.reset(&plant.measure()).expect("starts");
    let mut flows_sent = ValveCommand::default();
    let steps = (12.0 / H) as usize;
    for k in 0..steps {
        let t = k as f64 * H;
        // 1 s of motion, then hold: the target is where the integrated command stopped.
        let velocity = if t < 1.0 { [0.05, 0.03, 0.0] } else { [0.0; 3] };
        flows_sent = *controller.step(t, &plant.measure(), &OperatorCommand::new(velocity));
        assert!(common::admissible_flows(&controller, &flows_sent.flows));
        // The bias acts on the lengths, not through the valve: integrated beside it.
        plant.run(&flows_sent, H);
        for i in 0..4 {
            let area = plant.models[i].scheduled_area(bias[i]);
            plant.lengths[i] += H * bias[i] / area;
        }
    }
    let pose = robot
        .evaluate(&Vector4::from(plant.lengths))
        .expect("inside")
        .pose;
    let error = (controller.reference() - pose).xy().norm();
    (error, flows_sent.flows)
}

#[test]
fn a_constant_flow_bias_leaves_no_steady_error() {
    let bias = [-2.0e-5, 1.5e-5, -1.0e-5, 1.0e-5]; // about 1 L/min each
    let (error, flows) = biased_run(UnifiedSettings::default().disturbance_gain, bias);
    assert!(
        error < 5e-5,
        "steady error {error} m with the disturbance model"
    );
    // It holds the arm by sending the flow whose velocity cancels the bias's.
    let models = common::StandIn::at([0.0; 4]).models;
    for i in 0..4 {
        let m = &models[i];
        let drift = bias[i] / m.scheduled_area(bias[i]);
        assert!(
            (flows[i] / m.scheduled_area(flows[i]) + drift).abs() < 0.05 * drift.abs(),
            "valve {i}: {} against the bias {}",
            flows[i],
            bias[i]
        );
    }
    // Without it the same bias leaves an error (the test can fail).
    let (error_without, _) = biased_run(0.0, bias);
    assert!(
        error_without > 10.0 * error.max(1e-5),
        "without the disturbance model {error_without} m, with {error} m"
    );
}

/// The stand-in machine (with the flow offset `bias` as in [`biased_run`]) under the unified
/// controller of `settings`: every valve command sent, and the final tool error against the
/// controller's reference \[m\].
fn run_with_settings(settings: UnifiedSettings, bias: [f64; 4]) -> (Vec<[f64; 4]>, f64) {
    let robot = Robot::default_machine();
    let mut controller = UnifiedController::new(biased_config(), settings, &robot, &hydraulics())
        .expect("controller");
    let mut plant = StandIn::at(robot.home_lengths().into());
    controller.reset(&plant.measure()).expect("starts");
    let mut sent = Vec::new();
    for k in 0..(6.0 / H) as usize {
        let t = k as f64 * H;
        let velocity = if t < 1.0 { [0.05, 0.03, 0.0] } else { [0.0; 3] };
        let flows = *controller.step(t, &plant.measure(), &OperatorCommand::new(velocity));
        assert!(common::admissible_flows(&controller, &flows.flows));
        sent.push(flows.flows);
        plant.run(&flows, H);
        for i in 0..4 {
            let area = plant.models[i].scheduled_area(bias[i]);
            plant.lengths[i] += H * bias[i] / area;
        }
    }
    let pose = robot
        .evaluate(&Vector4::from(plant.lengths))
        .expect("inside")
        .pose;
    (sent, (controller.reference() - pose).xy().norm())
}

#[test]
fn open_loop_the_measurement_feeds_nothing_back() {
    // `open_loop`: every QP starts from the model's own prediction. On the stand-in (which is
    // the model) the prediction is the measurement up to the integration, so it tracks as the
    // closed loop; under a flow bias it sends exactly the commands of the unbiased run (the
    // measurement reaches no command) and the tool drifts by the integrated bias, which the
    // closed loop with its disturbance model removes.
    let open = UnifiedSettings {
        open_loop: true,
        disturbance_gain: 0.0,
        ..UnifiedSettings::default()
    };
    let bias = [-2.0e-5, 1.5e-5, -1.0e-5, 1.0e-5];
    let (free, free_error) = run_with_settings(open.clone(), [0.0; 4]);
    let (biased, biased_error) = run_with_settings(open, bias);
    assert_eq!(
        free, biased,
        "the open loop's commands depend on the measurement"
    );
    let (_, closed_error) = run_with_settings(UnifiedSettings::default(), bias);
    eprintln!(
        "open loop: {free_error:e} m without bias, {biased_error:e} m with; closed loop {closed_error:e} m"
    );
    assert!(free_error < 1e-3, "open loop without bias: {free_error} m");
    // 6 s of a 0.6-1.3 mm/s drift per cylinder: millimetres at the tool.
    assert!(
        biased_error > 1e-3,
        "open loop under bias: {biased_error} m"
    );
    assert!(biased_error > 10.0 * closed_error.max(1e-5));
    // The open loop needs the disturbance model off, and says so.
    let e = UnifiedController::new(
        config(),
        UnifiedSettings {
            open_loop: true,
            ..UnifiedSettings::default()
        },
        &Robot::default_machine(),
        &hydraulics(),
    )
    .expect_err("refused")
    .to_string();
    assert!(
        e.contains("controller.disturbance_gain") && e.contains("open_loop"),
        "{e}"
    );
}

#[test]
fn on_a_predefined_path_the_reference_is_the_path_and_the_tool_follows_it() {
    // The joystick stays neutral: every motion comes from the path. The controller's
    // reference after each step is the path compiled independently at the start pose, and
    // the stand-in machine's tool ends within 1 mm of the path's last waypoint.
    let path = TaskPath {
        hold_start_s: 0.1,
        waypoints: vec![
            Waypoint {
                offset: [0.05, 0.03, 0.0],
                speed_m_s: 0.1,
                pitch_rate_rad_s: 0.2,
                hold_s: 0.0,
            },
            Waypoint {
                offset: [0.0, 0.0, 0.0],
                speed_m_s: 0.1,
                pitch_rate_rad_s: 0.2,
                hold_s: 1.5,
            },
        ],
        acceleration_m_s2: 0.5,
        pitch_acceleration_rad_s2: 1.0,
    };
    let mut config = config();
    config.path = Some(path.clone());
    let robot = Robot::default_machine();
    let mut controller =
        UnifiedController::new(config, UnifiedSettings::default(), &robot, &hydraulics())
            .expect("controller");
    let mut plant = StandIn::at(robot.home_lengths().into());
    controller.reset(&plant.measure()).expect("starts");
    let start = *controller.reference();
    let plan = PathPlan::new(&path, start);
    let steps = ((plan.duration() + 0.5) / H) as usize;
    let mut moved = 0.0f64;
    for k in 0..steps {
        let t = k as f64 * H;
        let flows = *controller.step(t, &plant.measure(), &OperatorCommand::NEUTRAL);
        assert!(common::admissible_flows(&controller, &flows.flows));
        let (now, velocity) = plan.sample(k as f64 * H);
        let expected = now + velocity * H;
        assert!(
            (controller.reference() - expected).amax() < 1e-12,
            "step {k}: reference {:?}, path {expected:?}",
            controller.reference()
        );
        moved = moved.max((now - start).xy().norm());
        plant.run(&flows, H);
    }
    assert!(moved > 0.05, "the path moved the reference {moved} m");
    let pose = robot
        .evaluate(&Vector4::from(plant.lengths))
        .expect("inside")
        .pose;
    let end = plan.sample(plan.duration()).0;
    assert!(
        (pose - end).xy().norm() < 1e-3,
        "tool {pose:?}, path's end {end:?}"
    );
}
