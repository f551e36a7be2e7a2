//! The dual active-set iteration (in the manner of DAQP: Arnström, Bemporad and Axehill 2022,
//! "A dual active-set solver for embedded quadratic programming using recursive LDL'
//! updates"; written from the paper, not from its code).
//!
//! For `min 1/2 z'Hz + f'z, g_i'z <= b_i`, with `H = L L'`, `w_i = L^-1 g_i` and `v = L'z`,
//! the dual is `min_{lambda >= 0} 1/2 lambda' M lambda + d' lambda`, `M_ij = w_i . w_j`,
//! `d_i = b_i - w_i . v_0`, and the primal is recovered as `v = v_0 - sum_i lambda_i w_i`
//! (`v_0 = -L^-1 f`). A primal active-set method runs on the dual: the working set `W` holds
//! the rows whose multiplier is free; each iteration solves the equality-constrained dual on
//! `W` with the `L D L'` factor of `M_WW` (updated as rows enter and leave), steps towards that
//! point while the multipliers stay nonnegative (dropping the row that blocks), and once there
//! adds the most violated primal row. A row linearly dependent on `W` (zero Schur complement)
//! enters after a step along the null direction of `M`, which leaves the primal unchanged,
//! lowers the dual objective at the rate of the row's violation, and ends when a multiplier
//! of `W` reaches zero (that row leaves). Every iterate is dual feasible, so the previous
//! solve's working set and multipliers start the next one (the warm start), and the factor is
//! kept while the model does not change.
//!
//! Soft rows. The variables are `z = (U, e)`: one elastic slack `e_j` per soft row `j`, with
//! cost `1/2 h_j e_j^2 + rho_j e_j`, the row `g_j'U - e_j <= b_j` and the bound row
//! `-e_j <= 0`. `H` is block diagonal, so `w` of a soft row is `(L_U^-1 g_j, -1/sqrt(h_j))` in
//! the coordinates `(U, e_j)` and that of its bound row `(0, -1/sqrt(h_j))`: both are stored
//! as the dense `U` part plus one slack coefficient. A soft row outside `W` has its bound row
//! implicitly in `W` with multiplier `rho_j` (decoupled from everything else, that is its
//! exact value, and `e_j = 0`), so the many slacks cost nothing until their row is violated;
//! the bound row becomes explicit when its soft row enters, leaves `W` like any row when its
//! multiplier reaches zero (the slack is then in use), comes back when `e_j < 0`, and is
//! dropped again, at multiplier `rho_j`, when its soft row has left.

use std::time::Instant;

use nalgebra::DVector;

use super::factor::Factor;
use super::ldl::Ldl;
use super::rows::{Row, RowCatalogue};
use crate::problem::StepData;
use crate::solution::SolveStatus;

/// A primal row counts as violated above this (scaled units: inputs of order one).
const PRIMAL_TOLERANCE: f64 = 1e-11;
/// A Schur complement below this fraction of the row's `|w|^2` means linear dependence.
const DEPENDENCE_TOLERANCE: f64 = 1e-11;

const NOT_IN_SET: u32 = u32::MAX;

/// A row of the working set: a primal row, or the bound row `-e <= 0` of a soft row.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Slot {
    row: Row,
    bound: bool,
}

/// A row about to enter: its `U` part is in `DualActiveSet::candidate`, zero outside
/// `support`.
#[derive(Debug, Clone, Copy)]
struct Entering {
    slot: Slot,
    support: (usize, usize),
    /// Row number of the soft row (for the slack coupling), `None` for a hard row.
    soft: Option<usize>,
    /// `-1/sqrt(h)` for soft and bound rows, 0 for hard rows.
    slack: f64,
    /// `d`.
    linear: f64,
}

