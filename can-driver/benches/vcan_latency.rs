//! Benchmark (not a test; nothing is asserted): over one vcan interface in one run,
//! 1. a minimal echo: one thread (with the driver's SCHED_FIFO priority) reads a frame on
//!    one CAN_RAW socket and writes a reply on another, nothing else; a stimulus every period;
//! 2. the driver in real-time mode (absolute deadlines, no lock-step) against the virtual
//!    drive in `--realtime` mode.
//!
//! An independent observer socket with kernel receive timestamps (SO_TIMESTAMPNS) times
//! feedback-frame-in to torque-frame-out for both, so both figures carry the same
//! measurement overhead. Also reports the driver's period jitter. Run by
//! scripts/bench-vcan.sh (inside the vcan guest when the kernel has no CAN).

#[path = "../tests/common/mod.rs"]
mod common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime};

use common::*;
use ofpid_can::rt::{monotonic_ns, sleep_until};
use ofpid_can::telemetry::Stats;
use ofpid_can::virtual_drive::FaultPlan;
use socketcan::{CanFilter, CanFrame, CanSocket, EmbeddedFrame, Socket, SocketOptions, StandardId};

/// Records (kernel timestamp [s], id) of every frame on `iface` until `stop`.
fn observe(iface: &str, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Vec<(f64, u16)>> {
    let s = CanSocket::open(iface).unwrap();
    s.set_recv_timestamp(true).unwrap();
    s.set_read_timeout(Duration::from_millis(50)).unwrap();
    std::thread::spawn(move || {
        let mut out = Vec::with_capacity(1 << 20);
        while !stop.load(Ordering::Relaxed) {
            if let Ok((f, ts)) = s.read_frame_with_timestamp() {
                if let socketcan::Id::Standard(id) = f.id() {
                    let t = ts
                        .duration_since(SystemTime::UNIX_EPOCH)
                        .unwrap()
                        .as_secs_f64();
                    out.push((t, id.as_raw()));
                }
            }
        }
        out
    })
}

fn us(s: &Stats) -> String {
    format!(
        "p50 {:.1} us, p99 {:.1} us, max {:.1} us (n = {})",
        s.p50 * 1e6,
        s.p99 * 1e6,
        s.max * 1e6,
        s.count
    )
}

fn echo_latency(iface: &str, period_ns: u64, n: usize, rt: ofpid_can::RealtimeConfig) -> Stats {
    let stop = Arc::new(AtomicBool::new(false));
    let obs = observe(iface, stop.clone());
    let rx = CanSocket::open(iface).unwrap();
    rx.set_filters(&[CanFilter::new(0x182, 0x7FF)]).unwrap();
    rx.set_read_timeout(Duration::from_millis(100)).unwrap();
    let tx = CanSocket::open(iface).unwrap();
    let done = Arc::new(AtomicBool::new(false));
    let d = done.clone();
    let echo = std::thread::spawn(move || {
        // the driver's scheduling (SCHED_FIFO, mlockall), for a like-for-like baseline
        ofpid_can::rt::apply(&rt);
        let reply = CanFrame::new(StandardId::new(0x201).unwrap(), &[0x0F, 0, 0, 0]).unwrap();
        while !d.load(Ordering::Relaxed) {
            if rx.read_frame().is_ok() {
                tx.write_frame(&reply).unwrap();
            }
        }
    });
    let stim = CanSocket::open(iface).unwrap();
    let frame = CanFrame::new(StandardId::new(0x182).unwrap(), &[0x37, 0x02, 0, 0, 0, 0]).unwrap();
    let never = AtomicBool::new(false);
    let mut next = monotonic_ns() + 10_000_000;
    for _ in 0..n {
        sleep_until(next, &never);
        stim.write_frame(&frame).unwrap();
        next += period_ns;
    }
    std::thread::sleep(Duration::from_millis(50));
    done.store(true, Ordering::Relaxed);
    echo.join().unwrap();
    stop.store(true, Ordering::Relaxed);
    let seen = obs.join().unwrap();
    let mut lat = Vec::new();
    for (i, &(t, id)) in seen.iter().enumerate() {
        if id == 0x182 {
            if let Some(&(t2, _)) = seen[i + 1..].iter().find(|(_, id)| *id == 0x201) {
                lat.push(t2 - t);
            }
        }
    }
    Stats::of(&mut lat)
}

/// |period - T| of a loop that only sleeps to absolute deadlines [s]: the floor for jitter.
fn sleep_loop_jitter(period_ns: u64, n: usize) -> Stats {
    let never = AtomicBool::new(false);
    let mut next = monotonic_ns() + period_ns;
    let mut last = 0u64;
    let mut jitter = Vec::with_capacity(n);
    for i in 0..=n {
        sleep_until(next, &never);
        let now = monotonic_ns();
        if i > 0 {
            jitter.push((now as f64 - last as f64 - period_ns as f64).abs() * 1e-9);
        }
        last = now;
        next += period_ns;
    }
    Stats::of(&mut jitter)
}

/// One run of the driver in real-time mode against the virtual drive (`--realtime`) for 2 s,
/// timed by the observer: per cycle, last TPDO (feedback in) -> first and last RPDO (torque
/// out); and the driver's own telemetry summary.
fn driver_latency(setup: &Setup, iface: &str) -> (Stats, Stats, Run) {
    let stop = Arc::new(AtomicBool::new(false));
    let obs = observe(iface, stop.clone());
    let dir = scratch("bench");
    let vd = Virtual::start(setup, iface, FaultPlan::default(), true);
    let run = drive(setup, iface, false, Some(2.0), &dir);
    vd.finish();
    stop.store(true, Ordering::Relaxed);
    let seen = obs.join().unwrap();
    let (mut first, mut last) = (Vec::new(), Vec::new());
    let syncs: Vec<usize> = seen
        .iter()
        .enumerate()
        .filter(|(_, (_, id))| *id == 0x080)
        .map(|(i, _)| i)
        .collect();
    let torque = |id: u16| id == 0x201 || id == 0x202;
    for w in syncs.windows(2) {
        let cycle = &seen[w[0] + 1..w[1]];
        let Some(tp) = cycle
            .iter()
            .rposition(|(_, id)| *id == 0x181 || *id == 0x182)
        else {
            continue;
        };
        let after = &cycle[tp + 1..];
        // both torque frames after both feedback frames: a running cycle
        if after.iter().filter(|(_, id)| torque(*id)).count() == 2 {
            let a = after.iter().find(|(_, id)| torque(*id)).unwrap();
            let b = after.iter().rfind(|(_, id)| torque(*id)).unwrap();
            first.push(a.0 - cycle[tp].0);
            last.push(b.0 - cycle[tp].0);
        }
    }
    (Stats::of(&mut first), Stats::of(&mut last), run)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

fn main() {
    let iface = "vcan0";
    require_can(iface);
    let mut config = example_config();
    // a benchmark measures the whole run: the watchdog must not end it at the first host stall
    can_mut(&mut config).watchdog_cycles = 1_000_000;
    let setup = resolve(config);
    let period_ns = (setup.period() * 1e9).round() as u64;
    let realtime = setup.can("bench").unwrap().config.realtime.clone();
    // rounds in the same guest boot: each one the echo baseline, then the driver
    let rounds: usize = std::env::var("OFPID_BENCH_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    let host = std::env::var("OFPID_HOST").unwrap_or_else(|_| "unknown host".into());
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let guest = match std::env::var_os("VCANVM") {
        Some(_) => "user-mode-linux guest (scripts/vcan-vm.sh)",
        None => "native vcan",
    };
    println!("machine: {host}; run in: {guest} with {cpus} CPU(s); {rounds} rounds");
    let t = setup.period();
    // per round: echo p50, p99; last torque p50, p99; ratios; compute p50, p99
    let mut table: Vec<[f64; 8]> = Vec::new();
    for round in 1..=rounds {
        let echo = echo_latency(iface, period_ns, 2000, realtime.clone());
        let floor = sleep_loop_jitter(period_ns, 2000);
        let (first, last, run) = driver_latency(&setup, iface);
        println!("--- round {round}");
        println!(
            "echo (read on one CAN_RAW socket, reply on another):  {}",
            us(&echo)
        );
        println!(
            "driver, last feedback in -> first torque out:          {}",
            us(&first)
        );
        println!(
            "driver, last feedback in -> last torque out:           {}",
            us(&last)
        );
        println!(
            "driver, own compute (feedback complete -> torque frames to the kernel): {}",
            us(&run.summary.compute)
        );
        println!(
            "ratio driver/echo (first torque frame): p50 {:.2}, p99 {:.2}",
            first.p50 / echo.p50,
            first.p99 / echo.p99
        );
        println!(
            "ratio driver/echo (last torque frame):  p50 {:.2}, p99 {:.2}",
            last.p50 / echo.p50,
            last.p99 / echo.p99
        );
        println!(
            "driver outcome {:?}; real-time mode (virtual drive --realtime):",
            run.outcome
        );
        println!("{}", run.summary);
        println!(
            "sleep-only loop (clock_nanosleep TIMER_ABSTIME), |dT|: {}",
            us(&floor)
        );
        println!(
            "ratio driver/sleep-only jitter: p50 {:.2}, p99 {:.2}",
            run.summary.jitter.p50 / floor.p50,
            run.summary.jitter.p99 / floor.p99
        );
        println!(
            "period jitter / T: p50 {:.4}, p99 {:.4}, max {:.4}",
            run.summary.jitter.p50 / t,
            run.summary.jitter.p99 / t,
            run.summary.jitter.max / t
        );
        table.push([
            echo.p50,
            echo.p99,
            last.p50,
            last.p99,
            last.p50 / echo.p50,
            last.p99 / echo.p99,
            run.summary.compute.p50,
            run.summary.compute.p99,
        ]);
    }
    let m = |i: usize| median(table.iter().map(|r| r[i]).collect());
    println!("=== medians over {rounds} rounds (same guest boot)");
    println!(
        "echo baseline:                      p50 {:.1} us, p99 {:.1} us",
        m(0) * 1e6,
        m(1) * 1e6
    );
    println!(
        "last feedback in -> last torque out: p50 {:.1} us, p99 {:.1} us",
        m(2) * 1e6,
        m(3) * 1e6
    );
    println!(
        "ratio to the echo (median of the rounds' ratios): p50 {:.2}, p99 {:.2}",
        m(4),
        m(5)
    );
    println!(
        "cycle compute:                      p50 {:.1} us, p99 {:.1} us",
        m(6) * 1e6,
        m(7) * 1e6
    );
}
