//! DAQ-style I/O backends: one analog input (the laser sensor, through F(s)) and one analog
//! output (to the x50 amplifier) per arm. The tick calls `read` then `write` once each.

pub mod sim;

use core::fmt;

/// Why a backend operation failed.
#[derive(Clone, Debug, PartialEq)]
pub enum BackendError {
    /// The device could not be opened or configured.
    Open(String),
    /// A sample could not be read this tick.
    Read(&'static str),
    /// A command could not be written this tick.
    Write(&'static str),
}

impl fmt::Display for BackendError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BackendError::Open(why) => write!(f, "cannot open the backend: {why}"),
            BackendError::Read(why) => write!(f, "read failed: {why}"),
            BackendError::Write(why) => write!(f, "write failed: {why}"),
        }
    }
}

impl std::error::Error for BackendError {}

/// A DAQ card as the control tick sees it. Volts at the card's terminals.
pub trait Backend {
    /// Short name for the state and the logs ("sim", "comedi", ...).
    fn name(&self) -> &'static str;
    /// One sample per arm: `[left, right]` volts at the analog inputs.
    fn read(&mut self) -> Result<[f64; 2], BackendError>;
    /// One command per arm: `[left, right]` volts at the analog outputs, held until the next
    /// write (zero-order hold).
    fn write(&mut self, dac_v: [f64; 2]) -> Result<(), BackendError>;
    /// Called once after the control loop ends: outputs to 0 V.
    fn park(&mut self) -> Result<(), BackendError> {
        self.write([0.0, 0.0])
    }
}
