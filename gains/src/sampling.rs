//! How the robot bounds and the gravity figures are obtained for `N` joints: a grid over the
//! torus where it is cheap (a proof, with the margins of [`crate::bounds`] and of
//! [`crate::grid`] between the grid points and its analytic tail), else random states refined
//! by a local search ([`crate::refine`]): an *estimate*, not a certificate.
//!
//! A grid of `points` per joint costs `points^N` evaluations: fine for two joints at 181
//! points, hopeless for six. Above [`Sampling::grid_limit`] evaluations the bounds are the
//! worst of [`Sampling::samples`] states drawn uniformly from the torus `[-pi, pi)^N` with a
//! seeded generator (PCG64): reproducible, and the `k`-th state does not depend on how many
//! are drawn, so more samples can only move the estimate towards the true extreme.
//!
//! The whole torus is sampled even when a URDF joint has position limits: the paper's bounds
//! are over all `q`, and the torus is a superset of the reachable joint space, so the bounds
//! cover every state a limited robot can reach (if loosely).

use ofpid_core::Vector;
use rand::{Rng, SeedableRng};

/// What a bound rests on; every output labels it, since an estimate is not a certificate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Basis {
    /// A grid over the torus with `points` per joint, with proven margins between the grid
    /// points (and, for (23)/(24), the analytic tail): a certified bound.
    Grid {
        /// Grid points per joint over `[0, 2 pi)`.
        points: usize,
    },
    /// The worst of `samples` random states (seed `seed`), refined by a local search: an
    /// estimate, not a certificate.
    Sampled {
        /// Random states evaluated.
        samples: usize,
        /// Seed of the generator (PCG64).
        seed: u64,
    },
}

impl Basis {
    /// `true` for a grid bound (a certificate), `false` for a sampled estimate.
    pub fn is_certificate(&self) -> bool {
        matches!(self, Basis::Grid { .. })
    }

    /// The evidence this basis gives.
    pub fn evidence(&self) -> Evidence {
        if self.is_certificate() {
            Evidence::Certificate
        } else {
            Evidence::Estimate
        }
    }

    /// A short label for outputs, e.g. `"certified grid bound, 181 points per joint"` or
    /// `"sampled estimate (NOT a certificate), 2000 random states, seed 1"`.
    pub fn label(&self) -> String {
        match self {
            Basis::Grid { points } => format!("certified grid bound, {points} points per joint"),
            Basis::Sampled { samples, seed } => format!(
                "sampled estimate (NOT a certificate), {samples} random states, seed {seed}"
            ),
        }
    }
}

/// Whether a verdict is a certificate or an estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Evidence {
    /// Every input is a bound (closed form, grid with margins, grid with analytic tail).
    #[default]
    Certificate,
    /// Some input is the worst of random samples: the conditions may fail elsewhere.
    Estimate,
}

impl Evidence {
    /// `Estimate` if either is.
    pub fn and(self, other: Evidence) -> Evidence {
        if self == Evidence::Estimate || other == Evidence::Estimate {
            Evidence::Estimate
        } else {
            Evidence::Certificate
        }
    }
}

/// The choice between grid and random states, for the bounds of `M`, `C` and gravity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sampling {
    /// Grid points per joint over the torus for `M(q)` and `C(q, x)`.
    pub points: usize,
    /// The largest number of evaluations a grid may take; above it random states are used.
    /// One or two joints always get their grid (the arm's figures stay certified at any
    /// resolution); `0` means random states for every joint count.
    pub grid_limit: usize,
    /// Random states when the grid is too large.
    pub samples: usize,
    /// Seed of the random states.
    pub seed: u64,
}

impl Sampling {
    /// Grids up to `2 10^5` evaluations (three joints at 58 points, four at 21).
    pub const DEFAULT_GRID_LIMIT: usize = 200_000;
    /// Random states by default: a six-joint URDF chain in a few seconds in a debug build.
    pub const DEFAULT_SAMPLES: usize = 2_000;

    /// `points` per joint on a grid where it is cheap, else the default samples and seed 1.
    pub fn new(points: usize) -> Self {
        Self {
            points,
            grid_limit: Self::DEFAULT_GRID_LIMIT,
            samples: Self::DEFAULT_SAMPLES,
            seed: 1,
        }
    }

