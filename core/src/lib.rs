//! What one arm of the microgripper runs per tick, once, for every place that runs it: the
//! daemon's tick, the design tool's harness, the configuration's validation, the no-allocation
//! test, and a microcontroller (`firmware/`).
//!
//! - [`controllers`]: PPF, HAC, RST, output limits, the setpoint's rate limiter;
//! - [`feedforward`] and [`hysteresis`]: the trajectory, the plant's inverse, and the inverse of
//!   the piezo's hysteresis;
//! - [`arm`]: the mode state machine and bumpless switching ([`ArmController`]);
//! - [`arm_loop`]: the per-tick sequence of one arm, [`ArmLoop`] (`command`, `step`, `skip`);
//! - [`mode_table`]: per-mode data, one table indexed by mode ([`ModeTable`]);
//! - [`replay`]: a recorded trace through both arms' loops, as the host and a target replay it.
//!
//! `no_std`, no allocation, no I/O. Design (`microgrip-control`, with std and nalgebra)
//! computes the coefficients; the core only runs them. The math functions are `libm`'s on
//! every target, so that a host and a Cortex-M given the same loop and the same trace compute
//! the same bits (`tests/firmware_qemu.rs`).

#![no_std]
// Matrix and filter kernels index several arrays by the same row/column; index loops say
// that more plainly than zipped iterators.
#![allow(clippy::needless_range_loop)]

pub mod arm;
pub mod arm_loop;
pub mod biquad;
pub mod controllers;
pub mod error;
pub mod feedforward;
pub mod hysteresis;
pub mod mode_table;
pub mod replay;

pub use arm::{ArmCommand, ArmController, Mode};
pub use arm_loop::{ArmLoop, ArmLoopCommand, ArmLoopParams, MAX_CATCH_UP_TICKS};
pub use error::ParamError;
pub use mode_table::ModeTable;

/// The vocabulary's `Mode` by its wire code (the wire crate does not depend on serde).
pub(crate) mod serde_mode {
    use microgrip_wire::Mode;
    use serde::{Deserialize, Deserializer, Serializer, de::Error};

    pub fn serialize<S: Serializer>(m: &Mode, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u8(m.code())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Mode, D::Error> {
        let c = u8::deserialize(d)?;
        Mode::from_code(c).ok_or_else(|| D::Error::custom("unknown mode code"))
    }
}
