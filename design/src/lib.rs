//! microgrip-design: the design report and identification procedures of the paper, computed
//! from the workspace's control and plant crates, and the commissioning of a gripper on any
//! backend (the `microgrip-design` tool).

pub mod closed_loop;
pub mod commission;
pub mod commission_report;
pub mod config_setup;
pub mod design;
/// The quadrilateral fit lives with the plant it identifies.
pub use microgrip_plant_sim::quadrilateral as hysteresis;
pub mod identify;
pub mod loop_sweep;
pub mod plots;
pub mod raw_log;
pub mod svg;
pub mod tune_fragment;
