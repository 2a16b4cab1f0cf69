//! The gain designer: diagonal gains that satisfy (20)-(24) for a robot, and what binds
//! each of them. [`design`] either returns gains that the checker certifies on the standard
//! grid or a [`DesignError`] saying why it cannot; it never returns uncertified gains.
//!
//! For more joints than a grid affords ([`Wishes::sampling`]), or with robot bounds that are
//! a sampled estimate, the same rule applies to the evidence at hand: the gains satisfy every
//! condition at every sampled state, and [`Design::conditions`] carries
//! [`crate::Evidence::Estimate`] (so [`Conditions::certified`] is `false`): every output must
//! say that such gains are not certified.
//!
//! Units: rad, N m, s (stiffness and `Kp`, `Ki` in N m/rad, `Kd` in N m s/rad).

use crate::conditions::{
    c0, check, max_of, min_of, Conditions, Gravity, GravityModel, RobotBounds,
};
use crate::grid::{gravity_stats_for, min_scale, GravityEval, GridSpec};
use crate::lemma::lemma1;
use crate::sampling::Sampling;
use ofpid_core::{ConfigError, RegulatorConfig, Saturation, Vector};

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
    /// Which joints take their `Kp` down to their own minimum first (the slack of (23)/(24)
    /// goes to them): the joint order, or the lightest joints first ([`KpOrder`]).
    pub kp_order: KpOrder,
    /// Saturated function `(alpha, beta, delta)`.
    pub saturation: (f64, f64, f64),
    /// Grid or random states for (23)/(24) ([`GravityEval::for_joints`]): a grid for two
    /// joints, random states (an estimate) for more.
    pub sampling: Sampling,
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
            sampling: Sampling::default(),
            kp_order: KpOrder::JointOrder,
        }
    }
}

/// The order in which the designer lowers each joint's `Kp` from the common scale to its own
/// minimum. (23)/(24) couple the joints: what one joint gives up, the next may need, so the
/// first joints lowered end lowest. A light joint (a wrist) with a high `Kp` is the first to
/// go unstable when the loop is sampled, so a design for `T` lowers the lightest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum KpOrder {
    /// Joint 1 first, then joint 2, ...
    #[default]
    JointOrder,
    /// By ascending joint inertia (`Wishes::joint_inertia`).
    LightestFirst,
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
    /// The conditions checked for `config` on the standard grid (or from random states; see
    /// [`Conditions::evidence`]).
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

