//! `ofpid drive`: the regulator on CiA 402 drives over SocketCAN (ofpid-can), or `--check`
//! of a config without a bus. Wiring only: the loop, safety and telemetry live in ofpid-can.

use std::path::PathBuf;

use anyhow::{anyhow, bail, Context};
use clap::Args;
use ofpid_can::driver::{self, Driver, DriverSettings, Outcome};
use ofpid_can::telemetry::{spawn_writer, TelemetryOptions};
use ofpid_can::transport::SocketTransport;
use ofpid_can::Cia402Drive;
use ofpid_core::Regulator;

use crate::config::Config;

/// Arguments of `ofpid drive`.
#[derive(Debug, Args)]
pub struct DriveArgs {
    /// CAN interface (default: `iface` in the `[can]` section).
    #[arg(long, value_name = "IFACE")]
    pub iface: Option<String>,
    /// Configuration file with a `[can]` section (see examples/arm2-cia402.toml).
    #[arg(long, value_name = "FILE.toml")]
    pub config: PathBuf,
    /// Running time from t = 0 (s) (until Ctrl-C without it).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// CSV of t,q1,q2,tau1,tau2 per cycle.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// candump-format log of every frame sent and received.
    #[arg(long, value_name = "FILE.log")]
    pub log: Option<PathBuf>,
    /// Wait for each cycle's feedback (generous timeout, watchdog still armed) instead of
    /// real-time deadlines: for tests against `ofpid virtual-drive`.
    #[arg(long)]
    pub lockstep: bool,
    /// Validate the configuration and print the bus layout, without a bus.
    #[arg(long)]
    pub check: bool,
}

/// Runs `ofpid drive`.
pub fn run(args: &DriveArgs) -> anyhow::Result<()> {
    let path = args.config.display();
    let cfg = Config::load(&args.config)?;
    let can = cfg
        .can
        .as_ref()
        .ok_or_else(|| anyhow!("{path}: [can] section missing: `ofpid drive` needs the drives"))?;
    let period = cfg.controller.sample_period;
    let joints = can.resolve(2, period).map_err(|e| anyhow!("{path}: {e}"))?;
    let settings = DriverSettings::new(can, period, args.lockstep, args.duration)
        .map_err(|e| anyhow!("{e}"))?;
    let regulator =
        Regulator::new(cfg.controller).map_err(|e| anyhow!("{path}: [controller] {e}"))?;
    // hardware is never driven without a per-joint torque limit (checked by --check too)
    driver::check_torque_limit(cfg.controller.torque_limit.as_ref(), &joints)
        .map_err(|e| anyhow!("{path}: {e}"))?;
    if args.check {
        println!(
            "{path}: OK: {} drives, SYNC 0x{:03X} every {} s",
            joints.len(),
            can.sync_id,
            period
        );
        for (j, s) in joints.iter().enumerate() {
            println!(
                "  joint {}: node {}, RPDO 0x{:03X}, TPDO 0x{:03X}, {:.1} counts/rad, {} N m per mille",
                j + 1,
                s.node_id,
                s.rpdo_id,
                s.tpdo_id,
                s.scaling.counts_per_rad,
                s.scaling.nm_per_permille
            );
        }
        return Ok(());
    }
    let Some(iface) = args.iface.clone().or_else(|| can.iface.clone()) else {
        bail!("no CAN interface: give --iface or [can] iface");
    };
    let stop =
        ofpid_can::rt::install_stop_signals().context("cannot install SIGINT/SIGTERM handlers")?;
    let drives = Cia402Drive::for_joints::<2>(&joints).map_err(|e| anyhow!("{path}: {e}"))?;
    let transport = SocketTransport::open(&iface, &driver::receive_ids(&drives))?;
    let opts = TelemetryOptions {
        iface: iface.clone(),
        log: args.log.clone(),
        csv: args.csv.clone(),
        period,
        print_events: true,
    };
    let (telemetry, writer) = spawn_writer::<2>(opts, 1 << 16)?;
    let d = Driver::new(transport, drives, regulator, settings, telemetry)
        .map_err(|e| anyhow!("{path}: {e}"))?;
    let control = driver::spawn(d, can.realtime.clone(), stop)?;
    let (outcome, _warnings, d) = control
        .join()
        .map_err(|_| anyhow!("the control thread panicked"))?;
    drop(d); // closes the telemetry channel
    let summary = writer
        .join()
        .map_err(|_| anyhow!("the telemetry thread panicked"))??;
    eprintln!("{summary}");
    match outcome {
        Outcome::Completed | Outcome::Stopped => Ok(()),
        Outcome::Watchdog { joint } => bail!(
            "stopped by the watchdog: joint {} feedback missing",
            joint + 1
        ),
        Outcome::Fault { joint } => bail!("stopped: joint {} drive in fault", joint + 1),
        Outcome::Dropped { joint } => {
            bail!("stopped: joint {} drive left operation enabled", joint + 1)
        }
        Outcome::HeartbeatLost { joint } => bail!("stopped: joint {} heartbeat lost", joint + 1),
        Outcome::BadFeedback { joint } => {
            bail!("stopped: joint {} measured position not finite", joint + 1)
        }
        Outcome::StartupTimeout { joint } => {
            bail!("joint {} drive did not become operation enabled", joint + 1)
        }
        Outcome::Io(e) => bail!("CAN socket error on {iface}: {e}"),
    }
}
