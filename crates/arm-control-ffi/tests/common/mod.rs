//! What the tests of this crate share: the RON texts of the repository's scenarios and the
//! library files cargo built next to the test binary.

#![allow(dead_code)]

use std::ffi::{CStr, c_char};
use std::path::{Path, PathBuf};
use std::ptr::null_mut;

use arm_control_ffi::api::*;
use arm_control_ffi::types::*;

/// The repository's root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A file of the repository as text.
pub fn text(relative: &str) -> String {
    std::fs::read_to_string(root().join(relative)).expect("a repository file")
}

/// The folder of the library artifacts of this build (the test binary is in its `deps/`).
pub fn artifact_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary's path");
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .to_path_buf()
}

/// The built library file `name` (e.g. `libarm_control_ffi.a`): in `deps/` (where a test build
/// leaves it) or the profile's folder, else the newest hashed copy in `deps/`.
pub fn artifact(name: &str) -> PathBuf {
    let dir = artifact_dir();
    for direct in [dir.join("deps").join(name), dir.join(name)] {
        if direct.is_file() {
            return direct;
        }
    }
    let (stem, ext) = name
        .rsplit_once('.')
        .expect("a file name with an extension");
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir.join("deps"))
        .expect("deps/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                n.starts_with(&format!("{stem}-")) && n.ends_with(&format!(".{ext}"))
            })
        })
        .collect();
    found.sort_by_key(|p| std::fs::metadata(p).and_then(|m| m.modified()).ok());
    found
        .pop()
        .unwrap_or_else(|| panic!("{name} was not built next to the test binary"))
}

/// The three RON texts of a controller.
pub struct Texts {
    pub settings: String,
    pub robot: String,
    pub hydraulics: String,
}

pub fn texts(settings: &str) -> Texts {
    Texts {
        settings: settings.to_owned(),
        robot: text("scenarios/robot/dxr.ron"),
        hydraulics: text("scenarios/hydraulics/arm.ron"),
    }
}

pub fn embed_settings() -> String {
    text("crates/arm-control-ffi/examples/embed_settings.ron")
}

/// `hac_controller_new` on the texts: the status, the handle, the error line.
pub fn new(t: &Texts) -> (HacStatus, *mut HacController, String) {
    let mut error = [0 as c_char; 256];
    let mut out = null_mut();
    // SAFETY: every pointer points to its length in live memory.
    let status = unsafe {
        hac_controller_new(
            t.settings.as_ptr().cast(),
            t.settings.len(),
            t.robot.as_ptr().cast(),
            t.robot.len(),
            t.hydraulics.as_ptr().cast(),
            t.hydraulics.len(),
            error.as_mut_ptr(),
            error.len(),
            &raw mut out,
        )
    };
    // SAFETY: the library NUL-terminates the buffer.
    let message = unsafe { CStr::from_ptr(error.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    (status, out, message)
}

pub fn last_error(ctrl: *mut HacController) -> String {
    let mut text = [0 as c_char; 512];
    // SAFETY: a live handle and a buffer of its length.
    let status = unsafe { hac_controller_last_error(ctrl, text.as_mut_ptr(), text.len()) };
    assert_eq!(status, HacStatus::HacOk);
    // SAFETY: NUL-terminated by the library.
    unsafe { CStr::from_ptr(text.as_ptr()) }
        .to_string_lossy()
        .into_owned()
}

pub fn measurement(lengths: [f64; 4]) -> HacMeasurement {
    HacMeasurement {
        lengths,
        cap_pressures: [0.0; 4],
        rod_pressures: [0.0; 4],
        supply_pressure: 0.0,
        load_sense_pressure: 0.0,
        fitted: 0,
    }
}

pub fn machine(ctrl: *mut HacController) -> HacMachineInfo {
    let mut info = std::mem::MaybeUninit::<HacMachineInfo>::uninit();
    // SAFETY: a live handle and room for one HacMachineInfo.
    let status =
        unsafe { hac_controller_machine(ctrl, info.as_mut_ptr(), size_of::<HacMachineInfo>()) };
    assert_eq!(status, HacStatus::HacOk);
    // SAFETY: written by the call that returned HAC_OK.
    unsafe { info.assume_init() }
}

pub fn step(ctrl: *mut HacController, t: f64, m: &HacMeasurement, command: [f64; 3]) -> [f64; 4] {
    let mut valves = [f64::NAN; 4];
    // SAFETY: live memory of the lengths given.
    let status = unsafe {
        hac_controller_step(
            ctrl,
            t,
            m,
            size_of::<HacMeasurement>(),
            command.as_ptr(),
            3,
            valves.as_mut_ptr(),
            4,
        )
    };
    assert_eq!(status, HacStatus::HacOk, "{}", last_error(ctrl));
    valves
}
