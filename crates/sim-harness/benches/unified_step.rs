//! The unified MPC's time per step (goal: p99 <= 1 ms on this machine), and whether its
//! tail is the machine (preemption by other processes) or the controller's own work.
//!
//! For each case (`scenarios/square/unified.ron`, `unified_reversal.ron`,
//! `unified_cartesian_limit.ron`) the closed loop is run once with the scenario's controller and
//! its inputs (time, measurement, operator command per step) recorded. A fresh controller then
//! replays them [`REPLAYS`] times; the controller is deterministic, so every replay takes the
//! same steps with the same QPs (checked: the same iterations and valve commands). Per step the
//! minimum over the replays is the step's own cost (a preemption would have to hit the same
//! step in every replay), the pooled times are what a single run sees. Printed per case: p50,
//! p99 and max of both, the QP's active-set iterations, and for the slowest 1 % of steps by
//! their minimum: iterations and the split into linearisation (reference, start state) and
//! QP (stage models, solve, flow guard).
//!
//! `cargo bench -p sim-harness --bench unified_step`

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

use arm_control::{Controller, ControllerKind, Measurement, OperatorCommand, UnifiedController};
use sim_harness::closed_loop;
use sim_harness::plant::SimulatedMachine;
use sim_harness::scenario::Setup;

/// Replays of each recording.
const REPLAYS: usize = 15;

/// A square case of the workspace's scenarios (`scenarios/square/<name>.ron`).
fn load(name: &str) -> Setup {
    let path: PathBuf = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../../scenarios/square/{name}.ron"))
        .components()
        .collect();
    Setup::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The unified controller of `setup`, started as the closed loop starts it.
fn unified(setup: &Setup, first: &Measurement) -> UnifiedController {
    let ControllerKind::Unified(settings) = &setup.scenario.controller else {
        panic!("{} does not select the unified MPC", setup.scenario.name);
    };
    let mut u = UnifiedController::new(
        setup.scenario.controller_config(),
        settings.clone(),
        &setup.robot,
        &setup.nominal_hydraulics,
    )
    .expect("unified controller");
    u.reset_at(first, &setup.initial_lengths).expect("start");
    u
}

/// The inputs of the closed loop of `setup` (the unified MPC on the simulated machine).
fn record(setup: &Setup) -> (Measurement, Vec<(f64, Measurement, OperatorCommand)>) {
    let mut machine = SimulatedMachine::new(setup).expect("machine");
    let first = machine.first_measurement();
    let mut controller = unified(setup, &first);
    let operator =
        sim_harness::operator::Operator::new(&setup.scenario.operator).expect("operator");
    let h = setup.scenario.control_interval_s;
    let mut stepper = closed_loop::Stepper::new(setup).expect("stepper");
    let mut inputs = Vec::new();
    let mut recorder = Recorder {
        inner: &mut controller,
        inputs: &mut inputs,
    };
    for k in 0..setup.scenario.steps().expect("steps") {
        let interval = stepper
            .step(
                &mut machine,
                &mut recorder,
                operator.command(k as f64 * h, h),
                None,
            )
            .expect("step");
        if interval.stop_reason.is_some() {
            break;
        }
    }
    (first, inputs)
}

/// Passes everything to the wrapped controller and records what a step is given.
struct Recorder<'a> {
    inner: &'a mut UnifiedController,
    inputs: &'a mut Vec<(f64, Measurement, OperatorCommand)>,
}

