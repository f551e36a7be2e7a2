//! Time per control step of the thesis-sized MPC (8 states, 4 inputs, horizon 10, all
//! constraints of section 3.4), as a receding-horizon loop whose model (piston areas scheduled on
//! the flow direction, per stage) and references change every step.
//!
//! The step sequence (300 steps, 6 s at h = 20 ms) is recorded once from a closed loop run with
//! Clarabel (tolerance 1e-10, iterative refinement on), so every solver replays exactly the same
//! QPs. The reference of every error is the certified exact optimum of each recorded QP
//! (`Mpc::export_qp`, `CondensedQp::certified_solution`: Goldfarb-Idnani on the condensed QP,
//! checked by its KKT residuals, which the report prints). Bench ids:
//! - `mpc_step/mpc-core`: this crate's default, `Backend::Auto`, which runs the exact dual
//!   active set on the condensed problem (`Backend::ActiveSet`, warm-started) at this size;
//! - `mpc_step/riccati-active-set`: the same iteration on the stage-wise problem
//!   (`Backend::RiccatiActiveSet`), which `Backend::Auto` takes beyond 64 inputs over the
//!   horizon;
//! - `mpc_step/riccati`: `Backend::Riccati` (the interior point, tolerance 1e-8; the default
//!   before the active set);
//! - `mpc_step/clarabel`: the same QP through Clarabel, tuned (presolve off, no iterative
//!   refinement, sparse model pattern, in-place updates), tolerance 1e-8;
//! - `mpc_step/osqp` (feature `osqp`): the same QP through OSQP 0.6.3, warm-started,
//!   eps_abs = eps_rel = 1e-5, polishing on.
//!
//! Before the criterion runs, a report prints for each solver the per-step wall-clock p50/p99/max,
//! the CPU time per step, the iterations (mean and max) and the largest error of the first input
//! against the certified optimum; it also writes `target/mpc-core-bench/steps.csv` (one row per
//! solver and step) and `summary.json`. A second pass times the solvers interleaved step by step
//! (so that load from other processes hits all alike) and prints p50/p99/max and the ratio of
//! each median to the default's; `summary.json` carries both passes, the ratios, and the
//! certificate's worst residuals.
//!
//! `cargo bench -p mpc-core --features osqp` (OSQP needs cmake to build).

#[path = "../tests/common/hydraulic.rs"]
mod hydraulic;

use std::fmt::Write as _;
use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use hydraulic::{CYLINDERS, StepRecord, VALVE_FLOW_MAX};
use mpc_core::{Backend, KktCertificate, Mpc, SolverSettings};

const STEPS: usize = 300;
const REPEATS: usize = 5;

fn reference_settings() -> SolverSettings {
    SolverSettings {
        backend: Backend::Clarabel,
        tolerance: 1e-10,
        max_iterations: 200,
        clarabel: mpc_core::ClarabelSettings {
            iterative_refinement: true,
        },
        ..SolverSettings::default()
    }
}

/// The solvers timed by criterion: (bench id, settings). The first is the default.
fn solvers() -> Vec<(&'static str, SolverSettings)> {
    // OSQP joins the list only with the `osqp` feature.
    #[cfg_attr(not(feature = "osqp"), allow(unused_mut))]
    let mut list = vec![
        ("mpc-core", SolverSettings::default()),
        (
            "riccati-active-set",
            SolverSettings {
                backend: Backend::RiccatiActiveSet,
                ..SolverSettings::default()
            },
        ),
        (
            "riccati",
            SolverSettings {
                backend: Backend::Riccati,
                ..SolverSettings::default()
            },
        ),
        (
            "clarabel",
            SolverSettings {
                backend: Backend::Clarabel,
                ..SolverSettings::default()
            },
        ),
    ];
    #[cfg(feature = "osqp")]
    list.push((
        "osqp",
        SolverSettings {
            backend: Backend::Osqp,
            tolerance: 1e-5,
            ..SolverSettings::default()
        },
    ));
    list
}

struct Fixture {
    records: Vec<StepRecord>,
    /// The first input of each step's certified optimum.
    reference_inputs: Vec<Vec<f64>>,
    /// The worst of each KKT residual over the steps (scaled QP).
    certificate: KktCertificate,
}

