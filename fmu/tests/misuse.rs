//! Every refusal of the FMI glue, through the real shared library and its C ABI: each test
//! asserts the return code, the logged message, and that the instance is unchanged.

mod common;

use common::*;
use ofpid_fmu::ffi::*;
use std::ffi::CString;
use std::os::raw::c_int;
use std::process::Command;

#[test]
fn exports_exactly_the_34_fmi2_functions() {
    for id in ["OfpidController", "OfpidArm2"] {
        let so = fmu_dir()
            .join(id)
            .join("binaries/linux64")
            .join(format!("{id}.so"));
        let out = Command::new("nm")
            .args(["-D", "--defined-only"])
            .arg(&so)
            .output()
            .expect("nm (binutils) runs");
        assert!(out.status.success());
        let mut syms: Vec<String> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| l.split_whitespace().nth(2).map(str::to_string))
            .collect();
        syms.sort();
        let mut want: Vec<String> = ofpid_fmu::export::FMI2_CS_FUNCTIONS
            .iter()
            .map(|s| s.to_string())
            .collect();
        want.sort();
        assert_eq!(
            syms, want,
            "{id}.so must export exactly the FMI 2.0 CS functions"
        );
    }
    let api = controller();
    unsafe {
        assert_eq!(
            std::ffi::CStr::from_ptr((api.get_version)())
                .to_str()
                .unwrap(),
            "2.0"
        );
        assert_eq!(
            std::ffi::CStr::from_ptr((api.get_types_platform)())
                .to_str()
                .unwrap(),
            "default"
        );
    }
}

#[test]
fn guid_in_the_xml_is_the_one_the_library_checks() {
    assert_eq!(
        controller().guid,
        ofpid_fmu::glue::model_guid::<ofpid_fmu::controller::OfpidController<2>>()
    );
    assert_eq!(
        arm().guid,
        ofpid_fmu::glue::model_guid::<ofpid_fmu::arm::OfpidArm2>()
    );
    assert_ne!(controller().guid, arm().guid);
    // The GUID follows the content: a 3-joint controller has another one.
    let g3 = ofpid_fmu::description::guid(
        &ofpid_fmu::controller::info(3),
        &ofpid_fmu::controller::variables(3),
    );
    assert_ne!(g3, controller().guid);
}

#[test]
fn instantiate_refuses_wrong_guid_empty_name_model_exchange_and_null_callbacks() {
    let api = controller();
    let log = Inst::try_new(
        api,
        "c",
        "{00000000-0000-0000-0000-000000000000}",
        fmi2CoSimulation,
        false,
    )
    .err()
    .expect("refused");
    let m = log.take();
    assert_eq!(m.len(), 1);
    assert_eq!(m[0].status, fmi2Error);
    assert!(
        m[0].message
            .contains("wrong GUID '{00000000-0000-0000-0000-000000000000}'"),
        "{m:?}"
    );
    assert!(m[0].message.contains(&api.guid));

    let m = Inst::try_new(api, "", &api.guid, fmi2CoSimulation, false)
        .err()
        .expect("refused")
        .take();
    assert!(
        m[0].message
            .contains("instanceName must be a non-empty string"),
        "{m:?}"
    );

    let m = Inst::try_new(api, "me", &api.guid, fmi2ModelExchange, false)
        .err()
        .expect("refused")
        .take();
    assert!(m[0].message.contains("Co-Simulation only"), "{m:?}");
    assert_eq!(m[0].instance, "me");

    unsafe {
        let name = CString::new("x").unwrap();
        let guid = CString::new(api.guid.clone()).unwrap();
        // No callback structure, or one without a logger: nothing to log to, null returned.
        assert!((api.instantiate)(
            name.as_ptr(),
            fmi2CoSimulation,
            guid.as_ptr(),
            std::ptr::null(),
            std::ptr::null(),
            0,
            0
        )
        .is_null());
        let log = Log::default();
        let mut cb = callbacks(&log);
        cb.logger = None;
        assert!((api.instantiate)(
            name.as_ptr(),
            fmi2CoSimulation,
            guid.as_ptr(),
            std::ptr::null(),
            &cb,
            0,
            0
        )
        .is_null());
        // Null instance name and null GUID are refused with a message.
        let cb = callbacks(&log);
        assert!((api.instantiate)(
            std::ptr::null(),
            fmi2CoSimulation,
            guid.as_ptr(),
            std::ptr::null(),
            &cb,
            0,
            0
        )
        .is_null());
        assert!(log.take()[0]
            .message
            .contains("instanceName is a null pointer"));
        assert!((api.instantiate)(
            name.as_ptr(),
            fmi2CoSimulation,
            std::ptr::null(),
            std::ptr::null(),
            &cb,
            0,
            0
        )
        .is_null());
        assert!(log.take()[0].message.contains("fmuGUID is null"));
        // Null component pointers are refused without a crash.
        assert_eq!((api.do_step)(std::ptr::null_mut(), 0.0, 1e-3, 1), fmi2Error);
        (api.free_instance)(std::ptr::null_mut());
    }
}

