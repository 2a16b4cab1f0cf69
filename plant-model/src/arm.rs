//! The paper's two-link planar arm (Section IV, Table I) as a [`Plant<2>`].
//!
//! ```text
//! M = [ t1 + 2 t2 cos q2    t3 + t2 cos q2 ]      G = [ t4 sin q1 + t5 sin(q1 + q2) ]
//!     [ t3 + t2 cos q2      t3             ]          [ t5 sin(q1 + q2)             ]
//! D = diag(t6, t7)          f_c = [ t8(sgn q1') sgn q1',  t9 sgn q2' ]
//! ```
//!
//! `q = 0` is the arm hanging straight down (`U = -t4 cos q1 - t5 cos(q1 + q2)`). The
//! paper prints a Coriolis matrix that is not the Christoffel one; this crate returns the
//! Christoffel form (so `M' - 2C` is skew-symmetric), whose product `C q'` is identical.

use crate::error::{invalid, non_negative, positive};
use crate::plant::{Coulomb, Plant, TrigDegrees};
use crate::{Matrix, Vector};
use ofpid_core::ConfigError;
use serde::{Deserialize, Serialize};

/// Parameters of the two-link arm; the defaults are the paper's Table I.
///
/// In TOML (`[plant]`) every field is optional and defaults to Table I.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArmParams {
    /// Inertia `t1` (kg m^2), Table I: 2.351.
    pub theta1: f64,
    /// Coupling inertia `t2` (kg m^2), Table I: 0.084.
    pub theta2: f64,
    /// Link-2 inertia `t3` (kg m^2), Table I: 0.102.
    pub theta3: f64,
    /// Gravity coefficient of joint 1 `t4` (N m), Table I: 38.465.
    pub theta4: f64,
    /// Gravity coefficient of link 2 `t5` (N m), Table I: 1.825.
    pub theta5: f64,
    /// Viscous friction of joint 1 `t6` (N m s), Table I: 2.288.
    pub theta6: f64,
    /// Viscous friction of joint 2 `t7` (N m s), Table I: 0.175.
    pub theta7: f64,
    /// Coulomb level of joint 1 while `q1' > 0` (N m), Table I: 7.170.
    pub theta8_positive: f64,
    /// Coulomb level of joint 1 while `q1' < 0` (N m), Table I: 8.049.
    pub theta8_negative: f64,
    /// Coulomb level of joint 2, both directions (N m), Table I: 1.734.
    pub theta9: f64,
    /// Whether the Coulomb friction (`theta8_*`, `theta9`) is simulated at all.
    pub coulomb: bool,
}

impl Default for ArmParams {
    fn default() -> Self {
        Self::paper()
    }
}

impl ArmParams {
    /// Table I of the paper, with Coulomb friction on.
    pub const fn paper() -> Self {
        Self {
            theta1: 2.351,
            theta2: 0.084,
            theta3: 0.102,
            theta4: 38.465,
            theta5: 1.825,
            theta6: 2.288,
            theta7: 0.175,
            theta8_positive: 7.170,
            theta8_negative: 8.049,
            theta9: 1.734,
            coulomb: true,
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("theta1", None, self.theta1)?;
        if !self.theta2.is_finite() {
            return Err(invalid("theta2", None, self.theta2, "must be finite"));
        }
        positive("theta3", None, self.theta3)?;
        // det M = t3 (t1 - t3) - t2^2 cos^2 q2 must stay > 0 for every q2.
        if self.theta3 * (self.theta1 - self.theta3) <= self.theta2 * self.theta2 {
            return Err(invalid(
                "theta2",
                None,
                self.theta2,
                "mass matrix not positive definite: need theta3 (theta1 - theta3) > theta2^2",
            ));
        }
        for (field, x) in [("theta4", self.theta4), ("theta5", self.theta5)] {
            if !x.is_finite() {
                return Err(invalid(field, None, x, "must be finite"));
            }
        }
        non_negative("theta6", None, self.theta6)?;
        non_negative("theta7", None, self.theta7)?;
        non_negative("theta8_positive", None, self.theta8_positive)?;
        non_negative("theta8_negative", None, self.theta8_negative)?;
        non_negative("theta9", None, self.theta9)?;
        Ok(())
    }
}

/// The two-link planar arm of the paper's example, built from validated [`ArmParams`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoLinkArm {
    p: ArmParams,
}

