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
//! FMU states are the serialised bytes themselves (see [`Instance::encode_state`]):
//! `"OFPIDFMU" | version u16 | GUID | machine state u8 | time f64 | start time f64 | model block`.

use crate::bytes::{Reader, Writer};
use crate::description;
use crate::ffi::*;
use crate::logger::{Category, Logger};
use crate::model::{Model, Phase};
use crate::state_machine::{Function, State};
use crate::variables::{Kind, Variable};
use std::ffi::{CStr, CString};
use std::os::raw::c_char;
use std::panic::{catch_unwind, AssertUnwindSafe};

const COOKIE: u64 = 0x4f46_5049_445f_464d; // "OFPID_FM"
const STATE_MAGIC: &[u8; 8] = b"OFPIDFMU";
/// Version tag of the serialised FMU state format.
pub const STATE_FORMAT_VERSION: u16 = 1;

/// Why a call did not succeed.
#[derive(Debug)]
pub enum Fail {
    /// Refused (bad argument or phase): nothing changed, `fmi2Error`.
    Refused(String),
    /// The computation failed: the instance goes to [`State::Error`], `fmi2Error`.
    Failed(String),
    /// Not carried out, nothing wrong: `fmi2Discard`, logged in `logStatusWarning`.
    Discard(String),
}

type Outcome = Result<(), Fail>;

fn refused<T>(msg: impl Into<String>) -> Result<T, Fail> {
    Err(Fail::Refused(msg.into()))
}

struct SavedState {
    cookie: u64,
    bytes: Vec<u8>,
}

/// One FMU instance: what `fmi2Component` points to.
pub struct Instance<M: Model> {
    cookie: u64,
    logger: Logger,
    guid: String,
    state: State,
    time: f64,
    start_time: f64,
    table: Vec<Variable<M::Key>>,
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

fn time_tolerance(t: f64) -> f64 {
    1e-9 * (1.0 + t.abs())
}

impl<M: Model> Instance<M> {
    fn fresh_model(table: &[Variable<M::Key>]) -> Result<M, String> {
        let mut m = M::new();
        for v in table {
            let r = match v.kind {
                Kind::Real { start: Some(s), .. } => m.set_real(v.key, s),
                Kind::Integer { start: Some(s), .. } => m.set_integer(v.key, s),
                Kind::Boolean { start: Some(s) } => m.set_boolean(v.key, s),
                _ => Ok(()),
            };
            r.map_err(|e| format!("start value of '{}' refused: {e}", v.name))?;
        }
        Ok(m)
    }

    fn log_error(&self, msg: &str) {
        self.logger.log(fmi2Error, Category::StatusError, msg);
    }

    fn lookup(
        &self,
        f: Function,
        vr: fmi2ValueReference,
        want: &str,
    ) -> Result<&Variable<M::Key>, Fail> {
        let Some(v) = self.table.get(vr as usize) else {
            return refused(format!("{}: unknown value reference {vr}", f.c_name()));
        };
        if v.kind.type_name() != want {
            return refused(format!(
                "{}: value reference {vr} ('{}') is a {} variable, not {want}",
                f.c_name(),
                v.name,
                v.kind.type_name()
            ));
        }
        Ok(v)
    }

    /// Serialises the full instance state (see the module docs).
    fn encode_state(&self) -> Vec<u8> {
        let mut model = Vec::new();
        self.model.write_state(&mut model);
        let mut out = Vec::with_capacity(model.len() + 64);
        out.extend_from_slice(STATE_MAGIC);
        Writer::new(&mut out)
            .u16(STATE_FORMAT_VERSION)
            .block(self.guid.as_bytes())
            .u8(self.state as u8)
            .f64(self.time)
            .f64(self.start_time)
            .block(&model);
        out
    }

    /// Checks and decodes bytes of [`Self::encode_state`] without changing anything.
    fn decode_state(&self, bytes: &[u8]) -> Result<(State, f64, f64, M), String> {
        let mut r = Reader::new(bytes);
        if r.take(8).ok() != Some(&STATE_MAGIC[..]) {
            return Err("not an ofpid FMU state (bad magic)".into());
        }
        let version = r.u16()?;
        if version != STATE_FORMAT_VERSION {
            return Err(format!("unsupported FMU state format version {version} (this FMU reads {STATE_FORMAT_VERSION})"));
        }
        let guid = r.block()?;
        if guid != self.guid.as_bytes() {
            return Err(format!(
                "FMU state belongs to another model: GUID '{}', this FMU is '{}'",
                String::from_utf8_lossy(guid),
                self.guid
            ));
        }
        let state = State::from_u8(r.u8()?).ok_or("bad machine state byte in FMU state")?;
        if state == State::Fatal {
            return Err("FMU state was saved in the fatal state".into());
        }
        let time = r.f64("time")?;
        let start = r.f64("start time")?;
        let model = M::read_state(r.block()?)?;
        r.finish()?;
        Ok((state, time, start, model))
    }

