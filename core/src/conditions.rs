//! The paper's sufficient conditions (20)-(24) for global asymptotic stability, the
//! constants of Lemma 1 they use, and a gain designer that satisfies all of them.
//!
//! Su, Müller and Zheng prove global asymptotic stability of the regulator (eqs. 11-13) on
//! the continuous-time model (1) *without* Coulomb friction and *without* torque limits,
//! provided that
//!
//! ```text
//! (20) D > lambda c0 I,   c0 = sqrt(n) C_M beta^alpha + lambda_M(M) max s'        (eq. 29)
//! (21) lambda_m(Kd) lambda_m(A) lambda_m(B^-1) >= (lambda/2) lambda_M(Kd)
//! (22) Kp >= 4 lambda^2 lambda_M(M) K^-1 B_b^-1        (K = diag(kappa), B_b = diag(b): Lemma 1)
//! (23) U(q) - U(q_d) - dq^T G(q_d) + (1/4) dq^T Kp dq >= a' |s(dq)|^2      for all dq, some a' > 0
//! (24) s(dq)^T [G(q) - G(q_d)] + s(dq)^T Kp dq >= (a + lambda_M(Kd)/2) |s(dq)|^2   for all dq, some a > 0
//! ```
//!
//! # How the OCR was read
//!
//! * (20), (29): `c0 = sqrt(n) C_M beta^alpha + lambda_M(M) max_x s'(x)`. Re-deriving (28)-(29):
//!   `|s^T C^T(q, q') q'| <= |s| C_M |q'|^2 <= sqrt(n) beta^alpha C_M |q'|^2` and
//!   `|q'^T Lambda(dq) M q'| <= max s' lambda_M(M) |q'|^2`. `max s' = delta^(alpha-1)` for
//!   `alpha <= 1` (the paper's case); for `alpha > 1` it is `alpha beta^(alpha-1)`
//!   ([`Saturation::max_slope`]). `D` is diagonal, so (20) is `min_i d_i > lambda c0`, strict.
//! * (21): as printed, with the eigenvalue bounds of the diagonal matrices (`>=`).
//! * (22): the OCR shows a 4 but may be read as 2. Re-deriving (18)-(19): the proof splits
//!   `V`'s `(1/2) q'Mq'` and `(1/2) dq^T Kp dq` each into two quarters, completes the square
//!   `(1/4) q'Mq' + lambda s^T M q' = (1/4)|q' + 2 lambda s|_M^2 - lambda^2 s^T M s`, and bounds
//!   `(1/4) kp_i dq_i^2 >= (1/4) kp_i kappa_i b_i s_i^2` (the "(1/4) b_i kappa_i k_pi" of (19)).
//!   That gives the factor **4**, which is the primary reading; the factor-2 reading is reported
//!   as well ([`Conditions::c22_factor2`]).
//! * (23): the OCR glyph in front of `dq^T Kp dq` differs from the `1/2` glyph of (17); with the
//!   quarter split above, the quarter of `dq^T Kp dq` that is left for (23) is `1/4`. The primary
//!   reading is therefore `1/4`; the `1/2` reading (the form of Property 4, eq. 5, and of
//!   `spec/paper.md`) is reported too ([`Conditions::c23_half`]). `1/4` with factor 4 in (22)
//!   is the self-consistent pair; `1/2` together with factor 4 would count part of `Kp` twice.
//! * (24): as printed; `a > 0` is free, so the condition is
//!   `inf_dq [s^T (G(q) - G(q_d)) + s^T Kp dq] / |s|^2 > lambda_M(Kd)/2`, and the margin is the
//!   best `a`. Likewise (23) is `inf_dq [...] / |s|^2 > 0` with margin the best `a'`.
//!
//! (23) and (24) hold *for the configured setpoint `q_d`* and for all `dq` in `R^n` (joint
//! angles are not wrapped: the regulator drives the unwrapped `q` to `q_d`). With a
//! [`GravityModel`] they are evaluated on a grid over a box of `dq` outside of which an
//! analytic bound (from the spread of `G` and `U` over the torus) proves them; see
//! [`gravity_conditions`]. With [`GravityBounds`] (Property 4 and a Lipschitz constant) they
//! are replaced by conservative sufficient conditions.
//!
//! The constants of Lemma 1 ([`lemma1`]) are exact over the whole real line (piecewise analysis,
//! verified on a fine grid in the tests).
//!
//! Everything here is `no_std` and allocation-free (`libm` for the maths).

use crate::config::RegulatorConfig;
use crate::error::ConfigError;
use crate::saturation::Saturation;
use crate::Vector;

// ---------------------------------------------------------------------------------------
// Lemma 1
// ---------------------------------------------------------------------------------------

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

// ---------------------------------------------------------------------------------------
// Inputs
// ---------------------------------------------------------------------------------------

/// Bounds of the robot's dynamics used by (20)-(22) (Properties 1 and 3 of the paper).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotBounds<const N: usize> {
    /// `lambda_m(M)`: lower bound of the eigenvalues of `M(q)` over all `q` (kg m^2).
    pub mass_min: f64,
    /// `lambda_M(M)`: upper bound of the eigenvalues of `M(q)` over all `q` (kg m^2).
    pub mass_max: f64,
    /// `C_M` with `|C(q, x)| <= C_M |x|` (Christoffel `C`), (kg m^2 = N m s^2).
    pub coriolis: f64,
    /// Diagonal of the viscous friction `D` (N m s).
    pub viscous: Vector<N>,
}

impl<const N: usize> RobotBounds<N> {
    /// Checks that every bound is finite, `0 < mass_min <= mass_max`, `coriolis >= 0`, `D >= 0`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.mass_min.is_finite() && self.mass_min > 0.0) {
            return Err(ConfigError::scalar(
                "mass_min",
                self.mass_min,
                "must be finite and > 0",
            ));
        }
        if !(self.mass_max.is_finite() && self.mass_max >= self.mass_min) {
            return Err(ConfigError::scalar(
                "mass_max",
                self.mass_max,
                "must be finite and >= mass_min",
            ));
        }
        if !(self.coriolis.is_finite() && self.coriolis >= 0.0) {
            return Err(ConfigError::scalar(
                "coriolis",
                self.coriolis,
                "must be finite and >= 0",
            ));
        }
        for (j, &d) in self.viscous.iter().enumerate() {
            if !(d.is_finite() && d >= 0.0) {
                return Err(ConfigError {
                    field: "viscous",
                    joint: Some(j),
                    value: d,
                    reason: "must be finite and >= 0",
                });
            }
        }
        Ok(())
    }
}

