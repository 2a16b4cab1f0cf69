//! Test helpers: build the FMUs with `cargo xtask fmu` (once per test binary), load their
//! shared libraries with `libloading`, and drive them through the raw C ABI with a logger
//! callback that records every message.
#![allow(dead_code, clippy::missing_safety_doc)]

use libloading::Library;
use ofpid_fmu::ffi::*;
use ofpid_fmu_test_logger::{ofpid_test_logger, Env};
use std::ffi::{c_void, CStr, CString};
use std::os::raw::{c_char, c_int};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};

/// Directory with the packed and unpacked FMUs. `OFPID_FMU_DIR` names a directory that was
/// built before; otherwise `cargo xtask fmu` builds `target/fmu` now.
pub fn fmu_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        if let Some(d) = std::env::var_os("OFPID_FMU_DIR") {
            return PathBuf::from(d);
        }
        let root = Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .unwrap()
            .to_path_buf();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .current_dir(&root)
            .args(["run", "--quiet", "-p", "xtask", "--", "fmu"])
            .status()
            .expect("run cargo xtask fmu");
        assert!(status.success(), "cargo xtask fmu failed");
        let target = std::env::var_os("CARGO_TARGET_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| root.join("target"));
        target.join("fmu")
    })
}

/// A message received by the logger callback.
#[derive(Debug, Clone, PartialEq)]
pub struct Msg {
    pub instance: String,
    pub status: fmi2Status,
    pub category: String,
    pub message: String,
}

/// Messages of one instance. The callback's `componentEnvironment` points here; it opens
/// with the [`Env`] of the C logger, which formats each message and calls [`record`].
#[derive(Debug)]
#[repr(C)]
pub struct Log {
    env: Env,
    msgs: Mutex<Vec<Msg>>,
}

impl Default for Log {
    fn default() -> Self {
        Log {
            env: Env { sink: record },
            msgs: Mutex::default(),
        }
    }
}

impl Log {
    pub fn take(&self) -> Vec<Msg> {
        std::mem::take(&mut *self.msgs.lock().unwrap())
    }
}

unsafe fn string(p: *const c_char) -> String {
    if p.is_null() {
        "<null>".into()
    } else {
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }
}

/// The sink of the C logger: the FMU called `logger(env, name, status, category, "%s",
/// message)` and the C side formatted the message.
unsafe extern "C" fn record(
    env: *mut c_void,
    name: *const c_char,
    status: c_int,
    category: *const c_char,
    format: *const c_char,
    message: *const c_char,
) {
    let log = unsafe { &*(env as *const Log) };
    let fmt = unsafe { string(format) };
    assert_eq!(fmt, "%s", "the FMU must log through a plain %s format");
    log.msgs.lock().unwrap().push(Msg {
        instance: unsafe { string(name) },
        status,
        category: unsafe { string(category) },
        message: unsafe { string(message) },
    });
}

/// The callback structure with the variadic C logger and `log` as environment.
pub fn callbacks(log: &Log) -> fmi2CallbackFunctions {
    fmi2CallbackFunctions {
        logger: Some(ofpid_test_logger),
        allocateMemory: None,
        freeMemory: None,
        stepFinished: None,
        componentEnvironment: log as *const Log as *mut c_void,
    }
}

macro_rules! api {
    ($($field:ident: $sym:literal => fn($($arg:ty),*) $(-> $ret:ty)?;)*) => {
        /// The FMI functions of one loaded shared library.
        pub struct Api {
            _lib: Library,
            pub guid: String,
            pub dir: PathBuf,
            $(pub $field: unsafe extern "C" fn($($arg),*) $(-> $ret)?,)*
        }
        impl Api {
            fn load(id: &str) -> Api {
                let dir = fmu_dir().join(id);
                let so = dir.join("binaries/linux64").join(format!("{id}.so"));
                let xml = std::fs::read_to_string(dir.join("modelDescription.xml")).unwrap();
                let guid = xml.split("guid=\"").nth(1).unwrap().split('"').next().unwrap().to_string();
                // SAFETY: our own FMU library; its initialisers do nothing unusual.
                let lib = unsafe { Library::new(&so) }.unwrap_or_else(|e| panic!("{}: {e}", so.display()));
                $(let $field = *unsafe { lib.get::<unsafe extern "C" fn($($arg),*) $(-> $ret)?>(concat!($sym, "\0").as_bytes()) }.unwrap();)*
                Api { _lib: lib, guid, dir, $($field,)* }
            }
        }
    };
}