    fn tracked(&self, s: fmi2FMUstate) -> Result<*mut SavedState, Fail> {
        let p = s as *mut SavedState;
        if p.is_null() {
            return refused("FMUstate is a null pointer");
        }
        if !self.saved.contains(&p) {
            return refused("FMUstate was not created by this instance or was already freed");
        }
        Ok(p)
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

/// `fmi2GetTypesPlatform`.
pub fn get_types_platform() -> *const c_char {
    guard(c"default".as_ptr(), || c"default".as_ptr())
}

/// `fmi2GetVersion`.
pub fn get_version() -> *const c_char {
    guard(c"2.0".as_ptr(), || c"2.0".as_ptr())
}

/// The GUID this build of model `M` answers to.
pub fn model_guid<M: Model>() -> String {
    description::guid(&M::info(), &M::variables())
}

/// `fmi2Instantiate`. Returns null (after logging the reason, if there is a logger) for a
/// null callback structure or logger, an empty instance name, Model Exchange, or a wrong GUID.
///
/// # Safety
/// Pointer arguments must be null or valid per the FMI 2.0 standard.
pub unsafe fn instantiate<M: Model>(
    instance_name: fmi2String,
    fmu_type: fmi2Type,
    fmu_guid: fmi2String,
    _resource_location: fmi2String,
    functions: *const fmi2CallbackFunctions,
    _visible: fmi2Boolean,
    logging_on: fmi2Boolean,
) -> fmi2Component {
    guard(std::ptr::null_mut(), || {
        if functions.is_null() {
            return std::ptr::null_mut();
        }
        // SAFETY: non-null, per the contract a valid callback structure.
        let cb = unsafe { *functions };
        if cb.logger.is_none() {
            return std::ptr::null_mut();
        }
        // SAFETY: per the contract.
        let name = unsafe { c_str(instance_name) }.unwrap_or("");
        let logger = Logger::new(
            cb.logger,
            cb.componentEnvironment,
            CString::new(name).unwrap_or_default(),
            logging_on != 0,
        );
        let fail = |msg: String| {
            logger.log(
                fmi2Error,
                Category::StatusError,
                &format!("fmi2Instantiate: {msg}"),
            );
            std::ptr::null_mut()
        };
        if instance_name.is_null() {
            return fail("instanceName is a null pointer".into());
        }
        if name.is_empty() {
            return fail("instanceName must be a non-empty string".into());
        }
        if fmu_type != fmi2CoSimulation {
            return fail(format!("fmuType {fmu_type} is not supported: this FMU is Co-Simulation only (fmi2CoSimulation = 1)"));
        }
        let info = M::info();
        let table = M::variables();
        let guid = description::guid(&info, &table);
        // SAFETY: per the contract.
        match unsafe { c_str(fmu_guid) } {
            None => return fail(format!("fmuGUID is null or not UTF-8; expected '{guid}'")),
            Some(g) if g != guid => {
                return fail(format!(
                    "wrong GUID '{g}': this binary of {} is '{guid}'",
                    info.model_identifier
                ))
            }
            Some(_) => {}
        }
        let model = match Instance::<M>::fresh_model(&table) {
            Ok(m) => m,
            Err(e) => return fail(e),
        };
        let inst = Box::new(Instance::<M> {
            cookie: COOKIE,
            logger,
            guid,
            state: State::Instantiated,
            time: 0.0,
            start_time: 0.0,
            table,
            model,
            saved: Vec::new(),
        });
        Box::into_raw(inst) as fmi2Component
    })
}

/// `fmi2FreeInstance`: frees the instance and every FMU state it still owns.
///
/// # Safety
/// `c` must be null or a live instance of `M`; it is invalid afterwards.
pub unsafe fn free_instance<M: Model>(c: fmi2Component) {
    let p = c as *mut Instance<M>;
    if p.is_null() {
        return;
    }
    guard((), || {
        // SAFETY: per the contract, p came from Box::into_raw in instantiate.
        if unsafe { (*p).cookie } != COOKIE {
            return;
        }
        // SAFETY: as above; ownership returns to a Box that is dropped here.
        let mut inst = unsafe { Box::from_raw(p) };
        inst.cookie = 0;
        for s in inst.saved.drain(..) {
            // SAFETY: every tracked pointer came from Box::into_raw and is freed once.
            drop(unsafe { Box::from_raw(s) });
        }
    })
}

/// `fmi2SetDebugLogging`.
///
/// # Safety
/// `categories` must point to `n` strings when `n > 0`.
pub unsafe fn set_debug_logging<M: Model>(
    c: fmi2Component,
    logging_on: fmi2Boolean,
    n: usize,
    categories: *const fmi2String,
) -> fmi2Status {
    let f = Function::SetDebugLogging;
    unsafe {
        entry::<M>(c, f, |inst| {
            let cats = slice(categories, n, f, "categories")?;
            let mut names = Vec::with_capacity(n);
            for (i, &p) in cats.iter().enumerate() {
                match c_str(p) {
                    Some(s) => names.push(s),
                    None => {
                        return refused(format!(
                            "{}: categories[{i}] is null or not UTF-8",
                            f.c_name()
                        ))
                    }
                }
            }
            inst.logger
                .set_debug_logging(logging_on != 0, &names)
                .map_err(|e| Fail::Refused(format!("{}: {e}", f.c_name())))
        })
    }
}

/// `fmi2SetupExperiment`: sets the start time (s); tolerance and stop time are accepted.
///
/// # Safety
/// `c` as in [`entry`].
pub unsafe fn setup_experiment<M: Model>(
    c: fmi2Component,
    _tolerance_defined: fmi2Boolean,
    _tolerance: fmi2Real,
    start_time: fmi2Real,
    stop_time_defined: fmi2Boolean,
    stop_time: fmi2Real,
) -> fmi2Status {
    let f = Function::SetupExperiment;
    unsafe {
        entry::<M>(c, f, |inst| {
            if !start_time.is_finite() {
                return refused(format!(
                    "{}: startTime {start_time} is not finite",
                    f.c_name()
                ));
            }
            if stop_time_defined != 0 && (stop_time.is_nan() || stop_time < start_time) {
                return refused(format!(
                    "{}: stopTime {stop_time} is before startTime {start_time}",
                    f.c_name()
                ));
            }
            inst.start_time = start_time;
            inst.time = start_time;
            inst.model.setup_experiment(start_time);
            Ok(())
        })
    }
}

/// `fmi2EnterInitializationMode`.
///
/// # Safety
/// `c` as in [`entry`].
pub unsafe fn enter_initialization_mode<M: Model>(c: fmi2Component) -> fmi2Status {
    unsafe {
        entry::<M>(c, Function::EnterInitializationMode, |inst| {
            inst.state = State::InitializationMode;
            Ok(())
        })
    }
}

/// `fmi2ExitInitializationMode`: validates all parameters; on a bad one the instance stays
/// in initialisation mode so that the master can correct it.
///
/// # Safety
/// `c` as in [`entry`].
pub unsafe fn exit_initialization_mode<M: Model>(c: fmi2Component) -> fmi2Status {
    let f = Function::ExitInitializationMode;
    unsafe {
        entry::<M>(c, f, |inst| {
            let mut m = inst.model.clone();
            m.commit(Phase::ExitInitialization)
                .map_err(|e| Fail::Refused(format!("{}: {e}", f.c_name())))?;
            inst.model = m;
            inst.state = State::StepComplete;
            Ok(())
        })
    }
}

/// `fmi2Terminate`.
///
/// # Safety
/// `c` as in [`entry`].
pub unsafe fn terminate<M: Model>(c: fmi2Component) -> fmi2Status {
    unsafe {
        entry::<M>(c, Function::Terminate, |inst| {
            inst.state = State::Terminated;
            Ok(())
        })
    }
}

/// `fmi2Reset`: back to the start values in state instantiated (saved states are kept).
///
/// # Safety
/// `c` as in [`entry`].
pub unsafe fn reset<M: Model>(c: fmi2Component) -> fmi2Status {
    let f = Function::Reset;
    unsafe {
        entry::<M>(c, f, |inst| {
            inst.model = Instance::<M>::fresh_model(&inst.table)
                .map_err(|e| Fail::Failed(format!("{}: {e}", f.c_name())))?;
            inst.time = 0.0;
            inst.start_time = 0.0;
            inst.state = State::Instantiated;
            Ok(())
        })
    }
}

/// Shared body of the four getters.
///
/// # Safety
/// `vr` and `value` must point to `nvr` elements when `nvr > 0`.
unsafe fn get_values<M: Model, T>(
    c: fmi2Component,
    f: Function,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut T,
    type_name: &'static str,
    read: impl Fn(&M, M::Key) -> Result<T, String>,
) -> fmi2Status {
    unsafe {
        entry::<M>(c, f, |inst| {
            let vrs = slice(vr, nvr, f, "vr")?;
            let out = slice_mut(value, nvr, f, "value")?;
            for (i, &r) in vrs.iter().enumerate() {
                let v = inst.lookup(f, r, type_name)?;
                out[i] = read(&inst.model, v.key).map_err(|e| {
                    Fail::Refused(format!(
                        "{}: cannot read '{}' (vr {r}): {e}",
                        f.c_name(),
                        v.name
                    ))
                })?;
            }
            Ok(())
        })
    }
}

/// Shared body of the four setters: checks every value first, applies the batch to a clone of
/// the model, commits it between steps, and only then replaces the model.
///
/// # Safety
/// `vr` and `value` must point to `nvr` elements when `nvr > 0`.
#[allow(clippy::too_many_arguments)]
unsafe fn set_values<M: Model, T: Copy>(
    c: fmi2Component,
    f: Function,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const T,
    type_name: &'static str,
    check: impl Fn(T) -> Result<(), String>,
    write: impl Fn(&mut M, M::Key, T) -> Result<(), String>,
) -> fmi2Status {
    unsafe {
        entry::<M>(c, f, |inst| {
            let vrs = slice(vr, nvr, f, "vr")?;
            let vals = slice(value, nvr, f, "value")?;
            let initialised = inst.state == State::StepComplete;
            for (&r, &x) in vrs.iter().zip(vals) {
                let v = inst.lookup(f, r, type_name)?;
                if let Err(why) = v.settable(initialised) {
                    return refused(format!(
                        "{}: variable '{}' (vr {r}) {why}",
                        f.c_name(),
                        v.name
                    ));
                }
                if let Err(why) = check(x) {
                    return refused(format!(
                        "{}: variable '{}' (vr {r}): {why}",
                        f.c_name(),
                        v.name
                    ));
                }
            }
            let mut m = inst.model.clone();
            for (&r, &x) in vrs.iter().zip(vals) {
                let v = &inst.table[r as usize];
                write(&mut m, v.key, x).map_err(|e| {
                    Fail::Refused(format!(
                        "{}: variable '{}' (vr {r}): {e}",
                        f.c_name(),
                        v.name
                    ))
                })?;
            }
            if initialised && nvr > 0 {
                m.commit(Phase::BetweenSteps)
                    .map_err(|e| Fail::Refused(format!("{}: {e}", f.c_name())))?;
            }
            inst.model = m;
            Ok(())
        })
    }
}

fn finite(x: f64) -> Result<(), String> {
    if x.is_finite() {
        Ok(())
    } else {
        Err(format!("value {x} is not finite"))
    }
}

/// `fmi2GetReal`.
///
/// # Safety
/// As [`get_values`].
pub unsafe fn get_real<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Real,
) -> fmi2Status {
    unsafe {
        get_values::<M, f64>(c, Function::GetReal, vr, nvr, value, "Real", |m, k| {
            m.get_real(k)
        })
    }
}

/// `fmi2GetInteger`.
///
/// # Safety
/// As [`get_values`].
pub unsafe fn get_integer<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Integer,
) -> fmi2Status {
    unsafe {
        get_values::<M, fmi2Integer>(
            c,
            Function::GetInteger,
            vr,
            nvr,
            value,
            "Integer",
            |m, k| m.get_integer(k),
        )
    }
}

/// `fmi2GetBoolean`.
///
/// # Safety
/// As [`get_values`].
pub unsafe fn get_boolean<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    unsafe {
        get_values::<M, fmi2Boolean>(
            c,
            Function::GetBoolean,
            vr,
            nvr,
            value,
            "Boolean",
            |m, k| {
                m.get_boolean(k)
                    .map(|b| if b { fmi2True } else { fmi2False })
            },
        )
    }
}

