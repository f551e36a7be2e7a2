//! The bodies of the `fmi2*` functions, generic over the [`Model`], which [`crate::export_fmi2!`]
//! exports under their C names. The C types are the standard's (`fmi2TypesPlatform.h`):
//! `fmi2Component` a pointer, `fmi2ValueReference` an unsigned int, `fmi2Boolean` an int,
//! `fmi2String` a `const char*`, `fmi2Status` an int.
//!
//! The unsafe code is the reading and writing through the importer's pointers; each block says
//! which part of the standard's contract makes it sound. Everything else runs in safe Rust under
//! `catch_unwind`.

use std::ffi::{CStr, CString, c_char, c_int, c_uint, c_void};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;

use crate::{Model, Role, VarType, VariableSpec};

/// `fmi2OK`.
pub const FMI2_OK: c_int = 0;
/// `fmi2Warning`.
pub const FMI2_WARNING: c_int = 1;
/// `fmi2Discard`.
pub const FMI2_DISCARD: c_int = 2;
/// `fmi2Error`.
pub const FMI2_ERROR: c_int = 3;
/// `fmi2Fatal`.
pub const FMI2_FATAL: c_int = 4;
/// `fmi2CoSimulation` of `fmi2Type`.
pub const FMI2_COSIMULATION: c_int = 1;

/// Most value references one get or set call may name (a bound against garbage lengths).
pub const MAX_VALUE_REFERENCES: usize = 1 << 16;

/// The importer's logger: `(env, instanceName, status, category, message, ...)`, printf-like.
pub type Logger =
    unsafe extern "C" fn(*mut c_void, *const c_char, c_int, *const c_char, *const c_char, ...);

/// `fmi2CallbackFunctions`.
#[repr(C)]
#[derive(Debug)]
pub struct CallbackFunctions {
    /// `logger`.
    pub logger: Option<Logger>,
    /// `allocateMemory` (not used: the model allocates with Rust's allocator).
    pub allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    /// `freeMemory` (not used).
    pub free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    /// `stepFinished` (not used: `fmi2DoStep` never returns `fmi2Pending`).
    pub step_finished: Option<unsafe extern "C" fn(*mut c_void, c_int)>,
    /// `componentEnvironment`, passed back to the logger.
    pub component_environment: *mut c_void,
}

/// Where an instance is in the FMI 2.0 co-simulation state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// After `fmi2Instantiate` or `fmi2Reset`.
    Instantiated,
    /// Between `fmi2EnterInitializationMode` and `fmi2ExitInitializationMode`.
    Initialization,
    /// Stepping.
    StepComplete,
    /// After `fmi2Terminate`.
    Terminated,
    /// After a refused step or a caught panic: only `fmi2Reset` and `fmi2FreeInstance` help.
    Error,
}

/// One FMU instance: the model and what the interface keeps around it.
pub struct Instance<M: Model> {
    model: M,
    name: CString,
    logger: Option<Logger>,
    environment: *mut c_void,
    resources: Option<PathBuf>,
    state: State,
    start_time: f64,
    time: f64,
    logging_on: bool,
    /// The texts `fmi2GetString` returned, valid until the next call on the instance.
    strings: Vec<CString>,
}

impl<M: Model> Instance<M> {
    /// Sends one line to the importer's logger (errors always; others when logging is on).
    fn log(&self, status: c_int, category: &str, message: &str) {
        if status < FMI2_ERROR && !self.logging_on {
            return;
        }
        let Some(logger) = self.logger else {
            return;
        };
        let message = CString::new(message.replace('\0', " ")).unwrap_or_default();
        let category = CString::new(category).unwrap_or_default();
        // SAFETY: the logger is the importer's function pointer from `fmi2Instantiate`, called
        // as the standard declares it, with a "%s" format and one NUL-terminated text for it;
        // every pointer passed lives until the call returns.
        unsafe {
            logger(
                self.environment,
                self.name.as_ptr(),
                status,
                category.as_ptr(),
                c"%s".as_ptr(),
                message.as_ptr(),
            );
        }
    }

    /// Logs `message` as an error and returns `fmi2Error`.
    fn error(&self, message: &str) -> c_int {
        self.log(FMI2_ERROR, "logStatusError", message);
        FMI2_ERROR
    }

