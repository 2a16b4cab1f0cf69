//! Bounds of a [`Plant`]'s dynamics over its joint space, for the stability conditions
//! (20)-(24) of the paper ([`crate::conditions`]), and gain design for a plant.
//!
//! Where the grid of `points^N` states is too large ([`Sampling`]: six joints), the bounds
//! are the worst of random states instead, without margins: an estimate, labelled
//! ([`SampledBounds::basis`], [`RobotBounds::evidence`]), with the worst state of each.
//!
//! * `lambda_m(M)`, `lambda_M(M)`: eigenvalues of `M(q)` sampled on a grid over the torus
//!   `[0, 2 pi)^N` (revolute joints: `M` is periodic), widened by a margin of 1.5 times the
//!   largest change between neighbouring grid points times `sqrt(N)/2` (the farthest any `q`
//!   is from a grid point, in grid steps), so the bounds hold between the points too.
//! * `C_M` with `|C(q, x)| <= C_M |x|`: `C` is linear in `x`, so per `q` the supremum over the
//!   unit sphere is sampled (N = 2: 180 directions, plus 2 %) or bounded by
//!   `sqrt(sum_k |C(q, e_k)|^2)` (any N, rigorous by Cauchy-Schwarz); then the same `q` margin.
//! * (23)/(24): a [`Plant`] is a [`GravityModel`] ([`PlantGravity`]); they are evaluated on a
//!   grid of `dq` around `q_d` plus an analytic tail ([`crate::grid::gravity_conditions`]).
//!
//! [`arm_bounds_analytic`] gives the two-link arm's bounds from closed forms, as a cross-check.
//! [`design_for_settling`] wraps the designer ([`crate::design()`]) and verifies the settling
//! time by simulation.

use crate::conditions::{self, Conditions, Gravity, GravityModel, RobotBounds};
use crate::design::{self, Design, DesignError, Wishes};
use crate::grid::{for_each_index, GravityEval, GridSpec};
use crate::sampling::{Basis, Evidence, Sampling};
use nalgebra::DMatrix;
use ofpid_core::RegulatorConfig;
use ofpid_plant::{
    ActuatorConfig, ArmParams, ClosedLoop, Matrix, Metrics, MetricsAccumulator, Plant,
    SensorConfig, SimError, SimSettings, TwoLinkArm, Vector,
};

/// A plant seen as the gravity model of (23)/(24).
#[derive(Debug, Clone, Copy)]
pub struct PlantGravity<'a, P>(pub &'a P);

impl<P: Plant<N>, const N: usize> GravityModel<N> for PlantGravity<'_, P> {
    fn gravity(&self, q: &Vector<N>) -> Vector<N> {
        self.0.gravity(q)
    }
    fn potential(&self, q: &Vector<N>) -> f64 {
        self.0.potential_energy(q)
    }
}

/// Bounds of a plant over the torus, with what they rest on, the margin added and the worst
/// state found for each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampledBounds<const N: usize> {
    /// The bounds with margins, for the conditions (their `evidence` follows `basis`).
    pub bounds: RobotBounds<N>,
    /// A grid (certified with the margins) or random states (an estimate, no margin).
    pub basis: Basis,
    /// Smallest eigenvalue of `M(q)` seen (kg m^2).
    pub mass_min_sampled: f64,
    /// Largest eigenvalue of `M(q)` seen (kg m^2).
    pub mass_max_sampled: f64,
    /// Margin added to the largest sampled eigenvalue (kg m^2); 0 for an estimate.
    pub mass_margin: f64,
    /// Margin subtracted from the smallest sampled eigenvalue (kg m^2); 0 for an estimate.
    pub mass_margin_min: f64,
    /// Largest `|C(q, x)|/|x|` seen (kg m^2).
    pub coriolis_sampled: f64,
    /// Margin added to it (kg m^2); 0 for an estimate.
    pub coriolis_margin: f64,
    /// Largest `M_ii(q)` per joint (kg m^2), for the designer.
    pub joint_inertia: Vector<N>,
    /// The state of the smallest eigenvalue of `M` (rad).
    pub mass_min_at: Vector<N>,
    /// The state of the largest eigenvalue of `M` (rad).
    pub mass_max_at: Vector<N>,
    /// The state of the largest `|C(q, x)|/|x|` (rad).
    pub coriolis_at: Vector<N>,
}

