//! Time of one whole control step and of the whole closed-loop square.
//!
//! - `control_step/<backend>`: one [`CartesianController::step`] (supervisor, estimator,
//!   CLIK-QP, MPC data update and solve, flow guard) on the measurements and operator commands
//!   of the nominal square (`scenarios/square/nominal.ron`), recorded once from the closed loop
//!   with the scenario's own controller, and replayed to a controller of each MPC backend
//!   (`active-set`: `Backend::ActiveSet`, what the default `Backend::Auto` runs here;
//!   `riccati`: the interior point, the default before). Replaying the
//!   recorded inputs makes every backend step through the same sequence.
//! - `control_step/unified`: one step of the unified task-space MPC, replayed from
//!   its own closed loop of `scenarios/square/unified.ron`.
//! - `closed_loop/nominal_square`: `closed_loop::run` of the whole nominal square (controller,
//!   stiff plant, sensors, records), one iteration per run.
//!
//! Before the criterion runs, a report prints per backend the per-step wall-clock p50/p99/max of
//! the control step, timed interleaved step by step (so that load from other processes hits all
//! alike), with each median's ratio to the default's; and the closed loop's median time per
//! simulated second and its real-time factor, split into controller and plant from the loop's
//! own per-step timers; then the closed loop of the nominal square and of the square without
//! rate penalty on the plant with the scenarios' default `SolverSettings::closed_loop()`
//! (ROS34PW2), hydro-model's default (TR-BDF2) and `SolverSettings::fast()`, each against a run on a tight
//! reference plant (ESDIRK3(4), rtol 1e-9): wall time per simulated second, plant time per step,
//! worst cylinder-position and tool-position differences.
//!
//! `cargo bench -p sim-harness --bench closed_loop`

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

use arm_control::supervisor::Event;
use arm_control::{
    CartesianController, Controller, Measurement, OperatorCommand, StepReport, ValveCommand,
};
use criterion::{Criterion, criterion_group, criterion_main};
use hydro_model::{IntegrationMethod, SolverSettings};
use mpc_core::Backend;
use sim_harness::closed_loop;
use sim_harness::plant::SimulatedMachine;
use sim_harness::scenario::Setup;

