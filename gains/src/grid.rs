//! Conditions (23) and (24) on a grid: gravity figures sampled over the torus, the box of
//! `dq` outside of which an analytic tail bound proves them, the grid evaluation itself
//! ([`gravity_conditions`]) and the smallest common `Kp` scale the designer needs.
//!
//! For more joints than a grid affords ([`GravityEval::for_joints`]) the same figures are
//! estimated from random states ([`GravityEval::Sampled`]): the spread of `G` and `U` from
//! states uniform on the torus, the ratios from every single-joint grid line plus random `dq`
//! in the box (uniform, along random directions at geometrically spaced radii towards 0, and
//! on random subsets of the grid's axis points), the worst then refined by a local search
//! ([`crate::refine`]). That is an estimate, not a certificate: [`GravityCheck::basis`] says
//! which. On a grid, margins between the grid points (from derivative bounds, see
//! `proven_lower_bounds`) make the figures proven lower bounds ([`GravityCheck::proven`]).
//!
//! Units: `q`, `dq` in rad, `G` in N m, `U` in J, gains in N m/rad.

use crate::conditions::{min_of, GravityModel};
use crate::lemma::lemma1;
use crate::refine::{self, Refine, Worst};
use crate::sampling::{self, Basis, Sampling};
use ofpid_core::{Saturation, Vector};
use rand::Rng;

/// Resolution of the grids used for (23)/(24).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GridSpec {
    /// Points per joint over `[0, 2 pi)` for the spread of `G` and `U`.
    pub torus: usize,
    /// Uniformly spaced points per joint over the box `[-R_j, R_j]` of `dq` (made odd).
    pub uniform: usize,
    /// Geometrically spaced points per joint and sign from `delta/100` to `R_j`, so that
    /// the limit `dq -> 0` of the ratios is resolved.
    pub near_zero: usize,
}

impl GridSpec {
    /// A grid for 2 joints: about 10^5 points, a few tens of ms in release.
    pub const DEFAULT: Self = Self {
        torus: 181,
        uniform: 241,
        near_zero: 60,
    };
    /// A coarse grid for searches.
    pub const COARSE: Self = Self {
        torus: 73,
        uniform: 101,
        near_zero: 30,
    };

    fn axis_len(&self) -> usize {
        (self.uniform | 1) + 2 * self.near_zero + 4
    }
}

/// How (23)/(24) and the gravity figures are evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GravityEval {
    /// On the grids of `GridSpec` over the torus and the box of `dq` (a lower bound up to the
    /// grid's resolution; `torus^N` and `axis^N` evaluations).
    Grid(GridSpec),
    /// From random states: `samples` over the torus and `samples` values of `dq` in the box
    /// (plus the single-joint lines of `spec`), seed `seed`. An estimate.
    Sampled {
        /// The axis points of the single-joint lines and the geometric radii.
        spec: GridSpec,
        /// Random states on the torus, and random `dq` in the box.
        samples: usize,
        /// Seed (PCG64).
        seed: u64,
    },
}

impl GravityEval {
    /// `spec` on a grid if both its grids fit `sampling.grid_limit` for `N` joints, else
    /// `sampling.samples` random states with `sampling.seed`.
    pub fn for_joints<const N: usize>(spec: GridSpec, sampling: &Sampling) -> Self {
        if sampling.grid_fits::<N>(spec.torus.max(8)) && sampling.grid_fits::<N>(spec.axis_len()) {
            GravityEval::Grid(spec)
        } else {
            GravityEval::Sampled {
                spec,
                samples: sampling.samples.max(1),
                seed: sampling.seed,
            }
        }
    }

    /// The grid resolution (of the grid, or of the single-joint lines of a sample).
    pub fn spec(&self) -> GridSpec {
        match *self {
            GravityEval::Grid(s) | GravityEval::Sampled { spec: s, .. } => s,
        }
    }

    /// What the figures rest on.
    pub fn basis(&self) -> Basis {
        match *self {
            GravityEval::Grid(s) => Basis::Grid {
                points: s.torus.max(8),
            },
            GravityEval::Sampled { samples, seed, .. } => Basis::Sampled { samples, seed },
        }
    }
}

impl Default for GridSpec {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Gravity figures at a setpoint, from sampling the torus `[0, 2 pi)^N`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GravityStats<const N: usize> {
    /// `G(q_d)` (N m).
    pub g_d: Vector<N>,
    /// `U(q_d)` (J).
    pub u_d: f64,
    /// `dG_i/dq_i` at `q_d` (N m/rad), central differences.
    pub stiffness: Vector<N>,
    /// `max G_i - min G_i` over the torus, plus 5 % (N m).
    pub spread: Vector<N>,
    /// `U(q_d) - min U` over the torus, plus 5 % (J).
    pub u_drop: f64,
    /// Where the smallest `U` was found (rad).
    pub u_min_at: Vector<N>,
    /// A grid over the torus or random states.
    pub basis: Basis,
    /// On a grid, for a model that states the degrees of `U`: the derivative bounds that
    /// make (23)/(24) proven between the grid points; `None` otherwise.
    pub proof: Option<GravityProof<N>>,
}

/// Bounds over the whole torus that the margins of (23)/(24) between `dq` grid points rest on
/// (from a torus grid, proven as the bounds of `M` are, [`crate::bounds::sampled_bounds`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GravityProof<const N: usize> {
    /// Degree of `U` in each joint angle.
    pub degrees: [u32; N],
    /// `max U - min U` (J), bounded from above.
    pub u_spread: f64,
    /// `max_q |dG/dq(q)|_2` (N m/rad), bounded from above.
    pub hessian: f64,
    /// `dG/dq(q_d)` (N m/rad), central differences, made symmetric.
    pub hessian_d: ofpid_plant::Matrix<N>,
    /// Bound of the error of `hessian_d` in the Frobenius norm (N m/rad).
    pub hessian_d_error: f64,
}

