//! Regulator settings: gains, saturation, sampling period, setpoint and limits.
//!
//! [`RegulatorConfig`] is plain serde data, flat so that a TOML `[controller]` table reads
//! naturally. It is validated once ([`RegulatorConfig::validate`]) before a
//! [`crate::Regulator`] accepts it; every refusal names the field and joint.

use crate::error::ConfigError;
use crate::saturation::Saturation;
use crate::Vector;
use serde::{Deserialize, Serialize};

/// How the continuous-time controller (eqs. 11-13) is turned into a sampled one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Discretisation {
    /// Forward Euler with step `T`, as a plain digital implementation does it:
    /// `I_{k+1} = I_k + T lambda s(dq_k)`, `qc_{k+1} = qc_k + T(-A qc_k - A B q_k)`.
    /// Stable only for `a_i T < 2`.
    #[default]
    ForwardEuler,
    /// Exact discretisation of the linear filter (12) with `q` held over the sample:
    /// `qc_{k+1} = e^{-A T} qc_k - (1 - e^{-A T}) B q_k`; the integral is as in forward Euler.
    ZeroOrderHold,
}

/// Initial filter state `qc(0)`, fixed at the first measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FilterInit {
    /// `qc(0) = -B q(0)`, so that the velocity estimate `v` starts at 0 (a robot at rest).
    /// Equals the paper's `qc(0) = 0` when `q(0) = 0`.
    #[default]
    FirstMeasurement,
    /// The paper's literal `qc(0) = 0`; then `v(0) = B q(0)`.
    Zero,
}

/// Settings of an `N`-joint regulator. Matrices of the paper are diagonal and given as
/// per-joint vectors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegulatorConfig<const N: usize> {
    /// Sampling period `T` (s).
    pub sample_period: f64,
    /// Desired joint positions `q_d` (rad).
    pub setpoint: Vector<N>,
    /// Integral weight `lambda > 0` (1/s).
    pub lambda: f64,
    /// Exponent `alpha > 0` of the saturated function.
    pub alpha: f64,
    /// Saturation point `beta > delta` (rad).
    pub beta: f64,
    /// End of the linear part of `s`, `delta > 0` (rad).
    pub delta: f64,
    /// Proportional gains, diagonal of `Kp` (N m/rad).
    pub kp: Vector<N>,
    /// Integral gains, diagonal of `Ki` (N m/rad).
    pub ki: Vector<N>,
    /// Derivative gains on the filtered velocity, diagonal of `Kd` (N m s/rad).
    pub kd: Vector<N>,
    /// Filter poles, diagonal of `A` (1/s).
    pub a: Vector<N>,
    /// Filter input gains, diagonal of `B` (1/s).
    pub b: Vector<N>,
    /// Optional symmetric torque limits per joint (N m); the integral of a clamped joint is frozen.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_limit: Option<Vector<N>>,
    /// Discretisation of the filter and integral.
    #[serde(default)]
    pub discretisation: Discretisation,
    /// Initial filter state.
    #[serde(default)]
    pub filter_init: FilterInit,
}

impl<const N: usize> Default for RegulatorConfig<N> {
    /// The paper's settings with joint 1's gains on every joint and `q_d = 0`.
    fn default() -> Self {
        Self {
            sample_period: 1e-3,
            setpoint: Vector::zeros(),
            lambda: 1.0,
            alpha: 0.7,
            beta: 1.0,
            delta: 0.01,
            kp: Vector::repeat(5.0),
            ki: Vector::repeat(150.0),
            kd: Vector::repeat(20.0),
            a: Vector::repeat(50.0),
            b: Vector::repeat(50.0),
            torque_limit: None,
            discretisation: Discretisation::ForwardEuler,
            filter_init: FilterInit::FirstMeasurement,
        }
    }
}

impl RegulatorConfig<2> {
    /// The paper's example (Section IV) read with `Ki = diag(150, 15)`, `Kp = diag(5, 140)`,
    /// `q_d = [pi/4, pi/2]` rad, `T = 1 ms`. This reading settles within about 1 s.
    pub fn paper() -> Self {
        Self {
            setpoint: Vector::<2>::new(core::f64::consts::FRAC_PI_4, core::f64::consts::FRAC_PI_2),
            kp: Vector::<2>::new(5.0, 140.0),
            ki: Vector::<2>::new(150.0, 15.0),
            kd: Vector::<2>::new(20.0, 15.0),
            a: Vector::<2>::new(50.0, 80.0),
            b: Vector::<2>::new(50.0, 60.0),
            ..Self::default()
        }
    }

