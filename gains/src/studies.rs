//! Studies of certified (or any) gains on a plant, as library functions that return their
//! data; the `ofpid gains` command only prints it.
//!
//! * [`convergence_run`]: one closed-loop run from an arbitrary initial state, without a trace.
//! * [`monte_carlo`]: many random initial states (positions uniform on `[-pi, pi)^N` rad,
//!   velocities uniform on `[-v, v]^N` rad/s), on all cores with rayon. Run `i` draws its
//!   initial state from its own seed [`run_seed`]`(seed, i)`, so the result does not depend on
//!   the number of threads and any single run can be reproduced ([`run_initial_state`]).
//! * [`tradeoff`]: certified gains for a list of stiffnesses, each simulated for the nominal
//!   move: settling time against peak torque.
//!
//! Units: rad, rad/s, N m, s.

use crate::design::{Design, DesignError, Wishes};
use ofpid_core::{ConfigError, RegulatorConfig};
use ofpid_plant::{
    simulate_metrics, ActuatorConfig, ClosedLoop, Metrics, Plant, PlantState, SensorConfig,
    SimError, SimSettings, Vector,
};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Outcome of one closed-loop run from an arbitrary initial state ([`convergence_run`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConvergenceRun<const N: usize> {
    /// Initial positions (rad) and velocities (rad/s).
    pub initial: PlantState<N>,
    /// `|q - q_d| < tol` on every joint from `settle` on, up to the end of the run.
    pub converged: bool,
    /// Time after which `max_i |q_i - q_d,i| < tol` held for the rest of the run (s).
    pub settle: Option<f64>,
    /// Largest `|q_i - q_d,i|` at the end of the run (rad); infinite for a run stopped as
    /// diverged (`[simulation] error_bound` or `max_steps`, see [`convergence_run`]).
    pub final_error: f64,
    /// Where the run ended (s): the horizon, or earlier at rest at the equilibrium.
    pub stopped_at: f64,
    /// Largest commanded `|tau_i|` (N m).
    pub peak_torque: f64,
}

/// Runs `cfg` on `plant` from `initial` (the regulator's filter starts from the first
/// measurement, `v(0) = 0`) for at most `horizon` seconds with fixed RK4 substep `substep`, without
/// storing a trace. It stops early once the robot is at rest at the equilibrium, i.e.
/// `|dq| < tol/10`, `|q'| < tol/10` rad/s and `|tau - G(q)| < 1e-3 (1 + |G(q)|)` N m on every
/// joint: there the linearisation's exponential stability keeps it within `tol`.
///
/// A run that diverges (an error beyond the default `[simulation] error_bound`, more
/// integrator steps per sample than the default `max_steps`, a state no longer finite) is
/// not an error: it is a run that did not converge, with an infinite `final_error` and
/// `stopped_at` the time it was stopped.
pub fn convergence_run<P: Plant<N>, const N: usize>(
    cfg: &RegulatorConfig<N>,
    plant: P,
    initial: PlantState<N>,
    horizon: f64,
    substep: f64,
    tol: f64,
) -> Result<ConvergenceRun<N>, SimError> {
    let settings = SimSettings {
        duration: horizon,
        initial_q: initial.q,
        initial_dq: initial.dq,
        ..SimSettings::default()
    }
    .fixed_rk4(substep);
    let mut cl = ClosedLoop::from_config(
        cfg,
        plant,
        &SensorConfig::default(),
        &ActuatorConfig::default(),
        &settings,
    )?;
    let samples = (horizon / cl.period()).round() as usize;
    let mut last_out = Some(0.0);
    let mut peak: f64 = 0.0;
    let mut err: f64 = f64::INFINITY;
    let mut t_end = 0.0;
    for _ in 0..=samples {
        let x = match cl.step() {
            Ok(x) => x,
            Err(SimError::Diverged { t, .. }) => {
                return Ok(ConvergenceRun {
                    initial,
                    converged: false,
                    settle: None,
                    final_error: f64::INFINITY,
                    stopped_at: t,
                    peak_torque: peak,
                });
            }
            Err(e) => return Err(e),
        };
        let e = x.error().abs().max();
        err = e;
        t_end = x.t;
        peak = peak.max(x.tau.abs().max());
        if e.is_nan() || e >= tol {
            last_out = if e.is_finite() {
                Some(x.t + cl.period())
            } else {
                None
            };
            if !e.is_finite() || x.dq.abs().max() > 1e4 {
                break;
            }
            continue;
        }
        if e < 0.1 * tol && x.dq.abs().max() < 0.1 * tol {
            let g = cl.robot().plant().gravity(&x.q);
            let resid = (x.tau - g).abs().max();
            if resid < 1e-3 * (1.0 + g.abs().max()) {
                break;
            }
        }
    }
    let converged = err < tol && last_out.is_some();
    Ok(ConvergenceRun {
        initial,
        converged,
        settle: if converged { last_out } else { None },
        final_error: err,
        stopped_at: t_end,
        peak_torque: peak,
    })
}

/// Settings of [`monte_carlo`]; the defaults are those of `ofpid gains montecarlo`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarloSpec {
    /// Number of random initial states (`> 0`).
    pub runs: usize,
    /// Seed of the whole study; run `i` uses [`run_seed`]`(seed, i)`.
    pub seed: u64,
    /// Largest initial speed per joint (rad/s).
    pub max_speed: f64,
    /// Simulated horizon per run (s).
    pub horizon: f64,
    /// RK4 substep (s).
    pub substep: f64,
    /// Convergence tolerance on `|q - q_d|` (rad).
    pub tol: f64,
}

impl Default for MonteCarloSpec {
    fn default() -> Self {
        Self {
            runs: 200,
            seed: 1,
            max_speed: 10.0,
            horizon: 120.0,
            substep: 1e-3,
            tol: 1e-3,
        }
    }
}

impl MonteCarloSpec {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.runs == 0 {
            return Err(crate::scalar_error("runs", 0.0, "must be > 0"));
        }
        for (field, x) in [
            ("max_speed", self.max_speed),
            ("horizon", self.horizon),
            ("substep", self.substep),
            ("tol", self.tol),
        ] {
            let ok = x.is_finite() && (x > 0.0 || (field == "max_speed" && x == 0.0));
            if !ok {
                return Err(crate::scalar_error(field, x, "must be finite and > 0"));
            }
        }
        Ok(())
    }
}

