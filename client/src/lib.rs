//! Client of microgripd: command grip openings, wait until settled, watch state, record
//! full-rate telemetry. Blocking waits sleep on iceoryx2 events (no core is burned).
//!
//! ```no_run
//! use microgrip_client::{Gripper, Mode};
//! use std::time::Duration;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut g = Gripper::connect("default")?;
//! g.set_mode(Mode::HacLac)?;
//! let ack = g.set_opening_um(95.0)?;          // symmetric: each arm closes 2.5 um
//! println!("applied at tick {}", ack.effective_tick);
//! let s = g.wait_settled(0.05, Duration::from_secs(1))?;
//! println!("opening {:.3} um", s.opening_um);
//! g.stop()?;                                  // ramp to 0 V, then off
//! # Ok(())
//! # }
//! ```

pub mod service;
pub mod wire;

pub use service::{ConnectError, IpcError, TelemetrySubscriber};
pub use wire::{
    Command, Mode, Reason, Reply, State, TELEMETRY_BATCH, TelemetryBatch, TelemetrySample,
};

use core::fmt;
use service::ClientPorts;
use std::time::{Duration, Instant};

/// How long a command may wait for the daemon's reply.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(2);
/// A state older than this, from a daemon whose process is gone, means the daemon is gone.
pub const STALE_STATE: Duration = Duration::from_millis(500);

/// Why an operation failed.
#[derive(Debug, Clone, PartialEq)]
pub enum ClientError {
    /// No daemon serves this gripper name.
    DaemonNotRunning(String),
    /// The daemon stopped answering and its process is gone (killed or exited).
    DaemonGone,
    /// The daemon refused the command; the loop keeps controlling as before.
    Rejected {
        reason: Reason,
    },
    /// Nothing happened in time (the daemon is alive).
    Timeout,
    Ipc(IpcError),
}

impl fmt::Display for ClientError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ClientError::DaemonNotRunning(n) => {
                write!(f, "no microgripd is running for gripper {n:?}")
            }
            ClientError::DaemonGone => write!(f, "the daemon is gone (its process ended)"),
            ClientError::Rejected { reason } => write!(f, "rejected: {}", reason.text()),
            ClientError::Timeout => write!(f, "timed out"),
            ClientError::Ipc(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for ClientError {}

impl From<IpcError> for ClientError {
    fn from(e: IpcError) -> Self {
        ClientError::Ipc(e)
    }
}

impl From<ConnectError> for ClientError {
    fn from(e: ConnectError) -> Self {
        match e {
            ConnectError::DaemonNotRunning(n) => ClientError::DaemonNotRunning(n),
            ConnectError::Ipc(e) => ClientError::Ipc(e),
        }
    }
}

/// An accepted command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ack {
    /// The control tick at which the command took effect.
    pub effective_tick: u64,
}

/// A connection to one gripper's daemon.
pub struct Gripper {
    ports: ClientPorts,
    next_id: u64,
    last: Option<State>,
    last_seen: Instant,
}

fn process_alive(pid: u32) -> bool {
    pid != 0
        && (unsafe { libc::kill(pid as libc::pid_t, 0) } == 0
            || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH))
}

impl Gripper {
    /// Connects to the daemon serving `gripper` and waits for its first state.
    pub fn connect(gripper: &str) -> Result<Self, ClientError> {
        let ports = ClientPorts::connect(gripper)?;
        let mut g = Gripper {
            ports,
            next_id: 1,
            last: None,
            last_seen: Instant::now(),
        };
        g.next_state(Duration::from_secs(2))?;
        Ok(g)
    }

    fn refresh(&mut self) -> Result<Option<State>, ClientError> {
        if let Some(s) = self.ports.latest_state()? {
            self.last = Some(s);
            self.last_seen = Instant::now();
            return Ok(Some(s));
        }
        Ok(None)
    }

    /// The daemon is gone when no state came for a while and its process no longer exists.
    fn check_alive(&self) -> Result<(), ClientError> {
        if self.last_seen.elapsed() >= STALE_STATE {
            match self.last {
                Some(s) if !process_alive(s.daemon_pid) => return Err(ClientError::DaemonGone),
                None => return Err(ClientError::Timeout),
                _ => {}
            }
        }
        Ok(())
    }

    /// The newest state (without waiting if one is already known).
    pub fn state(&mut self) -> Result<State, ClientError> {
        self.refresh()?;
        match self.last {
            Some(s) => {
                self.check_alive()?;
                Ok(s)
            }
            None => self.next_state(Duration::from_secs(1)),
        }
    }