api! {
    get_types_platform: "fmi2GetTypesPlatform" => fn() -> *const c_char;
    get_version: "fmi2GetVersion" => fn() -> *const c_char;
    set_debug_logging: "fmi2SetDebugLogging" => fn(fmi2Component, fmi2Boolean, usize, *const fmi2String) -> fmi2Status;
    instantiate: "fmi2Instantiate" => fn(fmi2String, fmi2Type, fmi2String, fmi2String, *const fmi2CallbackFunctions, fmi2Boolean, fmi2Boolean) -> fmi2Component;
    free_instance: "fmi2FreeInstance" => fn(fmi2Component);
    setup_experiment: "fmi2SetupExperiment" => fn(fmi2Component, fmi2Boolean, f64, f64, fmi2Boolean, f64) -> fmi2Status;
    enter_initialization_mode: "fmi2EnterInitializationMode" => fn(fmi2Component) -> fmi2Status;
    exit_initialization_mode: "fmi2ExitInitializationMode" => fn(fmi2Component) -> fmi2Status;
    terminate: "fmi2Terminate" => fn(fmi2Component) -> fmi2Status;
    reset: "fmi2Reset" => fn(fmi2Component) -> fmi2Status;
    get_real: "fmi2GetReal" => fn(fmi2Component, *const u32, usize, *mut f64) -> fmi2Status;
    get_integer: "fmi2GetInteger" => fn(fmi2Component, *const u32, usize, *mut c_int) -> fmi2Status;
    get_boolean: "fmi2GetBoolean" => fn(fmi2Component, *const u32, usize, *mut c_int) -> fmi2Status;
    get_string: "fmi2GetString" => fn(fmi2Component, *const u32, usize, *mut fmi2String) -> fmi2Status;
    set_real: "fmi2SetReal" => fn(fmi2Component, *const u32, usize, *const f64) -> fmi2Status;
    set_integer: "fmi2SetInteger" => fn(fmi2Component, *const u32, usize, *const c_int) -> fmi2Status;
    set_boolean: "fmi2SetBoolean" => fn(fmi2Component, *const u32, usize, *const c_int) -> fmi2Status;
    set_string: "fmi2SetString" => fn(fmi2Component, *const u32, usize, *const fmi2String) -> fmi2Status;
    get_fmu_state: "fmi2GetFMUstate" => fn(fmi2Component, *mut fmi2FMUstate) -> fmi2Status;
    set_fmu_state: "fmi2SetFMUstate" => fn(fmi2Component, fmi2FMUstate) -> fmi2Status;
    free_fmu_state: "fmi2FreeFMUstate" => fn(fmi2Component, *mut fmi2FMUstate) -> fmi2Status;
    serialized_fmu_state_size: "fmi2SerializedFMUstateSize" => fn(fmi2Component, fmi2FMUstate, *mut usize) -> fmi2Status;
    serialize_fmu_state: "fmi2SerializeFMUstate" => fn(fmi2Component, fmi2FMUstate, *mut fmi2Byte, usize) -> fmi2Status;
    deserialize_fmu_state: "fmi2DeSerializeFMUstate" => fn(fmi2Component, *const fmi2Byte, usize, *mut fmi2FMUstate) -> fmi2Status;
    get_directional_derivative: "fmi2GetDirectionalDerivative" => fn(fmi2Component, *const u32, usize, *const u32, usize, *const f64, *mut f64) -> fmi2Status;
    set_real_input_derivatives: "fmi2SetRealInputDerivatives" => fn(fmi2Component, *const u32, usize, *const c_int, *const f64) -> fmi2Status;
    get_real_output_derivatives: "fmi2GetRealOutputDerivatives" => fn(fmi2Component, *const u32, usize, *const c_int, *mut f64) -> fmi2Status;
    do_step: "fmi2DoStep" => fn(fmi2Component, f64, f64, fmi2Boolean) -> fmi2Status;
    cancel_step: "fmi2CancelStep" => fn(fmi2Component) -> fmi2Status;
    get_status: "fmi2GetStatus" => fn(fmi2Component, fmi2StatusKind, *mut fmi2Status) -> fmi2Status;
    get_real_status: "fmi2GetRealStatus" => fn(fmi2Component, fmi2StatusKind, *mut f64) -> fmi2Status;
    get_integer_status: "fmi2GetIntegerStatus" => fn(fmi2Component, fmi2StatusKind, *mut c_int) -> fmi2Status;
    get_boolean_status: "fmi2GetBooleanStatus" => fn(fmi2Component, fmi2StatusKind, *mut c_int) -> fmi2Status;
    get_string_status: "fmi2GetStringStatus" => fn(fmi2Component, fmi2StatusKind, *mut fmi2String) -> fmi2Status;
}

