//! Second-order sections: coefficients built once through `Result` and kept apart from the
//! state they run; `process` is straight-line arithmetic. Design (Tustin images, frequency responses) is `microgrip-control`'s `sos`.

use crate::error::{ParamError, require_finite};
use serde::{Deserialize, Serialize};

/// The coefficients of a transposed direct form II biquad
/// `H(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)`; its state is a [`BiquadState`]
/// of its own (coefficients apart from state, as quartiq/idsp's `iir::Biquad`): one set of
/// coefficients can run several states (the arm's PPF on the measurement and on the
/// trajectory), and a state is what a restart touches.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Biquad {
    pub b0: f64,
    pub b1: f64,
    pub b2: f64,
    pub a1: f64,
    pub a2: f64,
}

/// The state of one [`Biquad`] (transposed direct form II), at rest by default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BiquadState {
    s1: f64,
    s2: f64,
}

impl BiquadState {
    /// At rest at 0.
    pub const ZERO: BiquadState = BiquadState { s1: 0.0, s2: 0.0 };
}

impl Biquad {
    /// The section of numerator `b` and denominator `a` (descending powers of `z^-1`),
    /// normalized by `a[0]`.
    pub fn new(b: [f64; 3], a: [f64; 3]) -> Result<Self, ParamError> {
        for v in b.iter().chain(a.iter()) {
            require_finite("biquad coefficient", *v)?;
        }
        if a[0] == 0.0 {
            return Err(ParamError {
                name: "a0",
                value: 0.0,
                reason: "leading denominator coefficient is zero",
            });
        }
        Ok(Biquad {
            b0: b[0] / a[0],
            b1: b[1] / a[0],
            b2: b[2] / a[0],
            a1: a[1] / a[0],
            a2: a[2] / a[0],
        })
    }

    /// One sample through the section: `x` in, the output out, `s` advanced.
    #[inline(always)]
    pub fn process(&self, s: &mut BiquadState, x: f64) -> f64 {
        let y = self.b0 * x + s.s1;
        s.s1 = self.b1 * x - self.a1 * y + s.s2;
        s.s2 = self.b2 * x - self.a2 * y;
        y
    }

    /// The output the next `process(s, x)` would give, without changing the state.
    #[inline(always)]
    pub fn peek(&self, s: &BiquadState, x: f64) -> f64 {
        self.b0 * x + s.s1
    }

    /// Static gain `H(1)`.
    pub fn dc_gain(&self) -> f64 {
        (self.b0 + self.b1 + self.b2) / (1.0 + self.a1 + self.a2)
    }

    /// The steady state of a constant input `x` (output `dc_gain * x`).
    pub fn steady_state(&self, x: f64) -> BiquadState {
        let y = self.dc_gain() * x;
        let s2 = self.b2 * x - self.a2 * y;
        BiquadState {
            s1: self.b1 * x - self.a1 * y + s2,
            s2,
        }
    }

    /// Adds the steady state of a constant input `x` to `s`: the filter is linear, so fed `x`
    /// more from now on, its output is what it would have been had every input been `x`
    /// larger: `dc_gain() * x` more, with no transient.
    pub fn add_steady(&self, s: &mut BiquadState, x: f64) {
        let d = self.steady_state(x);
        s.s1 += d.s1;
        s.s2 += d.s2;
    }
}