/// `fmi2GetString`: these models have no String variables, so any value reference is unknown.
///
/// # Safety
/// As [`get_values`].
pub unsafe fn get_string<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2String,
) -> fmi2Status {
    unsafe {
        get_values::<M, fmi2String>(c, Function::GetString, vr, nvr, value, "String", |_, _| {
            Err("no String variables".into())
        })
    }
}

/// `fmi2SetReal`: NaN and infinite values are refused.
///
/// # Safety
/// As [`set_values`].
pub unsafe fn set_real<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Real,
) -> fmi2Status {
    unsafe {
        set_values::<M, f64>(
            c,
            Function::SetReal,
            vr,
            nvr,
            value,
            "Real",
            finite,
            |m, k, x| m.set_real(k, x),
        )
    }
}

/// `fmi2SetInteger`.
///
/// # Safety
/// As [`set_values`].
pub unsafe fn set_integer<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Integer,
) -> fmi2Status {
    unsafe {
        set_values::<M, fmi2Integer>(
            c,
            Function::SetInteger,
            vr,
            nvr,
            value,
            "Integer",
            |_| Ok(()),
            |m, k, x| m.set_integer(k, x),
        )
    }
}

/// `fmi2SetBoolean`.
///
/// # Safety
/// As [`set_values`].
pub unsafe fn set_boolean<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Boolean,
) -> fmi2Status {
    unsafe {
        set_values::<M, fmi2Boolean>(
            c,
            Function::SetBoolean,
            vr,
            nvr,
            value,
            "Boolean",
            |_| Ok(()),
            |m, k, x| m.set_boolean(k, x != 0),
        )
    }
}

