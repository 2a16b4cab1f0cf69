//! `ofpid`: the command line of the ofpid workspace. Each subcommand lives in its own
//! module; this file holds only the command enum and the dispatch.

mod config;
mod plot;
mod preset;
mod simulate;

use clap::{Parser, Subcommand};

/// Output-feedback PID regulator for robot manipulators (Su, Müller, Zheng, ICRA 2007).
#[derive(Debug, Parser)]
#[command(name = "ofpid", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Simulate the closed loop (default: the paper's example, with and without noise).
    Simulate(simulate::SimulateArgs),
    /// Print a preset's full TOML configuration, to edit and pass to `--config`.
    Preset(preset::PresetArgs),
}

fn main() -> std::process::ExitCode {
    let result = match Cli::parse().command {
        Command::Simulate(args) => simulate::run(&args),
        Command::Preset(args) => preset::run(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