    fn spec(&self, vr: c_uint, var_type: VarType) -> Result<&'static VariableSpec, String> {
        M::VARIABLES
            .iter()
            .find(|v| v.value_reference == vr && v.var_type == var_type)
            .ok_or_else(|| format!("no {var_type:?} variable has the value reference {vr}"))
    }

    /// Whether `spec` may be set now.
    fn settable(&self, spec: &VariableSpec) -> Result<(), String> {
        match spec.role {
            Role::FixedParameter
                if matches!(self.state, State::Instantiated | State::Initialization) =>
            {
                Ok(())
            }
            Role::FixedParameter => Err(format!(
                "{}: a fixed parameter is set before fmi2ExitInitializationMode only",
                spec.name
            )),
            Role::Input if self.state != State::Terminated && self.state != State::Error => Ok(()),
            Role::Input => Err(format!("{}: the instance is {:?}", spec.name, self.state)),
            Role::ContinuousOutput | Role::DiscreteOutput => {
                Err(format!("{}: an output cannot be set", spec.name))
            }
        }
    }
}

/// The instance behind `c`, or `None` for a null pointer.
///
/// # Safety
/// `c` is null or an instance from [`instantiate`] of the same `M`, not yet freed, used by one
/// thread at a time (the standard's rules for `fmi2Component`).
unsafe fn instance<'a, M: Model>(c: *mut c_void) -> Option<&'a mut Instance<M>> {
    // SAFETY: by this function's contract `c` is null or points to a live `Instance<M>` that
    // nothing else accesses during the call.
    unsafe { c.cast::<Instance<M>>().as_mut() }
}

