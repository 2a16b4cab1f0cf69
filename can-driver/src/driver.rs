//! The control loop: one regulator step per SYNC cycle over CiA 402 drives.
//!
//! Each cycle ([`Driver::cycle`]):
//! 1. drain frames that arrived since the last cycle (late feedback, heartbeats, EMCY, error
//!    frames: they update drive state but are not this cycle's feedback);
//! 2. send SYNC;
//! 3. collect every joint's TPDO until the feedback deadline inside the cycle (real-time
//!    mode) or until all have arrived or the lock-step timeout passed (`--lockstep`);
//! 4. safety: drive faults, drives that left "Operation enabled", heartbeat loss, and the
//!    watchdog (a joint without feedback for `watchdog_cycles` cycles) all move the loop to
//!    *stopping*: zero torque and disable on every drive, in this same cycle;
//! 5. one [`Regulator::step`] with the measured positions (only when every joint reported;
//!    otherwise the previous torque is held until the watchdog trips), and the torque RPDOs.
//!
//! Before the first running cycle the loop *starts*: NMT start, then the CiA 402 state
//! machine walked one transition per cycle with zero torque. The first cycle whose feedback
//! shows every drive enabled is sample k = 0, t = 0.
//!
//! The cycle does no heap allocation, takes no lock and does no I/O besides the CAN socket
//! (telemetry goes through a bounded channel with `try_send`); `tests/vcan_alloc.rs` proves
//! it with a counting allocator. [`run`] paces cycles with absolute deadlines.

use std::sync::atomic::{AtomicBool, Ordering};

use ofpid_core::{Regulator, StepError, Vector};
use socketcan::CanFrame;

use crate::canopen;
use crate::config::{CanConfig, CanConfigError, CanConfigErrorKind, JointSetup};
use crate::errframe::BusError;
use crate::protocol::{Cia402Drive, DriveCommand, DriveEvent, DriveProtocol, DriveStatus};
use crate::rt::{monotonic_ns, realtime_ns, sleep_until};
use crate::telemetry::{CycleRecord, Direction, Event, Record, TelemetrySender};
use crate::transport::Transport;

/// Timing and safety settings of the loop, resolved from the config.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriverSettings {
    /// Cycle period (ns) (the regulator's sample period).
    pub period_ns: u64,
    /// Wait for each cycle's feedback (with `lockstep_timeout_ns`) instead of a deadline.
    pub lockstep: bool,
    /// Feedback deadline after SYNC in real-time mode (ns).
    pub feedback_deadline_ns: u64,
    /// Feedback wait in lock-step mode (ns).
    pub lockstep_timeout_ns: u64,
    /// Cycles without feedback before the watchdog trips.
    pub watchdog_cycles: u32,
    /// Time the drives may take to become enabled (ns, wall clock: lock-step cycles may be
    /// long).
    pub startup_ns: u64,
    /// Running samples to do (`None` = until stopped).
    pub samples: Option<u64>,
    /// COB-ID of SYNC.
    pub sync_id: u16,
    /// Cycles spent disabling the drives at the end, at most.
    pub stop_cycles: u32,
}

impl DriverSettings {
    /// From the `[can]` section, the sample period (s), the lock-step flag and an optional
    /// running duration (s) (samples at 0, T, ..., duration, as `ofpid simulate` writes them).
    pub fn new(
        can: &CanConfig,
        period: f64,
        lockstep: bool,
        duration: Option<f64>,
    ) -> Result<Self, CanConfigError> {
        if let Some(d) = duration {
            if !(d.is_finite() && d >= 0.0) {
                return Err(CanConfigError::invalid(
                    "--duration",
                    "must be finite and >= 0 s",
                ));
            }
        }
        let ns = |s: f64| (s * 1e9).round() as u64;
        Ok(DriverSettings {
            period_ns: ns(period),
            lockstep,
            feedback_deadline_ns: ns(period * can.feedback_deadline),
            lockstep_timeout_ns: ns(can.lockstep_timeout),
            watchdog_cycles: can.watchdog_cycles,
            startup_ns: ns(can.startup_timeout),
            samples: duration.map(|d| (d / period).round() as u64 + 1),
            sync_id: can.sync_id,
            stop_cycles: can.watchdog_cycles.max(20),
        })
    }
}

