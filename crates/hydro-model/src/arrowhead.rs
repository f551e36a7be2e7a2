//! The plant's arrowhead iteration matrix in a packed form, for [`crate::rosenbrock`]'s hot
//! loops: each cylinder's block with its border rows and columns in fixed-size arrays, so that
//! the factorisation and the four solves of every ROS34PW2 step run without index arithmetic
//! or bounds checks on the 22 x 22 dense buffer.
//!
//! The arithmetic is that of the dense-buffer arrowhead routines in `rosenbrock.rs`
//! (`arrow_lu_factor`, `arrow_lu_solve`), operation for operation and in the same order, so
//! the results are bit for bit the same (a test checks it; a zero's sign aside, see
//! [`PackedArrow::solve`]); only the storage differs. The
//! solves multiply by the reciprocals of `U`'s diagonal, which the factorisation keeps (both
//! forms: a division costs several multiplications on this machine), apply each block's row
//! interchanges as one gather, and keep the border rows in registers while the blocks add to
//! them. Measured by instruction count and side by side on the four-cylinder benchmark second
//! (docs/hydraulics.md, "The arrowhead factorisation").

/// One diagonal block of `S` states with its part of the border (`B` states), column-major
/// within each array: `diag[c][r]` is the entry of row `o + r`, column `o + c` (`o` the block's
/// first state); `low[c][r]` that of border row `r` in column `o + c`; `up[c][r]` that of row
/// `o + r` in border column `c`.
#[derive(Debug, Clone, Copy)]
struct Block<const S: usize, const B: usize> {
    diag: [[f64; S]; S],
    low: [[f64; B]; S],
    up: [[f64; S]; B],
    /// The block's row interchanges composed: after them, block-local row `i` holds the
    /// original row `order[i]`.
    order: [usize; S],
    /// After [`PackedArrow::factor`]: the reciprocals of `U`'s diagonal in this block (the
    /// solves multiply by them).
    inverse_pivots: [f64; S],
}

impl<const S: usize, const B: usize> Default for Block<S, B> {
    fn default() -> Self {
        Self {
            diag: [[0.0; S]; S],
            low: [[0.0; B]; S],
            up: [[0.0; S]; B],
            order: [0; S],
            inverse_pivots: [0.0; S],
        }
    }
}

/// An `n x n` arrowhead (`n = S count + B`): `count` diagonal blocks of `S` states coupled only
/// through the last `B` states, stored by block. It holds either a matrix (a Jacobian, an
/// iteration matrix) or, after [`Self::factor`], its LU factors (`P A = L U`, partial pivoting
/// within each block, then among the border rows).
#[derive(Debug, Clone)]
pub(crate) struct PackedArrow<const S: usize, const B: usize> {
    blocks: Vec<Block<S, B>>,
    /// `corner[c][r]`: border row `r`, border column `c`.
    corner: [[f64; B]; B],
    /// The border rows' interchanges composed, as `Block::order` (border-local indices).
    corner_order: [usize; B],
    /// The reciprocals of `U`'s diagonal in the corner.
    corner_inverse_pivots: [f64; B],
}

impl<const S: usize, const B: usize> PackedArrow<S, B> {
    /// A zero arrowhead of `count` blocks.
    pub(crate) fn new(count: usize) -> Self {
        Self {
            blocks: vec![Block::default(); count],
            corner: [[0.0; B]; B],
            corner_order: [0; B],
            corner_inverse_pivots: [0.0; B],
        }
    }

    /// The matrix's order.
    pub(crate) fn order(&self) -> usize {
        S * self.blocks.len() + B
    }