/// Runs `body` on the instance under `catch_unwind`; a null instance is `fmi2Error`, a panic is
/// `fmi2Error` with the instance put in the error state.
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`).
unsafe fn guarded<M: Model>(c: *mut c_void, body: impl FnOnce(&mut Instance<M>) -> c_int) -> c_int {
    // SAFETY: forwarded contract of this function.
    let Some(inst) = (unsafe { instance::<M>(c) }) else {
        return FMI2_ERROR;
    };
    let inst_ptr: *mut Instance<M> = inst;
    match catch_unwind(AssertUnwindSafe(|| body(inst))) {
        Ok(status) => status,
        Err(_) => {
            // SAFETY: the closure that borrowed the instance has unwound; the pointer is the
            // live instance of this call.
            let inst = unsafe { &mut *inst_ptr };
            inst.state = State::Error;
            inst.error("a panic inside the model was caught; the instance is in the error state")
        }
    }
}

/// A text argument, or `None` for null or not UTF-8.
///
/// # Safety
/// `s` is null or a NUL-terminated string that lives during the call.
unsafe fn text<'a>(s: *const c_char) -> Option<&'a str> {
    if s.is_null() {
        return None;
    }
    // SAFETY: not null, and NUL-terminated by this function's contract.
    unsafe { CStr::from_ptr(s) }.to_str().ok()
}

/// The slice of `n` elements at `p`, checked for null (unless `n` is 0) and for a bounded `n`.
///
/// # Safety
/// `p` points to `n` readable elements (the standard's contract for the arrays of get and set).
unsafe fn slice<'a, T>(p: *const T, n: usize, name: &str) -> Result<&'a [T], String> {
    if n == 0 {
        return Ok(&[]);
    }
    if p.is_null() {
        return Err(format!("{name}: null pointer for {n} elements"));
    }
    if n > MAX_VALUE_REFERENCES {
        return Err(format!("nvr: {n}, at most {MAX_VALUE_REFERENCES}"));
    }
    // SAFETY: not null, and `n` readable elements by this function's contract.
    Ok(unsafe { std::slice::from_raw_parts(p, n) })
}

/// As [`slice`], writable.
///
/// # Safety
/// `p` points to `n` writable elements that nothing else accesses during the call.
unsafe fn slice_mut<'a, T>(p: *mut T, n: usize, name: &str) -> Result<&'a mut [T], String> {
    if n == 0 {
        return Ok(&mut []);
    }
    if p.is_null() {
        return Err(format!("{name}: null pointer for {n} elements"));
    }
    if n > MAX_VALUE_REFERENCES {
        return Err(format!("nvr: {n}, at most {MAX_VALUE_REFERENCES}"));
    }
    // SAFETY: not null, and `n` writable elements by this function's contract.
    Ok(unsafe { std::slice::from_raw_parts_mut(p, n) })
}

/// The path of a `file:` URI (`file:///a/b%20c` -> `/a/b c`), or `None` for another scheme.
pub fn uri_to_path(uri: &str) -> Option<PathBuf> {
    let rest = uri
        .strip_prefix("file://")
        .or_else(|| uri.strip_prefix("file:"))?;
    // `file://localhost/path` and `file:///path`.
    let rest = rest.strip_prefix("localhost").unwrap_or(rest);
    let bytes = rest.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%'
            && i + 2 < bytes.len()
            && let Ok(v) = u8::from_str_radix(std::str::from_utf8(&bytes[i + 1..i + 3]).ok()?, 16)
        {
            out.push(v);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    let path = String::from_utf8(out).ok()?;
    Some(PathBuf::from(path))
}

/// `fmi2Instantiate`.
///
/// # Safety
/// The standard's contract: the texts are null or NUL-terminated, `functions` null or a valid
/// `fmi2CallbackFunctions` that outlives the instance.
pub unsafe fn instantiate<M: Model>(
    instance_name: *const c_char,
    fmu_type: c_int,
    guid: *const c_char,
    resource_location: *const c_char,
    functions: *const CallbackFunctions,
    _visible: c_int,
    logging_on: c_int,
) -> *mut c_void {
    let result = catch_unwind(|| {
        // SAFETY: `functions` is null or valid for the instance's life (the contract).
        let callbacks = unsafe { functions.as_ref() };
        // SAFETY: the texts are null or NUL-terminated (the contract).
        let (name, guid, resources) =
            unsafe { (text(instance_name), text(guid), text(resource_location)) };
        let name = CString::new(name.unwrap_or("instance")).unwrap_or_default();
        let resources = resources.and_then(uri_to_path);
        let inst = Instance::<M> {
            // A placeholder model is never built: the checks come first, then `instantiate`.
            model: match M::instantiate(resources.clone()) {
                Ok(model) => model,
                Err(e) => {
                    log_without_instance(callbacks, &name, &e);
                    return std::ptr::null_mut();
                }
            },
            name,
            logger: callbacks.and_then(|f| f.logger),
            environment: callbacks.map_or(std::ptr::null_mut(), |f| f.component_environment),
            resources,
            state: State::Instantiated,
            start_time: 0.0,
            time: 0.0,
            logging_on: logging_on != 0,
            strings: Vec::new(),
        };
        if fmu_type != FMI2_COSIMULATION {
            inst.error(&format!(
                "fmuType: {fmu_type}; this FMU is for co-simulation (fmi2CoSimulation = 1) only"
            ));
            return std::ptr::null_mut();
        }
        if guid != Some(M::INFO.guid) {
            inst.error(&format!(
                "fmuGUID: {guid:?}, this binary is {} with GUID {}",
                M::INFO.identifier,
                M::INFO.guid
            ));
            return std::ptr::null_mut();
        }
        Box::into_raw(Box::new(inst)).cast::<c_void>()
    });
    result.unwrap_or(std::ptr::null_mut())
}

fn log_without_instance(callbacks: Option<&CallbackFunctions>, name: &CString, message: &str) {
    let Some(logger) = callbacks.and_then(|f| f.logger) else {
        return;
    };
    let message = CString::new(message.replace('\0', " ")).unwrap_or_default();
    // SAFETY: as in `Instance::log`: the importer's logger with a "%s" format and one text.
    unsafe {
        logger(
            callbacks.map_or(std::ptr::null_mut(), |f| f.component_environment),
            name.as_ptr(),
            FMI2_ERROR,
            c"logStatusError".as_ptr(),
            c"%s".as_ptr(),
            message.as_ptr(),
        );
    }
}

/// `fmi2FreeInstance`.
///
/// # Safety
/// `c` is null or an instance of `M` not yet freed; it is not used after.
pub unsafe fn free_instance<M: Model>(c: *mut c_void) {
    if c.is_null() {
        return;
    }
    let _ = catch_unwind(|| {
        // SAFETY: `c` came from `Box::into_raw` in `instantiate` and is freed once.
        drop(unsafe { Box::from_raw(c.cast::<Instance<M>>()) });
    });
}

/// `fmi2SetDebugLogging`: turns the logging of non-errors on or off (categories are not
/// filtered).
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`).
pub unsafe fn set_debug_logging<M: Model>(c: *mut c_void, logging_on: c_int) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            inst.logging_on = logging_on != 0;
            FMI2_OK
        })
    }
}

/// `fmi2SetupExperiment`: the start time (tolerance and stop time are not used).
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`).
pub unsafe fn setup_experiment<M: Model>(c: *mut c_void, start_time: f64) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            if inst.state != State::Instantiated {
                return inst.error(&format!(
                    "fmi2SetupExperiment: the instance is {:?}, not Instantiated",
                    inst.state
                ));
            }
            if !start_time.is_finite() {
                return inst.error(&format!("startTime: {start_time} is not finite"));
            }
            inst.start_time = start_time;
            inst.time = start_time;
            FMI2_OK
        })
    }
}