/// Checks the regulator's per-joint torque limit (N m) against the drives: driving hardware
/// requires one (safety), and it must not exceed what a drive's i16 per-mille target torque
/// can carry ([`crate::scaling::JointScaling::max_torque`]), so that the limit, not the
/// integer range, clamps the torque. The error names `controller.torque_limit`.
pub fn check_torque_limit<const N: usize>(
    limit: Option<&Vector<N>>,
    joints: &[JointSetup],
) -> Result<(), CanConfigError> {
    let Some(limit) = limit else {
        return Err(CanConfigError::new(
            "controller.torque_limit",
            CanConfigErrorKind::TorqueLimitMissing { joints: N },
        ));
    };
    for (j, (&lim, s)) in limit.iter().zip(joints).enumerate() {
        let max = s.scaling.max_torque();
        if !(lim.is_finite() && lim > 0.0 && lim <= max) {
            let max = (max * 1e9).round() / 1e9; // 6553.4, not 6553.400000000001
            return Err(CanConfigError::new(
                format!("controller.torque_limit[{j}]"),
                CanConfigErrorKind::TorqueLimitOutOfRange {
                    joint: j,
                    limit: lim,
                    max,
                },
            ));
        }
    }
    Ok(())
}

/// Why the loop ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The requested duration was run.
    Completed,
    /// SIGINT / SIGTERM.
    Stopped,
    /// A joint's feedback was missing for the watchdog's number of cycles.
    Watchdog {
        /// joint index (0-based)
        joint: usize,
    },
    /// A drive reported a fault.
    Fault {
        /// joint index
        joint: usize,
    },
    /// A drive left "Operation enabled" on its own.
    Dropped {
        /// joint index
        joint: usize,
    },
    /// A joint's measured position was not finite (the regulator refused it).
    BadFeedback {
        /// joint index
        joint: usize,
    },
    /// A joint's heartbeat stopped.
    HeartbeatLost {
        /// joint index
        joint: usize,
    },
    /// A drive never became enabled.
    StartupTimeout {
        /// joint index
        joint: usize,
    },
    /// The CAN socket failed.
    Io,
}

impl Outcome {
    /// True for a run that ended as asked (duration reached or stop signal).
    pub fn is_ok(&self) -> bool {
        matches!(self, Outcome::Completed | Outcome::Stopped)
    }
}

/// NMT start is repeated this often to drives that have not answered (ns).
const NMT_RETRY_NS: u64 = 500_000_000;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    Starting,
    Running,
    Stopping { reason: Outcome, cycles: u32 },
    Done(Outcome),
}

/// The driver: drives, regulator, transport and loop state.
#[derive(Debug)]
pub struct Driver<T: Transport, const N: usize> {
    transport: T,
    drives: [Cia402Drive; N],
    regulator: Regulator<N>,
    settings: DriverSettings,
    heartbeat_timeout_ns: [Option<u64>; N],
    telemetry: TelemetrySender<N>,
    phase: Phase,
    cycle: u64,
    k: u64,
    missing: [u32; N],
    status: [u16; N],
    seen: [bool; N],
    last_heartbeat_ns: [u64; N],
    tau: Vector<N>,
    last_start_ns: u64,
    running_since_ns: u64,
    first_start_ns: u64,
    last_nmt_ns: u64,
    /// CLOCK_REALTIME - CLOCK_MONOTONIC at construction: log timestamps from one clock read
    wall_offset_ns: u64,
    // this cycle's feedback
    fresh: [bool; N],
    q: [f64; N],
}

impl<T: Transport, const N: usize> Driver<T, N> {
    /// Builds the driver over `transport` (already filtered to [`receive_ids`]) for drives
    /// `joints`, running `regulator`, which must have a torque limit the drives can carry
    /// ([`check_torque_limit`]).
    pub fn new(
        transport: T,
        joints: &[JointSetup],
        regulator: Regulator<N>,
        settings: DriverSettings,
        telemetry: TelemetrySender<N>,
    ) -> Result<Self, CanConfigError> {
        if joints.len() != N {
            return Err(CanConfigError::new(
                "can.joints",
                CanConfigErrorKind::JointCount {
                    drives: joints.len(),
                    joints: N,
                },
            ));
        }
        check_torque_limit(regulator.config().torque_limit.as_ref(), joints)?;
        let drives = core::array::from_fn(|j| Cia402Drive::new(joints[j]));
        let heartbeat_timeout_ns =
            core::array::from_fn(|j| joints[j].heartbeat_timeout.map(|t| (t * 1e9) as u64));
        Ok(Driver {
            transport,
            drives,
            regulator,
            settings,
            heartbeat_timeout_ns,
            telemetry,
            phase: Phase::Starting,
            cycle: 0,
            k: 0,
            missing: [0; N],
            status: [0; N],
            seen: [false; N],
            last_heartbeat_ns: [0; N],
            tau: Vector::zeros(),
            last_start_ns: 0,
            running_since_ns: 0,
            first_start_ns: 0,
            last_nmt_ns: 0,
            wall_offset_ns: realtime_ns().wrapping_sub(monotonic_ns()),
            fresh: [false; N],
            q: [0.0; N],
        })
    }