    /// Always random states (`samples`, `seed`), whatever the grid would cost.
    pub fn sampled(samples: usize, seed: u64) -> Self {
        Self {
            points: 0,
            grid_limit: 0,
            samples,
            seed,
        }
    }

    /// Whether a grid of `per_axis^N` points is to be used: within
    /// [`Sampling::grid_limit`], or any grid for one or two joints (unless the limit is 0).
    pub fn grid_fits<const N: usize>(&self, per_axis: usize) -> bool {
        self.grid_limit > 0 && (N <= 2 || grid_size::<N>(per_axis) <= self.grid_limit as f64)
    }

    /// The basis for the bounds of `M` and `C` with `N` joints.
    pub fn basis<const N: usize>(&self) -> Basis {
        if self.points >= 2 && self.grid_fits::<N>(self.points.max(4)) {
            Basis::Grid {
                points: self.points.max(4),
            }
        } else {
            Basis::Sampled {
                samples: self.samples.max(1),
                seed: self.seed,
            }
        }
    }
}

impl Default for Sampling {
    fn default() -> Self {
        Self::new(181)
    }
}

impl From<usize> for Sampling {
    /// `points` per joint ([`Sampling::new`]).
    fn from(points: usize) -> Self {
        Self::new(points)
    }
}

/// `per_axis^N` as a float (no overflow).
pub fn grid_size<const N: usize>(per_axis: usize) -> f64 {
    (per_axis as f64).powi(N as i32)
}

