//! `ofpid preset NAME`: the built-in configurations, printed as full TOML.

use crate::config::Config;
use clap::{Args, ValueEnum};
use ofpid_core::RegulatorConfig;
use ofpid_plant::{ArmParams, SensorConfig};

/// Built-in configurations of the paper's example.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
pub enum Preset {
    /// Section IV read with Ki = diag(150, 15), Kp = diag(5, 140); settles within about 1 s.
    #[default]
    Paper,
    /// The other reading of the OCR: Kp = diag(150, 15), Ki = diag(5, 140).
    PaperKp150,
}

impl Preset {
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

/// Arguments of `ofpid preset`.
#[derive(Debug, Args)]
pub struct PresetArgs {
    /// Preset to print.
    #[arg(value_enum)]
    pub name: Preset,
}

/// Prints the preset's TOML on stdout.
pub fn run(args: &PresetArgs) -> anyhow::Result<()> {
    let name = args
        .name
        .to_possible_value()
        .map(|v| v.get_name().to_string())
        .unwrap_or_default();
    println!("# ofpid preset {name}: edit and pass with `ofpid simulate --config FILE.toml`.");
    println!("# `ofpid simulate` runs a noise-free case and, if [sensor] noise > 0, a noisy one.");
    println!("{}", args.name.config().to_toml().trim_end());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_round_trip_through_toml() {
        for p in [Preset::Paper, Preset::PaperKp150] {
            let c = p.config();
            assert_eq!(Config::parse(&c.to_toml()).unwrap(), c);
        }
        assert_eq!(Preset::PaperKp150.config().controller.kp[0], 150.0);
    }
}
