//! The configuration file as written: one TOML file for `ofpid simulate`, `drive`,
//! `virtual-drive` and `gains`.
//!
//! ```toml
//! [controller]   # ofpid_core::RegulatorConfig<2>, flat; default = preset paper
//! [plant]        # ofpid_plant::ArmParams, every field optional (Table I)
//! [sensor]       # ofpid_plant::SensorConfig
//! [actuator]     # ofpid_plant::ActuatorConfig<2>
//! [simulation]   # ofpid_plant::SimSettings<2>
//! [can]          # ofpid_can::CanConfig: the drives (`ofpid drive`, `ofpid virtual-drive`)
//! ```
//!
//! A missing section takes its default. This stage only parses: values are checked, and
//! the bus models derived, by [`crate::Setup::new`]. A [`Config`] is never rewritten with
//! derived values, so [`Config::to_toml`] gives back what the user wrote.

use std::path::Path;

use ofpid_core::RegulatorConfig;
use ofpid_plant::{ActuatorConfig, ArmParams, SensorConfig, SimSettings};
use serde::{Deserialize, Serialize};

use crate::error::{SetupError, TomlError};

/// The whole configuration file, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Regulator gains, saturation, sampling period `T` (s) and setpoint `q_d` (rad).
    #[serde(default = "RegulatorConfig::paper")]
    pub controller: RegulatorConfig<2>,
    /// The two-link arm's parameters.
    #[serde(default)]
    pub plant: ArmParams,
    /// Position sensor: noise amplitude (rad) of the noisy case, seed, encoder.
    #[serde(default)]
    pub sensor: SensorConfig,
    /// Torque actuator: quantisation, limit (N m), delay. With `[can]` the bus defines it.
    #[serde(default)]
    pub actuator: ActuatorConfig<2>,
    /// Duration (s), initial state (rad, rad/s), integration substep (s).
    #[serde(default)]
    pub simulation: SimSettings<2>,
    /// CAN drives (`ofpid drive`, `ofpid virtual-drive`); with it, the simulation models the
    /// bus's encoder counts, per-mille torques and one sample of delay.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub can: Option<ofpid_can::CanConfig>,
}

impl Config {
    /// Reads and parses a configuration file; errors name the file.
    pub fn load(path: &Path) -> Result<Self, SetupError> {
        let text = std::fs::read_to_string(path).map_err(|source| SetupError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text).map_err(|e| e.in_file(path))
    }

    /// Parses TOML text (no validation: see [`crate::Setup::new`]); the error names the
    /// section, the field and the line.
    pub fn parse(text: &str) -> Result<Self, SetupError> {
        toml::from_str(text).map_err(|e| SetupError::Toml(TomlError::locate(text, &e)))
    }

    /// The configuration as TOML text (it parses back to the same value).
    pub fn to_toml(&self) -> String {
        // every field is a number, a bool, a string or an array of them
        toml::to_string(self).expect("a Config always serialises to TOML")
    }
}