/// The gravity of a robot with revolute joints: `G = dU/dq`, `2 pi`-periodic in every joint.
pub trait GravityModel<const N: usize> {
    /// Gravity torque `G(q)` (N m).
    fn gravity(&self, q: &Vector<N>) -> Vector<N>;
    /// Potential energy `U(q)` (J).
    fn potential(&self, q: &Vector<N>) -> f64;
}

/// Gravity information for (23)/(24) when no model is at hand: Property 4 of the paper
/// (eq. 5) and two bounds of `G`. Gives conservative *sufficient* versions of (23)/(24):
///
/// * (23): from (5), `LHS >= sum_i (a0 + c kp_i - kg_i/2) dq_i^2 >= min_i(...) / rho^2 |s|^2`.
/// * (24): `s^T dG >= -|s| |dG|`, `|dG| <= min(L |dq|, gamma)` and `|s| >= s(|dq|/sqrt n)` give
///   `|dG| <= L_s |s|` with `L_s = sup_r min(L r, gamma)/s(r/sqrt n)`; with
///   `s^T Kp dq >= min kp |s|^2/rho`, the left side of (24) over `|s|^2` is `>= min kp/rho - L_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GravityBounds<const N: usize> {
    /// Diagonal `Lambda` of Property 4, eq. (5) (N m/rad).
    pub kg: Vector<N>,
    /// The constant `a'` of Property 4, eq. (5) (N m/rad).
    pub a0: f64,
    /// Lipschitz constant `L` of `G`: `|G(x) - G(y)| <= L |x - y|` (N m/rad).
    pub lipschitz: f64,
    /// `gamma = sup |G(x) - G(y)|` (N m).
    pub spread: f64,
}

/// What (23)/(24) are checked with.
#[derive(Clone, Copy)]
pub enum Gravity<'a, const N: usize> {
    /// Property-4 constants and bounds: conservative analytic sufficient conditions.
    Bounds(GravityBounds<N>),
    /// The gravity itself, evaluated on a grid (see [`gravity_conditions`]).
    Model(&'a dyn GravityModel<N>, GridSpec),
}

impl<const N: usize> core::fmt::Debug for Gravity<'_, N> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Gravity::Bounds(b) => f.debug_tuple("Bounds").field(b).finish(),
            Gravity::Model(_, g) => f.debug_tuple("Model").field(g).finish(),
        }
    }
}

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

impl Default for GridSpec {
    fn default() -> Self {
        Self::DEFAULT
    }
}

// ---------------------------------------------------------------------------------------
// Result
// ---------------------------------------------------------------------------------------

/// One condition: its two sides, its margin and the verdict.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Condition {
    /// Equation number and reading, e.g. `"(22)"` or `"(22) factor 2"`.
    pub name: &'static str,
    /// What the two sides are.
    pub what: &'static str,
    /// Left side (the worst case over joints or over `dq`).
    pub lhs: f64,
    /// Right side.
    pub rhs: f64,
    /// `true` if the inequality is strict (`>`), else `>=`.
    pub strict: bool,
    /// The joint (0-based) or none for scalar conditions that binds.
    pub joint: Option<usize>,
    /// Where over `dq` the worst case is (rad), for (23)/(24) from a grid; zeros otherwise.
    pub at: [f64; 4],
    /// Whether the left side is only a lower bound (grid with analytic tail, or Property 4).
    pub lower_bound: bool,
}

impl Condition {
    /// `lhs - rhs` (positive when the condition holds, except for a tie in a strict one).
    pub fn margin(&self) -> f64 {
        self.lhs - self.rhs
    }
    /// `lhs / rhs` (`inf` when `rhs == 0` and `lhs > 0`).
    pub fn ratio(&self) -> f64 {
        if self.rhs == 0.0 {
            if self.lhs > 0.0 {
                f64::INFINITY
            } else {
                0.0
            }
        } else {
            self.lhs / self.rhs
        }
    }
    /// The verdict.
    pub fn holds(&self) -> bool {
        if self.lhs.is_nan() || self.rhs.is_nan() {
            return false;
        }
        if self.strict {
            self.lhs > self.rhs
        } else {
            self.lhs >= self.rhs
        }
    }
}

/// All conditions for one robot and one set of gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conditions {
    /// Lemma 1 constants of the saturated function in use.
    pub lemma: Lemma1,
    /// `c0` of eq. (29).
    pub c0: f64,
    /// The largest `lambda` that (20) allows, `min d_i / c0`.
    pub lambda_max: f64,
    /// (20) `min d_i > lambda c0`.
    pub c20: Condition,
    /// (21) `lambda_m(Kd) lambda_m(A)/lambda_M(B) >= lambda/2 lambda_M(Kd)`.
    pub c21: Condition,
    /// (22) with factor 4 (primary reading): `min kp_i >= 4 lambda^2 lambda_M(M)/(kappa b)`.
    pub c22: Condition,
    /// (22) with factor 2 (alternative OCR reading).
    pub c22_factor2: Condition,
    /// (23) with `(1/4) dq^T Kp dq` (primary reading): best `a' > 0`.
    pub c23: Condition,
    /// (23) with `(1/2) dq^T Kp dq` (alternative reading).
    pub c23_half: Condition,
    /// (24): best `a + lambda_M(Kd)/2` against `lambda_M(Kd)/2`.
    pub c24: Condition,
}

