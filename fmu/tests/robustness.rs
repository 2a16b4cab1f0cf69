//! The six defects of the robustness issue (hangs, non-finite torque with `fmi2OK`, stop time
//! ignored, FMU state bytes, time tolerance, debug logging and reset), one test each, through
//! the C ABI of the built shared libraries. Each test asserts the refusal or the bound itself
//! (no clock); each doc comment says what the code before the fix did.
mod common;

use common::*;
use ofpid_fmu::bytes::fnv1a64;
use ofpid_fmu::ffi::*;

fn last_time(i: &Inst) -> f64 {
    let mut t = f64::NAN;
    let s = unsafe { (i.api.get_real_status)(i.c, fmi2LastSuccessfulTime, &mut t) };
    assert_eq!(s, fmi2OK);
    t
}

/// Every output of the model (Real variables with causality output).
fn outputs(arm: bool) -> Vec<u32> {
    let vars = if arm {
        ofpid_fmu::arm::variables()
    } else {
        ofpid_fmu::controller::variables(2)
    };
    vars.iter()
        .filter(|v| v.causality == ofpid_fmu::variables::Causality::Output)
        .map(|v| v.vr)
        .collect()
}

/// Defect 1. Before: `fmi2DoStep(0, 1e300)` looped over 1e303 samples (controller) or
/// `u64::MAX` RK4 substeps (arm) and never returned; `T = 1e-300` / `substep = 1e-300` were
/// accepted and then a 1 ms step never returned. Now a step of more than 10^7 samples or
/// substeps is refused before any work, with a message, and the instance is unchanged.
#[test]
fn steps_of_unbounded_work_are_refused_not_run() {
    for (api, name) in [(controller(), "c"), (arm(), "a")] {
        let i = Inst::ready(api, name);
        assert_eq!(i.do_step(0.0, 1e300), fmi2Error);
        i.expect_error(&["fmi2DoStep", "more than the 10000000"]);
        assert_eq!(last_time(&i), 0.0, "a refused step changes nothing");
        assert_eq!(i.do_step(0.0, 1e-3), fmi2OK, "and the instance goes on");
    }
    let c = Inst::new(controller(), "tiny T");
    c.init_with(|i| assert_eq!(i.set_real(&[cvr("sample_period")], &[1e-300]), fmi2OK));
    assert_eq!(c.do_step(0.0, 1e-3), fmi2Error);
    c.expect_error(&["samples", "larger sample_period"]);
    let a = Inst::new(arm(), "tiny substep");
    a.init_with(|i| assert_eq!(i.set_real(&[avr("substep")], &[1e-300]), fmi2OK));
    assert_eq!(a.do_step(0.0, 1e-3), fmi2Error);
    a.expect_error(&["RK4 substeps", "larger substep"]);
    // The bound is inclusive of what a sane user does: 10^7 samples in one call work.
    let c = Inst::ready(controller(), "long step");
    assert_eq!(c.do_step(0.0, 1e4 - 1e-3), fmi2OK);
}

/// Defect 2. Before: `q[1] = 1e308` was accepted and `fmi2GetReal(tau)` returned
/// `[nan, 243.47]` with `fmi2OK`, and a step made the regulator state non-finite. Now the
/// regulator refuses the result (state untouched), `fmi2GetReal` and `fmi2DoStep` return
/// `fmi2Error`, and after a sane `q` everything is as before.
#[test]
fn a_measurement_with_non_finite_torque_is_an_error_and_changes_nothing() {
    let c = Inst::ready(controller(), "huge q");
    let tau = [cvr("tau[1]"), cvr("tau[2]")];
    let q = [cvr("q[1]"), cvr("q[2]")];
    assert_eq!(c.set_real(&q, &[0.1, 0.2]), fmi2OK);
    assert_eq!(c.do_step(0.0, 1e-3), fmi2OK);
    let before = c.save();
    let good = c.get_real(&tau);
    assert_eq!(c.set_real(&q, &[1e308, 0.2]), fmi2OK);
    let (s, _) = c.try_get_real(&tau);
    assert_eq!(s, fmi2Error);
    c.expect_error(&["fmi2GetReal", "tau[1]", "non-finite"]);
    assert_eq!(c.do_step(1e-3, 1e-3), fmi2Error);
    c.expect_error(&["fmi2DoStep", "non-finite"]);
    for o in outputs(false) {
        let (s, v) = c.try_get_real(&[o]);
        assert!(s != fmi2OK || v[0].is_finite(), "vr {o}: {v:?} with fmi2OK");
    }
    c.messages();
    assert_eq!(c.set_real(&q, &[0.1, 0.2]), fmi2OK);
    assert_eq!(c.get_real(&tau), good);
    assert_eq!(
        c.save(),
        before,
        "the refused step left the state untouched"
    );
    // The arm refuses a torque that makes it diverge, and keeps its finite state.
    let a = Inst::ready(arm(), "huge tau");
    assert_eq!(a.set_real(&[avr("tau[1]")], &[1e308]), fmi2OK);
    assert_eq!(a.do_step(0.0, 1e-3), fmi2Error);
    a.messages();
    for o in outputs(true) {
        assert!(a.get_real(&[o])[0].is_finite());
    }
}

