//! The simulation checks of the linear loop's spectrum: a kicked run's decay ([`simulate_decay`])
//! and growth ([`simulate_growth`]) against the spectral radius.

use super::*;

/// A simulation check of the decay rate at one grid point.
#[derive(Debug, Clone, Serialize)]
pub struct DecayCheck {
    /// Operating point.
    pub point: String,
    /// The model error.
    pub error: ModelError,
    /// Spectral radius of the linear loop at the map's operating point.
    pub radius: f64,
    /// Spectral radius of the loop linearised at this run's own state at the kick.
    pub radius_at_kick: f64,
    /// Measured factor per interval of the kicked run's difference from the unkicked one
    /// (least-squares slope of its log norm over the window).
    pub measured_factor: f64,
    /// The same fit of the linear loop's prediction over the same window (the loop's transient
    /// included: near-repeated eigenvalues, the three CLIK coordinates', approach rho slowly).
    pub predicted_factor: f64,
    /// Window of the fit: intervals after the kick (from, to).
    pub window: (usize, usize),
    /// The difference's norm at the window's ends \[m\].
    pub difference_m: (f64, f64),
    /// The difference's length norm at every interval after the kick \[m\].
    pub series: Vec<f64>,
    /// The same norm predicted by the linear loop linearised at the kick \[m\].
    pub predicted: Vec<f64>,
    /// Intervals (of both runs, from the start to the window's end) in which a constraint was
    /// active, so that the loop was not the linear one (see [`feasible_error`] for the test).
    pub constrained_intervals: usize,
}

/// Runs the cascade against the true plant of `error` from rest at the point's lengths with
/// its command, twice; the second run's lengths are kicked by `kick` \[m\] after `kick_step`
/// intervals. Fits the decay factor per interval of the difference's length norm over
/// intervals `window` after the kick (stopping early once the difference exceeds 1e-4 m).
///
/// # Errors
/// Controller or plant failures.
pub fn simulate_decay(
    analysis: &Analysis,
    point: &OperatingPoint,
    radius: f64,
    error: &ModelError,
    kick: [f64; N],
    kick_step: usize,
    window: (usize, usize),
) -> Result<DecayCheck> {
    let l0 = Vector4::from(point.lengths);
    let command = Vector3::from(point.command);
    let limits = analysis.limits();
    let quiet = without_supervisor(analysis);
    let analysis = &quiet;
    let mut base = Loop::new(analysis, error, &l0, &l0)?;
    let mut kicked = Loop::new(analysis, error, &l0, &l0)?;
    let mut logs = Vec::new();
    let mut series = Vec::new();
    let mut ends = (f64::NAN, f64::NAN);
    let mut last = window.0;
    let mut radius_at_kick = f64::NAN;
    let mut predicted = Vec::new();
    let mut constrained_intervals = 0;
    for k in 0..kick_step + window.1 {
        if k == kick_step {
            let here = analysis.operating_point(
                "kick",
                Vector4::from(base.plant.lengths()),
                command,
                Some(base.controller.ik()),
            )?;
            let linear = analysis.linearise(&here, 0)?;
            radius_at_kick = linear.spectrum(error)?.radius;
            let m = linear.closed_loop(error)?;
            let mut z = loop_state_of_kick(&kick);
            for _ in 0..=window.1 {
                predicted.push(z.rows(LENGTHS, N).norm());
                z = &m * z;
            }
            for (state, dl) in kicked.plant.state.iter_mut().zip(kick) {
                state.position += dl;
            }
        }
        let d = length_difference(&base, &kicked);
        if k >= kick_step {
            series.push(d);
        }
        if k >= kick_step + window.0 {
            if logs.is_empty() {
                ends.0 = d;
            }
            ends.1 = d;
            logs.push(d.ln());
            last = k - kick_step;
            if d > 1e-4 {
                break;
            }
        }
        constrained_intervals += usize::from(!base.step(&command, &limits)?);
        constrained_intervals += usize::from(!kicked.step(&command, &limits)?);
    }
    let slope = least_squares_slope(&logs);
    let predicted_logs: Vec<f64> = predicted
        .iter()
        .skip(window.0)
        .take(logs.len())
        .map(|d| d.ln())
        .collect();
    let predicted_factor = least_squares_slope(&predicted_logs).exp();
    Ok(DecayCheck {
        point: point.name.clone(),
        error: *error,
        radius,
        radius_at_kick,
        measured_factor: slope.exp(),
        predicted_factor,
        window: (window.0, last),
        difference_m: ends,
        series,
        predicted,
        constrained_intervals,
    })
}