impl Conditions {
    /// The conditions of the primary reading, in order (20), (21), (22), (23), (24).
    pub fn primary(&self) -> [&Condition; 5] {
        [&self.c20, &self.c21, &self.c22, &self.c23, &self.c24]
    }
    /// All seven rows, primary and alternative readings, in table order.
    pub fn rows(&self) -> [&Condition; 7] {
        [
            &self.c20,
            &self.c21,
            &self.c22,
            &self.c22_factor2,
            &self.c23,
            &self.c23_half,
            &self.c24,
        ]
    }
    /// `true` if every condition of the primary reading holds: the gains are certified.
    pub fn certified(&self) -> bool {
        self.primary().iter().all(|c| c.holds())
    }
}

// ---------------------------------------------------------------------------------------
// The checker
// ---------------------------------------------------------------------------------------

fn min_of<const N: usize>(v: &Vector<N>) -> (f64, usize) {
    let mut best = (f64::INFINITY, 0);
    for (j, &x) in v.iter().enumerate() {
        if x < best.0 {
            best = (x, j);
        }
    }
    best
}

fn max_of<const N: usize>(v: &Vector<N>) -> f64 {
    v.iter().fold(f64::NEG_INFINITY, |m, &x| m.max(x))
}

/// `c0` of eq. (29): `sqrt(n) C_M beta^alpha + lambda_M(M) max s'`.
pub fn c0<const N: usize>(bounds: &RobotBounds<N>, sat: &Saturation) -> f64 {
    libm::sqrt(N as f64) * bounds.coriolis * sat.level() + bounds.mass_max * sat.max_slope()
}

/// Checks (20)-(24) for the gains `cfg` (its setpoint is `q_d` of (23)/(24)) and the robot.
pub fn check<const N: usize>(
    cfg: &RegulatorConfig<N>,
    bounds: &RobotBounds<N>,
    gravity: Gravity<'_, N>,
) -> Result<Conditions, ConfigError> {
    cfg.validate()?;
    bounds.validate()?;
    let sat = cfg.saturation()?;
    let lemma = lemma1(&sat);
    let c0 = c0(bounds, &sat);
    let lambda = cfg.lambda;
    let (d_min, d_joint) = min_of(&bounds.viscous);
    let c20 = Condition {
        name: "(20)",
        what: "min d_i > lambda c0",
        lhs: d_min,
        rhs: lambda * c0,
        strict: true,
        joint: Some(d_joint),
        at: [0.0; 4],
        lower_bound: false,
    };
    let (kd_min, _) = min_of(&cfg.kd);
    let kd_max = max_of(&cfg.kd);
    let (a_min, _) = min_of(&cfg.a);
    let b_max = max_of(&cfg.b);
    let c21 = Condition {
        name: "(21)",
        what: "lm(Kd) lm(A) lm(B^-1) >= lambda/2 lM(Kd)",
        lhs: kd_min * a_min / b_max,
        rhs: 0.5 * lambda * kd_max,
        strict: false,
        joint: None,
        at: [0.0; 4],
        lower_bound: false,
    };
    let (kp_min, kp_joint) = min_of(&cfg.kp);
    let need22 = lambda * lambda * bounds.mass_max / (lemma.kappa * lemma.b);
    let c22 = Condition {
        name: "(22)",
        what: "min kp_i >= 4 lambda^2 lM(M)/(kappa b)",
        lhs: kp_min,
        rhs: 4.0 * need22,
        strict: false,
        joint: Some(kp_joint),
        at: [0.0; 4],
        lower_bound: false,
    };
    let c22_factor2 = Condition {
        name: "(22) factor 2",
        what: "min kp_i >= 2 lambda^2 lM(M)/(kappa b)",
        rhs: 2.0 * need22,
        ..c22
    };
    let half_kd = 0.5 * kd_max;
    let (c23, c23_half, c24) = match gravity {
        Gravity::Bounds(g) => {
            let e = |c: f64| {
                let mut m = f64::INFINITY;
                let mut jm = 0;
                for j in 0..N {
                    let v = g.a0 + c * cfg.kp[j] - 0.5 * g.kg[j];
                    if v < m {
                        m = v;
                        jm = j;
                    }
                }
                (m / (lemma.rho * lemma.rho), jm)
            };
            let (q, jq) = e(0.25);
            let (h, jh) = e(0.5);
            let ls = lipschitz_in_s(&sat, g.lipschitz, g.spread, N);
            let c23 = Condition {
                name: "(23)",
                what: "a' = inf [U-U_d-dq.G_d+1/4 dq'Kp dq]/|s|^2 > 0 (Property-4 bound)",
                lhs: q,
                rhs: 0.0,
                strict: true,
                joint: Some(jq),
                at: [0.0; 4],
                lower_bound: true,
            };
            let c23_half = Condition {
                name: "(23) with 1/2",
                what: "a' = inf [U-U_d-dq.G_d+1/2 dq'Kp dq]/|s|^2 > 0 (Property-4 bound)",
                lhs: h,
                joint: Some(jh),
                ..c23
            };
            let c24 = Condition {
                name: "(24)",
                what: "inf [s.dG + s'Kp dq]/|s|^2 > lM(Kd)/2 (Lipschitz bound)",
                lhs: kp_min / lemma.rho - ls,
                rhs: half_kd,
                strict: true,
                joint: Some(kp_joint),
                at: [0.0; 4],
                lower_bound: true,
            };
            (c23, c23_half, c24)
        }
        Gravity::Model(model, grid) => {
            let g = gravity_conditions(model, &sat, &cfg.setpoint, &cfg.kp, half_kd, grid);
            let mut at23 = [0.0; 4];
            let mut at23h = [0.0; 4];
            let mut at24 = [0.0; 4];
            for j in 0..N.min(4) {
                at23[j] = g.at23[j];
                at23h[j] = g.at23_half[j];
                at24[j] = g.at24[j];
            }
            let c23 = Condition {
                name: "(23)",
                what: "a' = inf [U-U_d-dq.G_d+1/4 dq'Kp dq]/|s|^2 > 0",
                lhs: g.r23,
                rhs: 0.0,
                strict: true,
                joint: None,
                at: at23,
                lower_bound: true,
            };
            let c23_half = Condition {
                name: "(23) with 1/2",
                what: "a' = inf [U-U_d-dq.G_d+1/2 dq'Kp dq]/|s|^2 > 0",
                lhs: g.r23_half,
                at: at23h,
                ..c23
            };
            let c24 = Condition {
                name: "(24)",
                what: "a + lM(Kd)/2 = inf [s.dG + s'Kp dq]/|s|^2 > lM(Kd)/2",
                lhs: g.r24,
                rhs: half_kd,
                strict: true,
                joint: None,
                at: at24,
                lower_bound: true,
            };
            (c23, c23_half, c24)
        }
    };
    Ok(Conditions {
        lemma,
        c0,
        lambda_max: d_min / c0,
        c20,
        c21,
        c22,
        c22_factor2,
        c23,
        c23_half,
        c24,
    })
}

