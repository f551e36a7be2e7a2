//! The thesis's hydraulic sensitivity study (sections 3.1.2-3.1.3, Table 3.1, Figures 4.1-4.8):
//! the single-actuator step test of [`crate::step`] as a model `Fn(&[f64]) -> Result<Vec<f64>>`
//! over the ten Table 3.1 parameters, screened one at a time (OAT, both valve variants) and by
//! Morris's method (flow-controlled valve, the thesis's choice).
//!
//! - [`table_3_1_space`]: the ten parameters `tau_v, tau_ls, c_v, f_c, c_s, c_l, dp_ls, m_p,
//!   beta, f_ext` with the ranges, scales and OAT values of Table 3.1, SI units (dP_LS in Pa,
//!   F_ext in N); the same as `scenarios/morris/thesis_table_3_1.ron`.
//! - [`HydraulicStudy`]: a base [`StepTestParameters`] (the constants of Table 3.2 and the
//!   test's settings), a parameter space, and the nominal trajectories of both valve variants,
//!   computed once at the space's nominal point (arithmetic mean of a linear range, geometric
//!   mean of a log range) and shared read-only by every run. [`HydraulicStudy::metrics`] is the
//!   model: `[rise_time, rmse]` of the flow-controlled step test at one point, in s and m.
//! - [`HydraulicStudy::run_oat`]: every Table 3.1 value, both valve variants, with the
//!   trajectories for the thesis's Figures 4.1-4.4 and the plausibility of each run.
//! - [`HydraulicStudy::run_morris`]: draw a design, evaluate it on the rayon pool, analyse it;
//!   [`HydraulicStudy::evaluate_rows`] evaluates one shard of a design for batch schedulers.
//!
//! Metrics (section 3.1.3): rise time is the 10-90 % rise time of the piston over the extension
//! phase `0.5 <= t <= 2.0` s ([`crate::step::rise_time`]); RMSE is eq 3.23 against the nominal
//! trajectory of the same valve variant on the same 1 ms sample grid ([`crate::step::rmse`]).
//!
//! Failures are values, never silent: a run whose integration fails returns its error, which
//! the evaluation records as a failed run with its reason; a run in which the piston does not
//! move has no rise time (NaN: a missing value for that metric only, counted by the analysis).
//!
//! Errors: the functions that only drive the generic method (designs, evaluation, analysis)
//! return [`sensitivity::Error`], every error of which is about the method's settings or sizes;
//! the others return this crate's [`Error`].

use std::ops::Range;
use std::time::Instant;

use rayon::prelude::*;
use sensitivity::morris::{
    AnalysisSettings, MorrisAnalysis, MorrisDesign, MorrisReport, MorrisSettings, analyze,
};
use sensitivity::{Evaluation, OatDesign, Parameter, ParameterSpace, RunFailure, Scale, Table};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::step::{
    NonlinearMetrics, StepTestParameters, StepTrajectory, ValveVariant, nonlinear_metrics, rmse,
    run_nonlinear,
};

/// The study's two metrics, in the order of [`HydraulicStudy::metrics`]: the rise time \[s\] and
/// the eq 3.23 RMSE against the nominal trajectory \[m\].
pub const METRIC_NAMES: [&str; 2] = ["rise_time", "rmse"];

/// The valve variant of the Morris study: the flow-controlled valve, "the relevant control
/// method used by the real system" (section 3.1.3).
pub const MORRIS_VARIANT: ValveVariant = ValveVariant::FlowControlled;

/// The ten parameters of Table 3.1 with their ranges (smallest to largest listed value),
/// scales and OAT values, in SI units: dP_LS in Pa (the table's bar times 1e5), F_ext in N (the
/// table's "Pa" is a misprint, see `docs/thesis-corrections.md`). Identical to
/// `scenarios/morris/thesis_table_3_1.ron` (a test checks it).
pub fn table_3_1_space() -> sensitivity::Result<ParameterSpace> {
    let listed = |name: &str, scale: Scale, values: &[f64]| {
        let min = values.iter().copied().fold(f64::INFINITY, f64::min);
        let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Parameter {
            values: values.to_vec(),
            ..Parameter::new(name, min, max, scale)
        }
    };
    let decades = [1e-15, 1e-14, 1e-13, 1e-12, 1e-11];
    ParameterSpace::new(vec![
        listed("tau_v", Scale::Linear, &[0.05, 0.10, 0.15, 0.20]),
        listed("tau_ls", Scale::Linear, &[0.05, 0.20, 0.35, 0.60]),
        listed("c_v", Scale::Log, &[1.0, 10.0, 100.0, 1000.0]),
        listed("f_c", Scale::Log, &[1.0, 10.0, 100.0, 1000.0]),
        listed("c_s", Scale::Log, &decades),
        listed("c_l", Scale::Log, &decades),
        listed("dp_ls", Scale::Linear, &[1.0e6, 1.5e6, 2.0e6, 2.5e6, 3.0e6]),
        listed("m_p", Scale::Log, &[1.0, 10.0, 100.0]),
        listed("beta", Scale::Linear, &[0.5e9, 1.0e9, 1.5e9]),
        listed("f_ext", Scale::Log, &[1.0, 10.0, 100.0, 1000.0, 10000.0]),
    ])
}