/// A simulation check of the growth at an unstable grid point (rho > 1): the difference of a
/// kicked run from an unkicked one, fitted over the intervals before either run leaves the
/// region where the loop is the linear one.
#[derive(Debug, Clone, Serialize)]
pub struct GrowthCheck {
    /// Operating point.
    pub point: String,
    /// The model error.
    pub error: ModelError,
    /// Spectral radius of the linear loop at the map's operating point.
    pub radius: f64,
    /// Spectral radius of the loop linearised at this run's own state at the kick.
    pub radius_at_kick: f64,
    /// The argument of that eigenvalue \[rad\] (0: a real mode).
    pub argument_at_kick: f64,
    /// The kick of the second run's lengths \[m\] (+- per cylinder).
    pub kick_m: f64,
    /// Interval of the kick (from the start).
    pub kick_step: usize,
    /// Intervals after the kick for which both runs stayed in the linear region: every
    /// interval unconstrained (see [`feasible_error`] for the test) and every valve flow and
    /// length increment of the sign the linearisation assumed. Capped by the longest window.
    pub linear_intervals: usize,
    /// Why the linear region ended (`None`: it did not within the longest window).
    pub left_by: Option<String>,
    /// Intervals (of either run, before the kick) in which a constraint was active.
    pub constrained_before_kick: usize,
    /// Window of the fit: intervals after the kick (from, to), inside the linear region.
    pub window: (usize, usize),
    /// Measured factor per interval of the difference's length norm (least-squares slope of
    /// its log over the window); NaN when the window is shorter than the fit needs.
    pub measured_factor: f64,
    /// The same fit of the linear loop's prediction (linearised at the kick) over the window.
    pub predicted_factor: f64,
    /// The dominant eigenvalue (modulus, argument \[rad\]) measured from the length
    /// differences over the window by a second-order recurrence fit (see
    /// [`simulate_growth`]): the growth factor per interval without the norm's oscillation.
    pub measured_eigenvalue: (f64, f64),
    /// The same fit of the linear loop's prediction.
    pub predicted_eigenvalue: (f64, f64),
    /// The difference's length norm at every interval after the kick, up to the end of the
    /// linear region \[m\].
    pub series: Vec<f64>,
    /// The same norm predicted by the linear loop \[m\].
    pub predicted: Vec<f64>,
}

/// Shortest fit window of [`simulate_growth`] (intervals): the slow unstable modes of a slow
/// valve turn by 0.03..0.04 rad per interval, so a window of 100 holds more than half a turn.
pub const MIN_GROWTH_WINDOW: usize = 100;