/// The controller FMU (2 joints), loaded once.
pub fn controller() -> &'static Api {
    static API: OnceLock<Api> = OnceLock::new();
    API.get_or_init(|| Api::load("OfpidController"))
}

/// The arm FMU, loaded once.
pub fn arm() -> &'static Api {
    static API: OnceLock<Api> = OnceLock::new();
    API.get_or_init(|| Api::load("OfpidArm2"))
}

/// One instance with its own recording logger; freed on drop.
pub struct Inst {
    pub api: &'static Api,
    pub c: fmi2Component,
    pub log: Box<Log>,
}

impl Inst {
    /// Instantiates with the right GUID; panics if the FMU refuses.
    pub fn new(api: &'static Api, name: &str) -> Inst {
        let guid = api.guid.clone();
        Inst::try_new(api, name, &guid, fmi2CoSimulation, false)
            .unwrap_or_else(|log| panic!("instantiate failed: {:?}", log.take()))
    }

    /// Instantiates; on a null component returns the log of the refusal.
    pub fn try_new(
        api: &'static Api,
        name: &str,
        guid: &str,
        ty: fmi2Type,
        logging_on: bool,
    ) -> Result<Inst, Box<Log>> {
        let log = Box::<Log>::default();
        let cb = callbacks(&log);
        let name = CString::new(name).unwrap();
        let guid = CString::new(guid).unwrap();
        let res = CString::new(format!("file://{}/resources", api.dir.display())).unwrap();
        let c = unsafe {
            (api.instantiate)(
                name.as_ptr(),
                ty,
                guid.as_ptr(),
                res.as_ptr(),
                &cb,
                0,
                logging_on as c_int,
            )
        };
        if c.is_null() {
            Err(log)
        } else {
            Ok(Inst { api, c, log })
        }
    }

    /// Instantiated, set up at t = 0 and initialised: ready to step.
    pub fn ready(api: &'static Api, name: &str) -> Inst {
        let i = Inst::new(api, name);
        i.init_with(|_| {});
        i
    }

    /// Set-up, initialisation mode (where `set` runs), exit initialisation.
    pub fn init_with(&self, set: impl FnOnce(&Inst)) {
        unsafe {
            assert_eq!(
                (self.api.setup_experiment)(self.c, 0, 0.0, 0.0, 0, 0.0),
                fmi2OK
            );
            assert_eq!((self.api.enter_initialization_mode)(self.c), fmi2OK);
            set(self);
            assert_eq!(
                (self.api.exit_initialization_mode)(self.c),
                fmi2OK,
                "{:?}",
                self.log.take()
            );
        }
    }

    pub fn set_real(&self, vr: &[u32], v: &[f64]) -> fmi2Status {
        assert_eq!(vr.len(), v.len());
        unsafe { (self.api.set_real)(self.c, vr.as_ptr(), vr.len(), v.as_ptr()) }
    }

