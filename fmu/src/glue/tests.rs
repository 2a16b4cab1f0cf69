//! The glue with a model that panics: the panic is caught at the C boundary.
use super::*;
use crate::model::{DefaultExperiment, ModelError, ModelInfo};
use crate::variables::{real, Causality, TableBuilder, Variability};
use ofpid_fmu_test_logger::{ofpid_test_logger, Env};
use std::os::raw::c_void;
use std::sync::Mutex;

#[derive(Debug, Clone)]
struct Panicky(f64);

impl Model for Panicky {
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
    fn variables() -> Vec<Entry<Self>> {
        let mut t = TableBuilder::default();
        t.push(
            "x",
            "x",
            Causality::Input,
            Variability::Continuous,
            real(None, 0.0),
            crate::field!(m: Self => m.0),
        );
        t.build()
    }
    fn new() -> Self {
        Panicky(0.0)
    }
    fn setup_experiment(&mut self, _: f64) {}
    fn commit(&mut self, _: Phase) -> Result<(), ModelError> {
        Ok(())
    }
    fn time_quantum(&self) -> f64 {
        1e-3
    }
    fn do_step(&mut self, _: f64, _: f64) -> Result<(), ModelError> {
        panic!("model bug at x = {}", self.0)
    }
    fn write_internal(&self, _: &mut Writer<'_>) {}
    fn read_internal(&mut self, _: &mut Reader<'_>) -> Result<(), ModelError> {
        Ok(())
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
    // The C logger (real variadic signature) formats the message and calls `record`.
    let mut env = Env { sink: record };
    let cb = fmi2CallbackFunctions {
        logger: Some(ofpid_test_logger),
        allocateMemory: None,
        freeMemory: None,
        stepFinished: None,
        componentEnvironment: &mut env as *mut Env as *mut c_void,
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
