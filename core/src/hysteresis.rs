//! A piezo's static hysteresis: eq (6)'s branches, with return-point memory. The simulated
//! plant is this model (`plant-sim/src/hysteresis.rs`), and the feedforward inverts it
//! (`feedforward.rs`, through [`Hysteresis::slope_um_v`]).
//! This runtime half lives in `microgrip-core`; its tests are `microgrip-control`'s.
//!
//! Eq (6) alone is not physical under repeated minor loops. With a = 0.9998 um/V sixteen times
//! steeper than b = 0.0635 um/V, every small cycle of U at a high voltage moves delta toward
//! a U: a 10 V cycle at 85 V ratchets delta up by ~0.2 um per cycle, far past the major loop
//! (`plant-sim/src/coleman.rs`'s tests show the exact update and a fine ODE integration agree
//! on it: the drift is the model's, not the integrator's). A real piezoceramic's minor loops close and its
//! deflection stays inside the major loop (return-point memory and wiping out, the Preisach
//! properties).
//!
//! So the plant follows eq (6) on every branch, and remembers its reversal points: a branch
//! that starts at a reversal and heads back toward the previous reversal is corrected, by a
//! term in (U - U_start)^2, to arrive exactly there (the minor loop closes; the slope right
//! after the reversal, the piezo's reversible response, stays eq (6)'s); reaching it wipes both
//! reversals out and continues on the enclosing branch, which passes through that point. The
//! first branch from rest, and any branch with nothing to close onto, is eq (6) unchanged.
//! The first reversal has no earlier one to close onto: the rest state's history (a
//! demagnetized piezo's alternation, with extrema of every amplitude around 0 V) is its
//! partner, and a move past its mirror image -U wipes it out. That keeps the model continuous
//! in its input: a millivolt of dither at rest is forgotten by the first large move, as it is
//! in a DAC-quantized copy of the same command that never saw it.
//! Exact in the U domain like the bare model (rate-independent, any monotone subdivision of a
//! step gives the same result).
//!
//! The plant starts at rest (0 V, 0 um, no memory): its first excursion is eq (6)'s virgin
//! curve, as before. The virgin curve overshoots eq (6)'s stationary loop (by ~1.2 um at 100 V),
//! and with return-point memory the first large loop keeps that offset, where the bare model
//! would relax toward the stationary loop over ~10 periods; the quadrilateral of the 0.5 Hz
//! +-100 V loop still gives alpha0 0.0641 and alphaE 0.0133 um/V (the paper: 0.0640, 0.0122).
//! A conditioned start (the stationary loop plus a decaying demagnetization) was tried: it is
//! symmetric, but its initial curve is 20 % shallower than alpha0, and the paper's 5 um step
//! then settled in 15 ms where the paper's model says 11.5 ms (and its rig 13 ms).

use crate::error::{ParamError, require_positive};
use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

/// Eq (6)'s parameters, in piezo volts: `d delta / dU = alpha sgn(dU) (a U - delta) + b`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HysteresisParams {
    pub a_um_v: f64,
    pub b_um_v: f64,
    pub alpha_per_v: f64,
}

impl HysteresisParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        require_positive("hysteresis.a_um_v", self.a_um_v)?;
        require_positive("hysteresis.b_um_v", self.b_um_v)?;
        require_positive("hysteresis.alpha_per_v", self.alpha_per_v)?;
        Ok(())
    }
}

/// `exp(x) - 1` for `x <= 0`. A tick's move (at most 2.5 V at 50 kV/s, `x = -alpha |dU|` above
/// -1e-3) takes the third-order expansion, whose error `x^4 / 24` times `|a U - delta - c|`
/// (~3300 um) is 1e-10 um, without a libm call; larger moves take `expm1`.
#[inline(always)]
fn exp_m1_nonpositive(x: f64) -> f64 {
    if x > -1e-3 {
        x * (1.0 + x * (0.5 + x * (1.0 / 6.0)))
    } else {
        libm::expm1(x)
    }
}

