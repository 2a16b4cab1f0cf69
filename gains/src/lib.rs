//! `ofpid-gains`: gain certification for the ofpid regulator, in one place.
//!
//! Su, Müller and Zheng prove global asymptotic stability of the regulator of `ofpid-core`
//! under conditions (20)-(24) on the gains and a few bounds of the robot's dynamics. This
//! crate holds everything offline about them:
//!
//! * [`lemma`]: the constants of Lemma 1 of the saturated function.
//! * [`conditions`]: the inputs (robot bounds, gravity), the checker of (20)-(24) and its
//!   verdict ([`Conditions::certified`]).
//! * [`grid`]: (23)/(24) evaluated on a grid of `dq` with an analytic tail.
//! * [`mod@design`]: the gain designer, which returns certified gains or a typed [`DesignError`].
//! * [`bounds`]: the robot bounds sampled from an [`ofpid_plant::Plant`], and checking and
//!   designing for a plant (with a simulated settling-time target).
//! * [`refine`]: the local refinement (pattern search) of a sampled extreme.
//! * [`sampled`]: the loop as it runs, sampled at `T` with the torque held: the discrete
//!   closed loop linearised at `q_d` (and frozen along the move), its spectral radius and the
//!   largest stable sample period. The paper's conditions are for continuous time.
//! * [`period`]: gains for the `T` they will run at: the designer inside a bounded search
//!   that also asks the sampled-data loop and a simulation of the move with the torque limits.
//! * [`sampling`]: grid or random states for `N` joints, and the label every output carries
//!   ([`Basis`], [`Evidence`]): a sampled estimate is not a certificate.
//! * [`studies`]: the Monte Carlo of global convergence (on all cores, reproducible per-run
//!   seeds) and the stiffness trade-off, as functions that return their data.
//! * [`shards`]: a Monte Carlo study split over machines (shard `K/N`), its runs as JSON
//!   lines, and the merge of the parts into the result of one unsharded run.
//! * [`limits`]: the caps on grid states, random states and the simulated work of a study,
//!   checked before anything is allocated or run.
//!
//! `ofpid-core` keeps only the control law; `ofpid-plant` only the robot and the simulation.
//! Units throughout: rad, rad/s, N m, s.

pub mod bounds;
pub mod conditions;
pub mod design;
pub mod grid;
pub mod lemma;
pub mod limits;
pub mod period;
pub mod refine;
pub mod sampled;
pub mod sampling;
pub mod shards;
pub mod studies;

pub use bounds::{
    arm_bounds_analytic, check_plant, design_for_settling, design_plant, gravity_jacobian,
    sampled_bounds, GravityGradient, PlantGravity, SampledBounds, SettlingDesign,
};
pub use conditions::{
    c0, check, lipschitz_in_s, Condition, Conditions, Gravity, GravityBounds, GravityModel,
    RobotBounds, MAX_JOINTS,
};
pub use design::{design, settle_estimate, Binding, Design, DesignError, KpOrder, Wishes};
pub use grid::{
    for_each_index, gravity_conditions, gravity_conditions_with, gravity_stats, gravity_stats_for,
    gravity_stats_sampled, tail_radius, GravityCheck, GravityEval, GravityProof, GravityStats,
    GridSpec,
};
pub use lemma::{lemma1, Lemma1};
pub use sampled::{
    analyse as analyse_sampled, largest_stable_period, LargestPeriod, Linearisation,
    SampledAnalysis, SampledError, SampledPoint, Where,
};
pub use sampling::{Basis, Evidence, Sampling};
pub use studies::{
    convergence_run, monte_carlo, monte_carlo_runs, run_initial_state, run_seed, tradeoff,
    ConvergenceRun, MonteCarlo, MonteCarloSpec, TradeoffRow,
};

use ofpid_core::ConfigError;

/// A refused scalar setting (no joint).
pub(crate) fn scalar_error(field: &'static str, value: f64, reason: &'static str) -> ConfigError {
    ConfigError {
        field,
        joint: None,
        value,
        reason,
    }
}

#[cfg(test)]
pub(crate) mod testing {
    //! Test fixtures shared by the modules' unit tests.
    use crate::conditions::GravityModel;
    use ofpid_core::Vector;

    /// A one-joint "arm" with gravity g sin q, checked by hand.
    pub struct Pendulum(pub f64);
    impl GravityModel<1> for Pendulum {
        fn gravity(&self, q: &Vector<1>) -> Vector<1> {
            Vector::<1>::new(self.0 * q[0].sin())
        }
        fn potential(&self, q: &Vector<1>) -> f64 {
            -self.0 * q[0].cos()
        }
        fn potential_degrees(&self) -> Option<[u32; 1]> {
            Some([1])
        }
    }
}