/// The unit of the elementary effects of a study metric, for plot labels: the metric's unit per
/// unit of normalised range.
pub fn metric_unit(metric: &str) -> &'static str {
    match metric {
        "rise_time" => "s",
        "rmse" => "m",
        _ => "-",
    }
}

/// The step test as a model over a parameter space, with the nominal trajectories of both valve
/// variants. Plain data and `Sync`: one value is shared by reference by every rayon task.
#[derive(Debug, Clone)]
pub struct HydraulicStudy {
    base: StepTestParameters,
    space: ParameterSpace,
    nominal_point: Vec<f64>,
    nominal_flow: StepTrajectory,
    nominal_position: StepTrajectory,
}

/// A step-test run of the study: its trajectory and metrics.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyRun {
    /// The sampled trajectory (SI units).
    pub trajectory: StepTrajectory,
    /// Rise time, final position, pressure extremes and plausibility.
    pub metrics: NonlinearMetrics,
    /// Eq 3.23 RMSE of the piston position against the nominal trajectory of the same valve
    /// variant \[m\].
    pub rmse_m: f64,
}

impl HydraulicStudy {
    /// The study of `space` around `base`: every parameter of `space` must be one of the ten
    /// Table 3.1 names ([`crate::step::TABLE_3_1_PARAMETERS`]); parameters not in `space` keep their `base`
    /// values. The nominal trajectories (both valve variants) are computed here, at the
    /// space's nominal point; an error if either fails to integrate.
    pub fn new(base: StepTestParameters, space: ParameterSpace) -> Result<Self> {
        base.validate()?;
        for name in space.names() {
            base.get(&name)?;
        }
        let nominal_point = space.nominal();
        let mut study = Self {
            base,
            space,
            nominal_point,
            nominal_flow: StepTrajectory::default(),
            nominal_position: StepTrajectory::default(),
        };
        let nominal = study.parameters_at(&study.nominal_point)?;
        study.nominal_flow = run_nonlinear(&nominal, ValveVariant::FlowControlled)?;
        study.nominal_position = run_nonlinear(&nominal, ValveVariant::PositionControlled)?;
        Ok(study)
    }

    /// The thesis's study: the default step test ([`StepTestParameters::default`], the values
    /// of `scenarios/hydraulics/step_test.ron`) over [`table_3_1_space`].
    pub fn thesis() -> Result<Self> {
        let space = table_3_1_space()?;
        Self::new(StepTestParameters::default(), space)
    }

    /// The parameter space.
    pub fn space(&self) -> &ParameterSpace {
        &self.space
    }

    /// The base step test (every parameter outside the space, and the test's settings).
    pub fn base(&self) -> &StepTestParameters {
        &self.base
    }

    /// The nominal point, in the space's order and SI units.
    pub fn nominal_point(&self) -> &[f64] {
        &self.nominal_point
    }

    /// The nominal trajectory of `variant` (the reference of the eq 3.23 RMSE).
    pub fn nominal(&self, variant: ValveVariant) -> &StepTrajectory {
        match variant {
            ValveVariant::FlowControlled => &self.nominal_flow,
            ValveVariant::PositionControlled => &self.nominal_position,
        }
    }

    /// The step-test parameters at `point` (one value per parameter of the space, SI units).
    /// Not validated here; the run validates them and names the field of a bad value.
    pub fn parameters_at(&self, point: &[f64]) -> Result<StepTestParameters> {
        if point.len() != self.space.len() {
            return Err(Error::invalid(
                "point",
                point.len() as f64,
                format!(
                    "one value per parameter of the study ({}: {})",
                    self.space.len(),
                    self.space.names().join(", ")
                ),
            ));
        }
        let mut params = self.base.clone();
        for (parameter, &value) in self.space.parameters().iter().zip(point) {
            params.set(&parameter.name, value)?;
        }
        Ok(params)
    }

