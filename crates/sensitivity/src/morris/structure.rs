//! The trajectory structure of a Morris design, read from its points: which parameter each step
//! moves and by how much. Reading it from the design itself (rather than from the settings that
//! made it) is what lets designs from other tools, such as SALib with its `Delta = p/(2(p-1))`,
//! analyse correctly.

use crate::error::{Error, Result};
use crate::space::{ParameterSpace, UNIT_TOLERANCE};
use crate::table::Table;

/// Unit-space differences at most this large count as "unchanged". A parameter that does not
/// move keeps its printed value, so its difference is exactly zero; a Morris step is at least
/// one grid spacing.
const MOVE_TOLERANCE: f64 = 1e-9;

/// The largest number of levels [`Trajectories::levels`] tries when inferring the grid.
const MAX_INFERRED_LEVELS: usize = 1000;

/// One step of a trajectory: the parameter that moves and its signed step in unit space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Move {
    /// The moved parameter's position in the space.
    pub parameter: usize,
    /// The change of its unit coordinate, `+Delta` or `-Delta`.
    pub step: f64,
}

/// A design as Morris trajectories: the points in unit space and, for each of the `k` steps of
/// each trajectory, the move. Rows `t (k+1) ..= t (k+1) + k` are trajectory `t`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectories {
    unit: Table,
    moves: Vec<Move>,
}

impl Trajectories {
    /// From points and moves already known to be consistent (the generator's own output).
    pub(crate) fn from_parts(unit: Table, moves: Vec<Move>) -> Result<Self> {
        let expected = unit.rows() / (unit.columns() + 1) * unit.columns();
        if moves.len() != expected {
            return Err(Error::SizeMismatch {
                what: "moves of a design".into(),
                expected,
                found: moves.len(),
            });
        }
        Ok(Self { unit, moves })
    }

    /// Reads the structure of a design given in physical units, columns in the order of `space`.
    /// Every value must lie in its parameter's range; the rows must form trajectories of `k + 1`
    /// points in which each step moves exactly one parameter and each parameter moves once.
    pub fn from_physical(space: &ParameterSpace, physical: &Table) -> Result<Self> {
        if physical.names() != space.names().as_slice() {
            return Err(Error::DesignStructure {
                message: format!(
                    "design columns {:?} are not the problem's parameters {:?} in order",
                    physical.names(),
                    space.names()
                ),
            });
        }
        let mut unit = Table::with_columns(space.names())?;
        let mut point = vec![0.0; space.len()];
        for (row, values) in physical.iter_rows().enumerate() {
            for ((x, &v), p) in point.iter_mut().zip(values).zip(space.parameters()) {
                let u = p.to_unit(v);
                if !u.is_finite() || !(-UNIT_TOLERANCE..=1.0 + UNIT_TOLERANCE).contains(&u) {
                    return Err(Error::DesignStructure {
                        message: format!(
                            "row {} (1-based, not counting a header), column '{}': value {v} is outside [min, max] = [{}, {}]",
                            row + 1,
                            p.name,
                            p.min,
                            p.max
                        ),
                    });
                }
                *x = u.clamp(0.0, 1.0);
            }
            unit.push_row(&point)?;
        }
        Self::from_unit(unit)
    }

    /// Reads the structure of a design given in unit space.
    pub fn from_unit(unit: Table) -> Result<Self> {
        let k = unit.columns();
        let rows = unit.rows();
        if rows == 0 || !rows.is_multiple_of(k + 1) {
            return Err(Error::DesignStructure {
                message: format!(
                    "{rows} rows is not a whole number of trajectories of k + 1 = {} points (k = {k} parameters)",
                    k + 1
                ),
            });
        }
        let r = rows / (k + 1);
        let mut moves = Vec::with_capacity(r * k);
        let mut moved_at = vec![usize::MAX; k];
        for t in 0..r {
            moved_at.fill(usize::MAX);
            let first = t * (k + 1);
            for s in 0..k {
                let (a, b) = (unit.row(first + s), unit.row(first + s + 1));
                let mut changed = (0..k).filter(|&i| (b[i] - a[i]).abs() > MOVE_TOLERANCE);
                let rows_text = format!(
                    "trajectory {} (1-based), rows {}-{} (1-based, not counting a header)",
                    t + 1,
                    first + s + 1,
                    first + s + 2
                );
                let Some(i) = changed.next() else {
                    return Err(Error::DesignStructure {
                        message: format!(
                            "{rows_text}: no parameter changes; each step must move exactly one"
                        ),
                    });
                };
                if let Some(j) = changed.next() {
                    return Err(Error::DesignStructure {
                        message: format!(
                            "{rows_text}: parameters '{}' and '{}' both change; each step must move exactly one",
                            unit.names()[i],
                            unit.names()[j]
                        ),
                    });
                }
                if moved_at[i] != usize::MAX {
                    return Err(Error::DesignStructure {
                        message: format!(
                            "{rows_text}: parameter '{}' moves a second time (first at step {}); each parameter must move once per trajectory",
                            unit.names()[i],
                            moved_at[i] + 1
                        ),
                    });
                }
                moved_at[i] = s;
                moves.push(Move {
                    parameter: i,
                    step: b[i] - a[i],
                });
            }
        }
        Ok(Self { unit, moves })
    }

