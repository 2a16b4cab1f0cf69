//! [`export_fmi2!`](crate::export_fmi2): the C symbols of one FMU.
//!
//! Invoked once in each FMU's `cdylib` crate (`fmu/controller`, `fmu/arm2`) with the model
//! type. It defines all 34 functions of the FMI 2.0 Co-Simulation API (common and
//! co-simulation functions) as `#[no_mangle] extern "C"` one-line delegations to
//! [`crate::glue`], which does the work inside `catch_unwind`. The cdylib exports nothing else.

/// Exports the FMI 2.0 Co-Simulation C API for the given [`crate::Model`] type.
#[macro_export]
macro_rules! export_fmi2 {
    ($model:ty) => {
        const _: () = {
            use ::std::os::raw::c_char;
            use $crate::ffi::*;
            type M = $model;

            /// See the FMI 2.0 standard.
            #[no_mangle]
            pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
                $crate::glue::get_types_platform()
            }
            /// See the FMI 2.0 standard.
            #[no_mangle]
            pub extern "C" fn fmi2GetVersion() -> *const c_char {
                $crate::glue::get_version()
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetDebugLogging(
                c: fmi2Component,
                on: fmi2Boolean,
                n: usize,
                cats: *const fmi2String,
            ) -> fmi2Status {
                unsafe { $crate::glue::set_debug_logging::<M>(c, on, n, cats) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2Instantiate(
                name: fmi2String,
                ty: fmi2Type,
                guid: fmi2String,
                res: fmi2String,
                cb: *const fmi2CallbackFunctions,
                vis: fmi2Boolean,
                log: fmi2Boolean,
            ) -> fmi2Component {
                unsafe { $crate::glue::instantiate::<M>(name, ty, guid, res, cb, vis, log) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2FreeInstance(c: fmi2Component) {
                unsafe { $crate::glue::free_instance::<M>(c) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetupExperiment(
                c: fmi2Component,
                td: fmi2Boolean,
                tol: fmi2Real,
                t0: fmi2Real,
                sd: fmi2Boolean,
                t1: fmi2Real,
            ) -> fmi2Status {
                unsafe { $crate::glue::setup_experiment::<M>(c, td, tol, t0, sd, t1) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status {
                unsafe { $crate::glue::enter_initialization_mode::<M>(c) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status {
                unsafe { $crate::glue::exit_initialization_mode::<M>(c) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2Terminate(c: fmi2Component) -> fmi2Status {
                unsafe { $crate::glue::terminate::<M>(c) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2Reset(c: fmi2Component) -> fmi2Status {
                unsafe { $crate::glue::reset::<M>(c) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetReal(
                c: fmi2Component,
                vr: *const fmi2ValueReference,
                n: usize,
                v: *mut fmi2Real,
            ) -> fmi2Status {
                unsafe { $crate::glue::get_real::<M>(c, vr, n, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetInteger(
                c: fmi2Component,
                vr: *const fmi2ValueReference,
                n: usize,
                v: *mut fmi2Integer,
            ) -> fmi2Status {
                unsafe { $crate::glue::get_integer::<M>(c, vr, n, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetBoolean(
                c: fmi2Component,
                vr: *const fmi2ValueReference,
                n: usize,
                v: *mut fmi2Boolean,
            ) -> fmi2Status {
                unsafe { $crate::glue::get_boolean::<M>(c, vr, n, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetString(
                c: fmi2Component,
                vr: *const fmi2ValueReference,
                n: usize,
                v: *mut fmi2String,
            ) -> fmi2Status {
                unsafe { $crate::glue::get_string::<M>(c, vr, n, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetReal(
                c: fmi2Component,
                vr: *const fmi2ValueReference,
                n: usize,
                v: *const fmi2Real,
            ) -> fmi2Status {
                unsafe { $crate::glue::set_real::<M>(c, vr, n, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetInteger(
                c: fmi2Component,
                vr: *const fmi2ValueReference,
                n: usize,
                v: *const fmi2Integer,
            ) -> fmi2Status {
                unsafe { $crate::glue::set_integer::<M>(c, vr, n, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetBoolean(
                c: fmi2Component,
                vr: *const fmi2ValueReference,
                n: usize,
                v: *const fmi2Boolean,
            ) -> fmi2Status {
                unsafe { $crate::glue::set_boolean::<M>(c, vr, n, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetString(
                c: fmi2Component,
                vr: *const fmi2ValueReference,
                n: usize,
                v: *const fmi2String,
            ) -> fmi2Status {
                unsafe { $crate::glue::set_string::<M>(c, vr, n, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetFMUstate(
                c: fmi2Component,
                s: *mut fmi2FMUstate,
            ) -> fmi2Status {
                unsafe { $crate::glue::get_fmu_state::<M>(c, s) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetFMUstate(
                c: fmi2Component,
                s: fmi2FMUstate,
            ) -> fmi2Status {
                unsafe { $crate::glue::set_fmu_state::<M>(c, s) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2FreeFMUstate(
                c: fmi2Component,
                s: *mut fmi2FMUstate,
            ) -> fmi2Status {
                unsafe { $crate::glue::free_fmu_state::<M>(c, s) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
                c: fmi2Component,
                s: fmi2FMUstate,
                size: *mut usize,
            ) -> fmi2Status {
                unsafe { $crate::glue::serialized_fmu_state_size::<M>(c, s, size) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SerializeFMUstate(
                c: fmi2Component,
                s: fmi2FMUstate,
                b: *mut fmi2Byte,
                size: usize,
            ) -> fmi2Status {
                unsafe { $crate::glue::serialize_fmu_state::<M>(c, s, b, size) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
                c: fmi2Component,
                b: *const fmi2Byte,
                size: usize,
                s: *mut fmi2FMUstate,
            ) -> fmi2Status {
                unsafe { $crate::glue::deserialize_fmu_state::<M>(c, b, size, s) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
                c: fmi2Component,
                u: *const fmi2ValueReference,
                nu: usize,
                k: *const fmi2ValueReference,
                nk: usize,
                dk: *const fmi2Real,
                du: *mut fmi2Real,
            ) -> fmi2Status {
                unsafe { $crate::glue::get_directional_derivative::<M>(c, u, nu, k, nk, dk, du) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
                c: fmi2Component,
                vr: *const fmi2ValueReference,
                n: usize,
                o: *const fmi2Integer,
                v: *const fmi2Real,
            ) -> fmi2Status {
                unsafe { $crate::glue::set_real_input_derivatives::<M>(c, vr, n, o, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
                c: fmi2Component,
                vr: *const fmi2ValueReference,
                n: usize,
                o: *const fmi2Integer,
                v: *mut fmi2Real,
            ) -> fmi2Status {
                unsafe { $crate::glue::get_real_output_derivatives::<M>(c, vr, n, o, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2DoStep(
                c: fmi2Component,
                t: fmi2Real,
                h: fmi2Real,
                nsp: fmi2Boolean,
            ) -> fmi2Status {
                unsafe { $crate::glue::do_step::<M>(c, t, h, nsp) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2CancelStep(c: fmi2Component) -> fmi2Status {
                unsafe { $crate::glue::cancel_step::<M>(c) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetStatus(
                c: fmi2Component,
                k: fmi2StatusKind,
                v: *mut fmi2Status,
            ) -> fmi2Status {
                unsafe { $crate::glue::get_status::<M>(c, k, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetRealStatus(
                c: fmi2Component,
                k: fmi2StatusKind,
                v: *mut fmi2Real,
            ) -> fmi2Status {
                unsafe { $crate::glue::get_real_status::<M>(c, k, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetIntegerStatus(
                c: fmi2Component,
                k: fmi2StatusKind,
                v: *mut fmi2Integer,
            ) -> fmi2Status {
                unsafe { $crate::glue::get_integer_status::<M>(c, k, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetBooleanStatus(
                c: fmi2Component,
                k: fmi2StatusKind,
                v: *mut fmi2Boolean,
            ) -> fmi2Status {
                unsafe { $crate::glue::get_boolean_status::<M>(c, k, v) }
            }
            /// # Safety
            /// Arguments as in the FMI 2.0 standard.
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetStringStatus(
                c: fmi2Component,
                k: fmi2StatusKind,
                v: *mut fmi2String,
            ) -> fmi2Status {
                unsafe { $crate::glue::get_string_status::<M>(c, k, v) }
            }
        };
    };
}

/// The 34 symbols [`export_fmi2!`](crate::export_fmi2) defines, for tests and packaging checks.
pub const FMI2_CS_FUNCTIONS: [&str; 34] = [
    "fmi2GetTypesPlatform",
    "fmi2GetVersion",
    "fmi2SetDebugLogging",
    "fmi2Instantiate",
    "fmi2FreeInstance",
    "fmi2SetupExperiment",
    "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode",
    "fmi2Terminate",
    "fmi2Reset",
    "fmi2GetReal",
    "fmi2GetInteger",
    "fmi2GetBoolean",
    "fmi2GetString",
    "fmi2SetReal",
    "fmi2SetInteger",
    "fmi2SetBoolean",
    "fmi2SetString",
    "fmi2GetFMUstate",
    "fmi2SetFMUstate",
    "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize",
    "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative",
    "fmi2SetRealInputDerivatives",
    "fmi2GetRealOutputDerivatives",
    "fmi2DoStep",
    "fmi2CancelStep",
    "fmi2GetStatus",
    "fmi2GetRealStatus",
    "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus",
    "fmi2GetStringStatus",
];
