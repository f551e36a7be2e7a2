//! The stability and feasibility map of the unconstrained MPC + CLIK loop on the first-order
//! model (the analysis is `sim_harness::stability`): the scenario's cascade linearised at the
//! four sides of its square, the spectral radius against a plant with the valve time constant,
//! the piston areas and the leakage in error, checked by simulations of the same controller
//! code. [`run`] returns the map with the rho = 1 boundary of each point ([`Report`]).

use std::path::Path;

use serde::ser::{Serialize, SerializeStruct, Serializer};
use sim_harness::stability::{Analysis, MapSettings, StabilityMap, map, square_points};

use crate::{Error, Result};

/// Which ratio varies along a line of the grid (the other is held).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Along {
    /// Lines of constant tau ratio, the area ratio varying.
    Area,
    /// Lines of constant area ratio, the tau ratio varying.
    Tau,
}

/// Where rho crosses 1 at one operating point, as (tau ratio, area ratio) pairs.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Boundary {
    /// The operating point's name.
    pub point: String,
    /// The crossings along lines of constant tau ratio.
    pub along_area: Vec<(f64, f64)>,
    /// The crossings along lines of constant area ratio.
    pub along_tau: Vec<(f64, f64)>,
}

/// The map of one scenario (`stability.json` of `cargo xtask stability`, without `nominal
/// eigenvalues`, with the scenario, the boundaries and the wall time).
#[derive(Debug, Clone)]
pub struct Report {
    /// The scenario file.
    pub scenario: String,
    /// The map.
    pub map: StabilityMap,
    /// The rho = 1 boundary of each operating point (at leakage 0).
    pub boundaries: Vec<Boundary>,
    /// The wall time of the analysis \[s\].
    pub wall_time_s: f64,
}

/// The wall time of a run.
#[derive(serde::Serialize)]
struct Timing {
    wall_time_s: f64,
}

impl Serialize for Report {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        let m = &self.map;
        let mut s = serializer.serialize_struct("Report", 12)?;
        s.serialize_field("scenario", &self.scenario)?;
        s.serialize_field("settings", &m.settings)?;
        s.serialize_field("points", &m.points)?;
        s.serialize_field("gain_checks", &m.gain_checks)?;
        s.serialize_field("tau_ratios", &m.tau_ratios)?;
        s.serialize_field("area_ratios", &m.area_ratios)?;
        s.serialize_field("boundary_rho_1", &self.boundaries)?;
        s.serialize_field("leakage_radius_change", &m.leakage_radius_change)?;
        s.serialize_field("decay_checks", &m.decay_checks)?;
        s.serialize_field("growth_checks", &m.growth_checks)?;
        s.serialize_field("grid", &m.grid)?;
        s.serialize_field(
            "timing",
            &Timing {
                wall_time_s: self.wall_time_s,
            },
        )?;
        s.end()
    }
}

/// Maps the loop of the scenario at `scenario` over the grid of `settings`.
///
/// # Errors
/// The scenario's and the analysis' errors; [`Error::Stage`] where the operating points
/// cannot be found.
pub fn run(scenario: &Path, settings: &MapSettings) -> Result<Report> {
    let started = std::time::Instant::now();
    let analysis = Analysis::load(scenario)?;
    let points = square_points(&analysis).map_err(|source| Error::Stage {
        stage: "the operating points",
        source,
    })?;
    let map = map(&analysis, &points, settings)?;
    let boundaries = (0..map.points.len())
        .map(|p| Boundary {
            point: map.points[p].name.clone(),
            along_area: boundary(&map, p, Along::Area),
            along_tau: boundary(&map, p, Along::Tau),
        })
        .collect();
    Ok(Report {
        scenario: scenario.display().to_string(),
        map,
        boundaries,
        wall_time_s: started.elapsed().as_secs_f64(),
    })
}