#[test]
fn illegal_call_sequences_are_refused_and_change_nothing() {
    let i = Inst::new(controller(), "seq");
    let api = i.api;
    unsafe {
        // Instantiated: no step, no get, no exit, no terminate.
        assert_eq!(i.do_step(0.0, 1e-3), fmi2Error);
        i.expect_error(&["fmi2DoStep", "illegal call sequence", "instantiated"]);
        let (s, _) = i.try_get_real(&[cvr("tau[1]")]);
        assert_eq!(s, fmi2Error);
        i.expect_error(&["fmi2GetReal", "illegal call sequence"]);
        assert_eq!((api.exit_initialization_mode)(i.c), fmi2Error);
        i.expect_error(&["fmi2ExitInitializationMode", "illegal call sequence"]);
        assert_eq!((api.terminate)(i.c), fmi2Error);
        i.expect_error(&["fmi2Terminate", "illegal call sequence"]);
        // The instance is still in its first state: the normal sequence works.
        assert_eq!((api.setup_experiment)(i.c, 0, 0.0, 0.0, 0, 0.0), fmi2OK);
        assert_eq!((api.enter_initialization_mode)(i.c), fmi2OK);
        assert_eq!((api.enter_initialization_mode)(i.c), fmi2Error);
        i.expect_error(&[
            "fmi2EnterInitializationMode",
            "illegal call sequence",
            "initializationMode",
        ]);
        assert_eq!((api.setup_experiment)(i.c, 0, 0.0, 0.0, 0, 0.0), fmi2Error);
        i.expect_error(&["fmi2SetupExperiment", "illegal call sequence"]);
        assert_eq!(i.do_step(0.0, 1e-3), fmi2Error);
        i.expect_error(&["illegal call sequence"]);
        assert_eq!((api.exit_initialization_mode)(i.c), fmi2OK);
        assert_eq!(i.do_step(0.0, 1e-3), fmi2OK);
        // No asynchronous step to cancel.
        assert_eq!((api.cancel_step)(i.c), fmi2Error);
        i.expect_error(&["fmi2CancelStep", "illegal call sequence", "stepComplete"]);
        assert_eq!((api.terminate)(i.c), fmi2OK);
        // Terminated: values can be read, not stepped or set.
        assert_eq!(i.get_real(&[cvr("q[1]")]), vec![0.0]);
        assert_eq!(i.do_step(1e-3, 1e-3), fmi2Error);
        i.expect_error(&["fmi2DoStep", "illegal call sequence", "terminated"]);
        assert_eq!(i.set_real(&[cvr("q[1]")], &[1.0]), fmi2Error);
        i.expect_error(&["fmi2SetReal", "illegal call sequence"]);
        // Reset brings back the start values.
        assert_eq!((api.reset)(i.c), fmi2OK);
        i.init_with(|_| {});
        assert_eq!(
            i.get_real(&[cvr("setpoint[2]")]),
            vec![std::f64::consts::FRAC_PI_2]
        );
    }
}

