//! The CAN I/O the driver loop uses: a [`Transport`] trait and its SocketCAN CAN_RAW
//! implementation with kernel receive filters and error frames.
//!
//! The socket is non-blocking; [`Transport::recv`] waits with `ppoll` until an absolute
//! CLOCK_MONOTONIC deadline, so the loop never blocks past its own deadline. Neither call
//! allocates. [`Transport::restart`] is the recovery after bus-off (netlink for SocketCAN);
//! the driver decides when to call it.

use std::io;
use std::os::fd::AsRawFd;

use socketcan::{CanFilter, CanFrame, CanSocket, Socket, SocketOptions};

use crate::rt::monotonic_ns;

/// Frame I/O with deadlines.
pub trait Transport {
    /// Sends one frame; a full transmit queue is retried briefly, then reported as
    /// `WouldBlock`.
    fn send(&mut self, frame: &CanFrame) -> io::Result<()>;
    /// The next received frame, waiting until CLOCK_MONOTONIC `deadline_ns` at most;
    /// `Ok(None)` at the deadline. A deadline in the past only drains what is queued.
    fn recv(&mut self, deadline_ns: u64) -> io::Result<Option<CanFrame>>;
    /// Restarts the CAN controller after bus-off. Unsupported by default.
    fn restart(&mut self) -> io::Result<()> {
        Err(io::ErrorKind::Unsupported.into())
    }
}

/// An I/O error reduced to what is `Copy` and needs no allocation: its kind and, where the
/// system reported one, the OS error code (its message is the OS's text for that code).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct IoFailure {
    /// The error's kind.
    pub kind: io::ErrorKind,
    /// The OS error code (errno), if any.
    pub os_error: Option<i32>,
}

impl From<&io::Error> for IoFailure {
    fn from(e: &io::Error) -> IoFailure {
        IoFailure {
            kind: e.kind(),
            os_error: e.raw_os_error(),
        }
    }
}

impl From<IoFailure> for io::Error {
    fn from(f: IoFailure) -> io::Error {
        match f.os_error {
            Some(code) => io::Error::from_raw_os_error(code),
            None => f.kind.into(),
        }
    }
}

impl std::fmt::Display for IoFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", io::Error::from(*self))
    }
}

/// A CAN_RAW socket on one interface.
#[derive(Debug)]
pub struct SocketTransport {
    socket: CanSocket,
    iface: String,
    /// How long a send may retry a full queue (ns).
    pub send_retry_ns: u64,
}

impl SocketTransport {
    /// Opens `iface` admitting only standard data frames with the given IDs (kernel
    /// filters; an empty list admits nothing but error frames), plus every error frame.
    pub fn open(iface: &str, receive_ids: &[u16]) -> io::Result<SocketTransport> {
        let socket = CanSocket::open(iface).map_err(|e| {
            io::Error::new(e.kind(), format!("cannot open CAN interface {iface}: {e}"))
        })?;
        let mask = libc::CAN_SFF_MASK | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG;
        if receive_ids.is_empty() {
            socket.set_filter_drop_all()?;
        } else {
            let filters: Vec<CanFilter> = receive_ids
                .iter()
                .map(|&id| CanFilter::new(id as u32, mask))
                .collect();
            socket.set_filters(&filters)?;
        }
        socket.set_error_filter_accept_all()?;
        socket.set_nonblocking(true)?;
        Ok(SocketTransport {
            socket,
            iface: iface.into(),
            send_retry_ns: 2_000_000,
        })
    }

    /// The interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// The socket, e.g. for its file descriptor.
    pub fn socket(&self) -> &CanSocket {
        &self.socket
    }
}

fn is_full(e: &io::Error) -> bool {
    e.kind() == io::ErrorKind::WouldBlock || e.raw_os_error() == Some(libc::ENOBUFS)
}

/// Waits until `fd` is readable or `deadline_ns` passes. Returns false on timeout.
fn wait_readable(fd: i32, deadline_ns: u64) -> io::Result<bool> {
    let now = monotonic_ns();
    if now >= deadline_ns {
        return Ok(false);
    }
    let left = deadline_ns - now;
    let ts = libc::timespec {
        tv_sec: (left / 1_000_000_000) as libc::time_t,
        tv_nsec: (left % 1_000_000_000) as libc::c_long,
    };
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd, valid timespec, no signal mask change.
    let r = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
    if r < 0 {
        let e = io::Error::last_os_error();
        return if e.kind() == io::ErrorKind::Interrupted {
            Ok(true)
        } else {
            Err(e)
        };
    }
    Ok(r > 0)
}

impl Transport for SocketTransport {
    fn send(&mut self, frame: &CanFrame) -> io::Result<()> {
        let mut until = 0;
        loop {
            match self.socket.write_frame(frame) {
                Err(e) if is_full(&e) => {
                    let now = monotonic_ns();
                    if until == 0 {
                        until = now + self.send_retry_ns;
                    } else if now >= until {
                        return Err(io::ErrorKind::WouldBlock.into());
                    }
                    std::thread::yield_now();
                }
                other => return other,
            }
        }
    }

    fn recv(&mut self, deadline_ns: u64) -> io::Result<Option<CanFrame>> {
        loop {
            match self.socket.read_frame() {
                Ok(f) => return Ok(Some(f)),
                Err(e)
                    if e.kind() == io::ErrorKind::WouldBlock
                        || e.kind() == io::ErrorKind::Interrupted =>
                {
                    if !wait_readable(self.socket.as_raw_fd(), deadline_ns)? {
                        return Ok(None);
                    }
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// `ip link set IFACE type can restart` through netlink (needs CAP_NET_ADMIN and a real
    /// controller in bus-off; vcan refuses it).
    fn restart(&mut self) -> io::Result<()> {
        socketcan::CanInterface::open(&self.iface)
            .and_then(|i| i.restart())
            .map_err(|e| match e {
                socketcan::Error::Io(e) => e,
                socketcan::Error::Nl(n) => match n.errno() {
                    Some(code) => io::Error::from_raw_os_error(code),
                    None => io::Error::other(n.to_string()),
                },
                other => io::Error::other(other.to_string()),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn io_failure_keeps_kind_and_os_error() {
        let e = io::Error::from_raw_os_error(libc::ENETDOWN);
        let f = IoFailure::from(&e);
        assert_eq!(f.kind, e.kind());
        assert_eq!(f.os_error, Some(libc::ENETDOWN));
        assert_eq!(f.to_string(), e.to_string());
        let g = IoFailure::from(&io::Error::new(io::ErrorKind::TimedOut, "x"));
        assert_eq!((g.kind, g.os_error), (io::ErrorKind::TimedOut, None));
        assert_eq!(io::Error::from(g).kind(), io::ErrorKind::TimedOut);
    }
}
