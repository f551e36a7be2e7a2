//! How a step's cost grows with the horizon: the exact active set on the condensed problem
//! (`Backend::ActiveSet`), the same iteration on the stage-wise problem
//! (`Backend::RiccatiActiveSet`) and the Riccati interior point (`Backend::Riccati`), side by
//! side, at N = 10, 20, 40, 80 and 160 with 4 and 8 cylinders (8 or 16 states, the thesis's
//! weights, every limit, the areas scheduled per stage on the flow direction).
//!
//! Each case replays `STEPS` steps recorded once from a closed loop (the exact stage-wise
//! active set as the controller, the first-order model as the plant), so every backend solves
//! the same QPs. The report runs the backends interleaved step by step (load from other
//! processes hits all alike) and prints per backend and case the wall-clock p50 and p99 of a
//! step (model and reference update plus solve), the iterations, the share of steps whose
//! model changed, and the ratios of the medians: to N = 10 of the same backend and to the
//! condensed active set at the same size, and to the condensed active set at N = 10 (what
//! `Backend::Auto` runs at the thesis's size). It writes `target/mpc-core-bench/scaling.csv`.
//! Criterion then times the whole recorded sequence per backend and case
//! (`scaling/{backend}/{cylinders}x{N}`).
//!
//! The condensed active set is left out where its working-set factor alone passes the default
//! memory limit or a step takes seconds (8 cylinders at N = 160).

#[path = "../tests/common/hydraulic.rs"]
mod hydraulic;

use std::fmt::Write as _;
use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use hydraulic::StepRecord;
use mpc_core::{ActiveSetSettings, Backend, Mpc, SolverSettings, WorkingSetShift};

const HORIZONS: [usize; 5] = [10, 20, 40, 80, 160];
const CYLINDERS: [usize; 2] = [4, 8];
const STEPS: usize = 150;
const REPEATS: usize = 3;

/// The stage-wise active set twice: as configured by default (the warm start's move with the
/// horizon detected) and with its working set held by stage (what it did before).
const BACKENDS: [(&str, Backend, WorkingSetShift); 4] = [
    ("active-set", Backend::ActiveSet, WorkingSetShift::Hold),
    (
        "riccati-active-set",
        Backend::RiccatiActiveSet,
        WorkingSetShift::Detect,
    ),
    (
        "riccati-as-held",
        Backend::RiccatiActiveSet,
        WorkingSetShift::Hold,
    ),
    ("riccati", Backend::Riccati, WorkingSetShift::Hold),
];

fn settings(backend: Backend, shift: WorkingSetShift) -> SolverSettings {
    SolverSettings {
        backend,
        active_set: ActiveSetSettings {
            shift,
            ..ActiveSetSettings::default()
        },
        // The condensed active set's working set grows with N^2: measure it all the same.
        memory_limit: None,
        work_limit: None,
        ..SolverSettings::default()
    }
}

fn included(backend: Backend, cylinders: usize, horizon: usize) -> bool {
    backend != Backend::ActiveSet || cylinders * horizon <= 640
}

fn record(cylinders: usize, horizon: usize) -> Vec<StepRecord> {
    let mut recorder = Mpc::new(
        hydraulic::config(cylinders, horizon),
        settings(Backend::RiccatiActiveSet, WorkingSetShift::Hold),
    )
    .expect("valid configuration");
    hydraulic::record_closed_loop(&mut recorder, STEPS)
}

fn percentile(sorted: &[f64], fraction: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * fraction).round() as usize]
}

struct Row {
    backend: &'static str,
    cylinders: usize,
    horizon: usize,
    p50: f64,
    p99: f64,
    max: f64,
    mean_iterations: f64,
    model_changes: f64,
}

