//! Bounded work of the closed loop (issue 19): a diverging run stops with a typed
//! [`SimError::Diverged`] instead of running on or hanging inside one sample, and an
//! interrupt flag stops a step from inside its integration. Work is counted in integrator
//! steps ([`RobotSim::steps`]), never in wall-clock time.

use ofpid_core::RegulatorConfig;
use ofpid_plant::{
    ActuatorConfig, ArmParams, ClosedLoop, Divergence, Integrator, PlantState, RobotSim,
    SensorConfig, SimError, SimSettings, TwoLinkArm, Vector, DEFAULT_ERROR_BOUND,
};
use std::sync::atomic::{AtomicBool, Ordering};

/// The paper's arm made ten times lighter, without Coulomb friction.
fn light_arm() -> TwoLinkArm {
    let p = ArmParams::paper();
    TwoLinkArm::new(ArmParams {
        theta1: 0.1 * p.theta1,
        theta2: 0.1 * p.theta2,
        theta3: 0.1 * p.theta3,
        coulomb: false,
        ..p
    })
    .unwrap()
}

/// Stiffness 10^5 N m/rad at T = 1 ms: far beyond what the sampled loop tolerates on the light
/// arm, so the error grows by orders of magnitude every few samples (before the divergence
/// checks, one such sample's adaptive integration ran for minutes).
fn unstable_gains() -> RegulatorConfig<2> {
    RegulatorConfig {
        kp: Vector::<2>::new(2500.0, 2500.0),
        ki: Vector::<2>::new(97_500.0, 97_500.0),
        kd: Vector::<2>::new(1000.0, 200.0),
        a: Vector::<2>::new(500.0, 500.0),
        b: Vector::<2>::new(500.0, 500.0),
        ..RegulatorConfig::paper()
    }
}

fn closed_loop(settings: &SimSettings<2>) -> ClosedLoop<TwoLinkArm, 2> {
    ClosedLoop::from_config(
        &unstable_gains(),
        light_arm(),
        &SensorConfig::default(),
        &ActuatorConfig::default(),
        settings,
    )
    .unwrap()
}

/// Steps the loop until it fails, at most `samples` times; the error and the samples run.
fn run_until_error(cl: &mut ClosedLoop<TwoLinkArm, 2>, samples: u64) -> (SimError, u64) {
    for k in 0..samples {
        if let Err(e) = cl.step() {
            return (e, k);
        }
    }
    panic!("no error within {samples} samples: the run did not stop");
}

/// The error grows about tenfold per sample (and the integrator's steps per sample too): a
/// bound of 10 rad stops the run at the first sample beyond it, before the step cap does.
#[test]
fn a_diverging_run_stops_at_the_error_bound_with_time_joint_and_value() {
    assert_eq!(SimSettings::<2>::default().error_bound, DEFAULT_ERROR_BOUND);
    let settings = SimSettings {
        error_bound: 10.0,
        ..SimSettings::default()
    };
    let mut cl = closed_loop(&settings);
    let (e, k) = run_until_error(&mut cl, 2000);
    let SimError::Diverged {
        t,
        joint,
        value,
        cause,
    } = e
    else {
        panic!("{e:?}");
    };
    assert_eq!(cause, Divergence::ErrorBound { bound: 10.0 });
    assert!(value.abs() > 10.0 && value.is_finite(), "{value}");
    // within a few samples, and every sample within the default step cap
    assert!(k < 10, "{k}");
    assert!(cl.robot().steps() <= k * ofpid_plant::DEFAULT_MAX_STEPS);
    assert!(joint < 2);
    // the error is that of the sample the loop was about to run, at its time
    assert_eq!(t, k as f64 * 1e-3);
    let q = cl.robot().q();
    let qd = cl.regulator().config().setpoint;
    assert_eq!(q[joint] - qd[joint], value);
    let msg = e.to_string();
    assert!(
        msg.contains("diverged")
            && msg.contains(&format!("joint {}", joint + 1))
            && msg.contains("error_bound = 10 rad"),
        "{msg}"
    );
    // a step after the error gives it again: nothing moved
    assert_eq!(cl.step().unwrap_err(), e);
}

/// Without the error bound the state grows until the adaptive step size collapses; the
/// step cap stops that sample after exactly `max_steps` integrator steps.
#[test]
fn the_step_cap_stops_a_sample_after_max_steps_integrator_steps() {
    let settings = SimSettings {
        error_bound: 1e300,
        max_steps: 500,
        ..SimSettings::default()
    };
    let mut cl = closed_loop(&settings);
    let mut last = (0, 0);
    let mut error = None;
    for _ in 0..20_000 {
        let before = cl.robot().steps();
        match cl.step() {
            Ok(_) => last = (cl.robot().steps() - before, last.1 + 1),
            Err(e) => {
                error = Some((e, cl.robot().steps() - before));
                break;
            }
        }
        assert!(last.0 <= 500);
    }
    let (e, used) = error.expect("the run stopped");
    match e {
        SimError::Diverged {
            cause: Divergence::StepLimit { max_steps: 500 },
            value,
            ..
        } => {
            // the failing sample did exactly the cap's work, and no more
            assert_eq!(used, 500);
            assert!(value.is_finite());
        }
        // or the state overflowed first: also a typed divergence, within the cap
        SimError::Diverged {
            cause: Divergence::NotFinite,
            ..
        } => assert!(used <= 500),
        e => panic!("{e:?}"),
    }
    assert!(e.to_string().contains("diverged"), "{e}");
}