/// Samples `model` over the torus with `points` per joint and differentiates at `q_d`.
pub fn gravity_stats<const N: usize>(
    model: &dyn GravityModel<N>,
    setpoint: &Vector<N>,
    points: usize,
) -> GravityStats<N> {
    let points = points.max(8);
    let step = 2.0 * core::f64::consts::PI / points as f64;
    let degrees = model.potential_degrees();
    let mut acc = StatsAcc::new();
    let mut hess = 0.0f64;
    for_each_index::<N>(points, |idx| {
        let q = Vector::<N>::from_fn(|j, _| idx[j] as f64 * step);
        acc.add(model, q);
        if degrees.is_some() {
            hess = hess.max(sym_norm(&model_jacobian(model, &q)));
        }
    });
    let (umin, umax) = (acc.umin, acc.umax);
    let mut stats = acc.finish(model, setpoint, Basis::Grid { points });
    let Some(degrees) = degrees else {
        return stats;
    };
    // the margins of the bounds of M (crate::bounds), with the degrees of U
    let a: f64 = degrees
        .iter()
        .map(|&d| (d as f64).powi(2) * step * step / 16.0)
        .sum();
    if 2.0 * a >= 0.5 {
        return stats;
    }
    let u_spread = (umax - umin).max(0.0) / (1.0 - 2.0 * a);
    // the spread of each G_j and the drop of U, at least the grid's plus the proven margin
    let g_margin = 1.0 / (1.0 - 2.0 * a);
    stats.spread = stats.spread.map(|x| x.max(x / 1.05 * g_margin));
    stats.u_drop = stats.u_drop.max(stats.u_d - umin + a * u_spread);
    let pmax = degrees.iter().copied().max().unwrap_or(0) as f64;
    let h = crate::bounds::GRADIENT_STEP;
    let fd_error = N as f64 * h * h / 6.0 * pmax.powi(4) * u_spread / 2.0;
    stats.proof = Some(GravityProof {
        degrees,
        u_spread,
        hessian: (hess + fd_error) / (1.0 - 2.0 * a),
        hessian_d: model_jacobian(model, setpoint),
        hessian_d_error: fd_error,
    });
    stats
}

/// `dG/dq(q)` of a gravity model by central differences, made symmetric (as
/// [`crate::bounds::gravity_jacobian`] for a plant).
fn model_jacobian<const N: usize>(
    model: &dyn GravityModel<N>,
    q: &Vector<N>,
) -> ofpid_plant::Matrix<N> {
    let h = crate::bounds::GRADIENT_STEP;
    let mut j = ofpid_plant::Matrix::<N>::zeros();
    for k in 0..N {
        let mut qp = *q;
        let mut qm = *q;
        qp[k] += h;
        qm[k] -= h;
        j.set_column(k, &((model.gravity(&qp) - model.gravity(&qm)) / (2.0 * h)));
    }
    (j + j.transpose()) * 0.5
}

/// Smallest and largest eigenvalue of a symmetric matrix.
fn sym_eig<const N: usize>(m: &ofpid_plant::Matrix<N>) -> (f64, f64) {
    let d = nalgebra::DMatrix::from_fn(N, N, |i, j| 0.5 * (m[(i, j)] + m[(j, i)]));
    let e = d.symmetric_eigenvalues();
    (e.min(), e.max())
}

fn sym_norm<const N: usize>(m: &ofpid_plant::Matrix<N>) -> f64 {
    let (lo, hi) = sym_eig(m);
    lo.abs().max(hi.abs())
}

/// [`gravity_stats`] from `samples` states uniform on the torus (seed `seed`): an estimate.
pub fn gravity_stats_sampled<const N: usize>(
    model: &dyn GravityModel<N>,
    setpoint: &Vector<N>,
    samples: usize,
    seed: u64,
) -> GravityStats<N> {
    let samples = samples.max(1);
    let mut rng = sampling::rng(seed, 2);
    let mut acc = StatsAcc::new();
    for _ in 0..samples {
        acc.add(model, sampling::torus_state::<N>(&mut rng));
    }
    acc.finish(model, setpoint, Basis::Sampled { samples, seed })
}

/// [`gravity_stats`] or [`gravity_stats_sampled`], as `eval` says.
pub fn gravity_stats_for<const N: usize>(
    model: &dyn GravityModel<N>,
    setpoint: &Vector<N>,
    eval: &GravityEval,
) -> GravityStats<N> {
    match *eval {
        GravityEval::Grid(g) => gravity_stats(model, setpoint, g.torus),
        GravityEval::Sampled { samples, seed, .. } => {
            gravity_stats_sampled(model, setpoint, samples, seed)
        }
    }
}

/// Running extremes of `G` and `U`.
struct StatsAcc<const N: usize> {
    gmin: Vector<N>,
    gmax: Vector<N>,
    umin: f64,
    umax: f64,
    umin_at: Vector<N>,
}