/// Defect 3. Before: with `stopTime = 5 ms` defined, steps to 10 ms returned `fmi2OK` (the
/// stop time was checked against the start time and then forgotten). FMI 2.0: a step past a
/// defined stop time is an error.
#[test]
fn no_step_ends_after_a_defined_stop_time() {
    for api in [controller(), arm()] {
        let i = Inst::new(api, "stop");
        unsafe {
            assert_eq!((api.setup_experiment)(i.c, 0, 0.0, 0.0, 1, 5e-3), fmi2OK);
            assert_eq!((api.enter_initialization_mode)(i.c), fmi2OK);
            assert_eq!((api.exit_initialization_mode)(i.c), fmi2OK);
        }
        for k in 0..5 {
            assert_eq!(i.do_step(k as f64 * 1e-3, 1e-3), fmi2OK, "step {k}");
        }
        assert_eq!(i.do_step(5e-3, 1e-3), fmi2Error);
        i.expect_error(&["fmi2DoStep", "stop time 0.005"]);
        // Reset forgets the experiment: no stop time until the next fmi2SetupExperiment.
        unsafe { assert_eq!((api.reset)(i.c), fmi2OK) };
        i.init_with(|_| {});
        assert_eq!(i.do_step(0.0, 10e-3), fmi2OK);
    }
}

/// The single-bit flips of a state (each byte, each bit).
fn flips(state: &[u8]) -> impl Iterator<Item = Vec<u8>> + '_ {
    (0..state.len() * 8).map(move |b| {
        let mut s = state.to_vec();
        s[b / 8] ^= 1 << (b % 8);
        s
    })
}

/// After `i` accepted a state: a step returns (OK or Error), and no output is non-finite
/// with `fmi2OK`.
fn usable_or_refusing(i: &Inst, arm: bool) {
    let mut t = f64::NAN;
    // The restored machine state may be one where neither is allowed (e.g. instantiated).
    if unsafe { (i.api.get_real_status)(i.c, fmi2LastSuccessfulTime, &mut t) } == fmi2OK {
        let _ = i.do_step(t, 1e-3);
        let _ = i.do_step(t + 1e-3, 1.0);
    }
    for o in outputs(arm) {
        let (s, v) = i.try_get_real(&[o]);
        assert!(s != fmi2OK || v[0].is_finite(), "vr {o}: {v:?} with fmi2OK");
    }
    i.messages();
}

/// Defect 4. Before: the state had no checksum; the arm stored a count of noise draws and
/// replayed them (bit 62 of it meant about 2^62 draws: deserialisation ran "forever"), and 6
/// accepted flips of the controller's state made the next step hang, 4 gave non-finite
/// outputs with `fmi2OK`. Now: (a) every single-bit flip and every truncation is refused
/// (checksum), (b) with the checksum recomputed, i.e. any value of any one field, the
/// restore is refused or the instance steps in bounded time with finite outputs, and
/// restoring the arm's noise generator is O(1).
#[test]
fn corrupted_fmu_states_are_refused_and_no_field_value_hangs_or_poisons() {
    for (api, arm) in [(controller(), false), (arm(), true)] {
        let i = Inst::new(api, "flips");
        i.init_with(|i| {
            if arm {
                assert_eq!(i.set_real(&[avr("noise")], &[0.01]), fmi2OK);
            }
        });
        for k in 0..7 {
            assert_eq!(i.do_step(k as f64 * 1e-3, 1e-3), fmi2OK);
        }
        let state = i.save();
        for (b, s) in flips(&state).enumerate() {
            assert_eq!(i.restore(&s), fmi2Error, "bit {b} flipped was accepted");
        }
        for n in 0..state.len() {
            assert_eq!(i.restore(&state[..n]), fmi2Error, "truncated to {n}");
        }
        i.messages();
        let body = state.len() - 8;
        let mut accepted = 0;
        for mut s in flips(&state[..body]) {
            let sum = fnv1a64(&s);
            s.extend_from_slice(&sum.to_le_bytes());
            if i.restore(&s) == fmi2OK {
                accepted += 1;
                usable_or_refusing(&i, arm);
            }
            i.messages();
        }
        assert!(accepted > 0, "some flipped values are legal (e.g. a gain)");
        assert_eq!(i.restore(&state), fmi2OK);
        assert_eq!(i.save(), state, "the original restores exactly");
    }
}

