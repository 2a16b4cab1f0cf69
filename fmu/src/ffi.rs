//! The FMI 2.0 C types (`fmi2TypesPlatform.h`, `fmi2FunctionTypes.h`) as Rust declarations.
//!
//! Only plain data and function-pointer types live here; the functions themselves are in
//! [`crate::glue`] and are exported by [`crate::export_fmi2!`].
#![allow(non_camel_case_types, non_upper_case_globals, non_snake_case)]

use std::os::raw::{c_char, c_int, c_uint, c_void};

/// Opaque instance handle returned by `fmi2Instantiate`.
pub type fmi2Component = *mut c_void;
/// Importer's pointer handed back to its callbacks.
pub type fmi2ComponentEnvironment = *mut c_void;
/// Opaque saved FMU state.
pub type fmi2FMUstate = *mut c_void;
/// Value reference of a scalar variable.
pub type fmi2ValueReference = c_uint;
/// Real value.
pub type fmi2Real = f64;
/// Integer value.
pub type fmi2Integer = c_int;
/// Boolean value (0 false, otherwise true).
pub type fmi2Boolean = c_int;
/// Character.
pub type fmi2Char = c_char;
/// Zero-terminated string.
pub type fmi2String = *const fmi2Char;
/// Byte of a serialised state.
pub type fmi2Byte = c_char;

/// `fmi2True`.
pub const fmi2True: fmi2Boolean = 1;
/// `fmi2False`.
pub const fmi2False: fmi2Boolean = 0;

/// `fmi2Status` as passed over the C ABI.
pub type fmi2Status = c_int;
/// All well.
pub const fmi2OK: fmi2Status = 0;
/// Something is not right, but computation can continue.
pub const fmi2Warning: fmi2Status = 1;
/// The call was not carried out (e.g. a status is not available).
pub const fmi2Discard: fmi2Status = 2;
/// The call failed; the instance is unchanged unless documented otherwise.
pub const fmi2Error: fmi2Status = 3;
/// The instance is corrupted; only `fmi2FreeInstance` may follow.
pub const fmi2Fatal: fmi2Status = 4;
/// An asynchronous step is still running (never returned here).
pub const fmi2Pending: fmi2Status = 5;

/// `fmi2Type` argument of `fmi2Instantiate`.
pub type fmi2Type = c_int;
/// Model Exchange (not supported by these FMUs).
pub const fmi2ModelExchange: fmi2Type = 0;
/// Co-Simulation.
pub const fmi2CoSimulation: fmi2Type = 1;

/// `fmi2StatusKind` argument of the `fmi2Get*Status` functions.
pub type fmi2StatusKind = c_int;
/// Status of an asynchronous `fmi2DoStep`.
pub const fmi2DoStepStatus: fmi2StatusKind = 0;
/// Description of a pending step.
pub const fmi2PendingStatus: fmi2StatusKind = 1;
/// Time of the last successful step (s).
pub const fmi2LastSuccessfulTime: fmi2StatusKind = 2;
/// Whether the slave wants to end the simulation.
pub const fmi2Terminated: fmi2StatusKind = 3;

/// `fmi2CallbackLogger`: called with a printf format (always `"%s"` here) and the message.
pub type fmi2CallbackLogger = Option<
    unsafe extern "C" fn(
        fmi2ComponentEnvironment,
        fmi2String,
        fmi2Status,
        fmi2String,
        fmi2String,
        ...
    ),
>;
/// `fmi2CallbackAllocateMemory` (not used by these FMUs: `canNotUseMemoryManagementFunctions`).
pub type fmi2CallbackAllocateMemory = Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>;
/// `fmi2CallbackFreeMemory` (not used).
pub type fmi2CallbackFreeMemory = Option<unsafe extern "C" fn(*mut c_void)>;
/// `fmi2StepFinished` for asynchronous steps (not used).
pub type fmi2StepFinished = Option<unsafe extern "C" fn(fmi2ComponentEnvironment, fmi2Status)>;

/// `fmi2CallbackFunctions`, passed to `fmi2Instantiate`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct fmi2CallbackFunctions {
    /// Logger; required.
    pub logger: fmi2CallbackLogger,
    /// Allocator; ignored.
    pub allocateMemory: fmi2CallbackAllocateMemory,
    /// Deallocator; ignored.
    pub freeMemory: fmi2CallbackFreeMemory,
    /// Asynchronous step callback; ignored.
    pub stepFinished: fmi2StepFinished,
    /// Handed back to `logger` as its first argument.
    pub componentEnvironment: fmi2ComponentEnvironment,
}