/// A square case of the workspace's scenarios (`scenarios/square/<name>.ron`).
fn load(name: &str) -> Setup {
    let path: PathBuf = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../../scenarios/square/{name}.ron"))
        .components()
        .collect();
    Setup::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The nominal square.
fn nominal() -> Setup {
    load("nominal")
}

/// A controller that records what it is given and passes everything to the wrapped one.
struct Recorder {
    inner: Box<dyn Controller>,
    inputs: Vec<(f64, Measurement, OperatorCommand)>,
}

impl Controller for Recorder {
    fn reset(&mut self, measurement: &Measurement) -> arm_control::Result<()> {
        self.inner.reset(measurement)
    }

    fn step(
        &mut self,
        t: f64,
        measurement: &Measurement,
        command: &OperatorCommand,
    ) -> &ValveCommand {
        self.inputs.push((t, *measurement, *command));
        self.inner.step(t, measurement, command)
    }

    fn report(&self) -> &StepReport {
        self.inner.report()
    }

    fn events(&self) -> &[Event] {
        self.inner.events()
    }

    fn desired_lengths(&self) -> [f64; 4] {
        self.inner.desired_lengths()
    }

    fn set_solver_limits(
        &mut self,
        time_limit_s: Option<f64>,
        max_iterations: Option<u32>,
    ) -> arm_control::Result<()> {
        self.inner.set_solver_limits(time_limit_s, max_iterations)
    }

    fn operator_stop(&mut self) {
        self.inner.operator_stop();
    }

    fn release_operator_stop(&mut self, command: &OperatorCommand) -> bool {
        self.inner.release_operator_stop(command)
    }

    fn operator_stop_latched(&self) -> bool {
        self.inner.operator_stop_latched()
    }
}

/// The recorded inputs of the nominal square, with the machine's first measurement.
struct Recording {
    setup: Setup,
    first: Measurement,
    inputs: Vec<(f64, Measurement, OperatorCommand)>,
}

fn record() -> Recording {
    record_case(nominal())
}

/// The recorded inputs of `setup`'s closed loop with the controller it selects.
fn record_case(setup: Setup) -> Recording {
    let mut machine = SimulatedMachine::new(&setup).expect("machine");
    let first = machine.first_measurement();
    let inner = closed_loop::selected_controller(&setup, &mut machine).expect("controller");
    let mut recorder = Recorder {
        inner,
        inputs: Vec::new(),
    };
    let result =
        closed_loop::run_with(&setup, &mut machine, &mut recorder, &mut |_| {}).expect("run");
    assert!(
        result.summary.completed,
        "{} completes",
        setup.scenario.name
    );
    Recording {
        setup,
        first,
        inputs: recorder.inputs,
    }
}

/// The backends compared: (bench id, backend). The first is the default (`Backend::Auto`
/// takes the active set on this problem).
fn backends() -> [(&'static str, Backend); 2] {
    [
        ("active-set", Backend::ActiveSet),
        ("riccati", Backend::Riccati),
    ]
}

/// A controller of the recording's scenario with `backend`, started as the closed loop starts.
fn controller(rec: &Recording, backend: Backend) -> CartesianController {
    let mut config = rec.setup.scenario.controller_config();
    config.mpc.solver.backend = backend;
    let mut c = CartesianController::new(config, &rec.setup.robot, &rec.setup.nominal_hydraulics)
        .expect("controller");
    c.reset_at(&rec.first, &rec.setup.initial_lengths)
        .expect("start");
    c
}

/// A fresh controller of the recording's scenario as it selects it (the unified MPC for
/// `unified.ron`), started as the closed loop starts.
fn selected(rec: &Recording) -> Box<dyn Controller> {
    let mut machine = SimulatedMachine::new(&rec.setup).expect("machine");
    closed_loop::selected_controller(&rec.setup, &mut machine).expect("controller")
}

/// The unified MPC's control step (goal: p99 <= 1 ms), replayed from its own closed
/// loop of `scenarios/square/unified.ron`, interleaved step by step with the cascade's default
/// on the nominal square's recording.
fn report_unified(unified: &Recording, cascade: &Recording) {
    let mut u = selected(unified);
    let mut c = controller(cascade, Backend::ActiveSet);
    let steps = unified.inputs.len().min(cascade.inputs.len());
    let (mut tu, mut tc) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
    for k in 0..steps {
        let (t, m, cmd) = &unified.inputs[k];
        let start = Instant::now();
        black_box(u.step(*t, m, cmd));
        tu.push(start.elapsed().as_secs_f64() * 1e6);
        let (t, m, cmd) = &cascade.inputs[k];
        let start = Instant::now();
        black_box(c.step(*t, m, cmd));
        tc.push(start.elapsed().as_secs_f64() * 1e6);
    }
    tu.sort_by(f64::total_cmp);
    tc.sort_by(f64::total_cmp);
    println!("control step, unified MPC against the cascade ({steps} steps each, interleaved):");
    println!("| controller | p50 [us] | p99 [us] | max [us] | p50 / cascade |");
    println!("|---|---|---|---|---|");
    for (id, t) in [("cascade (active set)", &tc), ("unified", &tu)] {
        println!(
            "| {id} | {:.1} | {:.1} | {:.1} | {:.2} |",
            percentile(t, 0.5),
            percentile(t, 0.99),
            t[t.len() - 1],
            percentile(t, 0.5) / percentile(&tc, 0.5)
        );
    }
    println!();
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

/// The interleaved report of the control step, and the closed loop's split.
fn report(rec: &Recording) {
    let list = backends();
    let mut controllers: Vec<CartesianController> =
        list.iter().map(|(_, b)| controller(rec, *b)).collect();
    let mut times = vec![Vec::with_capacity(rec.inputs.len()); list.len()];
    for (t, m, c) in &rec.inputs {
        for (j, ctrl) in controllers.iter_mut().enumerate() {
            let start = Instant::now();
            black_box(ctrl.step(*t, m, c));
            times[j].push(start.elapsed().as_secs_f64() * 1e6);
        }
    }
    println!(
        "\ncontrol step, nominal square ({} steps, interleaved):",
        rec.inputs.len()
    );
    println!("| backend | p50 [us] | p99 [us] | max [us] | p50 / default |");
    println!("|---|---|---|---|---|");
    let mut default_p50 = f64::NAN;
    for (j, (id, _)) in list.iter().enumerate() {
        let mut sorted = times[j].clone();
        sorted.sort_by(f64::total_cmp);
        let p50 = percentile(&sorted, 0.5);
        if j == 0 {
            default_p50 = p50;
        }
        println!(
            "| {id} | {p50:.1} | {:.1} | {:.1} | {:.2} |",
            percentile(&sorted, 0.99),
            sorted[sorted.len() - 1],
            p50 / default_p50
        );
    }

    let mut walls = Vec::new();
    let mut split = (0.0, 0.0, 0.0);
    let simulated = rec.inputs.len() as f64 * rec.setup.scenario.control_interval_s;
    for _ in 0..3 {
        let start = Instant::now();
        let result = closed_loop::run(&rec.setup, &mut |_| {}).expect("run");
        walls.push(start.elapsed().as_secs_f64());
        let n = result.records.len() as f64;
        split = result.records.iter().fold((0.0, 0.0, 0.0), |s, r| {
            (s.0 + r.ik_us / n, s.1 + r.mpc_us / n, s.2 + r.plant_us / n)
        });
    }
    walls.sort_by(f64::total_cmp);
    let wall = walls[walls.len() / 2];
    println!(
        "\nclosed loop, nominal square ({simulated:.1} s simulated): median of 3 runs {:.3} s wall, {:.1} ms per simulated second, {:.1} times real time; mean per step: IK {:.1} us, MPC {:.1} us, plant {:.1} us\n",
        wall,
        wall / simulated * 1e3,
        simulated / wall,
        split.0,
        split.1,
        split.2
    );
}

/// The plant's integrator settings compared in the closed loop: the scenarios' default
/// `plant_solver` (`SolverSettings::closed_loop()`, ROS34PW2), hydro-model's default (TR-BDF2),
/// `SolverSettings::fast()`, and the tight reference (ESDIRK3(4), rtol 1e-9) that all are
/// scored against.
fn plant_settings() -> [(&'static str, SolverSettings); 4] {
    [
        (
            "closed_loop (the scenarios')",
            SolverSettings::closed_loop(),
        ),
        ("default (TR-BDF2)", SolverSettings::default()),
        ("fast", SolverSettings::fast()),
        (
            "reference",
            SolverSettings {
                method: IntegrationMethod::Esdirk34,
                relative_tolerance: 1e-9,
                position_tolerance: 1e-11,
                velocity_tolerance: 1e-9,
                pressure_tolerance: 1e-2,
                ..SolverSettings::default()
            },
        ),
    ]
}

/// The nominal square's closed loop with each plant setting: wall time per simulated second,
/// plant time per step, and the worst cylinder-position and tool-position difference from the
/// run on the tight reference plant (the controller closes the loop on each, so the
/// difference is what a user of the results sees).
fn plant_report(setup: &Setup, case: &str) {
    let mut runs = Vec::new();
    for (id, settings) in plant_settings() {
        let mut s = setup.clone();
        s.scenario.plant_solver = settings;
        let start = Instant::now();
        let result = closed_loop::run(&s, &mut |_| {}).expect("run");
        let wall = start.elapsed().as_secs_f64();
        runs.push((id, wall, result));
    }
    let reference = &runs[runs.len() - 1].2;
    let simulated = reference.records.len() as f64 * setup.scenario.control_interval_s;
    println!("plant settings in the closed loop, {case} ({simulated:.1} s simulated):");
    println!(
        "| plant | wall per simulated s [ms] | plant per step [us] | worst cylinder-position diff from the reference [um] | worst tool-position diff [um] | max error x / z [mm] |"
    );
    println!("|---|---|---|---|---|---|");
    for (id, wall, result) in &runs {
        let (mut cyl, mut tool) = (0.0f64, 0.0f64);
        for (a, b) in result.records.iter().zip(&reference.records) {
            for i in 0..4 {
                cyl = cyl.max((a.lengths[i] - b.lengths[i]).abs());
            }
            tool = tool.max((a.pose[0] - b.pose[0]).hypot(a.pose[1] - b.pose[1]));
        }
        let plant: f64 =
            result.records.iter().map(|r| r.plant_us).sum::<f64>() / result.records.len() as f64;
        let e = &result.summary.max_abs_position_error_m;
        println!(
            "| {id} | {:.1} | {plant:.1} | {:.2} | {:.2} | {:.3} / {:.3} |",
            wall / simulated * 1e3,
            cyl * 1e6,
            tool * 1e6,
            e.x * 1e3,
            e.z * 1e3
        );
    }
    println!();
}

fn benches(c: &mut Criterion) {
    let rec = record();
    report(&rec);
    let unified = record_case(load("unified"));
    report_unified(&unified, &rec);
    plant_report(&rec.setup, "nominal square");
    // The square without the rate penalty: bang-bang flow references excite the lightly damped
    // piston modes, the case most sensitive to the plant's integration.
    plant_report(&load("no_rate_penalty"), "no_rate_penalty square");

    let mut group = c.benchmark_group("control_step");
    for (id, backend) in backends() {
        group.bench_function(id, |b| {
            b.iter_custom(|iters| {
                let mut ctrl = controller(&rec, backend);
                let mut k = 0;
                let mut total = std::time::Duration::ZERO;
                for _ in 0..iters {
                    if k == rec.inputs.len() {
                        // Start the square again (not timed).
                        ctrl = controller(&rec, backend);
                        k = 0;
                    }
                    let (t, m, cmd) = &rec.inputs[k];
                    let start = Instant::now();
                    black_box(ctrl.step(*t, m, cmd));
                    total += start.elapsed();
                    k += 1;
                }
                total
            });
        });
    }
    group.bench_function("unified", |b| {
        b.iter_custom(|iters| {
            let mut ctrl = selected(&unified);
            let mut k = 0;
            let mut total = std::time::Duration::ZERO;
            for _ in 0..iters {
                if k == unified.inputs.len() {
                    // Start the square again (not timed).
                    ctrl = selected(&unified);
                    k = 0;
                }
                let (t, m, cmd) = &unified.inputs[k];
                let start = Instant::now();
                black_box(ctrl.step(*t, m, cmd));
                total += start.elapsed();
                k += 1;
            }
            total
        });
    });
    group.finish();

    let mut group = c.benchmark_group("closed_loop");
    group.sample_size(10);
    group.bench_function("nominal_square", |b| {
        b.iter(|| black_box(closed_loop::run(&rec.setup, &mut |_| {}).expect("run")));
    });
    group.finish();
}

criterion_group!(closed_loop_benches, benches);
criterion_main!(closed_loop_benches);