    /// The regulator.
    pub fn regulator(&self) -> &Regulator<N> {
        &self.regulator
    }

    /// The drives' host-side state.
    pub fn drives(&self) -> &[Cia402Drive; N] {
        &self.drives
    }

    /// Running samples done so far.
    pub fn samples(&self) -> u64 {
        self.k
    }

    /// The outcome, once the loop is done.
    pub fn outcome(&self) -> Option<Outcome> {
        match self.phase {
            Phase::Done(o) => Some(o),
            _ => None,
        }
    }

    fn event(&self, event: Event) {
        self.telemetry.emit(Record::Event {
            cycle: self.cycle,
            event,
        });
    }

    fn send(&mut self, frame: &CanFrame) -> bool {
        let ok = self.transport.send(frame).is_ok();
        if ok {
            self.telemetry.emit(Record::Frame {
                wall_ns: monotonic_ns().wrapping_add(self.wall_offset_ns),
                dir: Direction::Tx,
                frame: *frame,
            });
        } else {
            self.event(Event::SendFailed {
                id: canopen::std_id(frame).unwrap_or(0),
            });
        }
        ok
    }

    fn handle(&mut self, frame: &CanFrame, now: u64, current: bool) {
        self.telemetry.emit(Record::Frame {
            wall_ns: now.wrapping_add(self.wall_offset_ns),
            dir: Direction::Rx,
            frame: *frame,
        });
        if let CanFrame::Error(e) = frame {
            let data: &libc::can_frame = frame.as_ref();
            self.event(Event::BusError(BusError::decode(
                e.error_bits(),
                &data.data,
            )));
            return;
        }
        for j in 0..N {
            let prev_nmt = self.drives[j].nmt_state();
            let Some(ev) = self.drives[j].on_frame(frame) else {
                continue;
            };
            match ev {
                DriveEvent::Feedback {
                    position, status, ..
                } => {
                    self.seen[j] = true;
                    if status != self.status[j] {
                        self.status[j] = status;
                        self.event(Event::DriveState { joint: j, status });
                    }
                    if current && !self.fresh[j] {
                        self.fresh[j] = true;
                        self.q[j] = position;
                    }
                }
                DriveEvent::Heartbeat(state) => {
                    self.last_heartbeat_ns[j] = now;
                    if prev_nmt != Some(state) {
                        self.event(Event::Heartbeat { joint: j, state });
                    }
                    if self.phase == Phase::Starting && self.drives[j].needs_restart(&ev) {
                        self.start_node(j);
                    }
                }
                DriveEvent::Emergency { code, register } => self.event(Event::Emergency {
                    joint: j,
                    code,
                    register,
                }),
            }
            break;
        }
    }

    fn start_node(&mut self, j: usize) {
        let drive = self.drives[j];
        drive.start_frames::<CanFrame>(&mut |f| {
            self.send(&f);
        });
        self.event(Event::NmtStart { joint: j });
    }

    fn collect(&mut self, until_ns: u64, current: bool) -> bool {
        loop {
            if current && self.fresh.iter().all(|&f| f) {
                return true;
            }
            match self.transport.recv(until_ns) {
                Ok(Some(f)) => self.handle(&f, monotonic_ns(), current),
                Ok(None) => return true,
                Err(_) => return false,
            }
        }
    }

    fn command_all(&mut self, command: impl Fn(usize) -> DriveCommand) {
        for j in 0..N {
            let (frame, _) = self.drives[j].command::<CanFrame>(command(j));
            self.send(&frame);
        }
    }