#[test]
fn max_steps_and_error_bound_are_validated_and_bound_the_substep() {
    let bad = |s: SimSettings<2>| {
        ClosedLoop::from_config(
            &RegulatorConfig::paper(),
            light_arm(),
            &SensorConfig::default(),
            &ActuatorConfig::default(),
            &s,
        )
        .unwrap_err()
        .to_string()
    };
    let msg = bad(SimSettings {
        max_steps: 0,
        ..SimSettings::default()
    });
    assert!(msg.contains("[simulation] max_steps"), "{msg}");
    for b in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let msg = bad(SimSettings {
            error_bound: b,
            ..SimSettings::default()
        });
        assert!(msg.contains("[simulation] error_bound"), "{msg}");
    }
    // fixed RK4: 10^6 substeps per 1 ms period is more than the default 10^5
    let msg = bad(SimSettings::default().fixed_rk4(1e-9));
    assert!(
        msg.contains("[simulation] substep = 0.000000001") && msg.contains("max_steps"),
        "{msg}"
    );
    // and a substep longer than the period is refused, not silently clamped to T
    let msg = bad(SimSettings::default().fixed_rk4(1.0));
    assert!(msg.contains("longer than the sample period"), "{msg}");
    // a bare RobotSim refuses such a step before doing any work
    let mut sim = RobotSim::new(light_arm(), PlantState::default())
        .unwrap()
        .with_substep(1e-9)
        .unwrap()
        .with_max_steps(1000)
        .unwrap();
    let e = sim.advance(&Vector::<2>::new(1.0, 1.0), 1e-3).unwrap_err();
    assert!(
        matches!(
            e,
            SimError::Diverged {
                cause: Divergence::StepLimit { max_steps: 1000 },
                ..
            }
        ),
        "{e:?}"
    );
    assert_eq!(sim.steps(), 0);
}

static BEFORE: AtomicBool = AtomicBool::new(false);

#[test]
fn a_set_interrupt_flag_abandons_the_step_before_any_integration() {
    let mut cl = closed_loop(&SimSettings::default()).with_interrupt(&BEFORE);
    for _ in 0..3 {
        cl.step().unwrap();
    }
    let (x, steps) = (cl.robot().state(), cl.robot().steps());
    BEFORE.store(true, Ordering::Relaxed);
    let e = cl.step().unwrap_err();
    assert_eq!(e, SimError::Interrupted { t: 3e-3 });
    assert_eq!(cl.robot().state(), x);
    assert_eq!(cl.robot().steps(), steps);
    BEFORE.store(false, Ordering::Relaxed);
}

static FROM_THREAD: AtomicBool = AtomicBool::new(false);

/// One `advance` of 10^13 RK4 substeps (it would take days), interrupted from another
/// thread: it returns `Interrupted` with the state as it was.
#[test]
fn an_interrupt_from_another_thread_stops_one_long_advance() {
    let x0 = PlantState {
        q: Vector::<2>::new(0.3, -0.2),
        dq: Vector::<2>::new(1.0, 0.5),
    };
    let mut sim = RobotSim::new(light_arm(), x0)
        .unwrap()
        .with_integrator(Integrator::FixedRk4 { substep: 1e-9 })
        .unwrap()
        .with_interrupt(&FROM_THREAD);
    let setter = std::thread::spawn(|| {
        std::thread::sleep(std::time::Duration::from_millis(50));
        FROM_THREAD.store(true, Ordering::Relaxed);
    });
    let e = sim.advance(&Vector::<2>::new(1.0, 0.1), 1e4).unwrap_err();
    setter.join().unwrap();
    assert_eq!(e, SimError::Interrupted { t: 0.0 });
    assert_eq!(sim.state(), x0);
    // it was inside the integration, and far from its end
    assert!(sim.steps() > 0 && sim.steps() < 10_000_000_000_000);
    // the adaptive integrator polls the flag too
    let mut adaptive = RobotSim::new(light_arm(), x0)
        .unwrap()
        .with_integrator(Integrator::default())
        .unwrap()
        .with_interrupt(&FROM_THREAD);
    let e = adaptive
        .advance(&Vector::<2>::new(1.0, 0.1), 1e-3)
        .unwrap_err();
    assert_eq!(e, SimError::Interrupted { t: 0.0 });
    assert_eq!(adaptive.steps(), 0);
}
