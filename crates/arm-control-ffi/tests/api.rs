//! The C functions called as C calls them: every argument check (null pointers, wrong sizes
//! and lengths, not UTF-8, a step before the reset) and the settings errors, each a status code
//! with a message naming the argument or the field; the unified MPC through the same API.

mod common;

use std::ffi::{CStr, c_char};
use std::ptr::{null, null_mut};

use arm_control_ffi::api::*;
use arm_control_ffi::types::*;
use common::{embed_settings, last_error, machine, measurement, new, step, texts};

#[test]
fn every_bad_argument_is_a_status_with_its_name() {
    let (status, ctrl, message) = new(&texts(&embed_settings()));
    assert_eq!(status, HacStatus::HacOk, "{message}");
    let m = measurement(machine(ctrl).home_lengths);
    let mut valves = [0.0; 4];
    let command = [0.0; 3];
    // A step before the reset.
    // SAFETY: live memory of the lengths given.
    let status = unsafe {
        hac_controller_step(
            ctrl,
            0.0,
            &m,
            size_of::<HacMeasurement>(),
            command.as_ptr(),
            3,
            valves.as_mut_ptr(),
            4,
        )
    };
    assert_eq!(status, HacStatus::HacNotStarted);
    assert!(
        last_error(ctrl).contains("not been reset"),
        "{}",
        last_error(ctrl)
    );
    // A reset at a NaN length names it.
    let mut nan = m;
    nan.lengths[1] = f64::NAN;
    // SAFETY: a live handle and one measurement.
    let status = unsafe { hac_controller_reset(ctrl, &nan, size_of::<HacMeasurement>()) };
    assert_eq!(status, HacStatus::HacResetFailed);
    assert!(
        last_error(ctrl).contains("lengths[1]"),
        "{}",
        last_error(ctrl)
    );
    // SAFETY: as above.
    let value = unsafe { hac_controller_reset(ctrl, &m, size_of::<HacMeasurement>()) };
    assert_eq!(value, HacStatus::HacOk);
    let cases: [(&str, HacStatus, &str); 7] = [
        (
            "null measurement",
            HacStatus::HacNullPointer,
            "measurement: null pointer",
        ),
        (
            "short measurement",
            HacStatus::HacInvalidArgument,
            "measurement_size: 8 bytes",
        ),
        (
            "null command",
            HacStatus::HacNullPointer,
            "command: null pointer",
        ),
        (
            "short command",
            HacStatus::HacInvalidArgument,
            "command_len: 2, expected 3",
        ),
        (
            "null valves",
            HacStatus::HacNullPointer,
            "valve_out: null pointer",
        ),
        (
            "short valves",
            HacStatus::HacInvalidArgument,
            "valve_out_len: 3, expected at least 4",
        ),
        (
            "NaN time",
            HacStatus::HacInvalidArgument,
            "t: NaN is not a finite time",
        ),
    ];
    for (case, expected, text) in cases {
        let mp: *const HacMeasurement = if case == "null measurement" {
            null()
        } else {
            &m
        };
        let msize = if case == "short measurement" {
            8
        } else {
            size_of::<HacMeasurement>()
        };
        let cp = if case == "null command" {
            null()
        } else {
            command.as_ptr()
        };
        let clen = if case == "short command" { 2 } else { 3 };
        let vp = if case == "null valves" {
            null_mut()
        } else {
            valves.as_mut_ptr()
        };
        let vlen = if case == "short valves" { 3 } else { 4 };
        let t = if case == "NaN time" { f64::NAN } else { 0.0 };
        valves = [7.0; 4];
        // SAFETY: every non-null pointer points to at least the length given.
        let status = unsafe { hac_controller_step(ctrl, t, mp, msize, cp, clen, vp, vlen) };
        assert_eq!(status, expected, "{case}");
        assert!(
            last_error(ctrl).contains(text),
            "{case}: {}",
            last_error(ctrl)
        );
        assert_eq!(valves, [7.0; 4], "{case}: the output is left unchanged");
    }
    // A null handle.
    // SAFETY: a null handle is checked before use.
    let status = unsafe {
        hac_controller_step(
            null_mut(),
            0.0,
            &m,
            size_of::<HacMeasurement>(),
            command.as_ptr(),
            3,
            valves.as_mut_ptr(),
            4,
        )
    };
    assert_eq!(status, HacStatus::HacNullPointer);
    let mut text = [0 as c_char; 64];
    // SAFETY: as above.
    let status = unsafe { hac_controller_event(ctrl, 99, text.as_mut_ptr(), text.len()) };
    assert_eq!(status, HacStatus::HacInvalidArgument);
    assert!(
        last_error(ctrl).starts_with("index: 99"),
        "{}",
        last_error(ctrl)
    );
    // SAFETY: freed once; null is ignored.
    unsafe {
        hac_controller_free(ctrl);
        hac_controller_free(null_mut());
    }
    // SAFETY: the function takes any int.
    let name = unsafe { CStr::from_ptr(hac_status_name(3)) };
    assert_eq!(name.to_str(), Ok("HAC_INVALID_CONFIG"));
    // SAFETY: as above.
    let name = unsafe { CStr::from_ptr(hac_status_name(-7)) };
    assert_eq!(name.to_str(), Ok("HAC_UNKNOWN"));
}