impl<const N: usize> StatsAcc<N> {
    fn new() -> Self {
        Self {
            gmin: Vector::<N>::repeat(f64::INFINITY),
            gmax: Vector::<N>::repeat(f64::NEG_INFINITY),
            umin: f64::INFINITY,
            umax: f64::NEG_INFINITY,
            umin_at: Vector::<N>::zeros(),
        }
    }

    fn add(&mut self, model: &dyn GravityModel<N>, q: Vector<N>) {
        let g = model.gravity(&q);
        self.gmin = self.gmin.inf(&g);
        self.gmax = self.gmax.sup(&g);
        let u = model.potential(&q);
        self.umax = self.umax.max(u);
        if u < self.umin {
            self.umin = u;
            self.umin_at = q;
        }
    }

    fn finish(
        self,
        model: &dyn GravityModel<N>,
        setpoint: &Vector<N>,
        basis: Basis,
    ) -> GravityStats<N> {
        let g_d = model.gravity(setpoint);
        let u_d = model.potential(setpoint);
        let (umin, u_min_at) = if u_d < self.umin {
            (u_d, *setpoint)
        } else {
            (self.umin, self.umin_at)
        };
        let h = 1e-5;
        let stiffness = Vector::<N>::from_fn(|j, _| {
            let mut qp = *setpoint;
            let mut qm = *setpoint;
            qp[j] += h;
            qm[j] -= h;
            (model.gravity(&qp)[j] - model.gravity(&qm)[j]) / (2.0 * h)
        });
        GravityStats {
            g_d,
            u_d,
            stiffness,
            spread: (self.gmax - self.gmin) * 1.05,
            u_drop: (u_d - umin) * 1.05 + 1e-12,
            u_min_at,
            basis,
            proof: None,
        }
    }
}

/// Calls `f` with every index vector of `{0..points}^N` (an odometer; no allocation).
pub fn for_each_index<const N: usize>(points: usize, mut f: impl FnMut(&[usize; N])) {
    let mut idx = [0usize; N];
    if points == 0 {
        return;
    }
    loop {
        f(&idx);
        let mut j = 0;
        loop {
            if j == N {
                return;
            }
            idx[j] += 1;
            if idx[j] < points {
                break;
            }
            idx[j] = 0;
            j += 1;
        }
    }
}

/// The `k`-th grid point of an axis with box radius `r` (rad).
pub(crate) fn axis_point(grid: &GridSpec, sat: &Saturation, r: f64, k: usize) -> f64 {
    let nu = grid.uniform | 1;
    if k < nu {
        // exact 0 in the middle: r (2k - (nu-1)) / (nu-1)
        return r * (2.0 * k as f64 - (nu - 1) as f64) / (nu - 1) as f64;
    }
    let k = k - nu;
    let ng = grid.near_zero;
    if k < 2 * ng {
        let lo = sat.delta() * 1e-2;
        let i = k / 2;
        let x = if ng > 1 {
            lo * libm::pow(r / lo, i as f64 / (ng - 1) as f64)
        } else {
            lo
        };
        let x = x.min(r);
        return if k % 2 == 0 { x } else { -x };
    }
    let special = [sat.delta(), -sat.delta(), sat.beta(), -sat.beta()];
    special[k - 2 * ng].clamp(-r, r)
}

/// Calls `f` with every `dq` at which (23)/(24) are evaluated in the box of half-widths
/// `radius`: the grid of `eval`, or (sampled) every single-joint grid line and then the random
/// points. The random points are a function of the seed and `radius` only.
pub(crate) fn for_each_dq<const N: usize>(
    eval: &GravityEval,
    sat: &Saturation,
    radius: &Vector<N>,
    mut f: impl FnMut(&Vector<N>),
) {
    match *eval {
        GravityEval::Grid(grid) => for_each_index::<N>(grid.axis_len(), |idx| {
            let dq = Vector::<N>::from_fn(|j, _| axis_point(&grid, sat, radius[j], idx[j]));
            f(&dq);
        }),
        GravityEval::Sampled {
            spec,
            samples,
            seed,
        } => {
            let len = spec.axis_len();
            for j in 0..N {
                for k in 0..len {
                    let mut dq = Vector::<N>::zeros();
                    dq[j] = axis_point(&spec, sat, radius[j], k);
                    f(&dq);
                }
            }
            let mut rng = sampling::rng(seed, 3);
            let rmax = radius.max().max(f64::MIN_POSITIVE);
            let lo = (sat.delta() * 1e-2 / rmax).min(1.0);
            for i in 0..samples {
                let dq = match i % 3 {
                    // uniform in the box
                    0 => Vector::<N>::from_fn(|j, _| radius[j] * rng.gen_range(-1.0..=1.0)),
                    // along a random direction, at a radius spaced geometrically towards 0
                    1 => {
                        let t = lo * libm::pow(1.0 / lo, rng.gen_range(0.0..=1.0));
                        Vector::<N>::from_fn(|j, _| radius[j] * t * rng.gen_range(-1.0..=1.0))
                    }
                    // some joints on their axis points (0, the kinks delta and beta, ...)
                    _ => Vector::<N>::from_fn(|j, _| {
                        if rng.gen_bool(0.5) {
                            0.0
                        } else {
                            axis_point(&spec, sat, radius[j], rng.gen_range(0..len))
                        }
                    }),
                };
                f(&dq);
            }
        }
    }
}