/// The `(tau ratio, area ratio)` points between grid neighbours along `along` where rho
/// crosses 1 (interpolated in log rho over the log of the varying ratio), for one point and
/// leakage 0.
pub fn boundary(result: &StabilityMap, point: usize, along: Along) -> Vec<(f64, f64)> {
    let leak0 = result.settings.leakages[0];
    let lines = match along {
        Along::Area => &result.tau_ratios,
        Along::Tau => &result.area_ratios,
    };
    let mut out = Vec::new();
    for &held in lines {
        let row: Vec<(f64, f64)> = result
            .grid
            .iter()
            .filter(|g| g.point == point && g.error.leakage == leak0)
            .filter_map(|g| {
                let (held_value, varying) = match along {
                    Along::Area => (g.error.tau_ratio, g.error.area_ratio),
                    Along::Tau => (g.error.area_ratio, g.error.tau_ratio),
                };
                (held_value == held).then_some((varying, g.spectrum.radius))
            })
            .collect();
        for w in row.windows(2) {
            let ((v0, r0), (v1, r1)) = (w[0], w[1]);
            if (r0 - 1.0) * (r1 - 1.0) < 0.0 {
                let f = (r0.ln()) / (r0.ln() - r1.ln());
                let crossing = (v0.ln() + f * (v1.ln() - v0.ln())).exp();
                out.push(match along {
                    Along::Area => (held, crossing),
                    Along::Tau => (crossing, held),
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2 x 2 map of the nominal square in seconds: the MPC gain equals the solver's answer,
    /// the nominal loop is stable, leakage leaves the eigenvalues alone, and every simulation
    /// check's measured factor matches its spectral radius.
    #[test]
    fn small_map_agrees_with_simulation() {
        let scenario = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../scenarios/square/nominal.ron");
        let settings = MapSettings {
            grid: 2,
            feasibility_intervals: 50,
            ..MapSettings::default()
        };
        let report = run(&scenario, &settings).expect("map");
        let result = &report.map;
        for check in &result.gain_checks {
            assert!(check.max_relative_error < 1e-9, "{check:?}");
        }
        assert!(result.leakage_radius_change < 1e-12);
        let nominal = &result.decay_checks[0];
        assert_eq!(nominal.error, sim_harness::stability::ModelError::NONE);
        assert!(nominal.radius < 1.0);
        assert_eq!(nominal.constrained_intervals, 0, "{nominal:?}");
        let mut compared = 0;
        for c in result
            .decay_checks
            .iter()
            .filter(|c| c.constrained_intervals == 0)
        {
            // The controller's runs follow the linear loop's prediction over the same window,
            // and decay where it is stable.
            let relative = (c.measured_factor - c.predicted_factor).abs() / c.predicted_factor;
            assert!(relative < 0.005, "{c:?}");
            assert!((c.radius_at_kick - c.radius).abs() < 0.01, "{c:?}");
            if c.radius < 0.999 {
                assert!(c.measured_factor < 1.0, "{c:?}");
            }
            compared += 1;
        }
        assert!(compared >= 3, "{compared} unconstrained checks");

        // At the unstable corner of the tau axis (64 times slower valve, rho 1.004), the
        // controller's runs grow at the loop's rate. Tolerances: the growth rate ln|lambda| is
        // 4e-3 per interval, so the decay checks' agreement of 0.12 % in the factor is 30 % of
        // it; the fit's own bias on the exact linear prediction over the same window is a few
        // per cent, and the loop changes with the pose over the window's 6 s of motion.
        assert_eq!(result.growth_checks.len(), 1, "{:?}", result.growth_checks);
        let g = &result.growth_checks[0];
        assert_eq!(g.error.tau_ratio, 64.0);
        assert!(
            g.radius > 1.0 && (g.radius_at_kick - g.radius).abs() < 0.01 * (g.radius - 1.0) + 1e-4,
            "{g:?}"
        );
        assert!(
            g.window.1 - g.window.0 >= sim_harness::stability::MIN_GROWTH_WINDOW,
            "{g:?}"
        );
        let rate = |r: f64| r.ln() / g.radius_at_kick.ln();
        let (measured, argument) = g.measured_eigenvalue;
        assert!(measured > 1.0, "the difference grows: {g:?}");
        assert!(
            (rate(measured) - 1.0).abs() < 0.3,
            "measured rate {}: {g:?}",
            rate(measured)
        );
        assert!((rate(g.predicted_eigenvalue.0) - 1.0).abs() < 0.1, "{g:?}");
        assert!((argument / g.argument_at_kick - 1.0).abs() < 0.1, "{g:?}");
        // Sample by sample the runs follow the linear loop while it holds.
        let last = g.window.1;
        let ratio = g.series[last] / g.predicted[last];
        assert!((0.5..2.0).contains(&ratio), "{ratio}: {g:?}");

        // Each crossing of rho = 1 lies between two grid neighbours at its held ratio whose
        // radii straddle 1, and is named for its point.
        assert_eq!(report.boundaries.len(), result.points.len());
        let radius = |p: usize, tau: f64, area: f64| {
            result
                .grid
                .iter()
                .find(|g| {
                    g.point == p
                        && g.error.tau_ratio == tau
                        && g.error.area_ratio == area
                        && g.error.leakage == result.settings.leakages[0]
                })
                .map(|g| g.spectrum.radius)
        };
        let mut crossings = 0;
        for (p, b) in report.boundaries.iter().enumerate() {
            assert_eq!(b.point, result.points[p].name);
            for &(tau, area) in &b.along_tau {
                let (lo, hi) = (result.tau_ratios[0], result.tau_ratios[1]);
                assert!(lo < tau && tau < hi, "{tau}");
                let (r0, r1) = (radius(p, lo, area), radius(p, hi, area));
                let (r0, r1) = (r0.expect("grid"), r1.expect("grid"));
                assert!((r0 - 1.0) * (r1 - 1.0) < 0.0, "{r0} {r1}");
                crossings += 1;
            }
        }
        assert!(crossings > 0, "{:?}", report.boundaries);
    }
}
