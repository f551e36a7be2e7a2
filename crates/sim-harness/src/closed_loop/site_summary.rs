//! The work-site figures of a run (part of [`super::Summary`], flattened into `summary.json`):
//! the tool-mass estimate against the true payload, and the tipping margin with that payload.

use nalgebra::Vector4;
use serde::Serialize;

use super::record::Record;

/// How long after a change of payload the estimate is given to settle before it is scored \[s\].
pub const TOOL_MASS_SETTLING_S: f64 = 2.0;

/// The mass below which a tool-mass error is scored in kilograms instead of as a fraction:
/// 5 kg is 2 % of 250 kg, so a fraction of 0.02 is "within 2 % or 5 kg" \[kg\].
pub const TOOL_MASS_FLOOR_KG: f64 = 250.0;

/// The work-site figures (see the module docs). SI units; `None` where the run has no such
/// figure (no estimator, no records).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct WorksiteSummary {
    /// The tool-mass estimator's last payload estimate \[kg\] (`None`: estimator off).
    pub tool_mass_estimate_kg: Option<f64>,
    /// The largest tool-mass error more than [`TOOL_MASS_SETTLING_S`] after the start and
    /// after every change of payload, as a fraction of max(true payload,
    /// [`TOOL_MASS_FLOOR_KG`]) (`None`: estimator off, or no scored sample).
    pub max_tool_mass_error_after_settling: Option<f64>,
    /// The smallest tipping margin over the run with the true payload at the tool point \[m\]
    /// (arm-kinematics' `Robot::balance_at_tool_point`; `None` where the kinematics fails).
    pub min_tipping_margin: Option<f64>,
    /// The smallest clearance of the arm (its four links and the tool point, at the true
    /// lengths) from the scenario's virtual walls over the run \[m\] (`None`: no walls).
    pub min_wall_distance_m: Option<f64>,
    /// The deepest the arm went past a wall \[m\], >= 0 (`None`: no walls).
    pub max_wall_penetration_m: Option<f64>,
}

impl WorksiteSummary {
    /// The figures of `records` on `robot` at control interval `h` \[s\], with the virtual
    /// walls `walls`.
    pub fn of(
        robot: &arm_kinematics::Robot,
        walls: &[arm_control::worksite::Wall],
        records: &[Record],
        h: f64,
    ) -> Self {
        let estimate = records
            .last()
            .map(|r| r.tool_mass_estimate_kg)
            .filter(|m| m.is_finite());
        let mut worst: Option<f64> = None;
        let mut since_change = 0.0;
        let mut previous = records.first().map(|r| r.payload_kg);
        for r in records {
            if previous != Some(r.payload_kg) {
                since_change = 0.0;
                previous = Some(r.payload_kg);
            }
            if since_change >= TOOL_MASS_SETTLING_S - 1e-9 && r.tool_mass_estimate_kg.is_finite() {
                let error = (r.tool_mass_estimate_kg - r.payload_kg).abs()
                    / r.payload_kg.max(TOOL_MASS_FLOOR_KG);
                worst = Some(worst.map_or(error, |w| w.max(error)));
            }
            since_change += h;
        }
        let mut margin = f64::INFINITY;
        for r in records {
            match robot.balance_at_tool_point(&Vector4::from(r.lengths), r.payload_kg) {
                Ok(b) => margin = margin.min(b.margin),
                Err(_) => {
                    margin = f64::NAN;
                    break;
                }
            }
        }
        let wall_distance = if walls.is_empty() {
            None
        } else {
            records
                .iter()
                .filter_map(|r| {
                    arm_control::worksite::clearance(walls, robot, &Vector4::from(r.lengths))
                })
                .map(|(d, _)| d)
                .reduce(f64::min)
        };
        Self {
            min_wall_distance_m: wall_distance,
            max_wall_penetration_m: wall_distance.map(|d| (-d).max(0.0)),
            tool_mass_estimate_kg: estimate,
            max_tool_mass_error_after_settling: worst,
            min_tipping_margin: margin.is_finite().then_some(margin),
        }
    }
}
