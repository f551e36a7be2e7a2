//! What the dual iteration needs of a factorisation `H = L L'` of the problem's Hessian in the
//! inputs `U` (the states eliminated): the transformed row `w = L^-1 g` of a constraint row
//! `g' U <= b`, the gap `b - g' U_0` at the unconstrained minimiser `U_0`, the unconstrained
//! point `v_0` in the transformed coordinates, and the primal `U` of a transformed point `v`.
//! The dual Hessian's entries are the products `w_i . w_j = g_i' H^-1 g_j`, whichever factor.
//!
//! Two factors implement it: the condensed problem's dense Cholesky factor (`condense.rs`,
//! `Backend::ActiveSet`) and the Riccati recursion of the stage-wise problem (`stagewise.rs`,
//! `Backend::RiccatiActiveSet`), whose transformed rows end at their row's stage.

use std::ops::Range;

use nalgebra::DVector;

use super::rows::{Row, RowCatalogue};
use crate::problem::{ProblemData, StepData};

pub(crate) trait Factor {
    /// `N m`, the length of `U` and of every transformed row.
    fn variables(&self) -> usize;

    /// Factorises for the current model; `false` if the Hessian is not numerically positive
    /// definite.
    fn factorise(&mut self, problem: &ProblemData, data: &StepData) -> bool;

    /// This step's linear terms: `v_0` and whatever [`Factor::gap`] reads.
    fn load_step(&mut self, problem: &ProblemData, data: &StepData);

    /// Writes `w = L^-1 g` of `row` into `out` (length [`Factor::variables`]) and returns the
    /// range outside which it is zero.
    fn transform_row(
        &mut self,
        row: Row,
        catalogue: &RowCatalogue,
        out: &mut [f64],
    ) -> Range<usize>;

    /// `b - g' U_0` of `row`, given its transformed row `w` (over `support`).
    fn gap(&self, row: Row, catalogue: &RowCatalogue, w: &[f64], support: Range<usize>) -> f64;

    /// `v_0 = -L^-1 f`, the unconstrained minimiser in the transformed coordinates.
    fn unconstrained(&self) -> &[f64];

    /// The inputs `U` (written into `u`) and the predicted states of the transformed point `v`.
    fn primal(&mut self, data: &StepData, v: &[f64], u: &mut [f64], states: &mut [DVector<f64>]);
}