/// (23)/(24) ratios over all `dq`, as computed by [`gravity_conditions`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GravityCheck<const N: usize> {
    /// Lower bound of `inf [U - U_d - dq.G_d + (1/4) dq^T Kp dq] / |s|^2` (primary (23)).
    pub r23: f64,
    /// The same with `(1/2) dq^T Kp dq`.
    pub r23_half: f64,
    /// Lower bound of `inf [s^T (G(q) - G_d) + s^T Kp dq] / |s|^2` (24).
    pub r24: f64,
    /// Grid point of the worst (23) ratio (rad).
    pub at23: Vector<N>,
    /// Grid point of the worst (23)-with-1/2 ratio (rad).
    pub at23_half: Vector<N>,
    /// Grid point of the worst (24) ratio (rad).
    pub at24: Vector<N>,
    /// Half-widths of the box of `dq` that was gridded (rad).
    pub radius: Vector<N>,
    /// A grid or random states (an estimate).
    pub basis: Basis,
    /// `true` if `r23`, `r23_half` and `r24` are proven lower bounds over every `dq`: a grid
    /// with the margins between its points ([`GravityStats::proof`]) and the analytic tail.
    /// Otherwise they are the worst values found (at grid points or samples): an estimate.
    pub proven: bool,
    /// The smallest ratios at the grid points or samples themselves, before any margin:
    /// (23), (23) with 1/2, (24).
    pub found: [f64; 3],
}

/// Box half-widths `R_j` outside of which the analytic tail bounds give ratios of at least
/// `t23` for (23) with factor `c23` and `t24` for (24).
///
/// (24): each term `s_i (dG_i + kp_i dq_i) >= -beta^alpha gamma_i =: -N_i`, and for
/// `|dq_j| >= beta` the term `j` is `>= beta^alpha (kp_j |dq_j| - gamma_j)`; so outside
/// `R_j = max(beta, (sum N + t24 n beta^(2 alpha)) / (beta^alpha kp_j))` the sum is
/// `>= t24 n beta^(2 alpha) >= t24 |s|^2`.
/// (23): `LHS >= -U_drop + sum_i (c kp_i dq_i^2 - |G_di| |dq_i|)`, each term
/// `>= -G_di^2/(4 c kp_i)`; `R_j` solves `c kp_j R^2 - |G_dj| R = W_j` with
/// `W_j = U_drop + sum_{i != j} G_di^2/(4 c kp_i) + t23 n beta^(2 alpha)`.
pub fn tail_radius<const N: usize>(
    stats: &GravityStats<N>,
    sat: &Saturation,
    kp: &Vector<N>,
    c23: f64,
    t23: f64,
    t24: f64,
) -> Vector<N> {
    let lvl = sat.level();
    let n = N as f64;
    let sum_n: f64 = stats.spread.iter().map(|g| lvl * g).sum();
    let quad: Vector<N> = Vector::from_fn(|i, _| stats.g_d[i] * stats.g_d[i] / (4.0 * c23 * kp[i]));
    let quad_sum: f64 = quad.iter().sum();
    Vector::from_fn(|j, _| {
        let r24 = sat
            .beta()
            .max((sum_n + t24 * n * lvl * lvl) / (lvl * kp[j]));
        let w = stats.u_drop + quad_sum - quad[j] + t23 * n * lvl * lvl;
        let g = stats.g_d[j].abs();
        let ck = c23 * kp[j];
        let r23 = (g + libm::sqrt(g * g + 4.0 * ck * w)) / (2.0 * ck);
        1.05 * r24.max(r23)
    })
}

/// Evaluates the (23) and (24) ratios for setpoint `q_d` and gains `kp` over all `dq`:
/// on a grid over the box of [`tail_radius`] (uniform plus geometric towards 0) and, outside
/// it, by the analytic tail bound. The ratios reported are the minimum of the grid minimum
/// and the tail bound, so they are lower bounds up to the grid's resolution.
///
/// `half_kd` is `lambda_M(Kd)/2`; it sets the tail target of (24).
pub fn gravity_conditions<const N: usize>(
    model: &dyn GravityModel<N>,
    sat: &Saturation,
    setpoint: &Vector<N>,
    kp: &Vector<N>,
    half_kd: f64,
    grid: GridSpec,
) -> GravityCheck<N> {
    gravity_conditions_with(model, sat, setpoint, kp, half_kd, &GravityEval::Grid(grid))
}

