//! The FMI 2.0 Co-Simulation API, implemented once for any [`Model`].
//!
//! Each `pub unsafe fn` here is the body of one C function; [`crate::export_fmi2!`] exports
//! them as one-line `extern "C"` delegations. Every body runs inside [`entry`], which
//!
//! 1. refuses a null or foreign instance pointer,
//! 2. checks the call against the [`Function`] row of allowed [`State`]s and logs
//!    "illegal call sequence" otherwise,
//! 3. runs the call under `catch_unwind`: a panic never crosses the C boundary, it is logged
//!    in `logStatusFatal`, the instance becomes [`State::Fatal`], and `fmi2Fatal` is returned,
//! 4. logs the reason of every refusal in `logStatusError` and returns `fmi2Error`.
//!
//! A refused call (bad pointer, unknown value reference, NaN, wrong state, ...) leaves the
//! instance exactly as it was: a batch of `fmi2Set*` is applied to a clone of the model that
//! replaces it only when the whole batch succeeded. Nothing here is global: each instance owns
//! its model, logger and saved states, so any number of instances can live in one process.
//!
//! FMU states are the serialised bytes themselves (see `state.rs`): `"OFPIDFMU" | version u16 |
//! GUID | machine state u8 | time f64 | start time f64 | stop time defined u8 | stop time f64 |
//! model block | FNV-1a 64 checksum of all the bytes before it`, where the model block
//! is every input and parameter of the variable table in value-reference order (Real f64,
//! Integer i32, Boolean u8), then the model's internal state ([`Model::write_internal`]).
use crate::bytes::{Reader, Writer};
use crate::description;
use crate::ffi::*;
use crate::logger::{Category, Logger};
use crate::model::{Model, Phase};
use crate::state_machine::{Function, State};
use crate::variables::{declarations, ApiType, Entry};
use state::SavedState;
use std::ffi::{CStr, CString};
use std::os::raw::c_char;
use std::panic::{catch_unwind, AssertUnwindSafe};

const COOKIE: u64 = 0x4f46_5049_445f_464d; // "OFPID_FM"
const STATE_MAGIC: &[u8; 8] = b"OFPIDFMU";
/// Version tag of the serialised FMU state format.
pub const STATE_FORMAT_VERSION: u16 = 3;

/// Why a call did not succeed, in increasing order of severity (`Ord` follows it, as the
/// FMI status codes do).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub enum Fail {
    /// Not carried out, nothing wrong: `fmi2Discard`, logged in `logStatusWarning`.
    Discard(String),
    /// Refused (bad argument or phase): nothing changed, `fmi2Error`.
    Refused(String),
    /// The computation failed: the instance goes to [`State::Error`], `fmi2Error`.
    Failed(String),
}

type Outcome = Result<(), Fail>;

fn refused<T>(msg: impl Into<String>) -> Result<T, Fail> {
    Err(Fail::Refused(msg.into()))
}

/// One FMU instance: what `fmi2Component` points to.
pub struct Instance<M: Model> {
    cookie: u64,
    logger: Logger,
    guid: String,
    state: State,
    time: f64,
    start_time: f64,
    /// The stop time of `fmi2SetupExperiment`, if defined: no step may end after it.
    stop_time: Option<f64>,
    table: Vec<Entry<M>>,
    model: M,
    saved: Vec<*mut SavedState>,
}

impl<M: Model> std::fmt::Debug for Instance<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Instance")
            .field("name", &self.logger.instance_name())
            .field("state", &self.state)
            .field("time", &self.time)
            .finish_non_exhaustive()
    }
}

/// How far a communication point may be from the end of the previous step (s): `1e-6` of
/// the model's time quantum (`T`, `substep`), but at least 4 rounding units of `t` (so that
/// a master that computes `t = k h` instead of summing `h` is not refused at large `t`).
fn time_tolerance(t: f64, quantum: f64) -> f64 {
    (1e-6 * quantum).max(4.0 * f64::EPSILON * t.abs())
}

impl<M: Model> Instance<M> {
    fn fresh_model(table: &[Entry<M>]) -> Result<M, String> {
        let mut m = M::new();
        for v in table {
            v.apply_start(&mut m)
                .map_err(|e| format!("start value of '{}' refused: {e}", v.name))?;
        }
        Ok(m)
    }

    fn log_error(&self, msg: &str) {
        self.logger.log(fmi2Error, Category::StatusError, msg);
    }