/// A design that cannot be made: the designer never returns gains it has not certified.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DesignError {
    /// A wish or bound is invalid.
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// Joint `joint` has no viscous damping (`d = 0` N m s), so condition (20),
    /// `min d_i > lambda c0`, holds for no `lambda > 0`: no gains can be certified.
    #[error(
        "cannot certify: joint {} has no viscous damping (D = {viscous} N m s), so condition (20) \
         min d_i > lambda c0 holds for no lambda > 0",
        joint + 1
    )]
    Undamped {
        /// The undamped joint (0-based).
        joint: usize,
        /// Its viscous friction coefficient (N m s), `0`.
        viscous: f64,
    },
    /// No `Kp` satisfies (23)/(24) on the grid (should not happen for bounded gravity).
    #[error("no Kp satisfies (23)/(24) on the grid")]
    NoKp,
    /// The designed gains still fail the check on the standard grid after every round of
    /// raising `Kp`; the conditions of the last round are attached.
    #[error("cannot certify: after {rounds} rounds the gains still fail {}", failing(.conditions))]
    NotCertified {
        /// The conditions of the last attempt.
        conditions: Box<Conditions>,
        /// Rounds of raising `Kp` that were tried.
        rounds: usize,
    },
    /// The simulation that verifies a settling-time design failed.
    #[error("simulating the design: {0}")]
    Sim(#[from] ofpid_plant::SimError),
    /// The request is beyond a cap of [`crate::limits`] (refused before any work).
    #[error(transparent)]
    TooLarge(#[from] crate::limits::TooLarge),
}

/// The names of the failing conditions of the primary reading, e.g. `"(20), (24)"`.
fn failing(c: &Conditions) -> String {
    let names: Vec<&str> = c
        .primary()
        .iter()
        .filter(|c| !c.holds())
        .map(|c| c.name)
        .collect();
    names.join(", ")
}

/// Rounds of raising `Kp` by 10 % in the final verification of [`design`].
const VERIFY_ROUNDS: usize = 20;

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
///    the entries of `A` below what (21) needs raised to it.
/// 4. `Kp` the smallest (times the margin) that (23)/(24) accept on the grid, first a common
///    scale then per joint; (22) is a floor. `Ki = K - Kp`; if that is not positive, `K` is raised.
/// 5. A final [`check`] on the standard grid; `Kp` grows by 10 % until it passes, for at most
///    20 rounds. Gains that still fail are not returned: the error is
///    [`DesignError::NotCertified`]. A joint without viscous damping is refused up front
///    ([`DesignError::Undamped`]): (20) can never hold for it.
pub fn design<const N: usize>(
    bounds: &RobotBounds<N>,
    model: &dyn GravityModel<N>,
    wishes: &Wishes<N>,
) -> Result<Design<N>, DesignError> {
    bounds.validate()?;
    let (alpha, beta, delta) = wishes.saturation;
    let sat = Saturation::new(alpha, beta, delta)?;
    if !(wishes.lambda_fraction > 0.0 && wishes.lambda_fraction < 1.0) {
        return Err(crate::scalar_error(
            "lambda_fraction",
            wishes.lambda_fraction,
            "must be in (0, 1)",
        )
        .into());
    }
    if !(wishes.kp_margin.is_finite() && wishes.kp_margin >= 1.0) {
        return Err(
            crate::scalar_error("kp_margin", wishes.kp_margin, "must be finite and >= 1").into(),
        );
    }
    if !(wishes.damping_ratio.is_finite() && wishes.damping_ratio > 0.0) {
        return Err(crate::scalar_error(
            "damping_ratio",
            wishes.damping_ratio,
            "must be finite and > 0",
        )
        .into());
    }
    let t = wishes.sample_period;
    if !(t.is_finite() && t > 0.0) {
        return Err(crate::scalar_error("sample_period", t, "must be finite and > 0").into());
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
    let (d_min, d_joint) = min_of(&bounds.viscous);
    if d_min <= 0.0 {
        return Err(DesignError::Undamped {
            joint: d_joint,
            viscous: d_min,
        });
    }
    let lambda = wishes.lambda_fraction * d_min / c0v;
    if lambda.is_nan() || lambda <= 0.0 {
        return Err(crate::scalar_error(
            "viscous",
            d_min,
            "(20) needs D > 0: no lambda > 0 satisfies it",
        )
        .into());
    }
    let coarse = GravityEval::for_joints::<N>(GridSpec::COARSE, &wishes.sampling);
    let standard = GravityEval::for_joints::<N>(GridSpec::DEFAULT, &wishes.sampling);
    let stats = gravity_stats_for(model, &wishes.setpoint, &coarse);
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
        // (21): raise the A entries below what it needs (only those: raising every A would
        // push a joint with a fast filter past a T < 2 for no gain).
        let (kd_min, _) = min_of(&cfg.kd);
        let kd_max = max_of(&cfg.kd);
        let (a_min, _) = min_of(&cfg.a);
        let b_max = max_of(&cfg.b);
        if kd_min * a_min / b_max < 0.5 * lambda * kd_max {
            let need = 0.5 * lambda * kd_max * b_max / kd_min * 1.01;
            cfg.a = cfg.a.map(|a| a.max(need));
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
            &coarse,
        )
        .ok_or(DesignError::NoKp)?;
        // Common scale first, then each joint down to its own minimum with the others at
        // their final (margin-inflated) values, so every joint keeps the margin.
        let mut kpn = ones * (mu.max(1e-6) * wishes.kp_margin);
        let mut order: [usize; N] = core::array::from_fn(|j| j);
        if wishes.kp_order == KpOrder::LightestFirst {
            order.sort_by(|&a, &b| m[a].total_cmp(&m[b]));
        }
        for j in order {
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
                &coarse,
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
    let mut conditions = check(&cfg, bounds, Gravity::Eval(model, standard))?;
    for _ in 0..VERIFY_ROUNDS {
        if conditions.all_hold() {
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
        conditions = check(&cfg, bounds, Gravity::Eval(model, standard))?;
    }
    if !conditions.all_hold() {
        return Err(DesignError::NotCertified {
            conditions: Box::new(conditions),
            rounds: VERIFY_ROUNDS,
        });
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
    use crate::testing::Pendulum;

    #[test]
    fn designer_certifies_the_pendulum() {
        let bounds = RobotBounds {
            mass_min: 1.0,
            mass_max: 2.0,
            coriolis: 0.5,
            viscous: Vector::<1>::new(0.1),
            evidence: crate::sampling::Evidence::Certificate,
        };
        let mut w = Wishes::new(Vector::<1>::new(0.5), Vector::<1>::new(2.0));
        w.stiffness = Some(Vector::<1>::new(100.0));
        let d = design(&bounds, &Pendulum(2.0), &w).unwrap();
        assert!(d.conditions.certified(), "{:?}", d.conditions);
        assert!(d.config.lambda < 0.1 / d.conditions.c0);
        assert!((d.config.kp[0] + d.config.ki[0] - 100.0).abs() < 1e-9);
        d.config.validate().unwrap();
    }

    /// Without viscous damping on a joint, (20) holds for no `lambda > 0`: a typed error,
    /// never gains.
    #[test]
    fn designer_refuses_an_undamped_joint() {
        let bounds = RobotBounds {
            mass_min: 1.0,
            mass_max: 2.0,
            coriolis: 0.5,
            viscous: Vector::<1>::new(0.0),
            evidence: crate::sampling::Evidence::Certificate,
        };
        let w = Wishes::new(Vector::<1>::new(0.5), Vector::<1>::new(2.0));
        let e = design(&bounds, &Pendulum(2.0), &w).unwrap_err();
        assert_eq!(
            e,
            DesignError::Undamped {
                joint: 0,
                viscous: 0.0
            }
        );
        let msg = e.to_string();
        assert!(
            msg.contains("no viscous damping") && msg.contains("(20)"),
            "{msg}"
        );
    }

    #[test]
    fn not_certified_names_the_failing_conditions() {
        let bounds = RobotBounds {
            mass_min: 1.0,
            mass_max: 2.0,
            coriolis: 0.5,
            viscous: Vector::<1>::new(0.1),
            evidence: crate::sampling::Evidence::Certificate,
        };
        let mut c = check(
            &RegulatorConfig {
                setpoint: Vector::<1>::new(0.0),
                lambda: 0.05,
                alpha: 1.0,
                beta: 1.0,
                delta: 0.5,
                kp: Vector::<1>::new(40.0),
                ki: Vector::<1>::new(10.0),
                kd: Vector::<1>::new(4.0),
                a: Vector::<1>::new(20.0),
                b: Vector::<1>::new(40.0),
                ..RegulatorConfig::default()
            },
            &bounds,
            Gravity::Model(&Pendulum(2.0), GridSpec::COARSE),
        )
        .unwrap();
        // lambda = 0.05 breaks (20) only (as in the checker's hand-worked case)
        assert!(!c.c20.holds() && c.c21.holds() && c.c22.holds() && c.c24.holds());
        c.c23.lhs = -1.0;
        let e = DesignError::NotCertified {
            conditions: Box::new(c),
            rounds: 20,
        };
        assert_eq!(
            e.to_string(),
            "cannot certify: after 20 rounds the gains still fail (20), (23)"
        );
    }
}