/// `fmi2SetString`: no String variables.
///
/// # Safety
/// As [`set_values`].
pub unsafe fn set_string<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2String,
) -> fmi2Status {
    unsafe {
        set_values::<M, fmi2String>(
            c,
            Function::SetString,
            vr,
            nvr,
            value,
            "String",
            |_| Ok(()),
            |_, _, _| Err("no String variables".into()),
        )
    }
}

/// `fmi2GetFMUstate`: a new state, or an update of `*state` if it is one of this instance's.
///
/// # Safety
/// `state` must be null or point to a writable `fmi2FMUstate`.
pub unsafe fn get_fmu_state<M: Model>(c: fmi2Component, state: *mut fmi2FMUstate) -> fmi2Status {
    let f = Function::GetFMUstate;
    unsafe {
        entry::<M>(c, f, |inst| {
            if state.is_null() {
                return refused(format!(
                    "{}: argument FMUstate is a null pointer",
                    f.c_name()
                ));
            }
            let bytes = inst.encode_state();
            let existing = *state as *mut SavedState;
            if !existing.is_null() && inst.saved.contains(&existing) {
                (*existing).bytes = bytes;
            } else {
                let p = Box::into_raw(Box::new(SavedState {
                    cookie: COOKIE,
                    bytes,
                }));
                inst.saved.push(p);
                *state = p as fmi2FMUstate;
            }
            Ok(())
        })
    }
}