pub(crate) struct DualActiveSet {
    variables: usize,
    capacity: usize,
    ldl: Ldl,
    /// Per working-set slot.
    slots: Vec<Slot>,
    soft: Vec<Option<usize>>,
    slack: Vec<f64>,
    lambda: Vec<f64>,
    target: Vec<f64>,
    linear: Vec<f64>,
    /// `U` parts of `w_i`, slot-major (`capacity x variables`), each valid (and the row's
    /// nonzeros) inside its `support`.
    transformed: Vec<f64>,
    support: Vec<(usize, usize)>,
    /// Row number -> slot of the row / of its bound row, or `NOT_IN_SET`.
    slot_of: Vec<u32>,
    bound_slot_of: Vec<u32>,
    // Scratch.
    column: Vec<f64>,
    scratch: Vec<f64>,
    direction: Vec<f64>,
    candidate: Vec<f64>,
    saved: Vec<(Slot, f64)>,
    /// The working set at the end of the last solve (see [`DualActiveSet::remember`]).
    previous: Vec<Slot>,
    pub v: Vec<f64>,
    pub u: Vec<f64>,
    pub states: Vec<DVector<f64>>,
    pub max_iterations: u32,
}

impl DualActiveSet {
    pub(crate) fn new(
        variables: usize,
        n: usize,
        horizon: usize,
        catalogue: &RowCatalogue,
        capacity: usize,
    ) -> Self {
        Self {
            variables,
            capacity,
            ldl: Ldl::new(capacity),
            slots: Vec::with_capacity(capacity),
            soft: Vec::with_capacity(capacity),
            slack: Vec::with_capacity(capacity),
            lambda: Vec::with_capacity(capacity),
            target: vec![0.0; capacity],
            linear: Vec::with_capacity(capacity),
            transformed: vec![0.0; capacity * variables],
            support: Vec::with_capacity(capacity),
            slot_of: vec![NOT_IN_SET; catalogue.count()],
            bound_slot_of: vec![NOT_IN_SET; catalogue.count()],
            column: vec![0.0; capacity],
            scratch: vec![0.0; capacity],
            direction: vec![0.0; capacity],
            candidate: vec![0.0; variables],
            saved: Vec::with_capacity(capacity),
            previous: Vec::with_capacity(capacity),
            v: vec![0.0; variables],
            u: vec![0.0; variables],
            states: vec![DVector::zeros(n); horizon],
            max_iterations: 100,
        }
    }

    /// Number of rows in the working set.
    pub(crate) fn len(&self) -> usize {
        self.slots.len()
    }

    /// Empties the working set (a cold start).
    pub(crate) fn clear(&mut self, catalogue: &RowCatalogue) {
        for slot in &self.slots {
            let id = catalogue.id(slot.row);
            self.slot_of[id] = NOT_IN_SET;
            self.bound_slot_of[id] = NOT_IN_SET;
        }
        self.slots.clear();
        self.soft.clear();
        self.slack.clear();
        self.lambda.clear();
        self.linear.clear();
        self.support.clear();
        self.ldl.clear();
    }

    fn u_part(&self, slot: usize) -> &[f64] {
        &self.transformed[slot * self.variables..(slot + 1) * self.variables]
    }

    fn table(&mut self, slot: Slot, catalogue: &RowCatalogue) -> &mut u32 {
        let id = catalogue.id(slot.row);
        if slot.bound {
            &mut self.bound_slot_of[id]
        } else {
            &mut self.slot_of[id]
        }
    }

    /// The entering row's data for `slot`: its `U` part written into `candidate`.
    fn prepare<F: Factor>(
        &mut self,
        slot: Slot,
        factor: &mut F,
        catalogue: &RowCatalogue,
    ) -> Entering {
        let penalty = catalogue.penalty(slot.row);
        let (soft, slack) = match penalty {
            Some((_, h)) => (Some(catalogue.id(slot.row)), -1.0 / h.sqrt()),
            None => (None, 0.0),
        };
        // The slack part of v_0 is -rho / sqrt(h), so w . v_0 gains rho / h.
        let slack_term = penalty.map_or(0.0, |(rho, h)| rho / h);
        if slot.bound {
            return Entering {
                slot,
                support: (0, 0),
                soft,
                slack,
                linear: -slack_term,
            };
        }
        let support = factor.transform_row(slot.row, catalogue, &mut self.candidate);
        let linear = factor.gap(slot.row, catalogue, &self.candidate, support.clone()) - slack_term;
        Entering {
            slot,
            support: (support.start, support.end),
            soft,
            slack,
            linear,
        }
    }