fn eig_sym<const N: usize>(m: &Matrix<N>) -> (f64, f64) {
    if N == 2 {
        let (a, b, d) = (m[(0, 0)], 0.5 * (m[(0, 1)] + m[(1, 0)]), m[(1, 1)]);
        let r = (((a - d) / 2.0).powi(2) + b * b).sqrt();
        return ((a + d) / 2.0 - r, (a + d) / 2.0 + r);
    }
    if N == 1 {
        return (m[(0, 0)], m[(0, 0)]);
    }
    let d = DMatrix::from_fn(N, N, |i, j| 0.5 * (m[(i, j)] + m[(j, i)]));
    let e = d.symmetric_eigenvalues();
    (e.min(), e.max())
}

fn spectral_norm<const N: usize>(m: &Matrix<N>) -> f64 {
    let mtm = m.transpose() * m;
    eig_sym(&mtm).1.max(0.0).sqrt()
}

/// Directions for the sphere search of `C_M` (N = 2 only), unit vectors; empty otherwise.
fn directions<const N: usize>() -> Vec<Vector<N>> {
    let mut out = Vec::new();
    if N == 2 {
        for k in 0..180 {
            let t = k as f64 * std::f64::consts::PI / 180.0; // x and -x give the same norm
            let mut v = Vector::<N>::zeros();
            v[0] = t.cos();
            v[1] = t.sin();
            out.push(v);
        }
    }
    out
}

/// The figures of `M` and `C` at one state.
#[derive(Debug, Clone, Copy)]
struct StateFigures<const N: usize> {
    lmin: f64,
    lmax: f64,
    cm: f64,
    diag: Vector<N>,
}

/// `lambda_m(M(q))`, `lambda_M(M(q))`, `sup_|x|=1 |C(q, x)|` and `M_ii(q)`. For two joints
/// the sup is searched over 180 directions (plus 2 %); otherwise it is bounded by
/// `sqrt(sum_k |C(q, e_k)|^2)` (Cauchy-Schwarz, rigorous; exact for one joint).
fn state_figures<P: Plant<N>, const N: usize>(
    plant: &P,
    q: &Vector<N>,
    dirs: &[Vector<N>],
) -> StateFigures<N> {
    let m = plant.mass_matrix(q);
    let (lmin, lmax) = eig_sym(&m);
    let cm = if dirs.is_empty() {
        let mut acc = 0.0;
        for k in 0..N {
            let mut e = Vector::<N>::zeros();
            e[k] = 1.0;
            let n = spectral_norm(&plant.coriolis_matrix(q, &e));
            acc += n * n;
        }
        acc.sqrt()
    } else {
        dirs.iter()
            .map(|x| spectral_norm(&plant.coriolis_matrix(q, x)))
            .fold(0.0, f64::max)
            * 1.02
    };
    StateFigures {
        lmin,
        lmax,
        cm,
        diag: Vector::<N>::from_fn(|j, _| m[(j, j)]),
    }
}

/// Bounds of `M(q)` and `C(q, x)` over the torus: on a grid of `sampling.points` per joint
/// (cost `points^N`) with margins when that is within `sampling.grid_limit`, else the worst
/// of `sampling.samples` random states (an estimate, labelled in [`SampledBounds::basis`] and
/// in the bounds' evidence). A plain `usize` is a number of grid points ([`Sampling::new`]).
pub fn sampled_bounds<P: Plant<N> + Sync, const N: usize>(
    plant: &P,
    sampling: impl Into<Sampling>,
) -> SampledBounds<N> {
    let sampling = sampling.into();
    match sampling.basis::<N>() {
        Basis::Grid { points } => grid_bounds(plant, points),
        Basis::Sampled { samples, seed } => random_bounds(plant, samples, seed),
    }
}

