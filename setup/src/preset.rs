//! The built-in configurations: the paper's Section IV example under both readings of its
//! gains (the scan of the paper lost which of `Kp`, `Ki` is `diag(150, 15)`).

use ofpid_core::RegulatorConfig;
use ofpid_plant::{ArmParams, SensorConfig};

use crate::config::Config;

/// A built-in configuration of the paper's example.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Preset {
    /// Section IV read with Ki = diag(150, 15), Kp = diag(5, 140); settles within about 1 s.
    #[default]
    Paper,
    /// The other reading: Kp = diag(150, 15), Ki = diag(5, 140).
    PaperKp150,
}

impl Preset {
    /// Every preset, in the order `ofpid preset --help` lists them.
    pub const ALL: [Preset; 2] = [Preset::Paper, Preset::PaperKp150];

    /// The name on the command line (`paper`, `paper-kp150`).
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::PaperKp150 => "paper-kp150",
        }
    }

    /// The full configuration: Table I arm with Coulomb friction, q_d = [pi/4, pi/2] rad,
    /// 10 s from rest at q = 0, and 0.01 rad noise amplitude for the paper's noisy case.
    pub fn config(self) -> Config {
        let controller = match self {
            Preset::Paper => RegulatorConfig::paper(),
            Preset::PaperKp150 => RegulatorConfig::paper_kp150(),
        };
        Config {
            controller,
            plant: ArmParams::paper(),
            sensor: SensorConfig {
                noise: 0.01,
                ..Default::default()
            },
            actuator: Default::default(),
            simulation: Default::default(),
            can: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_round_trip_through_toml() {
        for p in Preset::ALL {
            let c = p.config();
            assert_eq!(Config::parse(&c.to_toml()).unwrap(), c);
        }
        assert_eq!(Preset::PaperKp150.config().controller.kp[0], 150.0);
    }
}