/// `fmi2SetFMUstate`: restores time, machine state and model.
///
/// # Safety
/// `state` must be null or a state of this instance.
pub unsafe fn set_fmu_state<M: Model>(c: fmi2Component, state: fmi2FMUstate) -> fmi2Status {
    let f = Function::SetFMUstate;
    unsafe {
        entry::<M>(c, f, |inst| {
            let p = inst.tracked(state).map_err(|e| prefix(f, e))?;
            if (*p).cookie != COOKIE {
                return refused(format!("{}: FMUstate is corrupted", f.c_name()));
            }
            let (st, time, start, model) = inst
                .decode_state(&(*p).bytes)
                .map_err(|e| Fail::Refused(format!("{}: {e}", f.c_name())))?;
            inst.state = st;
            inst.time = time;
            inst.start_time = start;
            inst.model = model;
            Ok(())
        })
    }
}

fn prefix(f: Function, e: Fail) -> Fail {
    match e {
        Fail::Refused(m) => Fail::Refused(format!("{}: {m}", f.c_name())),
        other => other,
    }
}

/// `fmi2FreeFMUstate`: frees `*state` and sets it to null.
///
/// # Safety
/// `state` must be null or point to a state pointer of this instance.
pub unsafe fn free_fmu_state<M: Model>(c: fmi2Component, state: *mut fmi2FMUstate) -> fmi2Status {
    let f = Function::FreeFMUstate;
    unsafe {
        entry::<M>(c, f, |inst| {
            if state.is_null() {
                return refused(format!(
                    "{}: argument FMUstate is a null pointer",
                    f.c_name()
                ));
            }
            if (*state).is_null() {
                return Ok(()); // freeing nothing is allowed
            }
            let p = inst.tracked(*state).map_err(|e| prefix(f, e))?;
            inst.saved.retain(|&s| s != p);
            drop(Box::from_raw(p));
            *state = std::ptr::null_mut();
            Ok(())
        })
    }
}

/// `fmi2SerializedFMUstateSize` (bytes).
///
/// # Safety
/// `size` must be null or writable.
pub unsafe fn serialized_fmu_state_size<M: Model>(
    c: fmi2Component,
    state: fmi2FMUstate,
    size: *mut usize,
) -> fmi2Status {
    let f = Function::SerializedFMUstateSize;
    unsafe {
        entry::<M>(c, f, |inst| {
            let p = inst.tracked(state).map_err(|e| prefix(f, e))?;
            if size.is_null() {
                return refused(format!("{}: argument size is a null pointer", f.c_name()));
            }
            *size = (*p).bytes.len();
            Ok(())
        })
    }
}

