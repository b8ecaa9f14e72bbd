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
//! println!("opening {:.3} um", s.sample.opening_um);
//! g.stop()?;                                  // ramp to 0 V, then off
//! # Ok(())
//! # }
//! ```

pub mod error;
pub mod ports;
pub mod signals;
pub mod status;

pub mod cdr;
pub mod csv;
pub mod gaps;
#[cfg(feature = "mcap")]
pub mod mcap;
#[cfg(feature = "view")]
pub mod view;
pub use error::{ClientError, ConnectError, IpcError};
pub use microgrip_wire as wire;
pub use microgrip_wire::{
    Arm, ArmSample, Command, CommandKind, Fault, FaultCode, Mode, Reason, Reply, Shaping, State,
    TELEMETRY_BATCH, TelemetryBatch, TelemetrySample, WIRE_VERSION,
};
pub use ports::{TELEMETRY_BUFFER, TelemetrySubscriber, gripper_names, notify_stop};

use ports::ClientPorts;
use std::time::{Duration, Instant};

/// How long `connect` waits for the daemon's first state.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(2);

/// How long a command may wait for the daemon's reply while the daemon is alive.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(2);
/// The liveness bound: while its loop runs the daemon publishes a new state every IPC cycle
/// (at most every few milliseconds even under load); no new state for this long means the
/// daemon is gone (killed, exited, hung, stopped or a zombie), and every wait (a command in
/// flight included) ends with [`ClientError::DaemonGone`] within this bound plus one poll.
/// The silence is counted from the later of the last new state and the start of the call,
/// so a daemon that was stopped and resumed is alive again for the next call.
pub const LIVENESS_BOUND: Duration = Duration::from_millis(500);

/// An accepted command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ack {
    /// The control tick at which the command took effect.
    pub effective_tick: u64,
    /// CLOCK_MONOTONIC (ns): when this client had sent the request and notified the daemon,
    /// when the daemon's IPC thread took it, and when it handed it to the control thread.
    /// With the effective tick's `time_ns` in telemetry: where a command's latency goes.
    pub sent_ns: u64,
    pub received_ns: u64,
    pub handed_ns: u64,
}

/// A settled grip ([`Gripper::wait_settled_after`]): the state that ended the wait and the
/// settling time of the command.
#[derive(Clone, Copy, Debug)]
pub struct Settled {
    pub state: State,
    /// The tick from which the opening stayed within the tolerance.
    pub inside_from_tick: u64,
    /// Ticks from the command's effective tick to `inside_from_tick`, and that in seconds
    /// (ticks over the loop's rate: the loop's own time).
    pub settling_ticks: u64,
    pub settling_s: f64,
}

/// CLOCK_MONOTONIC in ns (the daemon's clock for `time_ns` and the `Ack` times).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer; CLOCK_MONOTONIC is
    // always available on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// A connection to one gripper's daemon.
pub struct Gripper {
    name: String,
    ports: ClientPorts,
    next_id: u64,
    last: Option<State>,
    /// When a state with a new `published_ns` last arrived (the daemon's heartbeat).
    last_fresh: Instant,
}

impl Gripper {
    /// The gripper's name, as connected to.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Connects to the daemon serving `gripper` and waits for its first state.
    pub fn connect(gripper: &str) -> Result<Self, ClientError> {
        let ports = ClientPorts::connect(gripper)?;
        let mut g = Gripper {
            name: gripper.to_string(),
            ports,
            next_id: 1,
            last: None,
            last_fresh: Instant::now(),
        };
        // A daemon that just created its services may still be setting up real time and
        // its backend: wait for its first state up to the connect timeout.
        match g.next_state(CONNECT_TIMEOUT) {
            Ok(_) => Ok(g),
            Err(ClientError::Timeout) => Err(ClientError::DaemonGone(format!(
                "no first state within {} ms: the daemon is starting slowly or hangs",
                CONNECT_TIMEOUT.as_millis()
            ))),
            Err(e) => Err(e),
        }
    }

    fn refresh(&mut self) -> Result<Option<State>, ClientError> {
        if let Some(s) = self.ports.latest_state()? {
            if self.last.is_none_or(|l| l.published_ns != s.published_ns) {
                self.last_fresh = Instant::now();
            }
            self.last = Some(s);
            return Ok(Some(s));
        }
        Ok(None)
    }