    #[inline]
    fn lookup(
        &self,
        f: Function,
        vr: fmi2ValueReference,
        want: ApiType,
    ) -> Result<&Entry<M>, Fail> {
        let Some(v) = self.table.get(vr as usize) else {
            return refused(format!("{}: unknown value reference {vr}", f.c_name()));
        };
        if v.kind.api() != want {
            return refused(format!(
                "{}: value reference {vr} ('{}') is a {} variable, not {}",
                f.c_name(),
                v.name,
                v.kind.type_name(),
                want.name()
            ));
        }
        Ok(v)
    }
}

/// Runs one API call on instance `c` (see the module docs).
///
/// # Safety
/// `c` must be null or a pointer returned by [`instantiate`] for the same `M` and not freed.
pub unsafe fn entry<M: Model>(
    c: fmi2Component,
    f: Function,
    body: impl FnOnce(&mut Instance<M>) -> Outcome,
) -> fmi2Status {
    let p = c as *mut Instance<M>;
    if p.is_null() {
        return fmi2Error;
    }
    let result = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: per the contract, p points to a live Instance<M>.
        let inst = unsafe { &mut *p };
        if inst.cookie != COOKIE {
            return fmi2Error;
        }
        if inst.logger.enabled(Category::Calls) {
            inst.logger.log(
                fmi2OK,
                Category::Calls,
                &format!("{} (state {})", f.c_name(), inst.state.name()),
            );
        }
        if !f.allowed(inst.state) {
            inst.log_error(&format!(
                "{}: illegal call sequence (instance is in state {})",
                f.c_name(),
                inst.state.name()
            ));
            return fmi2Error;
        }
        match body(inst) {
            Ok(()) => fmi2OK,
            Err(Fail::Refused(msg)) => {
                inst.log_error(&msg);
                fmi2Error
            }
            Err(Fail::Failed(msg)) => {
                inst.state = State::Error;
                inst.log_error(&msg);
                fmi2Error
            }
            Err(Fail::Discard(msg)) => {
                inst.logger.log(fmi2Discard, Category::StatusWarning, &msg);
                fmi2Discard
            }
        }
    }));
    match result {
        Ok(status) => status,
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            let _ = catch_unwind(AssertUnwindSafe(|| {
                // SAFETY: as above; the panicking borrow has ended.
                let inst = unsafe { &mut *p };
                inst.state = State::Fatal;
                inst.logger.log(
                    fmi2Fatal,
                    Category::StatusFatal,
                    &format!(
                        "{}: internal error (panic caught, instance is now unusable): {what}",
                        f.c_name()
                    ),
                );
            }));
            fmi2Fatal
        }
    }
}

fn guard<T>(fallback: T, body: impl FnOnce() -> T) -> T {
    catch_unwind(AssertUnwindSafe(body)).unwrap_or(fallback)
}

/// # Safety
/// `p` must be null or a valid NUL-terminated string.
unsafe fn c_str<'a>(p: *const c_char) -> Option<&'a str> {
    if p.is_null() {
        None
    } else {
        // SAFETY: per the contract.
        unsafe { CStr::from_ptr(p) }.to_str().ok()
    }
}

/// # Safety
/// `p` must point to `n` readable values when `n > 0`.
unsafe fn slice<'a, T>(p: *const T, n: usize, f: Function, what: &str) -> Result<&'a [T], Fail> {
    if n == 0 {
        return Ok(&[]);
    }
    if p.is_null() {
        return refused(format!(
            "{}: argument {what} is a null pointer (n = {n})",
            f.c_name()
        ));
    }
    // SAFETY: per the contract.
    Ok(unsafe { std::slice::from_raw_parts(p, n) })
}

/// # Safety
/// `p` must point to `n` writable values when `n > 0`.
unsafe fn slice_mut<'a, T>(
    p: *mut T,
    n: usize,
    f: Function,
    what: &str,
) -> Result<&'a mut [T], Fail> {
    if n == 0 {
        return Ok(&mut []);
    }
    if p.is_null() {
        return refused(format!(
            "{}: argument {what} is a null pointer (n = {n})",
            f.c_name()
        ));
    }
    // SAFETY: per the contract.
    Ok(unsafe { std::slice::from_raw_parts_mut(p, n) })
}

fn unsupported(f: Function, what: &str) -> Outcome {
    refused(format!(
        "{}: not supported by this FMU ({what})",
        f.c_name()
    ))
}

mod cosim;
mod derivatives;
mod lifecycle;
mod logging;
mod state;
#[cfg(test)]
mod tests;
mod values;

pub use cosim::*;
pub use derivatives::*;
pub use lifecycle::*;
pub use logging::*;
pub use state::*;
pub use values::*;