impl Default for TwoLinkArm {
    fn default() -> Self {
        Self::paper()
    }
}

impl TwoLinkArm {
    /// An arm with the given parameters, validated first.
    pub fn new(params: ArmParams) -> Result<Self, ConfigError> {
        params.validate()?;
        Ok(Self { p: params })
    }

    /// The arm of Table I, with Coulomb friction.
    pub fn paper() -> Self {
        Self {
            p: ArmParams::paper(),
        }
    }

    /// The parameters in use.
    pub fn params(&self) -> &ArmParams {
        &self.p
    }
}

impl Plant<2> for TwoLinkArm {
    fn mass_matrix(&self, q: &Vector<2>) -> Matrix<2> {
        let p = &self.p;
        let c2 = q[1].cos();
        let m12 = p.theta3 + p.theta2 * c2;
        Matrix::<2>::new(p.theta1 + 2.0 * p.theta2 * c2, m12, m12, p.theta3)
    }

    fn coriolis_matrix(&self, q: &Vector<2>, dq: &Vector<2>) -> Matrix<2> {
        let h = -self.p.theta2 * q[1].sin();
        Matrix::<2>::new(h * dq[1], h * (dq[0] + dq[1]), -h * dq[0], 0.0)
    }

    fn coriolis_torque(&self, q: &Vector<2>, dq: &Vector<2>) -> Vector<2> {
        let ts = self.p.theta2 * q[1].sin();
        Vector::<2>::new(-ts * (2.0 * dq[0] + dq[1]) * dq[1], ts * dq[0] * dq[0])
    }

    fn mass_and_bias(&self, q: &Vector<2>, dq: &Vector<2>) -> (Matrix<2>, Vector<2>) {
        let p = &self.p;
        let (s2, c2) = q[1].sin_cos();
        let m12 = p.theta3 + p.theta2 * c2;
        let m = Matrix::<2>::new(p.theta1 + 2.0 * p.theta2 * c2, m12, m12, p.theta3);
        let ts = p.theta2 * s2;
        let g2 = p.theta5 * (q[0] + q[1]).sin();
        let bias = Vector::<2>::new(
            -ts * (2.0 * dq[0] + dq[1]) * dq[1] + p.theta6 * dq[0] + p.theta4 * q[0].sin() + g2,
            ts * dq[0] * dq[0] + p.theta7 * dq[1] + g2,
        );
        (m, bias)
    }

    fn gravity(&self, q: &Vector<2>) -> Vector<2> {
        let g2 = self.p.theta5 * (q[0] + q[1]).sin();
        Vector::<2>::new(self.p.theta4 * q[0].sin() + g2, g2)
    }

    fn potential_energy(&self, q: &Vector<2>) -> f64 {
        -self.p.theta4 * q[0].cos() - self.p.theta5 * (q[0] + q[1]).cos()
    }

    fn viscous_friction(&self) -> Vector<2> {
        Vector::<2>::new(self.p.theta6, self.p.theta7)
    }

    /// `M` and `C` depend on `q2` only, through `cos q2` and `sin q2`; `U` is
    /// `-theta4 cos q1 - theta5 cos(q1 + q2)`, of degree 1 in each angle.
    fn trig_degrees(&self) -> Option<TrigDegrees<2>> {
        Some(TrigDegrees {
            mass: [0, 1],
            potential: [1, 1],
        })
    }