/// `fmi2SerializeFMUstate`: copies the state's bytes into `buf` of `size` bytes.
///
/// # Safety
/// `buf` must point to `size` writable bytes.
pub unsafe fn serialize_fmu_state<M: Model>(
    c: fmi2Component,
    state: fmi2FMUstate,
    buf: *mut fmi2Byte,
    size: usize,
) -> fmi2Status {
    let f = Function::SerializeFMUstate;
    unsafe {
        entry::<M>(c, f, |inst| {
            let p = inst.tracked(state).map_err(|e| prefix(f, e))?;
            let bytes = &(*p).bytes;
            if size < bytes.len() {
                return refused(format!(
                    "{}: buffer of {size} bytes is too small, need {}",
                    f.c_name(),
                    bytes.len()
                ));
            }
            let out = slice_mut(buf as *mut u8, size, f, "serializedState")?;
            out[..bytes.len()].copy_from_slice(bytes);
            Ok(())
        })
    }
}

/// `fmi2DeSerializeFMUstate`: checks the bytes completely (magic, version, GUID, values) and
/// makes a state of this instance of them; bad bytes are refused and `*state` is untouched.
///
/// # Safety
/// `buf` must point to `size` readable bytes; `state` must be null or writable.
pub unsafe fn deserialize_fmu_state<M: Model>(
    c: fmi2Component,
    buf: *const fmi2Byte,
    size: usize,
    state: *mut fmi2FMUstate,
) -> fmi2Status {
    let f = Function::DeSerializeFMUstate;
    unsafe {
        entry::<M>(c, f, |inst| {
            if state.is_null() {
                return refused(format!(
                    "{}: argument FMUstate is a null pointer",
                    f.c_name()
                ));
            }
            if buf.is_null() {
                return refused(format!(
                    "{}: argument serializedState is a null pointer",
                    f.c_name()
                ));
            }
            let bytes = slice(buf as *const u8, size, f, "serializedState")?;
            inst.decode_state(bytes)
                .map_err(|e| Fail::Refused(format!("{}: {e}", f.c_name())))?;
            let existing = *state as *mut SavedState;
            if !existing.is_null() && inst.saved.contains(&existing) {
                (*existing).bytes = bytes.to_vec();
            } else {
                let p = Box::into_raw(Box::new(SavedState {
                    cookie: COOKIE,
                    bytes: bytes.to_vec(),
                }));
                inst.saved.push(p);
                *state = p as fmi2FMUstate;
            }
            Ok(())
        })
    }
}

fn unsupported(f: Function, what: &str) -> Outcome {
    refused(format!(
        "{}: not supported by this FMU ({what})",
        f.c_name()
    ))
}

/// `fmi2GetDirectionalDerivative`: not supported (`providesDirectionalDerivative="false"`).
///
/// # Safety
/// `c` as in [`entry`].
pub unsafe fn get_directional_derivative<M: Model>(
    c: fmi2Component,
    _unknown: *const fmi2ValueReference,
    _n_unknown: usize,
    _known: *const fmi2ValueReference,
    _n_known: usize,
    _dv_known: *const fmi2Real,
    _dv_unknown: *mut fmi2Real,
) -> fmi2Status {
    let f = Function::GetDirectionalDerivative;
    unsafe {
        entry::<M>(c, f, |_| {
            unsupported(f, "providesDirectionalDerivative=\"false\"")
        })
    }
}

/// `fmi2SetRealInputDerivatives`: not supported (`canInterpolateInputs="false"`).
///
/// # Safety
/// `c` as in [`entry`].
pub unsafe fn set_real_input_derivatives<M: Model>(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    _nvr: usize,
    _order: *const fmi2Integer,
    _value: *const fmi2Real,
) -> fmi2Status {
    let f = Function::SetRealInputDerivatives;
    unsafe { entry::<M>(c, f, |_| unsupported(f, "canInterpolateInputs=\"false\"")) }
}

/// `fmi2GetRealOutputDerivatives`: not supported (`maxOutputDerivativeOrder="0"`).
///
/// # Safety
/// `c` as in [`entry`].
pub unsafe fn get_real_output_derivatives<M: Model>(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    _nvr: usize,
    _order: *const fmi2Integer,
    _value: *mut fmi2Real,
) -> fmi2Status {
    let f = Function::GetRealOutputDerivatives;
    unsafe { entry::<M>(c, f, |_| unsupported(f, "maxOutputDerivativeOrder=\"0\"")) }
}

/// `fmi2DoStep` from `t` over `h` (s). `t` must be the end of the previous step (or the start
/// time) to within `1e-9 (1 + |t|)` s, and `h > 0`.
///
/// # Safety
/// `c` as in [`entry`].
pub unsafe fn do_step<M: Model>(
    c: fmi2Component,
    t: fmi2Real,
    h: fmi2Real,
    _no_set_prior: fmi2Boolean,
) -> fmi2Status {
    let f = Function::DoStep;
    unsafe {
        entry::<M>(c, f, |inst| {
            if !t.is_finite() || !h.is_finite() || h <= 0.0 {
                return refused(format!(
                    "{}: currentCommunicationPoint {t} and communicationStepSize {h} must be finite and the step size > 0",
                    f.c_name()
                ));
            }
            if (t - inst.time).abs() > time_tolerance(inst.time) {
                return refused(format!(
                    "{}: currentCommunicationPoint {t} does not match the end of the previous step {} (this FMU cannot go back or skip time)",
                    f.c_name(),
                    inst.time
                ));
            }
            inst.model.do_step(t, h).map_err(|e| {
                Fail::Failed(format!(
                    "{}: step from t = {t} over h = {h} failed: {e}",
                    f.c_name()
                ))
            })?;
            inst.time = t + h;
            Ok(())
        })
    }
}

