//! The plant's arrowhead iteration matrix in a packed form, for [`crate::rosenbrock`]'s hot
//! loops: each cylinder's block with its border rows and columns in fixed-size arrays, so that
//! the factorisation, the four solves and the three Jacobian products of every ROS34PW2 step
//! run without index arithmetic or bounds checks on the 22 x 22 dense buffer.
//!
//! The arithmetic is that of the dense-buffer arrowhead routines in `rosenbrock.rs`
//! (`arrow_lu_factor`, `FixedArrow::solve`, `FixedArrow::product`), operation for operation and
//! in the same order, so the results are bit for bit the same (a test checks it); only the
//! storage differs. Measured by instruction count on the four-cylinder benchmark second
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
    /// Row interchanges of the block's elimination, as block-local row indices.
    pivots: [usize; S],
}

impl<const S: usize, const B: usize> Default for Block<S, B> {
    fn default() -> Self {
        Self {
            diag: [[0.0; S]; S],
            low: [[0.0; B]; S],
            up: [[0.0; S]; B],
            pivots: [0; S],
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
    /// Row interchanges among the border rows (border-local indices).
    corner_pivots: [usize; B],
}

impl<const S: usize, const B: usize> PackedArrow<S, B> {
    /// A zero arrowhead of `count` blocks.
    pub(crate) fn new(count: usize) -> Self {
        Self {
            blocks: vec![Block::default(); count],
            corner: [[0.0; B]; B],
            corner_pivots: [0; B],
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
                block.pivots[col] = best;
                if best != col {
                    // the two rows are zero outside this block's and the border's columns
                    for c in 0..S {
                        block.diag[c].swap(col, best);
                    }
                    for c in 0..B {
                        block.up[c].swap(col, best);
                    }
                }
                let inv = 1.0 / block.diag[col][col];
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
            self.corner_pivots[col] = best;
            if best != col {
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
    /// the dense buffer.
    pub(crate) fn solve(&self, b: &mut [f64]) {
        let border = S * self.blocks.len();
        if b.len() != border + B {
            return;
        }
        let (head, tail) = b.split_at_mut(border);
        let Ok(tail) = <&mut [f64; B]>::try_from(tail) else {
            return;
        };
        for (c, &p) in self.corner_pivots.iter().enumerate() {
            tail.swap(c, p);
        }
        for (block, y) in self.blocks.iter().zip(head.chunks_exact_mut(S)) {
            let y = fixed::<S>(y);
            for (c, &p) in block.pivots.iter().enumerate() {
                y.swap(c, p);
            }
            for c in 0..S {
                let v = y[c];
                if v == 0.0 {
                    continue;
                }
                for r in c + 1..S {
                    y[r] -= block.diag[c][r] * v;
                }
                for r in 0..B {
                    tail[r] -= block.low[c][r] * v;
                }
            }
        }
        for c in 0..B {
            let v = tail[c];
            for r in c + 1..B {
                tail[r] -= self.corner[c][r] * v;
            }
        }
        for c in (0..B).rev() {
            tail[c] /= self.corner[c][c];
            let v = tail[c];
            if v == 0.0 {
                continue;
            }
            for r in 0..c {
                tail[r] -= self.corner[c][r] * v;
            }
        }
        let tail = *tail;
        for (block, y) in self.blocks.iter().zip(head.chunks_exact_mut(S)) {
            let y = fixed::<S>(y);
            for c in (0..B).rev() {
                let v = tail[c];
                if v == 0.0 {
                    continue;
                }
                for r in 0..S {
                    y[r] -= block.up[c][r] * v;
                }
            }
            for c in (0..S).rev() {
                y[c] /= block.diag[c][c];
                let v = y[c];
                for r in 0..c {
                    y[r] -= block.diag[c][r] * v;
                }
            }
        }
    }

    /// `k += A s` for the matrix (not factorised). `s` and `k` must have the matrix's order
    /// (otherwise `k` is left as it is). One pass over the blocks: each block's rows take
    /// their block's columns, then the border columns; the border rows take every block's
    /// part in block order, then the corner's (the dense loops' order for every entry).
    pub(crate) fn add_product(&self, s: &[f64], k: &mut [f64]) {
        let border = S * self.blocks.len();
        if k.len() != border + B || s.len() != border + B {
            return;
        }
        let (head, tail) = k.split_at_mut(border);
        let Ok(tail) = <&mut [f64; B]>::try_from(tail) else {
            return;
        };
        let (s_head, s_tail) = s.split_at(border);
        let Ok(s_tail) = <&[f64; B]>::try_from(s_tail) else {
            return;
        };
        for ((block, rows), values) in self
            .blocks
            .iter()
            .zip(head.chunks_exact_mut(S))
            .zip(s_head.chunks_exact(S))
        {
            let (rows, values) = (fixed::<S>(rows), fixed_ref::<S>(values));
            for c in 0..S {
                let v = values[c];
                if v == 0.0 {
                    continue;
                }
                for r in 0..S {
                    rows[r] += block.diag[c][r] * v;
                }
                for r in 0..B {
                    tail[r] += block.low[c][r] * v;
                }
            }
            for c in 0..B {
                let v = s_tail[c];
                if v == 0.0 {
                    continue;
                }
                for r in 0..S {
                    rows[r] += block.up[c][r] * v;
                }
            }
        }
        for c in 0..B {
            let v = s_tail[c];
            if v == 0.0 {
                continue;
            }
            for r in 0..B {
                tail[r] += self.corner[c][r] * v;
            }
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

/// A chunk of `chunks_exact(N)` as the array it is.
fn fixed_ref<const N: usize>(chunk: &[f64]) -> &[f64; N] {
    chunk
        .try_into()
        .expect("chunks_exact(N) yields chunks of N")
}
