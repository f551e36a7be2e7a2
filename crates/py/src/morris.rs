//! `sample` and `analyze`: `sensitivity`'s Morris design and analysis (eqs 2.58-2.60,
//! 3.20-3.22) on numpy arrays, the numbers `cargo xtask morris sample|analyze` writes.

use std::path::PathBuf;

use numpy::PyArray2;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sensitivity::morris::{
    AnalysisSettings, DEFAULT_SEED, MorrisDesign, MorrisSettings, THESIS_LEVELS, Trajectories,
};
use sensitivity::{Parameter, ParameterSpace, Scale, Table};

use crate::args::{array, bad, existing_file, finite, mat, rust_error, shape_text, vec1};

/// The largest design `sample` builds (rows), as `cargo xtask morris sample`'s default limit.
const MAX_RUNS: usize = sensitivity::morris::DEFAULT_MAX_RUNS;

/// A problem: a path to a RON problem file, or a SALib-style dict
/// `{"names": [...], "bounds": [[min, max], ...], "scales": ["linear" | "log", ...]}`
/// (`scales` optional, `num_vars` ignored).
fn problem(value: &Bound<'_, PyAny>) -> PyResult<ParameterSpace> {
    let Ok(dict) = value.cast::<PyDict>() else {
        let path: PathBuf = value.extract().map_err(|_| {
            bad(
                "problem",
                "expected a path to a RON problem file or a dict with 'names' and 'bounds'",
            )
        })?;
        let path = existing_file("problem", &path)?;
        return ParameterSpace::load(&path).map_err(rust_error);
    };
    let names: Vec<String> = dict
        .get_item("names")?
        .ok_or_else(|| bad("problem", "the dict has no 'names'"))?
        .extract()
        .map_err(|_| bad("problem['names']", "expected a list of str"))?;
    let bounds_value = dict
        .get_item("bounds")?
        .ok_or_else(|| bad("problem", "the dict has no 'bounds'"))?;
    let bounds = array("problem['bounds']", &bounds_value)?;
    if bounds.shape != [names.len(), 2] {
        return Err(bad(
            "problem['bounds']",
            format!(
                "expected shape ({}, 2) for {} names, got {}",
                names.len(),
                names.len(),
                shape_text(&bounds.shape)
            ),
        ));
    }
    finite("problem['bounds']", &bounds.shape, &bounds.data)?;
    let scales: Vec<String> = match dict.get_item("scales")?.filter(|v| !v.is_none()) {
        Some(v) => v
            .extract()
            .map_err(|_| bad("problem['scales']", "expected a list of str"))?,
        None => vec!["linear".to_owned(); names.len()],
    };
    if scales.len() != names.len() {
        return Err(bad(
            "problem['scales']",
            format!("{} entries for {} names", scales.len(), names.len()),
        ));
    }
    let mut parameters = Vec::with_capacity(names.len());
    for (i, (name, scale)) in names.into_iter().zip(scales).enumerate() {
        let scale = match scale.as_str() {
            "linear" => Scale::Linear,
            "log" => Scale::Log,
            other => {
                return Err(bad(
                    &format!("problem['scales'][{i}]"),
                    format!("'{other}' is not 'linear' or 'log'"),
                ));
            }
        };
        parameters.push(Parameter::new(
            name,
            bounds.data[2 * i],
            bounds.data[2 * i + 1],
            scale,
        ));
    }
    ParameterSpace::new(parameters).map_err(rust_error)
}

/// sample(problem, r, seed=42, levels=4, delta=None) -> array (r (k + 1), k): a Morris design
/// of r trajectories on a `levels`-level grid with step `delta` in unit space (default
/// 1/(levels - 1), 1/3 as the thesis), in physical units, columns in the problem's order: the
/// numbers `cargo xtask morris sample --problem P --r R --seed S` writes. `problem` is a RON
/// problem file or a dict {'names': [...], 'bounds': [[min, max], ...], 'scales': [...]}.
#[pyfunction]
#[pyo3(signature = (problem, r, seed=DEFAULT_SEED, levels=THESIS_LEVELS, delta=None))]
pub fn sample<'py>(
    py: Python<'py>,
    problem: &Bound<'py, PyAny>,
    r: usize,
    seed: u64,
    levels: usize,
    delta: Option<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let space = self::problem(problem)?;
    if r == 0 {
        return Err(bad("r", "must be at least 1"));
    }
    let settings = MorrisSettings::new(r, levels, delta, seed).with_max_runs(MAX_RUNS);
    let design = MorrisDesign::generate(&space, settings).map_err(rust_error)?;
    let table = design.physical();
    mat(py, table.rows(), table.columns(), table.data().to_vec())
}

