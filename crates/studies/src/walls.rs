//! The virtual walls' campaign (`cargo xtask walls`): randomized full-stick approaches of the
//! arm to a wall, each from a random pose (cylinder lengths in the middle of their strokes),
//! along a random direction at a random speed up to the IK's velocity limit, with a random
//! payload of 0-500 kg on the tool point (landing at rest first), the sensors' noise (0.2 mm,
//! 0.5 bar), alternately with the cascade and the unified MPC. The wall is a half-plane across
//! the direction, tilted by up to 45 degrees, 0.25 m ahead of the tool, so a tilted approach
//! has a part along the wall: it should slide there.
//!
//! Per approach ([`Approach`]): the deepest any point of the arm went past the wall (the true
//! lengths: the links and the tool point), the stopping distance (the arm's smallest clearance
//! from the wall, its distance from the wall where it stopped), whether the supervisor
//! stopped the arm, the slide (the tool's speed along the wall over the last second against
//! the command's part along it) and the chatter (the peak-to-peak of the clearance over the
//! last second). Draws come from a seeded ChaCha8 stream, the
//! approaches run in parallel (rayon) and are written back by index: identical for any thread
//! count.

use std::path::Path;

use arm_control::ControllerKind;
use arm_control::supervisor::EventDetail;
use arm_control::worksite::{Wall, clearance};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;
use sim_harness::arm_kinematics::nalgebra::Vector4;
use sim_harness::closed_loop;
use sim_harness::fault::{Fault, FaultKind};
use sim_harness::operator::{OperatorScript, Segment};
use sim_harness::scenario::Setup;

use crate::error::Result;

/// Time at rest before the approach, the payload landing at 0.2 s \[s\].
pub const REST_S: f64 = 1.0;
/// Duration of the full-stick command \[s\].
pub const DRIVE_S: f64 = 3.0;
/// How far ahead of the tool the wall stands \[m\].
pub const WALL_AHEAD_M: f64 = 0.25;

/// One approach's draw and result (SI units).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Approach {
    /// Index of the draw.
    pub index: usize,
    /// Which controller: `"cascade"` or `"unified"`.
    pub controller: &'static str,
    /// Start lengths \[m\].
    pub lengths: [f64; 4],
    /// Direction of the command \[rad\] above the forward horizontal.
    pub direction_rad: f64,
    /// Speed of the command \[m/s\].
    pub speed_m_s: f64,
    /// The wall's tilt from square to the direction \[rad\].
    pub tilt_rad: f64,
    /// The payload \[kg\].
    pub payload_kg: f64,
    /// Deepest any point of the arm went past the wall \[m\] (>= 0).
    pub penetration_m: f64,
    /// The arm's smallest clearance from the wall over the run \[m\] (negative: past it).
    pub stopping_distance_m: f64,
    /// Whether the supervisor stopped the arm.
    pub stopped: bool,
    /// The tool's speed along the wall over the last second over the command's part along it
    /// (1: slides at the commanded speed; NaN where the command has no part along it).
    pub slide_ratio: f64,
    /// The chatter: the peak-to-peak of the arm's clearance from the wall over the last
    /// second \[m\] (at the wall the hydraulics' own jitter; a bouncing contact would be
    /// centimetres).
    pub ripple_m: f64,
    /// Whether the run completed (no early stop of the harness).
    pub completed: bool,
    /// Why the supervisor first stopped the arm, and when \[s\] (`None`: it did not).
    pub first_stop: Option<(f64, String)>,
}

/// One controller's figures over its approaches (SI units).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ControllerFigures {
    /// `"cascade"` or `"unified"`.
    pub controller: &'static str,
    /// Approaches run.
    pub approaches: usize,
    /// Deepest penetration \[m\].
    pub max_penetration_m: f64,
    /// Approaches deeper than 10 mm.
    pub over_10_mm: usize,
    /// Approaches the supervisor stopped (for any reason).
    pub stopped: usize,
    /// Stopping distance: smallest, 1 %, median, 99 % \[m\].
    pub stopping_distance_m: [f64; 4],
    /// Chatter ripple of the approaches that ended at the wall, not stopped: median, largest
    /// \[m\].
    pub ripple_m: [f64; 2],
    /// Slide ratio where the command had at least 2 cm/s along the wall, not stopped: 10 %,
    /// median.
    pub slide_ratio: [f64; 2],
}

