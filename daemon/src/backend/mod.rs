//! DAQ-style I/O backends: one analog input (the laser sensor, through F(s)) and one analog
//! output (to the amplifier) per arm, in volts at the card's terminals.
//!
//! Lifecycle (copper-rs style): `open` (in each backend: find and configure the device, check it
//! against the configuration), `exchange` once per tick, `park` (outputs to 0 V now), `close`
//! (park and release; also on drop). [`open`] is the factory: the one place that knows which
//! backends exist.

pub mod comedi;
pub mod sim;

use core::fmt;
use microgrip_config::{BackendSpec, GripperSpec, SafetySpec, Spec};
use microgrip_wire::Arm;

/// Which operation of a tick's exchange failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IoOp {
    Read,
    Write,
}

/// An I/O failure during a tick, with the errno it came with and the arm it concerns (if the
/// backend could tell).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct IoError {
    pub op: IoOp,
    pub arm: Option<Arm>,
    pub errno: i32,
}

impl IoError {
    /// A converter that has no new conversion yet (ETIMEDOUT, EAGAIN, EBUSY, EINTR): the tick
    /// holds the last good sample and counts it stale. Anything else (device gone, EIO) is a
    /// fault at once.
    pub fn is_transient(&self) -> bool {
        matches!(
            self.errno,
            libc::ETIMEDOUT | libc::EAGAIN | libc::EBUSY | libc::EINTR
        )
    }
}

impl fmt::Display for IoError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match self.op {
            IoOp::Read => "reading the input",
            IoOp::Write => "writing the output",
        };
        match self.arm {
            Some(a) => write!(f, "{what} of the {a} arm failed: ")?,
            None => write!(f, "{what}s failed: ")?,
        }
        write!(f, "{}", std::io::Error::from_raw_os_error(self.errno))
    }
}

impl std::error::Error for IoError {}

/// A configuration that does not fit the device: which field, what the device has, what was
/// asked for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mismatch {
    pub field: String,
    pub device_has: String,
    pub asked: String,
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "field `{}`: asked for {}, but the device has {}",
            self.field, self.asked, self.device_has
        )
    }
}

/// Why a backend could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The I/O library is not installed or lacks a symbol.
    #[error("cannot load {library}: {reason}")]
    Library { library: String, reason: String },
    /// The device could not be opened.
    #[error("cannot open {device}: {source}")]
    Device {
        device: String,
        #[source]
        source: std::io::Error,
    },
    /// The configuration does not fit the device (an exit with EX_CONFIG).
    #[error("the configuration does not fit {device}: {mismatch}")]
    Mismatch { device: String, mismatch: Mismatch },
    /// The calibration could not be loaded.
    #[error("calibration of {device}: {reason}")]
    Calibration { device: String, reason: String },
    /// Another process owns the card (its lock file is held): the owner's pid and name.
    #[error("{device} is owned by another controller{}: stop it first (systemctl stop microgripd), or pass --force where a command offers it", match owner { Some((pid, comm)) => format!(" ({comm}, pid {pid})"), None => String::new() })]
    Owned {
        device: String,
        owner: Option<(u32, String)>,
    },
    /// The first exchange with the device failed.
    #[error("first exchange with {device} failed: {source}")]
    Io {
        device: String,
        #[source]
        source: IoError,
    },
}

impl OpenError {
    /// True when a changed configuration (not a restart) is the cure.
    pub fn is_config_error(&self) -> bool {
        matches!(
            self,
            OpenError::Mismatch { .. } | OpenError::Calibration { .. }
        )
    }
}

/// Whether time on a backend is the wall clock (a card's converters run on their own) or the
/// simulation's (each exchange advances the plant by one tick, however fast it is called).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendClock {
    Simulated,
    Real,
}

/// The voltage windows at the card's terminals, per arm: `(min, max)` volts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IoRanges {
    pub input_v: [(f64, f64); 2],
    pub output_v: [(f64, f64); 2],
}

/// A DAQ card as the control tick sees it.
pub trait Backend {
    /// Short name for the state and the logs ("sim", "comedi").
    fn name(&self) -> &'static str;
    fn clock(&self) -> BackendClock;
    /// The configured voltage windows at the terminals.
    fn ranges(&self) -> IoRanges;
    /// One tick's I/O: writes `dac_v` (`[left, right]` volts, held until the next exchange)
    /// and reads one sample per arm. On a card both go in one instruction list, one system
    /// call: the outputs computed in tick k go out at the start of tick k + 1, on the tick's
    /// edge.
    fn exchange(&mut self, dac_v: [f64; 2]) -> Result<[f64; 2], IoError>;
    /// Drives both outputs to 0 V now.
    fn park(&mut self) -> Result<(), IoError>;
    /// Parks and releases the device (idempotent; also done on drop).
    fn close(&mut self) -> Result<(), IoError>;
}