/// `fmi2CancelStep`: steps are synchronous, so there is never one to cancel.
///
/// # Safety
/// `c` as in [`entry`].
pub unsafe fn cancel_step<M: Model>(c: fmi2Component) -> fmi2Status {
    let f = Function::CancelStep;
    unsafe { entry::<M>(c, f, |_| unsupported(f, "steps are synchronous")) }
}

/// Shared body of the status getters.
///
/// # Safety
/// `value` must be null or writable.
unsafe fn status_value<M: Model, T>(
    c: fmi2Component,
    f: Function,
    kind: fmi2StatusKind,
    value: *mut T,
    read: impl Fn(&Instance<M>, fmi2StatusKind) -> Option<T>,
) -> fmi2Status {
    unsafe {
        entry::<M>(c, f, |inst| {
            if value.is_null() {
                return refused(format!("{}: argument value is a null pointer", f.c_name()));
            }
            match read(inst, kind) {
                Some(v) => {
                    *value = v;
                    Ok(())
                }
                None => Err(Fail::Discard(format!(
                    "{}: status kind {kind} is not available (steps are synchronous; available: fmi2GetRealStatus(fmi2LastSuccessfulTime), fmi2GetBooleanStatus(fmi2Terminated))",
                    f.c_name()
                ))),
            }
        })
    }
}

/// `fmi2GetStatus`: no kind is available for synchronous steps (`fmi2Discard`).
///
/// # Safety
/// As [`status_value`].
pub unsafe fn get_status<M: Model>(
    c: fmi2Component,
    kind: fmi2StatusKind,
    value: *mut fmi2Status,
) -> fmi2Status {
    unsafe { status_value::<M, fmi2Status>(c, Function::GetStatus, kind, value, |_, _| None) }
}

/// `fmi2GetRealStatus`: `fmi2LastSuccessfulTime` is the end of the last step (s).
///
/// # Safety
/// As [`status_value`].
pub unsafe fn get_real_status<M: Model>(
    c: fmi2Component,
    kind: fmi2StatusKind,
    value: *mut fmi2Real,
) -> fmi2Status {
    unsafe {
        status_value::<M, f64>(c, Function::GetRealStatus, kind, value, |inst, k| {
            (k == fmi2LastSuccessfulTime).then_some(inst.time)
        })
    }
}

/// `fmi2GetIntegerStatus`: no kind is available (`fmi2Discard`).
///
/// # Safety
/// As [`status_value`].
pub unsafe fn get_integer_status<M: Model>(
    c: fmi2Component,
    kind: fmi2StatusKind,
    value: *mut fmi2Integer,
) -> fmi2Status {
    unsafe {
        status_value::<M, fmi2Integer>(c, Function::GetIntegerStatus, kind, value, |_, _| None)
    }
}

/// `fmi2GetBooleanStatus`: `fmi2Terminated` is always false (the slave never asks to stop).
///
/// # Safety
/// As [`status_value`].
pub unsafe fn get_boolean_status<M: Model>(
    c: fmi2Component,
    kind: fmi2StatusKind,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    unsafe {
        status_value::<M, fmi2Boolean>(c, Function::GetBooleanStatus, kind, value, |_, k| {
            (k == fmi2Terminated).then_some(fmi2False)
        })
    }
}

/// `fmi2GetStringStatus`: no kind is available (`fmi2Discard`).
///
/// # Safety
/// As [`status_value`].
pub unsafe fn get_string_status<M: Model>(
    c: fmi2Component,
    kind: fmi2StatusKind,
    value: *mut fmi2String,
) -> fmi2Status {
    unsafe { status_value::<M, fmi2String>(c, Function::GetStringStatus, kind, value, |_, _| None) }
}

#[cfg(test)]
mod tests {
    //! The glue with a model that panics: the panic is caught at the C boundary.
    use super::*;
    use crate::model::{DefaultExperiment, ModelInfo};
    use crate::variables::{real, Causality, TableBuilder, Variability};
    use std::os::raw::c_void;
    use std::sync::Mutex;

    #[derive(Debug, Clone)]
    struct Panicky(f64);