    /// The daemon is gone when its heartbeat (new states) stopped for [`LIVENESS_BOUND`], both
    /// before the last new state and since `call` began. Before its first state there is no
    /// heartbeat to miss: the caller's timeout applies.
    fn check_alive(&self, call: Instant) -> Result<(), ClientError> {
        if self.last.is_none() {
            return Ok(());
        }
        let quiet = self.last_fresh.elapsed().min(call.elapsed());
        if quiet >= LIVENESS_BOUND {
            return Err(ClientError::DaemonGone(format!(
                "no new state for {} ms (liveness bound {} ms): the daemon was killed, exited, hangs or is stopped",
                quiet.as_millis(),
                LIVENESS_BOUND.as_millis()
            )));
        }
        Ok(())
    }

    /// The newest state (without waiting if one is already known and fresh).
    pub fn state(&mut self) -> Result<State, ClientError> {
        self.refresh()?;
        match self.last {
            // Fresh: no need to wait.
            Some(s) if self.last_fresh.elapsed() < LIVENESS_BOUND => Ok(s),
            // Quiet for the bound already: wait for a new one (at most the bound again).
            _ => self.next_state(Duration::from_secs(1)),
        }
    }

    /// Blocks until a state newer than the last one seen arrives.
    pub fn next_state(&mut self, timeout: Duration) -> Result<State, ClientError> {
        let start = Instant::now();
        let seen = self.last.map(|s| s.sample.tick);
        loop {
            if let Some(s) = self.refresh()?
                && Some(s.sample.tick) != seen
            {
                return Ok(s);
            }
            self.check_alive(start)?;
            let left = timeout
                .checked_sub(start.elapsed())
                .ok_or(ClientError::Timeout)?;
            self.ports
                .wait_for_state_event(left.min(Duration::from_millis(50)))?;
        }
    }

