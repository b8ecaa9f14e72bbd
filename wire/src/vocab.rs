//! The vocabulary: every code that crosses a process boundary or appears in the state, defined
//! once. Decoding is total: a code this build does not know (a newer daemon) decodes to an
//! `Unknown` value that prints as unknown, never to another meaning.

use core::fmt;

/// Control mode of both arms. The discriminants are the wire encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum Mode {
    /// The command ramps to 0 V (at the stop ramp rate) and stays there.
    #[default]
    Off = 0,
    /// Feed-through: U = r / alpha0 (no feedback), with limits.
    OpenLoop = 1,
    /// PPF damping only, with a static feed-forward for the setpoint.
    Ppf = 2,
    /// PPF inner loop + integral HAC outer loop (the paper's section V).
    HacLac = 3,
    /// RST robust pole placement (the paper's section VI).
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

    pub const fn code(self) -> u8 {
        self as u8
    }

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

    #[cfg(feature = "std")]
    /// The names, for messages ("off, open-loop, ppf, hac-lac, rst").
    pub fn names() -> String {
        Mode::ALL.map(Mode::name).join(", ")
    }

    /// Modes with integral action track the setpoint without static error.
    pub fn has_integral_action(self) -> bool {
        matches!(self, Mode::HacLac | Mode::Rst)
    }

    /// Modes that close a loop on the measurement.
    pub fn is_closed_loop(self) -> bool {
        matches!(self, Mode::Ppf | Mode::HacLac | Mode::Rst)
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(feature = "std")]
impl core::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Mode::from_name(s).ok_or_else(|| {
            format!(
                "unknown mode {} (expected one of {})",
                crate::services::quote_prefix(s, 40),
                Mode::names()
            )
        })
    }
}

#[cfg(feature = "std")]
/// A mode code as read from the wire: known, or a code this build does not know.
pub fn mode_name(code: u8) -> String {
    match Mode::from_code(code) {
        Some(m) => m.name().to_string(),
        None => format!("unknown mode {code}"),
    }
}

/// One of the two arms. Wire encoding in [`Fault`]: 0 none (both or neither), 1 left, 2 right.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Arm {
    Left,
    Right,
}

impl Arm {
    pub const BOTH: [Arm; 2] = [Arm::Left, Arm::Right];

    pub fn index(self) -> usize {
        match self {
            Arm::Left => 0,
            Arm::Right => 1,
        }
    }

    pub fn from_index(i: usize) -> Arm {
        if i == 0 { Arm::Left } else { Arm::Right }
    }

    pub fn name(self) -> &'static str {
        match self {
            Arm::Left => "left",
            Arm::Right => "right",
        }
    }

    pub const fn code(self) -> u8 {
        match self {
            Arm::Left => 1,
            Arm::Right => 2,
        }
    }

    pub fn from_code(c: u8) -> Option<Arm> {
        match c {
            1 => Some(Arm::Left),
            2 => Some(Arm::Right),
            _ => None,
        }
    }
}

impl fmt::Display for Arm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why the daemon drove the outputs safe. Code 0 on the wire means no fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FaultCode {
    /// The sensor reading left its valid range, or reads failed, for too many ticks.
    StaleSample,
    /// The backend could not read an input (device gone, I/O error); `detail` is the errno.
    IoRead,
    /// The backend could not write an output; `detail` is the errno.
    IoWrite,
    /// Too many consecutive missed periods.
    Overrun,
    /// The measured deflection left the configured stroke plus its margin.
    StrokeExceeded,
    /// The command stayed at a voltage or slew limit for longer than allowed.
    Saturated,
    /// A code this build does not know (a newer daemon).
    Unknown(u16),
}

impl FaultCode {
    pub const KNOWN: [FaultCode; 6] = [
        FaultCode::StaleSample,
        FaultCode::IoRead,
        FaultCode::IoWrite,
        FaultCode::Overrun,
        FaultCode::StrokeExceeded,
        FaultCode::Saturated,
    ];