/// `L_s = sup_r min(L r, gamma) / s(r / sqrt n)` (see [`GravityBounds`]).
pub fn lipschitz_in_s(sat: &Saturation, lipschitz: f64, spread: f64, n: usize) -> f64 {
    let rn = libm::sqrt(n as f64);
    let f = |r: f64| {
        let s = sat.s(r / rn);
        if s <= 0.0 {
            0.0
        } else {
            (lipschitz * r).min(spread) / s
        }
    };
    // Limit r -> 0 and the kink r* = gamma / L, then a log scan for other shapes (alpha > 1).
    let mut best = lipschitz * rn * libm::pow(sat.delta(), 1.0 - sat.alpha());
    if lipschitz > 0.0 {
        best = best.max(f(spread / lipschitz));
    }
    for i in 0..=4000 {
        let r = libm::pow(10.0, -8.0 + 16.0 * i as f64 / 4000.0);
        best = best.max(f(r));
    }
    best
}

// ---------------------------------------------------------------------------------------
// (23) and (24) on a grid
// ---------------------------------------------------------------------------------------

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
}

/// Samples `model` over the torus with `points` per joint and differentiates at `q_d`.
pub fn gravity_stats<const N: usize>(
    model: &dyn GravityModel<N>,
    setpoint: &Vector<N>,
    points: usize,
) -> GravityStats<N> {
    let points = points.max(8);
    let mut gmin = Vector::<N>::repeat(f64::INFINITY);
    let mut gmax = Vector::<N>::repeat(f64::NEG_INFINITY);
    let mut umin = f64::INFINITY;
    let step = 2.0 * core::f64::consts::PI / points as f64;
    for_each_index::<N>(points, |idx| {
        let q = Vector::<N>::from_fn(|j, _| idx[j] as f64 * step);
        let g = model.gravity(&q);
        for j in 0..N {
            gmin[j] = gmin[j].min(g[j]);
            gmax[j] = gmax[j].max(g[j]);
        }
        umin = umin.min(model.potential(&q));
    });
    let g_d = model.gravity(setpoint);
    let u_d = model.potential(setpoint);
    umin = umin.min(u_d);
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
        spread: (gmax - gmin) * 1.05,
        u_drop: (u_d - umin) * 1.05 + 1e-12,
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
fn axis_point(grid: &GridSpec, sat: &Saturation, r: f64, k: usize) -> f64 {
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
    let stats = gravity_stats(model, setpoint, grid.torus);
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
    };
    for_each_index::<N>(grid.axis_len(), |idx| {
        let dq = Vector::<N>::from_fn(|j, _| axis_point(&grid, sat, radius[j], idx[j]));
        let Some(p) = point_terms(model, sat, setpoint, &stats, &dq) else {
            return;
        };
        let quad: f64 = (0..N).map(|j| kp[j] * dq[j] * dq[j]).sum();
        let lin: f64 = (0..N).map(|j| kp[j] * p.sdq[j]).sum();
        let r23 = (p.h0 + 0.25 * quad) / p.s2;
        let r23h = (p.h0 + 0.5 * quad) / p.s2;
        let r24 = (p.sg + lin) / p.s2;
        if r23 < out.r23 {
            out.r23 = r23;
            out.at23 = dq;
        }
        if r23h < out.r23_half {
            out.r23_half = r23h;
            out.at23_half = dq;
        }
        if r24 < out.r24 {
            out.r24 = r24;
            out.at24 = dq;
        }
    });
    out
}

/// Terms of (23)/(24) at one `dq` that do not depend on `Kp`.
struct PointTerms<const N: usize> {
    /// `|s(dq)|^2`.
    s2: f64,
    /// `s^T (G(q) - G_d)`.
    sg: f64,
    /// `s_i dq_i`.
    sdq: Vector<N>,
    /// `U(q) - U_d - dq^T G_d`.
    h0: f64,
}