/// analyze(problem, design, outputs, seed=42, resamples=100, confidence=0.95, metrics=None)
/// -> dict: the Morris analysis of `outputs` of `design` (r (k + 1), k; physical units, the
/// problem's column order; a design of SALib works too). `outputs` is (rows,) for one metric or
/// (rows, metrics); NaN marks a failed run. `metrics` names the columns (default 'y' for one,
/// 'y1', 'y2', ... for several). The numbers of `cargo xtask morris analyze`.
///
/// Returns {'r', 'k', 'runs', 'failed_runs', 'levels', 'delta', 'parameters', 'metrics'}:
/// metrics maps each name to {'mu', 'mu_star', 'sigma', 'mu_star_conf', 'n_effects' (k,),
/// 'effects' (r, k): the elementary effects (eq 2.58), 'convergence' (r, k): mu* over the first
/// n trajectories}.
#[pyfunction]
#[pyo3(signature = (problem, design, outputs, seed=DEFAULT_SEED, resamples=100, confidence=0.95, metrics=None))]
pub fn analyze<'py>(
    py: Python<'py>,
    problem: &Bound<'py, PyAny>,
    design: &Bound<'py, PyAny>,
    outputs: &Bound<'py, PyAny>,
    seed: u64,
    resamples: usize,
    confidence: f64,
    metrics: Option<Vec<String>>,
) -> PyResult<Bound<'py, PyDict>> {
    let space = self::problem(problem)?;
    let k = space.len();
    let d = array("design", design)?;
    if d.shape.len() != 2 || d.shape[1] != k {
        return Err(bad(
            "design",
            format!(
                "expected shape (runs, {k}) for {k} parameters, got {}",
                shape_text(&d.shape)
            ),
        ));
    }
    finite("design", &d.shape, &d.data)?;
    let rows = d.shape[0];
    let o = array("outputs", outputs)?;
    let columns = match o.shape.as_slice() {
        [n] if *n == rows => 1,
        [n, c] if *n == rows && *c > 0 => *c,
        _ => {
            return Err(bad(
                "outputs",
                format!(
                    "expected shape ({rows},) or ({rows}, metrics), one row per design row; got {}",
                    shape_text(&o.shape)
                ),
            ));
        }
    };
    let names = match metrics {
        Some(names) if names.len() == columns => names,
        Some(names) => {
            return Err(bad(
                "metrics",
                format!("{} names for {columns} output columns", names.len()),
            ));
        }
        None if columns == 1 => vec!["y".to_owned()],
        None => (1..=columns).map(|i| format!("y{i}")).collect(),
    };
    let design = Table::new(space.names(), d.data).map_err(rust_error)?;
    let trajectories =
        Trajectories::from_physical(&space, &design).map_err(|e| bad("design", e.to_string()))?;
    let outputs = Table::new(names, o.data).map_err(rust_error)?;
    let settings = AnalysisSettings {
        resamples,
        confidence_level: confidence,
        seed,
    };
    let analysis =
        sensitivity::morris::analyze(&trajectories, &outputs, &settings).map_err(rust_error)?;

    let r = analysis.trajectories;
    let result = PyDict::new(py);
    result.set_item("r", r)?;
    result.set_item("k", k)?;
    result.set_item("runs", analysis.runs)?;
    result.set_item("failed_runs", analysis.failed_runs)?;
    result.set_item("levels", analysis.levels)?;
    result.set_item("delta", analysis.delta)?;
    result.set_item("parameters", analysis.parameters.clone())?;
    let per_metric = PyDict::new(py);
    for metric in &analysis.metrics {
        let m = PyDict::new(py);
        let column = |f: fn(&sensitivity::morris::ParameterIndices) -> f64| {
            vec1(py, metric.indices.iter().map(f).collect())
        };
        m.set_item("mu", column(|p| p.mu))?;
        m.set_item("mu_star", column(|p| p.mu_star))?;
        m.set_item("sigma", column(|p| p.sigma))?;
        m.set_item("mu_star_conf", column(|p| p.mu_star_conf))?;
        m.set_item(
            "n_effects",
            metric
                .indices
                .iter()
                .map(|p| p.n_effects)
                .collect::<Vec<_>>(),
        )?;
        m.set_item("effects", mat(py, r, k, metric.effects.clone())?)?;
        let mut convergence = Vec::with_capacity(r * k);
        for n in 0..r {
            convergence.extend(metric.convergence.mu_star.iter().map(|curve| curve[n]));
        }
        m.set_item("convergence", mat(py, r, k, convergence)?)?;
        per_metric.set_item(&metric.metric, m)?;
    }
    result.set_item("metrics", per_metric)?;
    Ok(result)
}