    #[inline]
    pub const fn code(self) -> u16 {
        match self {
            FaultCode::StaleSample => 1,
            FaultCode::IoRead => 2,
            FaultCode::IoWrite => 3,
            FaultCode::Overrun => 4,
            FaultCode::StrokeExceeded => 5,
            FaultCode::Saturated => 6,
            FaultCode::Unknown(c) => c,
        }
    }

    /// `None` for 0 (no fault).
    pub fn from_code(c: u16) -> Option<FaultCode> {
        match c {
            0 => None,
            _ => Some(
                FaultCode::KNOWN
                    .iter()
                    .copied()
                    .find(|f| f.code() == c)
                    .unwrap_or(FaultCode::Unknown(c)),
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            FaultCode::StaleSample => "stale-sample",
            FaultCode::IoRead => "io-read",
            FaultCode::IoWrite => "io-write",
            FaultCode::Overrun => "overrun",
            FaultCode::StrokeExceeded => "stroke-exceeded",
            FaultCode::Saturated => "saturated",
            FaultCode::Unknown(_) => "unknown",
        }
    }
}

/// A fault as the state reports it: what, on which arm (if one), and a detail code (the
/// errno of an I/O fault, 0 otherwise).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Fault {
    pub code: FaultCode,
    pub arm: Option<Arm>,
    pub detail: i32,
}

impl Fault {
    pub fn new(code: FaultCode, arm: Option<Arm>) -> Fault {
        Fault {
            code,
            arm,
            detail: 0,
        }
    }

    pub fn with_detail(self, detail: i32) -> Fault {
        Fault { detail, ..self }
    }

    /// Decodes the wire fields (`code` 0 is no fault; an unknown arm code reads as none).
    pub fn decode(code: u16, arm: u8, detail: i32) -> Option<Fault> {
        FaultCode::from_code(code).map(|code| Fault {
            code,
            arm: Arm::from_code(arm),
            detail,
        })
    }

    /// The wire fields `(code, arm, detail)`.
    #[inline]
    pub fn encode(f: Option<Fault>) -> (u16, u8, i32) {
        match f {
            None => (0, 0, 0),
            Some(f) => (f.code.code(), f.arm.map_or(0, Arm::code), f.detail),
        }
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.code {
            FaultCode::Unknown(c) => write!(f, "unknown fault {c}")?,
            known => f.write_str(known.name())?,
        }
        if let Some(a) = self.arm {
            write!(f, " ({a})")?;
        }
        if self.detail != 0 {
            match self.code {
                #[cfg(feature = "std")]
                FaultCode::IoRead | FaultCode::IoWrite => {
                    write!(f, ": {}", std::io::Error::from_raw_os_error(self.detail))?
                }
                _ => write!(f, ": detail {}", self.detail)?,
            }
        }
        Ok(())
    }
}

/// Why a command was rejected. Code 0 on the wire means accepted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Reason {
    NotFinite,
    OutOfRange,
    UnknownMode,
    UnknownCommand,
    Faulted,
    BadSpeed,
    Busy,
    ShuttingDown,
    BadShaping,
    /// A motion while the loop is off (after `stop`, a fault, or at start in mode off): it
    /// would change the setpoint and move nothing.
    ModeOff,
    /// A code this build does not know (a newer daemon).
    Unknown(u8),
}

impl Reason {
    pub const KNOWN: [Reason; 10] = [
        Reason::NotFinite,
        Reason::OutOfRange,
        Reason::UnknownMode,
        Reason::UnknownCommand,
        Reason::Faulted,
        Reason::BadSpeed,
        Reason::Busy,
        Reason::ShuttingDown,
        Reason::BadShaping,
        Reason::ModeOff,
    ];

    pub const fn code(self) -> u8 {
        match self {
            Reason::NotFinite => 1,
            Reason::OutOfRange => 2,
            Reason::UnknownMode => 3,
            Reason::UnknownCommand => 4,
            Reason::Faulted => 5,
            Reason::BadSpeed => 6,
            Reason::Busy => 7,
            Reason::ShuttingDown => 8,
            Reason::BadShaping => 9,
            Reason::ModeOff => 10,
            Reason::Unknown(c) => c,
        }
    }