/// The growth check at an unstable grid point. Runs the cascade from rest at the point's
/// lengths with its command, twice, on the model's own plant for `kick_step` intervals (a
/// stable loop: it settles on the steady motion), then switches both plants to the true one of
/// `error` and kicks the second run's lengths by `kick` \[m\] (+-, alternating over the
/// cylinders). A valve's time constant changes nothing at that instant (in steady motion the
/// valve's flow is its command), so the unkicked run carries little of the unstable mode; from
/// rest on the true plant, the start's transient excites it so strongly that a constraint
/// becomes active within a few intervals (the pump limit at a 32 times slower valve), or flows
/// reverse (at an 8 times smaller area).
///
/// Both runs are followed while the loop is the linear one: the first interval in which either
/// run has a constraint active (MPC slack, a valve command at its box or the pump limit, an IK
/// relaxation or failure, a supervisor event) or a valve flow or a length increment of the
/// other sign than the linearisation's ends it, as does a difference above 1e-4 m (an amplitude
/// bound) or `longest` intervals. The loop is affine in that region, so the difference follows
/// the linear loop whatever the unkicked run does. Over the window from `skip` intervals after
/// the kick (the faster modes' share gone) to the end of the region, two fits of the measured
/// difference and, beside each, the same fit of the linear loop's prediction (linearised at the
/// kick): the slope of the log norm (as [`simulate_decay`]; it oscillates with the unstable
/// pair's period, comparable with the window), and the dominant eigenvalue of a second-order
/// recurrence fitted to the four length differences ([`GrowthCheck::measured_eigenvalue`]).
///
/// # Errors
/// Controller or plant failures, or a state at the kick the linearisation refuses.
#[allow(clippy::too_many_arguments)]
pub fn simulate_growth(
    analysis: &Analysis,
    point: &OperatingPoint,
    radius: f64,
    error: &ModelError,
    kick: f64,
    kick_step: usize,
    skip: usize,
    longest: usize,
) -> Result<GrowthCheck> {
    let l0 = Vector4::from(point.lengths);
    let command = Vector3::from(point.command);
    let limits = analysis.limits();
    let quiet = without_supervisor(analysis);
    let analysis = &quiet;
    // On the model's own plant up to the kick (the loop is stable there and settles on the
    // steady motion), then on the true one: a valve's time constant changes nothing at that
    // instant (in steady motion the flow is the command), so the unkicked run carries little
    // of the unstable mode and stays in the linear region long after the kick.
    let mut base = Loop::new(analysis, &ModelError::NONE, &l0, &l0)?;
    let mut kicked = Loop::new(analysis, &ModelError::NONE, &l0, &l0)?;
    let mut constrained_before_kick = 0;
    for _ in 0..kick_step {
        constrained_before_kick += usize::from(!base.step(&command, &limits)?);
        constrained_before_kick += usize::from(!kicked.step(&command, &limits)?);
    }
    let models = true_models(&analysis.machine.models, error);
    for run in [&mut base, &mut kicked] {
        run.plant.models = models;
        run.plant.leakage = error.leakage;
    }
    let here = analysis.operating_point(
        "kick",
        Vector4::from(base.plant.lengths()),
        command,
        Some(base.controller.ik()),
    )?;
    let signs = here.cylinder_velocity.map(f64::signum);
    let linear = analysis.linearise(&here, 0)?;
    let at_kick = linear.spectrum(error)?;
    let m = linear.closed_loop(error)?;
    let kick_vector: [f64; N] = std::array::from_fn(|i| if i % 2 == 0 { kick } else { -kick });
    for (state, dl) in kicked.plant.state.iter_mut().zip(kick_vector) {
        state.position += dl;
    }
    let mut z = loop_state_of_kick(&kick_vector);
    // The signs the linearisation assumed, of the flows and of the length increments.
    let same_signs = |run: &Loop, before: &[f64; N]| -> bool {
        let after = run.plant.lengths();
        (0..N).all(|i| {
            run.plant.state[i].valve_flow * signs[i] > 0.0
                && (after[i] - before[i]) * signs[i] > 0.0
        })
    };
    let mut series = Vec::new();
    let mut predicted = Vec::new();
    let mut measured_vectors: Vec<[f64; N]> = Vec::new();
    let mut predicted_vectors: Vec<[f64; N]> = Vec::new();
    let mut left_by = None;
    for j in 0..=longest {
        let d = length_difference(&base, &kicked);
        series.push(d);
        predicted.push(z.rows(LENGTHS, N).norm());
        let (lb, lk) = (base.plant.lengths(), kicked.plant.lengths());
        measured_vectors.push(std::array::from_fn(|i| lk[i] - lb[i]));
        predicted_vectors.push(std::array::from_fn(|i| z[LENGTHS + i]));
        if j == longest {
            break;
        }
        if d > 1e-4 {
            left_by = Some(format!(
                "the difference passed 1e-4 m {j} intervals after the kick"
            ));
            break;
        }
        let (before_base, before_kicked) = (base.plant.lengths(), kicked.plant.lengths());
        let inside = base.step(&command, &limits)? & kicked.step(&command, &limits)?;
        if !inside {
            left_by = Some(format!(
                "a constraint became active {j} intervals after the kick"
            ));
            break;
        }
        if !(same_signs(&base, &before_base) && same_signs(&kicked, &before_kicked)) {
            left_by = Some(format!(
                "a flow or a velocity reversed {j} intervals after the kick"
            ));
            break;
        }
        z = &m * z;
    }
    // series[j] for j <= the last interval stepped inside the region is the linear loop's.
    let linear_intervals = series.len() - 1;
    let end = linear_intervals;
    let long_enough = end >= skip + MIN_GROWTH_WINDOW;
    let nan = (f64::NAN, f64::NAN);
    let ((measured_factor, predicted_factor), (measured_eigenvalue, predicted_eigenvalue)) =
        if long_enough {
            let fit = |v: &[f64]| {
                let logs: Vec<f64> = v[skip..=end].iter().map(|d| d.ln()).collect();
                least_squares_slope(&logs).exp()
            };
            (
                (fit(&series), fit(&predicted)),
                (
                    second_order_fit(&measured_vectors[skip..=end]),
                    second_order_fit(&predicted_vectors[skip..=end]),
                ),
            )
        } else {
            (nan, (nan, nan))
        };
    let window = (skip, end);
    Ok(GrowthCheck {
        point: point.name.clone(),
        error: *error,
        radius,
        radius_at_kick: at_kick.radius,
        argument_at_kick: at_kick.argument,
        kick_m: kick,
        kick_step,
        linear_intervals,
        left_by,
        constrained_before_kick,
        window,
        measured_factor,
        predicted_factor,
        measured_eigenvalue,
        predicted_eigenvalue,
        series,
        predicted,
    })
}