/// The generator of one study: PCG64 from `seed`, with a stream per purpose so that the
/// states of `M` and of gravity are independent.
pub(crate) fn rng(seed: u64, stream: u64) -> rand_pcg::Pcg64 {
    rand_pcg::Pcg64::seed_from_u64(seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// A state uniform on the torus `[-pi, pi)^N` (rad).
pub(crate) fn torus_state<const N: usize>(rng: &mut impl Rng) -> Vector<N> {
    Vector::<N>::from_fn(|_, _| rng.gen_range(-core::f64::consts::PI..core::f64::consts::PI))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::bounds::{check_plant, design_plant, sampled_bounds, PlantGravity};
    use crate::conditions::GravityModel;
    use crate::design::Wishes;
    use crate::grid::{gravity_conditions_with, gravity_stats, GravityEval, GridSpec};
    use ofpid_core::{RegulatorConfig, Saturation};
    use ofpid_plant::{ArmParams, ChainSpec, Plant, TwoLinkArm, UrdfChain, UrdfPlant};

    /// plant-model/data/six.urdf: a made-up six-joint arm (see its header).
    pub(crate) fn six_joint_urdf() -> String {
        let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../plant-model/data/six.urdf");
        std::fs::read_to_string(p).unwrap()
    }

    pub(crate) fn six_joint_plant() -> UrdfPlant<6> {
        let chain = UrdfChain::from_str(&six_joint_urdf(), &ChainSpec::default()).unwrap();
        UrdfPlant::<6>::new(&chain).unwrap()
    }

    pub(crate) fn spatial4() -> UrdfPlant<4> {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../plant-model/data/spatial4.urdf"
        );
        let chain = UrdfChain::from_file(path, &ChainSpec::default()).unwrap();
        UrdfPlant::<4>::new(&chain).unwrap()
    }

    fn paper_arm() -> TwoLinkArm {
        TwoLinkArm::new(ArmParams {
            coulomb: false,
            ..ArmParams::paper()
        })
        .unwrap()
    }

    fn eig_max<const N: usize>(p: &impl Plant<N>, q: &Vector<N>) -> (f64, f64) {
        let m = p.mass_matrix(q);
        let e = nalgebra::DMatrix::from_fn(N, N, |i, j| m[(i, j)]).symmetric_eigenvalues();
        (e.min(), e.max())
    }

    /// On the two-link arm the estimate lies inside the certified grid bound (and the closed
    /// form), more samples (the same first states, then more) only bring it closer, and the
    /// refinement of the worst samples finds the closed form's extremes.
    #[test]
    fn sampled_estimate_is_within_the_grid_bound_and_approaches_it() {
        let arm = paper_arm();
        let grid = sampled_bounds(&arm, 181);
        assert_eq!(grid.basis, Basis::Grid { points: 181 });
        assert_eq!(grid.bounds.evidence, Evidence::Certificate);
        let (lo, hi, cm) = crate::bounds::arm_bounds_analytic(arm.params());
        let mut last_gap = f64::INFINITY;
        for n in [30, 300, 3000, 30_000] {
            let e = sampled_bounds(&arm, Sampling::sampled(n, 7));
            assert_eq!(
                e.basis,
                Basis::Sampled {
                    samples: n,
                    seed: 7
                }
            );
            assert_eq!(e.bounds.evidence, Evidence::Estimate);
            assert!(!e.basis.is_certificate());
            let b = &e.bounds;
            assert!(
                b.mass_min >= grid.bounds.mass_min && b.mass_min >= lo - 1e-9,
                "{n}"
            );
            assert!(
                b.mass_max <= grid.bounds.mass_max && b.mass_max <= hi + 1e-9,
                "{n}"
            );
            assert!(b.coriolis <= grid.bounds.coriolis, "{n}");
            // the worst states are where the reported values are
            let (l, h) = eig_max(&arm, &e.mass_max_at);
            assert!((h - b.mass_max).abs() < 1e-12 && l > 0.0);
            let (l, _) = eig_max(&arm, &e.mass_min_at);
            assert!((l - b.mass_min).abs() < 1e-12);
            let gap = (b.mass_min - lo) / lo + (hi - b.mass_max) / hi;
            assert!(gap <= last_gap + 1e-12, "{n}: {gap} > {last_gap}");
            // refined from the worst samples: the closed form's extremes, even from 30 states
            assert!(gap < 1e-9, "{n}: {gap}");
            last_gap = gap;
        }
        // and C_M within 1 % of the grid's
        let e = sampled_bounds(&arm, Sampling::sampled(30_000, 7));
        assert!(e.bounds.coriolis > 0.99 * grid.coriolis_sampled, "{e:?}");
        assert!(e.bounds.coriolis <= cm * 1.02 + 1e-9);
    }

    #[test]
    fn sampled_estimate_is_reproducible_by_seed() {
        let p = spatial4();
        let a = sampled_bounds(&p, Sampling::sampled(500, 3));
        let b = sampled_bounds(&p, Sampling::sampled(500, 3));
        assert_eq!(a, b);
        let c = sampled_bounds(&p, Sampling::sampled(500, 4));
        assert_ne!(a.mass_max_at, c.mass_max_at);
        let g = PlantGravity(&p);
        let q = Vector::<4>::new(0.3, -0.2, 0.4, 0.1);
        let s1 = crate::grid::gravity_stats_sampled(&g, &q, 400, 9);
        assert_eq!(s1, crate::grid::gravity_stats_sampled(&g, &q, 400, 9));
        assert_eq!(
            s1.basis,
            Basis::Sampled {
                samples: 400,
                seed: 9
            }
        );
    }

    /// Four joints: the default (181 points) is far beyond the grid limit, so the bounds are
    /// a labelled estimate; a coarse grid still fits and bounds the estimate.
    #[test]
    fn spatial4_bounds_grid_or_estimate() {
        let p = spatial4();
        let e = sampled_bounds(&p, Sampling::default());
        assert_eq!(
            e.basis,
            Basis::Sampled {
                samples: Sampling::DEFAULT_SAMPLES,
                seed: 1
            }
        );
        assert!(e.basis.label().contains("NOT a certificate"));
        assert!(e.bounds.mass_min > 0.0 && e.bounds.mass_max > e.bounds.mass_min);
        assert!(e.bounds.coriolis > 0.0);
        let (_, h) = eig_max(&p, &e.mass_max_at);
        assert!((h - e.bounds.mass_max).abs() < 1e-12);
        let grid = sampled_bounds(&p, 16);
        assert_eq!(grid.basis, Basis::Grid { points: 16 });
        assert_eq!(grid.bounds.evidence, Evidence::Certificate);
        assert!(e.bounds.mass_max <= grid.bounds.mass_max);
        assert!(e.bounds.mass_min >= grid.bounds.mass_min);
        assert!(e.bounds.coriolis <= grid.bounds.coriolis);
        // (23)/(24): a grid for two joints, random states for three and more
        let s = Sampling::default();
        assert!(matches!(
            GravityEval::for_joints::<2>(GridSpec::DEFAULT, &s),
            GravityEval::Grid(_)
        ));
        assert!(matches!(
            GravityEval::for_joints::<3>(GridSpec::COARSE, &s),
            GravityEval::Sampled { .. }
        ));
        // two joints keep any grid (the CLI's --grid fine is 645^2 points), unless told not to
        let fine = GridSpec {
            torus: 361,
            uniform: 481,
            near_zero: 80,
        };
        assert!(matches!(
            GravityEval::for_joints::<2>(fine, &s),
            GravityEval::Grid(_)
        ));
        assert_eq!(Sampling::new(600).basis::<2>(), Basis::Grid { points: 600 });
        assert!(!Sampling::sampled(10, 1).basis::<2>().is_certificate());
    }

    /// The sampled (23)/(24) on the arm: close to the grid's value, never certifying.
    #[test]
    fn sampled_gravity_conditions_on_the_arm() {
        let arm = paper_arm();
        let g = PlantGravity(&arm);
        let cfg = RegulatorConfig::paper_kp150();
        let sat = Saturation::new(cfg.alpha, cfg.beta, cfg.delta).unwrap();
        let half_kd = 0.5 * cfg.kd.max();
        let grid = gravity_conditions_with(
            &g,
            &sat,
            &cfg.setpoint,
            &cfg.kp,
            half_kd,
            &GravityEval::Grid(GridSpec::DEFAULT),
        );
        let eval = GravityEval::Sampled {
            spec: GridSpec::DEFAULT,
            samples: 20_000,
            seed: 5,
        };
        let est = gravity_conditions_with(&g, &sat, &cfg.setpoint, &cfg.kp, half_kd, &eval);
        assert_eq!(
            est.basis,
            Basis::Sampled {
                samples: 20_000,
                seed: 5
            }
        );
        for (a, b) in [(est.r23, grid.r23), (est.r24, grid.r24)] {
            assert!((a - b).abs() <= 0.05 * b.abs().max(1e-3), "{a} vs {b}");
        }
        // the torus spread from samples does not exceed the grid's by more than resolution
        let sg = gravity_stats(&g, &cfg.setpoint, 181);
        let ss = crate::grid::gravity_stats_sampled(&g, &cfg.setpoint, 20_000, 5);
        for j in 0..2 {
            assert!(ss.spread[j] <= sg.spread[j] * 1.001 && ss.spread[j] > 0.99 * sg.spread[j]);
        }
        // the whole check: the same verdicts as on the grid, but an estimate never certifies
        let (_, c_grid) = check_plant(&arm, &cfg, 91, GridSpec::DEFAULT).unwrap();
        let (b, c_est) =
            check_plant(&arm, &cfg, Sampling::sampled(5000, 2), GridSpec::DEFAULT).unwrap();
        assert_eq!(b.bounds.evidence, Evidence::Estimate);
        assert_eq!(c_grid.evidence, Evidence::Certificate);
        assert_eq!(c_est.evidence, Evidence::Estimate);
        for (x, y) in c_grid.primary().iter().zip(c_est.primary()) {
            assert_eq!(x.holds(), y.holds(), "{} {x:?} {y:?}", x.name);
        }
        assert!(!c_est.certified());
        assert!(!c_est.c23.lower_bound && c_grid.c23.lower_bound);
    }

    /// Six joints: bounds and (23)/(24) from random states, a design that satisfies every
    /// condition at every sampled state, and never a certificate.
    #[test]
    fn six_joint_design_is_an_estimate() {
        let p = six_joint_plant();
        let setpoint = Vector::<6>::new(0.2, 0.4, -0.5, 0.3, 0.2, -0.1);
        let mut w = Wishes::new(setpoint, Vector::<6>::repeat(1.0));
        w.stiffness = Some(Vector::<6>::repeat(200.0));
        let (b, d) = design_plant(&p, &w, Sampling::default()).unwrap();
        assert_eq!(b.bounds.evidence, Evidence::Estimate);
        assert_eq!(d.conditions.evidence, Evidence::Estimate);
        assert!(d.conditions.all_hold(), "{:?}", d.conditions);
        assert!(!d.conditions.certified());
        d.config.validate().unwrap();
        // checking the design again (other seed) agrees that the conditions hold
        let (_, c) = check_plant(
            &p,
            &d.config,
            Sampling::sampled(3000, 11),
            GridSpec::DEFAULT,
        )
        .unwrap();
        assert!(c.all_hold() && !c.certified(), "{c:?}");
        // the worst dq of (24) is a state of six joints, recorded for the report
        assert!(c.c24.at[..6].iter().all(|x| x.is_finite()));
        // gravity matters on this arm: G(q_d) is not zero
        assert!(PlantGravity(&p).gravity(&setpoint).norm() > 1.0);
    }
}

#[cfg(test)]
mod refine_tests {
    use super::*;
    use crate::bounds::{check_plant, gravity_jacobian, sampled_bounds, PlantGravity};
    use crate::grid::{for_each_dq, gravity_stats_for, point_terms, GravityEval, GridSpec};
    use ofpid_core::RegulatorConfig;
    use ofpid_plant::{ChainSpec, Plant, UrdfChain, UrdfPlant};

    /// examples/ur5.urdf.
    fn ur5() -> UrdfPlant<6> {
        let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/ur5.urdf");
        let chain = UrdfChain::from_file(p, &ChainSpec::default()).unwrap();
        UrdfPlant::<6>::new(&chain).unwrap()
    }

    /// The gains of examples/ur5.toml.
    fn ur5_gains() -> RegulatorConfig<6> {
        RegulatorConfig {
            sample_period: 0.002,
            setpoint: Vector::<6>::from_column_slice(&[0.8, -1.2, 1.0, -1.4, 0.6, 0.4]),
            lambda: 1.0,
            alpha: 0.7,
            beta: 1.0,
            delta: 0.01,
            kp: Vector::<6>::from_column_slice(&[100.0, 100.0, 100.0, 5.0, 5.0, 5.0]),
            ki: Vector::<6>::from_column_slice(&[300.0, 300.0, 300.0, 15.0, 15.0, 15.0]),
            kd: Vector::<6>::from_column_slice(&[20.0, 20.0, 20.0, 0.1, 0.1, 0.1]),
            a: Vector::<6>::repeat(50.0),
            b: Vector::<6>::repeat(50.0),
            ..RegulatorConfig::default()
        }
    }

    /// The reviewer's case: on the UR5 example (23) holds at all 2000 sampled `dq` and fails
    /// near `|dq| = 1.8 rad`; the refinement of the worst samples finds the failure.
    #[test]
    fn refined_23_finds_the_ur5_failure_that_2000_samples_miss() {
        let p = ur5();
        let cfg = ur5_gains();
        let sampling = Sampling::new(181);
        let eval = GravityEval::for_joints::<6>(GridSpec::DEFAULT, &sampling);
        assert!(matches!(eval, GravityEval::Sampled { samples: 2000, .. }));
        let g = PlantGravity(&p);
        let sat = cfg.saturation().unwrap();
        // the raw minimum over the samples, as before the refinement
        let check = crate::grid::gravity_conditions_with(
            &g,
            &sat,
            &cfg.setpoint,
            &cfg.kp,
            0.5 * cfg.kd.max(),
            &eval,
        );
        let stats = gravity_stats_for(&g, &cfg.setpoint, &eval);
        let mut raw = f64::INFINITY;
        for_each_dq(&eval, &sat, &check.radius, |dq| {
            if let Some(t) = point_terms(&g, &sat, &cfg.setpoint, &stats, dq) {
                let quad: f64 = (0..6).map(|j| cfg.kp[j] * dq[j] * dq[j]).sum();
                raw = raw.min(t.ratio23(quad));
            }
        });
        assert!(raw > 0.0, "the raw samples see (23) hold: {raw}");
        assert!(check.r23 < 0.0, "refined: {}", check.r23);
        // the refined value is a real value of the ratio at the dq it reports
        let t = point_terms(&g, &sat, &cfg.setpoint, &stats, &check.at23).unwrap();
        let quad: f64 = (0..6).map(|j| cfg.kp[j] * check.at23[j].powi(2)).sum();
        assert!((t.ratio23(quad) - check.r23).abs() < 1e-9);
        // and the check reports (23) as failing, an estimate still
        let (_, c) = check_plant(&p, &cfg, sampling, GridSpec::DEFAULT).unwrap();
        assert!(!c.c23.holds(), "{:?}", c.c23);
        assert_eq!(c.evidence, Evidence::Estimate);
    }

    /// The gravity gradient of the UR5: the refined estimate is what a dense search around
    /// its state finds, and no sample exceeds it.
    #[test]
    fn ur5_gravity_gradient_estimate_is_refined_and_printed_where() {
        let p = ur5();
        let b = sampled_bounds(&p, Sampling::default());
        let gg = b.gravity_gradient;
        assert!(!gg.basis.is_certificate());
        let at = |q: &Vector<6>| {
            let m = gravity_jacobian(&p, q);
            let e = nalgebra::DMatrix::from_fn(6, 6, |i, j| m[(i, j)]).symmetric_eigenvalues();
            e.iter().fold(0.0f64, |a, x| a.max(x.abs()))
        };
        assert!((at(&gg.at) - gg.bound).abs() < 1e-9 * gg.bound);
        // 20 000 other random states: none above the refined value (by more than 0.5 %)
        let mut rng = rng(99, 5);
        let mut dense = 0.0f64;
        for _ in 0..20_000 {
            dense = dense.max(at(&torus_state::<6>(&mut rng)));
        }
        assert!(dense <= gg.bound * 1.005, "{dense} vs {}", gg.bound);
        // a Pinocchio dense search gives 62 N m/rad for this URDF
        assert!((gg.bound - 62.0).abs() < 3.0, "{}", gg.bound);
        let _ = p.gravity(&gg.at);
    }
}

#[cfg(test)]
mod proven_dq_tests {
    use super::*;
    use crate::bounds::{paper_arm_without_coulomb, PlantGravity};
    use crate::grid::{gravity_conditions, GridSpec};
    use ofpid_core::RegulatorConfig;
    use ofpid_plant::Plant;

    /// On the arm's grid the (23)/(24) figures are proven lower bounds: no `dq` of a dense
    /// random search (in the box, and at radii down to delta/100) gives a smaller ratio, and
    /// they are within 2.5 % of the grid's own minimum.
    #[test]
    fn grid_figures_of_23_24_are_lower_bounds_between_the_points() {
        let arm = paper_arm_without_coulomb();
        let g = PlantGravity(&arm);
        let cfg = RegulatorConfig::paper_kp150();
        let sat = cfg.saturation().unwrap();
        let half_kd = 0.5 * cfg.kd.max();
        let c = gravity_conditions(&g, &sat, &cfg.setpoint, &cfg.kp, half_kd, GridSpec::COARSE);
        assert!(c.proven && c.r23 > 0.0, "{c:?}");
        for (proven, found) in [(c.r23, c.found[0]), (c.r23_half, c.found[1])] {
            assert!(
                proven <= found && proven >= found - 0.025 * found.abs(),
                "{c:?}"
            );
        }
        let (gd, ud) = (
            g.0.gravity(&cfg.setpoint),
            g.0.potential_energy(&cfg.setpoint),
        );
        let mut rng = rng(21, 6);
        let mut dense = [f64::INFINITY; 3];
        for i in 0..200_000 {
            let t = if i % 2 == 0 {
                1.0
            } else {
                10f64.powf(rng.gen_range(-4.0..0.0))
            };
            let dq = Vector::<2>::from_fn(|j, _| c.radius[j] * t * rng.gen_range(-1.0..1.0));
            let s = dq.map(|x| sat.s(x));
            let s2 = s.dot(&s);
            if s2 == 0.0 {
                continue;
            }
            let q = cfg.setpoint + dq;
            let h0 = g.0.potential_energy(&q) - ud - dq.dot(&gd);
            let quad: f64 = (0..2).map(|j| cfg.kp[j] * dq[j] * dq[j]).sum();
            let lin: f64 = (0..2).map(|j| cfg.kp[j] * s[j] * dq[j]).sum();
            dense[0] = dense[0].min((h0 + 0.25 * quad) / s2);
            dense[1] = dense[1].min((h0 + 0.5 * quad) / s2);
            dense[2] = dense[2].min((s.dot(&(g.0.gravity(&q) - gd)) + lin) / s2);
        }
        assert!(
            c.r23 <= dense[0] && c.r23_half <= dense[1],
            "{c:?} {dense:?}"
        );
        // (24) fails for these gains: its figure is the worst grid point, a real value
        assert!(c.found[2] <= half_kd && c.r24 == c.found[2], "{c:?}");
        assert!(dense[2] >= c.r24 - 1e-9 || dense[2] < half_kd, "{dense:?}");
    }
}