    fn stop(&mut self, reason: Outcome, event: Option<Event>) {
        if let Some(e) = event {
            self.event(e);
        }
        self.phase = Phase::Stopping { reason, cycles: 0 };
    }

    /// One control cycle started at CLOCK_MONOTONIC `start_ns`; `late` marks a start past
    /// its deadline, `stop_requested` a pending SIGINT/SIGTERM. Returns the outcome once the
    /// loop is done. No heap allocation.
    pub fn cycle(&mut self, start_ns: u64, late: bool, stop_requested: bool) -> Option<Outcome> {
        if let Phase::Done(o) = self.phase {
            return Some(o);
        }
        let period_ns = if self.cycle == 0 {
            0
        } else {
            start_ns.saturating_sub(self.last_start_ns)
        };
        self.last_start_ns = start_ns;
        self.fresh = [false; N];
        // 1. what arrived since the last cycle
        if !self.collect(0, false) {
            self.phase = Phase::Done(Outcome::Io);
            return Some(Outcome::Io);
        }
        if self.cycle == 0 {
            self.first_start_ns = start_ns;
        }
        // NMT start at the first cycle, then every 0.5 s to nodes that have not answered
        if self.phase == Phase::Starting
            && (self.cycle == 0 || start_ns >= self.last_nmt_ns + NMT_RETRY_NS)
        {
            self.last_nmt_ns = start_ns;
            for j in 0..N {
                if self.cycle == 0 || !self.seen[j] {
                    self.start_node(j);
                }
            }
        }
        // 2. SYNC
        let sync = canopen::encode_sync::<CanFrame>(self.settings.sync_id);
        self.send(&sync);
        let sync_ns = monotonic_ns();
        // 3. feedback
        let until = if self.settings.lockstep {
            sync_ns + self.settings.lockstep_timeout_ns
        } else {
            start_ns + self.settings.feedback_deadline_ns
        };
        if !self.collect(until, true) {
            self.phase = Phase::Done(Outcome::Io);
            return Some(Outcome::Io);
        }
        let all_fresh = self.fresh.iter().all(|&f| f);
        let feedback_ns = monotonic_ns();
        let latency_ns = all_fresh.then_some(feedback_ns - sync_ns);
        let mut running_k = None;

        if self.phase == Phase::Starting {
            if stop_requested {
                self.stop(Outcome::Stopped, Some(Event::StopRequested));
            } else if all_fresh
                && self
                    .drives
                    .iter()
                    .all(|d| d.status() == DriveStatus::Enabled)
            {
                self.phase = Phase::Running;
                self.running_since_ns = start_ns;
                self.event(Event::AllEnabled);
            } else if start_ns.saturating_sub(self.first_start_ns) >= self.settings.startup_ns {
                let joint = (0..N)
                    .find(|&j| self.drives[j].status() != DriveStatus::Enabled)
                    .unwrap_or(0);
                let status = self.status[joint];
                self.stop(
                    Outcome::StartupTimeout { joint },
                    Some(Event::StartupTimeout { joint, status }),
                );
            } else {
                self.command_all(|_| DriveCommand::Enable);
            }
        }

        if self.phase == Phase::Running {
            // 4. safety
            for j in 0..N {
                self.missing[j] = if self.fresh[j] {
                    0
                } else {
                    self.missing[j] + 1
                };
            }
            let now = feedback_ns;
            if stop_requested {
                self.stop(Outcome::Stopped, Some(Event::StopRequested));
            } else if let Some(j) = (0..N).find(|&j| self.drives[j].status() == DriveStatus::Fault)
            {
                self.stop(
                    Outcome::Fault { joint: j },
                    Some(Event::DriveFault {
                        joint: j,
                        status: self.status[j],
                    }),
                );
            } else if let Some(j) =
                (0..N).find(|&j| self.drives[j].status() != DriveStatus::Enabled)
            {
                self.stop(
                    Outcome::Dropped { joint: j },
                    Some(Event::DriveDropped {
                        joint: j,
                        status: self.status[j],
                    }),
                );
            } else if let Some(j) =
                (0..N).find(|&j| self.missing[j] >= self.settings.watchdog_cycles)
            {
                let cycles = self.missing[j];
                self.stop(
                    Outcome::Watchdog { joint: j },
                    Some(Event::Watchdog { joint: j, cycles }),
                );
            } else if let Some(j) = (0..N).find(|&j| {
                self.heartbeat_timeout_ns[j].is_some_and(|t| {
                    now.saturating_sub(self.last_heartbeat_ns[j].max(self.running_since_ns)) > t
                })
            }) {
                self.stop(
                    Outcome::HeartbeatLost { joint: j },
                    Some(Event::HeartbeatLost { joint: j }),
                );
            } else if self.settings.samples.is_some_and(|n| self.k >= n) {
                self.stop(Outcome::Completed, Some(Event::Finished { cycles: self.k }));
            } else {
                // 5. regulate; a measurement the regulator refuses stops the loop (holding
                // the previous torque would drive on a wrong one)
                if all_fresh {
                    let q = Vector::<N>::from(self.q);
                    match self.regulator.step(&q) {
                        Ok(tau) => {
                            self.tau = tau;
                            running_k = Some(self.k);
                            self.k += 1;
                        }
                        Err(StepError::NonFinite { joint }) => self.stop(
                            Outcome::BadFeedback { joint },
                            Some(Event::BadFeedback { joint }),
                        ),
                    }
                }
                if self.phase == Phase::Running {
                    let tau = self.tau;
                    self.command_all(|j| DriveCommand::Torque(tau[j]));
                }
            }
        }

        if let Phase::Stopping { reason, cycles } = self.phase {
            self.tau = Vector::zeros();
            self.command_all(|_| DriveCommand::Disable);
            // done when every drive that still answers reports a state without torque
            let off = (0..N)
                .all(|j| !self.fresh[j] || !self.drives[j].state().is_some_and(|s| s.is_powered()));
            if (off && cycles > 0) || cycles + 1 >= self.settings.stop_cycles {
                // one more SYNC so that the drives take over the last (zero torque) RPDO
                self.send(&sync);
                self.event(Event::DrivesDisabled);
                self.phase = Phase::Done(reason);
            } else {
                self.phase = Phase::Stopping {
                    reason,
                    cycles: cycles + 1,
                };
            }
        }

        let rec = CycleRecord {
            k: running_k,
            t: running_k.map_or(0.0, |k| k as f64 * self.regulator.config().sample_period),
            q: self.q,
            tau: self.tau.into(),
            period_ns,
            latency_ns,
            late,
        };
        self.telemetry.emit(Record::Cycle(rec));
        self.cycle += 1;
        self.outcome()
    }
}

