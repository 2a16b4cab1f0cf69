//! The time base of the control loop: a small [`Clock`] trait, the system's CLOCK_MONOTONIC
//! ([`SystemClock`]) and a hand-set clock for tests ([`ManualClock`]).
//!
//! The driver reads time only through its clock, once per cycle (at its start): deadlines
//! derive from that reading, and received frames carry their kernel receive timestamps; frames
//! it sends are logged with the latest time known. [`Clock::ticks`] is a separate, cheap
//! counter (no system call) for the cycle's own compute time, never for deadlines or sample
//! times. [`crate::transport::Transport`] deadlines are in the same time base:
//! [`SystemClock`] is CLOCK_MONOTONIC, the clock of
//! [`SocketTransport`](crate::transport::SocketTransport)'s wait deadlines.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use crate::rt;

/// A monotonic time source (ns) and absolute sleeps on it.
pub trait Clock {
    /// Now (ns), monotonic. No allocation, no lock.
    fn now_ns(&self) -> u64;
    /// Sleeps until `now_ns() >= deadline_ns` (at once if it has passed), or until `stop` is
    /// set while sleeping.
    fn sleep_until(&self, deadline_ns: u64, stop: &AtomicBool);
    /// Wall-clock time minus [`Clock::now_ns`] (ns), for log timestamps (ns since the Unix
    /// epoch); 0 for a clock without a wall-clock relation.
    fn wall_offset_ns(&self) -> u64 {
        0
    }
    /// A free-running counter of unspecified rate, cheap to read (no system call; the CPU's
    /// time-stamp counter for [`SystemClock`]), for durations inside a cycle only: its rate is
    /// calibrated afterwards against [`Clock::now_ns`] readings. `None` if there is none. Not
    /// counted as a clock read.
    fn ticks(&self) -> Option<u64> {
        None
    }
}

/// The CPU's time-stamp counter, where there is one readable from user space.
fn cpu_ticks() -> Option<u64> {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: RDTSC has no preconditions on x86_64.
        Some(unsafe { core::arch::x86_64::_rdtsc() })
    }
    #[cfg(target_arch = "aarch64")]
    {
        let v: u64;
        // SAFETY: CNTVCT_EL0 is readable at EL0 on Linux.
        unsafe { core::arch::asm!("mrs {}, cntvct_el0", out(reg) v) };
        Some(v)
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        None
    }
}

/// CLOCK_MONOTONIC (vDSO read, `clock_nanosleep` TIMER_ABSTIME sleeps).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now_ns(&self) -> u64 {
        rt::monotonic_ns()
    }

    fn sleep_until(&self, deadline_ns: u64, stop: &AtomicBool) {
        rt::sleep_until(deadline_ns, stop);
    }

    fn wall_offset_ns(&self) -> u64 {
        rt::realtime_ns().wrapping_sub(rt::monotonic_ns())
    }

    fn ticks(&self) -> Option<u64> {
        cpu_ticks()
    }
}

/// A clock that moves only when told to (or by a fixed step per read), for tests. Clones
/// share the same time, so a test can hold one and give another to the driver; it also counts
/// its reads.
#[derive(Clone, Debug, Default)]
pub struct ManualClock {
    now: Arc<AtomicU64>,
    reads: Arc<AtomicU64>,
    step_ns: u64,
}

impl ManualClock {
    /// A clock at `start_ns` that does not advance by itself.
    pub fn new(start_ns: u64) -> ManualClock {
        ManualClock {
            now: Arc::new(AtomicU64::new(start_ns)),
            reads: Arc::new(AtomicU64::new(0)),
            step_ns: 0,
        }
    }

    /// The same clock, advancing by `step_ns` after each read through this handle.
    pub fn with_step(mut self, step_ns: u64) -> ManualClock {
        self.step_ns = step_ns;
        self
    }

    /// Sets the time (ns).
    pub fn set(&self, now_ns: u64) {
        self.now.store(now_ns, Ordering::SeqCst);
    }

    /// Advances the time by `ns`.
    pub fn advance(&self, ns: u64) {
        self.now.fetch_add(ns, Ordering::SeqCst);
    }

    /// Reads of [`Clock::now_ns`] so far (all clones together).
    pub fn reads(&self) -> u64 {
        self.reads.load(Ordering::SeqCst)
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.reads.fetch_add(1, Ordering::SeqCst);
        self.now.fetch_add(self.step_ns, Ordering::SeqCst)
    }

    /// The current time (ns), not counted as a read.
    fn ticks(&self) -> Option<u64> {
        Some(self.now.load(Ordering::SeqCst))
    }

    /// Jumps to the deadline (a sleep takes no wall time).
    fn sleep_until(&self, deadline_ns: u64, _stop: &AtomicBool) {
        self.now.fetch_max(deadline_ns, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manual_clock_is_shared_and_counts_reads() {
        let c = ManualClock::new(10);
        let d = c.clone();
        assert_eq!(d.now_ns(), 10);
        c.advance(5);
        assert_eq!(d.now_ns(), 15);
        d.sleep_until(100, &AtomicBool::new(false));
        d.sleep_until(50, &AtomicBool::new(false));
        assert_eq!(c.now_ns(), 100);
        assert_eq!(c.reads(), 3);
        let s = ManualClock::new(0).with_step(7);
        assert_eq!((s.now_ns(), s.now_ns()), (0, 7));
    }

    #[test]
    fn system_clock_is_monotonic() {
        let c = SystemClock;
        let a = c.now_ns();
        c.sleep_until(a + 1_000_000, &AtomicBool::new(false));
        assert!(c.now_ns() >= a + 1_000_000);
        assert!(c.wall_offset_ns() > 0);
    }
}