fn grid_bounds<P: Plant<N>, const N: usize>(plant: &P, points: usize) -> SampledBounds<N> {
    let step = 2.0 * std::f64::consts::PI / points as f64;
    let total = points.pow(N as u32);
    let mut lmin = vec![0.0; total];
    let mut lmax = vec![0.0; total];
    let mut cm = vec![0.0; total];
    let mut inertia = Vector::<N>::zeros();
    let dirs = directions::<N>();
    let mut lin = 0usize;
    for_each_index::<N>(points, |idx| {
        let q = Vector::<N>::from_fn(|j, _| idx[j] as f64 * step);
        let f = state_figures(plant, &q, &dirs);
        lmin[lin] = f.lmin;
        lmax[lin] = f.lmax;
        cm[lin] = f.cm;
        inertia = inertia.sup(&f.diag);
        lin += 1;
    });
    let argbest = |v: &[f64], better: fn(f64, f64) -> bool| {
        let mut k = 0;
        for (i, &x) in v.iter().enumerate() {
            if better(x, v[k]) {
                k = i;
            }
        }
        Vector::<N>::from_fn(|j, _| ((k / points.pow(j as u32)) % points) as f64 * step)
    };
    let at = [
        argbest(&lmin, |a, b| a < b),
        argbest(&lmax, |a, b| a > b),
        argbest(&cm, |a, b| a > b),
    ];
    // Largest change between neighbours along any axis (periodic), per quantity.
    let mut jump = [0.0f64; 3];
    let mut stride = 1usize;
    for _axis in 0..N {
        for i in 0..total {
            let k = (i / stride) % points;
            let nb = if k + 1 < points {
                i + stride
            } else {
                i + stride - points * stride
            };
            jump[0] = jump[0].max((lmin[i] - lmin[nb]).abs());
            jump[1] = jump[1].max((lmax[i] - lmax[nb]).abs());
            jump[2] = jump[2].max((cm[i] - cm[nb]).abs());
        }
        stride *= points;
    }
    let reach = 1.5 * (N as f64).sqrt() / 2.0;
    let mass_margin_min = reach * jump[0];
    let mass_margin = reach * jump[1];
    let coriolis_margin = reach * jump[2];
    let mass_min_sampled = lmin.iter().cloned().fold(f64::INFINITY, f64::min);
    let mass_max_sampled = lmax.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let coriolis_sampled = cm.iter().cloned().fold(0.0, f64::max);
    SampledBounds {
        bounds: RobotBounds {
            mass_min: (mass_min_sampled - mass_margin_min).max(mass_min_sampled * 0.5),
            mass_max: mass_max_sampled + mass_margin,
            coriolis: coriolis_sampled + coriolis_margin,
            viscous: plant.viscous_friction(),
            evidence: Evidence::Certificate,
        },
        basis: Basis::Grid { points },
        mass_min_sampled,
        mass_max_sampled,
        mass_margin,
        mass_margin_min,
        coriolis_sampled,
        coriolis_margin,
        joint_inertia: inertia,
        mass_min_at: at[0],
        mass_max_at: at[1],
        coriolis_at: at[2],
    }
}

/// The worst of `samples` states uniform on `[-pi, pi)^N` (evaluated on all cores; the
/// states are drawn first, so the result does not depend on the scheduling).
fn random_bounds<P: Plant<N> + Sync, const N: usize>(
    plant: &P,
    samples: usize,
    seed: u64,
) -> SampledBounds<N> {
    use rayon::prelude::*;
    let mut rng = crate::sampling::rng(seed, 1);
    let states: Vec<Vector<N>> = (0..samples)
        .map(|_| crate::sampling::torus_state::<N>(&mut rng))
        .collect();
    let dirs = directions::<N>();
    let figs: Vec<StateFigures<N>> = states
        .par_iter()
        .map(|q| state_figures(plant, q, &dirs))
        .collect();
    let (mut kmin, mut kmax, mut kc) = (0, 0, 0);
    let mut inertia = Vector::<N>::zeros();
    for (k, f) in figs.iter().enumerate() {
        if f.lmin < figs[kmin].lmin {
            kmin = k;
        }
        if f.lmax > figs[kmax].lmax {
            kmax = k;
        }
        if f.cm > figs[kc].cm {
            kc = k;
        }
        inertia = inertia.sup(&f.diag);
    }
    SampledBounds {
        bounds: RobotBounds {
            mass_min: figs[kmin].lmin,
            mass_max: figs[kmax].lmax,
            coriolis: figs[kc].cm,
            viscous: plant.viscous_friction(),
            evidence: Evidence::Estimate,
        },
        basis: Basis::Sampled { samples, seed },
        mass_min_sampled: figs[kmin].lmin,
        mass_max_sampled: figs[kmax].lmax,
        mass_margin: 0.0,
        mass_margin_min: 0.0,
        coriolis_sampled: figs[kc].cm,
        coriolis_margin: 0.0,
        joint_inertia: inertia,
        mass_min_at: states[kmin],
        mass_max_at: states[kmax],
        coriolis_at: states[kc],
    }
}