    /// Takes the pattern's entries of the column-major `n x n` `dense` (whose entries outside
    /// the pattern the caller has checked to be zero). `false` (and nothing taken) if `dense`
    /// is not of this order.
    pub(crate) fn pack(&mut self, dense: &[f64]) -> bool {
        let n = self.order();
        let border = n - B;
        if dense.len() != n * n {
            return false;
        }
        for (k, block) in self.blocks.iter_mut().enumerate() {
            let o = k * S;
            for c in 0..S {
                let column = &dense[(o + c) * n..(o + c + 1) * n];
                block.diag[c].copy_from_slice(&column[o..o + S]);
                block.low[c].copy_from_slice(&column[border..]);
            }
            for c in 0..B {
                let column = &dense[(border + c) * n..(border + c + 1) * n];
                block.up[c].copy_from_slice(&column[o..o + S]);
            }
        }
        for c in 0..B {
            let column = &dense[(border + c) * n..(border + c + 1) * n];
            self.corner[c].copy_from_slice(&column[border..]);
        }
        true
    }

    /// `self = I - h gamma J` over the pattern, from the packed Jacobian `jac` (same
    /// arithmetic as the dense `iteration_matrix`: `-h * gamma * j`, then `+ 1` on the
    /// diagonal). `jac` must have as many blocks.
    pub(crate) fn set_iteration_matrix(&mut self, jac: &Self, h: f64, gamma: f64) {
        let scale = |j: f64| -h * gamma * j;
        for (w, j) in self.blocks.iter_mut().zip(&jac.blocks) {
            for c in 0..S {
                for r in 0..S {
                    w.diag[c][r] = scale(j.diag[c][r]);
                }
                w.diag[c][c] += 1.0;
                for r in 0..B {
                    w.low[c][r] = scale(j.low[c][r]);
                }
            }
            for c in 0..B {
                for r in 0..S {
                    w.up[c][r] = scale(j.up[c][r]);
                }
            }
        }
        for c in 0..B {
            for r in 0..B {
                self.corner[c][r] = scale(jac.corner[c][r]);
            }
            self.corner[c][c] += 1.0;
        }
    }

    /// In-place LU factorisation: partial pivoting within each block with the threshold
    /// `threshold` against the column's border rows, then partial pivoting among the border
    /// rows of the Schur complement (whose interchanges swap the border rows of every column).
    /// `false` if a block pivot fails the threshold or a pivot is zero or not finite; the
    /// matrix is then partly eliminated.
    pub(crate) fn factor(&mut self, threshold: f64) -> bool {
        let corner = &mut self.corner;
        for block in &mut self.blocks {
            block.order = std::array::from_fn(|i| i);
            for col in 0..S {
                let (mut best, mut best_abs) = (col, block.diag[col][col].abs());
                for row in col + 1..S {
                    let v = block.diag[col][row].abs();
                    if v > best_abs {
                        best = row;
                        best_abs = v;
                    }
                }
                let border_abs = block.low[col].iter().fold(0.0_f64, |m, v| m.max(v.abs()));
                if !(best_abs.is_finite() && best_abs > 0.0 && best_abs >= threshold * border_abs) {
                    return false;
                }
                if best != col {
                    block.order.swap(col, best);
                    // the two rows are zero outside this block's and the border's columns
                    for c in 0..S {
                        block.diag[c].swap(col, best);
                    }
                    for c in 0..B {
                        block.up[c].swap(col, best);
                    }
                }
                let inv = 1.0 / block.diag[col][col];
                block.inverse_pivots[col] = inv;
                for r in col + 1..S {
                    block.diag[col][r] *= inv;
                }
                for r in 0..B {
                    block.low[col][r] *= inv;
                }
                let (pivot_diag, pivot_low) = (block.diag[col], block.low[col]);
                for c in col + 1..S {
                    let factor = block.diag[c][col];
                    if factor != 0.0 {
                        for r in col + 1..S {
                            block.diag[c][r] -= pivot_diag[r] * factor;
                        }
                        for r in 0..B {
                            block.low[c][r] -= pivot_low[r] * factor;
                        }
                    }
                }
                for c in 0..B {
                    let factor = block.up[c][col];
                    if factor != 0.0 {
                        for r in col + 1..S {
                            block.up[c][r] -= pivot_diag[r] * factor;
                        }
                        for r in 0..B {
                            corner[c][r] -= pivot_low[r] * factor;
                        }
                    }
                }
            }
        }
        // the border's Schur complement, densely
        self.corner_order = std::array::from_fn(|i| i);
        for col in 0..B {
            let (mut best, mut best_abs) = (col, corner[col][col].abs());
            for row in col + 1..B {
                let v = corner[col][row].abs();
                if v > best_abs {
                    best = row;
                    best_abs = v;
                }
            }
            if best_abs.is_nan() || best_abs <= 0.0 || best_abs.is_infinite() {
                return false;
            }
            if best != col {
                self.corner_order.swap(col, best);
                for block in &mut self.blocks {
                    for c in 0..S {
                        block.low[c].swap(col, best);
                    }
                }
                for c in 0..B {
                    corner[c].swap(col, best);
                }
            }
            let inv = 1.0 / corner[col][col];
            self.corner_inverse_pivots[col] = inv;
            for r in col + 1..B {
                corner[col][r] *= inv;
            }
            let multipliers = corner[col];
            for column in corner.iter_mut().skip(col + 1) {
                let factor = column[col];
                if factor != 0.0 {
                    for r in col + 1..B {
                        column[r] -= multipliers[r] * factor;
                    }
                }
            }
        }
        true
    }

