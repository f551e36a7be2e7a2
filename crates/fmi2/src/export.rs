//! [`crate::export_fmi2!`]: every `fmi2*` function of the FMI 2.0 co-simulation interface
//! under its C name, each an `extern "C"` symbol of the FMU's cdylib that forwards to its
//! generic body in [`crate::abi`] for the FMU's model type.

/// Writes every `fmi2*` function of the FMI 2.0 co-simulation interface as an exported
/// `extern "C"` symbol for the [`Model`](crate::Model) type `$model` (invoke it once, in the FMU's cdylib).
#[macro_export]
macro_rules! export_fmi2 {
    ($model:ty) => {
        mod fmi2_exports {
            #![allow(non_snake_case, missing_docs, clippy::missing_safety_doc)]
            use super::*;
            use std::ffi::{c_char, c_int, c_uint, c_void};
            use $crate::abi;
            type M = $model;

            #[unsafe(no_mangle)]
            pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
                c"default".as_ptr()
            }
            #[unsafe(no_mangle)]
            pub extern "C" fn fmi2GetVersion() -> *const c_char {
                c"2.0".as_ptr()
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetDebugLogging(
                c: *mut c_void,
                on: c_int,
                _n: usize,
                _categories: *const *const c_char,
            ) -> c_int {
                // SAFETY: the importer keeps the standard's contract for this call.
                unsafe { abi::set_debug_logging::<M>(c, on) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2Instantiate(
                name: *const c_char,
                fmu_type: c_int,
                guid: *const c_char,
                resources: *const c_char,
                functions: *const abi::CallbackFunctions,
                visible: c_int,
                logging: c_int,
            ) -> *mut c_void {
                // SAFETY: as above.
                unsafe {
                    abi::instantiate::<M>(
                        name, fmu_type, guid, resources, functions, visible, logging,
                    )
                }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2FreeInstance(c: *mut c_void) {
                // SAFETY: as above.
                unsafe { abi::free_instance::<M>(c) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetupExperiment(
                c: *mut c_void,
                _tol_defined: c_int,
                _tol: f64,
                start: f64,
                _stop_defined: c_int,
                _stop: f64,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::setup_experiment::<M>(c, start) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2EnterInitializationMode(c: *mut c_void) -> c_int {
                // SAFETY: as above.
                unsafe { abi::enter_initialization_mode::<M>(c) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2ExitInitializationMode(c: *mut c_void) -> c_int {
                // SAFETY: as above.
                unsafe { abi::exit_initialization_mode::<M>(c) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2Terminate(c: *mut c_void) -> c_int {
                // SAFETY: as above.
                unsafe { abi::terminate::<M>(c) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2Reset(c: *mut c_void) -> c_int {
                // SAFETY: as above.
                unsafe { abi::reset::<M>(c) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetReal(
                c: *mut c_void,
                vr: *const c_uint,
                nvr: usize,
                value: *mut f64,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::get_real::<M>(c, vr, nvr, value) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetInteger(
                c: *mut c_void,
                _vr: *const c_uint,
                nvr: usize,
                _value: *mut c_int,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::no_integers::<M>(c, nvr, "fmi2GetInteger") }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetBoolean(
                c: *mut c_void,
                vr: *const c_uint,
                nvr: usize,
                value: *mut c_int,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::get_boolean::<M>(c, vr, nvr, value) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetString(
                c: *mut c_void,
                vr: *const c_uint,
                nvr: usize,
                value: *mut *const c_char,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::get_string::<M>(c, vr, nvr, value) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetReal(
                c: *mut c_void,
                vr: *const c_uint,
                nvr: usize,
                value: *const f64,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::set_real::<M>(c, vr, nvr, value) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetInteger(
                c: *mut c_void,
                _vr: *const c_uint,
                nvr: usize,
                _value: *const c_int,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::no_integers::<M>(c, nvr, "fmi2SetInteger") }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetBoolean(
                c: *mut c_void,
                vr: *const c_uint,
                nvr: usize,
                value: *const c_int,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::set_boolean::<M>(c, vr, nvr, value) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetString(
                c: *mut c_void,
                vr: *const c_uint,
                nvr: usize,
                value: *const *const c_char,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::set_string::<M>(c, vr, nvr, value) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetFMUstate(
                c: *mut c_void,
                _state: *mut *mut c_void,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::unsupported::<M>(c, "fmi2GetFMUstate") }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetFMUstate(c: *mut c_void, _state: *mut c_void) -> c_int {
                // SAFETY: as above.
                unsafe { abi::unsupported::<M>(c, "fmi2SetFMUstate") }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2FreeFMUstate(
                c: *mut c_void,
                _state: *mut *mut c_void,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::unsupported::<M>(c, "fmi2FreeFMUstate") }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
                c: *mut c_void,
                _state: *mut c_void,
                _size: *mut usize,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::unsupported::<M>(c, "fmi2SerializedFMUstateSize") }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SerializeFMUstate(
                c: *mut c_void,
                _state: *mut c_void,
                _bytes: *mut c_char,
                _size: usize,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::unsupported::<M>(c, "fmi2SerializeFMUstate") }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
                c: *mut c_void,
                _bytes: *const c_char,
                _size: usize,
                _state: *mut *mut c_void,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::unsupported::<M>(c, "fmi2DeSerializeFMUstate") }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
                c: *mut c_void,
                _u: *const c_uint,
                _nu: usize,
                _z: *const c_uint,
                _nz: usize,
                _dv: *const f64,
                _dz: *mut f64,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::unsupported::<M>(c, "fmi2GetDirectionalDerivative") }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
                c: *mut c_void,
                _vr: *const c_uint,
                _nvr: usize,
                _order: *const c_int,
                _value: *const f64,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::unsupported::<M>(c, "fmi2SetRealInputDerivatives") }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
                c: *mut c_void,
                _vr: *const c_uint,
                _nvr: usize,
                _order: *const c_int,
                _value: *mut f64,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::unsupported::<M>(c, "fmi2GetRealOutputDerivatives") }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2DoStep(
                c: *mut c_void,
                t: f64,
                h: f64,
                _no_prior: c_int,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::do_step::<M>(c, t, h) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2CancelStep(c: *mut c_void) -> c_int {
                // SAFETY: as above.
                unsafe { abi::unsupported::<M>(c, "fmi2CancelStep") }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetStatus(
                c: *mut c_void,
                _kind: c_int,
                _value: *mut c_int,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::other_status::<M>(c) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetRealStatus(
                c: *mut c_void,
                kind: c_int,
                value: *mut f64,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::real_status::<M>(c, kind, value) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetIntegerStatus(
                c: *mut c_void,
                _kind: c_int,
                _value: *mut c_int,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::other_status::<M>(c) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetBooleanStatus(
                c: *mut c_void,
                kind: c_int,
                value: *mut c_int,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::boolean_status::<M>(c, kind, value) }
            }
            #[unsafe(no_mangle)]
            pub unsafe extern "C" fn fmi2GetStringStatus(
                c: *mut c_void,
                _kind: c_int,
                _value: *mut *const c_char,
            ) -> c_int {
                // SAFETY: as above.
                unsafe { abi::other_status::<M>(c) }
            }
        }
    };
}