    /// The points in unit space.
    pub fn unit(&self) -> &Table {
        &self.unit
    }

    /// The moves, trajectory by trajectory, `k` per trajectory in step order.
    pub fn moves(&self) -> &[Move] {
        &self.moves
    }

    /// The number of trajectories, `r`.
    pub fn trajectories(&self) -> usize {
        self.unit.rows() / (self.unit.columns() + 1)
    }

    /// The number of parameters, `k`.
    pub fn parameters(&self) -> usize {
        self.unit.columns()
    }

    /// The parameter names.
    pub fn names(&self) -> &[String] {
        self.unit.names()
    }

    /// The step `Delta` if every move has the same size (within 1e-9), else `None`. On a grid
    /// of `p` levels (see [`Trajectories::levels`]) it is given as the exact multiple `j/(p-1)`.
    pub fn delta(&self) -> Option<f64> {
        let first = self.moves.first()?.step.abs();
        if !self
            .moves
            .iter()
            .all(|m| (m.step.abs() - first).abs() <= 1e-9)
        {
            return None;
        }
        let on_grid = self.levels().and_then(|p| {
            let spacing = (p - 1) as f64;
            let j = (first * spacing).round();
            ((first * spacing - j).abs() <= 1e-6).then_some(j / spacing)
        });
        Some(on_grid.unwrap_or(first))
    }

    /// The smallest number of levels `p` (up to 1000) whose grid `{0, 1/(p-1), ..., 1}` holds
    /// every coordinate of the design (within 1e-6), or `None`.
    pub fn levels(&self) -> Option<usize> {
        (2..=MAX_INFERRED_LEVELS).find(|&p| {
            let spacing = (p - 1) as f64;
            self.unit
                .data()
                .iter()
                .all(|&x| (x * spacing - (x * spacing).round()).abs() <= 1e-6)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(rows: &[[f64; 2]]) -> Table {
        Table::new(
            vec!["a".into(), "b".into()],
            rows.iter().flatten().copied().collect(),
        )
        .expect("valid table")
    }

    #[test]
    fn reads_moves_steps_and_grid() -> Result<()> {
        let t = Trajectories::from_unit(unit(&[
            [0.0, 1.0],
            [2.0 / 3.0, 1.0],
            [2.0 / 3.0, 1.0 / 3.0],
            [1.0, 0.0],
            [1.0, 2.0 / 3.0],
            [1.0 / 3.0, 2.0 / 3.0],
        ]))?;
        assert_eq!(t.trajectories(), 2);
        assert_eq!(
            t.moves().iter().map(|m| m.parameter).collect::<Vec<_>>(),
            [0, 1, 1, 0]
        );
        assert!((t.moves()[1].step + 2.0 / 3.0).abs() < 1e-15);
        assert!((t.delta().expect("uniform step") - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(t.levels(), Some(4));
        Ok(())
    }

    #[test]
    fn malformed_designs_are_explained() {
        let cases = [
            (unit(&[[0.0, 0.0], [0.5, 0.0]]), "whole number"),
            (
                unit(&[[0.0, 0.0], [0.0, 0.0], [0.5, 0.0]]),
                "no parameter changes",
            ),
            (unit(&[[0.0, 0.0], [0.5, 0.5], [0.5, 0.0]]), "both change"),
            (unit(&[[0.0, 0.0], [0.5, 0.0], [0.0, 0.0]]), "second time"),
        ];
        for (table, needle) in cases {
            let msg = Trajectories::from_unit(table)
                .expect_err("malformed design accepted")
                .to_string();
            assert!(msg.contains(needle), "{msg}");
        }
    }
}
