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
//! [`crate::grid::gravity_conditions`]. With [`GravityBounds`] (Property 4 and a Lipschitz constant) they
//! are replaced by conservative sufficient conditions.
//!
//! The constants of Lemma 1 ([`lemma1`]) are exact over the whole real line (piecewise analysis,
//! verified on a fine grid in the tests).
//!
//! The grid evaluation of (23)/(24) is in [`crate::grid`], the constants of Lemma 1 in
//! [`crate::lemma`]. Nothing here allocates (`libm` for the maths, as it was in `ofpid-core`,
//! so the numbers are bit for bit the same).

use crate::grid::{gravity_conditions_with, GravityEval, GridSpec};
use crate::lemma::{lemma1, Lemma1};
use crate::sampling::Evidence;

/// The most joints whose worst `dq` a [`Condition`] records.
pub const MAX_JOINTS: usize = 12;
use ofpid_core::{ConfigError, RegulatorConfig, Saturation, Vector};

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
    /// Whether the three bounds are bounds ([`Evidence::Certificate`]) or the worst of random
    /// states ([`Evidence::Estimate`]); [`Conditions::certified`] needs a certificate.
    pub evidence: Evidence,
}

impl<const N: usize> RobotBounds<N> {
    /// Checks that every bound is finite, `0 <= mass_min <= mass_max`, `coriolis >= 0`, `D >= 0`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        // 0 is allowed: a grid too coarse to prove a positive lower bound proves only M >= 0
        // (no condition uses lambda_m(M))
        if !(self.mass_min.is_finite() && self.mass_min >= 0.0) {
            return Err(crate::scalar_error(
                "mass_min",
                self.mass_min,
                "must be finite and >= 0",
            ));
        }
        if !(self.mass_max.is_finite() && self.mass_max >= self.mass_min) {
            return Err(crate::scalar_error(
                "mass_max",
                self.mass_max,
                "must be finite and >= mass_min",
            ));
        }
        if !(self.coriolis.is_finite() && self.coriolis >= 0.0) {
            return Err(crate::scalar_error(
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
    /// The trigonometric degree of `U` in each joint angle, if the model guarantees one
    /// (`ofpid_plant::TrigDegrees::potential`): (23)/(24) on a grid are then proven between
    /// the grid points too ([`crate::grid::gravity_conditions`]); `None` (the default) leaves
    /// them a grid minimum, an estimate.
    fn potential_degrees(&self) -> Option<[u32; N]> {
        None
    }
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
    /// The gravity itself, evaluated on a grid (see [`crate::grid::gravity_conditions`]).
    Model(&'a dyn GravityModel<N>, GridSpec),
    /// The gravity itself, on a grid or from random states ([`GravityEval`]); random states
    /// make the verdict an estimate.
    Eval(&'a dyn GravityModel<N>, GravityEval),
}

impl<const N: usize> core::fmt::Debug for Gravity<'_, N> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Gravity::Bounds(b) => f.debug_tuple("Bounds").field(b).finish(),
            Gravity::Model(_, g) => f.debug_tuple("Model").field(g).finish(),
            Gravity::Eval(_, g) => f.debug_tuple("Eval").field(g).finish(),
        }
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
    /// Where over `dq` the worst case is (rad), for (23)/(24) from a grid or samples (the
    /// first `N` entries); zeros otherwise.
    pub at: [f64; MAX_JOINTS],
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
    /// A certificate only if the robot bounds and (23)/(24) are all bounds; an estimate if
    /// any rests on random states.
    pub evidence: Evidence,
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
    /// `true` if every condition of the primary reading holds on the evidence at hand (a
    /// certificate or an estimate).
    pub fn all_hold(&self) -> bool {
        self.primary().iter().all(|c| c.holds())
    }
    /// `true` if every condition of the primary reading holds *and* the evidence is a
    /// certificate: the gains are certified. An estimate never certifies.
    pub fn certified(&self) -> bool {
        self.evidence == Evidence::Certificate && self.all_hold()
    }
}

// ---------------------------------------------------------------------------------------
// The checker
// ---------------------------------------------------------------------------------------

pub(crate) fn min_of<const N: usize>(v: &Vector<N>) -> (f64, usize) {
    let mut best = (f64::INFINITY, 0);
    for (j, &x) in v.iter().enumerate() {
        if x < best.0 {
            best = (x, j);
        }
    }
    best
}

pub(crate) fn max_of<const N: usize>(v: &Vector<N>) -> f64 {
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
        at: [0.0; MAX_JOINTS],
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
        at: [0.0; MAX_JOINTS],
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
        at: [0.0; MAX_JOINTS],
        lower_bound: false,
    };
    let c22_factor2 = Condition {
        name: "(22) factor 2",
        what: "min kp_i >= 2 lambda^2 lM(M)/(kappa b)",
        rhs: 2.0 * need22,
        ..c22
    };
    let half_kd = 0.5 * kd_max;
    let with_model = |model: &dyn GravityModel<N>, eval: GravityEval| {
        let g = gravity_conditions_with(model, &sat, &cfg.setpoint, &cfg.kp, half_kd, &eval);
        // a grid with the analytic tail and the margins gives lower bounds; random states
        // (or a grid without derivative bounds) only the worst seen
        let lower_bound = g.proven;
        let mut at23 = [0.0; MAX_JOINTS];
        let mut at23h = [0.0; MAX_JOINTS];
        let mut at24 = [0.0; MAX_JOINTS];
        for j in 0..N.min(MAX_JOINTS) {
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
            lower_bound,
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
            lower_bound,
        };
        let evidence = if g.proven {
            Evidence::Certificate
        } else {
            Evidence::Estimate
        };
        (c23, c23_half, c24, evidence)
    };
    let (c23, c23_half, c24, gravity_evidence) = match gravity {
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
                at: [0.0; MAX_JOINTS],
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
                at: [0.0; MAX_JOINTS],
                lower_bound: true,
            };
            (c23, c23_half, c24, Evidence::Certificate)
        }
        Gravity::Model(model, grid) => with_model(model, GravityEval::Grid(grid)),
        Gravity::Eval(model, eval) => with_model(model, eval),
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
        evidence: bounds.evidence.and(gravity_evidence),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Pendulum;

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
            evidence: Evidence::Certificate,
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
        // the left sides are proven lower bounds (2 % below the grid's minimum, which is the
        // infimum here to 1e-3): below the true infimum, and close to it
        let proven = |c: &Condition, want: f64| {
            assert!(
                c.lhs <= want + 1e-6 && c.lhs >= 0.975 * want,
                "{c:?} vs {want}"
            );
            assert!(c.lower_bound);
        };
        proven(&r.c24, 40.0 + 2.0 * 1f64.sin());
        assert_eq!(r.c24.rhs, 2.0);
        proven(&r.c23, 2.0 * (1.0 - 1f64.cos()) + 10.0);
        proven(&r.c23_half, 2.0 * (1.0 - 1f64.cos()) + 20.0);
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
        assert!(
            r.c24.lhs <= want + 1e-6 && r.c24.lhs > 0.975 * want,
            "{:?}",
            r.c24
        );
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
        // refuted at a grid point: the figure is that witness, not a bound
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
            evidence: Evidence::Certificate,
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
}
