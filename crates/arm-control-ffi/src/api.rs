//! The `extern "C"` functions of `include/arm_control.h`.
//!
//! Every function checks each pointer for null and each length against what it needs before it
//! reads or writes through it, runs its body under `catch_unwind` (a panic becomes
//! `HacPanic`, and the handle is poisoned), and returns a [`HacStatus`]. The raw-pointer
//! conversions are the only unsafe code: each is one small block whose comment states what the
//! caller guarantees (the contract written on the function in the header).

use std::ffi::c_char;
use std::panic::{AssertUnwindSafe, catch_unwind};

use arm_control::{Measurement, OperatorCommand};

use crate::embedded::{EmbeddedController, MAX_TEXT_BYTES, write_c_text, write_event};
use crate::types::{
    HAC_COMMAND_LEN, HAC_CYLINDERS, HacMachineInfo, HacMeasurement, HacReport, HacStatus,
};

/// An opaque controller handle (`hac_controller_new`, `hac_controller_free`).
pub struct HacController {
    inner: EmbeddedController,
    /// Set when a panic was caught inside a call on this handle; its state may be half updated.
    poisoned: bool,
}

impl HacController {
    /// The controller behind the handle (for the controller FMU and the tests).
    pub fn inner(&self) -> &EmbeddedController {
        &self.inner
    }
}

/// A text argument: `len` bytes at `ptr`, UTF-8, at most [`MAX_TEXT_BYTES`]; one trailing NUL is
/// allowed and dropped.
fn text<'a>(name: &str, ptr: *const c_char, len: usize) -> Result<&'a str, (HacStatus, String)> {
    if ptr.is_null() {
        return Err((HacStatus::HacNullPointer, format!("{name}: null pointer")));
    }
    if len == 0 || len > MAX_TEXT_BYTES {
        return Err((
            HacStatus::HacInvalidArgument,
            format!("{name}_len: {len} bytes, expected 1 to {MAX_TEXT_BYTES}"),
        ));
    }
    // SAFETY: `ptr` is not null and, by the function's contract, points to `len` readable bytes
    // that stay unchanged for the duration of the call.
    let bytes = unsafe { std::slice::from_raw_parts(ptr.cast::<u8>(), len) };
    let bytes = bytes.strip_suffix(&[0]).unwrap_or(bytes);
    std::str::from_utf8(bytes).map_err(|e| {
        (
            HacStatus::HacInvalidArgument,
            format!("{name}: not UTF-8 ({e})"),
        )
    })
}

/// The caller's byte buffer `len` bytes at `ptr`, or `None` when null or empty.
fn buffer<'a>(ptr: *mut c_char, len: usize) -> Option<&'a mut [u8]> {
    if ptr.is_null() || len == 0 {
        return None;
    }
    // SAFETY: `ptr` is not null and, by the function's contract, points to `len` writable bytes
    // that nothing else accesses during the call.
    Some(unsafe { std::slice::from_raw_parts_mut(ptr.cast::<u8>(), len) })
}

/// Checks that `ptr` is not null and `len` is `expected` (at least, when `at_least`).
fn check_len<T>(
    ptr: *const T,
    len: usize,
    expected: usize,
    at_least: bool,
) -> Result<(), HacStatus> {
    if ptr.is_null() {
        return Err(HacStatus::HacNullPointer);
    }
    let ok = if at_least {
        len >= expected
    } else {
        len == expected
    };
    if ok {
        Ok(())
    } else {
        Err(HacStatus::HacInvalidArgument)
    }
}