/// The two-link arm's bounds from closed forms, as a cross-check of [`sampled_bounds`].
///
/// `M` depends on `c = cos q2` only: `tr = t1 + t3 + 2 t2 c`,
/// `det = t3 (t1 - t3) - t2^2 c^2`, eigenvalues `tr/2 +- sqrt(tr^2/4 - det)`, scanned over
/// `c in [-1, 1]` (10^5 points, smooth in `c`). `C(q, x) = -t2 sin(q2) P(x)` with
/// `P = [[x2, x1 + x2], [-x1, 0]]`, so `C_M = |t2| max_{|x|=1} sigma_max(P(x))`, with
/// `sigma_max^2` the larger root of `P^T P`'s characteristic polynomial, scanned over the angle.
/// Returns `(lambda_m(M), lambda_M(M), C_M)`.
pub fn arm_bounds_analytic(p: &ArmParams) -> (f64, f64, f64) {
    let n = 100_000;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..=n {
        let c = -1.0 + 2.0 * i as f64 / n as f64;
        let tr = p.theta1 + p.theta3 + 2.0 * p.theta2 * c;
        let det = p.theta3 * (p.theta1 - p.theta3) - p.theta2 * p.theta2 * c * c;
        let r = (tr * tr / 4.0 - det).max(0.0).sqrt();
        lo = lo.min(tr / 2.0 - r);
        hi = hi.max(tr / 2.0 + r);
    }
    let mut pmax: f64 = 0.0;
    for i in 0..n {
        let t = i as f64 * std::f64::consts::PI / n as f64;
        let (x1, x2) = (t.cos(), t.sin());
        // P^T P = [[x2^2 + x1^2, x2 (x1 + x2)], [x2 (x1 + x2), (x1 + x2)^2]]
        let a = x1 * x1 + x2 * x2;
        let b = x2 * (x1 + x2);
        let d = (x1 + x2) * (x1 + x2);
        let l = (a + d) / 2.0 + (((a - d) / 2.0).powi(2) + b * b).sqrt();
        pmax = pmax.max(l.sqrt());
    }
    (lo, hi, p.theta2.abs() * pmax)
}

/// Checks (20)-(24) for `cfg` on `plant` with the bounds of [`sampled_bounds`] and the
/// gravity conditions on `grid` where it fits `sampling`, else from its random states
/// ([`GravityEval::for_joints`]). The verdict's [`Conditions::evidence`] says which.
pub fn check_plant<P: Plant<N> + Sync, const N: usize>(
    plant: &P,
    cfg: &RegulatorConfig<N>,
    sampling: impl Into<Sampling>,
    grid: GridSpec,
) -> Result<(SampledBounds<N>, Conditions), ofpid_core::ConfigError> {
    let sampling = sampling.into();
    let b = sampled_bounds(plant, sampling);
    let g = PlantGravity(plant);
    let eval = GravityEval::for_joints::<N>(grid, &sampling);
    let c = conditions::check(cfg, &b.bounds, Gravity::Eval(&g, eval))?;
    Ok((b, c))
}

/// Designs certified gains for `plant` ([`design::design`]) with the plant's sampled
/// bounds and joint inertias; `sampling` is used for the bounds and for (23)/(24)
/// (it replaces `wishes.sampling`). With random states the design is an estimate.
pub fn design_plant<P: Plant<N> + Sync, const N: usize>(
    plant: &P,
    wishes: &Wishes<N>,
    sampling: impl Into<Sampling>,
) -> Result<(SampledBounds<N>, Design<N>), DesignError> {
    let sampling = sampling.into();
    let b = sampled_bounds(plant, sampling);
    let mut w = *wishes;
    w.joint_inertia = b.joint_inertia;
    w.sampling = sampling;
    let g = PlantGravity(plant);
    let d = design::design(&b.bounds, &g, &w)?;
    Ok((b, d))
}

/// Result of [`design_for_settling`].
#[derive(Debug, Clone)]
pub struct SettlingDesign<const N: usize> {
    /// The final certified design: the first that meets the target, else the best found.
    pub design: Design<N>,
    /// Metrics of its simulated nominal move (no sensor noise, ideal actuator), computed as
    /// the simulation ran (no trace is kept); of the part that ran if it diverged.
    pub metrics: Metrics<N>,
    /// Simulated time (s) of that move: the duration, or when it was stopped as diverged.
    pub simulated: f64,
    /// Simulated settling time to 0.01 rad, worst joint (s); `None` if not settled.
    pub settle: Option<f64>,
    /// `true` if `settle` is within the target (as the command reports it: no slack).
    pub met: bool,
    /// The divergence that stopped its simulation, if it did (see `[simulation]
    /// error_bound` and `max_steps`).
    pub diverged: Option<SimError>,
    /// Design iterations used (at most [`SETTLING_ITERATIONS`]).
    pub iterations: usize,
}

