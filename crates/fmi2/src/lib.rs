//! The FMI 2.0 co-simulation interface (Modelica Association, "Functional Mock-up Interface
//! for Model Exchange and Co-Simulation", version 2.0), written by hand for the project's two
//! FMUs: the simulated machine (`crates/fmu-machine`) and the controller
//! (`crates/fmu-controller`). It computes nothing of the thesis's: no equation of it lives here.
//!
//! # Main items
//! - [`Model`]: what an FMU implements in safe Rust: its variables ([`VariableSpec`]), the
//!   get/set of their values by value reference, the end of initialisation (parameters fixed),
//!   `do_step` and `reset`.
//! - [`export_fmi2!`]: writes every `fmi2*` function of the co-simulation interface as an
//!   `extern "C"` symbol of the cdylib that invokes it, over [`abi`].
//! - [`abi`]: the generic bodies of those functions: each checks the instance and every
//!   pointer and array length before use, runs the model under `catch_unwind`, reports a refused
//!   call as `fmi2Error` with one line through the importer's logger, and keeps the FMI state
//!   machine (instantiated, initialisation mode, stepping, terminated, error).
//! - [`model_description`]: `modelDescription.xml` from a model's variables, with the start
//!   values read from a freshly instantiated model (so the file and the binary cannot disagree).
//!
//! What the boundary guarantees: no panic crosses it (a caught panic is `fmi2Error` and puts the
//! instance in the error state); a null pointer, an unknown value reference, a value set on a
//! variable that may not be set then, or a call out of order is `fmi2Error` with a logged
//! message, never a crash.

pub mod abi;
mod export;
mod xml;

pub use xml::model_description;

use std::path::PathBuf;

/// The type of a variable's value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VarType {
    /// `fmi2Real` (a double).
    Real,
    /// `fmi2Boolean` (an int, 0 or 1).
    Boolean,
    /// `fmi2String` (a NUL-terminated UTF-8 text).
    String,
}

/// A variable's causality and variability, the combinations the FMUs use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// `causality="parameter" variability="fixed"`: set before the end of initialisation only.
    FixedParameter,
    /// `causality="input" variability="continuous"` (Real) or `"discrete"` (Boolean).
    Input,
    /// `causality="output" variability="continuous" initial="calculated"`.
    ContinuousOutput,
    /// `causality="output" variability="discrete" initial="calculated"`.
    DiscreteOutput,
}

/// One variable of a model's table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VariableSpec {
    /// Its name, unique in the model.
    pub name: &'static str,
    /// Its value reference, unique per type.
    pub value_reference: u32,
    /// Its type.
    pub var_type: VarType,
    /// Its causality and variability.
    pub role: Role,
    /// Its SI unit (declared in the file's unit definitions), if a Real with a unit.
    pub unit: Option<&'static str>,
    /// One line of what it is.
    pub description: &'static str,
}

/// What identifies an FMU: its model identifier (the binary's name), GUID and description.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModelInfo {
    /// `modelName` and `modelIdentifier` (the shared library is `binaries/linux64/<this>.so`).
    pub identifier: &'static str,
    /// The GUID `fmi2Instantiate` must be given.
    pub guid: &'static str,
    /// One line of what the FMU is.
    pub description: &'static str,
}

/// An FMU's model in safe Rust, behind [`abi`]. Value references passed to it are always in
/// [`Model::VARIABLES`] with the right type, and sets respect the role: parameters only before
/// [`Model::exit_initialization`], outputs never.
pub trait Model: Sized {
    /// The FMU's identity.
    const INFO: ModelInfo;
    /// Every variable.
    const VARIABLES: &'static [VariableSpec];

    /// A new instance with every parameter at its default (files looked up in `resources`, the
    /// FMU's resources folder, when given).
    ///
    /// # Errors
    /// One line (logged as the reason `fmi2Instantiate` returned null).
    fn instantiate(resources: Option<PathBuf>) -> Result<Self, String>;

    /// Sets a Real (an input, or a parameter before the end of initialisation).
    ///
    /// # Errors
    /// A value outside the variable's domain, naming it.
    fn set_real(&mut self, vr: u32, value: f64) -> Result<(), String>;

    /// The value of a Real.
    fn get_real(&self, vr: u32) -> f64;

    /// Sets a Boolean.
    ///
    /// # Errors
    /// As [`Model::set_real`].
    fn set_boolean(&mut self, vr: u32, value: bool) -> Result<(), String>;

    /// The value of a Boolean.
    fn get_boolean(&self, vr: u32) -> bool;

    /// Sets a String parameter.
    ///
    /// # Errors
    /// As [`Model::set_real`].
    fn set_string(&mut self, vr: u32, value: &str) -> Result<(), String>;

    /// The value of a String.
    fn get_string(&self, vr: u32) -> &str;

    /// The end of initialisation: the parameters are fixed from now on (files are read and the
    /// model built here), the outputs computed at the start time `t` \[s\].
    ///
    /// # Errors
    /// A parameter that cannot be used (a file missing or refused), one line naming it.
    fn exit_initialization(&mut self, t: f64) -> Result<(), String>;

    /// Advances from `t` over `h` \[s\] with the inputs held; the outputs are then those at
    /// `t + h`.
    ///
    /// # Errors
    /// A failed step (the instance is then in the error state).
    fn do_step(&mut self, t: f64, h: f64) -> Result<(), String>;
}

/// The `main` of an FMU's model-description program: `PROGRAM RESOURCES_DIR GENERATION_TOOL`
/// prints `modelDescription.xml` for the resources folder the FMU will carry; an error is one
/// line on stderr and exit code 1.
pub fn description_main<M: Model>() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [resources, tool] = args.as_slice() else {
        eprintln!(
            "usage: {} RESOURCES_DIR GENERATION_TOOL",
            M::INFO.identifier
        );
        return std::process::ExitCode::from(2);
    };
    match model_description::<M>(Some(PathBuf::from(resources)), tool) {
        Ok(xml) => {
            print!("{xml}");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{}: {e}", M::INFO.identifier);
            std::process::ExitCode::FAILURE
        }
    }
}