fn fixture() -> Fixture {
    let mut recorder =
        Mpc::new(hydraulic::thesis_config(), reference_settings()).expect("valid configuration");
    let records = hydraulic::record_closed_loop(&mut recorder, STEPS);
    let mut certificate = KktCertificate::default();
    let reference_inputs = records
        .iter()
        .map(|record| {
            hydraulic::load(&mut recorder, record);
            let qp = recorder
                .export_qp(&record.x0, &record.u_prev)
                .expect("exportable step");
            let exact = qp.certified_solution().expect("certified solution");
            let residuals = exact.certificate;
            certificate.stationarity = certificate.stationarity.max(residuals.stationarity);
            certificate.primal_infeasibility = certificate
                .primal_infeasibility
                .max(residuals.primal_infeasibility);
            certificate.dual_infeasibility = certificate
                .dual_infeasibility
                .max(residuals.dual_infeasibility);
            certificate.complementarity =
                certificate.complementarity.max(residuals.complementarity);
            qp.first_input(exact.z.as_slice())
        })
        .collect();
    Fixture {
        records,
        reference_inputs,
        certificate,
    }
}

/// CPU time of this thread in seconds (Linux; `None` elsewhere). Wall-clock times on a loaded
/// machine include time the thread spent waiting; CPU time does not.
fn thread_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    let fields: Vec<&str> = stat.rsplit(')').next()?.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

fn percentile(sorted: &[f64], fraction: f64) -> f64 {
    let index = ((sorted.len() - 1) as f64 * fraction).round() as usize;
    sorted[index]
}

/// The solvers of the report: the criterion ones, plus Clarabel at the old reference's
/// tolerance (1e-10 with iterative refinement: how far a tight interior point is from the exact
/// optimum) and, with the `osqp` feature, OSQP at a tighter tolerance (to show what OSQP's
/// accuracy costs); those two are too slow to be worth a criterion run.
fn report_solvers() -> Vec<(&'static str, SolverSettings, usize)> {
    let mut list: Vec<_> = solvers()
        .into_iter()
        .map(|(name, settings)| (name, settings, REPEATS))
        .collect();
    list.push(("clarabel-1e-10", reference_settings(), 1));
    #[cfg(feature = "osqp")]
    list.push((
        "osqp-1e-7",
        SolverSettings {
            backend: Backend::Osqp,
            tolerance: 1e-7,
            osqp: mpc_core::OsqpSettings {
                max_iterations: 100_000,
            },
            ..SolverSettings::default()
        },
        1,
    ));
    list
}

/// One solver's figures in the report pass.
struct Summary {
    name: &'static str,
    p50: f64,
    p99: f64,
    max: f64,
    mean: f64,
    cpu: Option<f64>,
    mean_iterations: f64,
    max_iterations: u32,
    max_error: f64,
    failures: usize,
}

