//! A run through the C API as C calls it allocates nothing per step: 55 steps with the
//! command, a lost sample, the emergency stop, the report and an event's text (alone in its test
//! binary, so that no other test's allocations are counted); then the emergency stop's latch and
//! release.

mod common;

use std::alloc::System;
use std::ffi::c_char;

use arm_control_ffi::api::*;
use arm_control_ffi::types::*;
use common::{embed_settings, machine, measurement, new, step, texts};
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

#[test]
fn a_run_through_the_api_allocates_nothing_per_step_and_stops_on_the_operator() {
    let (status, ctrl, message) = new(&texts(&embed_settings()));
    assert_eq!(status, HacStatus::HacOk, "{message}");
    let info = machine(ctrl);
    assert_eq!(info.control_interval_s, 0.02);
    assert_eq!(info.unified, 0);
    let mut m = measurement(info.home_lengths);
    // SAFETY: a live handle and one measurement.
    let status = unsafe { hac_controller_reset(ctrl, &m, size_of::<HacMeasurement>()) };
    assert_eq!(status, HacStatus::HacOk);
    // Warm-up steps (a solver's first solve may size its workspace), then counted steps: with
    // the command, a lost sample, the emergency stop and its release, the report and an event.
    for k in 0..5 {
        step(ctrl, f64::from(k) * 0.02, &m, [0.1, 0.0, 0.0]);
    }
    let mut report = std::mem::MaybeUninit::<HacReport>::uninit();
    let mut text = [0 as c_char; 128];
    let region = Region::new(GLOBAL);
    let mut moved = 0.0f64;
    for k in 5..60 {
        let t = f64::from(k) * 0.02;
        m.lengths[2] = if k == 20 {
            f64::NAN
        } else {
            info.home_lengths[2]
        };
        let valves = step(ctrl, t, &m, [0.1, 0.0, 0.0]);
        moved = moved.max(valves.iter().map(|u| u.abs()).fold(0.0, f64::max));
        // SAFETY: a live handle and room for one report.
        let status =
            unsafe { hac_controller_report(ctrl, report.as_mut_ptr(), size_of::<HacReport>()) };
        assert_eq!(status, HacStatus::HacOk);
        // SAFETY: written by the call that returned HAC_OK.
        let r = unsafe { report.assume_init_ref() };
        if r.event_count > 0 {
            // SAFETY: a live handle and a buffer of its length.
            let status = unsafe { hac_controller_event(ctrl, 0, text.as_mut_ptr(), text.len()) };
            assert_eq!(status, HacStatus::HacOk);
        }
        if k == 40 {
            // SAFETY: a live handle.
            let value = unsafe { hac_controller_operator_stop(ctrl) };
            assert_eq!(value, HacStatus::HacOk);
        }
    }
    let stats = region.change();
    assert_eq!(
        (stats.allocations, stats.reallocations),
        (0, 0),
        "the steps allocated: {stats:?}"
    );
    assert!(
        moved > 1e-5,
        "the controller commanded flow before the stop"
    );
    // The emergency stop holds the valves at zero and stays latched until released with the
    // joystick neutral.
    let valves = step(ctrl, 1.2, &m, [0.0; 3]);
    assert_eq!(valves, [0.0; 4]);
    let mut latched = 0u8;
    // SAFETY: a live handle and one byte.
    unsafe { hac_controller_operator_stop_latched(ctrl, &raw mut latched) };
    assert_eq!(latched, 1);
    let mut released = 0u8;
    let pushed = [0.1, 0.0, 0.0];
    // SAFETY: a live handle, 3 doubles, one byte.
    unsafe { hac_controller_release_operator_stop(ctrl, pushed.as_ptr(), 3, &raw mut released) };
    assert_eq!(released, 0, "a release with the stick pushed is refused");
    let neutral = [0.0; 3];
    // SAFETY: as above.
    unsafe { hac_controller_release_operator_stop(ctrl, neutral.as_ptr(), 3, &raw mut released) };
    assert_eq!(released, 1);
    // SAFETY: the handle is freed once and not used after.
    unsafe { hac_controller_free(ctrl) };
}