fn point_terms<const N: usize>(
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
fn min_scale<const N: usize>(
    model: &dyn GravityModel<N>,
    sat: &Saturation,
    setpoint: &Vector<N>,
    stats: &GravityStats<N>,
    base: &Vector<N>,
    w: &Vector<N>,
    t23: f64,
    t24: f64,
    grid: GridSpec,
) -> Option<f64> {
    let mut mu_lo = 1.0f64;
    for _ in 0..40 {
        let kp_lo = base + w * mu_lo;
        let radius = tail_radius(stats, sat, &kp_lo, 0.25, t23, t24);
        let mut need = 0.0f64;
        let mut impossible = false;
        for_each_index::<N>(grid.axis_len(), |idx| {
            let dq = Vector::<N>::from_fn(|j, _| axis_point(&grid, sat, radius[j], idx[j]));
            let Some(p) = point_terms(model, sat, setpoint, stats, &dq) else {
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

// ---------------------------------------------------------------------------------------
// Design
// ---------------------------------------------------------------------------------------

/// What the user wants from the designer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wishes<const N: usize> {
    /// Sampling period `T` (s).
    pub sample_period: f64,
    /// Target `q_d` (rad); (23)/(24) are certified for it.
    pub setpoint: Vector<N>,
    /// Start of the nominal move (rad), for the peak-torque estimate `(Kp+Ki) |q_d - q0|`.
    pub initial_q: Vector<N>,
    /// Largest `M_ii(q)` per joint (kg m^2), for the derivative gain and the filter.
    pub joint_inertia: Vector<N>,
    /// Wanted stiffness `Kp + Ki` per joint (N m/rad); `None`: from `settle`, else 155.
    pub stiffness: Option<Vector<N>>,
    /// Wanted settling time to 0.01 rad (s) for the nominal move (estimate, see
    /// [`settle_estimate`]).
    pub settle: Option<f64>,
    /// Torque limits per joint (N m): the stiffness is capped so that the nominal move's
    /// initial torque stays within them (the proof assumes no clamping).
    pub torque_limit: Option<Vector<N>>,
    /// Damping ratio of the fast mode (`1` = critically damped).
    pub damping_ratio: f64,
    /// `lambda` as a fraction of the largest value (20) allows (`0 < f < 1`).
    pub lambda_fraction: f64,
    /// Safety factor on the smallest `Kp` that (23)/(24) accept (`>= 1`).
    pub kp_margin: f64,
    /// Saturated function `(alpha, beta, delta)`.
    pub saturation: (f64, f64, f64),
}

impl<const N: usize> Wishes<N> {
    /// Defaults: `T = 1 ms`, paper's saturation, `q0 = 0`, `zeta = 1`, `lambda` at 90 % of the
    /// (20) limit, `Kp` 20 % above the (23)/(24) minimum.
    pub fn new(setpoint: Vector<N>, joint_inertia: Vector<N>) -> Self {
        Self {
            sample_period: 1e-3,
            setpoint,
            initial_q: Vector::zeros(),
            joint_inertia,
            stiffness: None,
            settle: None,
            torque_limit: None,
            damping_ratio: 1.0,
            lambda_fraction: 0.9,
            kp_margin: 1.2,
            saturation: (0.7, 1.0, 0.01),
        }
    }
}

/// Which condition or wish set a designed parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Binding {
    /// The parameter was set by condition `(2x)`.
    Condition(&'static str),
    /// The parameter was set by the user's wish (stiffness, settling time, damping).
    Wish(&'static str),
    /// The parameter was capped by the torque limit.
    TorqueLimit,
}

/// A designed set of gains and why each is what it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Design<const N: usize> {
    /// The certified gains (the setpoint and sampling period of the wishes).
    pub config: RegulatorConfig<N>,
    /// The conditions checked for `config` on the standard grid.
    pub conditions: Conditions,
    /// What set `lambda` (always (20)).
    pub lambda_by: Binding,
    /// What set `Kp` per joint ((23) or (24), or the stiffness when `Ki` would vanish).
    pub kp_by: [Binding; N],
    /// What set the stiffness `Kp + Ki` per joint.
    pub stiffness_by: [Binding; N],
    /// Estimated time constant of the slow integral mode per joint near `q_d` (s),
    /// `(K_i + G'_ii)/(Ki_i lambda s'(0))`; its floor is `1/(lambda s'(0)) >= lambda_M(M)/(d_min f)`.
    pub integral_time: Vector<N>,
    /// Estimated settling time to 0.01 rad per joint for the nominal move (s).
    pub settle_estimate: Vector<N>,
    /// Peak torque estimate `(Kp + Ki)|q_d - q0|` per joint (N m).
    pub peak_torque_estimate: Vector<N>,
}

/// A design that cannot be made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DesignError {
    /// A wish or bound is invalid.
    Config(ConfigError),
    /// No `Kp` satisfies (23)/(24) on the grid (should not happen for bounded gravity).
    NoKp,
}

impl core::fmt::Display for DesignError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DesignError::Config(e) => write!(f, "{e}"),
            DesignError::NoKp => write!(f, "no Kp satisfies (23)/(24) on the grid"),
        }
    }
}

impl core::error::Error for DesignError {}

impl From<ConfigError> for DesignError {
    fn from(e: ConfigError) -> Self {
        DesignError::Config(e)
    }
}

/// Estimated settling time (s) of one joint to `tol` (rad) for a quasi-static gravity error
/// `e0 = |G_d| / (K + G')` that the integral removes: after the fast transient (`~ 6/omega`),
/// `de/dt = -(Ki lambda/(K + G')) s(e)`, so `t = (K + G')/(Ki lambda) int_tol^e0 dx/s(x)`.
#[allow(clippy::too_many_arguments)]
pub fn settle_estimate(
    sat: &Saturation,
    lambda: f64,
    stiffness: f64,
    ki: f64,
    gravity: f64,
    gravity_stiffness: f64,
    inertia: f64,
    tol: f64,
) -> f64 {
    let k_eff = (stiffness + gravity_stiffness).max(1e-9);
    let omega = libm::sqrt(k_eff / inertia.max(1e-12));
    let fast = 6.0 / omega;
    let e0 = gravity.abs() / k_eff;
    if e0 <= tol {
        return fast;
    }
    let rate = ki * lambda / k_eff;
    if rate <= 0.0 {
        return f64::INFINITY;
    }
    // int_tol^e0 dx/s(x), trapezoid in log x (smooth integrand x/s(x)).
    let (la, lb) = (libm::log(tol), libm::log(e0));
    let m = 400;
    let mut acc = 0.0;
    for i in 0..=m {
        let lx = la + (lb - la) * i as f64 / m as f64;
        let x = libm::exp(lx);
        let w = if i == 0 || i == m { 0.5 } else { 1.0 };
        acc += w * x / sat.s(x);
    }
    fast + acc * (lb - la) / m as f64 / rate
}

/// Proposes diagonal gains that satisfy (20)-(24) for the robot (`bounds`, `gravity`) and
/// the wishes, and reports what binds.
///
/// 1. `lambda = f min d_i / c0` from (20): this is where the conditions are harsh, since
///    `c0 >= lambda_M(M) max s'`: the integral's rate near `q_d`, `lambda s'(0)`, is below
///    `min d_i/lambda_M(M)` whatever the saturation parameters.
/// 2. The stiffness `K_i = Kp_i + Ki_i` from the wish (stiffness, or the settling time via
///    [`settle_estimate`]), capped by the torque limit for the nominal move.
/// 3. `Kd_i = 2 zeta sqrt(K_i m_i) - d_i`, `A = B` a few times `sqrt(K_i/m_i)` (and `a T <= 0.5`);
///    `A` raised if (21) needs it.
/// 4. `Kp` the smallest (times the margin) that (23)/(24) accept on the grid, first a common
///    scale then per joint; (22) is a floor. `Ki = K - Kp`; if that is not positive, `K` is raised.
/// 5. A final [`check`] on the standard grid; `Kp` grows by 10 % until it passes.
pub fn design<const N: usize>(
    bounds: &RobotBounds<N>,
    model: &dyn GravityModel<N>,
    wishes: &Wishes<N>,
) -> Result<Design<N>, DesignError> {
    bounds.validate()?;
    let (alpha, beta, delta) = wishes.saturation;
    let sat = Saturation::new(alpha, beta, delta)?;
    if !(wishes.lambda_fraction > 0.0 && wishes.lambda_fraction < 1.0) {
        return Err(ConfigError::scalar(
            "lambda_fraction",
            wishes.lambda_fraction,
            "must be in (0, 1)",
        )
        .into());
    }
    if !(wishes.kp_margin.is_finite() && wishes.kp_margin >= 1.0) {
        return Err(
            ConfigError::scalar("kp_margin", wishes.kp_margin, "must be finite and >= 1").into(),
        );
    }
    if !(wishes.damping_ratio.is_finite() && wishes.damping_ratio > 0.0) {
        return Err(ConfigError::scalar(
            "damping_ratio",
            wishes.damping_ratio,
            "must be finite and > 0",
        )
        .into());
    }
    let t = wishes.sample_period;
    if !(t.is_finite() && t > 0.0) {
        return Err(ConfigError::scalar("sample_period", t, "must be finite and > 0").into());
    }
    for (j, &m) in wishes.joint_inertia.iter().enumerate() {
        if !(m.is_finite() && m > 0.0) {
            return Err(DesignError::Config(ConfigError {
                field: "joint_inertia",
                joint: Some(j),
                value: m,
                reason: "must be finite and > 0",
            }));
        }
    }
    let lemma = lemma1(&sat);
    let c0v = c0(bounds, &sat);
    let (d_min, _) = min_of(&bounds.viscous);
    let lambda = wishes.lambda_fraction * d_min / c0v;
    if lambda.is_nan() || lambda <= 0.0 {
        return Err(ConfigError::scalar(
            "viscous",
            d_min,
            "(20) needs D > 0: no lambda > 0 satisfies it",
        )
        .into());
    }
    let stats = gravity_stats(model, &wishes.setpoint, GridSpec::COARSE.torus);
    let step = wishes.setpoint - wishes.initial_q;
    let m = wishes.joint_inertia;
    let s0 = libm::pow(delta, alpha - 1.0);

    let mut kp = Vector::<N>::repeat(1.0);
    let mut stiff = Vector::<N>::repeat(155.0);
    let mut stiffness_by = [Binding::Wish("default stiffness 155 N m/rad"); N];
    let mut kp_by = [Binding::Condition("(24)"); N];
    let mut cfg = RegulatorConfig::<N> {
        sample_period: t,
        setpoint: wishes.setpoint,
        lambda,
        alpha,
        beta,
        delta,
        ..RegulatorConfig::default()
    };
    for _round in 0..4 {
        // 2. stiffness
        for j in 0..N {
            let (k, by) = if let Some(k) = wishes.stiffness {
                (k[j], Binding::Wish("stiffness"))
            } else if let Some(target) = wishes.settle {
                // smallest K (bisection in log) whose estimate meets the target
                let est = |k: f64| {
                    let ki = (k - kp[j]).max(0.0);
                    settle_estimate(
                        &sat,
                        lambda,
                        k,
                        ki,
                        stats.g_d[j],
                        stats.stiffness[j],
                        m[j],
                        0.01,
                    )
                };
                let (mut lo, mut hi) = ((kp[j] * 1.01).max(1.0), 1e7);
                if est(lo) <= target {
                    (lo, Binding::Wish("settling time"))
                } else {
                    for _ in 0..80 {
                        let mid = libm::sqrt(lo * hi);
                        if est(mid) <= target {
                            hi = mid;
                        } else {
                            lo = mid;
                        }
                    }
                    (hi, Binding::Wish("settling time"))
                }
            } else {
                (155.0, Binding::Wish("default stiffness 155 N m/rad"))
            };
            stiff[j] = k;
            stiffness_by[j] = by;
            if let Some(lim) = wishes.torque_limit {
                let cap = lim[j] / step[j].abs().max(1e-9);
                if stiff[j] > cap {
                    stiff[j] = cap;
                    stiffness_by[j] = Binding::TorqueLimit;
                }
            }
            if stiff[j] <= kp[j] * 1.01 {
                stiff[j] = kp[j] * 1.5;
                stiffness_by[j] = Binding::Condition("Kp of (23)/(24)");
            }
        }
        // 3. derivative gain and filter
        for j in 0..N {
            let kd = (2.0 * wishes.damping_ratio * libm::sqrt(stiff[j] * m[j]) - bounds.viscous[j])
                .max(0.1 * libm::sqrt(stiff[j] * m[j]));
            let omega = libm::sqrt(stiff[j] / m[j]);
            let a = (4.0 * omega).clamp(10.0, 0.5 / t);
            cfg.kd[j] = kd;
            cfg.a[j] = a;
            cfg.b[j] = a;
        }
        // (21): raise A uniformly if needed.
        let (kd_min, _) = min_of(&cfg.kd);
        let kd_max = max_of(&cfg.kd);
        let (a_min, _) = min_of(&cfg.a);
        let b_max = max_of(&cfg.b);
        if kd_min * a_min / b_max < 0.5 * lambda * kd_max {
            let f = 0.5 * lambda * kd_max * b_max / (kd_min * a_min) * 1.01;
            cfg.a *= f;
        }
        // 4. Kp from (23)/(24), (22) as a floor.
        let half_kd = 0.5 * max_of(&cfg.kd);
        let t24 = half_kd * 1.05 + 1e-3;
        let t23 = 1e-3;
        let ones = Vector::<N>::repeat(1.0);
        let mu = min_scale(
            model,
            &sat,
            &wishes.setpoint,
            &stats,
            &Vector::zeros(),
            &ones,
            t23,
            t24,
            GridSpec::COARSE,
        )
        .ok_or(DesignError::NoKp)?;
        // Common scale first, then each joint down to its own minimum with the others at
        // their final (margin-inflated) values, so every joint keeps the margin.
        let mut kpn = ones * (mu.max(1e-6) * wishes.kp_margin);
        for j in 0..N {
            let mut base = kpn;
            base[j] = 0.0;
            let mut e = Vector::<N>::zeros();
            e[j] = 1.0;
            let r = min_scale(
                model,
                &sat,
                &wishes.setpoint,
                &stats,
                &base,
                &e,
                t23,
                t24,
                GridSpec::COARSE,
            );
            if let Some(v) = r {
                kpn[j] = (v * wishes.kp_margin).min(kpn[j]);
            }
        }
        let floor22 = 4.0 * lambda * lambda * bounds.mass_max / (lemma.kappa * lemma.b);
        for j in 0..N {
            let v = kpn[j];
            if v < floor22 {
                kpn[j] = floor22 * wishes.kp_margin;
                kp_by[j] = Binding::Condition("(22)");
            } else {
                kpn[j] = v;
                kp_by[j] = Binding::Condition("(23)/(24)");
            }
        }
        let converged = (0..N).all(|j| (kpn[j] - kp[j]).abs() <= 1e-3 * kp[j].abs().max(1.0));
        kp = kpn;
        if converged && (0..N).all(|j| stiff[j] > kp[j] * 1.01) {
            break;
        }
    }
    for j in 0..N {
        if stiff[j] <= kp[j] * 1.01 {
            stiff[j] = kp[j] * 1.5;
            stiffness_by[j] = Binding::Condition("Kp of (23)/(24)");
        }
    }
    cfg.kp = kp;
    cfg.ki = stiff - kp;
    cfg.torque_limit = None;
    // 5. verify on the standard grid, raising Kp if the finer grid finds a worse point.
    let mut conditions = check(&cfg, bounds, Gravity::Model(model, GridSpec::DEFAULT))?;
    for _ in 0..20 {
        if conditions.certified() {
            break;
        }
        cfg.kp *= 1.1;
        for j in 0..N {
            if cfg.kp[j] >= stiff[j] {
                stiff[j] = cfg.kp[j] * 1.5;
                stiffness_by[j] = Binding::Condition("Kp of (23)/(24)");
            }
        }
        cfg.ki = stiff - cfg.kp;
        conditions = check(&cfg, bounds, Gravity::Model(model, GridSpec::DEFAULT))?;
    }
    let integral_time =
        Vector::<N>::from_fn(|j, _| (stiff[j] + stats.stiffness[j]) / (cfg.ki[j] * lambda * s0));
    let settle = Vector::<N>::from_fn(|j, _| {
        settle_estimate(
            &sat,
            lambda,
            stiff[j],
            cfg.ki[j],
            stats.g_d[j],
            stats.stiffness[j],
            m[j],
            0.01,
        )
    });
    Ok(Design {
        config: cfg,
        conditions,
        lambda_by: Binding::Condition("(20)"),
        kp_by,
        stiffness_by,
        integral_time,
        settle_estimate: settle,
        peak_torque_estimate: stiff.component_mul(&step.abs()),
    })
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

    /// A one-joint "arm" with gravity g sin q, checked by hand.
    struct Pendulum(f64);
    impl GravityModel<1> for Pendulum {
        fn gravity(&self, q: &Vector<1>) -> Vector<1> {
            Vector::<1>::new(self.0 * q[0].sin())
        }
        fn potential(&self, q: &Vector<1>) -> f64 {
            -self.0 * q[0].cos()
        }
    }

    fn one_joint_cfg() -> RegulatorConfig<1> {
        RegulatorConfig {
            sample_period: 1e-3,
            setpoint: Vector::<1>::new(0.0),
            lambda: 0.01,
            alpha: 1.0,
            beta: 1.0,
            delta: 0.5,
            kp: Vector::<1>::new(40.0),
            ki: Vector::<1>::new(10.0),
            kd: Vector::<1>::new(4.0),
            a: Vector::<1>::new(20.0),
            b: Vector::<1>::new(40.0),
            ..RegulatorConfig::default()
        }
    }

    /// Hand-worked case: one joint, alpha = 1 (so s(x) = x up to beta = 1, then 1),
    /// M in [1, 2], C_M = 0.5, D = 0.1, g = 2.
    /// c0 = 1*0.5*1 + 2*1 = 2.5; lambda c0 = 0.025 < 0.1 (20) holds.
    /// (21): 4*20/40 = 2 >= 0.01/2*4 = 0.02.
    /// kappa = 2, b = 1/2 (alpha = 1): (22) 4 * 1e-4 * 2 / 1 = 8e-4 <= 40.
    /// (24): for |x| <= 1: [x g sin x + 40 x^2]/x^2 = 40 + g sin x/x >= 40 + 2 sin 1 = 41.68 at x = 1;
    ///       for x > 1: [g sin x + 40 x]/1 >= 40 - 2 at x = 1+: min over x>1 of 40x + 2 sin x
    ///       is at x = 1 (derivative 40 + 2cos x > 0): 41.68. rhs = 2.
    /// (23) 1/4: [g(1 - cos x) + 10 x^2]/x^2 at small x -> g/2 + 10 = 11; decreasing? at x = 1:
    ///       2(1-cos1) + 10 = 10.92; beyond 1, /1: 2(1 - cos x) + 10 x^2 grows: min 10.92 at x = 1.
    #[test]
    fn checker_hand_worked_one_joint() {
        let cfg = one_joint_cfg();
        let bounds = RobotBounds {
            mass_min: 1.0,
            mass_max: 2.0,
            coriolis: 0.5,
            viscous: Vector::<1>::new(0.1),
        };
        let r = check(
            &cfg,
            &bounds,
            Gravity::Model(
                &Pendulum(2.0),
                GridSpec {
                    torus: 361,
                    uniform: 4001,
                    near_zero: 200,
                },
            ),
        )
        .unwrap();
        assert!((r.c0 - 2.5).abs() < 1e-12);
        assert!((r.c20.rhs - 0.025).abs() < 1e-12 && r.c20.lhs == 0.1 && r.c20.holds());
        assert!((r.c21.lhs - 2.0).abs() < 1e-12 && (r.c21.rhs - 0.02).abs() < 1e-12);
        assert!((r.c22.rhs - 8e-4).abs() < 1e-15 && (r.c22_factor2.rhs - 4e-4).abs() < 1e-15);
        let want24 = 40.0 + 2.0 * 1f64.sin();
        assert!((r.c24.lhs - want24).abs() < 1e-3, "{:?}", r.c24);
        assert_eq!(r.c24.rhs, 2.0);
        let want23 = 2.0 * (1.0 - 1f64.cos()) + 10.0;
        assert!((r.c23.lhs - want23).abs() < 1e-3, "{:?}", r.c23);
        let want23h = 2.0 * (1.0 - 1f64.cos()) + 20.0;
        assert!((r.c23_half.lhs - want23h).abs() < 1e-3, "{:?}", r.c23_half);
        assert!(r.certified());
        // lambda = 0.05 breaks (20) only: 0.05 * 2.5 = 0.125 > 0.1
        let mut bad = cfg;
        bad.lambda = 0.05;
        let r = check(
            &bad,
            &bounds,
            Gravity::Model(&Pendulum(2.0), GridSpec::DEFAULT),
        )
        .unwrap();
        assert!(!r.c20.holds() && r.c21.holds() && r.c22.holds() && r.c24.holds());
        assert!(!r.certified());
        // Kp = 1, q_d = 0 (hanging): (24) is min over x > 1 of x + 2 sin x, at x = 4 pi/3:
        // 4 pi/3 - sqrt 3 = 2.457 > 2 = lM(Kd)/2, still holds; (23) holds since U is convex
        // around the bottom... (g(1 - cos x) >= 0).
        let mut weak = cfg;
        weak.kp[0] = 1.0;
        let r = check(
            &weak,
            &bounds,
            Gravity::Model(&Pendulum(2.0), GridSpec::DEFAULT),
        )
        .unwrap();
        let want = 4.0 * core::f64::consts::PI / 3.0 - 3f64.sqrt();
        assert!((r.c24.lhs - want).abs() < 2e-3, "{:?}", r.c24);
        assert!(r.c24.holds() && r.c23.holds());
        // Kp = 0.5: min of 0.5 x + 2 sin x at cos x = -1/4, sin x < 0: 0.295 < 2, fails.
        weak.kp[0] = 0.5;
        let r = check(
            &weak,
            &bounds,
            Gravity::Model(&Pendulum(2.0), GridSpec::DEFAULT),
        )
        .unwrap();
        let x = 2.0 * core::f64::consts::PI - (-0.25f64).acos();
        let want = 0.5 * x + 2.0 * x.sin();
        assert!((r.c24.lhs - want).abs() < 2e-3, "{:?} vs {want}", r.c24);
        assert!(!r.c24.holds());
        // q_d = pi/2 (horizontal, G_d = 2): U - U_d - x G_d = 2 sin x - 2x, with x^2/8 it is
        // negative at x = 4, so (23) fails; a larger Kp = 40 repairs both.
        weak.setpoint[0] = core::f64::consts::FRAC_PI_2;
        let r = check(
            &weak,
            &bounds,
            Gravity::Model(&Pendulum(2.0), GridSpec::DEFAULT),
        )
        .unwrap();
        assert!(!r.c23.holds(), "{:?}", r.c23);
        weak.kp[0] = 40.0;
        let r = check(
            &weak,
            &bounds,
            Gravity::Model(&Pendulum(2.0), GridSpec::DEFAULT),
        )
        .unwrap();
        assert!(r.c23.holds() && r.c24.holds(), "{r:?}");
    }

    #[test]
    fn property4_bounds_are_conservative() {
        let cfg = one_joint_cfg();
        let bounds = RobotBounds {
            mass_min: 1.0,
            mass_max: 2.0,
            coriolis: 0.5,
            viscous: Vector::<1>::new(0.1),
        };
        // Property 4 for g sin: U - U_d - x G_d + 1/2 kg x^2 = g(1 - cos x) + kg x^2/2 >= a0 x^2 with kg = 2g/... take kg = g, a0 = ...
        // g(1-cos x) >= 0, so kg = 2 a0 works for any a0: pick a0 = 1, kg = 2.
        let g = GravityBounds {
            kg: Vector::<1>::new(2.0),
            a0: 1.0,
            lipschitz: 2.0,
            spread: 4.0,
        };
        let a = check(&cfg, &bounds, Gravity::Bounds(g)).unwrap();
        let b = check(
            &cfg,
            &bounds,
            Gravity::Model(&Pendulum(2.0), GridSpec::DEFAULT),
        )
        .unwrap();
        assert!(a.c24.lhs <= b.c24.lhs && a.c23.lhs <= b.c23.lhs);
        // (23): (1 + 10 - 1)/rho^2 with rho = 1 -> 10; (24): 40 - L_s, L_s = sup min(2r, 4)/s(r) = 4 at r >= 2... = 4
        assert!((a.c23.lhs - 10.0).abs() < 1e-12);
        assert!((a.c24.lhs - 36.0).abs() < 1e-6, "{:?}", a.c24);
    }

    #[test]
    fn designer_certifies_the_pendulum() {
        let bounds = RobotBounds {
            mass_min: 1.0,
            mass_max: 2.0,
            coriolis: 0.5,
            viscous: Vector::<1>::new(0.1),
        };
        let mut w = Wishes::new(Vector::<1>::new(0.5), Vector::<1>::new(2.0));
        w.stiffness = Some(Vector::<1>::new(100.0));
        let d = design(&bounds, &Pendulum(2.0), &w).unwrap();
        assert!(d.conditions.certified(), "{:?}", d.conditions);
        assert!(d.config.lambda < 0.1 / d.conditions.c0);
        assert!((d.config.kp[0] + d.config.ki[0] - 100.0).abs() < 1e-9);
        d.config.validate().unwrap();
    }
}
