//! Bounds of a [`Plant`]'s dynamics over its joint space, for the stability conditions
//! (20)-(24) of the paper ([`crate::conditions`]), and gain design for a plant.
//!
//! Where the grid of `points^N` states is too large ([`Sampling`]: six joints), the bounds
//! are the worst of random states instead, each refined by a local search from the worst few
//! samples ([`crate::refine`]), without margins: an estimate, labelled
//! ([`SampledBounds::basis`], [`RobotBounds::evidence`]), with the worst state of each.
//!
//! * `lambda_m(M)`, `lambda_M(M)`: eigenvalues of `M(q)` on a grid over the torus
//!   `[0, 2 pi)^N` (revolute joints: `M` is periodic), widened by a proven margin: the
//!   entries of `M` are trigonometric polynomials of known degree ([`Plant::trig_degrees`]),
//!   so Bernstein's inequality bounds their second derivatives by their range, and
//!   multilinear interpolation bounds every state between the grid points (see
//!   [`sampled_bounds`]).
//! * `C_M` with `|C(q, x)| <= C_M |x|`: `C` is linear in `x`, so per `q` the supremum over the
//!   unit sphere is bounded from 180 directions (N = 2, times `1/cos(pi/360)`) or by
//!   `sqrt(sum_k |C(q, e_k)|^2)` (any N, Cauchy-Schwarz); then the same kind of margin.
//! * `max_q |dG/dq(q)|_2` ([`GravityGradient`]): central differences of `G`, same grid or
//!   samples, same margin argument with the degrees of `U`.
//! * (23)/(24): a [`Plant`] is a [`GravityModel`] ([`PlantGravity`]); they are evaluated on a
//!   grid of `dq` around `q_d` plus an analytic tail ([`crate::grid::gravity_conditions`]).
//!
//! [`arm_bounds_analytic`] gives the two-link arm's bounds from closed forms, as a cross-check.
//! [`design_for_settling`] wraps the designer ([`crate::design()`]) and verifies the settling
//! time by simulation.

use crate::conditions::{self, Conditions, Gravity, GravityModel, RobotBounds};
use crate::design::{self, Design, DesignError, Wishes};
use crate::grid::{for_each_index, GravityEval, GridSpec};
use crate::refine::{self, Refine};
use crate::sampling::{Basis, Evidence, Sampling};
use nalgebra::DMatrix;
use ofpid_core::RegulatorConfig;
use ofpid_plant::{
    ActuatorConfig, ArmParams, ClosedLoop, Matrix, Metrics, MetricsAccumulator, Plant,
    SensorConfig, SimError, SimSettings, TrigDegrees, TwoLinkArm, Vector,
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
    fn potential_degrees(&self) -> Option<[u32; N]> {
        self.0.trig_degrees().map(|d| d.potential)
    }
}

/// Bounds of a plant over the torus, with what they rest on, the margin added and the worst
/// state found for each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampledBounds<const N: usize> {
    /// The bounds with margins, for the conditions (their `evidence` follows `basis`).
    pub bounds: RobotBounds<N>,
    /// A grid (a proof: the margins bound the change between grid points) or random states
    /// refined locally (an estimate, no margin).
    pub basis: Basis,
    /// Smallest eigenvalue of `M(q)` seen (kg m^2): on the grid, or the refined sample.
    pub mass_min_sampled: f64,
    /// Largest eigenvalue of `M(q)` seen (kg m^2).
    pub mass_max_sampled: f64,
    /// Margin added to the largest eigenvalue seen (kg m^2); 0 for an estimate.
    pub mass_margin: f64,
    /// Margin subtracted from the smallest eigenvalue seen (kg m^2); 0 for an estimate.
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
    /// The gravity gradient `max_q |dG/dq(q)|_2` (N m/rad), on the same basis as the bounds.
    pub gravity_gradient: GravityGradient<N>,
}

