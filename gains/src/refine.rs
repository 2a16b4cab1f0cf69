//! Local refinement of a sampled extreme: the worst of a few thousand random states misses
//! narrow extremes (the UR5's (23) holds at 2000 random `dq` and fails near `|dq| = 1.8 rad`),
//! so before a sampled figure is reported the worst few samples are each the start of a
//! bounded pattern search (compass search with shrinking steps, Kolda, Lewis and Torczon,
//! SIAM Review 45 (2003)), and the worst value found anywhere is the figure.
//!
//! The search only ever evaluates the quantity itself, so the refined value is a value the
//! quantity really takes (at the state it reports): for a maximum it is a lower estimate of
//! the true maximum, never above it, and a failure it finds is a real failure. It is still an
//! estimate: it cannot prove that nothing worse exists elsewhere.
//!
//! Deterministic: the directions are the coordinate axes and, when none of them improves,
//! `2 N` pseudo-random unit directions from a fixed seed; the same starts give the same
//! result.

use ofpid_core::Vector;
use rand::Rng;

/// How far a refinement may go.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refine {
    /// How many of the worst samples start a search.
    pub starts: usize,
    /// First step (rad).
    pub step: f64,
    /// The search stops when the step falls below this (rad).
    pub min_step: f64,
    /// Evaluations per start, at most.
    pub max_evals: usize,
}

impl Refine {
    /// For states on the torus: the 8 worst, steps from 0.25 rad down to 1e-5 rad, at most
    /// 600 evaluations each.
    pub const TORUS: Self = Self {
        starts: 8,
        step: 0.25,
        min_step: 1e-5,
        max_evals: 600,
    };
}

/// The result of a refinement: the worst value found and where.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined<const N: usize> {
    /// The worst value (the smallest for [`minimise`], the largest for [`maximise`]).
    pub value: f64,
    /// Where it is attained.
    pub at: Vector<N>,
    /// Evaluations spent, over all starts.
    pub evals: usize,
}

/// `f` as a value to minimise: NaN counts as `+inf` (never an improvement).
fn clean(x: f64) -> f64 {
    if x.is_nan() {
        f64::INFINITY
    } else {
        x
    }
}

/// Compass search for a local minimum of `f` from `x0` (where `f` is `f0`), first steps
/// `step` (per coordinate, scaled by `scale`), halved whenever no direction improves, until
/// below `min_step` or `max_evals` evaluations. Returns the best point, its value and the
/// evaluations used.
pub fn pattern_search<const N: usize>(
    f: &dyn Fn(&Vector<N>) -> f64,
    x0: Vector<N>,
    f0: f64,
    scale: &Vector<N>,
    r: &Refine,
) -> (Vector<N>, f64, usize) {
    let mut x = x0;
    let mut fx = clean(f0);
    let mut h = r.step;
    let mut evals = 0usize;
    let mut rng = crate::sampling::rng(0x5EED, 7);
    let try_dir = |x: &mut Vector<N>, fx: &mut f64, d: &Vector<N>, h: f64, evals: &mut usize| {
        let y = *x + d.component_mul(scale) * h;
        let fy = clean(f(&y));
        *evals += 1;
        if fy < *fx {
            *x = y;
            *fx = fy;
            // keep going while it improves, doubling the stride (bounded by the budget)
            let mut stride = 2.0 * h;
            while *evals < r.max_evals {
                let z = *x + d.component_mul(scale) * stride;
                let fz = clean(f(&z));
                *evals += 1;
                if fz < *fx {
                    *x = z;
                    *fx = fz;
                    stride *= 2.0;
                } else {
                    break;
                }
            }
            true
        } else {
            false
        }
    };
    while h >= r.min_step && evals < r.max_evals {
        let mut improved = false;
        'axes: for k in 0..N {
            for sign in [1.0, -1.0] {
                if evals >= r.max_evals {
                    break 'axes;
                }
                let mut d = Vector::<N>::zeros();
                d[k] = sign;
                if try_dir(&mut x, &mut fx, &d, h, &mut evals) {
                    improved = true;
                    break 'axes;
                }
            }
        }
        if !improved && N > 1 {
            // off the axes: a ridge of a maximum of eigenvalues, or a kink of s(dq)
            for _ in 0..2 * N {
                if evals >= r.max_evals {
                    break;
                }
                let d = Vector::<N>::from_fn(|_, _| rng.gen_range(-1.0..1.0));
                let n = d.norm();
                if n < 1e-9 {
                    continue;
                }
                if try_dir(&mut x, &mut fx, &(d / n), h, &mut evals) {
                    improved = true;
                    break;
                }
            }
        }
        if !improved {
            h *= 0.5;
        }
    }
    (x, fx, evals)
}