#[test]
fn bad_texts_are_refused_with_the_field_named() {
    let cases = [
        (
            "(config: (control_interval_s: 0.02, ik: (interval: 0.02), mpc: (pump_flow_limit: -1.0)))",
            "mpc.pump_flow_limit",
        ),
        ("(config: (control_interval_s: 0.02, typo: 1))", "typo"),
        (
            "(config: (control_interval_s: -0.02))",
            "control_interval_s",
        ),
        (
            "(controller: Unified((task_weight: (-1.0, 1.0, 1.0))), config: (control_interval_s: 0.02, ik: (interval: 0.02)))",
            "task_weight",
        ),
        (
            "(config: (control_interval_s: 0.02, ik: (interval: 0.01)))",
            "ik.interval",
        ),
    ];
    for (settings, field) in cases {
        let (status, ctrl, message) = new(&texts(settings));
        assert_eq!(status, HacStatus::HacInvalidConfig, "{settings}: {message}");
        assert!(ctrl.is_null());
        assert!(message.contains(field), "{settings}: {message}");
        assert!(!message.contains('\n'), "one line: {message}");
    }
    let mut t = texts(&embed_settings());
    t.robot = t.robot.replacen("links:", "lnks:", 1);
    let (status, _, message) = new(&t);
    assert_eq!(status, HacStatus::HacInvalidConfig);
    assert!(message.starts_with("robot: "), "{message}");
    let mut t = texts(&embed_settings());
    t.hydraulics = "(fluid: ())".to_owned();
    let (status, _, message) = new(&t);
    assert_eq!(status, HacStatus::HacInvalidConfig);
    assert!(message.contains("hydraulics"), "{message}");
    // Null, empty, not UTF-8, no room for the handle.
    let t = texts(&embed_settings());
    let mut error = [0 as c_char; 128];
    let mut out = null_mut();
    // SAFETY: the null pointer is checked before use; the others point to their lengths.
    let status = unsafe {
        hac_controller_new(
            null(),
            3,
            t.robot.as_ptr().cast(),
            t.robot.len(),
            t.hydraulics.as_ptr().cast(),
            t.hydraulics.len(),
            error.as_mut_ptr(),
            error.len(),
            &raw mut out,
        )
    };
    assert_eq!(status, HacStatus::HacNullPointer);
    // SAFETY: NUL-terminated by the library.
    let value = unsafe { CStr::from_ptr(error.as_ptr()) };
    assert_eq!(value.to_str(), Ok("settings: null pointer"));
    let bad = [0xffu8, 0xfe, b'('];
    // SAFETY: as above.
    let status = unsafe {
        hac_controller_new(
            bad.as_ptr().cast(),
            3,
            t.robot.as_ptr().cast(),
            t.robot.len(),
            t.hydraulics.as_ptr().cast(),
            t.hydraulics.len(),
            error.as_mut_ptr(),
            error.len(),
            &raw mut out,
        )
    };
    assert_eq!(status, HacStatus::HacInvalidArgument);
    // SAFETY: as above.
    let message = unsafe { CStr::from_ptr(error.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    assert!(message.starts_with("settings: not UTF-8"), "{message}");
    // SAFETY: as above.
    let status = unsafe {
        hac_controller_new(
            t.settings.as_ptr().cast(),
            0,
            t.robot.as_ptr().cast(),
            t.robot.len(),
            t.hydraulics.as_ptr().cast(),
            t.hydraulics.len(),
            error.as_mut_ptr(),
            4,
            &raw mut out,
        )
    };
    assert_eq!(status, HacStatus::HacInvalidArgument);
    // A 4-byte error buffer holds 3 bytes and the NUL.
    // SAFETY: as above.
    let value = unsafe { CStr::from_ptr(error.as_ptr()) };
    assert_eq!(value.to_str(), Ok("set"));
    // SAFETY: as above; `out` null is checked.
    let status = unsafe {
        hac_controller_new(
            t.settings.as_ptr().cast(),
            t.settings.len(),
            t.robot.as_ptr().cast(),
            t.robot.len(),
            t.hydraulics.as_ptr().cast(),
            t.hydraulics.len(),
            null_mut(),
            0,
            null_mut(),
        )
    };
    assert_eq!(status, HacStatus::HacNullPointer);
}

#[test]
fn the_unified_controller_is_reachable() {
    let settings = "(controller: Unified((task_weight: (3000.0, 3000.0, 300.0))), config: (control_interval_s: 0.02, ik: (interval: 0.02)))";
    let (status, ctrl, message) = new(&texts(settings));
    assert_eq!(status, HacStatus::HacOk, "{message}");
    let info = machine(ctrl);
    assert_eq!(info.unified, 1);
    let m = measurement(info.home_lengths);
    // SAFETY: a live handle and one measurement.
    let value = unsafe { hac_controller_reset(ctrl, &m, size_of::<HacMeasurement>()) };
    assert_eq!(value, HacStatus::HacOk);
    let valves = step(ctrl, 0.0, &m, [0.1, 0.0, 0.0]);
    assert!(valves.iter().all(|u| u.is_finite()));
    // SAFETY: freed once.
    unsafe { hac_controller_free(ctrl) };
}