    /// `None` for 0 (accepted).
    pub fn from_code(c: u8) -> Option<Reason> {
        match c {
            0 => None,
            _ => Some(
                Reason::KNOWN
                    .iter()
                    .copied()
                    .find(|r| r.code() == c)
                    .unwrap_or(Reason::Unknown(c)),
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Reason::NotFinite => "not-finite",
            Reason::OutOfRange => "out-of-range",
            Reason::UnknownMode => "unknown-mode",
            Reason::UnknownCommand => "unknown-command",
            Reason::Faulted => "faulted",
            Reason::BadSpeed => "bad-speed",
            Reason::Busy => "busy",
            Reason::ShuttingDown => "shutting-down",
            Reason::BadShaping => "bad-shaping",
            Reason::ModeOff => "mode-off",
            Reason::Unknown(_) => "unknown",
        }
    }

    /// What the reason means, for a person (a code this build does not know has none).
    fn known_text(self) -> Option<&'static str> {
        Some(match self {
            Reason::NotFinite => "a value is NaN or infinite",
            Reason::OutOfRange => "beyond the configured stroke",
            Reason::UnknownMode => "unknown mode",
            Reason::UnknownCommand => "unknown command",
            Reason::Faulted => "the daemon is in a fault state (clear the fault first)",
            Reason::BadSpeed => "speed must be > 0 and at most the configured maximum",
            Reason::Busy => "the command queue to the control loop is full",
            Reason::ShuttingDown => "the daemon is shutting down",
            Reason::BadShaping => {
                "unknown shaping value, or shaping on without a configured feedforward"
            }
            Reason::ModeOff => {
                "the loop is off (after stop or a fault): set a mode first (gripctl mode hac-lac)"
            }
            Reason::Unknown(_) => return None,
        })
    }

    #[cfg(feature = "std")]
    pub fn text(self) -> String {
        match self.known_text() {
            Some(t) => t.into(),
            None => format!("unknown reason code {} (a newer daemon?)", self.code()),
        }
    }
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.known_text() {
            Some(t) => write!(f, "{} ({t})", self.name()),
            None => write!(
                f,
                "{} (unknown reason code {} (a newer daemon?))",
                self.name(),
                self.code()
            ),
        }
    }
}

/// Command kinds (`Command::kind`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum CommandKind {
    /// Symmetric grip: both arms move to (rest gap - opening) / 2.
    SetOpening = 1,
    /// Each arm's inward deflection.
    SetDeflections = 2,
    SetMode = 3,
    /// Ramp both outputs to 0 V, then mode off.
    Stop = 4,
    ClearFault = 5,
}

impl CommandKind {
    pub const ALL: [CommandKind; 5] = [
        CommandKind::SetOpening,
        CommandKind::SetDeflections,
        CommandKind::SetMode,
        CommandKind::Stop,
        CommandKind::ClearFault,
    ];

    pub const fn code(self) -> u8 {
        self as u8
    }

    pub fn from_code(c: u8) -> Option<CommandKind> {
        CommandKind::ALL.iter().copied().find(|k| k.code() == c)
    }
}

/// Reference shaping requested with a motion command (`Command::shaping`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum Shaping {
    /// The mode's configured default.
    #[default]
    Default = 0,
    /// Feedback only: the rate-limited reference goes straight to the loop.
    Off = 1,
    /// The two-degree-of-freedom path (planned trajectory + feedforward).
    On = 2,
}

impl Shaping {
    pub const ALL: [Shaping; 3] = [Shaping::Default, Shaping::Off, Shaping::On];

    pub const fn code(self) -> u8 {
        self as u8
    }

    pub fn from_code(c: u8) -> Option<Shaping> {
        Shaping::ALL.get(c as usize).copied()
    }

    pub fn name(self) -> &'static str {
        match self {
            Shaping::Default => "default",
            Shaping::Off => "off",
            Shaping::On => "on",
        }
    }

    pub fn from_name(s: &str) -> Option<Shaping> {
        Shaping::ALL.iter().copied().find(|m| m.name() == s)
    }
}