/// Most designs (each simulated) [`design_for_settling`] tries.
pub const SETTLING_ITERATIONS: usize = 8;

/// Designs certified gains whose *simulated* settling time to 0.01 rad for the nominal move
/// (`wishes.initial_q` at rest to `wishes.setpoint`, on `plant` as given) is within `target`:
/// the analytic estimate of the designer is tightened until the simulation meets it (at most
/// [`SETTLING_ITERATIONS`] designs). `settings` give the duration (raised to `3 target` if
/// shorter), the integrator and the divergence bounds (`error_bound`, `max_steps`).
///
/// Bounded work: the simulations together are refused beyond
/// [`crate::limits::MAX_STUDY_WORK`] ([`DesignError::TooLarge`], before anything runs); each
/// streams its metrics (constant memory); a design whose simulation diverges ends the search
/// (a shorter aim only raises the stiffness further).
///
/// Every iteration's gains are certified (else the [`DesignError`] of [`design::design`]). If
/// the target is missed, the best design found is returned with `met = false` for the caller
/// to report: the fastest to settle, else the last that did not diverge, else the first.
pub fn design_for_settling<P: Plant<N> + Clone + Sync, const N: usize>(
    plant: &P,
    wishes: &Wishes<N>,
    target: f64,
    settings: &SimSettings<N>,
    sampling: impl Into<Sampling>,
) -> Result<SettlingDesign<N>, DesignError> {
    let sampling = sampling.into();
    let mut s = *settings;
    s.initial_q = wishes.initial_q;
    s.initial_dq = Vector::zeros();
    s.duration = s.duration.max(3.0 * target);
    crate::limits::check_study(
        "settle",
        target,
        SETTLING_ITERATIONS,
        &s,
        s.duration,
        wishes.sample_period,
    )?;
    let b = sampled_bounds(plant, sampling);
    let g = PlantGravity(plant);
    let mut w = *wishes;
    w.joint_inertia = b.joint_inertia;
    w.sampling = sampling;
    w.stiffness = None;
    let mut aim = target;
    let mut best: Option<SettlingDesign<N>> = None;
    for it in 1..=SETTLING_ITERATIONS {
        w.settle = Some(aim);
        let d = design::design(&b.bounds, &g, &w)?;
        let mut cl = ClosedLoop::from_config(
            &d.config,
            plant.clone(),
            &SensorConfig::default(),
            &ActuatorConfig::default(),
            &s,
        )?;
        let samples = ofpid_plant::sample_count(s.duration, cl.period());
        let mut acc = MetricsAccumulator::new();
        let mut diverged = None;
        let mut simulated = 0.0;
        for _ in 0..samples {
            match cl.step() {
                Ok(x) => {
                    acc.push(&x);
                    simulated = x.t;
                }
                Err(e @ SimError::Diverged { t, .. }) => {
                    diverged = Some(e);
                    simulated = t;
                    break;
                }
                Err(e) => return Err(e.into()),
            }
        }
        let metrics = acc.finish();
        let settle = match diverged {
            Some(_) => None,
            None => metrics
                .settling_10mrad
                .iter()
                .try_fold(0.0f64, |m, x| x.map(|x| m.max(x))),
        };
        let met = matches!(settle, Some(t) if t <= target);
        let out = SettlingDesign {
            design: d,
            metrics,
            simulated,
            settle,
            met,
            diverged,
            iterations: it,
        };
        if met {
            return Ok(out);
        }
        let stop = out.diverged.is_some();
        aim *= match settle {
            Some(t) if t > 0.0 => (target / t).clamp(0.2, 0.95),
            _ => 0.5,
        };
        let better = match &best {
            None => true,
            Some(b) => match (out.settle, b.settle) {
                (Some(x), Some(y)) => x < y,
                (Some(_), None) => true,
                (None, Some(_)) => false,
                (None, None) => b.diverged.is_some() && out.diverged.is_none(),
            },
        };
        if better {
            best = Some(out);
        } else if let Some(b) = best.as_mut() {
            b.iterations = it;
        }
        if stop {
            break;
        }
    }
    let mut best = best.expect("at least one iteration");
    best.met = false;
    Ok(best)
}

