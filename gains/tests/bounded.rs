//! Bounded work of the gain studies (issue 19): a settling-time design that cannot meet its
//! target ends after a bounded search and says so, studies beyond the caps of
//! `ofpid_gains::limits` are refused before they run, and a Monte Carlo run that diverges is
//! a run that did not converge, not an error.

use ofpid_core::{RegulatorConfig, Vector};
use ofpid_gains::bounds::{paper_arm_without_coulomb, SETTLING_ITERATIONS};
use ofpid_gains::{
    design_for_settling, monte_carlo, tradeoff, DesignError, MonteCarloSpec, Wishes,
};
use ofpid_plant::{Divergence, SimError, SimSettings};

fn wishes() -> Wishes<2> {
    let cfg = RegulatorConfig::<2>::paper();
    Wishes::new(cfg.setpoint, Vector::<2>::repeat(1.0))
}

/// Short runs: the search's simulations are 1 s each (the target's 3 x is shorter).
fn short() -> SimSettings<2> {
    SimSettings {
        duration: 1.0,
        ..SimSettings::default()
    }
}

/// A 1 ms settling time at T = 1 ms asks for a stiffness the sampled loop cannot carry: the
/// first design's simulation diverges, which ends the search with that design, not met.
#[test]
fn an_impossible_settling_target_ends_the_search_with_a_divergence() {
    let arm = paper_arm_without_coulomb();
    let r = design_for_settling(&arm, &wishes(), 1e-3, &short(), 31).unwrap();
    assert!(!r.met);
    assert!(r.iterations >= 1 && r.iterations <= SETTLING_ITERATIONS);
    assert_eq!(r.settle, None);
    match r.diverged {
        Some(SimError::Diverged { t, cause, .. }) => {
            assert!(t <= r.simulated + 1e-12 && t < 1.0, "{t}");
            assert!(
                matches!(
                    cause,
                    Divergence::StepLimit { .. }
                        | Divergence::ErrorBound { .. }
                        | Divergence::NotFinite
                        | Divergence::StepCollapse { .. }
                ),
                "{cause:?}"
            );
        }
        other => panic!("want a divergence, got {other:?}"),
    }
}

/// A target the search can reach returns at once, met, with no divergence.
#[test]
fn a_reachable_target_is_met() {
    let arm = paper_arm_without_coulomb();
    let mut s = short();
    s.duration = 10.0;
    let r = design_for_settling(&arm, &wishes(), 5.0, &s, 31).unwrap();
    assert!(r.met && r.diverged.is_none(), "{:?}", r.settle);
    assert!(r.settle.unwrap() <= 5.0);
}

#[test]
fn studies_beyond_the_work_cap_are_refused_before_they_run() {
    let arm = paper_arm_without_coulomb();
    // 8 designs x 3 x 10^6 s at 1 ms: refused, whatever the duration asked
    match design_for_settling(&arm, &wishes(), 1e6, &short(), 31) {
        Err(DesignError::TooLarge(e)) => {
            assert_eq!((e.what, e.value), ("settle", 1e6));
            assert!(e.amount > e.cap);
        }
        other => panic!("{other:?}"),
    }
    // one row of 10^7 s
    let s = SimSettings {
        duration: 1e7,
        ..SimSettings::default()
    };
    let stiffness = [Vector::<2>::new(155.0, 155.0)];
    match tradeoff(&arm, &wishes(), &stiffness, &s, 31, &|| ()) {
        Err(DesignError::TooLarge(e)) => assert_eq!(e.what, "duration"),
        other => panic!("{other:?}"),
    }
    // 10^5 runs of 10^5 s
    let spec = MonteCarloSpec {
        runs: 100_000,
        horizon: 1e5,
        ..MonteCarloSpec::default()
    };
    let e = monte_carlo(&RegulatorConfig::paper(), &arm, &spec, &|| ()).unwrap_err();
    assert!(e.to_string().contains("[montecarlo] horizon"), "{e}");
}

/// Gains so absurd that the first torque (10^150 N m) overflows the arm's state within one
/// integration step: every run diverges and is reported as not converged (infinite final
/// error, stopped at the sample it diverged in); the study itself succeeds.
#[test]
fn diverging_monte_carlo_runs_are_not_converged_runs() {
    let arm = paper_arm_without_coulomb();
    let absurd = RegulatorConfig {
        kp: Vector::<2>::new(1e150, 1e150),
        ..RegulatorConfig::paper()
    };
    let spec = MonteCarloSpec {
        runs: 4,
        horizon: 5.0,
        ..MonteCarloSpec::default()
    };
    let mc = monte_carlo(&absurd, &arm, &spec, &|| ()).unwrap();
    assert_eq!(mc.converged, 0);
    for r in &mc.runs {
        assert!(!r.result.converged && r.result.settle.is_none());
        assert!(r.result.final_error.is_infinite(), "{r:?}");
        assert!(r.result.stopped_at < 0.01, "{r:?}");
    }
    // the worst case is a diverged run
    assert!(mc.worst_run().result.final_error.is_infinite());
}