/// `max_q |dG/dq(q)|_2` (N m/rad): how fast the gravity torque changes with the joint angles,
/// the spectral norm of the Hessian of `U`. A bound on a grid (with a proven margin), or the
/// refined worst of random states (an estimate), as [`GravityGradient::basis`] says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GravityGradient<const N: usize> {
    /// The bound (grid: largest grid value plus the margin) or the estimate (N m/rad).
    pub bound: f64,
    /// The largest `|dG/dq|_2` seen (N m/rad): on the grid, or refined from the samples.
    pub sampled: f64,
    /// Margin added for the states between grid points (N m/rad); 0 for an estimate.
    pub margin: f64,
    /// Where the largest value seen is (rad).
    pub at: Vector<N>,
    /// A grid over the torus or random states.
    pub basis: Basis,
}

/// `dG/dq(q)` (N m/rad) by central differences of `G` with step `GRADIENT_STEP`, made
/// symmetric (it is the Hessian of `U`). With `U` of degree `p_k` in `q_k` the truncation error
/// of entry `(j, k)` is at most `h^2/6 p_k^3 p_j (max U - min U)/2` (Taylor and Bernstein).
pub fn gravity_jacobian<P: Plant<N> + ?Sized, const N: usize>(
    plant: &P,
    q: &Vector<N>,
) -> Matrix<N> {
    let h = GRADIENT_STEP;
    let mut j = Matrix::<N>::zeros();
    for k in 0..N {
        let mut qp = *q;
        let mut qm = *q;
        qp[k] += h;
        qm[k] -= h;
        let col = (plant.gravity(&qp) - plant.gravity(&qm)) / (2.0 * h);
        j.set_column(k, &col);
    }
    (j + j.transpose()) * 0.5
}

/// Step of the central differences of [`gravity_jacobian`] (rad).
pub const GRADIENT_STEP: f64 = 1e-4;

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

/// `|S|_2` of a symmetric matrix: the largest eigenvalue in absolute value.
fn sym_norm<const N: usize>(m: &Matrix<N>) -> f64 {
    let (lo, hi) = eig_sym(m);
    lo.abs().max(hi.abs())
}

/// Directions for the sphere search of `C_M` (N = 2 only), unit vectors; empty otherwise.
/// 180 directions 1 degree apart over a half circle: with their opposites (the same norm)
/// they are the vertices of a regular 360-gon, whose inscribed circle has radius
/// `cos(pi/360)`. `x -> |C(q, x)|_2` is convex and even, so its largest value on the unit
/// circle is at most the largest at the vertices over `cos(pi/360)` ([`DIRECTION_FACTOR`]).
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

/// `1 / cos(pi/360)`: from the largest `|C(q, x)|` over the 180 directions to a bound over
/// the whole unit circle (see [`directions`]).
pub const DIRECTION_FACTOR: f64 = 1.000_038_08; // 1/cos(pi/360) = 1.0000380784, rounded up

/// The figures of `M`, `C` and `dG/dq` at one state.
#[derive(Debug, Clone, Copy)]
struct StateFigures<const N: usize> {
    lmin: f64,
    lmax: f64,
    cm: f64,
    diag: Vector<N>,
    grad: f64,
    potential: f64,
}

/// `sup_|x|=1 |C(q, x)|` bounded from above: for two joints by the 180 directions times
/// [`DIRECTION_FACTOR`], otherwise by `sqrt(sum_k |C(q, e_k)|^2)` (Cauchy-Schwarz; exact for
/// one joint).
fn coriolis_at<P: Plant<N>, const N: usize>(plant: &P, q: &Vector<N>, dirs: &[Vector<N>]) -> f64 {
    if dirs.is_empty() {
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
            * DIRECTION_FACTOR
    }
}

