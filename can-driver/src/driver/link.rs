//! One joint's link: its drive's protocol state and what the loop tracks about it (feedback of
//! this cycle, watchdog count, heartbeat, last status), in one struct per joint.

use crate::canopen::NmtState;
use crate::protocol::{DriveEvent, DriveProtocol, DriveStatus};
use crate::telemetry::Event;

/// One joint's drive as the loop sees it.
#[derive(Debug)]
pub(crate) struct JointLink<P> {
    /// The drive's host-side protocol state.
    pub drive: P,
    /// Raw status of the last feedback (0 before any).
    pub status: u16,
    /// Some feedback arrived since the start.
    pub seen: bool,
    /// Running cycles in a row without this joint's feedback.
    pub missing: u32,
    /// Arrival of the last heartbeat (ns, loop clock; 0 before any).
    pub last_heartbeat_ns: u64,
    /// State of the last heartbeat.
    pub heartbeat: Option<NmtState>,
    /// This cycle's feedback has arrived.
    pub fresh: bool,
    /// Position of this cycle's feedback (rad) (the last one received while not fresh).
    pub q: f64,
}

impl<P: DriveProtocol> JointLink<P> {
    pub fn new(drive: P) -> JointLink<P> {
        JointLink {
            drive,
            status: 0,
            seen: false,
            missing: 0,
            last_heartbeat_ns: 0,
            heartbeat: None,
            fresh: false,
            q: 0.0,
        }
    }

    /// Takes in what the drive's frame said, arrived at `now_ns`; `current`: received in this
    /// cycle's feedback window (so feedback counts for this cycle). Returns the event worth
    /// logging, if any.
    pub fn apply(
        &mut self,
        joint: usize,
        event: &DriveEvent,
        now_ns: u64,
        current: bool,
    ) -> Option<Event> {
        match *event {
            DriveEvent::Feedback {
                position, status, ..
            } => {
                self.seen = true;
                if current && !self.fresh {
                    self.fresh = true;
                    self.q = position;
                }
                (status != self.status).then(|| {
                    self.status = status;
                    Event::DriveState { joint, status }
                })
            }
            DriveEvent::Heartbeat(state) => {
                self.last_heartbeat_ns = now_ns;
                let changed = self.heartbeat != Some(state);
                self.heartbeat = Some(state);
                changed.then_some(Event::Heartbeat { joint, state })
            }
            DriveEvent::Emergency { code, register } => Some(Event::Emergency {
                joint,
                code,
                register,
            }),
        }
    }

    /// Counts a running cycle for the watchdog.
    pub fn count_missing(&mut self) {
        self.missing = if self.fresh { 0 } else { self.missing + 1 };
    }

    pub fn is_enabled(&self) -> bool {
        self.drive.status() == DriveStatus::Enabled
    }

    pub fn is_faulted(&self) -> bool {
        self.drive.status() == DriveStatus::Fault
    }

    /// The heartbeat is older than the drive's consumer time at `now_ns` (heartbeats before
    /// `running_since_ns` count as arriving then).
    pub fn heartbeat_lost(&self, now_ns: u64, running_since_ns: u64) -> bool {
        self.drive.heartbeat_timeout_ns().is_some_and(|t| {
            now_ns.saturating_sub(self.last_heartbeat_ns.max(running_since_ns)) > t
        })
    }

    /// Produces no torque, as far as the loop can tell: silent this cycle, or not powered.
    pub fn is_off(&self) -> bool {
        !self.fresh || !self.drive.is_powered()
    }
}