/// [`gravity_conditions`] on a grid or from random states, as `eval` says. From random
/// states the torus spread (hence the box and the tail bound) and the minimum over the box
/// are estimates: [`GravityCheck::basis`] is [`Basis::Sampled`].
pub fn gravity_conditions_with<const N: usize>(
    model: &dyn GravityModel<N>,
    sat: &Saturation,
    setpoint: &Vector<N>,
    kp: &Vector<N>,
    half_kd: f64,
    eval: &GravityEval,
) -> GravityCheck<N> {
    let stats = gravity_stats_for(model, setpoint, eval);
    let lemma = lemma1(sat);
    let (kp_min, _) = min_of(kp);
    // Tail targets well above the usual infimum (which is near dq = 0 or at moderate dq).
    let t23 = kp_min / (lemma.rho * lemma.rho);
    let t24 = half_kd + 2.0 * kp_min / lemma.rho;
    let radius = tail_radius(&stats, sat, kp, 0.25, t23, t24);
    let mut out = GravityCheck {
        r23: t23,
        r23_half: t23,
        r24: t24,
        at23: Vector::repeat(f64::INFINITY),
        at23_half: Vector::repeat(f64::INFINITY),
        at24: Vector::repeat(f64::INFINITY),
        radius,
        basis: eval.basis(),
        proven: false,
        found: [t23, t23, t24],
    };
    let sampled = matches!(eval, GravityEval::Sampled { .. });
    let k = if sampled { REFINE_DQ.starts } else { 1 };
    let mut worst = [Worst::<N>::new(k), Worst::<N>::new(k), Worst::<N>::new(k)];
    // and the worst per scale of |dq| (bands of a factor 2 from delta/100), so that a narrow
    // failure far from 0 is searched even when the worst samples all lie near 0
    let lo = sat.delta() * 1e-2;
    let band = |dq: &Vector<N>| -> usize {
        let m = dq.amax().max(lo);
        ((m / lo).log2().floor() as usize).min(DQ_BANDS - 1)
    };
    let mut banded = vec![[Worst::<N>::new(1), Worst::<N>::new(1), Worst::<N>::new(1)]; DQ_BANDS];
    let ratios = |dq: &Vector<N>| -> Option<[f64; 3]> {
        let p = point_terms(model, sat, setpoint, &stats, dq)?;
        let quad: f64 = (0..N).map(|j| kp[j] * dq[j] * dq[j]).sum();
        let lin: f64 = (0..N).map(|j| kp[j] * p.sdq[j]).sum();
        Some([
            (p.h0 + 0.25 * quad) / p.s2,
            (p.h0 + 0.5 * quad) / p.s2,
            (p.sg + lin) / p.s2,
        ])
    };
    for_each_dq(eval, sat, &radius, |dq| {
        let Some(r) = ratios(dq) else {
            return;
        };
        if r[0] < out.r23 {
            out.r23 = r[0];
            out.at23 = *dq;
        }
        if r[1] < out.r23_half {
            out.r23_half = r[1];
            out.at23_half = *dq;
        }
        if r[2] < out.r24 {
            out.r24 = r[2];
            out.at24 = *dq;
        }
        if sampled {
            for (w, v) in worst.iter_mut().zip(r) {
                w.add(v, dq);
            }
            for (w, v) in banded[band(dq)].iter_mut().zip(r) {
                w.add(v, dq);
            }
        }
    });
    if sampled {
        // the worst samples start a local search over dq (any dq in R^N is a valid witness)
        let one = Vector::<N>::repeat(1.0);
        for (i, w) in worst.iter().enumerate() {
            let f = |dq: &Vector<N>| ratios(dq).map_or(f64::INFINITY, |r| r[i]);
            let mut starts = w.items().to_vec();
            for b in &banded {
                starts.extend_from_slice(b[i].items());
            }
            let r = Refine {
                starts: starts.len(),
                ..REFINE_DQ
            };
            let best = refine::minimise(&f, &starts, &one, &r);
            let (value, at) = match i {
                0 => (&mut out.r23, &mut out.at23),
                1 => (&mut out.r23_half, &mut out.at23_half),
                _ => (&mut out.r24, &mut out.at24),
            };
            if best.value < *value {
                *value = best.value;
                *at = best.at;
            }
        }
    }
    out.found = [out.r23, out.r23_half, out.r24];
    if let (GravityEval::Grid(spec), Some(proof)) = (eval, stats.proof.as_ref()) {
        let rhs = [0.0, 0.0, half_kd];
        let lower =
            proven_lower_bounds(model, sat, setpoint, &stats, proof, kp, &radius, spec, rhs);
        out.r23 = out.r23.min(lower[0]);
        out.r23_half = out.r23_half.min(lower[1]);
        out.r24 = out.r24.min(lower[2]);
        out.proven = true;
    }
    out
}

