//! Scenario variants compare one for one with their base: `noise_kalman` is `noise` with the
//! Kalman filter and nothing else changed (the estimator comparison of `cargo xtask estimators`
//! rests on it).

use std::path::Path;

use arm_control::estimator::EstimatorKind;
use sim_harness::scenario::Scenario;

fn load(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios/square")
        .join(name);
    Scenario::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn noise_kalman_is_the_noisy_square_with_the_kalman_filter() {
    let base = load("noise.ron");
    let mut variant = load("noise_kalman.ron");
    assert_eq!(base.estimator, EstimatorKind::FiniteDifference);
    match variant.estimator {
        EstimatorKind::Kalman {
            measurement_std_m, ..
        } => assert_eq!(measurement_std_m, base.sensors.length_std_m),
        ref other => panic!("noise_kalman uses {other:?}"),
    }
    variant.name = base.name.clone();
    variant.description = base.description.clone();
    variant.estimator = base.estimator.clone();
    assert_eq!(variant, base);
}