    pub fn get_real(&self, vr: &[u32]) -> Vec<f64> {
        let mut v = vec![f64::NAN; vr.len()];
        let s = unsafe { (self.api.get_real)(self.c, vr.as_ptr(), vr.len(), v.as_mut_ptr()) };
        assert_eq!(s, fmi2OK, "fmi2GetReal {vr:?}: {:?}", self.log.take());
        v
    }

    pub fn try_get_real(&self, vr: &[u32]) -> (fmi2Status, Vec<f64>) {
        let mut v = vec![f64::NAN; vr.len()];
        let s = unsafe { (self.api.get_real)(self.c, vr.as_ptr(), vr.len(), v.as_mut_ptr()) };
        (s, v)
    }

    pub fn set_boolean(&self, vr: &[u32], v: &[bool]) -> fmi2Status {
        let v: Vec<c_int> = v.iter().map(|&b| b as c_int).collect();
        unsafe { (self.api.set_boolean)(self.c, vr.as_ptr(), vr.len(), v.as_ptr()) }
    }

    pub fn set_integer(&self, vr: &[u32], v: &[i32]) -> fmi2Status {
        unsafe { (self.api.set_integer)(self.c, vr.as_ptr(), vr.len(), v.as_ptr()) }
    }

    pub fn do_step(&self, t: f64, h: f64) -> fmi2Status {
        unsafe { (self.api.do_step)(self.c, t, h, 1) }
    }

    /// Serialised bytes of the current FMU state.
    pub fn save(&self) -> Vec<u8> {
        unsafe {
            let mut s: fmi2FMUstate = std::ptr::null_mut();
            assert_eq!((self.api.get_fmu_state)(self.c, &mut s), fmi2OK);
            let mut n = 0usize;
            assert_eq!(
                (self.api.serialized_fmu_state_size)(self.c, s, &mut n),
                fmi2OK
            );
            let mut buf = vec![0u8; n];
            assert_eq!(
                (self.api.serialize_fmu_state)(self.c, s, buf.as_mut_ptr() as *mut fmi2Byte, n),
                fmi2OK
            );
            assert_eq!((self.api.free_fmu_state)(self.c, &mut s), fmi2OK);
            assert!(s.is_null());
            buf
        }
    }

    /// Deserialises `bytes` and sets them as the current state; returns the status.
    pub fn restore(&self, bytes: &[u8]) -> fmi2Status {
        unsafe {
            let mut s: fmi2FMUstate = std::ptr::null_mut();
            let r = (self.api.deserialize_fmu_state)(
                self.c,
                bytes.as_ptr() as *const fmi2Byte,
                bytes.len(),
                &mut s,
            );
            if r != fmi2OK {
                return r;
            }
            let r = (self.api.set_fmu_state)(self.c, s);
            assert_eq!((self.api.free_fmu_state)(self.c, &mut s), fmi2OK);
            r
        }
    }

    /// The recorded messages since the last call.
    pub fn messages(&self) -> Vec<Msg> {
        self.log.take()
    }

    /// Asserts exactly one error message was logged, containing every `needle`.
    pub fn expect_error(&self, needles: &[&str]) {
        let m = self.messages();
        assert_eq!(m.len(), 1, "expected one message, got {m:?}");
        assert_eq!(m[0].status, fmi2Error, "{m:?}");
        assert_eq!(m[0].category, "logStatusError", "{m:?}");
        for n in needles {
            assert!(
                m[0].message.contains(n),
                "message {:?} lacks {n:?}",
                m[0].message
            );
        }
    }
}

impl Drop for Inst {
    fn drop(&mut self) {
        unsafe { (self.api.free_instance)(self.c) }
    }
}

/// Value reference of a controller variable, from the Rust table.
pub fn cvr(name: &str) -> u32 {
    ofpid_fmu::controller::variables(2)
        .iter()
        .find(|v| v.name == name)
        .unwrap_or_else(|| panic!("no {name}"))
        .vr
}

/// Value reference of an arm variable, from the Rust table.
pub fn avr(name: &str) -> u32 {
    ofpid_fmu::arm::variables()
        .iter()
        .find(|v| v.name == name)
        .unwrap_or_else(|| panic!("no {name}"))
        .vr
}