/// Lower bounds of the (23) (1/4 and 1/2) and (24) ratios over the box of `dq` (`radius`),
/// between the grid points too.
///
/// * Inside `[-delta, delta]^N` `s` is linear (`s = s'(0) dq`): by Taylor's theorem at
///   `dq = 0`, `U(q_d + dq) - U_d - dq.G_d = dq^T H_d dq/2 + R` with `|R| <= T |dq|^3/6`, and
///   `dq.(G(q_d + dq) - G_d) = dq^T H_d dq + R'` with `|R'| <= T |dq|^3/2`, where
///   `H_d = dG/dq(q_d)` and `T = sigma^3 (max U - min U)/2` bounds every third directional
///   derivative of `U` (Bernstein's inequality along a line: `t -> U(q + t w)` is a sum of
///   `cos`/`sin` of frequencies at most `sigma = sqrt(sum_k p_k^2)` for a unit `w`). So the
///   (23) ratio is at least `(lambda_m(H_d/2 + c Kp) - T sqrt(N) delta/6)/s'(0)^2` and the (24)
///   ratio at least `(lambda_m(H_d + Kp) - T sqrt(N) delta/2)/s'(0)`.
/// * On every other cell of the grid (the kinks `0`, `+-delta`, `+-beta` are grid points, so
///   `s` is smooth inside a cell) the numerator is at least its smallest corner value less
///   `sum_k h_k^2/8 max d^2/d dq_k^2` (multilinear interpolation, as for `M`), with the second
///   derivatives bounded from `|dG/dq| <= hessian`, `|d^3 U| <= p^3 (max U - min U)/2`, the
///   spread of `G`, and `s'`, `s''` at the cell's ends (monotone on each piece); `|s|^2` lies
///   between its values at the cell's corners nearest to and farthest from 0.
#[allow(clippy::too_many_arguments)]
fn proven_lower_bounds<const N: usize>(
    model: &dyn GravityModel<N>,
    sat: &Saturation,
    setpoint: &Vector<N>,
    stats: &GravityStats<N>,
    proof: &GravityProof<N>,
    kp: &Vector<N>,
    radius: &Vector<N>,
    spec: &GridSpec,
    rhs: [f64; 3],
) -> [f64; 3] {
    let n = N as f64;
    let (delta, beta, alpha) = (sat.delta(), sat.beta(), sat.alpha());
    let slope0 = sat.s(delta) / delta;
    let half_spread = proof.u_spread / 2.0;
    let sigma = proof
        .degrees
        .iter()
        .map(|&p| (p as f64).powi(2))
        .sum::<f64>()
        .sqrt();
    let third = sigma.powi(3) * half_spread;
    // the Taylor box [-e0, e0]^N around 0, e0 = delta/16 (so that the remainder is small)
    let e0 = delta / 16.0;
    // the grid: sorted axis points, with +-e0
    let axes: Vec<Vec<f64>> = (0..N)
        .map(|j| {
            let mut v: Vec<f64> = (0..spec.axis_len())
                .map(|k| axis_point(spec, sat, radius[j], k))
                .chain([e0.min(radius[j]), -e0.min(radius[j])])
                .collect();
            v.sort_by(f64::total_cmp);
            v.dedup();
            v
        })
        .collect();
    let rmax = n.sqrt() * e0;
    let kpm = ofpid_plant::Matrix::<N>::from_diagonal(kp);
    let e = proof.hessian_d_error;
    let inner23 = |c: f64| {
        (sym_eig(&(proof.hessian_d * 0.5 + kpm * c)).0 - 0.5 * e - third * rmax / 6.0)
            / (slope0 * slope0)
    };
    let mut out = [
        inner23(0.25),
        inner23(0.5),
        (sym_eig(&(proof.hessian_d + kpm)).0 - e - 0.5 * third * rmax) / slope0,
    ];
    // per point: U - U_d - dq.G_d, dq^T Kp dq, s^T (G - G_d) + s^T Kp dq
    let vertex = |dq: &Vector<N>| -> [f64; 3] {
        let q = setpoint + dq;
        let s = dq.map(|x| sat.s(x));
        let g = model.gravity(&q) - stats.g_d;
        [
            model.potential(&q) - stats.u_d - dq.dot(&stats.g_d),
            (0..N).map(|j| kp[j] * dq[j] * dq[j]).sum(),
            s.dot(&g) + (0..N).map(|j| kp[j] * s[j] * dq[j]).sum::<f64>(),
        ]
    };
    let len: Vec<usize> = axes.iter().map(Vec::len).collect();
    let mut stride = vec![1usize; N + 1];
    for j in 0..N {
        stride[j + 1] = stride[j] * len[j];
    }
    let vals: Vec<[f64; 3]> = (0..stride[N])
        .map(|i| {
            vertex(&Vector::<N>::from_fn(|j, _| {
                axes[j][(i / stride[j]) % len[j]]
            }))
        })
        .collect();
    // |s'| and |s''| bounds on [a, b] (0 <= a < b, within one smooth piece)
    let slopes = |a: f64, b: f64| -> Option<(f64, f64)> {
        let tol = 1e-12 * beta;
        if b <= delta + tol {
            Some((slope0, 0.0))
        } else if a >= beta - tol {
            Some((0.0, 0.0))
        } else if a >= delta - tol && b <= beta + tol {
            let a = a.max(delta);
            let d1 = alpha * a.powf(alpha - 1.0).max(b.powf(alpha - 1.0));
            let d2 = alpha * (alpha - 1.0).abs() * a.powf(alpha - 2.0).max(b.powf(alpha - 2.0));
            Some((d1, d2))
        } else {
            None // a kink inside the cell: cannot happen, the kinks are grid points
        }
    };
    let third_g: Vec<f64> = (0..N)
        .map(|k| {
            let pk = proof.degrees[k] as f64;
            proof
                .degrees
                .iter()
                .map(|&pj| pk * pk * pj as f64 * half_spread)
                .sum::<f64>()
        })
        .collect();
    let level = sat.level();
    // corner data: the three numerators and |s|^2
    let corner_of = |v: &[f64; 3], dq: &Vector<N>| -> [f64; 4] {
        let s2: f64 = dq.iter().map(|x| sat.s(*x).powi(2)).sum();
        [v[0] + 0.25 * v[1], v[0] + 0.5 * v[1], v[2], s2]
    };
    // The smallest ratios at the grid points; a condition that fails there fails (a witness)
    let mut found = [f64::INFINITY; 3];
    for (i, v) in vals.iter().enumerate() {
        let dq = Vector::<N>::from_fn(|j, _| axes[j][(i / stride[j]) % len[j]]);
        let c = corner_of(v, &dq);
        if c[3] > 0.0 {
            for r in 0..3 {
                found[r] = found[r].min(c[r] / c[3]);
            }
        }
    }
    // what each cell must show: ratio >= target, 2 % below the grid's minimum (or halfway
    // to the right-hand side); nothing for a condition the grid already refutes
    let target: [f64; 3] = core::array::from_fn(|r| {
        let t = found[r] - 0.02 * found[r].abs();
        if found[r] <= rhs[r] {
            f64::NEG_INFINITY
        } else if t <= rhs[r] {
            0.5 * (found[r] + rhs[r])
        } else {
            t
        }
    });
    // On the cell [lo, hi] with corners `c`: for each ratio, whether num - t |s|^2 >= 0 on
    // the whole cell (its smallest corner value less the interpolation margin: the curvature
    // of num bounded from above, and that of -t |s|^2, which is <= 0 for t >= 0 and
    // alpha >= 1/2), and the decoupled bound (num's lower bound over |s|^2's range).
    // Also the coordinate to split (largest margin).
    let cell = |lo: &[f64; N], hi: &[f64; N], c: &dyn Fn(usize) -> [f64; 4]| {
        let (mut s2min, mut s2max) = (0.0, 0.0);
        let mut m = [0.0f64; 3];
        let mut ms = [0.0f64; 3];
        let (mut widest, mut wmax) = (0, -1.0);
        for k in 0..N {
            let (a, b) = if lo[k] >= 0.0 {
                (lo[k], hi[k])
            } else {
                (-hi[k], -lo[k])
            };
            s2min += sat.s(a).powi(2);
            s2max += sat.s(b).powi(2);
            let w2 = (hi[k] - lo[k]).powi(2) / 8.0;
            let hkk = proof
                .hessian
                .min(proof.degrees[k].pow(2) as f64 * half_spread);
            let Some((d1, d2)) = slopes(a, b) else {
                return ([false; 3], [f64::NEG_INFINITY; 3], k);
            };
            let mk = [
                w2 * (hkk + 0.5 * kp[k]).max(0.0),
                w2 * (hkk + kp[k]).max(0.0),
                w2 * (d2 * (stats.spread[k] + kp[k] * b)
                    + 2.0 * d1 * (proof.hessian + kp[k])
                    + level * third_g[k]),
            ];
            let s2curv = w2 * 2.0 * (d1 * d1 + level * d2);
            for r in 0..3 {
                m[r] += mk[r];
                if target[r] < 0.0 || alpha < 0.5 {
                    ms[r] += s2curv * target[r].abs();
                }
            }
            let share: f64 = mk.iter().sum();
            if share > wmax {
                (widest, wmax) = (k, share);
            }
        }
        let mut fmin = [f64::INFINITY; 3];
        let mut nmin = [f64::INFINITY; 3];
        for corner in 0..(1usize << N) {
            let v = c(corner);
            for r in 0..3 {
                if target[r].is_finite() {
                    fmin[r] = fmin[r].min(v[r] - target[r] * v[3]);
                }
                nmin[r] = nmin[r].min(v[r]);
            }
        }
        let mut ok = [true; 3];
        let mut bound = [f64::INFINITY; 3];
        for r in 0..3 {
            ok[r] = !target[r].is_finite() || fmin[r] - m[r] - ms[r] >= 0.0;
            let num = nmin[r] - m[r];
            bound[r] = if num >= 0.0 { num / s2max } else { num / s2min };
        }
        (ok, bound, widest)
    };
    // the cells: certified against the target, else split in two (branch and bound) at most
    // DEPTH times and into at most LEAVES cells; a cell left uncertified keeps its decoupled
    // bound (valid, looser)
    const DEPTH: usize = 14;
    const LEAVES: usize = 2048;
    let point = |lo: &[f64; N], hi: &[f64; N], corner: usize| {
        Vector::<N>::from_fn(|j, _| if (corner >> j) & 1 == 1 { hi[j] } else { lo[j] })
    };
    let cells: usize = len.iter().map(|l| l.saturating_sub(1)).product();
    let mut stack: Vec<([f64; N], [f64; N], usize)> = Vec::new();
    for c in 0..cells {
        let mut rem = c;
        let mut idx = [0usize; N];
        for j in 0..N {
            idx[j] = rem % (len[j] - 1);
            rem /= len[j] - 1;
        }
        let lo: [f64; N] = core::array::from_fn(|j| axes[j][idx[j]]);
        let hi: [f64; N] = core::array::from_fn(|j| axes[j][idx[j] + 1]);
        if (0..N).all(|j| lo[j].abs().max(hi[j].abs()) <= e0) {
            continue; // the Taylor box, bounded above
        }
        let stored = |corner: usize| {
            let mut i = 0;
            for j in 0..N {
                i += (idx[j] + ((corner >> j) & 1)) * stride[j];
            }
            corner_of(&vals[i], &point(&lo, &hi, corner))
        };
        let (ok, bound, _) = cell(&lo, &hi, &stored);
        if ok.iter().all(|x| *x) {
            continue;
        }
        stack.push((lo, hi, 0));
        let mut leaves = 1usize;
        while let Some((lo, hi, depth)) = stack.pop() {
            let fresh = |corner: usize| {
                let dq = point(&lo, &hi, corner);
                corner_of(&vertex(&dq), &dq)
            };
            let (ok, bound, k) = if depth == 0 {
                (ok, bound, cell(&lo, &hi, &stored).2)
            } else {
                cell(&lo, &hi, &fresh)
            };
            if ok.iter().all(|x| *x) {
                continue;
            }
            if depth >= DEPTH || leaves >= LEAVES {
                for r in 0..3 {
                    if !ok[r] {
                        out[r] = out[r].min(bound[r]);
                    }
                }
                continue;
            }
            let mid = 0.5 * (lo[k] + hi[k]);
            let mut hi1 = hi;
            hi1[k] = mid;
            let mut lo2 = lo;
            lo2[k] = mid;
            stack.push((lo, hi1, depth + 1));
            stack.push((lo2, hi, depth + 1));
            leaves += 1;
        }
    }
    for r in 0..3 {
        // every cell shows ratio >= target (or its own bound, above); a refuted condition
        // reports its witness
        out[r] = if target[r].is_finite() {
            out[r].min(target[r])
        } else {
            found[r]
        };
    }
    out
}