#[test]
fn null_pointers_are_refused_with_the_argument_named() {
    let i = Inst::ready(controller(), "nulls");
    let api = i.api;
    let vr = [cvr("q[1]")];
    let mut v = [0.0];
    unsafe {
        assert_eq!(
            (api.get_real)(i.c, std::ptr::null(), 1, v.as_mut_ptr()),
            fmi2Error
        );
        i.expect_error(&["fmi2GetReal", "argument vr is a null pointer"]);
        assert_eq!(
            (api.get_real)(i.c, vr.as_ptr(), 1, std::ptr::null_mut()),
            fmi2Error
        );
        i.expect_error(&["fmi2GetReal", "argument value is a null pointer"]);
        assert_eq!(
            (api.set_real)(i.c, vr.as_ptr(), 1, std::ptr::null()),
            fmi2Error
        );
        i.expect_error(&["fmi2SetReal", "argument value is a null pointer"]);
        assert_eq!(
            (api.set_boolean)(i.c, std::ptr::null(), 1, std::ptr::null()),
            fmi2Error
        );
        i.expect_error(&["fmi2SetBoolean", "argument vr is a null pointer"]);
        // Zero values with null arrays is a valid no-op.
        assert_eq!(
            (api.get_real)(i.c, std::ptr::null(), 0, std::ptr::null_mut()),
            fmi2OK
        );
        assert_eq!((api.get_fmu_state)(i.c, std::ptr::null_mut()), fmi2Error);
        i.expect_error(&["fmi2GetFMUstate", "FMUstate is a null pointer"]);
        assert_eq!((api.set_fmu_state)(i.c, std::ptr::null_mut()), fmi2Error);
        i.expect_error(&["fmi2SetFMUstate", "FMUstate is a null pointer"]);
        let mut n = 0usize;
        assert_eq!(
            (api.serialized_fmu_state_size)(i.c, std::ptr::null_mut(), &mut n),
            fmi2Error
        );
        i.expect_error(&["fmi2SerializedFMUstateSize", "null pointer"]);
        assert_eq!(
            (api.set_debug_logging)(i.c, 1, 2, std::ptr::null()),
            fmi2Error
        );
        i.expect_error(&[
            "fmi2SetDebugLogging",
            "argument categories is a null pointer",
        ]);
        assert_eq!(
            (api.get_real_status)(i.c, fmi2LastSuccessfulTime, std::ptr::null_mut()),
            fmi2Error
        );
        i.expect_error(&["fmi2GetRealStatus", "argument value is a null pointer"]);
    }
    assert_eq!(i.get_real(&vr), vec![0.0]);
}

#[test]
fn unknown_and_mistyped_value_references_are_refused() {
    let i = Inst::ready(controller(), "vrs");
    let (s, _) = i.try_get_real(&[cvr("q[1]"), 9999]);
    assert_eq!(s, fmi2Error);
    i.expect_error(&["fmi2GetReal", "unknown value reference 9999"]);
    assert_eq!(i.set_real(&[cvr("q[1]"), 9999], &[0.5, 0.5]), fmi2Error);
    i.expect_error(&["fmi2SetReal", "unknown value reference 9999"]);
    assert_eq!(
        i.get_real(&[cvr("q[1]")]),
        vec![0.0],
        "a refused batch sets nothing"
    );
    assert_eq!(i.set_boolean(&[cvr("kp[1]")], &[true]), fmi2Error);
    i.expect_error(&[
        "fmi2SetBoolean",
        "'kp[1]'",
        "is a Real variable, not Boolean",
    ]);
    assert_eq!(i.set_integer(&[cvr("limit_torque")], &[1]), fmi2Error);
    i.expect_error(&[
        "fmi2SetInteger",
        "'limit_torque'",
        "is a Boolean variable, not Integer",
    ]);
    unsafe {
        let mut s: fmi2String = std::ptr::null();
        assert_eq!(
            (i.api.get_string)(i.c, [0u32].as_ptr(), 1, &mut s),
            fmi2Error
        );
        i.expect_error(&["fmi2GetString", "is a Real variable, not String"]);
    }
}

