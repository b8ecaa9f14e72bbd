//! The vocabulary: every code that crosses a process boundary or appears in the state, defined
//! once. Decoding is total: a code this build does not know (a newer daemon) decodes to an
//! `Unknown` value that prints as unknown, never to another meaning.

use core::fmt;

/// A closed enum of the vocabulary: every value has a code and a name, and a code this build
/// does not know decodes to `None`. Writes the enum (`#[repr]`, the codes as discriminants),
/// `ALL`, `COUNT`, `index`, `code`, `from_code`, `name`, `from_name` and `Display`.
macro_rules! closed_vocabulary {
    (
        $(#[$meta:meta])*
        pub enum $name:ident: $repr:ident {
            $( $(#[$vmeta:meta])* $variant:ident = $code:literal => $label:literal, )+
        }
    ) => {
        $(#[$meta])*
        #[repr($repr)]
        pub enum $name {
            $( $(#[$vmeta])* $variant = $code, )+
        }

        impl $name {
            /// Every value, in code order.
            pub const ALL: [$name; [$(stringify!($variant)),+].len()] = [$($name::$variant),+];

            /// How many values there are: the length of a table indexed by [`Self::index`].
            pub const COUNT: usize = $name::ALL.len();

            /// The value's position in [`Self::ALL`]: its index into a table with one entry
            /// per value. (Each arm's position is computed at compile time: a table lookup
            /// in the tick costs a match, not a search.)
            #[inline(always)]
            pub const fn index(self) -> usize {
                /// The position of the value whose code is `code`.
                const fn position_of(code: $repr) -> usize {
                    let mut i = 0;
                    while i < $name::COUNT {
                        if $name::ALL[i] as $repr == code {
                            return i;
                        }
                        i += 1;
                    }
                    panic!("a code of the vocabulary is in ALL")
                }
                match self {
                    $( $name::$variant => const { position_of($code) }, )+
                }
            }

            pub const fn code(self) -> $repr {
                self as $repr
            }

            pub const fn from_code(c: $repr) -> Option<$name> {
                match c {
                    $( $code => Some($name::$variant), )+
                    _ => None,
                }
            }

            pub const fn name(self) -> &'static str {
                match self {
                    $( $name::$variant => $label, )+
                }
            }

            pub fn from_name(s: &str) -> Option<$name> {
                $name::ALL.iter().copied().find(|v| v.name() == s)
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

/// An open enum of the vocabulary: code 0 means none (no fault, accepted), and a code this
/// build does not know (a newer daemon) decodes to `Unknown(code)`, which prints as unknown,
/// never as another meaning. Writes the enum, `KNOWN`, `code`, `from_code` and `name`.
macro_rules! open_vocabulary {
    (
        $(#[$meta:meta])*
        pub enum $name:ident: $repr:ident {
            $( $(#[$vmeta:meta])* $variant:ident = $code:literal => $label:literal, )+
        }
    ) => {
        $(#[$meta])*
        pub enum $name {
            $( $(#[$vmeta])* $variant, )+
            /// A code this build does not know (a newer daemon).
            Unknown($repr),
        }

        impl $name {
            /// Every value this build knows, in code order.
            pub const KNOWN: [$name; [$(stringify!($variant)),+].len()] = [$($name::$variant),+];

            #[inline]
            pub const fn code(self) -> $repr {
                match self {
                    $( $name::$variant => $code, )+
                    $name::Unknown(c) => c,
                }
            }

            /// `None` for 0.
            pub const fn from_code(c: $repr) -> Option<$name> {
                match c {
                    0 => None,
                    $( $code => Some($name::$variant), )+
                    _ => Some($name::Unknown(c)),
                }
            }

            pub const fn name(self) -> &'static str {
                match self {
                    $( $name::$variant => $label, )+
                    $name::Unknown(_) => "unknown",
                }
            }
        }
    };
}

closed_vocabulary! {
    /// Control mode of both arms. The discriminants are the wire encoding.
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
    pub enum Mode: u8 {
        /// The command ramps to 0 V (at the stop ramp rate) and stays there.
        #[default]
        Off = 0 => "off",
        /// Feed-through: U = r / alpha0 (no feedback), with limits.
        OpenLoop = 1 => "open-loop",
        /// PPF damping only, with a static feed-forward for the setpoint.
        Ppf = 2 => "ppf",
        /// PPF inner loop + integral HAC outer loop (the paper's section V).
        HacLac = 3 => "hac-lac",
        /// RST robust pole placement (the paper's section VI).
        Rst = 4 => "rst",
    }
}

impl Mode {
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

closed_vocabulary! {
    /// One of the two arms. Wire encoding in [`Fault`]: 0 none (both or neither), 1 left, 2
    /// right.
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
    pub enum Arm: u8 {
        Left = 1 => "left",
        Right = 2 => "right",
    }
}

impl Arm {
    pub const BOTH: [Arm; 2] = Arm::ALL;

    pub fn from_index(i: usize) -> Arm {
        if i == 0 { Arm::Left } else { Arm::Right }
    }
}

open_vocabulary! {
    /// Why the daemon drove the outputs safe. Code 0 on the wire means no fault.
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
    pub enum FaultCode: u16 {
        /// The sensor reading left its valid range, or reads failed, for too many ticks.
        StaleSample = 1 => "stale-sample",
        /// The backend could not read an input (device gone, I/O error); `detail` is the errno.
        IoRead = 2 => "io-read",
        /// The backend could not write an output; `detail` is the errno.
        IoWrite = 3 => "io-write",
        /// Too many consecutive missed periods.
        Overrun = 4 => "overrun",
        /// The measured deflection left the configured stroke plus its margin.
        StrokeExceeded = 5 => "stroke-exceeded",
        /// The command stayed at a voltage or slew limit for longer than allowed.
        Saturated = 6 => "saturated",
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

open_vocabulary! {
    /// Why a command was rejected. Code 0 on the wire means accepted.
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
    pub enum Reason: u8 {
        NotFinite = 1 => "not-finite",
        OutOfRange = 2 => "out-of-range",
        UnknownMode = 3 => "unknown-mode",
        UnknownCommand = 4 => "unknown-command",
        Faulted = 5 => "faulted",
        BadSpeed = 6 => "bad-speed",
        Busy = 7 => "busy",
        ShuttingDown = 8 => "shutting-down",
        BadShaping = 9 => "bad-shaping",
        /// A motion while the loop is off (after `stop`, a fault, or at start in mode off): it
        /// would change the setpoint and move nothing.
        ModeOff = 10 => "mode-off",
    }
}

impl Reason {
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

closed_vocabulary! {
    /// Command kinds (`Command::kind`).
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
    pub enum CommandKind: u8 {
        /// Symmetric grip: both arms move to (rest gap - opening) / 2.
        SetOpening = 1 => "set-opening",
        /// Each arm's inward deflection.
        SetDeflections = 2 => "set-deflections",
        SetMode = 3 => "set-mode",
        /// Ramp both outputs to 0 V, then mode off.
        Stop = 4 => "stop",
        ClearFault = 5 => "clear-fault",
    }
}

closed_vocabulary! {
    /// Reference shaping requested with a motion command (`Command::shaping`).
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
    pub enum Shaping: u8 {
        /// The mode's configured default.
        #[default]
        Default = 0 => "default",
        /// Feedback only: the rate-limited reference goes straight to the loop.
        Off = 1 => "off",
        /// The two-degree-of-freedom path (planned trajectory + feedforward).
        On = 2 => "on",
    }
}

closed_vocabulary! {
    /// The daemon's lifecycle as the state reports it (`State::lifecycle`).
    #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
    pub enum Lifecycle: u8 {
        /// Controlling; commands are accepted.
        Running = 1 => "running",
        /// Ramping to 0 V before exiting; only stop and clear-fault are accepted.
        Stopping = 2 => "stopping",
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