/// Bands of `|dq|_inf` (factors of 2 from `delta/100`) whose worst sample starts a refinement.
const DQ_BANDS: usize = 24;

/// The refinement of the worst sampled `dq` of (23)/(24): the 8 worst per ratio (and the worst
/// of each band of `|dq|`, [`DQ_BANDS`]), steps from
/// 0.1 rad down to 1e-6 rad (the ratios vary on the scale of `delta` near 0), at most 1000
/// evaluations each.
pub const REFINE_DQ: Refine = Refine {
    starts: 8,
    step: 0.1,
    min_step: 1e-6,
    max_evals: 1000,
};

/// Terms of (23)/(24) at one `dq` that do not depend on `Kp`.
pub(crate) struct PointTerms<const N: usize> {
    /// `|s(dq)|^2`.
    s2: f64,
    /// `s^T (G(q) - G_d)`.
    sg: f64,
    /// `s_i dq_i`.
    sdq: Vector<N>,
    /// `U(q) - U_d - dq^T G_d`.
    h0: f64,
}

impl<const N: usize> PointTerms<N> {
    /// The (23) ratio (1/4 reading) for `quad = dq^T Kp dq`.
    #[cfg(test)]
    pub(crate) fn ratio23(&self, quad: f64) -> f64 {
        (self.h0 + 0.25 * quad) / self.s2
    }
}

