//! Errors of the plant crate.
//!
//! Parameter errors reuse [`ofpid_core::ConfigError`] (field, joint, value, reason), so
//! every configuration refusal in the workspace has one shape; [`SimError`] adds the section
//! it came from and the failures that can happen while integrating.

pub use ofpid_core::ConfigError;
use ofpid_core::{ApproachError, StepError};

/// A parameter error with the field, value and reason.
pub(crate) fn invalid(
    field: &'static str,
    joint: Option<usize>,
    value: f64,
    reason: &'static str,
) -> ConfigError {
    ConfigError {
        field,
        joint,
        value,
        reason,
    }
}

/// Checks that `x` is finite and `>= 0`.
pub(crate) fn non_negative(
    field: &'static str,
    joint: Option<usize>,
    x: f64,
) -> Result<(), ConfigError> {
    if x.is_finite() && x >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, joint, x, "must be finite and >= 0"))
    }
}

/// Checks that `x` is finite and `> 0`.
pub(crate) fn positive(
    field: &'static str,
    joint: Option<usize>,
    x: f64,
) -> Result<(), ConfigError> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, joint, x, "must be finite and > 0"))
    }
}

/// Checks that every entry of `v` is finite.
pub(crate) fn finite(field: &'static str, v: &[f64]) -> Result<(), ConfigError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(j) => Err(invalid(field, Some(j), v[j], "must be finite")),
        None => Ok(()),
    }
}

/// Why a simulation could not be set up or continued.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A setting of one configuration section is refused.
    #[error("[{section}] {error}")]
    Config {
        /// Configuration section: `controller`, `plant`, `sensor`, `actuator` or `simulation`.
        section: &'static str,
        /// The refused field, its value and the reason.
        error: ConfigError,
    },
    /// The regulator refused a measurement (NaN or infinite position).
    #[error("regulator: {0}")]
    Step(#[from] StepError),
    /// The move to the setpoint cannot be planned from the first measurement.
    #[error("move to the setpoint: {0}")]
    Approach(#[from] ApproachError),
    /// A torque given to the plant is NaN or infinite.
    #[error("torque of joint {joint} is not finite")]
    NonFiniteTorque {
        /// 0-based joint index.
        joint: usize,
    },
    /// A time step given to the integrator is not finite and positive (s).
    #[error("time step must be finite and > 0, got {0} s")]
    BadStep(f64),
    /// The run diverged and was stopped ([`Divergence`] says how it was detected).
    #[error("{}", diverged(*t, *joint, *value, cause))]
    Diverged {
        /// When it was detected (s): from t = 0 of the run for a
        /// [`ClosedLoop`](crate::ClosedLoop), from the start of the step for
        /// [`RobotSim::advance`](crate::RobotSim::advance).
        t: f64,
        /// The joint (0-based) that shows it.
        joint: usize,
        /// The offending value: the non-finite entry, the position error (rad), or with
        /// [`Divergence::StepLimit`] and [`Divergence::StepCollapse`] the joint's velocity
        /// (rad/s), the fastest joint's.
        value: f64,
        /// How the divergence was detected.
        cause: Divergence,
    },
    /// The interrupt flag was set (Ctrl-C, SIGTERM): the step was abandoned between two
    /// integrator steps and the state is as it was before the step.
    #[error("interrupted at t = {t} s")]
    Interrupted {
        /// Time of the abandoned step's start (s), counted as for [`SimError::Diverged`].
        t: f64,
    },
}

/// How a diverging run was detected ([`SimError::Diverged`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Divergence {
    /// A position or velocity became NaN or infinite (or the mass matrix lost positive
    /// definiteness, which gives NaN accelerations).
    NotFinite,
    /// `|q_j - q_d,j|` exceeded `[simulation] error_bound` (rad).
    ErrorBound {
        /// The bound (rad).
        bound: f64,
    },
    /// The integrator took more than `[simulation] max_steps` steps (RK4 substeps, or
    /// Dormand-Prince steps tried) in one step of the loop: the dynamics became so fast
    /// that the step size collapsed.
    StepLimit {
        /// The cap (steps per sample period).
        max_steps: u64,
    },
    /// The adaptive step size fell below `1e-12` of the sample period.
    StepCollapse {
        /// The step size (s) that was refused.
        step: f64,
    },
}

/// The sentence of [`SimError::Diverged`] (joints 1-based, as every output counts them).
fn diverged(t: f64, joint: usize, value: f64, cause: &Divergence) -> String {
    let j = joint + 1;
    match *cause {
        Divergence::NotFinite => format!(
            "the simulation diverged at t = {t:.6} s: the state of joint {j} is no longer finite ({value})"
        ),
        Divergence::ErrorBound { bound } => format!(
            "the simulation diverged at t = {t:.6} s: joint {j} is {value:.6e} rad from its setpoint, beyond [simulation] error_bound = {bound} rad"
        ),
        Divergence::StepLimit { max_steps } => format!(
            "the simulation diverged at t = {t:.6} s: the integrator needed more than [simulation] max_steps = {max_steps} steps in one sample period (joint {j} at {value:.6e} rad/s)"
        ),
        Divergence::StepCollapse { step } => format!(
            "the simulation diverged at t = {t:.6} s: the adaptive step size fell to {step:e} s (joint {j} at {value:.6e} rad/s)"
        ),
    }
}

impl SimError {
    /// Tags a parameter error with its configuration section.
    pub fn config(section: &'static str) -> impl FnOnce(ConfigError) -> SimError {
        move |error| SimError::Config { section, error }
    }

    /// The same error with its time (s) moved `t0` later: a step's error seen from the run.
    pub fn after(self, t0: f64) -> SimError {
        match self {
            SimError::Diverged {
                t,
                joint,
                value,
                cause,
            } => SimError::Diverged {
                t: t + t0,
                joint,
                value,
                cause,
            },
            SimError::Interrupted { t } => SimError::Interrupted { t: t + t0 },
            e => e,
        }
    }

    /// `true` for [`SimError::Diverged`].
    pub fn is_divergence(&self) -> bool {
        matches!(self, SimError::Diverged { .. })
    }
}