/// The CAN IDs the driver must receive for `joints` (kernel filter list).
pub fn receive_ids(joints: &[JointSetup]) -> Vec<u16> {
    joints
        .iter()
        .flat_map(|j| Cia402Drive::new(*j).receive_ids())
        .collect()
}

/// Runs cycles at absolute deadlines (`clock_nanosleep` TIMER_ABSTIME) until the driver is
/// done. `stop` is the SIGINT/SIGTERM flag. In lock-step mode a stall does not make the loop
/// catch up with a burst of cycles: the schedule restarts from now.
pub fn run<T: Transport, const N: usize>(driver: &mut Driver<T, N>, stop: &AtomicBool) -> Outcome {
    let s = driver.settings;
    let slack = s.period_ns - s.feedback_deadline_ns;
    let mut next = monotonic_ns();
    loop {
        sleep_until(next, stop);
        let start = monotonic_ns();
        let late = !s.lockstep && start > next + slack;
        if let Some(outcome) = driver.cycle(start, late, stop.load(Ordering::Relaxed)) {
            return outcome;
        }
        next += s.period_ns;
        let now = monotonic_ns();
        if now > next + s.period_ns {
            // a stall of more than a period: skip the lost slots instead of bursting
            next += (now - next) / s.period_ns * s.period_ns;
        }
    }
}

/// What the control thread returns: the outcome, the refused real-time settings, the driver.
pub type ControlResult<T, const N: usize> = (Outcome, Vec<String>, Driver<T, N>);

/// Runs `driver` on its own thread ("ofpid-control"): applies the real-time settings and
/// prints a warning for each one refused (before the loop starts), then [`run`]s it. The
/// thread returns the outcome, the warnings and the driver.
pub fn spawn<T: Transport + Send + 'static, const N: usize>(
    mut driver: Driver<T, N>,
    realtime: crate::config::RealtimeConfig,
    stop: &'static AtomicBool,
) -> std::io::Result<std::thread::JoinHandle<ControlResult<T, N>>> {
    std::thread::Builder::new()
        .name("ofpid-control".into())
        .spawn(move || {
            let warnings = crate::rt::apply(&realtime);
            for w in &warnings {
                eprintln!("ofpid drive: warning: {w}");
            }
            let outcome = run(&mut driver, stop);
            (outcome, warnings, driver)
        })
}

