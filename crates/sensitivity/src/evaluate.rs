//! Parallel evaluation of a model over the rows of a design, and contiguous shards of a design
//! for batch schedulers.

use std::fmt::Display;
use std::ops::Range;
use std::str::FromStr;
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;

use crate::error::{Error, Result, invalid_setting};
use crate::table::Table;

/// What a model run returns: the metric values, or why the run failed. Implemented for
/// `Option<Vec<f64>>` (`None` is a failure without a reason) and `Result<Vec<f64>, E>` for any
/// displayable error.
pub trait RunOutcome {
    /// The metric values, or the reason of the failure.
    fn into_outcome(self) -> Result<Vec<f64>, String>;
}

impl RunOutcome for Option<Vec<f64>> {
    fn into_outcome(self) -> Result<Vec<f64>, String> {
        self.ok_or_else(|| "the model returned no value".to_owned())
    }
}

impl<E: Display> RunOutcome for Result<Vec<f64>, E> {
    fn into_outcome(self) -> Result<Vec<f64>, String> {
        self.map_err(|e| e.to_string())
    }
}

/// A run that failed as a whole, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunFailure {
    /// The run's row in the full design (0-based), also when only a shard was evaluated.
    pub run: usize,
    /// The model's reason.
    pub reason: String,
}

/// The outputs of an evaluation: one row per run, one column per metric, NaN where a run failed
/// (the whole row) or returned a non-finite value (that cell); plus the failed runs' reasons.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// The outputs, in design-row order.
    pub outputs: Table,
    /// The runs that failed as a whole, in run order.
    pub failures: Vec<RunFailure>,
}

/// Evaluates `model` on every row of `inputs` in parallel on the current rayon pool (run it
/// inside `ThreadPool::install` to choose the thread count), one output column per entry of
/// `metric_names`.
///
/// Each result is written to its run's row, so the outputs are bit-identical for any number
/// of threads. `progress(done, total)` is called once after every run, from the worker that
/// finished it (so it must be `Sync`; an `indicatif::ProgressBar` is). The crate itself does no
/// terminal I/O. A model that returns the wrong number of values is a programming error and
/// stops the evaluation with [`Error::ModelOutputLength`].
pub fn evaluate<M, R, P>(
    inputs: &Table,
    metric_names: &[String],
    model: M,
    progress: P,
) -> Result<Evaluation>
where
    M: Fn(&[f64]) -> R + Sync,
    R: RunOutcome,
    P: Fn(usize, usize) + Sync,
{
    evaluate_rows(inputs, 0..inputs.rows(), metric_names, model, progress)
}

/// [`evaluate`] on the rows in `rows` only (one shard of a design, see [`Shard`]). The
/// outputs hold `rows.len()` rows; failures are numbered by design row.
pub fn evaluate_rows<M, R, P>(
    inputs: &Table,
    rows: Range<usize>,
    metric_names: &[String],
    model: M,
    progress: P,
) -> Result<Evaluation>
where
    M: Fn(&[f64]) -> R + Sync,
    R: RunOutcome,
    P: Fn(usize, usize) + Sync,
{
    if rows.start > rows.end || rows.end > inputs.rows() {
        return Err(Error::SizeMismatch {
            what: format!("rows {rows:?} of the design"),
            expected: inputs.rows(),
            found: rows.end,
        });
    }
    let metrics = metric_names.len();
    let total = rows.len();
    let done = AtomicUsize::new(0);
    let results: Vec<Result<Vec<f64>, String>> = rows
        .clone()
        .into_par_iter()
        .map(|run| {
            let outcome = model(inputs.row(run)).into_outcome();
            let finished = done.fetch_add(1, Ordering::Relaxed) + 1;
            progress(finished, total);
            outcome
        })
        .collect();

    let mut data = Vec::with_capacity(total * metrics);
    let mut failures = Vec::new();
    for (run, result) in rows.zip(results) {
        match result {
            Ok(values) => {
                if values.len() != metrics {
                    return Err(Error::ModelOutputLength {
                        run,
                        expected: metrics,
                        found: values.len(),
                    });
                }
                data.extend(
                    values
                        .iter()
                        .map(|&v| if v.is_finite() { v } else { f64::NAN }),
                );
            }
            Err(reason) => {
                data.extend(std::iter::repeat_n(f64::NAN, metrics));
                failures.push(RunFailure { run, reason });
            }
        }
    }
    Ok(Evaluation {
        outputs: Table::new(metric_names.to_vec(), data)?,
        failures,
    })
}

/// One of `count` contiguous, nearly equal slices of a design's rows: shard `index` (0-based,
/// as `SLURM_ARRAY_TASK_ID` with `--array=0-(N-1)` or a Kubernetes completion index) of
/// `count`. Written `I/N`. Concatenating the shards' outputs in index order gives the outputs
/// of the whole design.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, `0 <= index < count`.
    pub index: usize,
    /// The number of shards, at least 1.
    pub count: usize,
}