    /// Runs the step test at `point` with `variant` and computes its metrics.
    pub fn run(&self, point: &[f64], variant: ValveVariant) -> Result<StudyRun> {
        let params = self.parameters_at(point)?;
        let trajectory = run_nonlinear(&params, variant)?;
        let metrics = nonlinear_metrics(&params, &trajectory);
        let rmse_m = rmse(&trajectory.position, &self.nominal(variant).position)?;
        Ok(StudyRun {
            trajectory,
            metrics,
            rmse_m,
        })
    }

    /// The model of the Morris study: `[rise_time, rmse]` (s, m; see [`METRIC_NAMES`]) of the
    /// flow-controlled step test at `point`. The rise time is NaN (a missing value) when the
    /// piston did not move; a failed integration is an error.
    pub fn metrics(&self, point: &[f64]) -> Result<Vec<f64>> {
        let mut values = self.metrics_and_plausibility(point)?;
        values.truncate(METRIC_NAMES.len());
        Ok(values)
    }

    /// `[rise_time, rmse, plausible]`: the metrics and 1 if every pressure stayed in
    /// [0, P_s,max], else 0.
    fn metrics_and_plausibility(&self, point: &[f64]) -> Result<Vec<f64>> {
        let run = self.run(point, MORRIS_VARIANT)?;
        Ok(vec![
            run.metrics.rise_time_s.unwrap_or(f64::NAN),
            run.rmse_m,
            if run.metrics.plausible { 1.0 } else { 0.0 },
        ])
    }

    /// [`METRIC_NAMES`] as owned strings (the outputs' column names).
    pub fn metric_names() -> Vec<String> {
        METRIC_NAMES.iter().map(|&m| m.to_owned()).collect()
    }

    /// The OAT study (section 3.1.2): the nominal point, then every listed value of every
    /// parameter of the space with the others at nominal (parameters without listed values
    /// get the minimum, nominal and maximum), each with both valve variants. Runs in parallel
    /// on the current rayon pool; the result does not depend on the number of threads.
    pub fn run_oat(&self) -> Result<OatStudy> {
        let design = OatDesign::from_listed_values(&self.space, 3)?;
        let points = design.points();
        let variants = [
            ValveVariant::PositionControlled,
            ValveVariant::FlowControlled,
        ];
        let runs: Vec<[Result<StudyRun, String>; 2]> = (0..points.rows())
            .into_par_iter()
            .map(|row| {
                variants.map(|variant| {
                    self.run(points.row(row), variant)
                        .map_err(|e| e.to_string())
                })
            })
            .collect();
        let mut runs = runs.into_iter().map(|[p, f]| OatPoint {
            position_controlled: p,
            flow_controlled: f,
        });
        let nominal = runs.next().ok_or_else(|| Error::Parse {
            source_name: "OAT design".into(),
            message: "the design has no nominal row".into(),
        })?;
        let mut sweeps = Vec::with_capacity(design.sweeps().len());
        for sweep in design.sweeps() {
            let points: Vec<OatPoint> = runs.by_ref().take(sweep.values.len()).collect();
            sweeps.push(OatParameterSweep {
                name: sweep.name.clone(),
                values: sweep.values.clone(),
                points,
            });
        }
        Ok(OatStudy {
            nominal_point: self.nominal_point.clone(),
            nominal,
            sweeps,
        })
    }

    /// Evaluates the model [`HydraulicStudy::metrics`] on `rows` of `design` (columns in the
    /// space's order, SI units) on the current rayon pool, results written back by row so that
    /// the outputs do not depend on the thread count, and shards concatenated equal the whole.
    /// `progress(done, total)` is called after every run.
    pub fn evaluate_rows(
        &self,
        design: &Table,
        rows: Range<usize>,
        progress: impl Fn(usize, usize) + Sync,
    ) -> sensitivity::Result<Evaluation> {
        if design.names() != self.space.names().as_slice() {
            return Err(sensitivity::Error::Csv {
                source_name: "design".into(),
                line: Some(1),
                column: None,
                message: format!(
                    "the columns {} do not match the study's parameters {}",
                    design.names().join(","),
                    self.space.names().join(",")
                ),
            });
        }
        sensitivity::evaluate_rows(
            design,
            rows,
            &Self::metric_names(),
            |point: &[f64]| self.metrics(point),
            progress,
        )
    }