#[cfg(test)]
mod tests {
    //! The loop without a socket: an in-memory bus answers every SYNC with each drive's TPDO
    //! ("Operation enabled", a fixed position actual), so that a scaling no valid config
    //! allows can feed the regulator a non-finite position.
    use super::*;
    use crate::telemetry::{spawn_writer, TelemetryOptions};
    use embedded_can::Frame;
    use std::cell::RefCell;
    use std::collections::VecDeque;
    use std::rc::Rc;

    struct Bus {
        tpdo_ids: Vec<u16>,
        inbox: VecDeque<CanFrame>,
        sent: Rc<RefCell<Vec<CanFrame>>>,
    }

    impl Transport for Bus {
        fn send(&mut self, frame: &CanFrame) -> std::io::Result<()> {
            if canopen::std_id(frame) == Some(0x080) {
                for &id in &self.tpdo_ids {
                    let c = 1000i32.to_le_bytes();
                    self.inbox.push_back(canopen::std_frame(
                        id,
                        &[0x37, 0x02, c[0], c[1], c[2], c[3]],
                    ));
                }
            }
            self.sent.borrow_mut().push(*frame);
            Ok(())
        }
        fn recv(&mut self, _deadline_ns: u64) -> std::io::Result<Option<CanFrame>> {
            Ok(self.inbox.pop_front())
        }
    }

    #[test]
    fn a_non_finite_position_stops_with_zero_torque() {
        let can: CanConfig = toml::from_str(
            "[[joints]]\nnode_id = 1\ncounts_per_rev = 131072\ngear_ratio = 100.0\nrated_torque = 2.0\n\
             [[joints]]\nnode_id = 2\ncounts_per_rev = 131072\ngear_ratio = 100.0\nrated_torque = 2.0\n",
        )
        .unwrap();
        let mut joints = can.resolve(2, 1e-3).unwrap();
        // resolve() refuses this: 1000 counts decode to an infinite angle
        joints[1].scaling.counts_per_rad = 1e-320;
        let mut cfg = ofpid_core::RegulatorConfig::<2>::paper();
        cfg.torque_limit = Some(Vector::<2>::new(300.0, 300.0));
        let sent = Rc::new(RefCell::new(Vec::new()));
        let bus = Bus {
            tpdo_ids: joints.iter().map(|j| j.tpdo_id).collect(),
            inbox: VecDeque::new(),
            sent: sent.clone(),
        };
        let opts = TelemetryOptions {
            iface: "mem".into(),
            log: None,
            csv: None,
            period: 1e-3,
            print_events: false,
            restart_on_bus_off: false,
        };
        let (tx, writer) = spawn_writer::<2>(opts, 1 << 10).unwrap();
        let settings = DriverSettings::new(&can, 1e-3, true, Some(1.0)).unwrap();
        let mut d = Driver::new(bus, &joints, Regulator::new(cfg).unwrap(), settings, tx).unwrap();
        let mut outcome = None;
        for i in 0..50 {
            outcome = d.cycle(i * 1_000_000, false, false);
            if outcome.is_some() {
                break;
            }
        }
        assert_eq!(outcome, Some(Outcome::BadFeedback { joint: 1 }));
        assert_eq!(d.samples(), 0, "no sample was regulated");
        // every RPDO carried zero torque, and the last ones disable the drives
        let sent = sent.borrow();
        for f in sent.iter().filter(|f| {
            joints
                .iter()
                .any(|j| canopen::std_id(*f) == Some(j.rpdo_id))
        }) {
            assert_eq!(&f.data()[2..4], &[0, 0], "{f:?}");
        }
        let last_cw = |id: u16| {
            let f = sent
                .iter()
                .rev()
                .find(|f| canopen::std_id(*f) == Some(id))
                .unwrap();
            u16::from_le_bytes([f.data()[0], f.data()[1]])
        };
        for j in &joints {
            assert_ne!(
                last_cw(j.rpdo_id),
                crate::cia402::controlword::ENABLE_OPERATION
            );
        }
        drop(d);
        writer.join().unwrap().unwrap();
    }
}