    /// The other reading of the OCR: `Kp = diag(150, 15)`, `Ki = diag(5, 140)`.
    pub fn paper_kp150() -> Self {
        Self {
            kp: Vector::<2>::new(150.0, 15.0),
            ki: Vector::<2>::new(5.0, 140.0),
            ..Self::paper()
        }
    }
}

fn positive(field: &'static str, v: &[f64]) -> Result<(), ConfigError> {
    for (j, &x) in v.iter().enumerate() {
        if !(x.is_finite() && x > 0.0) {
            return Err(ConfigError {
                field,
                joint: Some(j),
                value: x,
                reason: "must be finite and > 0",
            });
        }
    }
    Ok(())
}

impl<const N: usize> RegulatorConfig<N> {
    /// Checks every field; the error names the first bad field (and joint).
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.saturation()?;
        let t = self.sample_period;
        if !(t.is_finite() && t > 0.0) {
            return Err(ConfigError::scalar(
                "sample_period",
                t,
                "must be finite and > 0",
            ));
        }
        if !(self.lambda.is_finite() && self.lambda > 0.0) {
            return Err(ConfigError::scalar(
                "lambda",
                self.lambda,
                "must be finite and > 0",
            ));
        }
        for (j, &x) in self.setpoint.iter().enumerate() {
            if !x.is_finite() {
                return Err(ConfigError {
                    field: "setpoint",
                    joint: Some(j),
                    value: x,
                    reason: "must be finite",
                });
            }
        }
        positive("kp", self.kp.as_slice())?;
        positive("ki", self.ki.as_slice())?;
        positive("kd", self.kd.as_slice())?;
        positive("a", self.a.as_slice())?;
        positive("b", self.b.as_slice())?;
        if let Some(lim) = &self.torque_limit {
            positive("torque_limit", lim.as_slice())?;
        }
        if self.discretisation == Discretisation::ForwardEuler {
            for (j, &a) in self.a.iter().enumerate() {
                if a * t >= 2.0 {
                    return Err(ConfigError {
                        field: "a",
                        joint: Some(j),
                        value: a,
                        reason: "forward-Euler filter is unstable: need a * sample_period < 2",
                    });
                }
            }
        }
        Ok(())
    }

    /// The saturated function of these settings.
    pub fn saturation(&self) -> Result<Saturation, ConfigError> {
        Saturation::new(self.alpha, self.beta, self.delta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_differ_only_in_kp_ki() {
        let p = RegulatorConfig::paper();
        p.validate().unwrap();
        let q = RegulatorConfig::paper_kp150();
        q.validate().unwrap();
        assert_eq!(p.kp + p.ki, q.kp + q.ki);
        assert_eq!(p.kp + p.ki, Vector::<2>::new(155.0, 155.0));
    }

    #[test]
    fn validation_names_field_and_joint() {
        let mut c = RegulatorConfig::paper();
        c.kd[1] = -1.0;
        let e = c.validate().unwrap_err();
        assert_eq!((e.field, e.joint), ("kd", Some(1)));
        let mut c = RegulatorConfig::paper();
        c.sample_period = f64::NAN;
        assert_eq!(c.validate().unwrap_err().field, "sample_period");
        let mut c = RegulatorConfig::paper();
        c.a[0] = 3000.0; // a T = 3
        assert_eq!(c.validate().unwrap_err().field, "a");
        c.discretisation = Discretisation::ZeroOrderHold;
        c.validate().unwrap();
        let mut c = RegulatorConfig::paper();
        c.torque_limit = Some(Vector::<2>::new(10.0, 0.0));
        assert_eq!(c.validate().unwrap_err().joint, Some(1));
    }

    #[test]
    fn toml_round_trip() {
        let c = RegulatorConfig::paper();
        let text = toml::to_string(&c).unwrap();
        let back: RegulatorConfig<2> = toml::from_str(&text).unwrap();
        assert_eq!(c, back);
        assert!(text.contains("kp = [5.0, 140.0]"), "{text}");
        let bad = text.replace("lambda", "lamda");
        assert!(toml::from_str::<RegulatorConfig<2>>(&bad)
            .unwrap_err()
            .to_string()
            .contains("lamda"));
    }
}