/// `lambda_m(M(q))`, `lambda_M(M(q))`, the bound of `sup_|x|=1 |C(q, x)|` ([`coriolis_at`]),
/// `M_ii(q)`, `|dG/dq(q)|_2` and `U(q)`.
fn state_figures<P: Plant<N>, const N: usize>(
    plant: &P,
    q: &Vector<N>,
    dirs: &[Vector<N>],
) -> StateFigures<N> {
    let m = plant.mass_matrix(q);
    let (lmin, lmax) = eig_sym(&m);
    StateFigures {
        lmin,
        lmax,
        cm: coriolis_at(plant, q, dirs),
        diag: Vector::<N>::from_fn(|j, _| m[(j, j)]),
        grad: sym_norm(&gravity_jacobian(plant, q)),
        potential: plant.potential_energy(q),
    }
}

/// Bounds of `M(q)`, `C(q, x)` and `dG/dq` over the torus: on a grid of `sampling.points`
/// per joint (cost `points^N`) with proven margins when that is within `sampling.grid_limit`
/// and the plant states its trigonometric degrees ([`Plant::trig_degrees`]), else the worst
/// of `sampling.samples` random states, each refined locally ([`crate::refine`]): an
/// estimate, labelled in [`SampledBounds::basis`] and in the bounds' evidence. A plain
/// `usize` is a number of grid points ([`Sampling::new`]).
///
/// The grid margin (the proof): every entry of `M`, of `C(., x)` and of `dG/dq` is a
/// trigonometric polynomial of degree at most `d_k` in `q_k`. For a unit `u`,
/// `f(q) = u^T M(q) u` lies in `[lambda_m, lambda_M]`, so by Bernstein's inequality (twice)
/// `|d^2 f/dq_k^2| <= d_k^2 (lambda_M - lambda_m)/2`. Multilinear interpolation on a grid cell
/// of step `h` is a convex combination of the corner values and misses `f` by at most
/// `sum_k h^2/8 max |d^2 f/dq_k^2|`, so `lambda_M <= max over the grid + a W` with
/// `a = sum_k d_k^2 h^2/16` and `W = lambda_M - lambda_m`; the same below for `lambda_m`, and
/// `W <= W_grid/(1 - 2a)`. For `C`: `f = y^T C(q, x) z` with unit `x, y, z` is bounded by
/// `C_M`, so `C_M <= C_grid/(1 - 2a)`; for `dG/dq` (degrees of `U`) likewise, from the grid of
/// central differences plus their truncation error.
pub fn sampled_bounds<P: Plant<N> + Sync, const N: usize>(
    plant: &P,
    sampling: impl Into<Sampling>,
) -> SampledBounds<N> {
    let sampling = sampling.into();
    if let Basis::Grid { points } = sampling.basis::<N>() {
        if let Some(b) = plant
            .trig_degrees()
            .and_then(|d| grid_bounds(plant, points, &d))
        {
            return b;
        }
    }
    random_bounds(plant, sampling.samples.max(1), sampling.seed)
}

/// `sum_k d_k^2 h^2 / 16` for grid step `h` (see [`sampled_bounds`]).
fn interpolation_factor<const N: usize>(degrees: &[u32; N], h: f64) -> f64 {
    degrees
        .iter()
        .map(|&d| (d as f64).powi(2) * h * h / 16.0)
        .sum()
}

