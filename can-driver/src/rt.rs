//! Real-time plumbing for the control thread: monotonic time, absolute-deadline sleeps
//! (`clock_nanosleep` with `TIMER_ABSTIME`), SCHED_FIFO, CPU pinning, `mlockall`, and a stop
//! flag set by SIGINT / SIGTERM.
//!
//! Every scheduling request degrades to a warning when the system refuses it (no
//! CAP_SYS_NICE, a container, one CPU): the loop still runs, only less deterministically.

use std::io;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::config::RealtimeConfig;

fn gettime(clock: libc::clockid_t) -> libc::timespec {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; clock_gettime cannot fail for these clocks.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts
}

/// CLOCK_MONOTONIC now (ns). vDSO call: no system call, no allocation.
pub fn monotonic_ns() -> u64 {
    let ts = gettime(libc::CLOCK_MONOTONIC);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CLOCK_REALTIME now (ns since the Unix epoch), for candump-style log timestamps.
pub fn realtime_ns() -> u64 {
    let ts = gettime(libc::CLOCK_REALTIME);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute, so no drift accumulates);
/// returns at once if it has passed. Restarts after signals unless `stop` is set.
pub fn sleep_until(deadline_ns: u64, stop: &AtomicBool) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: valid timespec; the remaining-time pointer may be null with TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if r != libc::EINTR || stop.load(Ordering::Relaxed) {
            return;
        }
    }
}

/// Applies `cfg` to the calling thread: mlockall, CPU pinning, SCHED_FIFO. Returns one
/// warning per setting the system refused.
pub fn apply(cfg: &RealtimeConfig) -> Vec<String> {
    let mut warnings = Vec::new();
    if cfg.lock_memory {
        // SAFETY: plain system call with flag arguments.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            warnings.push(format!(
                "mlockall failed ({}); page faults may delay cycles",
                io::Error::last_os_error()
            ));
        }
    }
    if let Some(cpu) = cfg.cpu {
        // SAFETY: cpu_set_t is plain data, zeroed is the empty set; CPU_SET bounds-checks.
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if cpu >= libc::CPU_SETSIZE as usize {
                -1
            } else {
                libc::CPU_SET(cpu, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
            }
        };
        if r != 0 {
            warnings.push(format!(
                "cannot pin the control thread to CPU {cpu} ({})",
                io::Error::last_os_error()
            ));
        }
    }
    if let Some(priority) = cfg.priority {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: valid param pointer; 0 = the calling thread.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
            warnings.push(format!(
                "SCHED_FIFO priority {priority} not permitted ({}); running with normal scheduling",
                io::Error::last_os_error()
            ));
        }
    }
    warnings
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Installs SIGINT and SIGTERM handlers that set the returned flag (and nothing else, so the
/// loop can command zero torque and disable the drives before the process exits).
pub fn install_stop_signals() -> io::Result<&'static AtomicBool> {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: the handler only stores to an atomic (async-signal-safe); sigaction is
        // zero-initialised plain data.
        let r = unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_stop_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, std::ptr::null_mut())
        };
        if r != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(&STOP)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleep_until_reaches_its_deadline() {
        let stop = AtomicBool::new(false);
        let t0 = monotonic_ns();
        sleep_until(t0 + 2_000_000, &stop);
        assert!(monotonic_ns() >= t0 + 2_000_000);
        // a past deadline returns at once (no assertion on how fast)
        sleep_until(t0, &stop);
    }

    #[test]
    fn refused_settings_only_warn() {
        let w = apply(&RealtimeConfig {
            priority: None,
            cpu: Some(100_000),
            lock_memory: false,
        });
        assert_eq!(w.len(), 1);
        assert!(w[0].contains("CPU 100000"), "{w:?}");
    }
}