    /// Solves `A x = b` in place with the factors of [`Self::factor`]. `b` must have the
    /// matrix's order (otherwise it is left as it is).
    ///
    /// Two passes over the blocks: the interchanges and `L` block by block (the border rows
    /// accumulating every block's part in block order), the border's `L` and `U`, then each
    /// block's share of the border columns of `U` (last border column first) and its own `U`.
    /// Each entry sees the same operations in the same order as the column-by-column loops on
    /// the dense buffer, but for one: those skip a column whose multiplier is zero, these
    /// subtract its zero products (branch-free), which can only flip the sign of a zero entry.
    pub(crate) fn solve(&self, b: &mut [f64]) {
        let border = S * self.blocks.len();
        if b.len() != border + B {
            return;
        }
        let (head, tail_slice) = b.split_at_mut(border);
        let Ok(tail_ref) = <&mut [f64; B]>::try_from(tail_slice) else {
            return;
        };
        // the border part in registers while every block adds to it
        let mut tail: [f64; B] = std::array::from_fn(|i| tail_ref[self.corner_order[i] % B]);
        for (block, y) in self.blocks.iter().zip(head.chunks_exact_mut(S)) {
            let y = fixed::<S>(y);
            // the interchanges as one gather (`order` holds indices below S)
            let mut x: [f64; S] = std::array::from_fn(|i| y[block.order[i] % S]);
            for c in 0..S {
                let v = x[c];
                for r in c + 1..S {
                    x[r] -= block.diag[c][r] * v;
                }
                for r in 0..B {
                    tail[r] -= block.low[c][r] * v;
                }
            }
            y.copy_from_slice(&x);
        }
        for c in 0..B {
            let v = tail[c];
            for r in c + 1..B {
                tail[r] -= self.corner[c][r] * v;
            }
        }
        for c in (0..B).rev() {
            tail[c] *= self.corner_inverse_pivots[c];
            let v = tail[c];
            for r in 0..c {
                tail[r] -= self.corner[c][r] * v;
            }
        }
        *tail_ref = tail;
        for (block, y) in self.blocks.iter().zip(head.chunks_exact_mut(S)) {
            let mut x = *fixed::<S>(y);
            for c in (0..B).rev() {
                let v = tail[c];
                for r in 0..S {
                    x[r] -= block.up[c][r] * v;
                }
            }
            for c in (0..S).rev() {
                x[c] *= block.inverse_pivots[c];
                let v = x[c];
                for r in 0..c {
                    x[r] -= block.diag[c][r] * v;
                }
            }
            y.copy_from_slice(&x);
        }
    }
}

/// A chunk of `chunks_exact_mut(N)` as the array it is (so that the loops over it need no
/// bounds checks).
fn fixed<const N: usize>(chunk: &mut [f64]) -> &mut [f64; N] {
    chunk
        .try_into()
        .expect("chunks_exact_mut(N) yields chunks of N")
}