fn report() {
    let mut rows = Vec::new();
    let mut csv = String::from("backend,cylinders,horizon,step,wall_time_s,iterations\n");
    for cylinders in CYLINDERS {
        for horizon in HORIZONS {
            let records = record(cylinders, horizon);
            let changes = records
                .windows(2)
                .filter(|pair| pair[0].models != pair[1].models)
                .count() as f64
                / (records.len() - 1) as f64;
            let mut controllers: Vec<_> = BACKENDS
                .iter()
                .filter(|(_, backend, _)| included(*backend, cylinders, horizon))
                .map(|(name, backend, shift)| {
                    let mpc = Mpc::new(
                        hydraulic::config(cylinders, horizon),
                        settings(*backend, *shift),
                    )
                    .expect("valid configuration");
                    (*name, mpc, Vec::new(), 0u64)
                })
                .collect();
            let mut u = vec![0.0; cylinders];
            for _ in 0..REPEATS {
                for (step, record) in records.iter().enumerate() {
                    for (name, mpc, times, iterations) in &mut controllers {
                        if step == 0 {
                            mpc.forget_previous_solution();
                        }
                        let start = Instant::now();
                        hydraulic::load(mpc, record);
                        let info = mpc.solve_into(&record.x0, &record.u_prev, &mut u);
                        let time = start.elapsed().as_secs_f64();
                        assert!(info.is_solved(), "{name} {cylinders}x{horizon} step {step}");
                        times.push(time);
                        *iterations += u64::from(info.iterations);
                        let _ = writeln!(
                            csv,
                            "{name},{cylinders},{horizon},{step},{time:.9},{}",
                            info.iterations
                        );
                    }
                }
            }
            for (name, _, mut times, iterations) in controllers {
                let count = times.len() as f64;
                times.sort_by(f64::total_cmp);
                rows.push(Row {
                    backend: name,
                    cylinders,
                    horizon,
                    p50: percentile(&times, 0.5),
                    p99: percentile(&times, 0.99),
                    max: times[times.len() - 1],
                    mean_iterations: iterations as f64 / count,
                    model_changes: changes,
                });
            }
        }
    }
    println!(
        "scaling report: {STEPS} recorded steps x {REPEATS}, backends interleaved step by step"
    );
    println!(
        "{:<19} {:>4} {:>4} {:>10} {:>10} {:>10} {:>6} {:>8} {:>9} {:>11} {:>13}",
        "backend",
        "cyl",
        "N",
        "p50 us",
        "p99 us",
        "max us",
        "iter",
        "changes",
        "p50/N=10",
        "p50/active",
        "p50/active10"
    );
    for row in &rows {
        let first = rows
            .iter()
            .find(|other| {
                other.backend == row.backend
                    && other.cylinders == row.cylinders
                    && other.horizon == 10
            })
            .map_or(f64::NAN, |other| row.p50 / other.p50);
        let condensed = rows
            .iter()
            .find(|other| {
                other.backend == "active-set"
                    && other.cylinders == row.cylinders
                    && other.horizon == row.horizon
            })
            .map_or(f64::NAN, |other| row.p50 / other.p50);
        let condensed_first = rows
            .iter()
            .find(|other| {
                other.backend == "active-set"
                    && other.cylinders == row.cylinders
                    && other.horizon == 10
            })
            .map_or(f64::NAN, |other| row.p50 / other.p50);
        println!(
            "{:<19} {:>4} {:>4} {:>10.1} {:>10.1} {:>10.1} {:>6.1} {:>7.0}% {:>9.2} {:>11.3} {:>13.2}",
            row.backend,
            row.cylinders,
            row.horizon,
            row.p50 * 1e6,
            row.p99 * 1e6,
            row.max * 1e6,
            row.mean_iterations,
            100.0 * row.model_changes,
            first,
            condensed,
            condensed_first
        );
    }
    let directory =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/mpc-core-bench");
    if std::fs::create_dir_all(&directory).is_ok() {
        let _ = std::fs::write(directory.join("scaling.csv"), csv);
    }
}

fn bench(c: &mut Criterion) {
    report();
    let mut group = c.benchmark_group("scaling");
    group.sample_size(10);
    for cylinders in CYLINDERS {
        for horizon in HORIZONS {
            let records = record(cylinders, horizon);
            for (name, backend, shift) in BACKENDS {
                if !included(backend, cylinders, horizon) {
                    continue;
                }
                let mut mpc = Mpc::new(
                    hydraulic::config(cylinders, horizon),
                    settings(backend, shift),
                )
                .expect("valid configuration");
                let mut u = vec![0.0; cylinders];
                group.bench_function(format!("{name}/{cylinders}x{horizon}"), |b| {
                    b.iter(|| {
                        mpc.forget_previous_solution();
                        for record in &records {
                            hydraulic::load(&mut mpc, record);
                            black_box(
                                mpc.solve_into(&record.x0, &record.u_prev, &mut u)
                                    .iterations,
                            );
                        }
                    });
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
