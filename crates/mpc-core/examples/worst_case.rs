//! The worst case of a step: random joystick sessions on the thesis-sized problem (four
//! cylinders on one pump, the weights of section 4.2, every limit), run in closed loop on the
//! first-order model, with what makes a step expensive:
//! - quick reversals (a cylinder's command flips sign, so the stage models scheduled on the
//!   flow direction change along the horizon);
//! - stroke ends (commands held until a cylinder sits on its end stop, the reference beyond
//!   it: soft state rows active over the horizon);
//! - pump saturation (all four commands near their valve limits, above the pump's flow);
//! - model changes (the valve time constant the controller assumes jumps between 0.05 and
//!   0.2 s every few seconds, which changes every stage's model at once).
//!
//! Each step (model and reference update plus the solve) is timed; the report gives the
//! wall-clock p50, p99, p99.99 and max, the distribution of iterations, the failures and what
//! their fallback cost. `--measure-step K` replays the session up to step `K` and runs step `K`
//! alone inside `measured_step`, so that
//! `valgrind --tool=callgrind --toggle-collect='*measured_step*'` counts that step's
//! instructions (a count load does not move).
//!
//! `cargo run --release -p mpc-core --example worst_case -- [--steps 100000] [--horizon 10]
//! [--backend active-set|riccati-active-set|riccati] [--shift detect|hold|shift]
//! [--measure-step K] [--max-iterations I]`

#[path = "../tests/common/hydraulic.rs"]
mod hydraulic;

use std::time::Instant;

use hydraulic::{AREA_EXTEND, AREA_RETRACT, INTERVAL, LENGTH_MAX, LENGTH_MIN, VALVE_FLOW_MAX};
use mpc_core::nalgebra::{DMatrix, DVector};
use mpc_core::{Backend, Mpc, SolveInfo, SolverSettings, WorkingSetShift};

/// A small deterministic generator (SplitMix64), so the sessions are the same on every run.
struct Random(u64);

impl Random {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        (z ^ (z >> 31)) as f64 / u64::MAX as f64
    }
}

/// The operator and the machine of a run.
struct Session {
    random: Random,
    /// Commanded cylinder speeds (m/s) and how many more steps each is held.
    command: Vec<f64>,
    hold: Vec<usize>,
    /// The valve time constant the controller assumes, and steps until it changes.
    tau: f64,
    tau_hold: usize,
    /// The plant: lengths and flows.
    x: Vec<f64>,
    u_prev: Vec<f64>,
}

const CYLINDERS: usize = hydraulic::CYLINDERS;
/// Fastest commanded speed: a valve's full flow through the rod side.
const SPEED_MAX: f64 = VALVE_FLOW_MAX / AREA_RETRACT;

impl Session {
    fn new(seed: u64) -> Self {
        let mut x = vec![0.5 * (LENGTH_MIN + LENGTH_MAX); CYLINDERS];
        x.extend([0.0; CYLINDERS]);
        Self {
            random: Random(seed),
            command: vec![0.0; CYLINDERS],
            hold: vec![0; CYLINDERS],
            tau: hydraulic::VALVE_TIME_CONSTANT,
            tau_hold: 250,
            x,
            u_prev: vec![0.0; CYLINDERS],
        }
    }

    /// The operator's next commands: held for a random while, then a new one; a third of the
    /// changes are quick reversals, a third full deflections (the pump saturates when several
    /// are), the rest anything in between or neutral.
    fn operate(&mut self) {
        for i in 0..CYLINDERS {
            if self.hold[i] > 0 {
                self.hold[i] -= 1;
                continue;
            }
            let choice = self.random.next();
            self.command[i] = if choice < 0.33 && self.command[i] != 0.0 {
                -self.command[i]
            } else if choice < 0.66 {
                SPEED_MAX * if self.random.next() < 0.5 { -1.0 } else { 1.0 }
            } else if choice < 0.8 {
                0.0
            } else {
                SPEED_MAX * (2.0 * self.random.next() - 1.0)
            };
            // Quick reversals: 0.1-0.5 s; long holds reach the stroke ends.
            let seconds = if choice < 0.33 {
                0.1 + 0.4 * self.random.next()
            } else {
                0.2 + 3.0 * self.random.next()
            };
            self.hold[i] = (seconds / INTERVAL) as usize;
        }
        if self.tau_hold == 0 {
            self.tau = 0.05 + 0.15 * self.random.next();
            self.tau_hold = (2.0 + 6.0 * self.random.next()) as usize * 50;
        } else {
            self.tau_hold -= 1;
        }
    }

