//! The records. Each is declared through [`wire_record!`], which writes the struct, checks at
//! compile time that its size, alignment and every field offset are the numbers written here
//! and that it has no implicit padding, and records the layout for [`crate::layout`].

use crate::layout::{FieldLayout, Plain, WireRecord, assert_plain};
#[cfg(feature = "ipc")]
use iceoryx2::prelude::*;

/// Samples per telemetry message (3.2 ms at 20 kHz).
pub const TELEMETRY_BATCH: usize = 64;

macro_rules! wire_record {
    (
        $(#[doc = $doc:literal])*
        #[type_name = $tname:literal, size = $size:literal, align = $align:literal]
        #[derive($($derive:ident),*)]
        pub struct $name:ident {
            $( $(#[doc = $fdoc:literal])* pub $field:ident : $ty:ty = $off:literal, )*
        }
    ) => {
        $(#[doc = $doc])*
        #[derive(Debug, Clone, Copy, PartialEq, $($derive),*)]
        #[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name($tname))]
        #[repr(C)]
        pub struct $name {
            $( $(#[doc = $fdoc])* pub $field: $ty, )*
        }

        const _: () = {
            assert!(core::mem::size_of::<$name>() == $size, "size");
            assert!(core::mem::align_of::<$name>() == $align, "alignment");
            $( assert!(core::mem::offset_of!($name, $field) == $off, "offset"); )*
            // No implicit padding: the fields fill the record exactly.
            assert!(0 $(+ core::mem::size_of::<$ty>())* == $size, "implicit padding");
            // Every field is plain data: any bytes are a valid record.
            $( assert_plain::<$ty>(); )*
        };

        // SAFETY: the const block above proves every field Plain and the record free of
        // implicit padding; repr(C) fixes the layout.
        unsafe impl Plain for $name {}

        impl $name {
            /// The record from exactly its size in bytes (native endianness, any alignment),
            /// as a reader of the shared memory or of a recording sees it. `None` for any
            /// other length. Every bit pattern is a valid record; decode its codes with the
            /// vocabulary's `from_code` functions.
            pub fn from_bytes(b: &[u8]) -> Option<Self> {
                if b.len() != $size {
                    return None;
                }
                // SAFETY: `b` holds exactly size_of::<Self>() bytes; Self is Plain (any bit
                // pattern is valid); read_unaligned has no alignment requirement.
                Some(unsafe { core::ptr::read_unaligned(b.as_ptr().cast::<Self>()) })
            }

            /// The record's bytes (no padding: every byte is a field's).
            pub fn as_bytes(&self) -> &[u8] {
                // SAFETY: Self has no padding (checked above), so all size_of::<Self>() bytes
                // are initialized; the slice borrows self.
                unsafe {
                    core::slice::from_raw_parts((self as *const Self).cast::<u8>(), $size)
                }
            }
        }

        impl WireRecord for $name {
            const TYPE_NAME: &'static str = $tname;
            const SIZE: usize = $size;
            const ALIGN: usize = $align;
            const FIELDS: &'static [FieldLayout] = &[
                $( FieldLayout {
                    name: stringify!($field),
                    offset: $off,
                    size: core::mem::size_of::<$ty>(),
                    ty: stringify!($ty),
                }, )*
            ];
        }
    };
}

wire_record! {
    /// One arm in one tick: the named signals ("pins") of its loop.
    #[type_name = "microgrip::ArmSample", size = 64, align = 8]
    #[derive(Default)]
    pub struct ArmSample {
        /// Commanded inward deflection (um).
        pub setpoint_um: f64 = 0,
        /// The reference the feedback loop tracks this tick (um): rate-limited, or the planned
        /// trajectory when shaping is on.
        pub reference_um: f64 = 8,
        /// Measured deflection, through the sensor and F(s) (um).
        pub measured_um: f64 = 16,
        /// Piezo voltage commanded (V, after voltage and slew limits).
        pub command_v: f64 = 24,
        /// The feedforward part of the command (V; 0 when shaping is off).
        pub feedforward_v: f64 = 32,
        /// The input voltage at the card's terminals (V).
        pub adc_v: f64 = 40,
        /// The output voltage at the card's terminals (V).
        pub dac_v: f64 = 48,
        /// `arm_flags` bits.
        pub flags: u32 = 56,
        pub _pad0: u32 = 60,
    }
}

wire_record! {
    /// One control tick of both arms, as the control thread wrote it.
    #[type_name = "microgrip::TelemetrySample", size = 176, align = 8]
    #[derive(Default)]
    pub struct TelemetrySample {
        /// Tick number (consecutive ticks that ran; a skipped period has no tick).
        pub tick: u64 = 0,
        /// CLOCK_MONOTONIC of the tick's wake-up (ns); skipped periods show as a jump here.
        pub time_ns: u64 = 8,
        /// `Mode` code.
        pub mode: u8 = 16,
        /// 1 when the two-degree-of-freedom path shapes the reference, else 0.
        pub shaping: u8 = 17,
        /// Arm of the fault: 0 none or both, 1 left, 2 right.
        pub fault_arm: u8 = 18,
        pub _pad0: u8 = 19,
        /// `FaultCode` code, 0 when there is no fault.
        pub fault_code: u16 = 20,
        pub _pad1: u16 = 22,
        /// errno of an I/O fault, else 0.
        pub fault_detail: i32 = 24,
        pub _pad2: u32 = 28,
        /// Measured grip opening: rest gap minus both measured deflections (um).
        pub opening_um: f64 = 32,
        /// The opening the setpoints ask for (um).
        pub opening_setpoint_um: f64 = 40,
        pub left: ArmSample = 48,
        pub right: ArmSample = 112,
    }
}

wire_record! {
    /// Consecutive ticks, numbered: a subscriber that sees `seq` jump lost messages.
    #[type_name = "microgrip::TelemetryBatch", size = 11280, align = 8]
    #[derive()]
    pub struct TelemetryBatch {
        pub seq: u64 = 0,
        /// Valid entries of `samples` (at most 64).
        pub count: u32 = 8,
        pub _pad0: u32 = 12,
        pub samples: [TelemetrySample; TELEMETRY_BATCH] = 16,
    }
}

impl Default for TelemetryBatch {
    fn default() -> Self {
        TelemetryBatch {
            seq: 0,
            count: 0,
            _pad0: 0,
            samples: [TelemetrySample::default(); TELEMETRY_BATCH],
        }
    }
}

impl TelemetryBatch {
    /// The valid samples.
    pub fn samples(&self) -> &[TelemetrySample] {
        &self.samples[..(self.count as usize).min(TELEMETRY_BATCH)]
    }
}

wire_record! {
    /// The latest state, published as a latest-value service.
    #[type_name = "microgrip::State", size = 312, align = 8]
    #[derive(Default)]
    pub struct State {
        /// The newest tick the control thread handed over.
        pub sample: TelemetrySample = 0,
        /// The daemon's `WIRE_VERSION`.
        pub wire_version: u32 = 176,
        pub rate_hz: u32 = 180,
        pub daemon_pid: u32 = 184,
        /// CPU of the control thread.
        pub cpu: u32 = 188,
        /// `rt_flags` bits of the active real-time parts.
        pub rt_flags: u32 = 192,
        /// 1 when every required real-time part is active.
        pub realtime: u8 = 196,
        /// `Lifecycle` code.
        pub lifecycle: u8 = 197,
        pub _pad0: u16 = 198,
        /// CLOCK_MONOTONIC when the IPC thread published this state (ns). A reader's age of the
        /// state is its own CLOCK_MONOTONIC minus `sample.time_ns`; it also serves as the
        /// daemon's heartbeat (a state older than the documented bound means the daemon is gone).
        pub published_ns: u64 = 200,
        /// Missed periods (each skipped deadline counts one).
        pub missed_periods: u64 = 208,
        pub lateness_p50_ns: u64 = 216,
        pub lateness_p99_ns: u64 = 224,
        pub lateness_p999_ns: u64 = 232,
        pub lateness_max_ns: u64 = 240,
        pub compute_last_ns: u64 = 248,
        pub compute_max_ns: u64 = 256,
        pub commands_accepted: u64 = 264,
        pub commands_rejected: u64 = 272,
        /// Tick samples the control thread could not hand to the IPC thread (its ring was full).
        pub samples_dropped: u64 = 280,
        /// The gripper's rest gap (um).
        pub rest_gap_um: f64 = 288,
        /// Connections to clients the daemon could not make at once and dropped (a client's
        /// resource unreadable, damaged or not yet made): never waited for, counted here.
        pub connections_dropped: u64 = 296,
        /// Dead or departed clients whose connection slots and resources the daemon freed.
        pub clients_reclaimed: u64 = 304,
    }
}

wire_record! {
    /// A request to the daemon.
    #[type_name = "microgrip::Command", size = 48, align = 8]
    #[derive(Default)]
    pub struct Command {
        /// Chosen by the client, echoed in the reply.
        pub id: u64 = 0,
        /// `CommandKind` code.
        pub kind: u8 = 8,
        /// `Mode` code for SetMode.
        pub mode: u8 = 9,
        /// `Shaping` code for motion commands (0 = the mode's default).
        pub shaping: u8 = 10,
        pub _pad0: u8 = 11,
        pub _pad1: u32 = 12,
        pub opening_um: f64 = 16,
        pub left_um: f64 = 24,
        pub right_um: f64 = 32,
        /// Reference speed (um/s) for this move; 0 means the configured maximum.
        pub speed_um_s: f64 = 40,
    }
}

wire_record! {
    /// The daemon's answer. A rejection says what it was measured against: the offending
    /// value and the admitted range (`out-of-range`, `bad-speed`), the fault (`faulted`).
    #[type_name = "microgrip::Reply", size = 72, align = 8]
    #[derive(Default)]
    pub struct Reply {
        pub id: u64 = 0,
        /// The tick at which the command took effect (0 if rejected).
        pub effective_tick: u64 = 8,
        /// 1 accepted, 0 rejected.
        pub accepted: u8 = 16,
        /// `Reason` code (0 when accepted).
        pub reason: u8 = 17,
        /// The arm of the limit (`out-of-range` of a deflection) or of the fault: 0 none or
        /// both (an opening's range, a speed), 1 left, 2 right.
        pub arm: u8 = 18,
        pub _pad0: u8 = 19,
        /// `faulted`: the `FaultCode` of the latched fault, else 0.
        pub fault_code: u16 = 20,
        pub _pad1: u16 = 22,
        /// CLOCK_MONOTONIC (ns) when the daemon's IPC thread took the request (0: unknown):
        /// with the client's send time and the effective tick's `time_ns`, where the latency
        /// goes.
        pub received_ns: u64 = 24,
        /// CLOCK_MONOTONIC (ns) when it handed the command to the control thread (0: never,
        /// a rejection by the IPC thread).
        pub handed_ns: u64 = 32,
        /// `faulted`: the fault's errno (I/O faults), else 0.
        pub fault_detail: i32 = 40,
        pub _pad2: u32 = 44,
        /// `out-of-range`, `bad-speed`: the value refused (um: an opening, or the arm's
        /// deflection; um/s: a speed); 0 otherwise.
        pub value: f64 = 48,
        /// ... and the range it had to be in, `[limit_low, limit_high]`; both 0 otherwise.
        pub limit_low: f64 = 56,
        pub limit_high: f64 = 64,
    }
}

/// A refused command, as the daemon reported it: the reason and what it was measured against.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rejection {
    pub reason: crate::Reason,
    /// `out-of-range` of one arm's deflection, or the arm of the fault.
    pub arm: Option<crate::Arm>,
    /// `out-of-range`, `bad-speed`: the value refused and the range it had to be in.
    pub limit: Option<Limit>,
    /// `faulted`: the latched fault.
    pub fault: Option<crate::Fault>,
}

/// A value outside its admitted range, in the command's units (um or um/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limit {
    pub value: f64,
    pub low: f64,
    pub high: f64,
}

impl Rejection {
    /// A rejection with nothing more to say than its reason.
    pub const fn new(reason: crate::Reason) -> Self {
        Rejection {
            reason,
            arm: None,
            limit: None,
            fault: None,
        }
    }

    pub fn with_limit(self, arm: Option<crate::Arm>, value: f64, low: f64, high: f64) -> Self {
        Rejection {
            arm,
            limit: Some(Limit { value, low, high }),
            ..self
        }
    }

    pub fn with_fault(self, f: crate::Fault) -> Self {
        Rejection {
            arm: f.arm,
            fault: Some(f),
            ..self
        }
    }
}

impl From<crate::Reason> for Rejection {
    fn from(r: crate::Reason) -> Self {
        Rejection::new(r)
    }
}

impl core::fmt::Display for Rejection {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        use crate::Reason;
        match (self.reason, self.limit, self.fault) {
            (Reason::OutOfRange, Some(l), _) => {
                let what = match self.arm {
                    Some(a) => arm_deflection(a),
                    None => "the opening",
                };
                write!(
                    f,
                    "out-of-range ({what} {} um is outside the configured stroke: {} to {} um)",
                    l.value, l.low, l.high
                )
            }
            (Reason::BadSpeed, Some(l), _) => write!(
                f,
                "bad-speed ({} um/s: the speed must be > 0 and at most the configured maximum, {} um/s; 0 asks for the maximum)",
                l.value, l.high
            ),
            (Reason::Faulted, _, Some(fault)) => write!(
                f,
                "faulted (the daemon holds the fault {fault}: `clear-fault`, then set a mode)"
            ),
            (r, _, _) => write!(f, "{r}"),
        }
    }
}

fn arm_deflection(a: crate::Arm) -> &'static str {
    match a {
        crate::Arm::Left => "the left arm's deflection",
        crate::Arm::Right => "the right arm's deflection",
    }
}

impl TelemetrySample {
    pub fn mode(&self) -> Option<crate::Mode> {
        crate::Mode::from_code(self.mode)
    }

    #[inline]
    pub fn fault(&self) -> Option<crate::Fault> {
        crate::Fault::decode(self.fault_code, self.fault_arm, self.fault_detail)
    }

    #[inline]
    pub fn set_fault(&mut self, f: Option<crate::Fault>) {
        (self.fault_code, self.fault_arm, self.fault_detail) = crate::Fault::encode(f);
    }

    pub fn arm(&self, a: crate::Arm) -> &ArmSample {
        match a {
            crate::Arm::Left => &self.left,
            crate::Arm::Right => &self.right,
        }
    }
}

impl Reply {
    pub fn accepted(id: u64, effective_tick: u64) -> Reply {
        Reply {
            id,
            effective_tick,
            accepted: 1,
            ..Reply::default()
        }
    }

    pub fn rejected(id: u64, r: impl Into<Rejection>) -> Reply {
        let r = r.into();
        let (fault_code, fault_arm, fault_detail) = crate::Fault::encode(r.fault);
        let arm = match (r.fault, r.arm) {
            (Some(_), _) => fault_arm,
            (None, Some(a)) => a.code(),
            (None, None) => 0,
        };
        let l = r.limit.unwrap_or(Limit {
            value: 0.0,
            low: 0.0,
            high: 0.0,
        });
        Reply {
            id,
            reason: r.reason.code(),
            arm,
            fault_code,
            fault_detail,
            value: l.value,
            limit_low: l.low,
            limit_high: l.high,
            ..Reply::default()
        }
    }

    /// The rejection this reply carries, with what the daemon said of it.
    pub fn rejection(&self) -> Option<Rejection> {
        if self.accepted != 0 {
            return None;
        }
        // A rejection with code 0 is malformed; it reads as an unknown reason.
        let reason = crate::Reason::from_code(self.reason).unwrap_or(crate::Reason::Unknown(0));
        let arm = crate::Arm::from_code(self.arm);
        let mut r = Rejection::new(reason);
        match reason {
            // A range is what the daemon sends with these; an empty one is none.
            crate::Reason::OutOfRange | crate::Reason::BadSpeed
                if self.limit_high > self.limit_low =>
            {
                r = r.with_limit(arm, self.value, self.limit_low, self.limit_high)
            }
            crate::Reason::Faulted => {
                if let Some(f) = crate::Fault::decode(self.fault_code, self.arm, self.fault_detail)
                {
                    r = r.with_fault(f)
                }
            }
            _ => {}
        }
        Some(r)
    }

    /// `Ok(effective tick)` or `Err(rejection)`.
    pub fn outcome(&self) -> Result<u64, Rejection> {
        match self.rejection() {
            None => Ok(self.effective_tick),
            Some(r) => Err(r),
        }
    }
}
