//! The one TOML file that drives `ofpid simulate` (and later `drive`, `virtual-drive`,
//! `gains`): wiring of library sections only.
//!
//! ```toml
//! [controller]   # ofpid_core::RegulatorConfig<2>, flat; required fields, default = preset paper
//! [plant]        # ofpid_plant::ArmParams, every field optional (Table I)
//! [sensor]       # ofpid_plant::SensorConfig
//! [actuator]     # ofpid_plant::ActuatorConfig<2>
//! [simulation]   # ofpid_plant::SimSettings<2>
//! ```
//!
//! A missing section takes its default. Every error names the file, the field and the reason.

use anyhow::{anyhow, Context};
use ofpid_core::RegulatorConfig;
use ofpid_plant::{ActuatorConfig, ArmParams, SensorConfig, SimError, SimSettings};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The whole configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Regulator gains, saturation, sampling period and setpoint.
    #[serde(default = "RegulatorConfig::paper")]
    pub controller: RegulatorConfig<2>,
    /// The two-link arm's parameters.
    #[serde(default)]
    pub plant: ArmParams,
    /// Position sensor: noise amplitude of the noisy case, seed, encoder.
    #[serde(default)]
    pub sensor: SensorConfig,
    /// Torque actuator: quantisation, limit, delay.
    #[serde(default)]
    pub actuator: ActuatorConfig<2>,
    /// Duration, initial state, integration substep.
    #[serde(default)]
    pub simulation: SimSettings<2>,
    /// CAN drives (`ofpid drive`, `ofpid virtual-drive`); with it, `[sensor]`'s encoder and
    /// `[actuator]` are the bus's (see [`Config::parse`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub can: Option<ofpid_can::CanConfig>,
}

impl Config {
    /// Reads, parses and validates a configuration file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        Self::parse(&text).map_err(|e| anyhow!("{}: {e}", path.display()))
    }

    /// Parses and validates TOML text; the error names the field and the reason.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut cfg: Self = toml::from_str(text).map_err(|e| describe_toml_error(text, &e))?;
        cfg.validate().map_err(|e| e.to_string())?;
        // A [can] bus quantises positions to encoder counts and torques to per mille of rated
        // torque, with one sample of delay: simulate exactly that.
        if let Some(can) = &cfg.can {
            let (sensor, actuator) = ofpid_can::sim::bus_models(
                can,
                cfg.controller.sample_period,
                &cfg.sensor,
                &cfg.actuator,
            )
            .map_err(|e| e.to_string())?;
            (cfg.sensor, cfg.actuator) = (sensor, actuator);
        }
        Ok(cfg)
    }

    /// Checks every section; the error names section and field.
    pub fn validate(&self) -> Result<(), SimError> {
        self.controller
            .validate()
            .map_err(SimError::config("controller"))?;
        self.plant.validate().map_err(SimError::config("plant"))?;
        self.sensor.validate().map_err(SimError::config("sensor"))?;
        self.actuator
            .validate()
            .map_err(SimError::config("actuator"))?;
        self.simulation
            .validate()
            .map_err(SimError::config("simulation"))
    }

    /// The configuration as TOML text (it parses back to the same value).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a Config always serialises to TOML")
    }
}

/// A TOML/serde error as `[section] field: reason (line L)`, found from the error's span.
fn describe_toml_error(text: &str, e: &toml::de::Error) -> String {
    let reason = e.message().trim();
    let Some(span) = e.span() else {
        return reason.to_string();
    };
    let line_no = text[..span.start.min(text.len())].matches('\n').count() + 1;
    let section = text[..span.start.min(text.len())]
        .lines()
        .rev()
        .find_map(|l| {
            let l = l.trim();
            l.strip_prefix('[')
                .and_then(|l| l.strip_suffix(']'))
                .map(str::trim)
        })
        .unwrap_or("top level");
    let line = text.lines().nth(line_no - 1).unwrap_or("").trim();
    let key = line
        .split_once('=')
        .map(|(k, _)| k.trim())
        .filter(|k| !k.is_empty() && !k.starts_with('['));
    match key {
        Some(k) if !reason.contains(&format!("`{k}`")) => {
            format!("[{section}] {k}: {reason} (line {line_no})")
        }
        _ => format!("[{section}] {reason} (line {line_no})"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_is_the_paper_preset() {
        let c = Config::parse("").unwrap();
        assert_eq!(c.controller, RegulatorConfig::paper());
        assert_eq!(c.plant, ArmParams::paper());
    }

    #[test]
    fn round_trip() {
        let c = Config {
            sensor: SensorConfig {
                noise: 0.01,
                ..Default::default()
            },
            ..Config::parse("").unwrap()
        };
        assert_eq!(Config::parse(&c.to_toml()).unwrap(), c);
    }

    #[test]
    fn errors_name_section_field_and_reason() {
        let base = Config::parse("").unwrap().to_toml();
        let cases = [
            (
                base.replace("theta3 = 0.102", "theta3 = \"heavy\""),
                "[plant] theta3",
                "invalid type",
            ),
            (
                base.replace("theta3 = 0.102", "theta3 = -0.102"),
                "[plant] theta3",
                "must be finite and > 0",
            ),
            (
                base.replace("theta3 = 0.102", "theta33 = 0.102"),
                "theta33",
                "unknown field",
            ),
            (
                base.replace("lambda = 1.0", "lambda = 0.0"),
                "[controller] lambda",
                "> 0",
            ),
            (
                base.replace("kd = [20.0, 15.0]", "kd = [20.0]"),
                "[controller] kd",
                "",
            ),
            (
                base.replace("duration = 10.0", "duration = -1.0"),
                "[simulation] duration",
                "> 0",
            ),
            (
                format!("{base}\n[sensors]\nnoise = 1.0\n"),
                "sensors",
                "unknown field",
            ),
        ];
        for (text, field, reason) in cases {
            let e = Config::parse(&text).unwrap_err();
            assert!(
                e.contains(field) && e.contains(reason),
                "want {field:?} / {reason:?} in: {e}"
            );
        }
    }
}