#[test]
fn nan_and_infinite_values_are_refused_and_the_batch_is_not_applied() {
    let i = Inst::ready(controller(), "nan");
    let (q1, q2) = (cvr("q[1]"), cvr("q[2]"));
    assert_eq!(i.set_real(&[q1, q2], &[0.25, 0.5]), fmi2OK);
    let tau = i.get_real(&[cvr("tau[1]"), cvr("tau[2]")]);
    assert_eq!(i.set_real(&[q1, q2], &[0.3, f64::NAN]), fmi2Error);
    i.expect_error(&["fmi2SetReal", "'q[2]'", "value NaN is not finite"]);
    assert_eq!(i.set_real(&[cvr("kp[1]")], &[f64::INFINITY]), fmi2Error);
    i.expect_error(&["'kp[1]'", "value inf is not finite"]);
    assert_eq!(i.get_real(&[q1, q2]), vec![0.25, 0.5]);
    assert_eq!(i.get_real(&[cvr("tau[1]"), cvr("tau[2]")]), tau);
    assert_eq!(i.get_real(&[cvr("kp[1]")]), vec![5.0]);
}

#[test]
fn outputs_fixed_parameters_and_bad_gains_are_refused() {
    let i = Inst::ready(controller(), "params");
    assert_eq!(i.set_real(&[cvr("tau[1]")], &[1.0]), fmi2Error);
    i.expect_error(&["'tau[1]'", "is an output and cannot be set"]);
    assert_eq!(i.set_real(&[cvr("sample_period")], &[2e-3]), fmi2Error);
    i.expect_error(&[
        "'sample_period'",
        "fixed parameter",
        "fmi2ExitInitializationMode",
    ]);
    assert_eq!(i.set_integer(&[cvr("discretisation")], &[2]), fmi2Error);
    i.expect_error(&["'discretisation'", "fixed parameter"]);
    // A tunable gain is validated between steps, naming the FMU variable.
    assert_eq!(i.set_real(&[cvr("kd[2]")], &[-1.0]), fmi2Error);
    i.expect_error(&[
        "fmi2SetReal",
        "parameter kd[2] = -1",
        "must be finite and > 0",
    ]);
    assert_eq!(i.set_real(&[cvr("delta")], &[2.0]), fmi2Error);
    i.expect_error(&["delta"]);
    assert_eq!(i.get_real(&[cvr("kd[2]"), cvr("delta")]), vec![15.0, 0.01]);
    // Interdependent parameters can change together in one batch.
    assert_eq!(
        i.set_real(&[cvr("beta"), cvr("delta")], &[3.0, 2.0]),
        fmi2OK
    );
    assert_eq!(i.get_real(&[cvr("beta"), cvr("delta")]), vec![3.0, 2.0]);
    assert_eq!(i.do_step(0.0, 1e-3), fmi2OK);
}

#[test]
fn a_bad_parameter_at_exit_initialization_is_refused_and_can_be_fixed() {
    let i = Inst::new(controller(), "init");
    let api = i.api;
    unsafe {
        assert_eq!((api.setup_experiment)(i.c, 0, 0.0, 0.0, 0, 0.0), fmi2OK);
        assert_eq!(
            i.set_real(&[cvr("sample_period")], &[0.0]),
            fmi2OK,
            "values are checked together at exit"
        );
        assert_eq!((api.enter_initialization_mode)(i.c), fmi2OK);
        let (s, _) = i.try_get_real(&[cvr("tau[1]")]);
        assert_eq!(s, fmi2Error);
        i.expect_error(&["cannot read 'tau[1]'", "parameter sample_period = 0"]);
        assert_eq!((api.exit_initialization_mode)(i.c), fmi2Error);
        i.expect_error(&[
            "fmi2ExitInitializationMode",
            "parameter sample_period = 0",
            "must be finite and > 0",
        ]);
        assert_eq!(i.set_real(&[cvr("sample_period")], &[2e-3]), fmi2OK);
        assert_eq!((api.exit_initialization_mode)(i.c), fmi2OK);
        assert_eq!(i.get_real(&[cvr("sample_period")]), vec![2e-3]);
        assert_eq!(i.do_step(0.0, 2e-3), fmi2OK);
    }
}