/// The campaign's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WallsReport {
    /// The approaches.
    pub approaches: Vec<Approach>,
    /// Per controller: cascade, unified.
    pub figures: [ControllerFigures; 2],
}

/// A uniform draw in \[low, high).
fn uniform(rng: &mut ChaCha8Rng, low: f64, high: f64) -> f64 {
    low + (high - low) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
}

/// One approach's set-up: the scenario, the start lengths, the direction, speed, tilt, payload
/// and the wall.
type Drawn = (Setup, [f64; 4], f64, f64, f64, f64, Wall);

/// The draws of approach `index` under `seed` (each approach its own stream: the campaign's
/// order of work does not matter).
fn draw(setup: &Setup, seed: u64, index: usize) -> Option<Drawn> {
    let mut rng =
        ChaCha8Rng::seed_from_u64(seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let (min, max) = (setup.robot.cylinder_min(), setup.robot.cylinder_max());
    for _ in 0..50 {
        let lengths: [f64; 4] = std::array::from_fn(|i| {
            let span = max[i] - min[i];
            uniform(&mut rng, min[i] + 0.2 * span, max[i] - 0.2 * span)
        });
        let direction = uniform(&mut rng, -std::f64::consts::PI, std::f64::consts::PI);
        let limit = setup.scenario.ik.limits.cartesian_velocity_max[0]
            .min(setup.scenario.ik.limits.cartesian_velocity_max[1]);
        let speed = uniform(&mut rng, 0.05, limit);
        let tilt = uniform(
            &mut rng,
            -std::f64::consts::FRAC_PI_4,
            std::f64::consts::FRAC_PI_4,
        );
        let payload = uniform(&mut rng, 0.0, 500.0);
        let Ok(state) = setup.robot.evaluate(&Vector4::from(lengths)) else {
            continue;
        };
        let tool = [state.pose[0], state.pose[1]];
        let (c, s) = (direction.cos(), direction.sin());
        let point = [tool[0] + WALL_AHEAD_M * c, tool[1] + WALL_AHEAD_M * s];
        let facing = direction + tilt;
        let wall = Wall::HalfPlane {
            point,
            normal: [-facing.cos(), -facing.sin()],
        };
        // The whole arm must start well clear of the wall.
        let start = clearance(
            std::slice::from_ref(&wall),
            &setup.robot,
            &Vector4::from(lengths),
        );
        if start.is_none_or(|(d, _)| d < 0.1) {
            continue;
        }
        let mut s2 = setup.clone();
        s2.scenario.initial_lengths_m = Some(lengths);
        s2.initial_lengths = Vector4::from(lengths);
        s2.scenario.operator = OperatorScript::Segments(vec![
            Segment {
                duration_s: REST_S,
                velocity: [0.0; 3],
            },
            Segment {
                duration_s: DRIVE_S,
                velocity: [speed * c, speed * s, 0.0],
            },
        ]);
        s2.scenario.faults = vec![Fault {
            start_s: 0.2,
            duration_s: None,
            kind: FaultKind::ToolLoad { mass_kg: payload },
        }];
        s2.scenario.sensors.seed = seed.wrapping_add(index as u64);
        s2.scenario.worksite.walls = vec![wall.clone()];
        // The approach is scored on the wall, not on the path the operator commanded into it.
        s2.scenario.stop.max_position_error_m = 1e3;
        s2.scenario.stop.path_tolerance_m = 1e3;
        return Some((s2, lengths, direction, speed, tilt, payload, wall));
    }
    None
}

fn run_one(base: &[Setup; 2], seed: u64, index: usize) -> Result<Option<Approach>> {
    let which = index % 2;
    let Some((setup, lengths, direction, speed, tilt, payload, wall)) =
        draw(&base[which], seed, index)
    else {
        return Ok(None);
    };
    let result = closed_loop::run(&setup, &mut |_| {})?;
    let walls = std::slice::from_ref(&wall);
    let mut deepest = f64::INFINITY;
    for r in &result.records {
        if let Some((d, _)) = clearance(walls, &setup.robot, &Vector4::from(r.lengths)) {
            deepest = deepest.min(d);
        }
    }
    // The campaign draws half-planes only.
    let Wall::HalfPlane { normal, .. } = wall else {
        return Ok(None);
    };
    let n = {
        let l = normal[0].hypot(normal[1]);
        [normal[0] / l, normal[1] / l]
    };
    let t = [-n[1], n[0]];
    let command = [speed * direction.cos(), speed * direction.sin()];
    let along_command = command[0] * t[0] + command[1] * t[1];
    let h = setup.scenario.control_interval_s;
    let last = (1.0 / h).round() as usize;
    let tail = &result.records[result.records.len().saturating_sub(last)..];
    let along: f64 = tail
        .iter()
        .map(|r| r.task_velocity[0] * t[0] + r.task_velocity[1] * t[1])
        .sum::<f64>()
        / tail.len().max(1) as f64;
    let tail_clearance: Vec<f64> = tail
        .iter()
        .filter_map(|r| clearance(walls, &setup.robot, &Vector4::from(r.lengths)).map(|c| c.0))
        .collect();
    let ripple = tail_clearance
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max)
        - tail_clearance.iter().copied().fold(f64::INFINITY, f64::min);
    Ok(Some(Approach {
        index,
        controller: if which == 0 { "cascade" } else { "unified" },
        lengths,
        direction_rad: direction,
        speed_m_s: speed,
        tilt_rad: tilt,
        payload_kg: payload,
        penetration_m: (-deepest).max(0.0),
        stopping_distance_m: deepest,
        stopped: result.summary.safety.safe_stops > 0,
        slide_ratio: if along_command.abs() >= 1e-3 {
            along / along_command
        } else {
            f64::NAN
        },
        ripple_m: if ripple.is_finite() { ripple } else { 0.0 },
        completed: result.summary.completed,
        first_stop: result
            .supervision
            .events
            .iter()
            .find_map(|e| match &e.detail {
                EventDetail::Stop(reason) => Some((e.time_s, reason.to_string())),
                _ => None,
            }),
    }))
}