/// The smallest value of `f` found by [`pattern_search`] from each of `starts` (state and
/// value, any order: the `r.starts` smallest are used), and the smallest start itself.
pub fn minimise<const N: usize>(
    f: &dyn Fn(&Vector<N>) -> f64,
    starts: &[(f64, Vector<N>)],
    scale: &Vector<N>,
    r: &Refine,
) -> Refined<N> {
    let mut sorted: Vec<(f64, Vector<N>)> = starts.iter().map(|(v, x)| (clean(*v), *x)).collect();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    sorted.truncate(r.starts.max(1));
    let Some(&(v0, x0)) = sorted.first() else {
        return Refined {
            value: f64::INFINITY,
            at: Vector::<N>::repeat(f64::NAN),
            evals: 0,
        };
    };
    let runs: Vec<(Vector<N>, f64, usize)> = sorted
        .iter()
        .map(|(v, x)| pattern_search(f, *x, *v, scale, r))
        .collect();
    let mut best = Refined {
        value: v0,
        at: x0,
        evals: 0,
    };
    for (x, v, e) in runs {
        best.evals += e;
        if v < best.value {
            best.value = v;
            best.at = x;
        }
    }
    best
}

/// The largest value of `f` found from the `r.starts` largest of `starts` ([`minimise`] of
/// `-f`).
pub fn maximise<const N: usize>(
    f: &dyn Fn(&Vector<N>) -> f64,
    starts: &[(f64, Vector<N>)],
    scale: &Vector<N>,
    r: &Refine,
) -> Refined<N> {
    let neg = |x: &Vector<N>| -f(x);
    let s: Vec<(f64, Vector<N>)> = starts.iter().map(|(v, x)| (-v, *x)).collect();
    let m = minimise(&neg, &s, scale, r);
    Refined {
        value: -m.value,
        ..m
    }
}

/// Keeps the `k` smallest `(value, state)` pairs seen (NaN never kept).
#[derive(Debug, Clone)]
pub(crate) struct Worst<const N: usize> {
    k: usize,
    items: Vec<(f64, Vector<N>)>,
}

impl<const N: usize> Worst<N> {
    pub(crate) fn new(k: usize) -> Self {
        Self {
            k: k.max(1),
            items: Vec::new(),
        }
    }

    pub(crate) fn add(&mut self, v: f64, x: &Vector<N>) {
        if v.is_nan() {
            return;
        }
        if self.items.len() < self.k {
            self.items.push((v, *x));
        } else {
            let (i, worst) = self.items.iter().enumerate().fold(
                (0, f64::NEG_INFINITY),
                |(bi, bv), (i, (v, _))| {
                    if *v > bv {
                        (i, *v)
                    } else {
                        (bi, bv)
                    }
                },
            );
            if v < worst {
                self.items[i] = (v, *x);
            }
        }
    }

    pub(crate) fn items(&self) -> &[(f64, Vector<N>)] {
        &self.items
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A narrow well that 2000 uniform samples of the square hardly see: the refinement from
    /// the best samples finds its bottom.
    #[test]
    fn finds_a_narrow_minimum_from_nearby_samples() {
        let f = |x: &Vector<2>| {
            let d2 = (x[0] - 0.7).powi(2) + (x[1] + 1.1).powi(2);
            1.0 - 3.0 * (-d2 / 0.01).exp() + 0.01 * x.norm_squared()
        };
        let mut rng = crate::sampling::rng(3, 1);
        let mut worst = Worst::<2>::new(8);
        for _ in 0..2000 {
            let x = crate::sampling::torus_state::<2>(&mut rng);
            worst.add(f(&x), &x);
        }
        let raw = worst
            .items()
            .iter()
            .map(|p| p.0)
            .fold(f64::INFINITY, f64::min);
        let r = minimise(&f, worst.items(), &Vector::<2>::repeat(1.0), &Refine::TORUS);
        assert!(r.value <= raw);
        assert!(r.value < -1.98, "{r:?} (raw {raw})");
        assert!((r.at - Vector::<2>::new(0.7, -1.1)).norm() < 1e-3, "{r:?}");
        assert!(r.evals <= 8 * Refine::TORUS.max_evals);
        // the same starts give the same result
        assert_eq!(
            r,
            minimise(&f, worst.items(), &Vector::<2>::repeat(1.0), &Refine::TORUS)
        );
        let m = maximise(
            &|x| -f(x),
            worst
                .items()
                .iter()
                .map(|(v, x)| (-v, *x))
                .collect::<Vec<_>>()
                .as_slice(),
            &Vector::<2>::repeat(1.0),
            &Refine::TORUS,
        );
        assert_eq!(m.value, -r.value);
    }

    #[test]
    fn the_budget_bounds_the_work() {
        let f = |x: &Vector<3>| x.norm_squared();
        let r = Refine {
            starts: 2,
            step: 0.5,
            min_step: 0.0,
            max_evals: 50,
        };
        let starts = [
            (12.0, Vector::<3>::repeat(2.0)),
            (27.0, Vector::<3>::repeat(3.0)),
        ];
        let out = minimise(&f, &starts, &Vector::<3>::repeat(1.0), &r);
        assert!(out.evals <= 100, "{out:?}");
        assert!(out.value < 12.0);
    }
}