/// Runs `body` on the handle behind `ctrl` under `catch_unwind`: null handle, poisoned handle
/// and panics become status codes.
fn with_handle(
    ctrl: *mut HacController,
    body: impl FnOnce(&mut HacController) -> HacStatus,
) -> HacStatus {
    if ctrl.is_null() {
        return HacStatus::HacNullPointer;
    }
    // SAFETY: `ctrl` is not null and, by the contract of every function taking it, is a handle
    // from `hac_controller_new` not yet freed, used by one thread at a time.
    let handle = unsafe { &mut *ctrl };
    if handle.poisoned {
        return HacStatus::HacPanic;
    }
    match catch_unwind(AssertUnwindSafe(|| body(handle))) {
        Ok(status) => status,
        Err(_) => {
            // SAFETY: as above; the closure that held the borrow has unwound and is gone.
            let handle = unsafe { &mut *ctrl };
            handle.poisoned = true;
            handle.inner.fail(
                HacStatus::HacPanic,
                format_args!("a panic inside the controller was caught; free this handle"),
            )
        }
    }
}

/// Reads the command argument: three finite or non-finite numbers (the supervisor screens them).
fn command_at(ptr: *const f64, len: usize) -> Result<OperatorCommand, (HacStatus, usize)> {
    check_len(ptr, len, HAC_COMMAND_LEN, false).map_err(|status| (status, len))?;
    // SAFETY: `ptr` is not null and, by the contract, points to `len` = 3 readable doubles.
    let v = unsafe { std::slice::from_raw_parts(ptr, HAC_COMMAND_LEN) };
    Ok(OperatorCommand::new([v[0], v[1], v[2]]))
}

/// Reads the measurement argument after checking its pointer and `size`.
fn measurement_at(
    ptr: *const HacMeasurement,
    size: usize,
) -> Result<Measurement, (HacStatus, usize)> {
    if ptr.is_null() {
        return Err((HacStatus::HacNullPointer, size));
    }
    if size != size_of::<HacMeasurement>() {
        return Err((HacStatus::HacInvalidArgument, size));
    }
    // SAFETY: `ptr` is not null, its size matches `HacMeasurement` (the caller's header is this
    // library's) and, by the contract, it points to one readable, initialised `HacMeasurement`;
    // `read_unaligned` needs no alignment.
    let m = unsafe { ptr.read_unaligned() };
    Ok(m.to_measurement())
}

/// Builds a controller from three RON texts: `settings` (the scenario's controller settings:
/// `(controller: Cascade, config: (control_interval_s: 0.02, ...))`), `robot` (the robot
/// description) and `hydraulics` (the hydraulic parameters), each `*_len` bytes of UTF-8 (a
/// trailing NUL allowed, at most 16 MiB). On success `*out` holds the handle; on failure `*out`
/// is null and `error` (`error_len` bytes, may be null) holds a NUL-terminated line naming the
/// text and the field.
///
/// # Safety
/// Each text pointer points to its length in readable bytes; `error` to `error_len` writable
/// bytes (or is null); `out` to one writable pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hac_controller_new(
    settings: *const c_char,
    settings_len: usize,
    robot: *const c_char,
    robot_len: usize,
    hydraulics: *const c_char,
    hydraulics_len: usize,
    error: *mut c_char,
    error_len: usize,
    out: *mut *mut HacController,
) -> HacStatus {
    let result = catch_unwind(AssertUnwindSafe(|| {
        if out.is_null() {
            return Err((HacStatus::HacNullPointer, "out: null pointer".to_owned()));
        }
        // SAFETY: `out` is not null and points to one writable pointer (the contract).
        unsafe { out.write_unaligned(std::ptr::null_mut()) };
        let settings = text("settings", settings, settings_len)?;
        let robot = text("robot", robot, robot_len)?;
        let hydraulics = text("hydraulics", hydraulics, hydraulics_len)?;
        let inner = EmbeddedController::new(settings, robot, hydraulics)
            .map_err(|e| (HacStatus::HacInvalidConfig, e))?;
        let handle = Box::into_raw(Box::new(HacController {
            inner,
            poisoned: false,
        }));
        // SAFETY: as above.
        unsafe { out.write_unaligned(handle) };
        Ok(())
    }));
    let (status, message) = match result {
        Ok(Ok(())) => return HacStatus::HacOk,
        Ok(Err(e)) => e,
        Err(_) => (
            HacStatus::HacPanic,
            "a panic inside the controller was caught".to_owned(),
        ),
    };
    if let Some(buf) = buffer(error, error_len) {
        write_c_text(&message, buf);
    }
    status
}