/// `fmi2EnterInitializationMode`.
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`).
pub unsafe fn enter_initialization_mode<M: Model>(c: *mut c_void) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            if inst.state != State::Instantiated {
                return inst.error(&format!(
                    "fmi2EnterInitializationMode: the instance is {:?}, not Instantiated",
                    inst.state
                ));
            }
            inst.state = State::Initialization;
            FMI2_OK
        })
    }
}

/// `fmi2ExitInitializationMode`: the model is built from its parameters; a parameter it
/// cannot use is `fmi2Error` with the reason logged.
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`).
pub unsafe fn exit_initialization_mode<M: Model>(c: *mut c_void) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            if inst.state != State::Initialization {
                return inst.error(&format!(
                    "fmi2ExitInitializationMode: the instance is {:?}, not in initialization mode",
                    inst.state
                ));
            }
            match inst.model.exit_initialization(inst.start_time) {
                Ok(()) => {
                    inst.state = State::StepComplete;
                    FMI2_OK
                }
                Err(e) => {
                    inst.state = State::Error;
                    inst.error(&e)
                }
            }
        })
    }
}

/// `fmi2Terminate`.
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`).
pub unsafe fn terminate<M: Model>(c: *mut c_void) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            inst.state = State::Terminated;
            FMI2_OK
        })
    }
}

/// `fmi2Reset`: the model again as `fmi2Instantiate` made it.
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`).
pub unsafe fn reset<M: Model>(c: *mut c_void) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| match M::instantiate(inst.resources.clone()) {
            Ok(model) => {
                inst.model = model;
                inst.state = State::Instantiated;
                inst.time = 0.0;
                inst.start_time = 0.0;
                FMI2_OK
            }
            Err(e) => {
                inst.state = State::Error;
                inst.error(&e)
            }
        })
    }
}

/// `fmi2GetReal`.
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`); `vr` and `value` point to `nvr` elements.
pub unsafe fn get_real<M: Model>(
    c: *mut c_void,
    vr: *const c_uint,
    nvr: usize,
    value: *mut f64,
) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            let (vrs, out) = match (slice(vr, nvr, "vr"), slice_mut(value, nvr, "value")) {
                (Ok(a), Ok(b)) => (a, b),
                (Err(e), _) | (_, Err(e)) => return inst.error(&format!("fmi2GetReal: {e}")),
            };
            for (r, o) in vrs.iter().zip(out.iter_mut()) {
                if let Err(e) = inst.spec(*r, VarType::Real) {
                    return inst.error(&format!("fmi2GetReal: {e}"));
                }
                *o = inst.model.get_real(*r);
            }
            FMI2_OK
        })
    }
}

/// `fmi2SetReal`.
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`); `vr` and `value` point to `nvr` elements.
pub unsafe fn set_real<M: Model>(
    c: *mut c_void,
    vr: *const c_uint,
    nvr: usize,
    value: *const f64,
) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            let (vrs, vals) = match (slice(vr, nvr, "vr"), slice(value, nvr, "value")) {
                (Ok(a), Ok(b)) => (a, b),
                (Err(e), _) | (_, Err(e)) => return inst.error(&format!("fmi2SetReal: {e}")),
            };
            for (r, v) in vrs.iter().zip(vals) {
                let checked = inst
                    .spec(*r, VarType::Real)
                    .and_then(|s| inst.settable(s).map(|()| s));
                if let Err(e) = checked.and_then(|_| inst.model.set_real(*r, *v)) {
                    return inst.error(&format!("fmi2SetReal: {e}"));
                }
            }
            FMI2_OK
        })
    }
}