    /// Tries to append the entering row with multiplier `lambda`. Returns `false` (nothing
    /// changed, `column` holding `M_W,j`) if it depends linearly on the set or the set is full.
    fn try_append(&mut self, entering: &Entering, lambda: f64, catalogue: &RowCatalogue) -> bool {
        let size = self.slots.len();
        let entering_has_u = !entering.slot.bound;
        let (start, end) = entering.support;
        for slot in 0..size {
            let mut value = 0.0;
            if entering_has_u && !self.slots[slot].bound {
                let (first, last) = self.support[slot];
                let (first, last) = (first.max(start), last.min(end));
                if first < last {
                    value = crate::dense::dot(
                        &self.u_part(slot)[first..last],
                        &self.candidate[first..last],
                    );
                }
            }
            if entering.soft.is_some() && self.soft[slot] == entering.soft {
                value += self.slack[slot] * entering.slack;
            }
            self.column[slot] = value;
        }
        let mut diagonal = entering.slack * entering.slack;
        if entering_has_u {
            diagonal += crate::dense::dot(&self.candidate[start..end], &self.candidate[start..end]);
        }
        let pivot = self.ldl.schur(&self.column, diagonal, &mut self.scratch);
        let accepted = pivot > DEPENDENCE_TOLERANCE * diagonal.max(f64::MIN_POSITIVE)
            && pivot.is_finite()
            && !self.ldl.is_full();
        if accepted {
            self.ldl.append(&self.scratch, pivot);
            let offset = size * self.variables;
            self.transformed[offset + start..offset + end]
                .copy_from_slice(&self.candidate[start..end]);
            self.support.push(entering.support);
            self.slots.push(entering.slot);
            self.soft.push(entering.soft);
            self.slack.push(entering.slack);
            self.lambda.push(lambda);
            self.linear.push(entering.linear);
            *self.table(entering.slot, catalogue) = size as u32;
        }
        accepted
    }

    fn remove(&mut self, slot: usize, catalogue: &RowCatalogue) {
        self.ldl.remove(slot);
        let last = self.slots.len() - 1;
        let removed = self.slots[slot];
        *self.table(removed, catalogue) = NOT_IN_SET;
        self.transformed.copy_within(
            (slot + 1) * self.variables..(last + 1) * self.variables,
            slot * self.variables,
        );
        self.slots.remove(slot);
        self.soft.remove(slot);
        self.slack.remove(slot);
        self.lambda.remove(slot);
        self.linear.remove(slot);
        self.support.remove(slot);
        for index in slot..self.slots.len() {
            let moved = self.slots[index];
            *self.table(moved, catalogue) = index as u32;
        }
    }

    /// Re-enters the working set after the model changed: every `w_i` recomputed, the factor
    /// rebuilt by appending the rows again in their order (a row now dependent on the ones
    /// before it is dropped with its multiplier: the set stays dual feasible).
    pub(crate) fn refactor<F: Factor>(&mut self, factor: &mut F, catalogue: &RowCatalogue) {
        self.saved.clear();
        for (slot, lambda) in self.slots.iter().zip(&self.lambda) {
            self.saved.push((*slot, *lambda));
        }
        self.reenter(factor, catalogue);
    }

    /// Re-enters the working set moved one stage earlier (the horizon moved one interval on
    /// references in absolute time): every row's stage less one, with its multiplier; the
    /// rows of the first stage (and their bound rows) are dropped, the factor is rebuilt as in
    /// [`DualActiveSet::refactor`].
    pub(crate) fn shift<F: Factor>(&mut self, factor: &mut F, catalogue: &RowCatalogue) {
        self.saved.clear();
        for (slot, lambda) in self.slots.iter().zip(&self.lambda) {
            if let Some(row) = slot.row.earlier() {
                self.saved.push((
                    Slot {
                        row,
                        bound: slot.bound,
                    },
                    *lambda,
                ));
            }
        }
        self.reenter(factor, catalogue);
    }

    /// Remembers the working set (at the end of a solve) for [`DualActiveSet::changes_since`].
    pub(crate) fn remember(&mut self) {
        self.previous.clear();
        self.previous.extend_from_slice(&self.slots);
    }