impl Shard {
    /// Shard `index` of `count`, validated.
    pub fn new(index: usize, count: usize) -> Result<Self> {
        if count == 0 {
            return Err(invalid_setting(
                "shard",
                format!("{index}/{count}"),
                "the number of shards must be at least 1",
            ));
        }
        if index >= count {
            return Err(invalid_setting(
                "shard",
                format!("{index}/{count}"),
                "the shard index I of I/N counts from 0 and must be below N",
            ));
        }
        Ok(Self { index, count })
    }

    /// The rows of a design of `total` rows that belong to this shard: rows
    /// `floor(index total / count) .. floor((index + 1) total / count)`.
    pub fn rows(&self, total: usize) -> Range<usize> {
        let bound = |i: usize| (i as u128 * total as u128 / self.count as u128) as usize;
        bound(self.index)..bound(self.index + 1)
    }
}

impl FromStr for Shard {
    type Err = Error;

    fn from_str(text: &str) -> Result<Self> {
        let bad = || {
            invalid_setting(
                "shard",
                format!("{text:?}"),
                "expected I/N with whole numbers, for example 0/8",
            )
        };
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let index = i.trim().parse().map_err(|_| bad())?;
        let count = n.trim().parse().map_err(|_| bad())?;
        Self::new(index, count)
    }
}

impl Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn inputs(n: usize) -> Table {
        let data = (0..n).map(|i| i as f64).collect();
        Table::new(vec!["x".into()], data).expect("one column")
    }

    #[test]
    fn failures_and_non_finite_values_become_nan() -> Result<()> {
        let names = vec!["square".to_owned(), "inverse".to_owned()];
        let eval = evaluate(
            &inputs(6),
            &names,
            |x: &[f64]| {
                if x[0] == 3.0 {
                    Err("diverged")
                } else {
                    Ok(vec![x[0] * x[0], 1.0 / x[0]])
                }
            },
            |_, _| {},
        )?;
        assert_eq!(
            eval.failures,
            vec![RunFailure {
                run: 3,
                reason: "diverged".into()
            }]
        );
        assert_eq!(eval.outputs.value(2, 0), 4.0);
        assert!(eval.outputs.value(3, 0).is_nan() && eval.outputs.value(3, 1).is_nan());
        // 1/0 = inf is not a value: that cell is missing, the run is not a failure.
        assert!(eval.outputs.value(0, 1).is_nan());
        assert_eq!(eval.outputs.value(0, 0), 0.0);
        Ok(())
    }

    #[test]
    fn progress_counts_every_run_once() -> Result<()> {
        let calls = AtomicUsize::new(0);
        let max = AtomicUsize::new(0);
        let names = vec!["y".to_owned()];
        evaluate(
            &inputs(50),
            &names,
            |x: &[f64]| Some(vec![x[0]]),
            |done, total| {
                assert_eq!(total, 50);
                calls.fetch_add(1, Ordering::Relaxed);
                max.fetch_max(done, Ordering::Relaxed);
            },
        )?;
        assert_eq!(calls.into_inner(), 50);
        assert_eq!(max.into_inner(), 50);
        Ok(())
    }

    #[test]
    fn wrong_output_length_is_an_error() {
        let names = vec!["a".to_owned(), "b".to_owned()];
        let err = evaluate(&inputs(3), &names, |_x: &[f64]| Some(vec![1.0]), |_, _| {})
            .expect_err("short output accepted");
        assert!(
            matches!(
                err,
                Error::ModelOutputLength {
                    expected: 2,
                    found: 1,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn shards_parse_and_reject_nonsense() {
        assert_eq!(
            "2/8".parse::<Shard>().expect("valid shard"),
            Shard { index: 2, count: 8 }
        );
        for bad in ["8/8", "1/0", "a/3", "3", "-1/4"] {
            let msg = bad
                .parse::<Shard>()
                .expect_err("bad shard accepted")
                .to_string();
            assert!(msg.contains("shard"), "{msg}");
        }
    }

    proptest! {
        #[test]
        fn shards_partition_the_rows(total in 0usize..5000, count in 1usize..64) {
            let mut next = 0;
            for index in 0..count {
                let rows = Shard::new(index, count).expect("valid shard").rows(total);
                prop_assert_eq!(rows.start, next);
                prop_assert!(rows.len() <= total / count + 1);
                next = rows.end;
            }
            prop_assert_eq!(next, total);
        }

        #[test]
        fn sharded_evaluation_equals_the_whole(total in 1usize..200, count in 1usize..9) {
            let names = vec!["y".to_owned()];
            let model = |x: &[f64]| Some(vec![(x[0] * 0.37).sin()]);
            let whole = evaluate(&inputs(total), &names, model, |_, _| {}).expect("evaluation");
            let parts: Vec<Table> = (0..count)
                .map(|i| evaluate_rows(&inputs(total), Shard::new(i, count).expect("valid").rows(total), &names, model, |_, _| {}).expect("evaluation").outputs)
                .collect();
            prop_assert_eq!(Table::concat(&parts).expect("same columns"), whole.outputs);
        }
    }
}
