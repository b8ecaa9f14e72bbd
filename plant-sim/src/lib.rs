//! The simulated microgripper: per arm, the amplifier, Coleman hysteresis (eq 6), D(s)
//! (eq 4/5), contact force (eq 2), creep, F(s) (eq 1), the laser sensor and the DAQ
//! converters, in exact discrete time at the tick rate. Allocation-free `read`/`write`.

// Matrix and filter kernels index several arrays by the same row/column; index loops say
// that more plainly than zipped iterators.
#![allow(clippy::needless_range_loop)]

pub mod arm;
pub mod card;
pub mod coleman;
pub mod config;
pub mod gripper;
pub mod hysteresis;
pub mod lti;
pub mod noise;
pub mod quadrilateral;

pub mod prelude {
    pub use crate::arm::{ArmPlant, ArmPlantParams, ArmReading, Converter, SensorParams};
    pub use crate::coleman::{Coleman, ColemanParams, ColemanReading};
    pub use crate::gripper::{ContactObject, GripperPlant, GripperPlantParams};
}
