//! Conditions (23) and (24) on a grid: gravity figures sampled over the torus, the box of
//! `dq` outside of which an analytic tail bound proves them, the grid evaluation itself
//! ([`gravity_conditions`]) and the smallest common `Kp` scale the designer needs.
//!
//! For more joints than a grid affords ([`GravityEval::for_joints`]) the same figures are
//! estimated from random states ([`GravityEval::Sampled`]): the spread of `G` and `U` from
//! states uniform on the torus, the ratios from every single-joint grid line plus random `dq`
//! in the box (uniform, along random directions at geometrically spaced radii towards 0, and
//! on random subsets of the grid's axis points). That is an estimate, not a certificate:
//! [`GravityCheck::basis`] says which.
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
}

/// Samples `model` over the torus with `points` per joint and differentiates at `q_d`.
pub fn gravity_stats<const N: usize>(
    model: &dyn GravityModel<N>,
    setpoint: &Vector<N>,
    points: usize,
) -> GravityStats<N> {
    let points = points.max(8);
    let step = 2.0 * core::f64::consts::PI / points as f64;
    let mut acc = StatsAcc::new();
    for_each_index::<N>(points, |idx| {
        let q = Vector::<N>::from_fn(|j, _| idx[j] as f64 * step);
        acc.add(model, q);
    });
    acc.finish(model, setpoint, Basis::Grid { points })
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
    umin_at: Vector<N>,
}

impl<const N: usize> StatsAcc<N> {
    fn new() -> Self {
        Self {
            gmin: Vector::<N>::repeat(f64::INFINITY),
            gmax: Vector::<N>::repeat(f64::NEG_INFINITY),
            umin: f64::INFINITY,
            umin_at: Vector::<N>::zeros(),
        }
    }

    fn add(&mut self, model: &dyn GravityModel<N>, q: Vector<N>) {
        let g = model.gravity(&q);
        self.gmin = self.gmin.inf(&g);
        self.gmax = self.gmax.sup(&g);
        let u = model.potential(&q);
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
    /// A grid (lower bounds up to its resolution) or random states (an estimate).
    pub basis: Basis,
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
