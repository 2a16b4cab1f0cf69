//! Timing and feedthrough of the controller FMU against the in-process `Regulator`, through
//! the shared library: direct feedthrough at sample instants, the held torque between them,
//! its own sample clock under irregular and long communication steps, tunable parameters.

mod common;

use common::*;
use ofpid_core::{Regulator, RegulatorConfig, Vector};
use ofpid_fmu::ffi::fmi2OK;

const T: f64 = 1e-3;
type V2 = Vector<2>;

fn tau(i: &Inst) -> V2 {
    let v = i.get_real(&[cvr("tau[1]"), cvr("tau[2]")]);
    V2::new(v[0], v[1])
}

fn set_q(i: &Inst, q: V2) {
    assert_eq!(
        i.set_real(&[cvr("q[1]"), cvr("q[2]")], q.as_slice()),
        fmi2OK
    );
}

#[test]
fn torque_has_direct_feedthrough_at_sample_instants_and_is_held_between() {
    let i = Inst::ready(controller(), "feedthrough");
    let mut reg = Regulator::new(RegulatorConfig::paper()).unwrap();
    let (a, b, c) = (V2::new(0.1, 0.2), V2::new(0.15, 0.3), V2::new(-0.4, 0.9));
    set_q(&i, a);
    assert_eq!(
        tau(&i),
        reg.output(&a).unwrap(),
        "sample 0 uses the q just set"
    );
    set_q(&i, b);
    assert_eq!(
        tau(&i),
        reg.output(&b).unwrap(),
        "still sample 0: the latest q counts"
    );
    // Half a period: sample 0 runs with b; at t = T/2 the held torque is sample 0's.
    assert_eq!(i.do_step(0.0, 0.5 * T), fmi2OK);
    let tau0 = reg.step(&b).unwrap();
    set_q(&i, c);
    assert_eq!(tau(&i), tau0, "between samples the output is held");
    // The other half: no sample in [T/2, T); at t = T sample 1 sees c.
    assert_eq!(i.do_step(0.5 * T, 0.5 * T), fmi2OK);
    assert_eq!(tau(&i), reg.output(&c).unwrap());
}

#[test]
fn long_and_irregular_steps_run_every_sample_once() {
    let i = Inst::ready(controller(), "clock");
    let mut reg = Regulator::new(RegulatorConfig::paper()).unwrap();
    let q = V2::new(0.3, 0.6);
    set_q(&i, q);
    // 3 T in one step: samples 0, 1, 2 with the same (held) input.
    assert_eq!(i.do_step(0.0, 3.0 * T), fmi2OK);
    for _ in 0..3 {
        reg.step(&q).unwrap();
    }
    assert_eq!(tau(&i), reg.output(&q).unwrap());
    // 10 000 steps of T with accumulated floating-point time: exactly one sample each.
    let mut t = 3.0 * T;
    for k in 0..10_000 {
        let qk = V2::new(0.3 + 1e-5 * k as f64, 0.6);
        set_q(&i, qk);
        assert_eq!(tau(&i), reg.output(&qk).unwrap(), "sample {k}");
        assert_eq!(i.do_step(t, T), fmi2OK);
        reg.step(&qk).unwrap();
        t += T;
    }
    // Steps that straddle sample instants: 0.4 T, 0.4 T, 0.4 T, 1.8 T = 3 T, three samples.
    for h in [0.4 * T, 0.4 * T, 0.4 * T, 1.8 * T] {
        assert_eq!(i.do_step(t, h), fmi2OK);
        t += h;
    }
    for _ in 0..3 {
        reg.step(&V2::new(0.3 + 1e-5 * 9999.0, 0.6)).unwrap();
    }
    let last = V2::new(0.3 + 1e-5 * 9999.0, 0.6);
    assert_eq!(tau(&i), reg.output(&last).unwrap());
}

#[test]
fn tunable_gains_setpoints_and_limits_act_between_samples() {
    let i = Inst::ready(controller(), "tunable");
    let mut cfg = RegulatorConfig::paper();
    let mut reg = Regulator::new(cfg).unwrap();
    let q = V2::new(0.2, 0.4);
    set_q(&i, q);
    assert_eq!(i.do_step(0.0, T), fmi2OK);
    reg.step(&q).unwrap();
    // New gain, new setpoint.
    assert_eq!(
        i.set_real(&[cvr("kp[1]"), cvr("setpoint[2]")], &[50.0, 1.0]),
        fmi2OK
    );
    cfg.kp[0] = 50.0;
    cfg.setpoint[1] = 1.0;
    reg.set_config(cfg).unwrap();
    assert_eq!(tau(&i), reg.output(&q).unwrap());
    // Torque limits.
    assert_eq!(
        i.set_real(
            &[cvr("torque_limit[1]"), cvr("torque_limit[2]")],
            &[10.0, 20.0]
        ),
        fmi2OK
    );
    assert_eq!(i.set_boolean(&[cvr("limit_torque")], &[true]), fmi2OK);
    cfg.torque_limit = Some(V2::new(10.0, 20.0));
    reg.set_config(cfg).unwrap();
    let t = tau(&i);
    assert_eq!(t, reg.output(&q).unwrap());
    assert!(t[0].abs() <= 10.0 && t[1].abs() <= 20.0, "{t:?}");
    assert_eq!(i.do_step(T, T), fmi2OK);
    reg.step(&q).unwrap();
    assert_eq!(tau(&i), reg.output(&q).unwrap());
}

#[test]
fn start_time_other_than_zero_shifts_the_sample_clock() {
    let i = Inst::new(controller(), "start");
    unsafe {
        assert_eq!((i.api.setup_experiment)(i.c, 0, 0.0, 5.0, 0, 0.0), fmi2OK);
        assert_eq!((i.api.enter_initialization_mode)(i.c), fmi2OK);
        assert_eq!((i.api.exit_initialization_mode)(i.c), fmi2OK);
    }
    let mut reg = Regulator::new(RegulatorConfig::paper()).unwrap();
    let q = V2::new(0.5, 0.5);
    set_q(&i, q);
    assert_eq!(i.do_step(0.0, T), ofpid_fmu::ffi::fmi2Error);
    i.expect_error(&["does not match the end of the previous step 5"]);
    assert_eq!(i.do_step(5.0, 2.0 * T), fmi2OK);
    reg.step(&q).unwrap();
    reg.step(&q).unwrap();
    assert_eq!(tau(&i), reg.output(&q).unwrap());
}