impl Controller for Recorder<'_> {
    fn reset(&mut self, measurement: &Measurement) -> arm_control::Result<()> {
        self.inner.reset(measurement)
    }

    fn step(
        &mut self,
        t: f64,
        measurement: &Measurement,
        command: &OperatorCommand,
    ) -> &arm_control::ValveCommand {
        self.inputs.push((t, *measurement, *command));
        self.inner.step(t, measurement, command)
    }

    fn report(&self) -> &arm_control::StepReport {
        self.inner.report()
    }

    fn events(&self) -> &[arm_control::supervisor::Event] {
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

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

fn sorted(values: impl IntoIterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.into_iter().collect();
    v.sort_by(f64::total_cmp);
    v
}

/// Replays `case`'s recording and prints its line of the table; returns the per-step minima.
fn report(case: &str) {
    let setup = load(case);
    let (first, inputs) = record(&setup);
    let steps = inputs.len();
    let mut times = vec![vec![0.0; steps]; REPLAYS];
    let mut iterations = vec![0u32; steps];
    let mut flows = vec![[0.0; 4]; steps];
    // The linearisation and QP parts of each step's fastest replay [us].
    let mut split = vec![(f64::INFINITY, 0.0, 0.0); steps];
    for (r, replay) in times.iter_mut().enumerate() {
        let mut u = unified(&setup, &first);
        for (k, (t, m, cmd)) in inputs.iter().enumerate() {
            let start = Instant::now();
            let out = black_box(u.step(*t, m, cmd)).flows;
            let dt = start.elapsed().as_secs_f64() * 1e6;
            replay[k] = dt;
            if r == 0 {
                iterations[k] = u.qp_iterations();
                flows[k] = out;
            } else {
                assert_eq!(iterations[k], u.qp_iterations(), "replay {r} step {k}");
                assert_eq!(flows[k], out, "replay {r} step {k}");
            }
            if dt < split[k].0 {
                let report = u.report();
                split[k] = (dt, report.ik_us, report.mpc_us);
            }
        }
    }
    let pooled = sorted(times.iter().flatten().copied());
    let minima: Vec<f64> = (0..steps)
        .map(|k| times.iter().map(|t| t[k]).fold(f64::INFINITY, f64::min))
        .collect();
    let min_sorted = sorted(minima.iter().copied());
    let iters = sorted(iterations.iter().map(|&i| f64::from(i)));
    let threshold = percentile(&min_sorted, 0.99);
    let tail: Vec<usize> = (0..steps).filter(|&k| minima[k] >= threshold).collect();
    let mean = |v: &mut dyn Iterator<Item = f64>| {
        let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
        s / n.max(1) as f64
    };
    let tail_iterations = mean(&mut tail.iter().map(|&k| f64::from(iterations[k])));
    let all_iterations = mean(&mut iterations.iter().map(|&i| f64::from(i)));
    let tail_lin = mean(&mut tail.iter().map(|&k| split[k].1));
    let tail_qp = mean(&mut tail.iter().map(|&k| split[k].2));
    let slow_samples = pooled.iter().filter(|&&t| t > 1000.0).count();
    let slow_steps = minima.iter().filter(|&&t| t > 1000.0).count();
    println!(
        "| {case} | {steps} | {:.1} / {:.1} / {:.1} | {:.1} / {:.1} / {:.1} | {slow_samples} of {} / {slow_steps} | {:.0} / {:.0} / {:.0} (mean {all_iterations:.1}) | {tail_iterations:.1} | {tail_lin:.1} / {tail_qp:.1} |",
        percentile(&pooled, 0.5),
        percentile(&pooled, 0.99),
        pooled[pooled.len() - 1],
        percentile(&min_sorted, 0.5),
        percentile(&min_sorted, 0.99),
        min_sorted[min_sorted.len() - 1],
        pooled.len(),
        percentile(&iters, 0.5),
        percentile(&iters, 0.99),
        iters[iters.len() - 1],
    );
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument selects cases by name.
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    println!(
        "unified MPC, time per control step: {REPLAYS} replays of each case's recorded closed loop"
    );
    println!(
        "| case | steps | pooled p50 / p99 / max [us] | per-step minimum p50 / p99 / max [us] | samples > 1 ms / steps > 1 ms at their minimum | QP iterations p50 / p99 / max | iterations, slowest 1 % | linearisation / QP, slowest 1 % [us] |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for case in ["unified", "unified_reversal", "unified_cartesian_limit"] {
        if filter.is_empty() || filter.iter().any(|f| case.contains(f.as_str())) {
            report(case);
        }
    }
}