/// `fmi2GetBoolean`.
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`); `vr` and `value` point to `nvr` elements.
pub unsafe fn get_boolean<M: Model>(
    c: *mut c_void,
    vr: *const c_uint,
    nvr: usize,
    value: *mut c_int,
) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            let (vrs, out) = match (slice(vr, nvr, "vr"), slice_mut(value, nvr, "value")) {
                (Ok(a), Ok(b)) => (a, b),
                (Err(e), _) | (_, Err(e)) => return inst.error(&format!("fmi2GetBoolean: {e}")),
            };
            for (r, o) in vrs.iter().zip(out.iter_mut()) {
                if let Err(e) = inst.spec(*r, VarType::Boolean) {
                    return inst.error(&format!("fmi2GetBoolean: {e}"));
                }
                *o = c_int::from(inst.model.get_boolean(*r));
            }
            FMI2_OK
        })
    }
}

/// `fmi2SetBoolean`.
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`); `vr` and `value` point to `nvr` elements.
pub unsafe fn set_boolean<M: Model>(
    c: *mut c_void,
    vr: *const c_uint,
    nvr: usize,
    value: *const c_int,
) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            let (vrs, vals) = match (slice(vr, nvr, "vr"), slice(value, nvr, "value")) {
                (Ok(a), Ok(b)) => (a, b),
                (Err(e), _) | (_, Err(e)) => return inst.error(&format!("fmi2SetBoolean: {e}")),
            };
            for (r, v) in vrs.iter().zip(vals) {
                let checked = inst
                    .spec(*r, VarType::Boolean)
                    .and_then(|s| inst.settable(s).map(|()| s));
                if let Err(e) = checked.and_then(|_| inst.model.set_boolean(*r, *v != 0)) {
                    return inst.error(&format!("fmi2SetBoolean: {e}"));
                }
            }
            FMI2_OK
        })
    }
}

/// `fmi2GetString`: the texts stay valid until the next call on the instance.
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`); `vr` and `value` point to `nvr` elements.
pub unsafe fn get_string<M: Model>(
    c: *mut c_void,
    vr: *const c_uint,
    nvr: usize,
    value: *mut *const c_char,
) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            let (vrs, out) = match (slice(vr, nvr, "vr"), slice_mut(value, nvr, "value")) {
                (Ok(a), Ok(b)) => (a, b),
                (Err(e), _) | (_, Err(e)) => return inst.error(&format!("fmi2GetString: {e}")),
            };
            inst.strings.clear();
            for r in vrs {
                if let Err(e) = inst.spec(*r, VarType::String) {
                    return inst.error(&format!("fmi2GetString: {e}"));
                }
                let s = CString::new(inst.model.get_string(*r)).unwrap_or_default();
                inst.strings.push(s);
            }
            for (o, s) in out.iter_mut().zip(&inst.strings) {
                *o = s.as_ptr();
            }
            FMI2_OK
        })
    }
}

/// `fmi2SetString`.
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`); `vr` and `value` point to `nvr` elements, each text NUL-terminated.
pub unsafe fn set_string<M: Model>(
    c: *mut c_void,
    vr: *const c_uint,
    nvr: usize,
    value: *const *const c_char,
) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            let (vrs, vals) = match (slice(vr, nvr, "vr"), slice(value, nvr, "value")) {
                (Ok(a), Ok(b)) => (a, b),
                (Err(e), _) | (_, Err(e)) => return inst.error(&format!("fmi2SetString: {e}")),
            };
            for (r, v) in vrs.iter().zip(vals) {
                // Inside the function's unsafe block: each text is null or NUL-terminated (the
                // contract).
                let Some(s) = text(*v) else {
                    return inst.error(&format!(
                        "fmi2SetString: value reference {r}: null or not UTF-8"
                    ));
                };
                let checked = inst
                    .spec(*r, VarType::String)
                    .and_then(|spec| inst.settable(spec).map(|()| spec));
                if let Err(e) = checked.and_then(|_| inst.model.set_string(*r, s)) {
                    return inst.error(&format!("fmi2SetString: {e}"));
                }
            }
            FMI2_OK
        })
    }
}

