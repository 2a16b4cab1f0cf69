//! The CAN I/O the driver loop uses: a [`Transport`] trait and its SocketCAN CAN_RAW
//! implementation with kernel receive filters and error frames.
//!
//! The socket is non-blocking; [`Transport::recv`] waits with `ppoll` until an absolute
//! CLOCK_MONOTONIC deadline, so the loop never blocks past its own deadline. Neither call
//! allocates.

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
}

/// A CAN_RAW socket on one interface.
#[derive(Debug)]
pub struct SocketTransport {
    socket: CanSocket,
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
            send_retry_ns: 2_000_000,
        })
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
}
