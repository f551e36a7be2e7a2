//! The stability and feasibility map over the model-error grid ([`map`]), at the operating
//! points of the scenario's square ([`square_points`]).

use super::*;

/// Settings of [`map`].
#[derive(Debug, Clone, Serialize)]
pub struct MapSettings {
    /// Points per axis of the tau ratio x area ratio grid (log-spaced).
    pub grid: usize,
    /// tau_v,true / tau_v,model from .. to.
    pub tau_range: (f64, f64),
    /// A_true / A_model from .. to.
    pub area_range: (f64, f64),
    /// Leakage coefficients c_l \[m^3/(Pa s)\] (the leakage axis; 0 first).
    pub leakages: Vec<f64>,
    /// Intervals watched by the feasibility search.
    pub feasibility_intervals: usize,
    /// Intervals watched by each decay check after its kick (from, to).
    pub decay_window: (usize, usize),
    /// Seed of the gain check's points.
    pub seed: u64,
    /// Intervals on the model's own plant before each growth check's switch and kick.
    pub growth_kick_step: usize,
    /// Window of each growth check's fit after the kick (from, longest to).
    pub growth_window: (usize, usize),
}

impl Default for MapSettings {
    /// A 9 x 9 grid over tau ratios 1/4..64 and area ratios 1/8..8 (ratio 1 on both), Table
    /// 3.1's leakage decades, 150 intervals (3 s at 20 ms) of feasibility, decay windows of
    /// intervals 50..300 after the kick, growth checks kicked after 100 intervals (2 s) and
    /// fitted from 50 to at most 400 intervals after the kick.
    fn default() -> Self {
        Self {
            grid: 9,
            tau_range: (0.25, 64.0),
            area_range: (0.125, 8.0),
            leakages: vec![0.0, 1e-13, 1e-12, 1e-11],
            feasibility_intervals: 150,
            decay_window: (50, 300),
            seed: 19,
            growth_kick_step: 100,
            growth_window: (50, 400),
        }
    }
}

/// One grid point of the map.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct MapPoint {
    /// Index of the operating point.
    pub point: usize,
    /// The model error.
    pub error: ModelError,
    /// The loop's dominant eigenvalue.
    pub spectrum: Spectrum,
    /// The feasibility (at the first operating point's pose only).
    pub feasibility: Option<Feasibility>,
}

/// The map: operating points, gain checks, grid, simulation checks.
#[derive(Debug, Clone, Serialize)]
pub struct StabilityMap {
    /// The settings.
    pub settings: MapSettings,
    /// The operating points (the first is the scenario's start pose).
    pub points: Vec<OperatingPoint>,
    /// The MPC gain's check at each point.
    pub gain_checks: Vec<GainCheck>,
    /// Grid axes.
    pub tau_ratios: Vec<f64>,
    /// Grid axes.
    pub area_ratios: Vec<f64>,
    /// Every grid point (point, tau, area, leakage).
    pub grid: Vec<MapPoint>,
    /// Largest |rho(c_l) - rho(0)| over the leakage axis (the eigenvalues do not depend on it).
    pub leakage_radius_change: f64,
    /// The simulation checks.
    pub decay_checks: Vec<DecayCheck>,
    /// The growth checks at unstable grid points (see [`map`]).
    pub growth_checks: Vec<GrowthCheck>,
    /// Every eigenvalue (modulus, argument) of the loop without model error, per point.
    pub nominal_eigenvalues: Vec<Vec<(f64, f64)>>,
}

pub(super) fn log_spaced(range: (f64, f64), n: usize) -> Vec<f64> {
    if n == 1 {
        return vec![(range.0 * range.1).sqrt()];
    }
    (0..n)
        .map(|i| range.0 * (range.1 / range.0).powf(i as f64 / (n - 1) as f64))
        .collect()
}

/// Intervals into a side at which it is linearised (0.5 s at 20 ms: the start of the side's
/// motion has settled).
pub const SETTLING_INTERVALS: usize = 25;