/// Frees a handle from `hac_controller_new`; null is ignored.
///
/// # Safety
/// `ctrl` is null or a handle from `hac_controller_new` not yet freed; it is not used after.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hac_controller_free(ctrl: *mut HacController) {
    if ctrl.is_null() {
        return;
    }
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: `ctrl` came from `Box::into_raw` in `hac_controller_new` and is freed once.
        drop(unsafe { Box::from_raw(ctrl) });
    }));
}

/// Starts the controller at the measured state (the estimator and the IK at its lengths).
/// `measurement_size` is `sizeof(HacMeasurement)`.
///
/// # Safety
/// `ctrl` is a live handle; `measurement` points to one readable `HacMeasurement`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hac_controller_reset(
    ctrl: *mut HacController,
    measurement: *const HacMeasurement,
    measurement_size: usize,
) -> HacStatus {
    with_handle(ctrl, |h| {
        let m = match measurement_at(measurement, measurement_size) {
            Ok(m) => m,
            Err((status, size)) => return size_error(h, status, "measurement", size),
        };
        match h.inner.reset(&m) {
            Ok(()) => HacStatus::HacOk,
            Err(status) => status,
        }
    })
}

fn size_error(h: &mut HacController, status: HacStatus, name: &str, size: usize) -> HacStatus {
    if status == HacStatus::HacNullPointer {
        h.inner.fail(status, format_args!("{name}: null pointer"))
    } else {
        h.inner.fail(
            status,
            format_args!(
                "{name}_size: {size} bytes, expected sizeof(HacMeasurement) = {}",
                size_of::<HacMeasurement>()
            ),
        )
    }
}

fn len_error(
    h: &mut HacController,
    status: HacStatus,
    name: &str,
    len: usize,
    expected: &str,
) -> HacStatus {
    if status == HacStatus::HacNullPointer {
        h.inner.fail(status, format_args!("{name}: null pointer"))
    } else {
        h.inner.fail(
            status,
            format_args!("{name}_len: {len}, expected {expected}"),
        )
    }
}

/// One control interval at time `t` \[s\]: reads `measurement` (`measurement_size` =
/// `sizeof(HacMeasurement)`) and the operator's `command` (x_dot \[m/s\], z_dot \[m/s\],
/// pitch_dot \[rad/s\]; `command_len` = 3), writes the four valve-flow references \[m^3/s\]
/// to `valve_out` (`valve_len` >= 4). The flows are always finite and admissible (zero during a
/// safe stop); a lost sample (NaN) or a bad command is the supervisor's to handle, not an
/// error. Allocates nothing. On an error status `valve_out` is left unchanged.
///
/// # Safety
/// `ctrl` is a live handle; the pointers point to their lengths in readable (`valve_out`:
/// writable) memory.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hac_controller_step(
    ctrl: *mut HacController,
    t: f64,
    measurement: *const HacMeasurement,
    measurement_size: usize,
    command: *const f64,
    command_len: usize,
    valve_out: *mut f64,
    valve_len: usize,
) -> HacStatus {
    with_handle(ctrl, |h| {
        let m = match measurement_at(measurement, measurement_size) {
            Ok(m) => m,
            Err((status, size)) => return size_error(h, status, "measurement", size),
        };
        let c = match command_at(command, command_len) {
            Ok(c) => c,
            Err((status, len)) => return len_error(h, status, "command", len, "3"),
        };
        if let Err(status) = check_len(valve_out.cast_const(), valve_len, HAC_CYLINDERS, true) {
            return len_error(h, status, "valve_out", valve_len, "at least 4");
        }
        if !t.is_finite() {
            return h.inner.fail(
                HacStatus::HacInvalidArgument,
                format_args!("t: {t} is not a finite time"),
            );
        }
        match h.inner.step(t, &m, &c) {
            Ok(flows) => {
                // SAFETY: `valve_out` is not null and points to `valve_len` >= 4 writable
                // doubles (checked above, and the contract).
                let out = unsafe { std::slice::from_raw_parts_mut(valve_out, HAC_CYLINDERS) };
                out.copy_from_slice(&flows);
                HacStatus::HacOk
            }
            Err(status) => status,
        }
    })
}

