//! Caps on the work one command may ask for, checked before anything is allocated or run,
//! so that a mistyped size is a sentence, not an 80 GB allocation or a run of days.
//!
//! * [`MAX_GRID_STATES`]: a grid over the torus for the bounds of `M` and `C` has
//!   `points^N` states (kept in memory): at most 10^6 (1000 points per joint for two joints).
//! * [`MAX_RANDOM_STATES`]: random states for an estimate (`samples`): at most 10^6.
//! * [`MAX_STUDY_WORK`]: the simulations of one study (Monte Carlo runs, trade-off rows, the
//!   iterations of a settling-time design) take at most 10^9 units of work in all, a unit
//!   being one closed-loop sample times the RK4 substeps per sample period (1 for the
//!   adaptive integrator): 10^6 s of simulated time at `T = 1 ms`, about as many seconds of
//!   computing. The simulations stream their metrics, so memory does not grow with it.
//!
//! Each simulation is bounded on its own too: `[simulation] max_steps` integrator steps per
//! sample period and `error_bound` (`ofpid_plant::SimSettings`) stop a diverging run.

use crate::sampling::{Basis, Sampling};
use ofpid_plant::{IntegratorKind, SimSettings};

/// Most states of a grid over the torus (`points^N`).
pub const MAX_GRID_STATES: f64 = 1e6;

/// Most random states of a sampled estimate.
pub const MAX_RANDOM_STATES: usize = 1_000_000;

/// Most work of the simulations of one study: closed-loop samples times RK4 substeps per
/// sample period (1 for the adaptive integrator).
pub const MAX_STUDY_WORK: f64 = 1e9;

/// A request beyond one of the caps of this module.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error(
    "{what} = {value}: {amount:.3e} {unit}, more than the {cap:.0e} one command may take ({hint})"
)]
pub struct TooLarge {
    /// The setting that asks for it, e.g. `points`, `horizon`.
    pub what: &'static str,
    /// Its value.
    pub value: f64,
    /// What it amounts to, in `unit`.
    pub amount: f64,
    /// The cap, in `unit`.
    pub cap: f64,
    /// What is counted, e.g. `grid states`.
    pub unit: &'static str,
    /// How to stay within the cap.
    pub hint: &'static str,
}

/// Checks the states `sampling` evaluates for `N` joints: the grid's `points^N` or the
/// random `samples`.
pub fn check_sampling<const N: usize>(sampling: &Sampling) -> Result<(), TooLarge> {
    match sampling.basis::<N>() {
        Basis::Grid { points } => {
            let states = crate::sampling::grid_size::<N>(points);
            if states > MAX_GRID_STATES {
                return Err(TooLarge {
                    what: "points",
                    value: points as f64,
                    amount: states,
                    cap: MAX_GRID_STATES,
                    unit: "grid states over the torus (points^joints)",
                    hint: "at most 1000 points per joint for two joints",
                });
            }
        }
        Basis::Sampled { samples, .. } => check_samples(samples)?,
    }
    // the random states stand by for (23)/(24) of more than two joints too
    check_samples(sampling.samples)
}

fn check_samples(samples: usize) -> Result<(), TooLarge> {
    if samples > MAX_RANDOM_STATES {
        return Err(TooLarge {
            what: "samples",
            value: samples as f64,
            amount: samples as f64,
            cap: MAX_RANDOM_STATES as f64,
            unit: "random states",
            hint: "fewer random states",
        });
    }
    Ok(())
}

/// Work of one simulation of `duration` (s) at period `period` (s) with `settings`'
/// integrator: samples times RK4 substeps per period (1 for the adaptive integrator).
pub fn simulation_work<const N: usize>(
    settings: &SimSettings<N>,
    duration: f64,
    period: f64,
) -> f64 {
    let samples = (duration / period).round() + 1.0;
    let per_sample = match settings.integrator {
        IntegratorKind::Adaptive => 1.0,
        IntegratorKind::FixedRk4 => (period / settings.substep).ceil().max(1.0),
    };
    samples * per_sample
}

/// Checks the work of `count` simulations of `duration` (s) each (see [`simulation_work`]);
/// `what` and `value` name the setting that asks for it in the error.
pub fn check_study<const N: usize>(
    what: &'static str,
    value: f64,
    count: usize,
    settings: &SimSettings<N>,
    duration: f64,
    period: f64,
) -> Result<(), TooLarge> {
    let work = count as f64 * simulation_work(settings, duration, period);
    // NaN (a bad duration) is left to the settings' own validation
    if work > MAX_STUDY_WORK {
        return Err(TooLarge {
            what,
            value,
            amount: work,
            cap: MAX_STUDY_WORK,
            unit: "closed-loop samples x RK4 substeps per sample in all",
            hint: "a shorter duration, fewer runs or rows, a longer substep, or shards on several machines",
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids_and_samples_beyond_the_caps_are_refused() {
        assert!(check_sampling::<2>(&Sampling::new(1000)).is_ok());
        let e = check_sampling::<2>(&Sampling::new(100_000)).unwrap_err();
        assert_eq!(e.what, "points");
        assert_eq!(e.amount, 1e10);
        let msg = e.to_string();
        assert!(
            msg.starts_with("points = 100000: 1.000e10 grid states"),
            "{msg}"
        );
        // more joints than a grid affords: the random states are counted instead
        assert!(check_sampling::<6>(&Sampling::new(181)).is_ok());
        let e = check_sampling::<6>(&Sampling::sampled(2_000_000, 1)).unwrap_err();
        assert_eq!((e.what, e.value), ("samples", 2e6));
        assert!(check_sampling::<2>(&Sampling {
            samples: 2_000_000,
            ..Sampling::new(181)
        })
        .is_err());
    }

    #[test]
    fn study_work_counts_samples_and_substeps() {
        let adaptive = SimSettings::<2>::default();
        assert_eq!(simulation_work(&adaptive, 10.0, 1e-3), 10_001.0);
        let fixed = adaptive.fixed_rk4(1e-5);
        assert_eq!(simulation_work(&fixed, 10.0, 1e-3), 1_000_100.0);
        // the Monte Carlo defaults are far within the cap, 10^6 s of one run is not
        let mc = adaptive.fixed_rk4(1e-3);
        assert!(check_study("horizon", 120.0, 200, &mc, 120.0, 1e-3).is_ok());
        let e = check_study("duration", 1e6, 1, &adaptive, 1e6, 1e-3).unwrap_err();
        assert!(e.to_string().contains("duration = 1000000"), "{e}");
        assert!(check_study("substep", 1e-8, 200, &adaptive.fixed_rk4(1e-8), 120.0, 1e-3).is_err());
    }
}
