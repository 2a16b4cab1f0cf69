//! Test support for `ofpid-fmu`: an `fmi2CallbackLogger` with the real variadic C signature.
//!
//! [`ofpid_test_logger`] is written in C (`src/logger.c`): it formats the message with
//! `vsnprintf` and calls the [`Sink`] stored in the [`Env`] that must open the
//! `componentEnvironment` handed to the FMU. So a test can pass a genuine
//! `unsafe extern "C" fn(.., ...)` as logger instead of transmuting a fixed-argument Rust
//! function into the variadic type (undefined behaviour).

use std::os::raw::{c_char, c_int, c_void};

/// Receives one formatted message: `(env, instance name, status, category, format, message)`.
pub type Sink = unsafe extern "C" fn(
    *mut c_void,
    *const c_char,
    c_int,
    *const c_char,
    *const c_char,
    *const c_char,
);

/// The head of a logger environment: put it first in a `#[repr(C)]` struct and pass a
/// pointer to that struct as `componentEnvironment`; the sink gets the same pointer back.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Env {
    /// Called once per message, with the message already formatted.
    pub sink: Sink,
}

extern "C" {
    /// The variadic logger: `logger(env, instanceName, status, category, format, ...)`.
    pub fn ofpid_test_logger(
        env: *mut c_void,
        instance_name: *const c_char,
        status: c_int,
        category: *const c_char,
        format: *const c_char,
        ...
    );
}