/// The paper's arm without Coulomb friction (the model of the proof).
pub fn paper_arm_without_coulomb() -> TwoLinkArm {
    TwoLinkArm::new(ArmParams {
        coulomb: false,
        ..ArmParams::paper()
    })
    .expect("Table I is valid")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_bounds_enclose_the_analytic_ones_tightly() {
        let arm = TwoLinkArm::paper();
        let (lo, hi, cm) = arm_bounds_analytic(arm.params());
        let s = sampled_bounds(&arm, 91);
        // the sampled eigenvalues lie inside the analytic range, the margins cover it, and
        // they are tight (within 1 %)
        assert!(s.mass_min_sampled >= lo - 1e-12 && s.mass_max_sampled <= hi + 1e-12);
        assert!(
            s.bounds.mass_min <= lo && s.bounds.mass_max >= hi,
            "{s:?} vs {lo} {hi}"
        );
        assert!(s.bounds.mass_min > 0.99 * lo && s.bounds.mass_max < 1.01 * hi);
        assert!(
            s.bounds.coriolis >= cm && s.bounds.coriolis < 1.15 * cm, // C_M barely enters c0
            "{} vs {cm}",
            s.bounds.coriolis
        );
        // hand check of lambda_M: at q2 = 0, M = [[2.519, 0.186], [0.186, 0.102]]
        let (a, d, b) = (2.519, 0.102, 0.186);
        let l = (a + d) / 2.0 + (((a - d) / 2.0f64).powi(2) + b * b).sqrt();
        assert!((hi - l).abs() < 1e-9, "{hi} vs {l}");
        assert_eq!(s.bounds.viscous, Vector::<2>::new(2.288, 0.175));
        assert!(
            (s.joint_inertia[0] - 2.519).abs() < 1e-12
                && (s.joint_inertia[1] - 0.102).abs() < 1e-12
        );
    }

    #[test]
    fn cauchy_schwarz_bound_is_an_upper_bound() {
        // For N = 2 compare the sphere search with the CS bound at a few q.
        let arm = TwoLinkArm::paper();
        for q2 in [0.3, 1.2, 2.0, -1.0] {
            let q = Vector::<2>::new(0.0, q2);
            let sphere = directions::<2>()
                .iter()
                .map(|x| spectral_norm(&arm.coriolis_matrix(&q, x)))
                .fold(0.0, f64::max);
            let cs = (0..2)
                .map(|k| {
                    let mut e = Vector::<2>::zeros();
                    e[k] = 1.0;
                    spectral_norm(&arm.coriolis_matrix(&q, &e)).powi(2)
                })
                .sum::<f64>()
                .sqrt();
            assert!(cs >= sphere - 1e-12);
        }
    }

    /// The paper's own example, both readings of the OCR: what holds and what does not.
    #[test]
    fn paper_gains_against_the_conditions() {
        let arm = paper_arm_without_coulomb();
        for (cfg, c21, c23) in [
            (RegulatorConfig::paper(), true, false),
            (RegulatorConfig::paper_kp150(), true, true),
        ] {
            let (_, c) = check_plant(&arm, &cfg, 91, GridSpec::DEFAULT).unwrap();
            assert!(!c.c20.holds(), "(20) {:?}", c.c20);
            assert_eq!(c.c21.holds(), c21);
            assert!(!c.c22.holds() && !c.c24.holds());
            assert_eq!(c.c23.holds(), c23, "{:?}", c.c23);
            assert!(!c.certified());
        }
    }

    #[test]
    fn designed_gains_are_certified_on_the_fine_grid() {
        let arm = paper_arm_without_coulomb();
        let cfg = RegulatorConfig::paper();
        let mut w = Wishes::new(cfg.setpoint, Vector::zeros());
        w.stiffness = Some(Vector::<2>::new(600.0, 155.0));
        let (b, d) = design_plant(&arm, &w, 91).unwrap();
        assert!(d.conditions.certified(), "{:?}", d.conditions);
        // and independently on a finer grid
        let g = PlantGravity(&arm);
        let fine = GridSpec {
            torus: 361,
            uniform: 481,
            near_zero: 80,
        };
        let c = conditions::check(&d.config, &b.bounds, Gravity::Model(&g, fine)).unwrap();
        assert!(c.certified(), "{c:?}");
        assert!(d.config.lambda < b.bounds.viscous.min() / c.c0);
    }
}