    /// This step's data: the commands held over the horizon (lengths integrated from the
    /// measured ones, beyond the strokes if the command says so), the models scheduled per
    /// stage on the sign of the reference flow.
    fn load(&self, mpc: &mut Mpc) {
        let horizon = mpc.horizon();
        let mut reference = vec![0.0; horizon * 2 * CYLINDERS];
        for k in 0..horizon {
            let (lengths, flows) =
                reference[k * 2 * CYLINDERS..(k + 1) * 2 * CYLINDERS].split_at_mut(CYLINDERS);
            let mut signs = [0.0; CYLINDERS];
            for i in 0..CYLINDERS {
                let speed = self.command[i];
                let area = if speed >= 0.0 {
                    AREA_EXTEND
                } else {
                    AREA_RETRACT
                };
                lengths[i] = self.x[i] + speed * (k + 1) as f64 * INTERVAL;
                flows[i] = speed * area;
                signs[i] = speed;
            }
            let (a_c, b_c) = model(&signs, self.tau);
            mpc.set_stage_continuous_model(k, &a_c, &b_c, INTERVAL)
                .expect("valid model");
        }
        mpc.set_reference_trajectory(&reference)
            .expect("valid reference");
    }

    /// The plant over one interval: the first-order model with the true valve time constant
    /// (0.1 s) and the area of the actual flow direction; the end stops hold a cylinder.
    fn advance(&mut self, u: &[f64]) {
        let (a_c, b_c) = model(&self.x[CYLINDERS..], hydraulic::VALVE_TIME_CONSTANT);
        let (a, b) = mpc_core::discretize_zoh(&a_c, &b_c, INTERVAL).expect("valid model");
        let next = &a * DVector::from_column_slice(&self.x) + &b * DVector::from_column_slice(u);
        self.x.copy_from_slice(next.as_slice());
        for i in 0..CYLINDERS {
            if self.x[i] > LENGTH_MAX || self.x[i] < LENGTH_MIN {
                self.x[i] = self.x[i].clamp(LENGTH_MIN, LENGTH_MAX);
                self.x[CYLINDERS + i] = 0.0;
            }
        }
        self.u_prev.copy_from_slice(u);
    }
}

/// Eq 3.26 per cylinder with valve time constant `tau`, the area on the sign of `flows`.
fn model(flows: &[f64], tau: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut a = DMatrix::zeros(2 * CYLINDERS, 2 * CYLINDERS);
    let mut b = DMatrix::zeros(2 * CYLINDERS, CYLINDERS);
    for i in 0..CYLINDERS {
        let area = if flows[i] >= 0.0 {
            AREA_EXTEND
        } else {
            AREA_RETRACT
        };
        a[(i, CYLINDERS + i)] = 1.0 / area;
        a[(CYLINDERS + i, CYLINDERS + i)] = -1.0 / tau;
        b[(CYLINDERS + i, i)] = 1.0 / tau;
    }
    (a, b)
}

/// One step, for callgrind's `--toggle-collect` (kept out of line, and with a body of its own
/// so that the compiler does not merge it with [`step`]).
#[inline(never)]
fn measured_step(mpc: &mut Mpc, session: &Session, u: &mut [f64]) -> SolveInfo {
    std::hint::black_box(u.len());
    session.load(mpc);
    mpc.solve_into(&session.x, &session.u_prev, u)
}

/// The same step, not collected.
#[inline(never)]
fn step(mpc: &mut Mpc, session: &Session, u: &mut [f64]) -> SolveInfo {
    session.load(mpc);
    mpc.solve_into(&session.x, &session.u_prev, u)
}

fn argument(name: &str) -> Option<String> {
    let arguments: Vec<String> = std::env::args().collect();
    arguments
        .iter()
        .position(|a| a == name)
        .and_then(|i| arguments.get(i + 1).cloned())
}

