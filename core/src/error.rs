//! Errors of the regulator: configuration, per-sample input and saved state.
//!
//! Every error names what was wrong so that a configuration file or an FMU log can point
//! the user at the field; none of them is ever a panic.

use core::fmt;

/// A configuration value that the regulator refuses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConfigError {
    /// Name of the field as it appears in the TOML configuration, e.g. `"kp"`.
    pub field: &'static str,
    /// Joint index for per-joint vectors (0-based), `None` for scalars.
    pub joint: Option<usize>,
    /// The refused value.
    pub value: f64,
    /// Why it was refused, e.g. `"must be finite and > 0"`.
    pub reason: &'static str,
}

impl ConfigError {
    pub(crate) fn scalar(field: &'static str, value: f64, reason: &'static str) -> Self {
        Self {
            field,
            joint: None,
            value,
            reason,
        }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.joint {
            Some(j) => write!(f, "{}[{}] = {}: {}", self.field, j, self.value, self.reason),
            None => write!(f, "{} = {}: {}", self.field, self.value, self.reason),
        }
    }
}

impl core::error::Error for ConfigError {}

/// A measurement the regulator refuses for one sample; the regulator state is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum StepError {
    /// The measured position of `joint` (0-based) is NaN or infinite.
    #[error("measured position of joint {joint} is not finite")]
    NonFinite {
        /// 0-based joint index.
        joint: usize,
    },
    /// The measurement is finite but so large that the torque or the next state of `joint`
    /// (0-based) would be NaN or infinite (e.g. `q = 1e308` rad); the state is unchanged.
    #[error("measured position gives a non-finite torque or state on joint {joint}")]
    NonFiniteResult {
        /// 0-based joint index.
        joint: usize,
    },
}

/// A saved regulator state that cannot be restored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum StateError {
    /// The byte buffer is shorter than [`crate::RegulatorState::BYTES`].
    #[error("state buffer too short: need {need} bytes, got {got}")]
    TooShort {
        /// Bytes required.
        need: usize,
        /// Bytes given.
        got: usize,
    },
    /// The buffer does not start with the state magic `OFPS`.
    #[error("not an ofpid regulator state (bad magic)")]
    BadMagic,
    /// The state was written by an incompatible format version.
    #[error("unsupported state format version {0}")]
    Version(u16),
    /// The state is for another number of joints.
    #[error("state is for {found} joints, regulator has {expected}")]
    Joints {
        /// Joints of this regulator.
        expected: usize,
        /// Joints recorded in the state.
        found: usize,
    },
    /// A state value is NaN or infinite.
    #[error("state contains a non-finite value")]
    NonFinite,
}