/// The operating points of the scenario's square: each side linearised [`SETTLING_INTERVALS`] intervals
/// after its first corner, moving along it, at the loop's state there (the cascade run on the
/// nominal plant from the start). A
/// scenario that is not a square gives its start pose moving +x at 0.1 m/s.
///
/// # Errors
/// Controller, IK or plant failures.
pub fn square_points(analysis: &Analysis) -> Result<Vec<OperatingPoint>> {
    let start = analysis.setup.initial_lengths;
    let (side, speed, ccw) = match &analysis.setup.scenario.operator {
        crate::operator::OperatorScript::Square {
            side_m,
            speed_m_s,
            counter_clockwise,
            ..
        } => (*side_m, *speed_m_s, *counter_clockwise),
        _ => {
            return Ok(vec![analysis.operating_point(
                "start +x",
                start,
                Vector3::new(0.1, 0.0, 0.0),
                None,
            )?]);
        }
    };
    let sides: [(&str, Vector3<f64>); 4] = if ccw {
        [
            ("+x", Vector3::new(speed, 0.0, 0.0)),
            ("+z", Vector3::new(0.0, speed, 0.0)),
            ("-x", Vector3::new(-speed, 0.0, 0.0)),
            ("-z", Vector3::new(0.0, -speed, 0.0)),
        ]
    } else {
        [
            ("+z", Vector3::new(0.0, speed, 0.0)),
            ("+x", Vector3::new(speed, 0.0, 0.0)),
            ("-z", Vector3::new(0.0, -speed, 0.0)),
            ("-x", Vector3::new(-speed, 0.0, 0.0)),
        ]
    };
    let limits = analysis.limits();
    let mut run = Loop::new(analysis, &ModelError::NONE, &start, &start)?;
    let steps = (side / speed / analysis.h()).round() as usize;
    let lead = SETTLING_INTERVALS.min(steps);
    let mut points = Vec::new();
    for (k, (name, command)) in sides.iter().enumerate() {
        for _ in 0..lead {
            run.step(command, &limits)?;
        }
        let lengths = Vector4::from(run.plant.lengths());
        let label = if k == 0 {
            format!("side 1 {name}")
        } else {
            format!("side {} {name}", k + 1)
        };
        let ik = run.controller.ik().clone();
        points.push(analysis.operating_point(&label, lengths, *command, Some(&ik))?);
        for _ in lead..steps {
            run.step(command, &limits)?;
        }
    }
    Ok(points)
}

