//! `ofpid`: the command line of the ofpid workspace. Each subcommand lives in its own
//! module; this file holds only the command enum and the dispatch.

mod drive;
mod gains;
mod output;
mod plot;
mod plot_csv;
mod preset;
mod sampled;
mod simulate;
mod source;
mod virtual_drive;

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
    /// Overlay CSV traces (of `simulate` or `drive`) in one figure and print their differences.
    Plot(plot_csv::PlotArgs),
    /// Print a preset's full TOML configuration, to edit and pass to `--config`.
    Preset(preset::PresetArgs),
    /// Stability conditions (20)-(24): check gains, design certified ones, Monte Carlo.
    Gains(gains::GainsArgs),
    /// Run the regulator on CiA 402 drives over SocketCAN (or `--check` a config).
    Drive(drive::DriveArgs),
    /// Emulate the CiA 402 drives on a CAN interface with the simulated arm.
    VirtualDrive(virtual_drive::VirtualDriveArgs),
}

/// For the commands that only compute and print: a closed standard output (`ofpid simulate
/// --csv - | head`) ends the process quietly, as it ends `cat`, instead of a panic in
/// `println!`. The hardware commands keep SIGPIPE ignored (Rust's default), so that a closed
/// pipe can never cut `ofpid drive` short of its stop sequence.
fn quiet_on_closed_pipe() {
    // SAFETY: restores the default disposition of one signal before any thread is started
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> std::process::ExitCode {
    let ok = |r: anyhow::Result<()>| r.map(|()| std::process::ExitCode::SUCCESS);
    let command = Cli::parse().command;
    if !matches!(command, Command::Drive(_) | Command::VirtualDrive(_)) {
        quiet_on_closed_pipe();
    }
    let result = match command {
        Command::Simulate(args) => simulate::run(&args),
        Command::Preset(args) => ok(preset::run(&args)),
        Command::Plot(args) => ok(plot_csv::run(&args)),
        Command::Gains(args) => gains::run(&args),
        Command::Drive(args) => ok(drive::run(&args)),
        Command::VirtualDrive(args) => ok(virtual_drive::run(&args)),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
