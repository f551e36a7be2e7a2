//! One-at-a-time (OAT) designs (thesis sections 2.3.1 and 3.1.2, Table 3.1): each parameter in
//! turn over a list of values while all others stay at nominal.

use std::ops::Range;

use crate::error::{Error, Result, invalid_setting};
use crate::space::ParameterSpace;
use crate::table::Table;

/// The runs that sweep one parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct OatSweep {
    /// The swept parameter's position in the space.
    pub parameter: usize,
    /// Its name.
    pub name: String,
    /// The values it takes, in order, in its SI unit.
    pub values: Vec<f64>,
    /// The design rows of this sweep (one per value, in the same order).
    pub rows: Range<usize>,
}

/// An OAT design in physical units. Row 0 is the nominal point (every parameter at its nominal
/// value: arithmetic mean of a linear range, geometric mean of a log range); then, parameter by
/// parameter in the space's order, one row per listed value with the others at nominal.
#[derive(Debug, Clone, PartialEq)]
pub struct OatDesign {
    nominal: Vec<f64>,
    sweeps: Vec<OatSweep>,
    points: Table,
}

impl OatDesign {
    /// A design sweeping parameter `i` over `values[i]` (SI units, each within the parameter's
    /// range). An empty list leaves that parameter out of the sweep.
    pub fn new(space: &ParameterSpace, values: &[Vec<f64>]) -> Result<Self> {
        if values.len() != space.len() {
            return Err(Error::SizeMismatch {
                what: "OAT value lists (one per parameter)".into(),
                expected: space.len(),
                found: values.len(),
            });
        }
        let nominal = space.nominal();
        let mut points = Table::with_columns(space.names())?;
        points.push_row(&nominal)?;
        let mut sweeps = Vec::new();
        let mut row = nominal.clone();
        for (i, (parameter, list)) in space.parameters().iter().zip(values).enumerate() {
            if list.is_empty() {
                continue;
            }
            let start = points.rows();
            for &v in list {
                let x = parameter.to_unit(v);
                if !v.is_finite()
                    || !(-crate::space::UNIT_TOLERANCE..=1.0 + crate::space::UNIT_TOLERANCE)
                        .contains(&x)
                {
                    return Err(Error::InvalidParameter {
                        index: i,
                        name: parameter.name.clone(),
                        field: "values",
                        value: v.to_string(),
                        reason: format!(
                            "OAT values must lie in [min, max] = [{}, {}]",
                            parameter.min, parameter.max
                        ),
                    });
                }
                row[i] = v;
                points.push_row(&row)?;
            }
            row[i] = nominal[i];
            sweeps.push(OatSweep {
                parameter: i,
                name: parameter.name.clone(),
                values: list.clone(),
                rows: start..points.rows(),
            });
        }
        Ok(Self {
            nominal,
            sweeps,
            points,
        })
    }

    /// A design from the values listed in the problem file (`values` of each parameter, as in
    /// Table 3.1); a parameter without listed values gets `default_points` values evenly spaced
    /// in the unit interval from `min` to `max` (so decades for a log scale spanning decades).
    pub fn from_listed_values(space: &ParameterSpace, default_points: usize) -> Result<Self> {
        if default_points < 2 {
            return Err(invalid_setting(
                "default_points",
                default_points,
                "an OAT sweep needs at least 2 points (min and max)",
            ));
        }
        let values: Vec<Vec<f64>> = space
            .parameters()
            .iter()
            .map(|p| {
                if p.values.is_empty() {
                    let n = (default_points - 1) as f64;
                    (0..default_points)
                        .map(|j| p.to_physical(j as f64 / n))
                        .collect()
                } else {
                    p.values.clone()
                }
            })
            .collect();
        Self::new(space, &values)
    }

    /// The nominal point (SI units).
    pub fn nominal(&self) -> &[f64] {
        &self.nominal
    }

    /// The sweeps, in parameter order.
    pub fn sweeps(&self) -> &[OatSweep] {
        &self.sweeps
    }

    /// All runs: the nominal point first, then the sweeps.
    pub fn points(&self) -> &Table {
        &self.points
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::space::{Parameter, Scale};

    fn table_3_1_subset() -> Result<ParameterSpace> {
        ParameterSpace::new(vec![
            Parameter {
                values: vec![0.05, 0.10, 0.15, 0.20],
                ..Parameter::new("tau_v", 0.05, 0.20, Scale::Linear)
            },
            Parameter {
                values: vec![1.0, 10.0, 100.0, 1000.0],
                ..Parameter::new("c_v", 1.0, 1000.0, Scale::Log)
            },
            Parameter::new("m_p", 1.0, 100.0, Scale::Log),
        ])
    }

    #[test]
    fn sweeps_hold_the_others_at_nominal() -> Result<()> {
        let space = table_3_1_subset()?;
        let design = OatDesign::from_listed_values(&space, 3)?;
        let nominal = design.nominal();
        assert!((nominal[0] - 0.125).abs() < 1e-15);
        assert!((nominal[1] - 1000f64.sqrt()).abs() < 1e-12);
        assert!((nominal[2] - 10.0).abs() < 1e-12);
        assert_eq!(design.points().rows(), 1 + 4 + 4 + 3);
        assert_eq!(design.points().row(0), nominal);
        for sweep in design.sweeps() {
            assert_eq!(sweep.rows.len(), sweep.values.len());
            for (row, &v) in sweep.rows.clone().zip(&sweep.values) {
                let point = design.points().row(row);
                for (j, (&p, &n)) in point.iter().zip(nominal).enumerate() {
                    if j == sweep.parameter {
                        assert_eq!(p, v)
                    } else {
                        assert_eq!(p, n)
                    }
                }
            }
        }
        // The unlisted log parameter got min, geometric mean, max.
        let m_p = &design.sweeps()[2];
        assert_eq!(m_p.values[0], 1.0);
        assert!((m_p.values[1] - 10.0).abs() < 1e-12);
        assert_eq!(m_p.values[2], 100.0);
        Ok(())
    }

    #[test]
    fn out_of_range_values_are_rejected() -> Result<()> {
        let space = table_3_1_subset()?;
        let err =
            OatDesign::new(&space, &[vec![0.3], vec![], vec![]]).expect_err("0.3 > max accepted");
        assert!(
            err.to_string().contains("tau_v") && err.to_string().contains("0.3"),
            "{err}"
        );
        assert!(OatDesign::new(&space, &[vec![]]).is_err());
        assert!(OatDesign::from_listed_values(&space, 1).is_err());
        Ok(())
    }
}
