//! A piezo's static hysteresis: eq (6)'s branches, with return-point memory. The simulated
//! plant is this model (`plant-sim/src/hysteresis.rs`), and the feedforward inverts it
//! (`feedforward.rs`, through [`Hysteresis::slope_um_v`]).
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

use crate::error::{DesignError, require_positive};

/// Eq (6)'s parameters, in piezo volts: `d delta / dU = alpha sgn(dU) (a U - delta) + b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HysteresisParams {
    pub a_um_v: f64,
    pub b_um_v: f64,
    pub alpha_per_v: f64,
}

impl HysteresisParams {
    pub fn validate(&self) -> Result<(), DesignError> {
        require_positive("hysteresis.a_um_v", self.a_um_v)?;
        require_positive("hysteresis.b_um_v", self.b_um_v)?;
        require_positive("hysteresis.alpha_per_v", self.alpha_per_v)?;
        Ok(())
    }
}

/// `exp(x) - 1` for `x <= 0`. A tick's move (at most 2.5 V at 50 kV/s, `x = -alpha |dU|` above
/// -1e-3) takes the third-order expansion, whose error `x^4 / 24` times `|a U - delta - c|`
/// (~3300 um) is 1e-10 um, without a libm call; larger moves take `exp_m1`.
#[inline(always)]
fn exp_m1_nonpositive(x: f64) -> f64 {
    if x > -1e-3 {
        x * (1.0 + x * (0.5 + x * (1.0 / 6.0)))
    } else {
        x.exp_m1()
    }
}

/// Reversal points remembered. A decaying oscillation nests its reversals; with a 16-bit DAC
/// behind a x50 amplifier (15 mV steps), a loop from 100 V decays to one DAC step in about 80
/// half-cycles. On overflow the outermost pair is forgotten.
pub const DEPTH: usize = 128;

#[derive(Clone, Copy, Debug, PartialEq)]
struct Point {
    u: f64,
    d: f64,
}