/// Reversal points remembered. A decaying oscillation nests its reversals; with a 16-bit DAC
/// behind a x50 amplifier (15 mV steps), a loop from 100 V decays to one DAC step in about 80
/// half-cycles. On overflow the outermost pair is forgotten.
pub const DEPTH: usize = 128;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
struct Point {
    u: f64,
    d: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hysteresis {
    p: HysteresisParams,
    u: f64,
    d: f64,
    /// The eq (6) part of delta on the current branch: `d = e + k2 (u - start_u)^2`.
    e: f64,
    /// Direction of the current branch: +1, -1, or 0 before the first move.
    sigma: f64,
    /// `c = sigma (b - a) / alpha` of eq (6)'s branch, and `-alpha sigma`, for this branch.
    c: f64,
    neg_alpha_sigma: f64,
    /// The closure: `k2 = miss / span^2` (um/V^2), from the branch's start at `start_u`.
    k2: f64,
    start_u: f64,
    /// The reversal the branch closes onto (+-infinity in its direction when none).
    bound_u: f64,
    /// (b - a) / alpha of eq (6) (um), computed once.
    c_up: f64,
    #[serde(with = "BigArray")]
    stack: [Point; DEPTH],
    n: usize,
}

impl Hysteresis {
    pub fn new(p: HysteresisParams) -> Self {
        Hysteresis {
            p,
            u: 0.0,
            d: 0.0,
            e: 0.0,
            sigma: 0.0,
            c: 0.0,
            neg_alpha_sigma: 0.0,
            k2: 0.0,
            start_u: 0.0,
            bound_u: f64::INFINITY,
            c_up: (p.b_um_v - p.a_um_v) / p.alpha_per_v,
            stack: [Point { u: 0.0, d: 0.0 }; DEPTH],
            n: 0,
        }
    }

    pub fn output_um(&self) -> f64 {
        self.d
    }

    pub fn input_v(&self) -> f64 {
        self.u
    }

    /// The slope (um/V) of the branch that a move from here in the direction of `sign` (> 0
    /// up) follows: the current branch's, closure included, if it continues it; eq (6)'s at a
    /// reversal otherwise (the closure term starts flat).
    #[inline]
    pub fn slope_um_v(&self, sign: f64) -> f64 {
        let p = &self.p;
        let s = if sign >= 0.0 { 1.0 } else { -1.0 };
        if s == self.sigma {
            p.alpha_per_v * s * (p.a_um_v * self.u - self.e)
                + p.b_um_v
                + 2.0 * self.k2 * (self.u - self.start_u)
        } else {
            p.alpha_per_v * s * (p.a_um_v * self.u - self.d) + p.b_um_v
        }
    }

    /// [`Self::slope_um_v`] bounded to [b / 2, 2 b], for dividing by. The closure term bends a
    /// short minor branch that must meet a reversal point off eq (6)'s curve steeply: flat, or
    /// even backwards (a random walk of the command finds slopes from -0.007 to 0.13 um/V with
    /// the paper's values, b = 0.0635; the test below). An inverse dividing by those would ask
    /// for huge or reversed voltages. Eq (6)'s own slopes over the +-100 V loop, 0.035 to
    /// 0.092 um/V, are inside the bounds.
    #[inline]
    pub fn bounded_slope_um_v(&self, sign: f64) -> f64 {
        let b = self.p.b_um_v;
        self.slope_um_v(sign).clamp(0.5 * b, 2.0 * b)
    }

    /// Reversal points remembered now.
    pub fn memory(&self) -> usize {
        self.n
    }

    /// Eq (6)'s branch from `from` in direction `sigma`, evaluated at `u` (closed form).
    fn branch_at(&self, from: Point, sigma: f64, u: f64) -> f64 {
        let (a, c) = (self.p.a_um_v, sigma * self.c_up);
        a * u + c + (from.d - a * from.u - c) * libm::exp(-self.p.alpha_per_v * (u - from.u).abs())
    }

