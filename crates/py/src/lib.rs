//! The Python module `hydraulic_arm_control`: this workspace's MPC, cartesian controller,
//! simulated machine, scenarios and Morris tools, with numpy arrays in and out.
//!
//! The control engineers the project is for work in MATLAB and Python; OSQP, Clarabel, acados
//! and SALib reach them as pip-installable packages with numpy arrays in and out. This crate does
//! the same for the crates of this workspace, without a second implementation of anything: every
//! call goes to the Rust code the command line and the tests use.
//!
//! ```text
//! pip install maturin && maturin develop --release -m crates/py/Cargo.toml
//! python -c "import hydraulic_arm_control as hac; print(hac.run_scenario('scenarios/square/noise.ron')[1]['max_abs_position_error_m'])"
//! ```
//!
//! # Main types (Python names)
//! - [`mpc::PyMpc`] (`Mpc`): `mpc-core`'s [`mpc_core::Mpc`] (eqs 2.61-2.74, 3.57-3.77) set up
//!   from dimensions, weights and limits; `set_model`, `set_continuous_model`, `set_reference`,
//!   the OSQP-style in-place `update(...)`, `solve(x0, u_prev)` returning an [`mpc::PyMpcResult`]
//!   (`MpcResult`: first input, plan, status, iterations, time, and the admissible fallback when
//!   the step failed), `export_qp` and `reference_solution` (the condensed QP and its exact,
//!   KKT-certified optimum).
//! - [`machine::PyController`] (`CartesianController`): the controller a scenario file's
//!   `controller` field names ([`arm_control::SelectedController`]): `arm-control`'s
//!   [`arm_control::CartesianController`] (thesis section 3.5, the default) or
//!   [`arm_control::UnifiedController`], `kind` saying which;
//!   `step(t, measurement, command)`, its `report` and `events`.
//! - [`machine::PyMachine`] (`SimulatedMachine`): `sim-harness`'s
//!   [`sim_harness::plant::SimulatedMachine`] built from the RON files; `set_inputs`,
//!   `advance(h)`, `state()`, `measure()`.
//! - [`scenario::run_scenario`] (`run_scenario(path)`): the closed loop of a scenario, returning
//!   the trajectory as a dict of arrays (the columns of `trajectory.csv`, from
//!   [`sim_harness::closed_loop::csv_header`] and [`sim_harness::closed_loop::Record::csv_values`],
//!   the one definition both use) and the summary as a dict (`summary.json`);
//!   [`scenario::operator_commands`], the scenario's scripted commands per control interval
//!   (what an FMU master feeds the controller FMU).
//! - [`morris::sample`] and [`morris::analyze`]: `sensitivity`'s Morris design and analysis
//!   (eqs 2.58-2.60, 3.20-3.22), the numbers of `cargo xtask morris sample|analyze`.
//! - `Error`: the exception a Rust error becomes (its one-line message); arguments of the wrong
//!   shape or with NaN raise `ValueError` naming the argument, a missing file
//!   `FileNotFoundError`.
//!
//! # Why PyO3, numpy and maturin
//! PyO3 is the maintained way to write CPython extensions in Rust (classes, exceptions,
//! docstrings from doc comments); the `numpy` crate of the same project gives typed views of
//! numpy arrays and builds arrays without copies through Python lists; maturin builds the
//! `cdylib` into a wheel or installs it into a virtual environment, and sets
//! `PYO3_BUILD_EXTENSION_MODULE` so the module does not link libpython while `cargo test` of
//! the workspace still does. The crate has its own `[lints]` table: PyO3's macros expand to
//! unsafe FFI code, which the workspace's `forbid(unsafe_code)` would reject.
//!
//! Units are SI throughout, as in the Rust crates.

use pyo3::prelude::*;

pub mod args;
pub mod machine;
pub mod morris;
pub mod mpc;
pub mod scenario;

pyo3::create_exception!(
    hydraulic_arm_control,
    Error,
    pyo3::exceptions::PyException,
    "An error from the Rust crates (bad settings, a file that does not parse, a plant the integrator cannot advance); its message is the Rust error's one line."
);

/// The Python module.
#[pymodule]
fn hydraulic_arm_control(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("Error", m.py().get_type::<Error>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<mpc::PyMpc>()?;
    m.add_class::<mpc::PyMpcResult>()?;
    m.add_class::<machine::PyController>()?;
    m.add_class::<machine::PyMachine>()?;
    m.add_function(wrap_pyfunction!(scenario::run_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(scenario::trajectory_columns, m)?)?;
    m.add_function(wrap_pyfunction!(scenario::operator_commands, m)?)?;
    m.add_function(wrap_pyfunction!(morris::sample, m)?)?;
    m.add_function(wrap_pyfunction!(morris::analyze, m)?)?;
    Ok(())
}
