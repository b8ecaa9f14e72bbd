//! The wire contract between microgripd and its clients: `#[repr(C)]`, zero-copy, with
//! stable type names (other languages must use the same names and layouts).

use iceoryx2::prelude::*;

/// Samples per telemetry message (3.2 ms at 20 kHz).
pub const TELEMETRY_BATCH: usize = 64;

/// Control modes; the codes are the wire encoding and match `microgrip_control::arm::Mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Mode {
    Off = 0,
    OpenLoop = 1,
    Ppf = 2,
    HacLac = 3,
    Rst = 4,
}

impl Mode {
    pub const ALL: [Mode; 5] = [
        Mode::Off,
        Mode::OpenLoop,
        Mode::Ppf,
        Mode::HacLac,
        Mode::Rst,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Mode::Off => "off",
            Mode::OpenLoop => "open-loop",
            Mode::Ppf => "ppf",
            Mode::HacLac => "hac-lac",
            Mode::Rst => "rst",
        }
    }

    pub fn from_code(c: u8) -> Option<Mode> {
        Mode::ALL.get(c as usize).copied()
    }

    pub fn from_name(s: &str) -> Option<Mode> {
        Mode::ALL.iter().copied().find(|m| m.name() == s)
    }
}

/// One arm in one tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("microgrip::ArmSample")]
pub struct ArmSample {
    /// Commanded inward deflection (um).
    pub setpoint_um: f64,
    /// Shaped (rate-limited) reference the controller tracks (um).
    pub reference_um: f64,
    /// Measured deflection, through the sensor and F(s) (um).
    pub measured_um: f64,
    /// Piezo voltage commanded (V, after voltage and slew limits).
    pub command_v: f64,
}

/// The latest state, published as a latest-value service.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("microgrip::State")]
pub struct State {
    pub tick: u64,
    /// CLOCK_MONOTONIC of the tick's wake-up (ns).
    pub time_ns: u64,
    pub rate_hz: u32,
    pub daemon_pid: u32,
    /// `Mode` code.
    pub mode: u8,
    /// True when every required real-time part is active (see `rt_flags`).
    pub realtime: bool,
    pub fault: u32,
    /// Bit set of the active real-time parts (mlockall 1, prefault 2, affinity 4,
    /// SCHED_FIFO 8, timer slack 16, cpu_dma_latency 32).
    pub rt_flags: u32,
    pub cpu: u32,
    pub left: ArmSample,
    pub right: ArmSample,
    /// Measured grip opening and its setpoint (um).
    pub opening_um: f64,
    pub opening_setpoint_um: f64,
    pub rest_gap_um: f64,
    /// Missed periods (each skipped deadline counts one).
    pub missed_periods: u64,
    pub lateness_p50_ns: u64,
    pub lateness_p99_ns: u64,
    pub lateness_p999_ns: u64,
    pub lateness_max_ns: u64,
    pub compute_last_ns: u64,
    pub compute_max_ns: u64,
    pub commands_accepted: u64,
    pub commands_rejected: u64,
    /// Tick samples the control thread could not hand to the IPC thread (its ring was full).
    pub samples_dropped: u64,
}

/// One tick of telemetry.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("microgrip::TelemetrySample")]
pub struct TelemetrySample {
    pub tick: u64,
    /// CLOCK_MONOTONIC of the tick's wake-up (ns). Ticks skipped after a missed period leave
    /// a gap in `tick` and in time alike.
    pub time_ns: u64,
    pub mode: u8,
    pub fault: u32,
    pub left: ArmSample,
    pub right: ArmSample,
    pub opening_um: f64,
}

/// Consecutive ticks, numbered: a subscriber that sees `seq` jump lost messages.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("microgrip::TelemetryBatch")]
pub struct TelemetryBatch {
    pub seq: u64,
    pub count: u32,
    pub samples: [TelemetrySample; TELEMETRY_BATCH],
}

impl Default for TelemetryBatch {
    fn default() -> Self {
        TelemetryBatch {
            seq: 0,
            count: 0,
            samples: [TelemetrySample::default(); TELEMETRY_BATCH],
        }
    }
}

/// Command kinds.
pub mod kind {
    pub const SET_OPENING: u8 = 1;
    pub const SET_DEFLECTIONS: u8 = 2;
    pub const SET_MODE: u8 = 3;
    pub const STOP: u8 = 4;
    pub const CLEAR_FAULT: u8 = 5;
}

/// A request to the daemon.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("microgrip::Command")]
pub struct Command {
    /// Chosen by the client, echoed in the reply.
    pub id: u64,
    pub kind: u8,
    /// `Mode` code for SET_MODE.
    pub mode: u8,
    pub opening_um: f64,
    pub left_um: f64,
    pub right_um: f64,
    /// Reference speed (um/s) for this move; 0 means the configured maximum.
    pub speed_um_s: f64,
}

/// Why a command was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Reason {
    None = 0,
    NotFinite = 1,
    OutOfRange = 2,
    UnknownMode = 3,
    UnknownCommand = 4,
    Faulted = 5,
    BadSpeed = 6,
    Busy = 7,
    ShuttingDown = 8,
}

impl Reason {
    pub fn from_code(c: u8) -> Reason {
        use Reason::*;
        [
            None,
            NotFinite,
            OutOfRange,
            UnknownMode,
            UnknownCommand,
            Faulted,
            BadSpeed,
            Busy,
            ShuttingDown,
        ]
        .get(c as usize)
        .copied()
        .unwrap_or(UnknownCommand)
    }

    pub fn text(self) -> &'static str {
        match self {
            Reason::None => "accepted",
            Reason::NotFinite => "a value is NaN or infinite",
            Reason::OutOfRange => "beyond the configured stroke",
            Reason::UnknownMode => "unknown mode",
            Reason::UnknownCommand => "unknown command",
            Reason::Faulted => "the daemon is in a fault state (clear the fault first)",
            Reason::BadSpeed => "speed must be > 0 and at most the configured maximum",
            Reason::Busy => "the command queue to the control loop is full",
            Reason::ShuttingDown => "the daemon is shutting down",
        }
    }
}

/// The daemon's answer.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("microgrip::Reply")]
pub struct Reply {
    pub id: u64,
    pub accepted: bool,
    /// `Reason` code (0 when accepted).
    pub reason: u8,
    /// The tick at which the command took effect (0 if rejected).
    pub effective_tick: u64,
}