    /// How many rows the working set differs by from the remembered one, as it was (`.0`) and
    /// moved one stage earlier (`.1`): the size of the symmetric differences.
    pub(crate) fn changes_since(&self, catalogue: &RowCatalogue) -> (usize, usize) {
        let member = |slot: Slot| {
            let id = catalogue.id(slot.row);
            let table = if slot.bound {
                &self.bound_slot_of
            } else {
                &self.slot_of
            };
            table[id] != NOT_IN_SET
        };
        let (mut held, mut moved, mut movable) = (0, 0, 0);
        for &slot in &self.previous {
            held += usize::from(member(slot));
            if let Some(row) = slot.row.earlier() {
                movable += 1;
                moved += usize::from(member(Slot {
                    row,
                    bound: slot.bound,
                }));
            }
        }
        let size = self.slots.len();
        (
            size + self.previous.len() - 2 * held,
            size + movable - 2 * moved,
        )
    }

    /// Empties the set and appends the rows of `saved` again, in order.
    fn reenter<F: Factor>(&mut self, factor: &mut F, catalogue: &RowCatalogue) {
        self.clear(catalogue);
        for index in 0..self.saved.len() {
            let (slot, lambda) = self.saved[index];
            let entering = self.prepare(slot, factor, catalogue);
            self.try_append(&entering, lambda, catalogue);
        }
    }

    /// Solves with the current `Condensed` data from the current working set.
    pub(crate) fn solve<F: Factor>(
        &mut self,
        factor: &mut F,
        catalogue: &RowCatalogue,
        data: &StepData,
        deadline: Option<Instant>,
    ) -> (SolveStatus, u32) {
        // This step's d_i for the kept rows.
        for slot in 0..self.slots.len() {
            let Slot { row, bound } = self.slots[slot];
            let slack_term = catalogue.penalty(row).map_or(0.0, |(rho, h)| rho / h);
            self.linear[slot] = if bound {
                -slack_term
            } else {
                let (first, last) = self.support[slot];
                factor.gap(row, catalogue, self.u_part(slot), first..last) - slack_term
            };
        }
        let mut iterations = 0u32;
        loop {
            if iterations >= self.max_iterations {
                return (SolveStatus::IterationLimit, iterations);
            }
            if deadline.is_some_and(|deadline| Instant::now() >= deadline) {
                return (SolveStatus::TimeLimit, iterations);
            }
            iterations += 1;
            let size = self.slots.len();
            // The minimiser of the dual on W.
            for slot in 0..size {
                self.target[slot] = -self.linear[slot];
            }
            self.ldl.solve(&mut self.target[..size]);
            if !self.target[..size].iter().all(|value| value.is_finite()) {
                return (SolveStatus::NumericalError, iterations);
            }
            // Longest step towards it with every multiplier nonnegative.
            let mut step = 1.0;
            let mut blocking = None;
            for slot in 0..size {
                let (current, target) = (self.lambda[slot], self.target[slot]);
                if target < 0.0 {
                    let t = (current / (current - target)).max(0.0);
                    if t < step {
                        step = t;
                        blocking = Some(slot);
                    }
                }
            }
            if let Some(slot) = blocking {
                for index in 0..size {
                    self.lambda[index] += step * (self.target[index] - self.lambda[index]);
                }
                self.remove(slot, catalogue);
                continue;
            }
            self.lambda[..size].copy_from_slice(&self.target[..size]);
            self.drop_orphan_bounds(catalogue);
            self.recover_primal(factor, data);
            match self.most_violated(catalogue) {
                None => return (SolveStatus::Solved, iterations),
                Some(slot) => {
                    if !self.add(slot, factor, catalogue) {
                        return (SolveStatus::Infeasible, iterations);
                    }
                }
            }
        }
    }

    /// Bound rows whose soft row has left: at the dual optimum on `W` their multiplier is
    /// `rho` (decoupled), which is the implicit state, so they leave without changing the
    /// iterate.
    fn drop_orphan_bounds(&mut self, catalogue: &RowCatalogue) {
        let mut slot = 0;
        while slot < self.slots.len() {
            let Slot { row, bound } = self.slots[slot];
            if bound && self.slot_of[catalogue.id(row)] == NOT_IN_SET {
                self.remove(slot, catalogue);
            } else {
                slot += 1;
            }
        }
    }