/// Copies the last step's report into `out` (`out_size` = `sizeof(HacReport)`).
///
/// # Safety
/// `ctrl` is a live handle; `out` points to one writable `HacReport`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hac_controller_report(
    ctrl: *mut HacController,
    out: *mut HacReport,
    out_size: usize,
) -> HacStatus {
    with_handle(ctrl, |h| {
        if out.is_null() {
            return h
                .inner
                .fail(HacStatus::HacNullPointer, format_args!("out: null pointer"));
        }
        if out_size != size_of::<HacReport>() {
            return h.inner.fail(
                HacStatus::HacInvalidArgument,
                format_args!(
                    "out_size: {out_size} bytes, expected sizeof(HacReport) = {}",
                    size_of::<HacReport>()
                ),
            );
        }
        let report = h.inner.report();
        // SAFETY: `out` is not null, of `HacReport`'s size, and writable (the contract).
        unsafe { out.write_unaligned(report) };
        HacStatus::HacOk
    })
}

/// Writes the last step's event number `index` (0 to `event_count - 1` of the report) as one
/// NUL-terminated line into `text` (`text_len` bytes; cut if it does not fit), e.g.
/// `1.00 s SensorNonFinite (cylinder 3): length sample NaN`.
///
/// # Safety
/// `ctrl` is a live handle; `text` points to `text_len` writable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hac_controller_event(
    ctrl: *mut HacController,
    index: usize,
    text: *mut c_char,
    text_len: usize,
) -> HacStatus {
    with_handle(ctrl, |h| {
        let Some(buf) = buffer(text, text_len) else {
            return len_error(h, HacStatus::HacNullPointer, "text", text_len, "at least 1");
        };
        let count = h.inner.events().len();
        match h.inner.events().get(index) {
            Some(event) => {
                write_event(event, buf);
                HacStatus::HacOk
            }
            None => h.inner.fail(
                HacStatus::HacInvalidArgument,
                format_args!("index: {index}, the last step has {count} events"),
            ),
        }
    })
}

/// Copies what the controller knows of the machine into `out` (`out_size` =
/// `sizeof(HacMachineInfo)`): home and limit lengths, the first-order cylinder models, the
/// control interval, which controller runs.
///
/// # Safety
/// `ctrl` is a live handle; `out` points to one writable `HacMachineInfo`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hac_controller_machine(
    ctrl: *mut HacController,
    out: *mut HacMachineInfo,
    out_size: usize,
) -> HacStatus {
    with_handle(ctrl, |h| {
        if out.is_null() {
            return h
                .inner
                .fail(HacStatus::HacNullPointer, format_args!("out: null pointer"));
        }
        if out_size != size_of::<HacMachineInfo>() {
            return h.inner.fail(
                HacStatus::HacInvalidArgument,
                format_args!(
                    "out_size: {out_size} bytes, expected sizeof(HacMachineInfo) = {}",
                    size_of::<HacMachineInfo>()
                ),
            );
        }
        let info = *h.inner.machine();
        // SAFETY: `out` is not null, of `HacMachineInfo`'s size, and writable (the contract).
        unsafe { out.write_unaligned(info) };
        HacStatus::HacOk
    })
}