pub(crate) fn point_terms<const N: usize>(
    model: &dyn GravityModel<N>,
    sat: &Saturation,
    setpoint: &Vector<N>,
    stats: &GravityStats<N>,
    dq: &Vector<N>,
) -> Option<PointTerms<N>> {
    // Below delta/1000 on every joint the ratios are rounding noise; their limit at 0 is
    // resolved by the geometric points down to delta/100.
    if dq.iter().all(|x| x.abs() < 1e-3 * sat.delta()) {
        return None;
    }
    let s = dq.map(|x| sat.s(x));
    let s2 = s.dot(&s);
    let q = setpoint + dq;
    let dg = model.gravity(&q) - stats.g_d;
    Some(PointTerms {
        s2,
        sg: s.dot(&dg),
        sdq: s.component_mul(dq),
        h0: model.potential(&q) - stats.u_d - dq.dot(&stats.g_d),
    })
}

/// The smallest `mu >= 0` such that `kp = base + mu w` meets (23) (1/4 reading) with ratio
/// `>= t23` and (24) with ratio `>= t24` on the grid over the box for `kp = base + mu_lo w`
/// (valid for every `mu >= mu_lo`). Returns `None` if no `mu` works (a grid point where the
/// free gains have no effect fails).
#[allow(clippy::too_many_arguments)]
pub(crate) fn min_scale<const N: usize>(
    model: &dyn GravityModel<N>,
    sat: &Saturation,
    setpoint: &Vector<N>,
    stats: &GravityStats<N>,
    base: &Vector<N>,
    w: &Vector<N>,
    t23: f64,
    t24: f64,
    eval: &GravityEval,
) -> Option<f64> {
    let mut mu_lo = 1.0f64;
    for _ in 0..40 {
        let kp_lo = base + w * mu_lo;
        let radius = tail_radius(stats, sat, &kp_lo, 0.25, t23, t24);
        let mut need = 0.0f64;
        let mut impossible = false;
        for_each_dq(eval, sat, &radius, |dq| {
            let Some(p) = point_terms(model, sat, setpoint, stats, dq) else {
                return;
            };
            let quad_b: f64 = (0..N).map(|j| base[j] * dq[j] * dq[j]).sum();
            let quad_w: f64 = (0..N).map(|j| w[j] * dq[j] * dq[j]).sum();
            let lin_b: f64 = (0..N).map(|j| base[j] * p.sdq[j]).sum();
            let lin_w: f64 = (0..N).map(|j| w[j] * p.sdq[j]).sum();
            // (24): sg + lin_b + mu lin_w >= t24 s2
            let deficit24 = t24 * p.s2 - p.sg - lin_b;
            let tol24 = 1e-9 * (t24 * p.s2 + p.sg.abs() + lin_b.abs());
            if deficit24 > tol24 {
                if lin_w > 0.0 {
                    need = need.max(deficit24 / lin_w);
                } else {
                    impossible = true;
                }
            }
            // (23): h0 + (quad_b + mu quad_w)/4 >= t23 s2
            let deficit23 = t23 * p.s2 - p.h0 - 0.25 * quad_b;
            let tol23 = 1e-9 * (t23 * p.s2 + p.h0.abs() + quad_b);
            if deficit23 > tol23 {
                if quad_w > 0.0 {
                    need = need.max(4.0 * deficit23 / quad_w);
                } else {
                    impossible = true;
                }
            }
        });
        if impossible {
            return None;
        }
        if need >= mu_lo {
            return Some(need);
        }
        if mu_lo < 1e-6 {
            return Some(mu_lo);
        }
        mu_lo *= 0.25;
        if mu_lo < need {
            mu_lo = need.max(1e-9);
        }
    }
    Some(mu_lo)
}