    /// The Morris study (section 3.1.3): draws the design (`settings`; the thesis: `r = 200`,
    /// `p = 4`, `Delta = 1/3`), evaluates [`HydraulicStudy::metrics`] on every row in parallel
    /// on the current rayon pool and analyses both metrics with `analysis` (bootstrap of the mu*
    /// confidence). Failed runs are kept in the evaluation with their reasons and remove only
    /// the elementary effects they enter.
    pub fn run_morris(
        &self,
        settings: MorrisSettings,
        analysis: &AnalysisSettings,
        progress: impl Fn(usize, usize) + Sync,
    ) -> sensitivity::Result<MorrisStudy> {
        let started = Instant::now();
        let design = MorrisDesign::generate(&self.space, settings)?;
        let evaluation_started = Instant::now();
        let mut names = Self::metric_names();
        names.push("plausible".into());
        let extended = sensitivity::evaluate(
            design.physical(),
            &names,
            |point: &[f64]| self.metrics_and_plausibility(point),
            progress,
        )?;
        let evaluation_wall_time_s = evaluation_started.elapsed().as_secs_f64();
        // The analysis sees the two metrics only; the plausibility flag is counted.
        let metrics = METRIC_NAMES.len();
        let mut data = Vec::with_capacity(extended.outputs.rows() * metrics);
        let mut implausible_runs = Vec::new();
        for (run, row) in extended.outputs.iter_rows().enumerate() {
            data.extend_from_slice(&row[..metrics]);
            if row[metrics] == 0.0 {
                implausible_runs.push(run);
            }
        }
        let evaluation = Evaluation {
            outputs: Table::new(Self::metric_names(), data)?,
            failures: extended.failures,
        };
        let result = analyze(design.trajectories(), &evaluation.outputs, analysis)?;
        Ok(MorrisStudy {
            design,
            evaluation,
            analysis: result,
            implausible_runs,
            evaluation_wall_time_s,
            wall_time_s: started.elapsed().as_secs_f64(),
            threads: rayon::current_num_threads(),
        })
    }
}

/// Both valve variants at one point of the OAT study; a failed run holds its error message.
#[derive(Debug, Clone, PartialEq)]
pub struct OatPoint {
    /// The spool-position-controlled valve (eq 3.18).
    pub position_controlled: Result<StudyRun, String>,
    /// The flow-controlled valve (eq 3.19).
    pub flow_controlled: Result<StudyRun, String>,
}

impl OatPoint {
    /// The run of `variant`.
    pub fn variant(&self, variant: ValveVariant) -> &Result<StudyRun, String> {
        match variant {
            ValveVariant::PositionControlled => &self.position_controlled,
            ValveVariant::FlowControlled => &self.flow_controlled,
        }
    }
}

/// One parameter's sweep of the OAT study.
#[derive(Debug, Clone, PartialEq)]
pub struct OatParameterSweep {
    /// The parameter's name.
    pub name: String,
    /// Its values, in the listed order (SI units).
    pub values: Vec<f64>,
    /// The runs, one per value.
    pub points: Vec<OatPoint>,
}

/// The OAT study: the nominal runs and one sweep per parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct OatStudy {
    /// The nominal point (SI units, the space's order).
    pub nominal_point: Vec<f64>,
    /// Both variants at the nominal point.
    pub nominal: OatPoint,
    /// The sweeps, in the space's order.
    pub sweeps: Vec<OatParameterSweep>,
}

/// One row of the OAT plausibility table (section 3.1.2): a value of a parameter with one valve
/// variant. SI units; the field names are the CSV header.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlausibilityRow {
    /// The swept parameter (`nominal` for the nominal point).
    pub parameter: String,
    /// Its value [SI unit of the parameter].
    pub value: f64,
    /// `position_controlled` or `flow_controlled`.
    pub variant: &'static str,
    /// The run integrated to the end.
    pub completed: bool,
    /// Every chamber and supply pressure stayed in [0, P_s,max] (within
    /// [`crate::step::PLAUSIBILITY_TOLERANCE`]); false for a failed run.
    pub plausible: bool,
    /// Lowest pressure seen \[Pa\] (NaN for a failed run).
    pub min_pressure_pa: f64,
    /// Highest pressure seen \[Pa\].
    pub max_pressure_pa: f64,
    /// Piston position at the end \[m\].
    pub final_position_m: f64,
    /// Final minus initial position \[m\].
    pub travel_m: f64,
    /// 10-90 % rise time over the extension phase \[s\] (NaN if the piston did not move).
    pub rise_time_s: f64,
    /// Eq 3.23 RMSE against the nominal run of the same variant \[m\].
    pub rmse_m: f64,
    /// Why the run failed; empty if it completed.
    pub error: String,
}

/// The name of a valve variant in files: `position_controlled` or `flow_controlled`.
pub fn variant_name(variant: ValveVariant) -> &'static str {
    match variant {
        ValveVariant::PositionControlled => "position_controlled",
        ValveVariant::FlowControlled => "flow_controlled",
    }
}