    /// Starts the branch from the current point, at the top of the stack (or at rest), in
    /// direction `sigma`: it must arrive at the reversal below it.
    fn close_branch(&mut self, sigma: f64) {
        self.sigma = sigma;
        self.c = sigma * self.c_up;
        self.neg_alpha_sigma = -self.p.alpha_per_v * sigma;
        if self.n >= 2 {
            let (start, bound) = (self.stack[self.n - 1], self.stack[self.n - 2]);
            let miss = bound.d - self.branch_at(start, sigma, bound.u);
            let span = bound.u - start.u;
            self.k2 = miss / (span * span);
            self.start_u = start.u;
            self.bound_u = bound.u;
        } else {
            self.k2 = 0.0;
            self.start_u = self.u;
            self.bound_u = f64::INFINITY * sigma;
            if self.n == 1 {
                // The first reversal's partner is the rest state's own history: the decaying
                // alternation of a demagnetized piezo, whose extrema of every amplitude
                // surround 0 V. Past the mirror image of this reversal, the move has wiped
                // out the rest state's extrema up to that amplitude and this reversal with
                // them. Without it, a dither of a millivolt at rest would stay at the bottom
                // of the memory for ever, and a later large branch would close onto it.
                let mirror = -self.stack[0].u;
                if (mirror - self.u) * sigma >= 0.0 {
                    self.bound_u = mirror;
                }
            }
        }
        let x = self.u - self.start_u;
        self.e = self.d - self.k2 * x * x;
    }

    /// Along the current branch to `u1` (which it does not pass the bound of).
    #[inline(always)]
    fn advance(&mut self, u1: f64, du: f64) {
        let a = self.p.a_um_v;
        // Eq (6)'s exact increment along the branch (|c| is ~3300 um: the expm1 form), then
        // the closure term, `miss x^2` with x the way along the branch (0 at its start, 1 at
        // its bound): eq (6)'s slope right after the reversal is kept.
        let w0 = self.e - a * self.u - self.c;
        self.e += a * du + w0 * exp_m1_nonpositive(self.neg_alpha_sigma * du);
        let x = u1 - self.start_u;
        self.d = self.e + self.k2 * x * x;
        self.u = u1;
    }

    /// Moves the input to `u1` (linearly: any monotone path gives the same result) and returns
    /// the deflection. A move that continues the branch without reaching its bound, the
    /// common case tick to tick, is straight-line arithmetic; reversals and wiping out take
    /// `step_turning`.
    #[inline(always)]
    pub fn step(&mut self, u1: f64) -> f64 {
        let du = u1 - self.u;
        if du * self.sigma > 0.0 && (u1 - self.bound_u) * self.sigma < 0.0 {
            self.advance(u1, du);
            self.d
        } else {
            self.step_turning(u1)
        }
    }

    #[inline(never)]
    fn step_turning(&mut self, u1: f64) -> f64 {
        loop {
            let du = u1 - self.u;
            if du == 0.0 {
                return self.d;
            }
            let s = du.signum();
            if s != self.sigma {
                // A reversal at the current point (the first move from rest is not one).
                if self.sigma != 0.0 {
                    if self.n == DEPTH {
                        self.stack.copy_within(2.., 0);
                        self.n -= 2;
                    }
                    self.stack[self.n] = Point {
                        u: self.u,
                        d: self.d,
                    };
                    self.n += 1;
                }
                self.close_branch(s);
            }
            // At or past the reversal this branch closes onto: the minor loop is wiped out,
            // and the move continues on the enclosing branch, which passes through that point.
            let past = (u1 - self.bound_u) * s;
            if past > 0.0 || (past == 0.0 && self.n >= 2) {
                if self.n == 1 {
                    // Past the first reversal's mirror image (strictly: a loop between +-U
                    // closes, as the rest state's extrema beyond U survive it): the reversal
                    // is wiped out, and the branch (which has no closure) goes on unchanged.
                    self.advance(self.bound_u, self.bound_u - self.u);
                    self.n = 0;
                } else {
                    let bound = self.stack[self.n - 2];
                    self.u = bound.u;
                    self.d = bound.d;
                    self.n -= 2;
                }
                self.close_branch(s);
                continue;
            }
            self.advance(u1, du);
            return self.d;
        }
    }
}
