//! Speed of the generic Morris machinery at the thesis's size (r = 200, k = 10, 2200 runs,
//! two metrics). The study's time is the 2200 stiff simulations; the target here is that the
//! crate's own share is negligible beside them: each of these under 20 ms, that is under 0.2 %
//! of the study's 15 s aim (drawing the design, the evaluation overhead for all runs, the
//! analysis with SALib's 100 bootstrap resamples, and writing and reading the design CSV).

use criterion::{Criterion, criterion_group, criterion_main};
use sensitivity::morris::{AnalysisSettings, MorrisDesign, MorrisSettings, analyze};
use sensitivity::{Parameter, ParameterSpace, Scale, evaluate, files};
use std::hint::black_box;

fn space() -> ParameterSpace {
    let parameters = (0..10)
        .map(|i| {
            if i % 2 == 0 {
                Parameter::new(format!("x{i}"), 0.0, 1.0, Scale::Linear)
            } else {
                Parameter::new(format!("x{i}"), 1e-15, 1e-11, Scale::Log)
            }
        })
        .collect();
    ParameterSpace::new(parameters).expect("valid space")
}

fn model(x: &[f64]) -> Option<Vec<f64>> {
    let s: f64 = x.iter().map(|v| v.abs().ln_1p()).sum();
    Some(vec![s.sin(), s.cos()])
}

fn benches(c: &mut Criterion) {
    let space = space();
    let settings = MorrisSettings::thesis(200, 1);
    c.bench_function("morris_design_r200_k10", |b| {
        b.iter(|| MorrisDesign::generate(black_box(&space), settings).expect("design"))
    });

    let design = MorrisDesign::generate(&space, settings).expect("design");
    let names = ["a".to_owned(), "b".to_owned()];
    c.bench_function("evaluate_2200_runs_trivial_model", |b| {
        b.iter(|| {
            evaluate(black_box(design.physical()), &names, model, |_, _| {}).expect("evaluation")
        })
    });

    let outputs = evaluate(design.physical(), &names, model, |_, _| {})
        .expect("evaluation")
        .outputs;
    let analysis_settings = AnalysisSettings::default();
    c.bench_function("morris_analyze_r200_k10_two_metrics", |b| {
        b.iter(|| {
            analyze(
                black_box(design.trajectories()),
                &outputs,
                &analysis_settings,
            )
            .expect("analysis")
        })
    });

    c.bench_function("design_csv_write_and_read_2200_rows", |b| {
        b.iter(|| {
            let mut buffer = Vec::new();
            files::write_table(&mut buffer, design.physical()).expect("write");
            let text = String::from_utf8(buffer).expect("utf-8");
            files::parse_design(&text, "bench", &space).expect("read")
        });
    });
}

criterion_group!(morris, benches);
criterion_main!(morris);