    impl Model for Panicky {
        type Key = ();
        fn info() -> ModelInfo {
            ModelInfo {
                model_name: "Panicky".into(),
                model_identifier: "Panicky".into(),
                description: "panics in fmi2DoStep".into(),
                default_experiment: DefaultExperiment {
                    start_time: 0.0,
                    stop_time: 1.0,
                    step_size: 0.1,
                },
            }
        }
        fn variables() -> Vec<Variable<()>> {
            let mut t = TableBuilder::default();
            t.push(
                "x",
                "x",
                Causality::Input,
                Variability::Continuous,
                real(None, 0.0),
                (),
            );
            t.build()
        }
        fn new() -> Self {
            Panicky(0.0)
        }
        fn setup_experiment(&mut self, _: f64) {}
        fn get_real(&self, _: ()) -> Result<f64, String> {
            Ok(self.0)
        }
        fn set_real(&mut self, _: (), v: f64) -> Result<(), String> {
            self.0 = v;
            Ok(())
        }
        fn commit(&mut self, _: Phase) -> Result<(), String> {
            Ok(())
        }
        fn do_step(&mut self, _: f64, _: f64) -> Result<(), String> {
            panic!("model bug at x = {}", self.0)
        }
        fn write_state(&self, _: &mut Vec<u8>) {}
        fn read_state(_: &[u8]) -> Result<Self, String> {
            Ok(Panicky(0.0))
        }
    }

    static LOG: Mutex<Vec<(fmi2Status, String, String)>> = Mutex::new(Vec::new());

    unsafe extern "C" fn record(
        _: *mut c_void,
        _: fmi2String,
        status: fmi2Status,
        cat: fmi2String,
        _: fmi2String,
        msg: *const c_char,
    ) {
        let s = |p: *const c_char| unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned();
        LOG.lock().unwrap().push((status, s(cat), s(msg)));
    }

    #[test]
    fn a_panic_becomes_fmi2_fatal_and_only_free_is_allowed_after() {
        type L6 = unsafe extern "C" fn(
            *mut c_void,
            fmi2String,
            fmi2Status,
            fmi2String,
            fmi2String,
            *const c_char,
        );
        let cb = fmi2CallbackFunctions {
            // SAFETY: x86-64 System V passes these pointer arguments alike for variadic calls.
            logger: Some(unsafe {
                std::mem::transmute::<
                    L6,
                    unsafe extern "C" fn(
                        *mut c_void,
                        fmi2String,
                        fmi2Status,
                        fmi2String,
                        fmi2String,
                        ...
                    ),
                >(record)
            }),
            allocateMemory: None,
            freeMemory: None,
            stepFinished: None,
            componentEnvironment: std::ptr::null_mut(),
        };
        let guid = CString::new(model_guid::<Panicky>()).unwrap();
        let prev = std::panic::take_hook();
        std::panic::set_hook(Box::new(|_| {}));
        unsafe {
            let c = instantiate::<Panicky>(
                c"p".as_ptr(),
                fmi2CoSimulation,
                guid.as_ptr(),
                std::ptr::null(),
                &cb,
                0,
                0,
            );
            assert!(!c.is_null());
            assert_eq!(setup_experiment::<Panicky>(c, 0, 0.0, 0.0, 0, 0.0), fmi2OK);
            assert_eq!(enter_initialization_mode::<Panicky>(c), fmi2OK);
            assert_eq!(exit_initialization_mode::<Panicky>(c), fmi2OK);
            let x = [2.5];
            assert_eq!(
                set_real::<Panicky>(c, [0u32].as_ptr(), 1, x.as_ptr()),
                fmi2OK
            );
            assert_eq!(do_step::<Panicky>(c, 0.0, 0.1, 1), fmi2Fatal);
            let log = std::mem::take(&mut *LOG.lock().unwrap());
            assert_eq!(log.len(), 1);
            assert_eq!((log[0].0, log[0].1.as_str()), (fmi2Fatal, "logStatusFatal"));
            assert!(
                log[0]
                    .2
                    .contains("fmi2DoStep: internal error (panic caught"),
                "{log:?}"
            );
            assert!(log[0].2.contains("model bug at x = 2.5"), "{log:?}");
            // Fatal: everything but fmi2FreeInstance is an illegal call sequence.
            let mut v = [0.0];
            assert_eq!(
                get_real::<Panicky>(c, [0u32].as_ptr(), 1, v.as_mut_ptr()),
                fmi2Error
            );
            assert_eq!(reset::<Panicky>(c), fmi2Error);
            let log = std::mem::take(&mut *LOG.lock().unwrap());
            assert!(
                log.iter().all(|m| m
                    .2
                    .contains("illegal call sequence (instance is in state fatal)")),
                "{log:?}"
            );
            free_instance::<Panicky>(c);
        }
        std::panic::set_hook(prev);
    }
}
