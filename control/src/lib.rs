//! Control mathematics and the real-time controllers of the microgripper.
//!
//! Design-time math (polynomials, transfer functions, state space, c2d, margins, Bezout;
//! allocates, returns `Result`), and the design of the runtime controllers: [`runtime`],
//! [`sos`], [`feedforward`] and [`arm`] compute the coefficients of `microgrip-core`'s types,
//! which run them (re-exported here under the same names). The paper's constants live in
//! [`paper`] only.

// Matrix and filter kernels index several arrays by the same row/column; index loops say
// that more plainly than zipped iterators.
#![allow(clippy::needless_range_loop)]

pub mod analysis;
pub mod arm;
pub mod autotune;
pub mod bezout;
pub mod check;
pub mod error;
pub mod feedforward;
pub mod hysteresis;
pub mod loops;
pub mod models;
pub mod optimize;
pub mod paper;
pub mod poly;
pub mod reach;
pub mod runtime;
pub mod sos;
pub mod ss;
pub mod tf;

/// Complex numbers (nalgebra's re-export of num-complex).
pub type Complex = nalgebra::Complex<f64>;

pub mod prelude {
    pub use crate::Complex;
    pub use crate::analysis::{
        Margins, Mode as PoleMode, StepMetrics, margins, step_metrics, step_response,
    };
    pub use crate::arm::{
        ArmCommand, ArmController, ArmControllerDesign, ArmControllerParams, Mode,
    };
    pub use crate::bezout::{RstDesign, design_rst, solve_bezout};
    pub use crate::error::DesignError;
    pub use crate::feedforward::FeedforwardDesign;
    pub use crate::models::{Dynamics, HacParams, ModalTerm, PlantVariant, PpfParams};
    pub use crate::poly::Poly;
    pub use crate::runtime::Design;
    pub use crate::runtime::{Hac, OutputLimits, Ppf, RateLimiter, Rst};
    pub use crate::sos::BiquadDesign;
    pub use crate::sos::{Biquad, BiquadState};
    pub use crate::ss::StateSpace;
    pub use crate::tf::Tf;
    pub use microgrip_core::{ArmLoop, ArmLoopCommand, ArmLoopParams, ModeTable};
}
