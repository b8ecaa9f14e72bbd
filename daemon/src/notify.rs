//! The systemd notify protocol (sd_notify(3)), without libsystemd: newline-separated
//! `KEY=VALUE` datagrams to the Unix socket named by `NOTIFY_SOCKET` (a path, or `@name` in
//! the abstract namespace). `READY=1` once the real-time set-up, the backend and the services
//! are up; `STATUS=` with mode, fault and missed periods; `WATCHDOG=1` only while the control
//! loop's tick counter moves; `STOPPING=1` when the final ramp starts.
//!
//! Outside systemd (no `NOTIFY_SOCKET`) every call is a no-op.

use std::os::unix::net::UnixDatagram;
use std::time::Duration;

/// The connection to the service manager, if there is one.
pub struct Notifier {
    socket: Option<(UnixDatagram, std::os::unix::net::SocketAddr)>,
    watchdog: Option<Duration>,
}

/// Why `NOTIFY_SOCKET` cannot be used (the daemon says so and runs without).
#[derive(Debug, thiserror::Error)]
pub enum NotifyError {
    #[error("NOTIFY_SOCKET={0:?}: {1}")]
    Socket(String, std::io::Error),
    #[error("WATCHDOG_USEC={0:?} is not a positive number of microseconds")]
    Watchdog(String),
}

impl Notifier {
    /// From the environment systemd sets: `NOTIFY_SOCKET`, `WATCHDOG_USEC` and (when set)
    /// `WATCHDOG_PID`, which must be this process for the watchdog to apply.
    pub fn from_env() -> Result<Notifier, NotifyError> {
        let watchdog = match std::env::var("WATCHDOG_USEC") {
            Err(_) => None,
            Ok(v) => {
                let for_me = std::env::var("WATCHDOG_PID")
                    .ok()
                    .is_none_or(|p| p.trim() == std::process::id().to_string());
                let us: u64 = v
                    .trim()
                    .parse()
                    .ok()
                    .filter(|&u| u > 0)
                    .ok_or_else(|| NotifyError::Watchdog(v.clone()))?;
                for_me.then(|| Duration::from_micros(us))
            }
        };
        let socket = match std::env::var("NOTIFY_SOCKET") {
            Err(_) => None,
            Ok(path) => {
                let addr = socket_addr(&path).map_err(|e| NotifyError::Socket(path.clone(), e))?;
                let sock =
                    UnixDatagram::unbound().map_err(|e| NotifyError::Socket(path.clone(), e))?;
                Some((sock, addr))
            }
        };
        Ok(Notifier { socket, watchdog })
    }

    /// A notifier that sends nothing.
    pub fn none() -> Notifier {
        Notifier {
            socket: None,
            watchdog: None,
        }
    }

    pub fn is_active(&self) -> bool {
        self.socket.is_some()
    }

    /// The watchdog period systemd expects heartbeats within, if any.
    pub fn watchdog(&self) -> Option<Duration> {
        self.watchdog.filter(|_| self.socket.is_some())
    }

    /// Sends `state` (one or more `KEY=VALUE` lines). Errors are returned, not hidden: the
    /// caller reports a lost notification once.
    pub fn send(&self, state: &str) -> std::io::Result<()> {
        match &self.socket {
            None => Ok(()),
            Some((sock, addr)) => sock.send_to_addr(state.as_bytes(), addr).map(|_| ()),
        }
    }
}

fn socket_addr(path: &str) -> std::io::Result<std::os::unix::net::SocketAddr> {
    if let Some(name) = path.strip_prefix('@') {
        use std::os::linux::net::SocketAddrExt;
        std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes())
    } else if path.starts_with('/') {
        std::os::unix::net::SocketAddr::from_pathname(path)
    } else {
        Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "neither an absolute path nor @abstract",
        ))
    }
}

/// What the supervisor decides each period: a heartbeat only when the loop advanced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
/// The watchdog's evidence that the daemon works: both the control loop's tick counter and
/// the IPC thread's cycle counter moved since the last beat. A stalled loop, or an IPC thread
/// stopped alone (issue #21: `WATCHDOG=1` kept coming while clients saw the daemon gone), goes
/// unheard, and systemd restarts the daemon.
pub struct Heartbeat {
    last: (u64, u64),
}

impl Heartbeat {
    pub fn new(ticks: u64, ipc_cycles: u64) -> Self {
        Heartbeat {
            last: (ticks, ipc_cycles),
        }
    }

    /// True when both counters moved since the last call: send `WATCHDOG=1`.
    pub fn advanced(&mut self, ticks: u64, ipc_cycles: u64) -> bool {
        let moved = ticks != self.last.0 && ipc_cycles != self.last.1;
        self.last = (ticks, ipc_cycles);
        moved
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_heartbeat_needs_both_counters_to_move() {
        let mut h = Heartbeat::new(10, 5);
        assert!(!h.advanced(10, 5));
        assert!(h.advanced(11, 6));
        assert!(!h.advanced(12, 6), "the IPC thread stopped");
        assert!(!h.advanced(12, 7), "the loop stopped");
        assert!(h.advanced(13, 8));
    }

    #[test]
    fn sends_to_a_path_socket() {
        let dir = std::env::temp_dir().join(format!("notify-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("sock");
        let rx = UnixDatagram::bind(&path).unwrap();
        let n = Notifier {
            socket: Some((
                UnixDatagram::unbound().unwrap(),
                socket_addr(path.to_str().unwrap()).unwrap(),
            )),
            watchdog: None,
        };
        n.send("READY=1\nSTATUS=up").unwrap();
        let mut buf = [0u8; 64];
        let k = rx.recv(&mut buf).unwrap();
        assert_eq!(&buf[..k], b"READY=1\nSTATUS=up");
        let _ = std::fs::remove_dir_all(dir);
        assert!(socket_addr("relative").is_err());
    }
}