/// The seed of run `index` of a study with seed `seed` (a SplitMix64 step of both), so that
/// runs are independent of each other and of the order in which threads take them.
pub fn run_seed(seed: u64, index: usize) -> u64 {
    let mut z = seed.wrapping_add(
        (index as u64)
            .wrapping_add(1)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15),
    );
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The initial state of a run with seed `run_seed`: `q_j` uniform on `[-pi, pi)` rad, then
/// `q'_j` uniform on `[-max_speed, max_speed]` rad/s (PCG64).
pub fn run_initial_state<const N: usize>(run_seed: u64, max_speed: f64) -> PlantState<N> {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(run_seed);
    let pi = std::f64::consts::PI;
    let q = Vector::<N>::from_fn(|_, _| rng.gen_range(-pi..pi));
    let dq = Vector::<N>::from_fn(|_, _| rng.gen_range(-max_speed..=max_speed));
    PlantState { q, dq }
}

/// One run of a [`monte_carlo`] study.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonteCarloRun<const N: usize> {
    /// Position of the run in the study (0-based).
    pub index: usize,
    /// Its seed, [`run_seed`]`(spec.seed, index)`; [`run_initial_state`] gives its initial state.
    pub seed: u64,
    /// What happened: initial state, converged, settling time, final error, peak torque.
    pub result: ConvergenceRun<N>,
}