/// The daemon's lifecycle as the state reports it (`State::lifecycle`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Lifecycle {
    /// Controlling; commands are accepted.
    Running = 1,
    /// Ramping to 0 V before exiting; only stop and clear-fault are accepted.
    Stopping = 2,
}

impl Lifecycle {
    pub fn from_code(c: u8) -> Option<Lifecycle> {
        match c {
            1 => Some(Lifecycle::Running),
            2 => Some(Lifecycle::Stopping),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Lifecycle::Running => "running",
            Lifecycle::Stopping => "stopping",
        }
    }
}

/// Bits of `State::rt_flags`: which parts of the real-time set-up are active.
pub mod rt_flags {
    pub const MLOCKALL: u32 = 1 << 0;
    pub const PREFAULT: u32 = 1 << 1;
    pub const AFFINITY: u32 = 1 << 2;
    pub const SCHED_FIFO: u32 = 1 << 3;
    pub const TIMER_SLACK: u32 = 1 << 4;
    pub const DMA_LATENCY: u32 = 1 << 5;
    pub const HEAP_PREFAULT: u32 = 1 << 6;
    /// The IPC thread runs SCHED_FIFO (below the control thread): commands are picked up
    /// within its wake-up latency.
    pub const IPC_FIFO: u32 = 1 << 7;
    /// The IPC thread stays off the control thread's CPU.
    pub const IPC_AFFINITY: u32 = 1 << 8;
    /// The parts real-time operation requires.
    pub const REQUIRED: u32 = MLOCKALL | PREFAULT | HEAP_PREFAULT | AFFINITY | SCHED_FIFO;

    /// Every flag with its name, in bit order.
    pub const NAMES: [(u32, &str); 9] = [
        (MLOCKALL, "mlockall"),
        (PREFAULT, "prefault"),
        (AFFINITY, "affinity"),
        (SCHED_FIFO, "sched-fifo"),
        (TIMER_SLACK, "timer-slack"),
        (DMA_LATENCY, "cpu-dma-latency"),
        (HEAP_PREFAULT, "heap-prefault"),
        (IPC_FIFO, "ipc-fifo"),
        (IPC_AFFINITY, "ipc-affinity"),
    ];

    pub fn bit_of(name: &str) -> Option<u32> {
        NAMES.iter().find(|(_, n)| *n == name).map(|(b, _)| *b)
    }

    #[cfg(feature = "std")]
    /// The names of the bits set, and of any bit this build does not know.
    pub fn names(flags: u32) -> Vec<String> {
        let mut out: Vec<String> = NAMES
            .iter()
            .filter(|(b, _)| flags & b != 0)
            .map(|(_, n)| n.to_string())
            .collect();
        let known = NAMES.iter().fold(0, |a, (b, _)| a | b);
        for bit in 0..32 {
            if flags & !known & (1 << bit) != 0 {
                out.push(format!("unknown-bit-{bit}"));
            }
        }
        out
    }
}

/// Bits of `ArmSample::flags`: the arm's status pins in one tick.
pub mod arm_flags {
    /// The command was clamped at its upper voltage or slew limit.
    pub const LIMITED_HIGH: u32 = 1 << 0;
    /// The command was clamped at its lower voltage or slew limit.
    pub const LIMITED_LOW: u32 = 1 << 1;
    /// No valid sample this tick: the controller used the last good one.
    pub const SAMPLE_HELD: u32 = 1 << 2;
    /// The reference came from the two-degree-of-freedom path (shaping on).
    pub const SHAPED: u32 = 1 << 3;
    /// A mode without integral action (open loop, PPF) held the command at its envelope: the
    /// voltage at which the steepest branch reaches the stroke's edge. Not a saturation.
    pub const AT_ENVELOPE: u32 = 1 << 4;

    pub const NAMES: [(u32, &str); 5] = [
        (LIMITED_HIGH, "limited-high"),
        (LIMITED_LOW, "limited-low"),
        (SAMPLE_HELD, "sample-held"),
        (SHAPED, "shaped"),
        (AT_ENVELOPE, "at-envelope"),
    ];
}