fn report(fixture: &Fixture) -> (Vec<Summary>, String) {
    let mut csv =
        String::from("solver,step,wall_time_s,iterations,first_input_error_m3_per_s,status\n");
    println!(
        "mpc_step report: {STEPS} steps x {REPEATS} repeats, thesis-sized problem (n = 8, m = 4, N = 10)"
    );
    let certificate = fixture.certificate;
    println!(
        "reference: certified optimum per step; worst KKT residuals over the steps (scaled QP): stationarity {:.1e}, primal {:.1e}, multiplier sign {:.1e}, complementarity {:.1e}",
        certificate.stationarity,
        certificate.primal_infeasibility,
        certificate.dual_infeasibility,
        certificate.complementarity
    );
    println!(
        "{:<14} {:>9} {:>9} {:>9} {:>9} {:>9} {:>7} {:>6} {:>11} {:>9} {:>6}",
        "solver",
        "p50 ms",
        "p99 ms",
        "max ms",
        "mean ms",
        "cpu ms",
        "iters",
        "max it",
        "max |du0|",
        "rel",
        "fails"
    );
    let mut summaries = Vec::new();
    for (name, settings, repeats) in report_solvers() {
        let mut mpc = Mpc::new(hydraulic::thesis_config(), settings).expect("valid configuration");
        let mut times = Vec::with_capacity(STEPS * repeats);
        let (mut iterations, mut max_iterations, mut failures, mut max_error) =
            (0u64, 0u32, 0usize, 0.0f64);
        let cpu_start = thread_cpu_seconds();
        for repeat in 0..repeats {
            for (step, (record, expected)) in fixture
                .records
                .iter()
                .zip(&fixture.reference_inputs)
                .enumerate()
            {
                let start = Instant::now();
                hydraulic::load(&mut mpc, record);
                let result = mpc.solve(&record.x0, &record.u_prev);
                let elapsed = start.elapsed().as_secs_f64();
                times.push(elapsed);
                if repeat > 0 {
                    continue;
                }
                let (input, steps_iterations, status) = match result {
                    Ok(solution) => (
                        solution.first_input().to_vec(),
                        solution.iterations(),
                        "solved".to_string(),
                    ),
                    Err(failure) => {
                        failures += 1;
                        (
                            failure.fallback_input.to_vec(),
                            0,
                            format!("{:?}", failure.error).replace(',', ";"),
                        )
                    }
                };
                iterations += u64::from(steps_iterations);
                max_iterations = max_iterations.max(steps_iterations);
                let error = input
                    .iter()
                    .zip(expected)
                    .fold(0.0f64, |acc, (value, reference)| {
                        acc.max((value - reference).abs())
                    });
                max_error = max_error.max(error);
                let _ = writeln!(
                    csv,
                    "{name},{step},{elapsed:.9},{steps_iterations},{error:.6e},{status}"
                );
            }
        }
        let cpu = match (cpu_start, thread_cpu_seconds()) {
            (Some(start), Some(end)) => Some((end - start) / (STEPS * repeats) as f64),
            _ => None,
        };
        let mean = times.iter().sum::<f64>() / times.len() as f64;
        times.sort_by(f64::total_cmp);
        let summary = Summary {
            name,
            p50: percentile(&times, 0.5),
            p99: percentile(&times, 0.99),
            max: times[times.len() - 1],
            mean,
            cpu,
            mean_iterations: iterations as f64 / STEPS as f64,
            max_iterations,
            max_error,
            failures,
        };
        println!(
            "{:<14} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9} {:>7.1} {:>6} {:>11.3e} {:>9.2e} {:>6}",
            name,
            summary.p50 * 1e3,
            summary.p99 * 1e3,
            summary.max * 1e3,
            mean * 1e3,
            cpu.map_or("-".to_string(), |cpu| format!("{:.3}", cpu * 1e3)),
            summary.mean_iterations,
            max_iterations,
            max_error,
            max_error / VALVE_FLOW_MAX,
            failures
        );
        summaries.push(summary);
    }
    println!(
        "(errors are against the certified optimum; rel = error / valve limit {VALVE_FLOW_MAX:e} m^3/s; {CYLINDERS} inputs)"
    );
    (summaries, csv)
}

/// p50, p99 and max of one solver in the interleaved pass.
struct Interleaved {
    p50: f64,
    p99: f64,
    max: f64,
}

/// Wall-clock times with the solvers interleaved step by step, so that load from other processes
/// hits all of them alike; the ratios to the default's median come from this pass.
fn interleaved(fixture: &Fixture) -> Vec<Interleaved> {
    let solvers = solvers();
    let mut controllers: Vec<Mpc> = solvers
        .iter()
        .map(|(_, settings)| {
            Mpc::new(hydraulic::thesis_config(), settings.clone()).expect("valid configuration")
        })
        .collect();
    let mut times = vec![Vec::with_capacity(STEPS * REPEATS); solvers.len()];
    for _ in 0..REPEATS {
        for record in &fixture.records {
            for (mpc, times) in controllers.iter_mut().zip(&mut times) {
                let start = Instant::now();
                hydraulic::load(mpc, record);
                let input = match mpc.solve(&record.x0, &record.u_prev) {
                    Ok(solution) => solution.first_input()[0],
                    Err(failure) => failure.fallback_input[0],
                };
                times.push(start.elapsed().as_secs_f64());
                black_box(input);
            }
        }
    }
    let figures: Vec<Interleaved> = times
        .iter_mut()
        .map(|times| {
            times.sort_by(f64::total_cmp);
            Interleaved {
                p50: percentile(times, 0.5),
                p99: percentile(times, 0.99),
                max: times[times.len() - 1],
            }
        })
        .collect();
    println!("interleaved ({STEPS} steps x {REPEATS}, solvers alternating every step):");
    for ((name, _), figure) in solvers.iter().zip(&figures) {
        println!(
            "  {name:<11} p50 {:.3} ms  p99 {:.3} ms  max {:.3} ms  p50 / {} p50 = {:.2}",
            figure.p50 * 1e3,
            figure.p99 * 1e3,
            figure.max * 1e3,
            solvers[0].0,
            figure.p50 / figures[0].p50
        );
    }
    figures
}