    /// Blocks until a state newer than the last one seen arrives.
    pub fn next_state(&mut self, timeout: Duration) -> Result<State, ClientError> {
        let start = Instant::now();
        let seen = self.last.map(|s| s.tick);
        loop {
            if let Some(s) = self.refresh()?
                && Some(s.tick) != seen
            {
                return Ok(s);
            }
            self.check_alive()?;
            let left = timeout
                .checked_sub(start.elapsed())
                .ok_or(ClientError::Timeout)?;
            self.ports
                .wait_for_state_event(left.min(Duration::from_millis(100)))?;
        }
    }

    fn command(&mut self, mut c: Command) -> Result<Ack, ClientError> {
        c.id = self.next_id;
        self.next_id += 1;
        let pending = self.ports.send(c)?;
        let start = Instant::now();
        loop {
            if let Some(r) = ClientPorts::receive_reply(&pending)? {
                return if r.accepted {
                    Ok(Ack {
                        effective_tick: r.effective_tick,
                    })
                } else {
                    Err(ClientError::Rejected {
                        reason: Reason::from_code(r.reason),
                    })
                };
            }
            if start.elapsed() > REPLY_TIMEOUT {
                self.refresh()?;
                self.check_alive()?;
                return match self.last {
                    Some(s) if !process_alive(s.daemon_pid) => Err(ClientError::DaemonGone),
                    _ => Err(ClientError::Timeout),
                };
            }
            // The daemon answers within a few of its IPC polls (250 us); sleep, don't spin.
            std::thread::sleep(Duration::from_micros(100));
        }
    }

    /// Symmetric grip: both arms move to (rest gap - opening) / 2 at the configured speed.
    pub fn set_opening_um(&mut self, opening_um: f64) -> Result<Ack, ClientError> {
        self.command(Command {
            kind: wire::kind::SET_OPENING,
            opening_um,
            ..Command::default()
        })
    }

    /// Like [`Gripper::set_opening_um`] with a reference speed (um/s, per arm).
    pub fn move_opening_um(
        &mut self,
        opening_um: f64,
        speed_um_s: f64,
    ) -> Result<Ack, ClientError> {
        self.command(Command {
            kind: wire::kind::SET_OPENING,
            opening_um,
            speed_um_s,
            ..Command::default()
        })
    }

    /// Sets each arm's inward deflection (um).
    pub fn set_deflections_um(
        &mut self,
        left_um: f64,
        right_um: f64,
        speed_um_s: f64,
    ) -> Result<Ack, ClientError> {
        self.command(Command {
            kind: wire::kind::SET_DEFLECTIONS,
            left_um,
            right_um,
            speed_um_s,
            ..Command::default()
        })
    }

    pub fn set_mode(&mut self, mode: Mode) -> Result<Ack, ClientError> {
        self.set_mode_code(mode as u8)
    }

    /// Sends a raw mode code (codes outside [`Mode`] are rejected by the daemon).
    pub fn set_mode_code(&mut self, code: u8) -> Result<Ack, ClientError> {
        self.command(Command {
            kind: wire::kind::SET_MODE,
            mode: code,
            ..Command::default()
        })
    }

    /// Ramps both outputs to 0 V, then mode off.
    pub fn stop(&mut self) -> Result<Ack, ClientError> {
        self.command(Command {
            kind: wire::kind::STOP,
            ..Command::default()
        })
    }

    pub fn clear_fault(&mut self) -> Result<Ack, ClientError> {
        self.command(Command {
            kind: wire::kind::CLEAR_FAULT,
            ..Command::default()
        })
    }

    /// Sends any command as is (for tools and tests of the daemon's validation).
    pub fn send_raw(&mut self, c: Command) -> Result<Ack, ClientError> {
        self.command(c)
    }

    /// Waits until both references have reached their setpoints and the measured opening
    /// has stayed within `tolerance_um` of its setpoint for 10 ms.
    pub fn wait_settled(
        &mut self,
        tolerance_um: f64,
        timeout: Duration,
    ) -> Result<State, ClientError> {
        const HOLD: Duration = Duration::from_millis(10);
        let start = Instant::now();
        let mut inside_since: Option<Instant> = None;
        loop {
            let left = timeout
                .checked_sub(start.elapsed())
                .ok_or(ClientError::Timeout)?;
            let s = self.next_state(left)?;
            let shaped = s.left.reference_um == s.left.setpoint_um
                && s.right.reference_um == s.right.setpoint_um;
            if shaped && (s.opening_um - s.opening_setpoint_um).abs() <= tolerance_um {
                let since = *inside_since.get_or_insert_with(Instant::now);
                if since.elapsed() >= HOLD {
                    return Ok(s);
                }
            } else {
                inside_since = None;
            }
        }
    }

    /// A subscriber to full-rate telemetry (batches of [`TELEMETRY_BATCH`] ticks).
    pub fn telemetry(&self) -> Result<TelemetrySubscriber, ClientError> {
        Ok(self.ports.telemetry()?)
    }
}