/// `fmi2GetInteger` and `fmi2SetInteger`: the FMUs have no Integer variable, so any value
/// reference is refused (and none, `nvr` = 0, is fine).
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`).
pub unsafe fn no_integers<M: Model>(c: *mut c_void, nvr: usize, what: &str) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            if nvr == 0 {
                FMI2_OK
            } else {
                inst.error(&format!("{what}: this FMU has no Integer variables"))
            }
        })
    }
}

/// A function of the interface this FMU does not offer (its capability flag is false):
/// `fmi2Error` with the function named.
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`).
pub unsafe fn unsupported<M: Model>(c: *mut c_void, what: &str) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            inst.error(&format!("{what} is not supported by this FMU"))
        })
    }
}

/// `fmi2DoStep`: a step must start where the last ended (within 1e-9 of the step) and be
/// positive and finite; a refused step puts the instance in the error state.
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`).
pub unsafe fn do_step<M: Model>(c: *mut c_void, t: f64, h: f64) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            if inst.state != State::StepComplete {
                return inst.error(&format!(
                    "fmi2DoStep: the instance is {:?}, not initialised",
                    inst.state
                ));
            }
            if !(h.is_finite() && h > 0.0 && t.is_finite()) {
                return inst.error(&format!(
                    "fmi2DoStep: currentCommunicationPoint {t}, communicationStepSize {h}: a finite time and a positive step"
                ));
            }
            if (t - inst.time).abs() > 1e-9 * h.max(1.0) {
                return inst.error(&format!(
                    "fmi2DoStep: currentCommunicationPoint {t} is not the time of the last step's end {}",
                    inst.time
                ));
            }
            match inst.model.do_step(t, h) {
                Ok(()) => {
                    inst.time = t + h;
                    FMI2_OK
                }
                Err(e) => {
                    inst.state = State::Error;
                    inst.error(&e)
                }
            }
        })
    }
}

/// `fmi2GetStatus`, `fmi2GetRealStatus`, `fmi2GetBooleanStatus`: `fmi2LastSuccessfulTime`
/// (kind 2) is the time of the last step's end; `fmi2Terminated` (kind 3) is false; the rest are
/// `fmi2Discard` (the FMU never returns `fmi2Pending`).
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`); `value` points to one writable element.
pub unsafe fn real_status<M: Model>(c: *mut c_void, kind: c_int, value: *mut f64) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            if value.is_null() {
                return inst.error("fmi2GetRealStatus: value: null pointer");
            }
            if kind != 2 {
                return FMI2_DISCARD;
            }
            // Inside the function's unsafe block: not null and one writable f64 (the contract).
            value.write(inst.time);
            FMI2_OK
        })
    }
}

/// `fmi2GetBooleanStatus` (see [`real_status`]).
///
/// # Safety
/// As [`real_status`].
pub unsafe fn boolean_status<M: Model>(c: *mut c_void, kind: c_int, value: *mut c_int) -> c_int {
    // SAFETY: forwarded contract.
    unsafe {
        guarded::<M>(c, |inst| {
            if value.is_null() {
                return inst.error("fmi2GetBooleanStatus: value: null pointer");
            }
            if kind != 3 {
                return FMI2_DISCARD;
            }
            // Inside the function's unsafe block: not null and one writable int (the contract).
            value.write(0);
            FMI2_OK
        })
    }
}

/// `fmi2GetStatus`, `fmi2GetIntegerStatus`, `fmi2GetStringStatus`: nothing to report
/// (`fmi2Discard`; the FMU never returns `fmi2Pending`).
///
/// # Safety
/// `c` is null or a live instance of `M` (the standard's contract for `fmi2Component`).
pub unsafe fn other_status<M: Model>(c: *mut c_void) -> c_int {
    // SAFETY: forwarded contract.
    unsafe { guarded::<M>(c, |_| FMI2_DISCARD) }
}