/// `summary.json`: the report pass per solver (the original fields, then max, iterations,
/// relative error), the interleaved pass and the ratio of each median to the default's
/// (solvers timed only in the report pass have none), and the certificate.
fn write_summary(fixture: &Fixture, summaries: &[Summary], figures: &[Interleaved], csv: String) {
    let interleaved_names: Vec<&str> = solvers().into_iter().map(|(name, _)| name).collect();
    let mut json = String::from("{\n  \"steps\": ");
    let _ = write!(
        json,
        "{STEPS},\n  \"repeats\": {REPEATS},\n  \"default\": \"{}\",\n",
        interleaved_names[0]
    );
    let certificate = fixture.certificate;
    let _ = write!(
        json,
        "  \"reference\": {{\"kind\": \"certified optimum (Goldfarb-Idnani on the condensed QP)\", \"max_stationarity\": {:.3e}, \"max_primal_infeasibility\": {:.3e}, \"max_dual_infeasibility\": {:.3e}, \"max_complementarity\": {:.3e}}},\n  \"solvers\": [\n",
        certificate.stationarity,
        certificate.primal_infeasibility,
        certificate.dual_infeasibility,
        certificate.complementarity
    );
    let lines: Vec<String> = summaries
        .iter()
        .map(|summary| {
            let interleaved = interleaved_names
                .iter()
                .position(|name| *name == summary.name)
                .map(|index| &figures[index]);
            let interleaved_fields = match interleaved {
                Some(figure) => format!(
                    "\"interleaved_p50_s\": {:.9}, \"interleaved_p99_s\": {:.9}, \"interleaved_max_s\": {:.9}, \"p50_ratio_to_default\": {:.4}",
                    figure.p50,
                    figure.p99,
                    figure.max,
                    figure.p50 / figures[0].p50
                ),
                None => "\"interleaved_p50_s\": null, \"interleaved_p99_s\": null, \"interleaved_max_s\": null, \"p50_ratio_to_default\": null".to_string(),
            };
            format!(
                "    {{\"solver\": \"{}\", \"p50_s\": {:.9}, \"p99_s\": {:.9}, \"mean_s\": {:.9}, \"cpu_per_step_s\": {}, \"mean_iterations\": {:.3}, \"max_first_input_error_m3_per_s\": {:.6e}, \"failures\": {}, \"max_s\": {:.9}, \"max_iterations\": {}, \"max_first_input_error_rel\": {:.6e}, {interleaved_fields}}}",
                summary.name,
                summary.p50,
                summary.p99,
                summary.mean,
                summary.cpu.map_or("null".to_string(), |cpu| format!("{cpu:.9}")),
                summary.mean_iterations,
                summary.max_error,
                summary.failures,
                summary.max,
                summary.max_iterations,
                summary.max_error / VALVE_FLOW_MAX,
            )
        })
        .collect();
    json.push_str(&lines.join(",\n"));
    json.push_str("\n  ]\n}\n");
    let directory = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../target")
        .join("mpc-core-bench");
    if std::fs::create_dir_all(&directory).is_ok() {
        let directory = directory.canonicalize().unwrap_or(directory);
        let _ = std::fs::write(directory.join("steps.csv"), csv);
        let _ = std::fs::write(directory.join("summary.json"), json);
        println!("wrote {}", directory.display());
    }
}

fn bench_steps(criterion: &mut Criterion, fixture: &Fixture) {
    let mut group = criterion.benchmark_group("mpc_step");
    for (name, settings) in solvers() {
        let mut mpc = Mpc::new(hydraulic::thesis_config(), settings).expect("valid configuration");
        let mut step = 0;
        group.bench_function(name, |bencher| {
            bencher.iter(|| {
                let record = &fixture.records[step % fixture.records.len()];
                step += 1;
                hydraulic::load(&mut mpc, record);
                let input = match mpc.solve(&record.x0, &record.u_prev) {
                    Ok(solution) => solution.first_input()[0],
                    Err(failure) => failure.fallback_input[0],
                };
                black_box(input)
            });
        });
    }
    group.finish();
}

fn benches(criterion: &mut Criterion) {
    let fixture = fixture();
    let (summaries, csv) = report(&fixture);
    let figures = interleaved(&fixture);
    write_summary(&fixture, &summaries, &figures, csv);
    bench_steps(criterion, &fixture);
}

criterion_group!(mpc_step, benches);
criterion_main!(mpc_step);
