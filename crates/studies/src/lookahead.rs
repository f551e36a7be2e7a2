//! The operator look-ahead's trade-off (thesis sections 5.1.3 and 6.2; `docs/lookahead.md`):
//! every scenario runs with its operator's command shaped by each added delay d, in three
//! families ([`Family`]): a pure delay, a moving average of the same group delay (window
//! 2 d + h), and both (a delay of d / 2 and a window of d + h). Each run gives the max and RMS
//! contour error, the time-indexed error and the delay actually added ([`Row`]).

use serde::Serialize;
use sim_harness::arm_control::shaping::CommandShaping;
use sim_harness::closed_loop;
use sim_harness::scenario::Setup;

use crate::{Error, Result};

/// The scenarios of the default sweep (relative to the workspace root): the nominal square and
/// the two joystick paths of `scenarios/lookahead/` (diagonals with quick reversals, pitch
/// changes).
pub const DEFAULT_SCENARIOS: [&str; 3] = [
    "scenarios/square/nominal.ron",
    "scenarios/lookahead/diagonals_reversals.ron",
    "scenarios/lookahead/pitch_changes.ron",
];

/// The added delays of the default sweep \[s\].
pub const DEFAULT_DELAYS_S: [f64; 9] = [0.0, 0.02, 0.04, 0.06, 0.08, 0.1, 0.12, 0.16, 0.2];

/// How a command shaping reaches one added delay d \[s\] at interval h \[s\].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Family {
    /// A pure delay of d.
    Delay,
    /// A moving average over 2 d + h: group delay d.
    MovingAverage,
    /// Both: a delay of d / 2 and a moving average over d + h (group delay d / 2 + d / 2).
    Both,
}

impl Family {
    /// The three families, in the order of a sweep.
    pub const ALL: [Self; 3] = [Self::Delay, Self::MovingAverage, Self::Both];

    /// The family's name in tables and legends.
    pub fn label(self) -> &'static str {
        match self {
            Self::Delay => "delay",
            Self::MovingAverage => "moving average",
            Self::Both => "delay + moving average",
        }
    }

    /// The shaping of this family for an added delay `delay_s` at control interval `h` \[s\].
    pub fn shaping(self, delay_s: f64, h: f64) -> CommandShaping {
        let window = |w: f64| if delay_s > 0.0 { vec![w] } else { Vec::new() };
        match self {
            Self::Delay => CommandShaping::delay(delay_s),
            Self::MovingAverage => CommandShaping {
                delay_s: 0.0,
                smoothing_windows_s: window(2.0 * delay_s + h),
            },
            Self::Both => CommandShaping {
                delay_s: 0.5 * delay_s,
                smoothing_windows_s: window(delay_s + h),
            },
        }
    }
}

/// What to sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// The added delays \[s\], each from 0 to 2 s; the zero delay runs once per scenario.
    pub delays_s: Vec<f64>,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            delays_s: DEFAULT_DELAYS_S.to_vec(),
        }
    }
}

/// The largest added delay of a sweep \[s\].
pub const MAX_DELAY_S: f64 = 2.0;

/// One run of the sweep (SI units).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// The scenario's name.
    pub case: String,
    /// The shaping family.
    pub shaping: Family,
    /// The delay asked for \[s\].
    pub requested_delay_s: f64,
    /// The delay the shaping adds (its group delay) \[s\].
    pub added_delay_s: f64,
    /// Whether the run reached the end of its script.
    pub completed: bool,
    /// Largest contour error \[m\].
    pub max_contour_error_m: f64,
    /// RMS contour error \[m\].
    pub rms_contour_error_m: f64,
    /// Largest time-indexed error along x \[m\].
    pub max_position_error_x_m: f64,
    /// Largest time-indexed error along z \[m\].
    pub max_position_error_z_m: f64,
    /// Largest pitch error \[rad\].
    pub max_pitch_error_rad: f64,
    /// Intervals in which a cartesian limit of the IK had to give.
    pub ik_relaxations: usize,
    /// MPC steps that failed.
    pub solver_failures: usize,
}

/// The runs of a sweep over `cases` scenarios: (scenario index, family, delay \[s\]), the zero
/// delay once per scenario.
pub fn plan(cases: usize, settings: &Settings) -> Vec<(usize, Family, f64)> {
    let mut runs = Vec::new();
    for index in 0..cases {
        for &d in &settings.delays_s {
            runs.push((index, Family::Delay, d));
            if d > 0.0 {
                runs.push((index, Family::MovingAverage, d));
                runs.push((index, Family::Both, d));
            }
        }
    }
    runs
}

/// Runs the sweep over `setups` (joystick scripts: a predefined path is followed unshaped and
/// refused), one row per run of [`plan`], in its order; `progress(done, total, running)` before
/// each run and once at the end.
///
/// # Errors
/// A delay outside 0 to [`MAX_DELAY_S`], a scenario with a predefined path, a shaping the
/// scenario refuses, or a run that fails.
pub fn run(
    setups: &[Setup],
    settings: &Settings,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<Vec<Row>> {
    for (i, &d) in settings.delays_s.iter().enumerate() {
        if !(d.is_finite() && (0.0..=MAX_DELAY_S).contains(&d)) {
            return Err(Error::Invalid {
                field: format!("delays_s[{i}]"),
                value: d,
                expected: format!("a delay from 0 to {MAX_DELAY_S} s"),
            });
        }
    }
    for setup in setups {
        if setup.scenario.operator.path().is_some() {
            return Err(Error::Scenario {
                case: setup.scenario.name.clone(),
                message: "a predefined path is followed unshaped; the look-ahead sweep needs a joystick script".into(),
            });
        }
    }
    let runs = plan(setups.len(), settings);
    let total = runs.len();
    let mut rows = Vec::with_capacity(total);
    for (done, (index, family, delay_s)) in runs.into_iter().enumerate() {
        let mut setup = setups[index].clone();
        let h = setup.scenario.control_interval_s;
        setup.scenario.shaping = family.shaping(delay_s, h);
        setup.scenario.validate()?;
        progress(
            done,
            total,
            &format!(
                "{} {} {:.0} ms",
                setup.scenario.name,
                family.label(),
                delay_s * 1e3
            ),
        );
        let s = closed_loop::run(&setup, &mut |_| {})?.summary;
        rows.push(Row {
            case: s.case,
            shaping: family,
            requested_delay_s: delay_s,
            added_delay_s: s.added_delay_s,
            completed: s.completed,
            max_contour_error_m: s.max_contour_error_m,
            rms_contour_error_m: s.rms_contour_error_m,
            max_position_error_x_m: s.max_abs_position_error_m.x,
            max_position_error_z_m: s.max_abs_position_error_m.z,
            max_pitch_error_rad: s.max_abs_pitch_error_rad,
            ik_relaxations: s.ik_relaxations,
            solver_failures: s.solver_failures,
        });
    }
    progress(total, total, "");
    Ok(rows)
}
