//! The bus seen from outside: foreign traffic from can-utils' `cangen` at full rate does not
//! change the trajectory (kernel filters keep it out of the loop), and `candump` as an
//! independent observer sees one SYNC and one torque RPDO per joint per cycle.
#![cfg(feature = "vcan_tests")]

mod common;

use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use common::*;
use ofpid_can::driver::Outcome;
use ofpid_can::virtual_drive::FaultPlan;
use socketcan::{CanSocket, EmbeddedFrame, Socket};

/// Counts the frames on `iface` that are not ofpid's (no kernel filter) until `stop`.
fn count_frames(
    iface: &str,
    stop: Arc<AtomicBool>,
    n: Arc<AtomicU64>,
) -> std::thread::JoinHandle<()> {
    let s = CanSocket::open(iface).unwrap();
    s.set_read_timeout(std::time::Duration::from_millis(50))
        .unwrap();
    std::thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            if let Ok(f) = s.read_frame() {
                let ours = matches!(f.id(), socketcan::Id::Standard(id) if OURS.contains(&(id.as_raw() as u32)))
                    && !f.is_remote_frame();
                if !ours {
                    n.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    })
}

const OURS: [u32; 15] = [
    0x000, 0x080, 0x181, 0x182, 0x201, 0x202, 0x081, 0x082, 0x701,
    0x702, // NMT, SYNC, PDO, EMCY, heartbeat
    0x601, 0x602, 0x581, 0x582, 0x77F, // the boot's SDO, the master's heartbeat
];

#[test]
fn foreign_frames_at_full_rate_do_not_change_the_trajectory() {
    let iface = "vcan0";
    require_can(iface);
    let mut config = example_config();
    // one CPU shared with five full-rate generators: give lock-step all the time it wants
    can_mut(&mut config).lockstep_timeout = 5.0;
    let setup = resolve(config);
    let dir = scratch("foreign");
    // Foreign traffic (random standard IDs are not used: on a real bus a frame with a
    // configured COB-ID *is* that object):
    let streams: [&[&str]; 5] = [
        &["-e"],              // extended frames, random 29-bit IDs, lengths and data
        &["-e", "-I", "80"],  // extended frame whose ID equals SYNC's
        &["-R", "-I", "181"], // remote frames on joint 1's TPDO COB-ID
        &["-f", "-I", "182"], // CAN FD frames on joint 2's TPDO COB-ID
        &["-I", "7E5"],       // a standard ID nobody here uses (LSS)
    ];
    let generators: Vec<Proc> = streams
        .iter()
        .map(|args| {
            Proc::spawn(
                Command::new("cangen")
                    .args([iface, "-g", "0", "-i"])
                    .args(*args)
                    .stdout(Stdio::null()),
            )
        })
        .collect();
    let (stop, seen) = (
        Arc::new(AtomicBool::new(false)),
        Arc::new(AtomicU64::new(0)),
    );
    let counter = count_frames(iface, stop.clone(), seen.clone());
    // The flood first: the counting socket is an observer that can drop frames when the host
    // is loaded, so the foreign traffic is established before the run, not inferred from a
    // count taken during it. A one-second lock-step run of two joints logs about 5000 frames
    // (SYNC, RPDOs, TPDOs, heartbeats, the boot); wait for more foreign ones than that
    // (bounded: cangen makes thousands a second even on a loaded guest).
    const FLOOD: u64 = 12_000;
    let waited = std::time::Instant::now();
    while seen.load(Ordering::Relaxed) < FLOOD && waited.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let before = seen.load(Ordering::Relaxed);
    assert!(
        before >= FLOOD,
        "the generators made only {before} frames before the run: is cangen running?"
    );
    let vd = Virtual::start(&setup, iface, FaultPlan::default(), false);
    let run = drive(&setup, iface, true, Some(1.0), &dir);
    vd.finish();
    stop.store(true, Ordering::Relaxed);
    counter.join().unwrap();
    for g in generators {
        g.terminate();
    }
    assert_eq!(run.outcome, Outcome::Completed);
    let foreign = seen.load(Ordering::Relaxed);
    let during = foreign - before;
    let log = read_log(&run.log);
    eprintln!("{foreign} foreign frames seen by an unfiltered socket ({during} during the run; a lower bound, it may drop under load), {} frames in the driver's log", log.len());
    assert!(
        foreign > log.len() as u64,
        "the generators did not outnumber the driver's own traffic: {foreign} foreign frames"
    );
    // the generators kept going while the driver ran
    assert!(during > 0, "no foreign frame was seen during the run");
    // nothing foreign reached the driver
    assert!(
        log.iter().all(|(_, _, id, _)| OURS.contains(id)),
        "foreign frame in the driver's log"
    );
    // and the trajectory is the simulation's
    assert_reproduces_simulation(&setup, &run.csv, 1.0);
}

#[test]
fn candump_sees_one_sync_and_one_torque_frame_per_joint_per_cycle() {
    let iface = "vcan1";
    require_can(iface);
    let setup = example();
    let dir = scratch("candump");
    let capture = dir.join("candump.log");
    let observer = Proc::spawn(
        // Lock-step runs faster than real time and candump writes to a slow guest file
        // system: a 32 MiB receive buffer (SO_RCVBUFFORCE as root) holds the whole run, so
        // the observer never drops frames.
        Command::new("candump")
            .args(["-L", "-r", "33554432", iface])
            .stdout(std::fs::File::create(&capture).unwrap()),
    );
    // candump opens its socket asynchronously: wait until it sees a probe frame
    let probe = CanSocket::open(iface).unwrap();
    let probe_frame =
        socketcan::CanFrame::new(socketcan::StandardId::new(0x7E4).unwrap(), &[0xAA]).unwrap();
    while !std::fs::read_to_string(&capture)
        .unwrap()
        .contains("7E4#AA")
    {
        probe.write_frame(&probe_frame).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let vd = Virtual::start(&setup, iface, FaultPlan::default(), false);
    let run = drive(&setup, iface, true, Some(1.0), &dir);
    vd.finish();
    std::thread::sleep(std::time::Duration::from_millis(100));
    observer.terminate();
    assert_eq!(run.outcome, Outcome::Completed);

    let seen = read_log(&capture);
    let mut cycles: Vec<Vec<u32>> = Vec::new();
    for (_, _, id, _) in &seen {
        if *id == 0x080 {
            cycles.push(Vec::new());
        } else if let Some(c) = cycles.last_mut() {
            c.push(*id);
        }
    }
    let driver_syncs = read_log(&run.log)
        .iter()
        .filter(|(_, _, id, _)| *id == 0x080)
        .count();
    assert_eq!(
        cycles.len(),
        driver_syncs,
        "candump and the driver disagree on the number of SYNCs"
    );
    assert_eq!(
        run.summary.cycles as usize + 1,
        driver_syncs,
        "one SYNC per cycle, plus the final one"
    );
    // every cycle but the final SYNC's carries exactly one RPDO per joint
    for (i, c) in cycles[..cycles.len() - 1].iter().enumerate() {
        for rpdo in [0x201, 0x202] {
            let n = c.iter().filter(|&&id| id == rpdo).count();
            assert_eq!(n, 1, "cycle {i}: {n} frames 0x{rpdo:03X}: {c:03X?}");
        }
    }
    assert!(cycles.len() > 1000, "{} cycles", cycles.len());
}