#[test]
fn communication_points_must_follow_on() {
    let i = Inst::ready(controller(), "time");
    assert_eq!(i.do_step(0.0, 1e-3), fmi2OK);
    assert_eq!(i.do_step(0.0, 1e-3), fmi2Error);
    i.expect_error(&[
        "fmi2DoStep",
        "currentCommunicationPoint 0 does not match the end of the previous step 0.001",
    ]);
    assert_eq!(i.do_step(5e-3, 1e-3), fmi2Error);
    i.expect_error(&["does not match"]);
    assert_eq!(i.do_step(1e-3, 0.0), fmi2Error);
    i.expect_error(&["step size > 0"]);
    assert_eq!(i.do_step(1e-3, f64::NAN), fmi2Error);
    i.expect_error(&["must be finite"]);
    // Floating-point drift well within the tolerance is accepted.
    assert_eq!(i.do_step(1e-3 + 1e-15, 1e-3), fmi2OK);
    unsafe {
        let mut t = 0.0;
        assert_eq!(
            (i.api.get_real_status)(i.c, fmi2LastSuccessfulTime, &mut t),
            fmi2OK
        );
        assert!((t - 2e-3).abs() < 1e-14);
    }
}

#[test]
fn unsupported_functions_and_unavailable_statuses() {
    let i = Inst::ready(controller(), "unsupported");
    let api = i.api;
    unsafe {
        let (u, k, dk) = ([cvr("tau[1]")], [cvr("q[1]")], [1.0]);
        let mut du = [0.0];
        assert_eq!(
            (api.get_directional_derivative)(
                i.c,
                u.as_ptr(),
                1,
                k.as_ptr(),
                1,
                dk.as_ptr(),
                du.as_mut_ptr()
            ),
            fmi2Error
        );
        i.expect_error(&["fmi2GetDirectionalDerivative", "not supported"]);
        let order = [1 as c_int];
        assert_eq!(
            (api.set_real_input_derivatives)(i.c, k.as_ptr(), 1, order.as_ptr(), dk.as_ptr()),
            fmi2Error
        );
        i.expect_error(&[
            "fmi2SetRealInputDerivatives",
            "not supported",
            "canInterpolateInputs",
        ]);
        assert_eq!(
            (api.get_real_output_derivatives)(i.c, u.as_ptr(), 1, order.as_ptr(), du.as_mut_ptr()),
            fmi2Error
        );
        i.expect_error(&["fmi2GetRealOutputDerivatives", "not supported"]);
        let mut st = 0;
        assert_eq!(
            (api.get_status)(i.c, fmi2DoStepStatus, &mut st),
            fmi2Discard
        );
        // Warnings are a debug category: logged only when enabled.
        assert!(i.messages().is_empty());
        let cats = [c"logStatusWarning".as_ptr()];
        assert_eq!((api.set_debug_logging)(i.c, 1, 1, cats.as_ptr()), fmi2OK);
        assert_eq!(
            (api.get_status)(i.c, fmi2DoStepStatus, &mut st),
            fmi2Discard
        );
        let m = i.messages();
        assert_eq!(
            (m.len(), m[0].status, m[0].category.as_str()),
            (1, fmi2Discard, "logStatusWarning")
        );
        assert!(m[0]
            .message
            .contains("fmi2GetStatus: status kind 0 is not available"));
        let mut b = 1;
        assert_eq!(
            (api.get_boolean_status)(i.c, fmi2Terminated, &mut b),
            fmi2OK
        );
        assert_eq!(b, fmi2False);
        let mut n = 0;
        assert_eq!(
            (api.get_integer_status)(i.c, fmi2DoStepStatus, &mut n),
            fmi2Discard
        );
        let mut s: fmi2String = std::ptr::null();
        assert_eq!(
            (api.get_string_status)(i.c, fmi2PendingStatus, &mut s),
            fmi2Discard
        );
    }
}