/// Runs `count` approaches under `seed` from the scenario files `cascade` and `unified` (the
/// machine, the sensors, the controllers' settings; the operator, the start, the payload and
/// the wall are the campaign's).
///
/// # Errors
/// A scenario that does not load, or a run the harness rejects.
pub fn run(cascade: &Path, unified: &Path, count: usize, seed: u64) -> Result<WallsReport> {
    let base = [Setup::load(cascade)?, Setup::load(unified)?];
    debug_assert!(matches!(
        base[1].scenario.controller,
        ControllerKind::Unified(_)
    ));
    let results: Vec<Result<Option<Approach>>> = (0..count)
        .into_par_iter()
        .map(|index| run_one(&base, seed, index))
        .collect();
    let mut approaches = Vec::with_capacity(count);
    for r in results {
        if let Some(a) = r? {
            approaches.push(a);
        }
    }
    let figures = ["cascade", "unified"].map(|name| {
        ControllerFigures::of(name, approaches.iter().filter(|a| a.controller == name))
    });
    Ok(WallsReport {
        approaches,
        figures,
    })
}

/// A sorted sample's quantile `q` in \[0, 1\] (NaN when empty).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

impl ControllerFigures {
    fn of<'a>(controller: &'static str, approaches: impl Iterator<Item = &'a Approach>) -> Self {
        let all: Vec<&Approach> = approaches.collect();
        let sorted = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v
        };
        let stopping = sorted(all.iter().map(|a| a.stopping_distance_m).collect());
        let ripple = sorted(
            all.iter()
                .filter(|a| a.stopping_distance_m < 0.05 && !a.stopped)
                .map(|a| a.ripple_m)
                .collect(),
        );
        let slide = sorted(
            all.iter()
                .filter(|a| {
                    a.slide_ratio.is_finite()
                        && !a.stopped
                        && (a.speed_m_s * a.tilt_rad.sin()).abs() >= 0.02
                })
                .map(|a| a.slide_ratio)
                .collect(),
        );
        Self {
            controller,
            approaches: all.len(),
            max_penetration_m: all.iter().map(|a| a.penetration_m).fold(0.0, f64::max),
            over_10_mm: all.iter().filter(|a| a.penetration_m > 0.01).count(),
            stopped: all.iter().filter(|a| a.stopped).count(),
            stopping_distance_m: [
                quantile(&stopping, 0.0),
                quantile(&stopping, 0.01),
                quantile(&stopping, 0.5),
                quantile(&stopping, 0.99),
            ],
            ripple_m: [quantile(&ripple, 0.5), quantile(&ripple, 1.0)],
            slide_ratio: [quantile(&slide, 0.1), quantile(&slide, 0.5)],
        }
    }
}