/// The result of [`monte_carlo`]: every run in index order and the aggregate figures.
#[derive(Debug, Clone, PartialEq)]
pub struct MonteCarlo<const N: usize> {
    /// The settings used.
    pub spec: MonteCarloSpec,
    /// Every run, in index order.
    pub runs: Vec<MonteCarloRun<N>>,
    /// How many runs converged to `spec.tol`.
    pub converged: usize,
    /// Index of the slowest converged run (largest settling time), if any converged.
    pub slowest: Option<usize>,
    /// Index of the worst case: the non-converged run with the largest final error (a
    /// diverged run counts as infinite) if any run failed, else the slowest converged run.
    pub worst: usize,
    /// Largest commanded `|tau_i|` over all runs (N m).
    pub peak_torque: f64,
}

impl<const N: usize> MonteCarlo<N> {
    /// `true` if every run converged.
    pub fn all_converged(&self) -> bool {
        self.converged == self.runs.len()
    }
    /// The worst case (see [`MonteCarlo::worst`]).
    pub fn worst_run(&self) -> &MonteCarloRun<N> {
        &self.runs[self.worst]
    }
    /// The slowest converged run, if any.
    pub fn slowest_run(&self) -> Option<&MonteCarloRun<N>> {
        self.slowest.map(|i| &self.runs[i])
    }
    /// The runs that did not converge, in index order.
    pub fn failures(&self) -> impl Iterator<Item = &MonteCarloRun<N>> {
        self.runs.iter().filter(|r| !r.result.converged)
    }
}

/// Runs `cfg` on `plant` from `spec.runs` random initial states ([`run_initial_state`] with
/// the per-run seeds) in parallel on rayon's pool, each with [`convergence_run`]. `progress`
/// is called once per finished run (from any thread). The result is the same whatever the
/// number of threads. A study beyond [`crate::limits::MAX_STUDY_WORK`] is refused
/// (`montecarlo` section, `horizon` field) before any run.
pub fn monte_carlo<P, const N: usize>(
    cfg: &RegulatorConfig<N>,
    plant: &P,
    spec: &MonteCarloSpec,
    progress: &(dyn Fn() + Sync),
) -> Result<MonteCarlo<N>, SimError>
where
    P: Plant<N> + Clone + Send + Sync,
{
    let fixed = SimSettings::<N>::default().fixed_rk4(spec.substep);
    if crate::limits::check_study(
        "horizon",
        spec.horizon,
        spec.runs,
        &fixed,
        spec.horizon,
        cfg.sample_period,
    )
    .is_err()
    {
        return Err(SimError::Config {
            section: "montecarlo",
            error: crate::scalar_error(
                "horizon",
                spec.horizon,
                "runs x horizon / T x substeps per period is more than the 10^9 one study may take",
            ),
        });
    }
    let runs = monte_carlo_runs(cfg, plant, spec, 0..spec.runs, progress)?;
    Ok(MonteCarlo::from_runs(*spec, runs))
}