#[derive(Clone, Debug, PartialEq)]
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
        a * u + c + (from.d - a * from.u - c) * (-self.p.alpha_per_v * (u - from.u).abs()).exp()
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper;

    /// Uniform draws in [0, 1) from a xorshift generator seeded with `seed` (non-zero).
    fn uniform(mut x: u64) -> impl FnMut() -> f64 {
        move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn params() -> HysteresisParams {
        HysteresisParams {
            a_um_v: paper::COLEMAN_A_UM_V,
            b_um_v: paper::COLEMAN_B_UM_V,
            alpha_per_v: paper::COLEMAN_ALPHA_PER_V / paper::AMPLIFIER_GAIN,
        }
    }

    /// Independent reference: the first branch from rest is eq (6)'s closed form.
    #[test]
    fn the_first_branch_is_eq_6_in_closed_form() {
        let p = params();
        let mut h = Hysteresis::new(p);
        for k in 1..=40 {
            h.step(2.5 * k as f64);
        }
        let c = (p.b_um_v - p.a_um_v) / p.alpha_per_v;
        let exact = p.a_um_v * 100.0 + c - c * (-p.alpha_per_v * 100.0).exp();
        assert!(
            (h.output_um() - exact).abs() < 1e-8,
            "{} vs {exact}",
            h.output_um()
        );
        assert!((Hysteresis::new(p).slope_um_v(1.0) - p.b_um_v).abs() < 1e-15);
    }

    /// The slope the feedforward divides by is the model's own: a small move's finite
    /// difference, on a first branch, at a reversal, and on a branch that closes a minor loop
    /// (where the closure term adds to eq (6)'s slope).
    #[test]
    fn the_slope_is_the_finite_difference_of_a_small_move() {
        let p = params();
        let check = |h: &Hysteresis, what: &str| {
            for sign in [1.0, -1.0] {
                let du = 1e-4 * sign;
                let mut next = h.clone();
                let d0 = next.output_um();
                next.step(next.input_v() + du);
                let fd = (next.output_um() - d0) / du;
                let slope = h.slope_um_v(sign);
                assert!(
                    (fd - slope).abs() < 1e-6 * slope.abs(),
                    "{what}, sign {sign}: slope {slope} vs finite difference {fd}"
                );
            }
        };
        let mut h = Hysteresis::new(p);
        for u in [0.0, 20.0, 40.0, 60.0] {
            h.step(u);
        }
        check(&h, "first branch");
        // Far along a branch, continuing is steeper than reversing (0.079 against 0.048).
        assert!(h.slope_um_v(1.0) > 1.5 * h.slope_um_v(-1.0));
        // Down to 20 V, then up again to 50 V: this branch closes onto the 60 V reversal.
        h.step(20.0);
        check(&h, "reversal at 20 V");
        h.step(50.0);
        check(&h, "closing branch");
    }

    /// A millivolt of dither at rest (the command of a loop holding 0 um on a noisy sensor)
    /// is forgotten by the first large move: the branch back from it is the one without the
    /// dither. (Kept at the bottom of the memory, it made the branch down from 30 V close onto
    /// the rest point and end 0.23 um low at -3.6 V.)
    #[test]
    fn a_dither_at_rest_does_not_bend_the_branches_of_later_moves() {
        let p = params();
        let path = |h: &mut Hysteresis| {
            for k in 0..=300 {
                h.step(0.1 * k as f64);
            }
            for k in (-36..300).rev() {
                h.step(0.1 * k as f64);
            }
            h.output_um()
        };
        let clean = path(&mut Hysteresis::new(p));
        let mut dithered = Hysteresis::new(p);
        for u in [-0.002, 0.001, -0.001, 0.002, -0.0015, 0.0] {
            dithered.step(u);
        }
        let dithered = path(&mut dithered);
        assert!(
            (clean - dithered).abs() < 1e-4,
            "{clean} um without the dither, {dithered} um with it"
        );
    }

    /// The model driven by a command and by the same command through a 16-bit DAC behind the
    /// x50 amplifier (15 mV steps: the simulated piezo's input) stays within a few nm, over a
    /// long wandering path with a dither of +-3 mV a tick that holds from time to time (from
    /// rest first): the feedforward's model follows the plant it compensates. (Before the first
    /// reversal was wiped out at its mirror image, they parted by 0.9 um.)
    #[test]
    fn the_model_is_continuous_in_its_input() {
        let p = params();
        let lsb_v = 50.0 * 20.0 / 65536.0;
        let (mut raw, mut dac) = (Hysteresis::new(p), Hysteresis::new(p));
        let mut rnd = uniform(987654321);
        let (mut u, mut target, mut worst) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..400_000u64 {
            // Moves, and holds with dither (from rest first).
            if k % 4000 == 0 {
                target = if (k / 4000) % 3 == 0 {
                    u
                } else {
                    (rnd() - 0.5) * 120.0
                };
            }
            u += (target - u).clamp(-2.5, 2.5) * 0.05 + (rnd() - 0.5) * 0.006;
            raw.step(u);
            dac.step((u / lsb_v).round() * lsb_v);
            worst = worst.max((raw.output_um() - dac.output_um()).abs());
        }
        assert!(worst < 0.01, "the two differ by up to {worst} um");
    }

    /// A command that wanders (moves, dither, small and large reversals) takes the model to
    /// minor branches whose slope is flat or backwards; the bounded slope stays physical.
    #[test]
    fn a_wandering_command_finds_slopes_that_the_bounded_slope_excludes() {
        let p = params();
        let mut h = Hysteresis::new(p);
        let mut rnd = uniform(12345);
        let (mut raw_lo, mut lo, mut hi) = (f64::MAX, f64::MAX, f64::MIN);
        let (mut u, mut target) = (0.0f64, 0.0f64);
        for k in 0..2_000_000u64 {
            if k % 2000 == 0 {
                target = (rnd() - 0.5) * 180.0;
            }
            let burst = if (k / 7) % 3 == 0 { 20.0 * rnd() } else { 0.0 };
            u += (target - u).clamp(-2.5, 2.5) * rnd() + (rnd() - 0.5) * 0.05 * (1.0 + burst);
            u = u.clamp(-100.0, 100.0);
            h.step(u);
            for sign in [1.0, -1.0] {
                raw_lo = raw_lo.min(h.slope_um_v(sign));
                lo = lo.min(h.bounded_slope_um_v(sign));
                hi = hi.max(h.bounded_slope_um_v(sign));
            }
        }
        assert!(raw_lo < 0.25 * p.b_um_v, "raw slopes down to {raw_lo}");
        assert!(lo >= 0.5 * p.b_um_v && hi <= 2.0 * p.b_um_v, "[{lo}, {hi}]");
    }
}