impl OatStudy {
    /// The plausibility table: the nominal point, then every value of every sweep, each with
    /// the position-controlled and the flow-controlled valve.
    pub fn plausibility(&self) -> Vec<PlausibilityRow> {
        let row = |parameter: &str, value: f64, variant: ValveVariant, point: &OatPoint| {
            let base = PlausibilityRow {
                parameter: parameter.to_owned(),
                value,
                variant: variant_name(variant),
                completed: false,
                plausible: false,
                min_pressure_pa: f64::NAN,
                max_pressure_pa: f64::NAN,
                final_position_m: f64::NAN,
                travel_m: f64::NAN,
                rise_time_s: f64::NAN,
                rmse_m: f64::NAN,
                error: String::new(),
            };
            match point.variant(variant) {
                Ok(run) => PlausibilityRow {
                    completed: true,
                    plausible: run.metrics.plausible,
                    min_pressure_pa: run.metrics.min_pressure_pa,
                    max_pressure_pa: run.metrics.max_pressure_pa,
                    final_position_m: run.metrics.final_position_m,
                    travel_m: run.metrics.travel_m,
                    rise_time_s: run.metrics.rise_time_s.unwrap_or(f64::NAN),
                    rmse_m: run.rmse_m,
                    ..base
                },
                Err(e) => PlausibilityRow {
                    error: e.clone(),
                    ..base
                },
            }
        };
        let variants = [
            ValveVariant::PositionControlled,
            ValveVariant::FlowControlled,
        ];
        let mut rows = Vec::new();
        for variant in variants {
            rows.push(row("nominal", f64::NAN, variant, &self.nominal));
        }
        for sweep in &self.sweeps {
            for (&value, point) in sweep.values.iter().zip(&sweep.points) {
                for variant in variants {
                    rows.push(row(&sweep.name, value, variant, point));
                }
            }
        }
        rows
    }
}

/// A finished Morris study: the design, the evaluation (outputs and failed runs with their
/// reasons) and the analysis, with timings.
#[derive(Debug, Clone, PartialEq)]
pub struct MorrisStudy {
    /// The design (unit and physical points).
    pub design: MorrisDesign,
    /// The outputs, `[rise_time, rmse]` per run (NaN where missing), and the failed runs.
    pub evaluation: Evaluation,
    /// The indices, effects and convergence of both metrics.
    pub analysis: MorrisAnalysis,
    /// Completed runs whose pressures left [0, P_s,max] (kept in the analysis), by design row
    /// (0-based).
    pub implausible_runs: Vec<usize>,
    /// Wall time of the evaluation alone \[s\].
    pub evaluation_wall_time_s: f64,
    /// Wall time of design, evaluation and analysis \[s\].
    pub wall_time_s: f64,
    /// Worker threads of the rayon pool that ran it.
    pub threads: usize,
}

/// The content of `morris.json`: the shape of [`MorrisReport`] (`r, k, levels, delta, seed,
/// runs, failed_runs, wall_time_s, metrics`) followed by the study's speed and failures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MorrisStudyReport {
    /// The indices and counts, with `wall_time_s` the wall time of the whole study \[s\].
    #[serde(flatten)]
    pub morris: MorrisReport,
    /// Simulations per second of wall time over the evaluation [1/s].
    pub runs_per_second: f64,
    /// Wall time of the evaluation alone \[s\].
    pub evaluation_wall_time_s: f64,
    /// Worker threads that ran the simulations.
    pub threads: usize,
    /// The number of completed runs in which a chamber or the supply pressure left
    /// [0, P_s,max] (within [`crate::step::PLAUSIBILITY_TOLERANCE`]). They are kept in the
    /// analysis, as in the thesis, which excluded only runs that failed to integrate.
    pub implausible_runs: usize,
    /// Their design rows (0-based).
    pub implausible_rows: Vec<usize>,
    /// Runs whose integration failed, with their 0-based design row and reason.
    pub failures: Vec<FailureRecord>,
}

/// A failed run of a study.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FailureRecord {
    /// The run's design row (0-based).
    pub run: usize,
    /// The simulation's error.
    pub reason: String,
}

impl From<&RunFailure> for FailureRecord {
    fn from(f: &RunFailure) -> Self {
        Self {
            run: f.run,
            reason: f.reason.clone(),
        }
    }
}

impl MorrisStudy {
    /// Simulations per second over the evaluation.
    pub fn runs_per_second(&self) -> f64 {
        self.analysis.runs as f64 / self.evaluation_wall_time_s.max(f64::MIN_POSITIVE)
    }

