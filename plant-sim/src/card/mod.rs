//! The emulated DAQ card: what it is (an NI PXI M-series board as Comedi describes it, [`board`])
//! and how the card process and the host's driver stand-in share its registers
//! ([`shm`]: the latest analog-input conversion, a log of analog-output writes), and how the
//! card applies those writes at their times ([`dac`]).
//!
//! The card process (`microgrip-card`) runs both simulated arms on its own free-running clock;
//! the interposer library (`plant-sim/comedi-preload`) answers libcomedi's `open`/`ioctl`/`close`
//! for the configured device path and reads and writes these registers.

pub mod board;
pub mod dac;
pub mod shm;

/// Analog-input channels of the emulated board (subdevice 0).
pub const AI_CHANNELS: u32 = 32;
/// Analog-output channels of the emulated board (subdevice 1).
pub const AO_CHANNELS: u32 = 4;
/// Plant steps per conversion period: an output written between two conversions takes effect
/// within a quarter period of when it was written.
pub const SUBSTEPS: u32 = 4;
/// The widest analog range of the board (+-10 V).
pub const ANALOG_MAX_V: f64 = 10.0;
