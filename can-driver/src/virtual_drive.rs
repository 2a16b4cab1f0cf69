//! Virtual CiA 402 drives: the simulated arm from `ofpid-plant` behind real CAN frames.
//!
//! One [`VirtualDrive`] emulates every joint's drive on one bus. Like a real drive it answers
//! NMT (boot-up, start, stop, pre-operational, resets), produces heartbeats, runs the CiA 402
//! power state machine from the controlword, and in cyclic synchronous torque mode takes
//! over the RPDO received after SYNC k at SYNC k+1 (one sample of delay). Position actual is
//! sent in encoder counts, target torque is taken in per mille of rated torque.
//!
//! Timing. In lock-step mode (default) each SYNC k applies the latched torque, reports
//! `q(kT)` and then advances the plant by exactly one period, so the result does not depend
//! on wall-clock timing. With `realtime` the plant advances on its own wall-clock schedule
//! (absolute 1-period deadlines) and SYNC only samples and latches. The arm is held by its
//! brake while a joint's drive is not operation-enabled; t = 0 is the first SYNC with every
//! drive enabled.
//!
//! Faults for tests: a [`FaultPlan`] (by running time, deterministic in lock-step) and a live
//! [`FaultControl`] (atomics, usable from another thread): stop replying, drop a fraction of
//! replies, reply late, enter fault.

use std::io;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;

use ofpid_core::Vector;
use ofpid_plant::{Plant, RobotSim, Sensor};
use socketcan::CanFrame;

use crate::canopen::{self, objects, Emergency, NmtCommand, NmtState};
use crate::cia402::State;
use crate::config::JointSetup;
use crate::rt::{monotonic_ns, sleep_until};
use crate::transport::Transport;

/// Scheduling for a virtual drive in real-time mode: SCHED_FIFO just below the driver's
/// priority (a real drive has its own CPU; here it shares the host's), no pinning, no mlockall.
pub fn realtime_settings(driver: &crate::config::RealtimeConfig) -> crate::config::RealtimeConfig {
    crate::config::RealtimeConfig {
        priority: driver.priority.map(|p| (p - 1).max(1)),
        cpu: None,
        lock_memory: false,
    }
}

/// Live fault switches per joint, shared with tests or a CLI.
#[derive(Debug)]
pub struct FaultControl<const N: usize> {
    /// Send no TPDO and no heartbeat.
    pub silent: [AtomicBool; N],
    /// Enter Fault at the next SYNC (and send EMCY 0x2310).
    pub fault: [AtomicBool; N],
    /// Drop this many of every 1000 TPDOs (seeded, deterministic).
    pub drop_per_mille: [AtomicU32; N],
    /// Send the TPDO this many microseconds after SYNC.
    pub late_us: [AtomicU64; N],
}

impl<const N: usize> Default for FaultControl<N> {
    fn default() -> Self {
        FaultControl {
            silent: core::array::from_fn(|_| AtomicBool::new(false)),
            fault: core::array::from_fn(|_| AtomicBool::new(false)),
            drop_per_mille: core::array::from_fn(|_| AtomicU32::new(0)),
            late_us: core::array::from_fn(|_| AtomicU64::new(0)),
        }
    }
}

/// Faults scheduled by running time t (s since t = 0), for one joint.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FaultPlan {
    /// Joint the plan applies to (0-based).
    pub joint: usize,
    /// Stop replying from this time on (s).
    pub silent_after: Option<f64>,
    /// Enter Fault at this time (s).
    pub fault_at: Option<f64>,
    /// Fraction of TPDOs dropped from t = 0 (0..=1).
    pub drop_fraction: f64,
    /// TPDO delay after SYNC (us).
    pub late_us: u64,
    /// Running-time window `[from, until)` (s) in which `late_us` applies; `None` = always.
    pub late_window: Option<(f64, f64)>,
}