/// Defect 5. Before: a communication point had to match the end of the previous step only to
/// `1e-9 (1 + |t|)`: at `t = 1e6` s a step that skipped a whole 1 ms sample was accepted, at
/// `1e9` s the slack was 1 s. Now the tolerance is `1e-6` of the model's time quantum (`T`,
/// `substep`), at least 4 rounding units of `t`.
#[test]
fn communication_points_match_to_a_fraction_of_the_sample_period_at_any_time() {
    for api in [controller(), arm()] {
        for start in [0.0, 1e6, 1e9] {
            let i = Inst::new(api, "late");
            unsafe {
                assert_eq!((api.setup_experiment)(i.c, 0, 0.0, start, 0, 0.0), fmi2OK);
                assert_eq!((api.enter_initialization_mode)(i.c), fmi2OK);
                assert_eq!((api.exit_initialization_mode)(i.c), fmi2OK);
            }
            assert_eq!(i.do_step(start, 1e-3), fmi2OK);
            let end = last_time(&i);
            // Skipping one 1 ms sample (or 10 us, a substep of the arm) is refused.
            assert_eq!(i.do_step(end + 1e-3, 1e-3), fmi2Error, "start {start}");
            i.expect_error(&["does not match"]);
            assert_eq!(i.do_step(end + 1e-5, 1e-3), fmi2Error, "start {start}");
            i.expect_error(&["does not match"]);
            // A master that computes t = start + k h instead of summing h is accepted.
            assert_eq!(i.do_step(start + 1e-3, 1e-3), fmi2OK, "start {start}");
        }
    }
}

/// Defect 6. Before: `fmi2SetDebugLogging(fmi2False, n > 0 categories)` switched off only the
/// named categories and left `logCalls` on; FMI 2.0.2 2.1.5: "If loggingOn = fmi2True, debug
/// logging is enabled for the log categories specified in categories, otherwise it is
/// disabled". And `fmi2Reset` kept logging changes made after instantiation, although the
/// FMU must go "into the same state as if fmi2Instantiate would have been called".
#[test]
fn logging_off_with_categories_disables_debug_logging_and_reset_restores_instantiation() {
    let i = Inst::ready(controller(), "log");
    let api = i.api;
    unsafe {
        let calls = [c"logCalls".as_ptr(), c"logStatusWarning".as_ptr()];
        assert_eq!((api.set_debug_logging)(i.c, 1, 2, calls.as_ptr()), fmi2OK);
        let warn = [c"logStatusWarning".as_ptr()];
        assert_eq!((api.set_debug_logging)(i.c, 0, 1, warn.as_ptr()), fmi2OK);
        i.messages();
        assert_eq!(i.do_step(0.0, 1e-3), fmi2OK);
        assert!(i.messages().is_empty(), "logCalls must be off");
        // On again, then reset: logging as instantiated (off).
        assert_eq!((api.set_debug_logging)(i.c, 1, 0, std::ptr::null()), fmi2OK);
        assert_eq!((api.reset)(i.c), fmi2OK);
        i.messages();
        i.init_with(|_| {});
        assert_eq!(i.do_step(0.0, 1e-3), fmi2OK);
        assert!(i.messages().is_empty(), "reset restores loggingOn = false");
    }
}

/// The new outputs: `v[i]` and `integral[i]` are what `Regulator::step_full` reports for the
/// same measurements, live at a sample instant and held between samples.
#[test]
fn controller_exposes_velocity_estimate_and_integral() {
    use ofpid_core::{Regulator, RegulatorConfig, Vector};
    let c = Inst::ready(controller(), "outputs");
    let mut reg = Regulator::new(RegulatorConfig::<2>::paper()).unwrap();
    let q = [cvr("q[1]"), cvr("q[2]")];
    let out = [
        cvr("tau[1]"),
        cvr("tau[2]"),
        cvr("v[1]"),
        cvr("v[2]"),
        cvr("integral[1]"),
        cvr("integral[2]"),
    ];
    for k in 0..50 {
        let qk = [0.01 * k as f64, -0.02 * (k as f64).sin()];
        assert_eq!(c.set_real(&q, &qk), fmi2OK);
        let got = c.get_real(&out);
        let want = reg.step_full(&Vector::<2>::new(qk[0], qk[1])).unwrap();
        let want = [
            want.tau[0],
            want.tau[1],
            want.v[0],
            want.v[1],
            want.integral[0],
            want.integral[1],
        ];
        assert_eq!(got, want, "sample {k}");
        assert_eq!(c.do_step(k as f64 * 1e-3, 5e-4), fmi2OK);
        assert_eq!(c.get_real(&out), want, "held between samples");
        assert_eq!(c.do_step(k as f64 * 1e-3 + 5e-4, 5e-4), fmi2OK);
    }
}