fn main() {
    let steps: usize = argument("--steps").map_or(100_000, |v| v.parse().expect("--steps N"));
    let horizon: usize = argument("--horizon").map_or(10, |v| v.parse().expect("--horizon N"));
    let measure: Option<usize> =
        argument("--measure-step").map(|v| v.parse().expect("--measure-step K"));
    let backend = match argument("--backend").as_deref() {
        None | Some("riccati-active-set") => Backend::RiccatiActiveSet,
        Some("active-set") => Backend::ActiveSet,
        Some("riccati") => Backend::Riccati,
        Some("auto") => Backend::Auto,
        Some(other) => panic!("unknown backend {other}"),
    };
    let mut settings = SolverSettings {
        backend,
        ..SolverSettings::default()
    };
    settings.active_set.shift = match argument("--shift").as_deref() {
        None | Some("detect") => WorkingSetShift::Detect,
        Some("hold") => WorkingSetShift::Hold,
        Some("shift") => WorkingSetShift::Shift,
        Some(other) => panic!("unknown working-set start {other}"),
    };
    if let Some(limit) = argument("--max-iterations") {
        settings.active_set.max_iterations = limit.parse().expect("--max-iterations I");
    }
    let settings_shift = settings.active_set.shift;
    let config = hydraulic::config(CYLINDERS, horizon);
    let mut mpc = Mpc::new(config, settings).expect("valid configuration");
    let mut session = Session::new(0x5eed);
    let mut u = vec![0.0; CYLINDERS];
    let last = measure.map_or(steps, |k| k + 1);
    let mut times = Vec::with_capacity(last);
    let mut iterations = Vec::with_capacity(last);
    let mut failures = Vec::new();
    for index in 0..last {
        session.operate();
        let start = Instant::now();
        let info = if measure == Some(index) {
            measured_step(&mut mpc, &session, &mut u)
        } else {
            step(&mut mpc, &session, &mut u)
        };
        let time = start.elapsed().as_secs_f64();
        times.push(time);
        iterations.push(info.iterations);
        if !info.is_solved() {
            failures.push((index, info.status, time));
        }
        let applied = u.clone();
        session.advance(&applied);
    }
    if let Some(k) = measure {
        println!(
            "measured step {k}: {} iterations, {:.1} us",
            iterations[k],
            times[k] * 1e6
        );
        return;
    }
    let mut order: Vec<usize> = (0..times.len()).collect();
    order.sort_by(|&a, &b| times[a].total_cmp(&times[b]));
    let at = |fraction: f64| order[((order.len() - 1) as f64 * fraction).round() as usize];
    println!(
        "{steps} steps, N = {horizon}, {backend:?}, working set {:?}",
        settings_shift
    );
    for (label, fraction) in [
        ("p50", 0.5),
        ("p99", 0.99),
        ("p99.99", 0.9999),
        ("max", 1.0),
    ] {
        let index = at(fraction);
        println!(
            "{label:>7}: {:>9.1} us (step {index}, {} iterations)",
            times[index] * 1e6,
            iterations[index]
        );
    }
    let mut histogram = std::collections::BTreeMap::new();
    for &count in &iterations {
        let bucket = match count {
            0..=4 => count,
            5..=9 => 5,
            10..=19 => 10,
            20..=49 => 20,
            50..=99 => 50,
            _ => 100,
        };
        *histogram.entry(bucket).or_insert(0usize) += 1;
    }
    println!("iterations (bucket: steps):");
    for (bucket, count) in histogram {
        let label = match bucket {
            5 => "5-9".to_string(),
            10 => "10-19".to_string(),
            20 => "20-49".to_string(),
            50 => "50-99".to_string(),
            100 => ">=100".to_string(),
            value => value.to_string(),
        };
        println!("  {label:>6}: {count}");
    }
    let mut sorted = iterations.clone();
    sorted.sort_unstable();
    println!(
        "iterations p50 {} p99 {} p99.99 {} max {}",
        sorted[sorted.len() / 2],
        sorted[(sorted.len() - 1) * 99 / 100],
        sorted[((sorted.len() - 1) as f64 * 0.9999) as usize],
        sorted[sorted.len() - 1]
    );
    println!("failures (fallback applied): {}", failures.len());
    for (index, status, time) in failures.iter().take(10) {
        println!("  step {index}: {status:?} after {:.1} us", time * 1e6);
    }
}