/// The dominant eigenvalue (modulus, argument \[rad\]) of a sequence of vectors that follows a
/// second-order recurrence `x_{k+1} = p1 x_k + p2 x_{k-1}` (one real or a complex pair of
/// eigenvalues dominating it): `p1`, `p2` by least squares over every component and step, the
/// root of `z^2 - p1 z - p2` of largest modulus. Unlike the slope of the log norm, it is not
/// biased by the norm's oscillation under a complex pair. NaN for fewer than 3 vectors or a
/// singular fit.
pub(super) fn second_order_fit(x: &[[f64; N]]) -> (f64, f64) {
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for w in x.windows(3) {
        for i in 0..N {
            let (u, v, y) = (w[1][i], w[0][i], w[2][i]);
            a11 += u * u;
            a12 += u * v;
            a22 += v * v;
            b1 += u * y;
            b2 += v * y;
        }
    }
    let det = a11 * a22 - a12 * a12;
    let singular = det.abs() <= 1e-14 * (a11 * a22).abs() || !det.is_finite();
    if x.len() < 3 || singular {
        return (f64::NAN, f64::NAN);
    }
    let p1 = (b1 * a22 - b2 * a12) / det;
    let p2 = (a11 * b2 - a12 * b1) / det;
    let disc = p1 * p1 + 4.0 * p2;
    if disc < 0.0 {
        let modulus = (-p2).sqrt();
        (modulus, (p1 / (2.0 * modulus)).clamp(-1.0, 1.0).acos())
    } else {
        let r = (p1.abs() + disc.sqrt()) / 2.0;
        (r, if p1 < 0.0 { std::f64::consts::PI } else { 0.0 })
    }
}

/// The analysis with the supervisor off: the loop analysed is CLIK + MPC, and the supervisor's
/// fault checks, which would stop an arm whose valves disagree with their model, are off in the
/// simulation checks (the guards stay on).
pub(super) fn without_supervisor(analysis: &Analysis) -> Analysis {
    let mut quiet = analysis.clone();
    quiet.config.supervisor.enabled = false;
    quiet
}

/// The linear loop's state for a kick of the true lengths by `kick` \[m\] (nothing else moved).
pub(super) fn loop_state_of_kick(kick: &[f64; N]) -> nalgebra::DVector<f64> {
    let mut z = nalgebra::DVector::zeros(LOOP_STATES);
    for i in 0..N {
        z[LENGTHS + i] = kick[i];
    }
    z
}

/// The norm of the difference between two runs' true lengths \[m\].
pub(super) fn length_difference(a: &Loop, b: &Loop) -> f64 {
    a.plant
        .lengths()
        .iter()
        .zip(b.plant.lengths())
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

pub(super) fn least_squares_slope(y: &[f64]) -> f64 {
    let n = y.len() as f64;
    if y.len() < 2 {
        return f64::NAN;
    }
    let mean_x = (n - 1.0) / 2.0;
    let mean_y = y.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (i, v) in y.iter().enumerate() {
        let dx = i as f64 - mean_x;
        sxy += dx * (v - mean_y);
        sxx += dx * dx;
    }
    sxy / sxx
}
