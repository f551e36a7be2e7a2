//! The arm-like four-cylinder set and rigid load that the plant's tests and benchmarks share
//! (included with `#[path]` by `tests/load_and_sensors.rs`, `tests/plant.rs`, `benches/plant.rs` and
//! `benches/factorisations.rs`).

// Each includer uses what it needs.
#![allow(dead_code)]

use hydro_model::{ActuatorParameters, HydraulicParameters};

/// Four differently sized cylinders (an arm-like set) on one pump.
pub fn four_cylinders() -> HydraulicParameters {
    HydraulicParameters {
        actuators: [
            (7.85e-3, 0.6),
            (4.9e-3, 0.5),
            (3.1e-3, 0.45),
            (1.963e-3, 0.35),
        ]
        .iter()
        .map(|&(area, stroke)| {
            let mut a = ActuatorParameters::default();
            a.cylinder.cap_area = area;
            a.cylinder.rod_side_area = 0.6 * area;
            a.cylinder.stroke = stroke;
            a
        })
        .collect(),
        ..HydraulicParameters::default()
    }
}

/// A reflected-inertia-like load for four cylinders: about 1e3 kg on the diagonal, strongly
/// coupled (a rigid arm seen from its cylinders), symmetric positive definite (column-major).
pub fn arm_like_load() -> [f64; 16] {
    let b = [
        [30.0, 5.0, -3.0, 1.0],
        [8.0, 20.0, 4.0, -2.0],
        [-6.0, 7.0, 12.0, 3.0],
        [2.0, -4.0, 6.0, 9.0],
    ];
    let mut m = [0.0; 16];
    for i in 0..4 {
        for j in 0..4 {
            m[j * 4 + i] = (0..4).map(|k| b[i][k] * b[j][k]).sum::<f64>();
        }
    }
    m
}