/// The emulated drives of one bus with the simulated robot.
#[derive(Debug)]
pub struct VirtualDrive<P, T, const N: usize> {
    transport: T,
    joints: [JointSetup; N],
    robot: RobotSim<P, N>,
    sensor: Sensor<N>,
    period: f64,
    sync_id: u16,
    realtime: bool,
    nmt: [NmtState; N],
    state: [State; N],
    last_cw: [u16; N],
    pending: [Option<(u16, i16)>; N],
    command: [i16; N],
    torque: Vector<N>,
    running: bool,
    k: u64,
    rng: u64,
    control: Arc<FaultControl<N>>,
    plan: FaultPlan,
    next_heartbeat_ns: u64,
    syncs: u64,
}

/// Heartbeat producer time (ns).
const HEARTBEAT_NS: u64 = 100_000_000;

impl<P: Plant<N>, T: Transport, const N: usize> VirtualDrive<P, T, N> {
    /// Drives `joints` over `transport` (which must receive NMT, SYNC and the RPDOs:
    /// [`VirtualDrive::receive_ids`]) for `robot` measured by `sensor`, with cycle `period`
    /// (s). The robot starts braked.
    pub fn new(
        transport: T,
        joints: &[JointSetup],
        mut robot: RobotSim<P, N>,
        sensor: Sensor<N>,
        period: f64,
        sync_id: u16,
        realtime: bool,
    ) -> io::Result<Self> {
        if joints.len() != N {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("{} drives for {N} joints", joints.len()),
            ));
        }
        robot.set_brake(true);
        Ok(VirtualDrive {
            transport,
            joints: core::array::from_fn(|j| joints[j]),
            robot,
            sensor,
            period,
            sync_id,
            realtime,
            nmt: [NmtState::PreOperational; N],
            state: [State::SwitchOnDisabled; N],
            last_cw: [0; N],
            pending: [None; N],
            command: [0; N],
            torque: Vector::zeros(),
            running: false,
            k: 0,
            rng: 0x9E37_79B9_7F4A_7C15,
            control: Arc::new(FaultControl::default()),
            plan: FaultPlan::default(),
            next_heartbeat_ns: 0,
            syncs: 0,
        })
    }

    /// The IDs the virtual drives listen to: NMT, SYNC and every RPDO.
    pub fn receive_ids(joints: &[JointSetup], sync_id: u16) -> Vec<u16> {
        let mut ids = vec![canopen::NMT_ID, sync_id];
        ids.extend(joints.iter().map(|j| j.rpdo_id));
        ids
    }

    /// Schedules faults by running time.
    pub fn with_plan(mut self, plan: FaultPlan) -> Self {
        self.plan = plan;
        self
    }

    /// The live fault switches.
    pub fn control(&self) -> Arc<FaultControl<N>> {
        self.control.clone()
    }

    /// The simulated robot.
    pub fn robot(&self) -> &RobotSim<P, N> {
        &self.robot
    }

    /// Running time (s since t = 0), once every drive has been enabled.
    pub fn time(&self) -> Option<f64> {
        self.running.then_some(self.k as f64 * self.period)
    }

    /// The drives' CiA 402 states.
    pub fn states(&self) -> [State; N] {
        self.state
    }

    /// SYNCs received so far.
    pub fn syncs(&self) -> u64 {
        self.syncs
    }

    fn send(&mut self, f: &CanFrame) -> io::Result<()> {
        match self.transport.send(f) {
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => Ok(()), // a lost frame, as on a busy bus
            other => other,
        }
    }

    /// Emulates the drives until `stop` is set: sends the boot-up messages, then answers
    /// the bus.
    pub fn run(&mut self, stop: &AtomicBool) -> io::Result<()> {
        for j in 0..N {
            let f = canopen::encode_heartbeat::<CanFrame>(self.joints[j].node_id, NmtState::BootUp);
            self.send(&f)?;
        }
        let period_ns = (self.period * 1e9).round() as u64;
        let mut next_tick = monotonic_ns() + period_ns;
        while !stop.load(Ordering::Relaxed) {
            let now = monotonic_ns();
            if now >= self.next_heartbeat_ns {
                self.heartbeats()?;
                self.next_heartbeat_ns = now + HEARTBEAT_NS;
            }
            let deadline = if self.realtime {
                next_tick
            } else {
                now + 20_000_000
            };
            let until = deadline.min(self.next_heartbeat_ns);
            if let Some(r) = self.transport.recv(until, now)? {
                self.on_frame(&r.frame)?;
            }
            if self.realtime {
                let now = monotonic_ns();
                let mut steps = 0;
                while now >= next_tick && steps < 100 {
                    if self.running {
                        self.advance()?;
                    }
                    next_tick += period_ns;
                    steps += 1;
                }
                if now >= next_tick {
                    next_tick = now + period_ns; // far behind: drop the lost time
                }
            }
        }
        Ok(())
    }

    fn heartbeats(&mut self) -> io::Result<()> {
        for j in 0..N {
            if !self.control.silent[j].load(Ordering::Relaxed) {
                let f = canopen::encode_heartbeat::<CanFrame>(self.joints[j].node_id, self.nmt[j]);
                self.send(&f)?;
            }
        }
        Ok(())
    }

    /// Handles one received frame.
    pub fn on_frame(&mut self, frame: &CanFrame) -> io::Result<()> {
        if let Some((cmd, node)) = NmtCommand::decode(frame) {
            for j in 0..N {
                if node == 0 || node == self.joints[j].node_id {
                    self.nmt_command(j, cmd)?;
                }
            }
            return Ok(());
        }
        if canopen::is_sync(frame, self.sync_id) {
            return self.on_sync();
        }
        let Some(id) = canopen::std_id(frame) else {
            return Ok(());
        };
        for j in 0..N {
            if id == self.joints[j].rpdo_id && self.nmt[j] == NmtState::Operational {
                use embedded_can::Frame as _;
                let l = &self.joints[j].rpdo;
                if let (Some(cw), Some(t)) = (
                    l.get(frame.data(), objects::CONTROLWORD),
                    l.get(frame.data(), objects::TARGET_TORQUE),
                ) {
                    self.pending[j] = Some((cw as u16, t as i16));
                }
            }
        }
        Ok(())
    }

    fn nmt_command(&mut self, j: usize, cmd: NmtCommand) -> io::Result<()> {
        match cmd {
            NmtCommand::Start => self.nmt[j] = NmtState::Operational,
            NmtCommand::Stop => self.nmt[j] = NmtState::Stopped,
            NmtCommand::EnterPreOperational => self.nmt[j] = NmtState::PreOperational,
            NmtCommand::ResetNode | NmtCommand::ResetCommunication => {
                self.nmt[j] = NmtState::PreOperational;
                if cmd == NmtCommand::ResetNode {
                    self.state[j] = State::SwitchOnDisabled;
                    self.last_cw[j] = 0;
                }
                self.pending[j] = None;
                let f =
                    canopen::encode_heartbeat::<CanFrame>(self.joints[j].node_id, NmtState::BootUp);
                self.send(&f)?;
            }
        }
        if self.nmt[j] != NmtState::Operational && self.state[j] == State::OperationEnabled {
            // leaving operational without a controlword: the drive's communication error reaction
            self.state[j] = State::SwitchOnDisabled;
        }
        Ok(())
    }

    fn on_sync(&mut self) -> io::Result<()> {
        self.syncs += 1;
        // faults due now
        let t = self.time();
        let p = self.plan;
        if p.joint < N {
            if t.is_some_and(|t| p.fault_at.is_some_and(|f| t >= f - 1e-12))
                && !self.state[p.joint].is_fault()
            {
                self.control.fault[p.joint].store(true, Ordering::Relaxed);
            }
            if t.is_some_and(|t| p.silent_after.is_some_and(|s| t >= s - 1e-12)) {
                self.control.silent[p.joint].store(true, Ordering::Relaxed);
            }
            if t.is_some() {
                self.control.drop_per_mille[p.joint]
                    .store((p.drop_fraction * 1000.0).round() as u32, Ordering::Relaxed);
            }
            if let Some(t) = t {
                let late = match p.late_window {
                    None => true,
                    Some((a, b)) => t >= a - 1e-12 && t < b - 1e-12,
                };
                self.control.late_us[p.joint]
                    .store(if late { p.late_us } else { 0 }, Ordering::Relaxed);
            }
        }
        // 1. take over the RPDO received since the last SYNC
        for j in 0..N {
            if self.nmt[j] != NmtState::Operational {
                continue;
            }
            if let Some((cw, permille)) = self.pending[j].take() {
                self.state[j] = self.state[j].apply(cw, self.last_cw[j]);
                self.last_cw[j] = cw;
                self.command[j] = permille;
            }
            if self.control.fault[j].swap(false, Ordering::Relaxed) {
                self.state[j] = State::Fault;
                let e = Emergency {
                    node: self.joints[j].node_id,
                    code: 0x2310,
                    register: 0x03,
                };
                self.send(&e.encode::<CanFrame>())?;
            }
        }
        for j in 0..N {
            let enabled = self.state[j] == State::OperationEnabled;
            self.torque[j] = if enabled {
                self.joints[j].scaling.permille_to_torque(self.command[j])
            } else {
                0.0
            };
            if self.robot.brake()[j] == enabled {
                self.robot.set_joint_brake(j, !enabled);
            }
        }
        if !self.running && self.state.iter().all(|&s| s == State::OperationEnabled) {
            self.running = true;
            self.k = 0;
        }
        // 2. sample and report
        let q = self.robot.q();
        let measured = if self.running {
            self.sensor.measure(&q)
        } else {
            q
        };
        let late = (0..N)
            .map(|j| self.control.late_us[j].load(Ordering::Relaxed))
            .max()
            .unwrap_or(0);
        if late > 0 {
            sleep_until(monotonic_ns() + late * 1000, &AtomicBool::new(false));
        }
        for j in 0..N {
            if self.nmt[j] != NmtState::Operational
                || self.control.silent[j].load(Ordering::Relaxed)
            {
                continue;
            }
            let drop = self.control.drop_per_mille[j].load(Ordering::Relaxed);
            if drop > 0 && self.next_random() % 1000 < drop as u64 {
                continue;
            }
            let s = &self.joints[j];
            let mut buf = [0u8; 8];
            s.tpdo.put(
                &mut buf,
                objects::STATUSWORD,
                self.state[j].statusword() as u32,
            );
            s.tpdo.put(
                &mut buf,
                objects::POSITION_ACTUAL,
                s.scaling.rad_to_counts(measured[j]) as u32,
            );
            s.tpdo.put(
                &mut buf,
                objects::TORQUE_ACTUAL,
                s.scaling.torque_to_permille(self.torque[j]) as u16 as u32,
            );
            let v = (self.robot.dq()[j] * s.scaling.counts_per_rad).round() as i32;
            s.tpdo.put(&mut buf, objects::VELOCITY_ACTUAL, v as u32);
            let f = canopen::std_frame::<CanFrame>(s.tpdo_id, &buf[..s.tpdo.len()]);
            self.send(&f)?;
        }
        // 3. the period after this SYNC
        if self.running && !self.realtime {
            self.advance()?;
        }
        Ok(())
    }

    fn advance(&mut self) -> io::Result<()> {
        self.robot
            .advance(&self.torque, self.period)
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, format!("plant: {e}")))?;
        self.k += 1;
        Ok(())
    }

    fn next_random(&mut self) -> u64 {
        // xorshift64*: deterministic drop pattern
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
}