    /// The most violated row outside `W`: a primal row (with zero slack), or the bound row of
    /// a soft row in `W` whose slack came out negative.
    fn most_violated(&self, catalogue: &RowCatalogue) -> Option<Slot> {
        let slot_of = &self.slot_of;
        let primal = catalogue.most_violated(&self.u, &self.states, |row| {
            slot_of[catalogue.id(row)] != NOT_IN_SET
        });
        let mut best = primal.map(|(row, violation)| (Slot { row, bound: false }, violation));
        for slot in 0..self.slots.len() {
            let Slot { row, bound } = self.slots[slot];
            if bound || self.bound_slot_of[catalogue.id(row)] != NOT_IN_SET {
                continue;
            }
            if let Some((rho, h)) = catalogue.penalty(row) {
                // e = (lambda - rho) / h without the bound row's multiplier.
                let violation = (rho - self.lambda[slot]) / h;
                if violation > best.map_or(0.0, |(_, worst)| worst) {
                    best = Some((Slot { row, bound: true }, violation));
                }
            }
        }
        best.filter(|(_, violation)| *violation > PRIMAL_TOLERANCE)
            .map(|(slot, _)| slot)
    }

    /// `v = v_0 - sum lambda_i w_i` (the `U` part), `U = L'^-1 v`, states simulated.
    fn recover_primal<F: Factor>(&mut self, factor: &mut F, data: &StepData) {
        self.v.copy_from_slice(factor.unconstrained());
        for slot in 0..self.slots.len() {
            let lambda = self.lambda[slot];
            if lambda != 0.0 && !self.slots[slot].bound {
                let (first, last) = self.support[slot];
                let offset = slot * self.variables;
                let w = &self.transformed[offset + first..offset + last];
                for (target, value) in self.v[first..last].iter_mut().zip(w) {
                    *target -= lambda * value;
                }
            }
        }
        factor.primal(data, &self.v, &mut self.u, &mut self.states);
    }

    /// Brings a violated row into the working set, after null-space steps while it depends on
    /// the set. Returns `false` if the problem is infeasible (no multiplier can block).
    fn add<F: Factor>(&mut self, slot: Slot, factor: &mut F, catalogue: &RowCatalogue) -> bool {
        // A soft row entering from the implicit state: its bound row first, explicit at `rho`
        // (always independent: nothing else touches that slack).
        if !slot.bound
            && let Some((rho, _)) = catalogue.penalty(slot.row)
            && self.bound_slot_of[catalogue.id(slot.row)] == NOT_IN_SET
        {
            let bound = self.prepare(
                Slot {
                    row: slot.row,
                    bound: true,
                },
                factor,
                catalogue,
            );
            if !self.try_append(&bound, rho, catalogue) {
                return false;
            }
        }
        let entering = self.prepare(slot, factor, catalogue);
        let mut lambda = 0.0;
        for _ in 0..=self.capacity {
            if self.try_append(&entering, lambda, catalogue) {
                return true;
            }
            if self.ldl.is_full() {
                return false;
            }
            // Dependent: M_WW p = M_Wj; along (-p, 1) M lambda is unchanged and the dual
            // objective falls at the rate of the violation. Step until a multiplier of W
            // reaches zero; that row leaves.
            let size = self.slots.len();
            self.direction[..size].copy_from_slice(&self.column[..size]);
            self.ldl.solve(&mut self.direction[..size]);
            let mut step = f64::INFINITY;
            let mut blocking = None;
            for index in 0..size {
                let p = self.direction[index];
                if p > 1e-12 {
                    let t = (self.lambda[index] / p).max(0.0);
                    if t < step {
                        step = t;
                        blocking = Some(index);
                    }
                }
            }
            let Some(blocking) = blocking else {
                return false;
            };
            for index in 0..size {
                self.lambda[index] -= step * self.direction[index];
            }
            self.lambda[blocking] = 0.0;
            lambda += step;
            self.remove(blocking, catalogue);
            // `candidate` still holds the entering row's U part; try again.
        }
        false
    }
}
