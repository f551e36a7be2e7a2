//! The tool-mass estimator in the closed loop (`scenarios/square/payload_change.ron`): payloads
//! of 0-500 kg land and lift on the tool point (the scenario's `ToolLoad` faults) while the
//! arm rests and while it drives the square, with 0.5 bar of pressure noise and 0.2 mm of
//! length noise. The truth is the injected payload, which the controller never sees: within
//! 2 % (or 5 kg) of it from 2 s after every change.

use std::path::Path;

use sim_harness::closed_loop::{self, TOOL_MASS_FLOOR_KG, TOOL_MASS_SETTLING_S};
use sim_harness::scenario::Setup;

fn scenario() -> Setup {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/square/payload_change.ron");
    Setup::load(&path).expect("scenario")
}

#[test]
fn the_payload_is_read_off_the_pressures_within_two_percent_two_seconds_after_each_change() {
    let setup = scenario();
    let result = closed_loop::run(&setup, &mut |_| {}).expect("run");
    let summary = &result.summary;
    assert!(summary.completed, "{:?}", summary.stop_reason);
    // Independent check of the summary's figure from the records: the truth is the payload
    // the injector put on the plant.
    let h = setup.scenario.control_interval_s;
    let mut since = 0.0;
    let mut last = 0.0;
    let mut worst: f64 = 0.0;
    let mut masses = Vec::new();
    for r in &result.records {
        if r.payload_kg != last {
            since = 0.0;
            last = r.payload_kg;
            masses.push(last);
        }
        if since >= TOOL_MASS_SETTLING_S - 1e-9 {
            let error = (r.tool_mass_estimate_kg - r.payload_kg).abs();
            worst = worst.max(error / r.payload_kg.max(TOOL_MASS_FLOOR_KG));
        }
        since += h;
    }
    assert_eq!(
        masses,
        [300.0, 0.0, 500.0, 0.0, 50.0, 0.0],
        "the scenario's changes"
    );
    let figure = summary
        .worksite
        .max_tool_mass_error_after_settling
        .expect("scored");
    assert!((figure - worst).abs() < 1e-12, "{figure} vs {worst}");
    assert!(
        worst <= 0.02,
        "largest settled error {worst} of max(m, 250 kg)"
    );
    let last = summary.worksite.tool_mass_estimate_kg.expect("estimate");
    assert!(
        last.abs() <= 5.0,
        "final estimate {last} kg with no payload"
    );
}
