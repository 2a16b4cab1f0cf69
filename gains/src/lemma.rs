//! Lemma 1 of the paper: the constants `b`, `kappa` of the saturated function `s` and its
//! potential `S` (eqs. 7-8), with `S(x) >= b s(x)^2` and `x^2 >= kappa S(x)` for all `x` in `R`,
//! plus `max s'` and `rho = sup s(x)/x`. They enter conditions (20) and (22).
//!
//! The constants are exact over the whole real line (piecewise analysis, verified on a fine
//! grid in the tests). Units: `x` in rad, `b` and `kappa` in rad^(1-alpha).

use ofpid_core::Saturation;

/// Constants of Lemma 1 of the paper for one saturated function, over all `x` in `R`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lemma1 {
    /// Largest `b` with `S(x) >= b s(x)^2` for all `x` (rad^(1-alpha)).
    pub b: f64,
    /// Largest `kappa` with `x^2 >= kappa S(x)` for all `x` (rad^(1-alpha)).
    pub kappa: f64,
    /// `max_x s'(x)`: `delta^(alpha-1)` for `alpha <= 1`, else `alpha beta^(alpha-1)`.
    pub max_slope: f64,
    /// `sup_x s(x)/x = max(delta^(alpha-1), beta^(alpha-1))`, so `|s(x)| <= rho |x|`.
    pub rho: f64,
    /// Where the infimum for `b` is attained (`|x|`, rad); `0` means on all of `|x| <= delta`.
    pub b_at: f64,
    /// Where the infimum for `kappa` is attained (`|x|`, rad); `0` means on all of `|x| <= delta`.
    pub kappa_at: f64,
}

/// Lemma 1 constants of `sat`, computed piecewise and exactly over all of `R`.
///
/// With `sigma0 = delta^(alpha-1)` and the constants `c1, c2` of `S`:
/// * `|x| <= delta`: `S/s^2 = 1/(2 sigma0)`, `x^2/S = 2/sigma0`, both constant.
/// * `delta < |x| < beta`: `d/dx (S/s^2)` has the sign of `(1 - alpha)` and so has
///   `d/dx (x^2/S)`, so both are monotone and their infima lie at `delta` or `beta`.
/// * `|x| >= beta`: `S/s^2 = (beta^alpha x + c2)/beta^(2 alpha)` grows; `x^2/S` has its minimum
///   at `x* = -2 c2/beta^alpha` (value `-4 c2/beta^(2 alpha)`) if `x* > beta`, which happens
///   exactly when `alpha > 1`; otherwise it grows from `x = beta`.
///
/// Hence for `alpha <= 1`: `b = delta^(1-alpha)/2`, `kappa = 2 delta^(1-alpha)` (the values
/// near zero); for `alpha > 1`: `b = S(beta)/beta^(2 alpha)`, `kappa = -4 c2/beta^(2 alpha)`.
pub fn lemma1(sat: &Saturation) -> Lemma1 {
    let (alpha, beta, delta) = (sat.alpha(), sat.beta(), sat.delta());
    let sigma0 = libm::pow(delta, alpha - 1.0);
    let level = sat.level();
    let rho = sigma0.max(libm::pow(beta, alpha - 1.0));
    if alpha <= 1.0 {
        Lemma1 {
            b: 0.5 / sigma0,
            kappa: 2.0 / sigma0,
            max_slope: sat.max_slope(),
            rho,
            b_at: 0.0,
            kappa_at: 0.0,
        }
    } else {
        let s_beta = sat.potential(beta);
        // c2 = S(x) - beta^alpha |x| for |x| >= beta.
        let c2 = s_beta - level * beta;
        let x_star = -2.0 * c2 / level;
        let (kappa, kappa_at) = if x_star > beta {
            (-4.0 * c2 / (level * level), x_star)
        } else {
            (beta * beta / s_beta, beta)
        };
        Lemma1 {
            b: s_beta / (level * level),
            kappa,
            max_slope: sat.max_slope(),
            rho,
            b_at: beta,
            kappa_at,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sats() -> [Saturation; 6] {
        [
            Saturation::paper(),
            Saturation::new(0.5, 1.0, 0.01).unwrap(),
            Saturation::new(1.5, 1.0, 0.01).unwrap(),
            Saturation::new(1.0, 2.0, 0.5).unwrap(),
            Saturation::new(3.0, 0.5, 0.2).unwrap(),
            Saturation::new(0.2, 3.0, 0.001).unwrap(),
        ]
    }

    /// Lemma 1 constants against a brute-force infimum on a fine grid over all regions.
    #[test]
    fn lemma1_constants_match_a_fine_grid() {
        for sat in sats() {
            let l = lemma1(&sat);
            let mut b = f64::INFINITY;
            let mut kappa = f64::INFINITY;
            let mut slope: f64 = 0.0;
            let mut rho: f64 = 0.0;
            // log grid from delta/1000 to 1000 beta: 200 000 points, plus both breakpoints
            let (lo, hi) = (sat.delta() * 1e-3, sat.beta() * 1e3);
            let n = 200_000;
            for i in 0..=n + 4 {
                let x = match i {
                    i if i <= n => lo * (hi / lo).powf(i as f64 / n as f64),
                    i if i == n + 1 => sat.delta(),
                    i if i == n + 2 => sat.beta(),
                    i if i == n + 3 => l.kappa_at.max(lo),
                    _ => l.b_at.max(lo),
                };
                for x in [x, -x] {
                    let (s, pot) = (sat.s(x), sat.potential(x));
                    assert!(
                        pot >= l.b * s * s * (1.0 - 1e-12),
                        "S >= b s^2 fails at {x} for {sat:?}"
                    );
                    assert!(
                        x * x >= l.kappa * pot * (1.0 - 1e-12),
                        "x^2 >= kappa S fails at {x}"
                    );
                    assert!(s.abs() <= l.rho * x.abs() * (1.0 + 1e-12));
                    b = b.min(pot / (s * s));
                    kappa = kappa.min(x * x / pot);
                    rho = rho.max(s / x);
                }
                let h = x * 1e-7;
                slope = slope.max((sat.s(x + h) - sat.s(x - h)) / (2.0 * h));
            }
            // the analytic values are the infima: the grid gets within 1e-6
            assert!(
                (b - l.b).abs() <= 1e-6 * l.b,
                "b {b} vs {} for {sat:?}",
                l.b
            );
            assert!(
                (kappa - l.kappa).abs() <= 1e-6 * l.kappa,
                "kappa {kappa} vs {} for {sat:?}",
                l.kappa
            );
            assert!((rho - l.rho).abs() <= 1e-9 * l.rho);
            assert!(
                (slope - l.max_slope).abs() <= 1e-3 * l.max_slope,
                "slope {slope} vs {}",
                l.max_slope
            );
        }
    }

    #[test]
    fn lemma1_paper_values() {
        let l = lemma1(&Saturation::paper());
        let d = 0.01f64.powf(0.3);
        assert!((l.b - d / 2.0).abs() < 1e-15);
        assert!((l.kappa - 2.0 * d).abs() < 1e-15);
        assert!((l.max_slope - 1.0 / d).abs() < 1e-12);
        // alpha > 1: the kappa infimum is in the saturated region at x* = -2 c2/beta^alpha
        let sat = Saturation::new(1.5, 1.0, 0.01).unwrap();
        let l = lemma1(&sat);
        assert!(l.kappa_at > 1.0, "{l:?}");
        assert_eq!(l.b_at, 1.0);
    }
}
