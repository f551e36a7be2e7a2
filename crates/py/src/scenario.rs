//! `run_scenario`: the closed loop of a scenario file, as `cargo xtask square --scenario FILE`
//! runs it, with the trajectory as numpy arrays and the summary as a dict.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use sim_harness::closed_loop::{self, CSV_COLUMNS, csv_header};
use sim_harness::scenario::Setup;

use crate::args::{existing_file, rust_error, vec1};

/// run_scenario(path) -> (trajectory, summary): runs the scenario file `path` (RON, e.g.
/// scenarios/square/noise.ron; its robot and hydraulics files are found relative to it) to its
/// end or a stop criterion. `trajectory` is a dict of float64 arrays, one per column of
/// `trajectory.csv` (trajectory_columns() lists them, SI units, flags as 0/1), one element per
/// control step; `summary` is the dict of `summary.json`.
#[pyfunction]
pub fn run_scenario<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyAny>)> {
    let path = existing_file("path", &path)?;
    let setup = Setup::load(&path).map_err(rust_error)?;
    let result = py
        .detach(|| closed_loop::run(&setup, &mut |_| {}))
        .map_err(rust_error)?;
    let mut columns: Vec<Vec<f64>> = (0..CSV_COLUMNS)
        .map(|_| Vec::with_capacity(result.records.len()))
        .collect();
    for record in &result.records {
        for (column, value) in columns.iter_mut().zip(record.csv_values()) {
            column.push(value);
        }
    }
    let trajectory = PyDict::new(py);
    for (name, values) in csv_header().into_iter().zip(columns) {
        trajectory.set_item(name, vec1(py, values))?;
    }
    let json = serde_json::to_string(&result.summary).map_err(rust_error)?;
    let summary = py.import("json")?.call_method1("loads", (json,))?;
    Ok((trajectory, summary))
}

/// trajectory_columns() -> list of str: the columns of run_scenario's trajectory, in the order
/// of `trajectory.csv`.
#[pyfunction]
pub fn trajectory_columns() -> Vec<String> {
    csv_header()
}