/// The grid bounds with their proven margins, or `None` if the grid is too coarse for them to
/// be of use (`2a >= 1/2`: the margin would be half the spread or more).
fn grid_bounds<P: Plant<N>, const N: usize>(
    plant: &P,
    points: usize,
    degrees: &TrigDegrees<N>,
) -> Option<SampledBounds<N>> {
    let step = 2.0 * std::f64::consts::PI / points as f64;
    let a_m = interpolation_factor(&degrees.mass, step);
    let a_u = interpolation_factor(&degrees.potential, step);
    if !(2.0 * a_m < 0.5 && 2.0 * a_u < 0.5) {
        return None;
    }
    let dirs = directions::<N>();
    let mut inertia = Vector::<N>::zeros();
    let mut best = [(f64::INFINITY, Vector::<N>::zeros()); 1]; // lambda_m
    let mut most = [(f64::NEG_INFINITY, Vector::<N>::zeros()); 3]; // lambda_M, C, dG/dq
    let (mut umin, mut umax) = (f64::INFINITY, f64::NEG_INFINITY);
    for_each_index::<N>(points, |idx| {
        let q = Vector::<N>::from_fn(|j, _| idx[j] as f64 * step);
        let f = state_figures(plant, &q, &dirs);
        if f.lmin < best[0].0 {
            best[0] = (f.lmin, q);
        }
        for (slot, v) in most.iter_mut().zip([f.lmax, f.cm, f.grad]) {
            if v > slot.0 {
                *slot = (v, q);
            }
        }
        umin = umin.min(f.potential);
        umax = umax.max(f.potential);
        inertia = inertia.sup(&f.diag);
    });
    let (mass_min_sampled, mass_max_sampled) = (best[0].0, most[0].0);
    let spread = (mass_max_sampled - mass_min_sampled).max(0.0);
    let mass_margin = a_m * spread / (1.0 - 2.0 * a_m);
    let coriolis_sampled = most[1].0;
    let coriolis_margin = coriolis_sampled * 2.0 * a_m / (1.0 - 2.0 * a_m);
    // U: its spread bounds the truncation error of the central differences
    let u_spread = (umax - umin).max(0.0) / (1.0 - 2.0 * a_u);
    let h = GRADIENT_STEP;
    let pmax = degrees.potential.iter().copied().max().unwrap_or(0) as f64;
    let truncation = N as f64 * h * h / 6.0 * pmax.powi(4) * u_spread / 2.0;
    let grad_sampled = most[2].0;
    let grad_vertex = grad_sampled + truncation;
    let grad_bound = grad_vertex / (1.0 - 2.0 * a_u);
    Some(SampledBounds {
        bounds: RobotBounds {
            // M is positive definite: a margin wider than the smallest eigenvalue proves 0 only
            mass_min: (mass_min_sampled - mass_margin).max(0.0),
            mass_max: mass_max_sampled + mass_margin,
            coriolis: coriolis_sampled + coriolis_margin,
            viscous: plant.viscous_friction(),
            evidence: Evidence::Certificate,
        },
        basis: Basis::Grid { points },
        mass_min_sampled,
        mass_max_sampled,
        mass_margin,
        mass_margin_min: mass_margin,
        coriolis_sampled,
        coriolis_margin,
        joint_inertia: inertia,
        mass_min_at: best[0].1,
        mass_max_at: most[0].1,
        coriolis_at: most[1].1,
        gravity_gradient: GravityGradient {
            bound: grad_bound,
            sampled: grad_sampled,
            margin: grad_bound - grad_sampled,
            at: most[2].1,
            basis: Basis::Grid { points },
        },
    })
}

/// `x` wrapped into `[-pi, pi)` per joint (the plants are `2 pi`-periodic).
fn wrap<const N: usize>(x: &Vector<N>) -> Vector<N> {
    let tau = 2.0 * std::f64::consts::PI;
    x.map(|v| v - tau * ((v + std::f64::consts::PI) / tau).floor())
}