#[test]
fn debug_logging_is_filtered_by_category() {
    let i = Inst::ready(controller(), "logging");
    let api = i.api;
    unsafe {
        assert_eq!(i.do_step(0.0, 1e-3), fmi2OK);
        assert!(i.messages().is_empty(), "logging off: no debug messages");
        let calls = [c"logCalls".as_ptr()];
        assert_eq!((api.set_debug_logging)(i.c, 1, 1, calls.as_ptr()), fmi2OK);
        assert_eq!(i.do_step(1e-3, 1e-3), fmi2OK);
        let m = i.messages();
        assert_eq!(m.len(), 1);
        assert_eq!(
            (m[0].category.as_str(), m[0].status, m[0].instance.as_str()),
            ("logCalls", fmi2OK, "logging")
        );
        assert!(m[0].message.starts_with("fmi2DoStep"));
        // Errors are always reported, debug categories only while on.
        assert_eq!((api.set_debug_logging)(i.c, 0, 0, std::ptr::null()), fmi2OK);
        let m = i.messages();
        assert_eq!(
            m.len(),
            1,
            "the switching call itself is still logged: {m:?}"
        );
        assert!(m[0].message.starts_with("fmi2SetDebugLogging"));
        assert_eq!(i.do_step(0.0, 1e-3), fmi2Error);
        i.expect_error(&["does not match"]);
        let bad = [c"logNothing".as_ptr()];
        assert_eq!((api.set_debug_logging)(i.c, 1, 1, bad.as_ptr()), fmi2Error);
        i.expect_error(&["unknown log category 'logNothing'", "logCalls"]);
        let all = [c"logAll".as_ptr()];
        assert_eq!((api.set_debug_logging)(i.c, 1, 1, all.as_ptr()), fmi2OK);
        assert_eq!(i.do_step(2e-3, 1e-3), fmi2OK);
        let m = i.messages();
        assert_eq!(m.len(), 1, "logAll enables logCalls: {m:?}");
        assert!(m[0].message.starts_with("fmi2DoStep"));
    }
}

#[test]
fn fmu_states_from_elsewhere_are_refused() {
    let c = Inst::ready(controller(), "c");
    let a = Inst::ready(arm(), "a");
    // An arm state is not a controller state: the GUID in the state tells.
    let arm_state = a.save();
    assert_eq!(c.restore(&arm_state), fmi2Error);
    c.expect_error(&[
        "fmi2DeSerializeFMUstate",
        "FMU state belongs to another model",
        &arm().guid,
    ]);
    let mut ctrl_state = c.save();
    // Truncated, corrupted, wrong version.
    assert_eq!(c.restore(&ctrl_state[..ctrl_state.len() - 3]), fmi2Error);
    c.expect_error(&["truncated"]);
    assert_eq!(c.restore(b"garbage"), fmi2Error);
    c.expect_error(&["bad magic"]);
    ctrl_state[8] = 99;
    assert_eq!(c.restore(&ctrl_state), fmi2Error);
    c.expect_error(&["unsupported FMU state format version 99"]);
    assert_eq!(c.restore(&[]), fmi2Error);
    c.expect_error(&["bad magic"]);
    // A state pointer of another instance.
    let c2 = Inst::ready(controller(), "c2");
    unsafe {
        let mut s: fmi2FMUstate = std::ptr::null_mut();
        assert_eq!((c2.api.get_fmu_state)(c2.c, &mut s), fmi2OK);
        assert_eq!((c.api.set_fmu_state)(c.c, s), fmi2Error);
        c.expect_error(&["fmi2SetFMUstate", "not created by this instance"]);
        assert_eq!((c.api.free_fmu_state)(c.c, &mut s), fmi2Error);
        c.expect_error(&["fmi2FreeFMUstate", "not created by this instance"]);
        assert_eq!((c2.api.free_fmu_state)(c2.c, &mut s), fmi2OK);
        assert_eq!(
            (c2.api.set_fmu_state)(c2.c, s),
            fmi2Error,
            "freed state pointer is null now"
        );
        c2.expect_error(&["null pointer"]);
        // Serialising into a too small buffer.
        let mut s: fmi2FMUstate = std::ptr::null_mut();
        assert_eq!((c.api.get_fmu_state)(c.c, &mut s), fmi2OK);
        let mut buf = [0i8; 4];
        assert_eq!(
            (c.api.serialize_fmu_state)(c.c, s, buf.as_mut_ptr(), 4),
            fmi2Error
        );
        c.expect_error(&["buffer of 4 bytes is too small"]);
    }
}