    fn command(&mut self, mut c: Command) -> Result<Ack, ClientError> {
        c.id = self.next_id;
        self.next_id += 1;
        let pending = self.ports.send(c)?;
        let sent_ns = monotonic_ns();
        let start = Instant::now();
        let mut checked = Instant::now();
        loop {
            if let Some(r) = ClientPorts::receive_reply(&pending)? {
                return r
                    .outcome()
                    .map(|effective_tick| Ack {
                        effective_tick,
                        sent_ns,
                        received_ns: r.received_ns,
                        handed_ns: r.handed_ns,
                    })
                    .map_err(|detail| ClientError::Rejected {
                        reason: detail.reason,
                        detail,
                    });
            }
            // The heartbeat, every few milliseconds: a dead daemon ends the wait within the
            // liveness bound instead of the reply timeout.
            if checked.elapsed() >= Duration::from_millis(5) {
                self.refresh()?;
                self.check_alive(start)?;
                checked = Instant::now();
            }
            if start.elapsed() > REPLY_TIMEOUT {
                return Err(ClientError::Timeout);
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    }

    /// Symmetric grip: both arms move to (rest gap - opening) / 2 at the configured speed.
    pub fn set_opening_um(&mut self, opening_um: f64) -> Result<Ack, ClientError> {
        self.move_opening_um(opening_um, 0.0)
    }

    /// Like [`Gripper::set_opening_um`] with a reference speed (um/s, per arm; 0 = maximum).
    pub fn move_opening_um(
        &mut self,
        opening_um: f64,
        speed_um_s: f64,
    ) -> Result<Ack, ClientError> {
        self.move_opening_shaped_um(opening_um, speed_um_s, Shaping::Default)
    }

    /// Like [`Gripper::move_opening_um`], choosing the two-degree-of-freedom path for this
    /// motion: `On` (the planned trajectory and the feedforward; rejected with `BadShaping`
    /// when the daemon's config has none), `Off` (feedback alone) or `Default` (the mode's
    /// configured default). The choice holds until the next motion command or mode switch.
    pub fn move_opening_shaped_um(
        &mut self,
        opening_um: f64,
        speed_um_s: f64,
        shaping: Shaping,
    ) -> Result<Ack, ClientError> {
        self.command(Command {
            kind: CommandKind::SetOpening.code(),
            opening_um,
            speed_um_s,
            shaping: shaping.code(),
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
            kind: CommandKind::SetDeflections.code(),
            left_um,
            right_um,
            speed_um_s,
            ..Command::default()
        })
    }

    pub fn set_mode(&mut self, mode: Mode) -> Result<Ack, ClientError> {
        self.set_mode_code(mode.code())
    }

    /// Sends a raw mode code (codes outside [`Mode`] are rejected by the daemon).
    pub fn set_mode_code(&mut self, code: u8) -> Result<Ack, ClientError> {
        self.command(Command {
            kind: CommandKind::SetMode.code(),
            mode: code,
            ..Command::default()
        })
    }

    /// Ramps both outputs to 0 V, then mode off. A stop while stopping keeps the running ramp.
    /// The stop goes through the `stop` event first ([`notify_stop`]), which the daemon's
    /// control thread acts on whatever its IPC thread does, then as a command for the
    /// acknowledgement: an error here may mean only that no acknowledgement came.
    pub fn stop(&mut self) -> Result<Ack, ClientError> {
        let _ = notify_stop(self.ports.gripper());
        self.command(Command {
            kind: CommandKind::Stop.code(),
            ..Command::default()
        })
    }

    /// Clears a fault: the daemon stays in mode off at 0 V and accepts commands again.
    pub fn clear_fault(&mut self) -> Result<Ack, ClientError> {
        self.command(Command {
            kind: CommandKind::ClearFault.code(),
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
        self.wait_inside(tolerance_um, timeout).map(|(s, _)| s)
    }

    /// [`Gripper::wait_settled`] for the command `ack` answered, with the settling time: from
    /// the tick the command took effect to the first tick of the stay within `tolerance_um`
    /// that ended the wait (seen in the state, so to within its publication interval, about
    /// 1 ms; full-rate telemetry has every tick).
    pub fn wait_settled_after(
        &mut self,
        ack: &Ack,
        tolerance_um: f64,
        timeout: Duration,
    ) -> Result<Settled, ClientError> {
        let (state, inside_from_tick) = self.wait_inside(tolerance_um, timeout)?;
        let ticks = inside_from_tick.saturating_sub(ack.effective_tick);
        Ok(Settled {
            state,
            inside_from_tick,
            settling_ticks: ticks,
            settling_s: ticks as f64 / state.rate_hz.max(1) as f64,
        })
    }

    /// The settled state and the tick at which the final stay inside the band began.
    fn wait_inside(
        &mut self,
        tolerance_um: f64,
        timeout: Duration,
    ) -> Result<(State, u64), ClientError> {
        const HOLD: Duration = Duration::from_millis(10);
        let start = Instant::now();
        let mut inside_since: Option<(Instant, u64)> = None;
        loop {
            let left = timeout
                .checked_sub(start.elapsed())
                .ok_or(ClientError::Timeout)?;
            let s = self.next_state(left)?;
            let t = &s.sample;
            let shaped = t.left.reference_um == t.left.setpoint_um
                && t.right.reference_um == t.right.setpoint_um;
            if shaped && (t.opening_um - t.opening_setpoint_um).abs() <= tolerance_um {
                let (since, tick) = *inside_since.get_or_insert_with(|| (Instant::now(), t.tick));
                if since.elapsed() >= HOLD {
                    return Ok((s, tick));
                }
            } else {
                inside_since = None;
            }
        }
    }

    /// A subscriber to full-rate telemetry (batches of [`TELEMETRY_BATCH`] ticks), returned
    /// once it is connected (its first batch arrived, within [`CONNECT_TIMEOUT`]): every tick
    /// from then on reaches it, so a command sent after this call takes effect in a tick it
    /// sees.
    pub fn telemetry(&self) -> Result<TelemetrySubscriber, ClientError> {
        let sub = self.ports.telemetry()?;
        if sub.wait_connected(CONNECT_TIMEOUT)? {
            Ok(sub)
        } else {
            Err(ClientError::Timeout)
        }
    }
}