/// The operator's emergency stop (ISO 13850): latches a safe stop from the next step on (zero
/// flow, a stop event) until `hac_controller_release_operator_stop`; survives a reset.
///
/// # Safety
/// `ctrl` is a live handle.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hac_controller_operator_stop(ctrl: *mut HacController) -> HacStatus {
    with_handle(ctrl, |h| {
        h.inner.operator_stop();
        HacStatus::HacOk
    })
}

/// Releases the emergency stop; accepted only with a neutral `command` (`command_len` = 3).
/// `*released` is 1 if it was released, 0 if not (the stop stays latched). A release starts
/// nothing: the arm restarts as after any safe stop (sensors plausible, joystick neutral).
///
/// # Safety
/// `ctrl` is a live handle; `command` points to 3 readable doubles, `released` to one
/// writable byte.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hac_controller_release_operator_stop(
    ctrl: *mut HacController,
    command: *const f64,
    command_len: usize,
    released: *mut u8,
) -> HacStatus {
    with_handle(ctrl, |h| {
        let c = match command_at(command, command_len) {
            Ok(c) => c,
            Err((status, len)) => return len_error(h, status, "command", len, "3"),
        };
        if released.is_null() {
            return h.inner.fail(
                HacStatus::HacNullPointer,
                format_args!("released: null pointer"),
            );
        }
        let ok = h.inner.release_operator_stop(&c);
        // SAFETY: `released` is not null and points to one writable byte (the contract).
        unsafe { released.write(u8::from(ok)) };
        HacStatus::HacOk
    })
}

/// `*latched` is 1 while the emergency stop is latched, else 0.
///
/// # Safety
/// `ctrl` is a live handle; `latched` points to one writable byte.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hac_controller_operator_stop_latched(
    ctrl: *mut HacController,
    latched: *mut u8,
) -> HacStatus {
    with_handle(ctrl, |h| {
        if latched.is_null() {
            return h.inner.fail(
                HacStatus::HacNullPointer,
                format_args!("latched: null pointer"),
            );
        }
        let on = h.inner.operator_stop_latched();
        // SAFETY: `latched` is not null and points to one writable byte (the contract).
        unsafe { latched.write(u8::from(on)) };
        HacStatus::HacOk
    })
}

/// Writes the message of the last error on this handle as one NUL-terminated line into `text`
/// (`text_len` bytes; cut if it does not fit; empty if there was none).
///
/// # Safety
/// `ctrl` is a live (or poisoned) handle; `text` points to `text_len` writable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn hac_controller_last_error(
    ctrl: *mut HacController,
    text: *mut c_char,
    text_len: usize,
) -> HacStatus {
    if ctrl.is_null() {
        return HacStatus::HacNullPointer;
    }
    let Some(buf) = buffer(text, text_len) else {
        return HacStatus::HacNullPointer;
    };
    // SAFETY: `ctrl` is not null and a handle from `hac_controller_new` (the contract); reading
    // its message is safe even when it is poisoned (the buffer is always valid UTF-8).
    let handle = unsafe { &*ctrl };
    write_c_text(handle.inner.last_error(), buf);
    HacStatus::HacOk
}

/// The name of a status code (a `HacStatus` value, taken as an int so that any number is safe
/// to pass) as a static NUL-terminated string (`"HAC_OK"`, ...; `"HAC_UNKNOWN"` for others).
#[unsafe(no_mangle)]
pub extern "C" fn hac_status_name(status: i32) -> *const c_char {
    let name: &'static [u8] = match status {
        0 => b"HAC_OK\0",
        1 => b"HAC_NULL_POINTER\0",
        2 => b"HAC_INVALID_ARGUMENT\0",
        3 => b"HAC_INVALID_CONFIG\0",
        4 => b"HAC_NOT_STARTED\0",
        5 => b"HAC_RESET_FAILED\0",
        6 => b"HAC_PANIC\0",
        _ => b"HAC_UNKNOWN\0",
    };
    name.as_ptr().cast()
}
