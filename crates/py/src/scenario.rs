//! `run_scenario`: the closed loop of a scenario file, as `cargo xtask square --scenario FILE`
//! runs it, with the trajectory as numpy arrays and the summary as a dict.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use sim_harness::closed_loop::{self, CSV_COLUMNS, csv_header};
use sim_harness::scenario::Setup;

use numpy::PyArray2;
use sim_harness::operator::Operator;

use crate::args::{existing_file, mat, rust_error, vec1};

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

/// operator_commands(path) -> array (steps, 3): the scenario file's scripted operator command
/// (x_dot [m/s], z_dot [m/s], pitch_dot [rad/s]) for every control interval k of its script, as
/// the closed loop takes it at t = k h (before any operator fault of the scenario): what a
/// master that runs the machine and the controller as FMUs feeds the controller.
#[pyfunction]
pub fn operator_commands<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let path = existing_file("path", &path)?;
    let setup = Setup::load(&path).map_err(rust_error)?;
    let scenario = &setup.scenario;
    let operator = Operator::new(&scenario.operator).map_err(rust_error)?;
    let steps = scenario.steps().map_err(rust_error)?;
    let h = scenario.control_interval_s;
    let mut values = Vec::with_capacity(steps * 3);
    for k in 0..steps {
        values.extend(operator.command(k as f64 * h, h).iter());
    }
    mat(py, steps, 3, values)
}
