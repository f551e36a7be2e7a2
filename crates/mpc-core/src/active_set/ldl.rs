//! `L D L'` factor of the working set's dual Hessian, updated (not redone) when a constraint
//! enters (a new last row: one triangular solve) or leaves (the trailing block takes a
//! rank-one update, method C1 of Gill, Golub, Murray and Saunders 1974; stable because the
//! weight is positive). Fixed capacity, allocation-free.

pub(crate) struct Ldl {
    capacity: usize,
    size: usize,
    /// Unit lower triangle, row by row, packed: row `i` (its `i` entries left of the
    /// diagonal, which is not stored) starts at `i (i - 1) / 2`.
    lower: Vec<f64>,
    diagonal: Vec<f64>,
    work: Vec<f64>,
}

/// Where row `i` of the packed triangle starts.
fn start(i: usize) -> usize {
    i * i.saturating_sub(1) / 2
}

impl Ldl {
    pub(crate) fn new(capacity: usize) -> Self {
        Self {
            capacity,
            size: 0,
            lower: vec![0.0; capacity * capacity.saturating_sub(1) / 2],
            diagonal: vec![0.0; capacity],
            work: vec![0.0; capacity],
        }
    }

    #[cfg(test)]
    pub(crate) fn size(&self) -> usize {
        self.size
    }

    pub(crate) fn is_full(&self) -> bool {
        self.size == self.capacity
    }

    pub(crate) fn clear(&mut self) {
        self.size = 0;
    }

    /// The Schur complement `diagonal - c' M^-1 c` of a new last row/column `(c, diagonal)`;
    /// leaves the factor unchanged. `scratch` receives `L^-1 c` (length `size`).
    pub(crate) fn schur(&self, column: &[f64], diagonal: f64, scratch: &mut [f64]) -> f64 {
        let size = self.size;
        let mut pivot = diagonal;
        for i in 0..size {
            let row = &self.lower[start(i)..start(i) + i];
            let value = column[i] - crate::dense::dot(row, &scratch[..i]);
            scratch[i] = value;
            pivot -= value * value / self.diagonal[i];
        }
        pivot
    }

    /// Appends a row/column whose [`Ldl::schur`] gave `pivot` and `scratch`.
    pub(crate) fn append(&mut self, scratch: &[f64], pivot: f64) {
        let size = self.size;
        let row = start(size);
        for i in 0..size {
            self.lower[row + i] = scratch[i] / self.diagonal[i];
        }
        self.diagonal[size] = pivot;
        self.size += 1;
    }

    /// Removes row/column `index`.
    pub(crate) fn remove(&mut self, index: usize) {
        let size = self.size;
        debug_assert!(index < size);
        // Column `index` below the diagonal, then rows shifted up without that column.
        for r in index + 1..size {
            self.work[r - 1] = self.lower[start(r) + index];
            let (source, target) = (start(r), start(r - 1));
            for c in 0..index {
                self.lower[target + c] = self.lower[source + c];
            }
            for c in index + 1..r {
                self.lower[target + c - 1] = self.lower[source + c];
            }
        }
        let mut alpha = self.diagonal[index];
        for i in index + 1..size {
            self.diagonal[i - 1] = self.diagonal[i];
        }
        self.size -= 1;
        // Trailing block += alpha w w'.
        for j in index..self.size {
            let p = self.work[j];
            let previous = self.diagonal[j];
            let updated = previous + alpha * p * p;
            let beta = p * alpha / updated;
            alpha = previous * alpha / updated;
            self.diagonal[j] = updated;
            for r in j + 1..self.size {
                self.work[r] -= p * self.lower[start(r) + j];
                self.lower[start(r) + j] += beta * self.work[r];
            }
        }
    }

    /// Solves `L D L' x = b` in place.
    pub(crate) fn solve(&self, values: &mut [f64]) {
        let size = self.size;
        for i in 0..size {
            let row = &self.lower[start(i)..start(i) + i];
            values[i] -= crate::dense::dot(row, &values[..i]);
        }
        for i in 0..size {
            values[i] /= self.diagonal[i];
        }
        for i in (0..size).rev() {
            let value = values[i];
            for k in 0..i {
                values[k] -= self.lower[start(i) + k] * value;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Ldl;
    use nalgebra::{DMatrix, DVector};

    /// Appending and removing in any order factors exactly the matrix of the remaining rows.
    #[test]
    fn updates_match_the_matrix_of_the_remaining_rows() {
        let size = 9;
        let factor = DMatrix::from_fn(size, size + 3, |i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0);
        let matrix = &factor * factor.transpose() + DMatrix::identity(size, size);
        let mut ldl = Ldl::new(size);
        let mut rows: Vec<usize> = Vec::new();
        let mut scratch = vec![0.0; size];
        let mut column = vec![0.0; size];
        let check = |ldl: &Ldl, rows: &[usize]| {
            let sub = DMatrix::from_fn(rows.len(), rows.len(), |i, j| matrix[(rows[i], rows[j])]);
            let rhs = DVector::from_fn(rows.len(), |i, _| i as f64 + 1.0);
            let mut x = rhs.as_slice().to_vec();
            ldl.solve(&mut x);
            let residual = &sub * DVector::from_vec(x) - rhs;
            assert!(residual.amax() < 1e-9, "{rows:?}: {}", residual.amax());
        };
        for (step, &(add, index)) in [
            (true, 3),
            (true, 0),
            (true, 7),
            (true, 5),
            (false, 1),
            (true, 2),
            (true, 8),
            (false, 0),
            (false, 3),
            (true, 4),
            (true, 1),
        ]
        .iter()
        .enumerate()
        {
            if add {
                for (slot, &row) in rows.iter().enumerate() {
                    column[slot] = matrix[(row, index)];
                }
                let pivot = ldl.schur(&column, matrix[(index, index)], &mut scratch);
                assert!(pivot > 0.0, "step {step}");
                ldl.append(&scratch, pivot);
                rows.push(index);
            } else {
                ldl.remove(index);
                rows.remove(index);
            }
            assert_eq!(ldl.size(), rows.len());
            check(&ldl, &rows);
        }
    }
}