/// Any backend the configuration can name (static dispatch: the tick stays monomorphic; the
/// simulated plant lives inline, so the variants differ in size by design).
#[allow(clippy::large_enum_variant)]
pub enum AnyBackend {
    Sim(sim::SimBackend),
    Comedi(comedi::ComediBackend),
}

macro_rules! each {
    ($self:ident, $b:ident => $e:expr) => {
        match $self {
            AnyBackend::Sim($b) => $e,
            AnyBackend::Comedi($b) => $e,
        }
    };
}

impl Backend for AnyBackend {
    fn name(&self) -> &'static str {
        each!(self, b => b.name())
    }
    fn clock(&self) -> BackendClock {
        each!(self, b => b.clock())
    }
    fn ranges(&self) -> IoRanges {
        each!(self, b => b.ranges())
    }
    #[inline]
    fn exchange(&mut self, dac_v: [f64; 2]) -> Result<[f64; 2], IoError> {
        each!(self, b => b.exchange(dac_v))
    }
    fn park(&mut self) -> Result<(), IoError> {
        each!(self, b => b.park())
    }
    fn close(&mut self) -> Result<(), IoError> {
        each!(self, b => b.close())
    }
}

/// Opens the backend the spec names to control the gripper (a card taken for this process,
/// its conversion clock checked against the loop).
pub fn open(spec: &Spec) -> Result<AnyBackend, OpenError> {
    open_with(spec, comedi::OpenOptions::CONTROL)
}

/// Opens the backend the spec names; a card as `options` say.
pub fn open_with(spec: &Spec, options: comedi::OpenOptions) -> Result<AnyBackend, OpenError> {
    let b = match &spec.backend {
        BackendSpec::Sim(plant) => AnyBackend::Sim(sim::SimBackend::open(plant)),
        BackendSpec::Comedi(c) => AnyBackend::Comedi(comedi::ComediBackend::open(
            c,
            &spec.gripper,
            &spec.safety,
            options,
        )?),
    };
    Ok(b)
}

/// The checks that the gripper's voltages fit the terminals' windows: the outputs must reach
/// the voltage limits through the amplifier gain, the inputs must cover the sensor's valid range.
/// Each result describes the check; a failure is the mismatch.
pub fn fit_checks(
    gripper: &GripperSpec,
    safety: &SafetySpec,
    ranges: &IoRanges,
    describe_output: impl Fn(usize) -> String,
    describe_input: impl Fn(usize) -> String,
) -> Vec<Result<String, Mismatch>> {
    let mut out = Vec::new();
    for (i, arm) in Arm::BOTH.iter().enumerate() {
        let a = &gripper.arms[i];
        let (lo, hi) = ranges.output_v[i];
        let g = a.physics.amplifier_gain;
        for (field, piezo_v) in [("max_v", a.limits.max_v), ("min_v", a.limits.min_v)] {
            let need = piezo_v / g;
            let field = format!("gripper.{arm}.{field}");
            out.push(if need >= lo - 1e-9 && need <= hi + 1e-9 {
                Ok(format!(
                    "{field}: {piezo_v} V is {need} V at the card (amplifier x{g}), within [{lo}, {hi}] V"
                ))
            } else {
                Err(Mismatch {
                    field,
                    device_has: format!("{} [{lo}, {hi}] V", describe_output(i)),
                    asked: format!("{piezo_v} V at the piezo, {need} V at the card (amplifier x{g})"),
                })
            });
        }
        let (lo, hi) = ranges.input_v[i];
        for (field, v) in [
            ("safety.sensor_min_v", safety.sensor_min_v),
            ("safety.sensor_max_v", safety.sensor_max_v),
        ] {
            out.push(if v >= lo - 1e-9 && v <= hi + 1e-9 {
                Ok(format!(
                    "{field}: {v} V is within the {arm} input's [{lo}, {hi}] V"
                ))
            } else {
                Err(Mismatch {
                    field: field.into(),
                    device_has: format!("{} [{lo}, {hi}] V", describe_input(i)),
                    asked: format!("a valid sensor reading up to {v} V on the {arm} arm"),
                })
            });
        }
    }
    out
}