    /// The `morris.json` report.
    pub fn report(&self) -> MorrisStudyReport {
        let mut morris = self.analysis.report(self.design.settings().seed);
        morris.wall_time_s = Some(self.wall_time_s);
        MorrisStudyReport {
            morris,
            runs_per_second: self.runs_per_second(),
            evaluation_wall_time_s: self.evaluation_wall_time_s,
            threads: self.threads,
            implausible_runs: self.implausible_runs.len(),
            implausible_rows: self.implausible_runs.clone(),
            failures: self
                .evaluation
                .failures
                .iter()
                .map(FailureRecord::from)
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::step::{TABLE_3_1_PARAMETERS, run_nonlinear};
    use proptest::prelude::*;
    use sensitivity::{Shard, files};
    use std::path::Path;

    /// The step test with a coarser sample grid (2 ms), so that the tests stay fast; the
    /// study's logic is the same.
    fn coarse() -> StepTestParameters {
        StepTestParameters {
            sample_interval: 2e-3,
            ..StepTestParameters::default()
        }
    }

    fn coarse_study() -> HydraulicStudy {
        let space = table_3_1_space().expect("Table 3.1 is a valid space");
        HydraulicStudy::new(coarse(), space).expect("the nominal runs integrate")
    }

    fn bits(table: &Table) -> Vec<u64> {
        table.data().iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn table_3_1_space_is_the_scenario_file() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../scenarios/morris/thesis_table_3_1.ron");
        let file = ParameterSpace::load(&path).expect("the problem file loads");
        let space = table_3_1_space().expect("valid");
        assert_eq!(file, space);
        assert_eq!(space.names(), TABLE_3_1_PARAMETERS.to_vec());
    }

    #[test]
    fn nominal_point_reproduces_the_step_test() {
        let study = HydraulicStudy::thesis().expect("the thesis study sets up");
        let default = StepTestParameters::default();
        // The nominal point is the step test's default (the geometric mean of a decade range
        // may differ from the decimal literal in the last bits).
        for (name, &value) in TABLE_3_1_PARAMETERS.iter().zip(study.nominal_point()) {
            let expected = default.get(name).expect("known");
            assert!(
                (value - expected).abs() <= 1e-12 * expected.abs(),
                "{name}: {value} vs {expected}"
            );
        }
        let step = run_nonlinear(&default, ValveVariant::FlowControlled).expect("runs");
        let step_metrics = nonlinear_metrics(&default, &step);
        let values = study.metrics(study.nominal_point()).expect("runs");
        let rise = step_metrics.rise_time_s.expect("the piston moves");
        assert!((values[0] - rise).abs() < 1e-9, "{} vs {rise}", values[0]);
        // The same computation as the stored nominal: exactly zero.
        assert_eq!(values[1], 0.0);
        // And the stored nominal is the step test's trajectory to integration accuracy.
        let nominal = study.nominal(ValveVariant::FlowControlled);
        assert_eq!(nominal.position.len(), default.sample_count());
        let against_step = rmse(&nominal.position, &step.position).expect("same grid");
        assert!(against_step < 1e-9, "{against_step}");
    }

    #[test]
    fn bad_points_and_names_are_errors() {
        let study = coarse_study();
        let e = study.parameters_at(&[1.0, 2.0]).expect_err("short");
        assert!(
            e.to_string().contains("`point`") && e.to_string().contains("tau_v"),
            "{e}"
        );
        let space = ParameterSpace::new(vec![Parameter::new("tau", 0.1, 0.2, Scale::Linear)])
            .expect("valid space");
        let e = HydraulicStudy::new(coarse(), space).expect_err("unknown name");
        assert!(matches!(e, Error::UnknownParameter { .. }), "{e}");
        // A value the model rejects is a failed run naming the field, not a panic.
        let mut point = study.nominal_point().to_vec();
        point[7] = -1.0;
        let e = study.metrics(&point).expect_err("negative mass");
        assert!(e.to_string().contains("piston_mass"), "{e}");
    }

    #[test]
    fn small_morris_study_runs_end_to_end() {
        let study = coarse_study();
        let result = study
            .run_morris(
                MorrisSettings::thesis(3, 11),
                &AnalysisSettings::default(),
                |_, _| {},
            )
            .expect("the study runs");
        let a = &result.analysis;
        assert_eq!((a.trajectories, a.runs, a.failed_runs), (3, 33, 0));
        assert_eq!(a.metrics.len(), 2);
        for metric in &a.metrics {
            assert_eq!(metric.indices.len(), 10);
            assert_eq!(metric.effects.len(), 30);
            for i in &metric.indices {
                assert_eq!(i.n_effects, 3, "{} {}", metric.metric, i.name);
                for v in [i.mu, i.mu_star, i.sigma, i.mu_star_conf] {
                    assert!(v.is_finite(), "{} {}: {i:?}", metric.metric, i.name);
                }
                assert!(i.mu_star >= i.mu.abs() - 1e-15);
            }
        }
        // A slower valve always lengthens the rise time (the thesis's dominant effect).
        let rise = a.metric("rise_time").expect("metric");
        for t in 0..3 {
            assert!(rise.effects[t * 10] > 0.0, "{:?}", &rise.effects[t * 10]);
        }
        // The report has the issue's shape plus the study's speed and failures.
        let json = serde_json::to_value(result.report()).expect("serialises");
        for key in [
            "r",
            "k",
            "levels",
            "delta",
            "seed",
            "runs",
            "failed_runs",
            "wall_time_s",
            "metrics",
            "runs_per_second",
            "implausible_runs",
            "implausible_rows",
            "failures",
        ] {
            assert!(json.get(key).is_some(), "{key} missing: {json}");
        }
        assert_eq!(json["r"], 3);
        assert_eq!(json["seed"], 11);
        assert_eq!(json["levels"], 4);
        let first = &json["metrics"]["rmse"][0];
        for key in [
            "name",
            "mu",
            "mu_star",
            "sigma",
            "mu_star_conf",
            "n_effects",
        ] {
            assert!(first.get(key).is_some(), "{key} missing: {first}");
        }
        assert!(result.runs_per_second() > 0.0);
        // The design's outputs are those of the model, row by row.
        let row = 5;
        let direct = study
            .metrics(result.design.physical().row(row))
            .expect("runs");
        assert_eq!(
            direct[1].to_bits(),
            result.evaluation.outputs.value(row, 1).to_bits()
        );
    }

    #[test]
    fn failed_runs_are_counted_with_their_reasons() {
        // A piston-mass range that reaches below zero: every run at the lowest grid level
        // (m_p = -5 kg) is rejected by the model, the others run.
        let space = ParameterSpace::new(vec![
            Parameter::new("tau_v", 0.05, 0.20, Scale::Linear),
            Parameter::new("m_p", -5.0, 15.0, Scale::Linear),
        ])
        .expect("valid space");
        let study = HydraulicStudy::new(coarse(), space).expect("nominal m_p = 5 kg runs");
        let result = study
            .run_morris(
                MorrisSettings::thesis(6, 2),
                &AnalysisSettings::default(),
                |_, _| {},
            )
            .expect("the study runs");
        let points = result.design.physical();
        let expected: Vec<usize> = (0..points.rows())
            .filter(|&row| points.row(row)[1] < 0.0)
            .collect();
        assert!(!expected.is_empty(), "the design should reach m_p = -5 kg");
        let failed: Vec<usize> = result.evaluation.failures.iter().map(|f| f.run).collect();
        assert_eq!(failed, expected);
        for f in &result.evaluation.failures {
            assert!(f.reason.contains("piston_mass"), "{}", f.reason);
        }
        assert_eq!(result.analysis.failed_runs, expected.len());
        let report = result.report();
        assert_eq!(report.morris.failed_runs, expected.len());
        assert_eq!(report.failures.len(), expected.len());
        // Each failed run removes at most the two effects it enters, and only those: the
        // surviving counts equal the moves whose both ends ran.
        let moves = result.design.trajectories().moves();
        for (i, name) in ["tau_v", "m_p"].iter().enumerate() {
            let surviving = (0..6)
                .filter(|&t| {
                    let s = (0..2)
                        .find(|&s| moves[t * 2 + s].parameter == i)
                        .expect("moved");
                    let a = t * 3 + s;
                    !expected.contains(&a) && !expected.contains(&(a + 1))
                })
                .count();
            for metric in &result.analysis.metrics {
                assert_eq!(metric.indices[i].n_effects, surviving, "{name}");
            }
        }
    }

    #[test]
    fn shards_concatenated_equal_the_whole_run_bit_for_bit() {
        let study = coarse_study();
        let design =
            MorrisDesign::generate(study.space(), MorrisSettings::thesis(2, 3)).expect("design");
        let points = design.physical();
        let pool = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("thread pool")
        };
        let whole = pool(2)
            .install(|| study.evaluate_rows(points, 0..points.rows(), |_, _| {}))
            .expect("evaluation");
        // Each shard on one thread, through its outputs file, as a batch job would.
        let count = 3;
        let texts: Vec<String> = (0..count)
            .map(|i| {
                let rows = Shard::new(i, count).expect("shard").rows(points.rows());
                let part = pool(1)
                    .install(|| study.evaluate_rows(points, rows, |_, _| {}))
                    .expect("evaluation");
                let mut text = Vec::new();
                files::write_table(&mut text, &part.outputs).expect("written");
                String::from_utf8(text).expect("utf-8")
            })
            .collect();
        let parts: Vec<Table> = texts
            .iter()
            .enumerate()
            .map(|(i, t)| files::parse_outputs(t, &format!("shard {i}")).expect("parses"))
            .collect();
        let joined = Table::concat(&parts).expect("same columns");
        assert_eq!(joined.names(), whole.outputs.names());
        assert_eq!(bits(&joined), bits(&whole.outputs));
        assert_eq!(joined.rows(), 22);
        // A design whose columns are not the study's is refused.
        let wrong = Table::new(vec!["x".into()], vec![1.0]).expect("table");
        assert!(study.evaluate_rows(&wrong, 0..1, |_, _| {}).is_err());
    }

    #[test]
    fn oat_rows_cover_every_listed_value() {
        let study = coarse_study();
        let oat = study.run_oat().expect("the OAT study runs");
        let space = study.space();
        assert_eq!(oat.sweeps.len(), space.len());
        for (sweep, parameter) in oat.sweeps.iter().zip(space.parameters()) {
            assert_eq!(sweep.name, parameter.name);
            assert_eq!(sweep.values, parameter.values);
            assert_eq!(sweep.points.len(), parameter.values.len());
        }
        let rows = oat.plausibility();
        let listed: usize = space.parameters().iter().map(|p| p.values.len()).sum();
        assert_eq!(listed, 42);
        assert_eq!(rows.len(), 2 * (1 + listed));
        for parameter in space.parameters() {
            for &value in &parameter.values {
                for variant in ["position_controlled", "flow_controlled"] {
                    let matching: Vec<&PlausibilityRow> = rows
                        .iter()
                        .filter(|r| {
                            r.parameter == parameter.name
                                && r.value == value
                                && r.variant == variant
                        })
                        .collect();
                    assert_eq!(matching.len(), 1, "{} = {value} {variant}", parameter.name);
                    let r = matching[0];
                    // Every Table 3.1 value is plausible (the thesis chose the values so).
                    assert!(r.completed && r.plausible, "{r:?}");
                    assert!(r.travel_m > 0.02 && r.rise_time_s.is_finite(), "{r:?}");
                }
            }
        }
        // The runs hold the swept value: the value at the nominal gives the nominal run.
        let c_s = &oat.sweeps[4];
        let at_nominal = c_s.values.iter().position(|&v| v == 1e-13).expect("listed");
        for variant in [
            ValveVariant::PositionControlled,
            ValveVariant::FlowControlled,
        ] {
            let run = c_s.points[at_nominal]
                .variant(variant)
                .as_ref()
                .expect("ran");
            assert!(run.rmse_m < 1e-6, "{variant:?}: {}", run.rmse_m);
        }
        // The valve time constant slows the response monotonically, for both valves.
        for variant in [
            ValveVariant::PositionControlled,
            ValveVariant::FlowControlled,
        ] {
            let rises: Vec<f64> = oat.sweeps[0]
                .points
                .iter()
                .map(|p| {
                    let run = p.variant(variant).as_ref().expect("ran");
                    run.metrics.rise_time_s.expect("moves")
                })
                .collect();
            assert!(
                rises.windows(2).all(|w| w[1] > w[0]),
                "{variant:?}: {rises:?}"
            );
        }
    }

    proptest! {
        #[test]
        fn points_map_onto_the_named_parameters(unit in prop::collection::vec(0.0f64..=1.0, 10)) {
            let space = table_3_1_space().expect("valid");
            let base = StepTestParameters::default();
            // No simulation: the map from a point to the step test's parameters only.
            let study = HydraulicStudy {
                base: base.clone(),
                nominal_point: space.nominal(),
                space: space.clone(),
                nominal_flow: StepTrajectory::default(),
                nominal_position: StepTrajectory::default(),
            };
            let point = space.to_physical(&unit);
            let params = study.parameters_at(&point).expect("right length");
            for (name, &value) in TABLE_3_1_PARAMETERS.iter().zip(&point) {
                prop_assert_eq!(params.get(name).expect("known"), value);
            }
            // Everything else is the base's.
            prop_assert_eq!(params.initial_position, base.initial_position);
            prop_assert_eq!(params.system.fluid.density, base.system.fluid.density);
            prop_assert!(params.validate().is_ok());
        }
    }
}