/// The map of `settings` at `points`: the spectral radius at every grid point, the leakage
/// axis, the feasibility at the first point's pose, decay checks by simulation at the first
/// point (no error, the smallest and largest tau ratio, the grid's last stable and first
/// unstable tau ratio at area ratio 1, both area extremes, and the largest leakage), and
/// growth checks ([`simulate_growth`]) at the grid's first unstable and largest tau ratio at
/// area ratio 1 (when unstable), at the point farthest from a flow reversal (the largest
/// smallest |L_dot|). Unstable area ratios get none: the plant's area cannot be switched in
/// steady motion without a jump of L_dot = Q / A, and from rest their flows reverse at once.
///
/// # Errors
/// A grid of zero points or non-positive ranges, or a failure of a linearisation or a run.
pub fn map(
    analysis: &Analysis,
    points: &[OperatingPoint],
    settings: &MapSettings,
) -> Result<StabilityMap> {
    if settings.grid == 0 || settings.grid > 200 {
        return Err(invalid(
            "grid",
            settings.grid as f64,
            "1..=200 points per axis",
        ));
    }
    for (field, (a, b)) in [
        ("tau_range", settings.tau_range),
        ("area_range", settings.area_range),
    ] {
        if !(a > 0.0 && b >= a && b.is_finite()) {
            return Err(invalid(field, a, "0 < from <= to, finite"));
        }
    }
    if points.is_empty() {
        return Err(invalid("points", 0.0, "at least one operating point"));
    }
    let tau_ratios = log_spaced(settings.tau_range, settings.grid);
    let area_ratios = log_spaced(settings.area_range, settings.grid);
    let mut linear = Vec::with_capacity(points.len());
    for (k, point) in points.iter().enumerate() {
        linear.push(analysis.linearise(point, settings.seed + k as u64)?);
    }
    let start = Vector4::from(points[0].lengths);
    let mut grid = Vec::new();
    let mut leakage_radius_change: f64 = 0.0;
    for (p, lin) in linear.iter().enumerate() {
        for &tau_ratio in &tau_ratios {
            for &area_ratio in &area_ratios {
                let mut base = f64::NAN;
                for &leakage in &settings.leakages {
                    let error = ModelError {
                        tau_ratio,
                        area_ratio,
                        leakage,
                    };
                    let spectrum = lin.spectrum(&error)?;
                    if base.is_nan() {
                        base = spectrum.radius;
                    }
                    leakage_radius_change =
                        leakage_radius_change.max((spectrum.radius - base).abs());
                    let feasibility = (p == 0 && leakage == settings.leakages[0])
                        .then(|| {
                            feasible_error(analysis, &start, &error, settings.feasibility_intervals)
                        })
                        .transpose()?;
                    grid.push(MapPoint {
                        point: p,
                        error,
                        spectrum,
                        feasibility,
                    });
                }
            }
        }
    }

    // Decay checks at the first point.
    let radius_at = |error: &ModelError| linear[0].spectrum(error);
    let mut errors = vec![ModelError::NONE];
    let at_unit_area: Vec<(f64, f64)> = tau_ratios
        .iter()
        .map(|&t| {
            let e = ModelError {
                tau_ratio: t,
                ..ModelError::NONE
            };
            radius_at(&e).map(|s| (t, s.radius))
        })
        .collect::<Result<_>>()?;
    let mut push = |e: ModelError| {
        if !errors.contains(&e) {
            errors.push(e);
        }
    };
    let with_tau = |t: f64| ModelError {
        tau_ratio: t,
        ..ModelError::NONE
    };
    push(with_tau(tau_ratios[0]));
    if let Some((t, _)) = at_unit_area.iter().rev().find(|(_, r)| *r < 1.0) {
        push(with_tau(*t));
    }
    if let Some((t, _)) = at_unit_area.iter().find(|(_, r)| *r > 1.0) {
        push(with_tau(*t));
    }
    push(with_tau(tau_ratios[tau_ratios.len() - 1]));
    let along_area: Vec<(f64, f64)> = area_ratios
        .iter()
        .map(|&a| {
            let e = ModelError {
                area_ratio: a,
                ..ModelError::NONE
            };
            radius_at(&e).map(|s| (a, s.radius))
        })
        .collect::<Result<_>>()?;
    // The last stable and first unstable area ratio below 1 (the boundary on the small side).
    let below: Vec<&(f64, f64)> = along_area.iter().filter(|(a, _)| *a < 1.0).collect();
    if let Some(((a0, _), (a1, _))) = below
        .windows(2)
        .find(|w| (w[0].1 - 1.0) * (w[1].1 - 1.0) < 0.0)
        .map(|w| (*w[0], *w[1]))
    {
        for a in [a0, a1] {
            push(ModelError {
                area_ratio: a,
                ..ModelError::NONE
            });
        }
    }
    for a in [area_ratios[0], area_ratios[area_ratios.len() - 1]] {
        push(ModelError {
            area_ratio: a,
            ..ModelError::NONE
        });
    }
    if let Some(&leak) = settings.leakages.iter().rev().find(|l| **l > 0.0) {
        push(ModelError {
            leakage: leak,
            ..ModelError::NONE
        });
    }
    let kick = [1e-6, -1e-6, 1e-6, -1e-6];
    let mut decay_checks = Vec::new();
    for error in &errors {
        let radius = radius_at(error)?.radius;
        decay_checks.push(simulate_decay(
            analysis,
            &points[0],
            radius,
            error,
            kick,
            SETTLING_INTERVALS,
            settings.decay_window,
        )?);
    }
    // Growth checks at the unstable tau ratios, at the point farthest from a flow reversal.
    let smallest_speed = |p: &OperatingPoint| {
        p.cylinder_velocity
            .iter()
            .fold(f64::INFINITY, |m, v| m.min(v.abs()))
    };
    let steady = (0..points.len())
        .max_by(|&a, &b| smallest_speed(&points[a]).total_cmp(&smallest_speed(&points[b])))
        .unwrap_or(0);
    let mut unstable_taus: Vec<f64> = Vec::new();
    if let Some((t, _)) = at_unit_area.iter().find(|(_, r)| *r > 1.0) {
        unstable_taus.push(*t);
    }
    if let Some(&(t, r)) = at_unit_area.last()
        && r > 1.0
        && !unstable_taus.contains(&t)
    {
        unstable_taus.push(t);
    }
    let mut growth_checks = Vec::new();
    for t in unstable_taus {
        let error = with_tau(t);
        growth_checks.push(simulate_growth(
            analysis,
            &points[steady],
            linear[steady].spectrum(&error)?.radius,
            &error,
            1e-8,
            settings.growth_kick_step,
            settings.growth_window.0,
            settings.growth_window.1,
        )?);
    }
    Ok(StabilityMap {
        settings: settings.clone(),
        points: points.to_vec(),
        gain_checks: linear.iter().map(|l| l.gain_check).collect(),
        tau_ratios,
        area_ratios,
        grid,
        leakage_radius_change,
        decay_checks,
        growth_checks,
        nominal_eigenvalues: linear
            .iter()
            .map(|l| l.eigenvalues(&ModelError::NONE))
            .collect::<Result<_>>()?,
    })
}
