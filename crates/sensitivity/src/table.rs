//! A dense table of numbers with named columns: designs (one column per parameter) and model
//! outputs (one column per metric), one row per run.

use std::ops::Range;

use crate::error::{Error, Result};

/// Rows of `f64` under named columns, stored row-major. A design holds one row per run and one
/// column per parameter; an outputs table one row per run and one column per metric, with NaN
/// marking a missing value (a failed run).
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    names: Vec<String>,
    data: Vec<f64>,
}

impl Table {
    /// A table with the given column names and row-major `data`; `data.len()` must be a
    /// multiple of the number of columns.
    pub fn new(names: Vec<String>, data: Vec<f64>) -> Result<Self> {
        if names.is_empty() {
            return Err(Error::SizeMismatch {
                what: "table columns".into(),
                expected: 1,
                found: 0,
            });
        }
        if !data.len().is_multiple_of(names.len()) {
            return Err(Error::SizeMismatch {
                what: format!("table values (a multiple of {} columns)", names.len()),
                expected: data.len().div_ceil(names.len()) * names.len(),
                found: data.len(),
            });
        }
        Ok(Self { names, data })
    }

    /// An empty table (no rows) with the given column names, to be filled by [`Table::push_row`].
    pub fn with_columns(names: Vec<String>) -> Result<Self> {
        Self::new(names, Vec::new())
    }

    /// Appends one row; its length must equal the number of columns.
    pub fn push_row(&mut self, row: &[f64]) -> Result<()> {
        if row.len() != self.names.len() {
            return Err(Error::SizeMismatch {
                what: "row length".into(),
                expected: self.names.len(),
                found: row.len(),
            });
        }
        self.data.extend_from_slice(row);
        Ok(())
    }

    /// The column names.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The number of columns.
    pub fn columns(&self) -> usize {
        self.names.len()
    }

    /// The number of rows.
    pub fn rows(&self) -> usize {
        self.data.len() / self.names.len()
    }

    /// Row `index`. Panics if `index >= rows()` (an indexing bug, not a user input).
    pub fn row(&self, index: usize) -> &[f64] {
        let k = self.names.len();
        &self.data[index * k..(index + 1) * k]
    }

    /// Iterates over the rows in order.
    pub fn iter_rows(&self) -> impl ExactSizeIterator<Item = &[f64]> + '_ {
        self.data.chunks_exact(self.names.len())
    }

    /// The value at (`row`, `column`).
    pub fn value(&self, row: usize, column: usize) -> f64 {
        self.data[row * self.names.len() + column]
    }

    /// The position of the column called `name`.
    pub fn column_index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// All values, row-major.
    pub fn data(&self) -> &[f64] {
        &self.data
    }

    /// A new table holding the rows in `range` (for example one shard of a design).
    pub fn slice_rows(&self, range: Range<usize>) -> Result<Self> {
        if range.start > range.end || range.end > self.rows() {
            return Err(Error::SizeMismatch {
                what: format!("row range {range:?} of a table"),
                expected: self.rows(),
                found: range.end,
            });
        }
        let k = self.names.len();
        Ok(Self {
            names: self.names.clone(),
            data: self.data[range.start * k..range.end * k].to_vec(),
        })
    }

    /// The tables stacked in order (for example the outputs of several shards). All must have
    /// the same column names in the same order.
    pub fn concat(tables: &[Self]) -> Result<Self> {
        let Some(first) = tables.first() else {
            return Err(Error::SizeMismatch {
                what: "tables to concatenate".into(),
                expected: 1,
                found: 0,
            });
        };
        let mut data = Vec::with_capacity(tables.iter().map(|t| t.data.len()).sum());
        for (i, t) in tables.iter().enumerate() {
            if t.names != first.names {
                return Err(Error::Csv {
                    source_name: format!("table {i} of {}", tables.len()),
                    line: None,
                    column: None,
                    message: format!(
                        "columns {:?} differ from the first table's {:?}",
                        t.names, first.names
                    ),
                });
            }
            data.extend_from_slice(&t.data);
        }
        Ok(Self {
            names: first.names.clone(),
            data,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: &[&str]) -> Vec<String> {
        n.iter().map(|s| (*s).to_owned()).collect()
    }

    #[test]
    fn rows_and_slices() -> Result<()> {
        let t = Table::new(names(&["a", "b"]), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0])?;
        assert_eq!(t.rows(), 3);
        assert_eq!(t.row(1), &[3.0, 4.0]);
        assert_eq!(t.value(2, 1), 6.0);
        assert_eq!(t.column_index("b"), Some(1));
        let s = t.slice_rows(1..3)?;
        assert_eq!(s.data(), &[3.0, 4.0, 5.0, 6.0]);
        let joined = Table::concat(&[t.slice_rows(0..1)?, s])?;
        assert_eq!(joined, t);
        Ok(())
    }

    #[test]
    fn bad_shapes_are_errors() {
        assert!(Table::new(names(&["a", "b"]), vec![1.0, 2.0, 3.0]).is_err());
        assert!(Table::new(Vec::new(), vec![]).is_err());
        let mut t = Table::with_columns(names(&["a"])).expect("one column");
        assert!(t.push_row(&[1.0, 2.0]).is_err());
        assert!(t.slice_rows(0..1).is_err());
        let other = Table::with_columns(names(&["b"])).expect("one column");
        assert!(Table::concat(&[t, other]).is_err());
    }
}