/// The runs `indices` (each `< spec.runs`) of the study [`monte_carlo`] runs, in parallel on
/// rayon's pool, in the order of `indices`: run `i` is the same whichever other runs are
/// computed with it, so a study can be split over machines ([`crate::shards`]). `progress` is
/// called once per finished run. The caller checks the work of the runs it asks for
/// ([`crate::limits::check_study`]; only it knows how many `indices` holds).
pub fn monte_carlo_runs<P, const N: usize>(
    cfg: &RegulatorConfig<N>,
    plant: &P,
    spec: &MonteCarloSpec,
    indices: impl IntoParallelIterator<Item = usize>,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<MonteCarloRun<N>>, SimError>
where
    P: Plant<N> + Clone + Send + Sync,
{
    spec.validate().map_err(SimError::config("montecarlo"))?;
    indices
        .into_par_iter()
        .map(|index| {
            debug_assert!(index < spec.runs);
            let seed = run_seed(spec.seed, index);
            let x0 = run_initial_state(seed, spec.max_speed);
            let result =
                convergence_run(cfg, plant.clone(), x0, spec.horizon, spec.substep, spec.tol);
            progress();
            result.map(|result| MonteCarloRun {
                index,
                seed,
                result,
            })
        })
        .collect()
}

impl<const N: usize> MonteCarlo<N> {
    /// The study of `spec` from its runs (every index `0..spec.runs` once, in index order):
    /// counts the converged runs and finds the slowest and the worst (see the fields).
    pub fn from_runs(spec: MonteCarloSpec, runs: Vec<MonteCarloRun<N>>) -> Self {
        let converged = runs.iter().filter(|r| r.result.converged).count();
        let slowest = runs
            .iter()
            .filter(|r| r.result.converged)
            .max_by(|x, y| {
                x.result
                    .settle
                    .partial_cmp(&y.result.settle)
                    .unwrap_or(std::cmp::Ordering::Equal)
            })
            .map(|r| r.index);
        let error = |r: &MonteCarloRun<N>| {
            let e = r.result.final_error;
            if e.is_nan() {
                f64::INFINITY
            } else {
                e
            }
        };
        let worst_failure = runs
            .iter()
            .filter(|r| !r.result.converged)
            .max_by(|x, y| error(x).total_cmp(&error(y)))
            .map(|r| r.index);
        let worst = worst_failure.or(slowest).unwrap_or(0);
        let peak_torque = runs
            .iter()
            .map(|r| r.result.peak_torque)
            .fold(0.0, f64::max);
        MonteCarlo {
            spec,
            runs,
            converged,
            slowest,
            worst,
            peak_torque,
        }
    }
}

/// One row of [`tradeoff`]: a certified design for a wished stiffness and its nominal move.
#[derive(Debug, Clone, PartialEq)]
pub struct TradeoffRow<const N: usize> {
    /// The wished stiffness `Kp + Ki` per joint (N m/rad).
    pub stiffness: Vector<N>,
    /// The certified design (its stiffness may be raised where (23)/(24) force it).
    pub design: Design<N>,
    /// Metrics of the simulated nominal move (no noise, ideal actuator): peak torque (N m),
    /// settling times (s).
    pub metrics: Metrics<N>,
}

/// Certified gains ([`crate::bounds::design_plant`] with bounds sampled on `points` per joint)
/// for each wished stiffness, each simulated with `settings` on `plant` as given (noise-free
/// sensor, ideal actuator), in parallel; rows in the order of `stiffness`. `progress` is called
/// once per finished row. Any design that cannot be certified is an error, and so is a
/// simulation that diverges. The simulations keep no trace (their metrics are computed as
/// they run), and more work than [`crate::limits::MAX_STUDY_WORK`] is refused before any.
pub fn tradeoff<P, const N: usize>(
    plant: &P,
    wishes: &Wishes<N>,
    stiffness: &[Vector<N>],
    settings: &SimSettings<N>,
    points: usize,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<TradeoffRow<N>>, DesignError>
where
    P: Plant<N> + Clone + Send + Sync,
{
    crate::limits::check_study(
        "duration",
        settings.duration,
        stiffness.len(),
        settings,
        settings.duration,
        wishes.sample_period,
    )?;
    stiffness
        .par_iter()
        .map(|k| {
            let mut w = *wishes;
            w.stiffness = Some(*k);
            let (_, design) = crate::bounds::design_plant(plant, &w, points)?;
            let metrics = simulate_metrics(
                &design.config,
                plant.clone(),
                &SensorConfig::default(),
                &ActuatorConfig::default(),
                settings,
                &|_| (),
            )?;
            progress();
            Ok(TradeoffRow {
                stiffness: *k,
                design,
                metrics,
            })
        })
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::bounds::paper_arm_without_coulomb;
    use crate::sampling::Evidence;
    use ofpid_plant::{ChainSpec, UrdfChain, UrdfPlant};

    /// The first three joints of plant-model/data/six.urdf (a made-up arm, every joint
    /// damped), without Coulomb friction.
    pub(crate) fn three_joint_plant() -> UrdfPlant<3> {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../plant-model/data/six.urdf");
        let spec = ChainSpec {
            base: None,
            tip: Some("l2".to_string()),
        };
        UrdfPlant::<3>::new(&UrdfChain::from_file(path, &spec).unwrap()).unwrap()
    }

    /// Gains for [`three_joint_plant`] designed on sampled bounds (three joints: an estimate).
    pub(crate) fn three_joint_gains() -> RegulatorConfig<3> {
        let plant = three_joint_plant();
        let mut w = Wishes::new(Vector::<3>::new(0.3, -0.2, 0.4), Vector::<3>::repeat(1.0));
        w.stiffness = Some(Vector::<3>::repeat(80.0));
        let (_, d) = crate::bounds::design_plant(&plant, &w, 91).unwrap();
        assert_eq!(d.conditions.evidence, Evidence::Estimate);
        d.config
    }

    #[test]
    fn monte_carlo_of_three_joints_draws_three_joint_states_on_any_thread_count() {
        let plant = three_joint_plant();
        let cfg = three_joint_gains();
        let spec = MonteCarloSpec {
            runs: 4,
            seed: 5,
            max_speed: 2.0,
            horizon: 1.0,
            ..MonteCarloSpec::default()
        };
        let on = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| monte_carlo(&cfg, &plant, &spec, &|| ()).unwrap())
        };
        let one = on(1);
        assert_eq!(one, on(2));
        assert_eq!(one.runs.len(), 4);
        for (i, r) in one.runs.iter().enumerate() {
            assert_eq!(r.seed, run_seed(5, i));
            let x = r.result.initial;
            assert_eq!(x, run_initial_state::<3>(r.seed, 2.0));
            assert!(x
                .q
                .iter()
                .all(|q| (-std::f64::consts::PI..std::f64::consts::PI).contains(q)));
            assert!(x.dq.iter().all(|v| v.abs() <= 2.0));
            // one second of a slow integral: a finite error and a torque were computed
            assert!(r.result.final_error.is_finite() && r.result.peak_torque > 0.0);
        }
        // three joints of one seed are three draws, not two padded
        assert_ne!(one.runs[0].result.initial.q[2], 0.0);
        assert_ne!(one.runs[0].result.initial.q, one.runs[1].result.initial.q);
    }

    #[test]
    fn tradeoff_of_three_joints_gives_rows_on_sampled_bounds() {
        let plant = three_joint_plant();
        let w = Wishes::new(Vector::<3>::new(0.3, -0.2, 0.4), Vector::<3>::repeat(1.0));
        let wished = [
            Vector::<3>::repeat(60.0),
            Vector::<3>::new(60.0, 90.0, 120.0),
        ];
        let settings = SimSettings::<3> {
            duration: 1.0,
            ..SimSettings::default()
        };
        let rows = tradeoff(&plant, &w, &wished, &settings, 91, &|| ()).unwrap();
        assert_eq!(rows.len(), 2);
        for (r, k) in rows.iter().zip(&wished) {
            assert_eq!(r.stiffness, *k);
            assert_eq!(r.design.conditions.evidence, Evidence::Estimate);
            let c = &r.design.config;
            // the stiffness is the wish, or raised where (23)/(24) force it
            for j in 0..3 {
                assert!(c.kp[j] + c.ki[j] >= k[j] - 1e-9, "{r:?}");
            }
            assert!(r.metrics.peak_torque.iter().all(|t| *t > 0.0));
        }
        assert_ne!(rows[0].design.config.kp, rows[1].design.config.kp);
    }

    #[test]
    fn convergence_run_converges_and_does_not_depend_on_the_substep() {
        let arm = paper_arm_without_coulomb();
        let cfg = RegulatorConfig::paper();
        let x0 = PlantState {
            q: Vector::<2>::new(2.0, -1.0),
            dq: Vector::<2>::new(5.0, -5.0),
        };
        let a = convergence_run(&cfg, arm, x0, 30.0, 1e-3, 1e-3).unwrap();
        let b = convergence_run(&cfg, arm, x0, 30.0, 1e-4, 1e-3).unwrap();
        assert!(a.converged && b.converged, "{a:?} {b:?}");
        let (ta, tb) = (a.settle.unwrap(), b.settle.unwrap());
        assert!((ta - tb).abs() <= 0.01, "{ta} vs {tb}");
        assert!(a.stopped_at < 30.0 && a.final_error < 1e-4, "{a:?}");
        // A regulator too weak to hold the arm (Kp + Ki = 1 against 40 N m of gravity) does not.
        let mut weak = cfg;
        weak.kp = Vector::<2>::new(0.5, 0.5);
        weak.ki = Vector::<2>::new(0.5, 0.5);
        let c = convergence_run(&weak, arm, x0, 5.0, 1e-3, 1e-3).unwrap();
        assert!(!c.converged && c.settle.is_none());
    }

    #[test]
    fn monte_carlo_is_reproducible_and_independent_of_the_thread_count() {
        let arm = paper_arm_without_coulomb();
        let cfg = RegulatorConfig::paper();
        let spec = MonteCarloSpec {
            runs: 6,
            seed: 3,
            horizon: 40.0,
            ..MonteCarloSpec::default()
        };
        let on = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| monte_carlo(&cfg, &arm, &spec, &|| ()).unwrap())
        };
        let one = on(1);
        let two = on(2);
        assert_eq!(one, two);
        assert_eq!(one.runs.len(), 6);
        for (i, r) in one.runs.iter().enumerate() {
            assert_eq!(r.index, i);
            assert_eq!(r.seed, run_seed(3, i));
            assert_eq!(r.result.initial, run_initial_state::<2>(r.seed, 10.0));
            let x = r.result.initial;
            assert!(x
                .q
                .iter()
                .all(|q| (-std::f64::consts::PI..std::f64::consts::PI).contains(q)));
            assert!(x.dq.iter().all(|v| v.abs() <= 10.0));
        }
        // distinct seeds give distinct states
        assert_ne!(one.runs[0].result.initial, one.runs[1].result.initial);
        // the paper's gains converge from these states; the worst case is the slowest run
        assert!(one.all_converged(), "{one:?}");
        assert_eq!(one.slowest, Some(one.worst));
        let slowest = one.worst_run().result.settle.unwrap();
        assert!(one.runs.iter().all(|r| r.result.settle.unwrap() <= slowest));
        assert_eq!(
            one.peak_torque,
            one.runs
                .iter()
                .map(|r| r.result.peak_torque)
                .fold(0.0, f64::max)
        );
        // a regulator too weak to hold the arm: the worst case is the largest final error
        let mut weak = cfg;
        weak.kp = Vector::<2>::new(0.5, 0.5);
        weak.ki = Vector::<2>::new(0.5, 0.5);
        let spec = MonteCarloSpec {
            horizon: 2.0,
            ..spec
        };
        let w = monte_carlo(&weak, &arm, &spec, &|| ()).unwrap();
        assert!(w.converged < w.runs.len());
        let e = w.worst_run().result.final_error;
        assert!(!w.worst_run().result.converged);
        assert!(w.failures().all(|r| r.result.final_error <= e));
        // zero runs is refused
        let none = MonteCarloSpec { runs: 0, ..spec };
        assert!(monte_carlo(&cfg, &arm, &none, &|| ()).is_err());
    }
}