#[test]
fn many_instances_are_independent() {
    let instances: Vec<Inst> = (0..8)
        .map(|k| Inst::ready(controller(), &format!("c{k}")))
        .collect();
    for (k, i) in instances.iter().enumerate() {
        assert_eq!(i.set_real(&[cvr("q[1]")], &[0.1 * k as f64]), fmi2OK);
    }
    for (k, i) in instances.iter().enumerate() {
        assert_eq!(i.do_step(0.0, 1e-3), fmi2OK);
        assert_eq!(i.get_real(&[cvr("q[1]")]), vec![0.1 * k as f64]);
    }
    let t: Vec<f64> = instances
        .iter()
        .map(|i| i.get_real(&[cvr("tau[1]")])[0])
        .collect();
    for w in t.windows(2) {
        assert!(w[0] > w[1], "larger q[1], smaller torque: {t:?}");
    }
    // Errors go to the logger of the instance that made them.
    assert_eq!(instances[3].do_step(0.0, 1e-3), fmi2Error);
    assert_eq!(instances[3].messages()[0].instance, "c3");
    assert!(instances
        .iter()
        .enumerate()
        .filter(|(k, _)| *k != 3)
        .all(|(_, i)| i.messages().is_empty()));
    // Freeing one leaves the others working, on other threads too.
    drop(instances);
    let handles: Vec<_> = (0..4)
        .map(|k| {
            std::thread::spawn(move || {
                let i = Inst::ready(controller(), &format!("t{k}"));
                for s in 0..100 {
                    assert_eq!(i.do_step(s as f64 * 1e-3, 1e-3), fmi2OK);
                }
                i.get_real(&[cvr("tau[1]")])[0]
            })
        })
        .collect();
    let r: Vec<f64> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    assert!(r.iter().all(|x| *x == r[0]));
}

#[test]
fn arm_refuses_bad_parameters_with_the_field_named() {
    let i = Inst::new(arm(), "arm");
    unsafe {
        assert_eq!((i.api.setup_experiment)(i.c, 0, 0.0, 0.0, 0, 0.0), fmi2OK);
        assert_eq!((i.api.enter_initialization_mode)(i.c), fmi2OK);
        assert_eq!(i.set_integer(&[avr("seed")], &[-4]), fmi2Error);
        i.expect_error(&["'seed'", "seed = -4: must be >= 0"]);
        assert_eq!(i.set_real(&[avr("theta1")], &[-2.0]), fmi2OK);
        assert_eq!((i.api.exit_initialization_mode)(i.c), fmi2Error);
        i.expect_error(&["fmi2ExitInitializationMode", "theta1"]);
        assert_eq!(i.set_real(&[avr("theta1")], &[2.351]), fmi2OK);
        assert_eq!((i.api.exit_initialization_mode)(i.c), fmi2OK);
    }
    assert_eq!(i.set_real(&[avr("q[1]")], &[1.0]), fmi2Error);
    i.expect_error(&["'q[1]'", "is an output"]);
    assert_eq!(i.set_real(&[avr("noise")], &[0.1]), fmi2Error);
    i.expect_error(&["'noise'", "fixed parameter"]);
    assert_eq!(
        i.set_real(&[avr("tau[1]")], &[f64::NEG_INFINITY]),
        fmi2Error
    );
    i.expect_error(&["'tau[1]'", "not finite"]);
}

/// The enumerations carry the TOML values of `controller.discretisation` and
/// `controller.filter_init` as items; a value that names no item is refused, before
/// initialisation too, and a Boolean call on them is a type error.
#[test]
fn enumeration_parameters_take_their_items_only() {
    let i = Inst::new(controller(), "enums");
    assert_eq!(i.set_integer(&[cvr("discretisation")], &[2]), fmi2OK);
    assert_eq!(i.set_integer(&[cvr("filter_init")], &[2]), fmi2OK);
    assert_eq!(i.set_integer(&[cvr("filter_init")], &[3]), fmi2Error);
    i.expect_error(&["filter_init = 3", "1 = first-measurement, 2 = zero"]);
    assert_eq!(i.set_integer(&[cvr("discretisation")], &[0]), fmi2Error);
    i.expect_error(&[
        "discretisation = 0",
        "1 = forward-euler, 2 = zero-order-hold",
    ]);
    assert_eq!(i.set_boolean(&[cvr("discretisation")], &[true]), fmi2Error);
}