/// The worst of `samples` states uniform on `[-pi, pi)^N` (evaluated on all cores; the
/// states are drawn first, so the result does not depend on the scheduling), each extreme
/// then refined by a pattern search from the worst few samples ([`crate::refine`]).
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
    let mut inertia = Vector::<N>::zeros();
    for f in &figs {
        inertia = inertia.sup(&f.diag);
    }
    let starts = |g: fn(&StateFigures<N>) -> f64| -> Vec<(f64, Vector<N>)> {
        figs.iter().zip(&states).map(|(f, q)| (g(f), *q)).collect()
    };
    let r = Refine::TORUS;
    let one = Vector::<N>::repeat(1.0);
    let lmin = refine::minimise(
        &|q: &Vector<N>| eig_sym(&plant.mass_matrix(q)).0,
        &starts(|f| f.lmin),
        &one,
        &r,
    );
    let lmax = refine::maximise(
        &|q: &Vector<N>| eig_sym(&plant.mass_matrix(q)).1,
        &starts(|f| f.lmax),
        &one,
        &r,
    );
    let cm = refine::maximise(
        &|q: &Vector<N>| coriolis_at(plant, q, &dirs),
        &starts(|f| f.cm),
        &one,
        &r,
    );
    let grad = refine::maximise(
        &|q: &Vector<N>| sym_norm(&gravity_jacobian(plant, q)),
        &starts(|f| f.grad),
        &one,
        &r,
    );
    let basis = Basis::Sampled { samples, seed };
    SampledBounds {
        bounds: RobotBounds {
            mass_min: lmin.value,
            mass_max: lmax.value,
            coriolis: cm.value,
            viscous: plant.viscous_friction(),
            evidence: Evidence::Estimate,
        },
        basis,
        mass_min_sampled: lmin.value,
        mass_max_sampled: lmax.value,
        mass_margin: 0.0,
        mass_margin_min: 0.0,
        coriolis_sampled: cm.value,
        coriolis_margin: 0.0,
        joint_inertia: inertia,
        mass_min_at: wrap(&lmin.at),
        mass_max_at: wrap(&lmax.at),
        coriolis_at: wrap(&cm.at),
        gravity_gradient: GravityGradient {
            bound: grad.value,
            sampled: grad.value,
            margin: 0.0,
            at: wrap(&grad.at),
            basis,
        },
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

#[cfg(test)]
mod proof_tests {
    use super::*;
    use ofpid_plant::{ChainSpec, UrdfChain, UrdfPlant};

    fn urdf<const N: usize>(path: &str) -> UrdfPlant<N> {
        let p = format!("{}/../{path}", env!("CARGO_MANIFEST_DIR"));
        UrdfPlant::<N>::new(&UrdfChain::from_file(&p, &ChainSpec::default()).unwrap()).unwrap()
    }

    /// Largest harmonic above `degree` of `f` along `q_k` (16 points), relative to `f`'s size
    /// or `floor`, whichever is larger.
    fn excess_harmonic(f: &dyn Fn(f64) -> f64, degree: u32, floor: f64) -> f64 {
        let n = 16;
        let v: Vec<f64> = (0..n)
            .map(|i| f(2.0 * std::f64::consts::PI * i as f64 / n as f64))
            .collect();
        let size = v.iter().fold(floor, |m, x| m.max(x.abs()));
        let mut worst = 0.0f64;
        for m in (degree + 1)..=(n as u32 / 2) {
            let (mut c, mut s) = (0.0, 0.0);
            for (i, x) in v.iter().enumerate() {
                let t = 2.0 * std::f64::consts::PI * (m as f64) * i as f64 / n as f64;
                c += x * t.cos();
                s += x * t.sin();
            }
            worst = worst.max((c * c + s * s).sqrt() / n as f64 / size);
        }
        worst
    }

    /// The degrees the grid margins rest on ([`TrigDegrees`]): along each joint, `M`, `C` and
    /// `U` of the UR5, the six-joint chain and the arm have no harmonic above them.
    fn check_degrees<P: Plant<N>, const N: usize>(p: &P) {
        let d = p.trig_degrees().unwrap();
        let mut rng = crate::sampling::rng(4, 4);
        for _ in 0..3 {
            let q0 = crate::sampling::torus_state::<N>(&mut rng);
            for k in 0..N {
                let at = |t: f64| {
                    let mut q = q0;
                    q[k] = t;
                    q
                };
                let u = |t: f64| p.potential_energy(&at(t));
                assert!(
                    excess_harmonic(&u, d.potential[k], 1e-9) < 1e-9,
                    "U, joint {k}"
                );
                // entries that vanish are compared with the size of the whole matrix
                let msize = p.mass_matrix(&q0).norm();
                let csize = p.coriolis_matrix(&q0, &Vector::<N>::repeat(1.0)).norm() + msize;
                for i in 0..N {
                    for j in 0..N {
                        let m = |t: f64| p.mass_matrix(&at(t))[(i, j)];
                        assert!(
                            excess_harmonic(&m, d.mass[k], msize) < 1e-9,
                            "M{i}{j}, joint {k}"
                        );
                        let mut e = Vector::<N>::zeros();
                        e[j] = 1.0;
                        let c = |t: f64| p.coriolis_matrix(&at(t), &e)[(i, (j + 1) % N)];
                        let x = excess_harmonic(&c, d.mass[k], csize);
                        assert!(x < 1e-9, "C{i}{}, joint {k}: {x} {}", (j + 1) % N, N);
                    }
                }
            }
        }
    }

    #[test]
    fn the_trigonometric_degrees_hold() {
        check_degrees(&TwoLinkArm::paper());
        check_degrees(&urdf::<6>("examples/ur5.urdf"));
        check_degrees(&urdf::<6>("plant-model/data/six.urdf"));
        check_degrees(&urdf::<4>("plant-model/data/spatial4.urdf"));
    }

    /// A coarse grid, where the margins matter: no state of a dense random search lies outside
    /// the certified bounds, and the margins are not needlessly wide.
    fn dense_inside<P: Plant<N> + Sync, const N: usize>(p: &P, points: usize, tight: f64) {
        let b = sampled_bounds(p, points);
        assert_eq!(b.basis, Basis::Grid { points }, "{points}");
        let dirs = directions::<N>();
        let mut rng = crate::sampling::rng(8, 8);
        let (mut lo, mut hi, mut cm, mut gg) = (f64::INFINITY, 0.0f64, 0.0f64, 0.0f64);
        for _ in 0..20_000 {
            let q = crate::sampling::torus_state::<N>(&mut rng);
            let f = state_figures(p, &q, &dirs);
            lo = lo.min(f.lmin);
            hi = hi.max(f.lmax);
            cm = cm.max(f.cm);
            gg = gg.max(f.grad);
        }
        let bb = &b.bounds;
        assert!(bb.mass_min <= lo && hi <= bb.mass_max, "{b:?}: {lo} {hi}");
        assert!(cm <= bb.coriolis, "{b:?}: {cm}");
        assert!(gg <= b.gravity_gradient.bound, "{b:?}: {gg}");
        let spread = hi - lo;
        assert!(bb.mass_max - hi < tight * spread, "{b:?}: {hi}");
        assert!(lo - bb.mass_min < tight * spread, "{b:?}: {lo}");
        assert!(b.gravity_gradient.bound < (1.0 + tight) * gg, "{b:?}: {gg}");
    }

    #[test]
    fn grid_margins_are_proven_bounds() {
        dense_inside(&TwoLinkArm::paper(), 12, 0.1);
        dense_inside(&TwoLinkArm::paper(), 181, 1e-3);
        dense_inside(&urdf::<2>("plant-model/data/arm2.urdf"), 24, 0.1);
        dense_inside(&urdf::<4>("plant-model/data/spatial4.urdf"), 14, 0.6);
    }

    /// The arm: `dG/dq = [[t4 c1 + t5 c12, t5 c12], [t5 c12, t5 c12]]`; the grid bound
    /// encloses its largest norm, found on a fine scan, by less than 0.1 %.
    #[test]
    fn arm_gravity_gradient_against_the_closed_form() {
        let arm = TwoLinkArm::paper();
        let p = arm.params();
        let mut best = 0.0f64;
        let n = 720;
        for i in 0..n {
            for j in 0..n {
                let (q1, q2) = (
                    i as f64 * 2.0 * std::f64::consts::PI / n as f64,
                    j as f64 * 2.0 * std::f64::consts::PI / n as f64,
                );
                let c12 = p.theta5 * (q1 + q2).cos();
                let m = Matrix::<2>::new(p.theta4 * q1.cos() + c12, c12, c12, c12);
                best = best.max(sym_norm(&m));
            }
        }
        let b = sampled_bounds(&arm, 181).gravity_gradient;
        assert!(b.basis.is_certificate());
        assert!(b.bound >= best && b.bound < best * 1.001, "{b:?} vs {best}");
        assert!(b.margin > 0.0);
    }
}