    fn coulomb_friction(&self) -> Coulomb<2> {
        if self.p.coulomb {
            Coulomb {
                positive: Vector::<2>::new(self.p.theta8_positive, self.p.theta9),
                negative: Vector::<2>::new(self.p.theta8_negative, self.p.theta9),
            }
        } else {
            Coulomb::zero()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_one_defaults() {
        let p = ArmParams::default();
        assert_eq!(
            (p.theta8_positive, p.theta8_negative, p.theta9),
            (7.170, 8.049, 1.734)
        );
        assert!(p.coulomb);
        p.validate().unwrap();
    }

    #[test]
    fn validation_names_the_field() {
        let mut p = ArmParams::paper();
        p.theta6 = -1.0;
        assert_eq!(p.validate().unwrap_err().field, "theta6");
        let mut p = ArmParams::paper();
        p.theta2 = 1.0; // t3 (t1 - t3) = 0.227 < 1
        let e = TwoLinkArm::new(p).unwrap_err();
        assert_eq!(e.field, "theta2");
        assert!(e.to_string().contains("positive definite"), "{e}");
        let mut p = ArmParams::paper();
        p.theta4 = f64::NAN;
        assert_eq!(p.validate().unwrap_err().field, "theta4");
    }

    #[test]
    fn christoffel_form_matches_the_papers_c_qdot_and_is_skew() {
        let arm = TwoLinkArm::paper();
        let p = arm.params();
        let q = Vector::<2>::new(0.3, -1.1);
        let dq = Vector::<2>::new(0.7, -2.3);
        let s2 = q[1].sin();
        // The paper's C (not Christoffel) times q'.
        let c_paper = Matrix::<2>::new(
            -2.0 * p.theta2 * s2 * dq[1],
            -p.theta2 * s2 * dq[1],
            p.theta2 * s2 * dq[0],
            0.0,
        );
        let want = c_paper * dq;
        assert!((arm.coriolis_matrix(&q, &dq) * dq - want).norm() < 1e-14);
        assert!((arm.coriolis_torque(&q, &dq) - want).norm() < 1e-14);
        // M' - 2C skew-symmetric, with M' = dM/dq2 * q2'.
        let m_dot =
            Matrix::<2>::new(-2.0 * p.theta2 * s2, -p.theta2 * s2, -p.theta2 * s2, 0.0) * dq[1];
        let n = m_dot - 2.0 * arm.coriolis_matrix(&q, &dq);
        assert!((n + n.transpose()).norm() < 1e-14);
    }

    #[test]
    fn mass_and_bias_equals_its_parts() {
        let arm = TwoLinkArm::paper();
        let (q, dq) = (Vector::<2>::new(0.3, -1.1), Vector::<2>::new(0.7, -2.3));
        let (m, bias) = arm.mass_and_bias(&q, &dq);
        let parts = arm.coriolis_torque(&q, &dq)
            + arm.viscous_friction().component_mul(&dq)
            + arm.gravity(&q);
        assert!((m - arm.mass_matrix(&q)).norm() < 1e-15);
        assert!((bias - parts).norm() < 1e-13, "{bias:?} vs {parts:?}");
    }

    #[test]
    fn gravity_is_the_gradient_of_the_potential() {
        let arm = TwoLinkArm::paper();
        let q = Vector::<2>::new(0.9, 0.4);
        let h = 1e-6;
        for i in 0..2 {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let num = (arm.potential_energy(&qp) - arm.potential_energy(&qm)) / (2.0 * h);
            assert!((num - arm.gravity(&q)[i]).abs() < 1e-7);
        }
    }

    #[test]
    fn coulomb_switch() {
        let mut p = ArmParams::paper();
        let c = TwoLinkArm::new(p).unwrap().coulomb_friction();
        assert_eq!(c.positive, Vector::<2>::new(7.170, 1.734));
        assert_eq!(c.negative, Vector::<2>::new(8.049, 1.734));
        p.coulomb = false;
        assert_eq!(
            TwoLinkArm::new(p).unwrap().coulomb_friction(),
            Coulomb::zero()
        );
    }

    #[test]
    fn toml_partial_section_keeps_table_one() {
        let p: ArmParams = toml::from_str("theta6 = 3.0\ncoulomb = false").unwrap();
        assert_eq!(
            p,
            ArmParams {
                theta6: 3.0,
                coulomb: false,
                ..ArmParams::paper()
            }
        );
        let e = toml::from_str::<ArmParams>("theta10 = 1.0")
            .unwrap_err()
            .to_string();
        assert!(e.contains("theta10"), "{e}");
    }
}
