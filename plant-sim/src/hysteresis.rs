//! The simulated piezo's static hysteresis: eq (6)'s branches, with return-point memory.
//!
//! Eq (6) alone is not physical under repeated minor loops. With a = 0.9998 um/V sixteen times
//! steeper than b = 0.0635 um/V, every small cycle of U at a high voltage moves delta toward
//! a U: a 10 V cycle at 85 V ratchets delta up by ~0.2 um per cycle, far past the major loop
//! (`coleman.rs`'s tests show the exact update and a fine ODE integration agree on it: the
//! drift is the model's, not the integrator's). A real piezoceramic's minor loops close and its
//! deflection stays inside the major loop (return-point memory and wiping out, the Preisach
//! properties).
//!
//! So the plant follows eq (6) on every branch, and remembers its reversal points: a branch
//! that starts at a reversal and heads back toward the previous reversal is corrected, by a
//! term in (U - U_start)^2, to arrive exactly there (the minor loop closes; the slope right
//! after the reversal, the piezo's reversible response, stays eq (6)'s); reaching it wipes both
//! reversals out and continues on the enclosing branch, which passes through that point. The
//! first branch from rest, and any branch with nothing to close onto, is eq (6) unchanged.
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

use crate::coleman::ColemanParams;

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
    p: ColemanParams,
    u: f64,
    d: f64,
    /// Direction of the current branch: +1, -1, or 0 before the first move.
    sigma: f64,
    /// The current branch's closure: its miss (um) at the bound; delta = eq (6) + k x^2.
    k: f64,
    /// The current branch's start and 1/span (1/V), for the closure term's x.
    start_u: f64,
    inv_span: f64,
    /// (b - a) / alpha of eq (6) (um), computed once.
    c_up: f64,
    stack: [Point; DEPTH],
    n: usize,
}

impl Hysteresis {
    pub fn new(p: ColemanParams) -> Self {
        Hysteresis {
            p,
            u: 0.0,
            d: 0.0,
            sigma: 0.0,
            k: 0.0,
            start_u: 0.0,
            inv_span: 1.0,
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

    /// Reversal points remembered now.
    pub fn memory(&self) -> usize {
        self.n
    }

    /// `c = sigma (b - a) / alpha` of eq (6)'s branch in direction `sigma`.
    #[inline(always)]
    fn c(&self, sigma: f64) -> f64 {
        sigma * self.c_up
    }

    /// Eq (6)'s branch from `from` in direction `sigma`, evaluated at `u` (closed form).
    fn branch_at(&self, from: Point, sigma: f64, u: f64) -> f64 {
        let (a, c) = (self.p.a_um_v, self.c(sigma));
        a * u + c + (from.d - a * from.u - c) * (-self.p.alpha_per_v * (u - from.u).abs()).exp()
    }

    /// Sets the closure of the branch that starts at the top of the stack (or at rest) in
    /// direction `sigma`: it must arrive at the reversal below it.
    fn close_branch(&mut self, sigma: f64) {
        self.sigma = sigma;
        if self.n >= 2 {
            let (start, bound) = (self.stack[self.n - 1], self.stack[self.n - 2]);
            let miss = bound.d - self.branch_at(start, sigma, bound.u);
            self.k = miss;
            self.inv_span = 1.0 / (bound.u - start.u);
            self.start_u = start.u;
        } else {
            self.k = 0.0;
            self.start_u = self.u;
            self.inv_span = 1.0;
        }
    }

    /// Moves the input to `u1` (linearly: any monotone path gives the same result) and returns
    /// the deflection.
    #[inline]
    pub fn step(&mut self, u1: f64) -> f64 {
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
            // At or past the reversal this branch closes onto: the minor loop is wiped out.
            if self.n >= 2 {
                let bound = self.stack[self.n - 2];
                if (u1 - bound.u) * s >= 0.0 {
                    self.u = bound.u;
                    self.d = bound.d;
                    self.n -= 2;
                    self.close_branch(s);
                    continue;
                }
            }
            let p = &self.p;
            let c = self.c(s);
            // Eq (6)'s exact increment along the branch (expm1: |c| is ~3300 um), plus the
            // closure term's.
            // The closure term is miss * x^2, x the way along the branch (0 at its start, 1 at
            // its bound): eq (6)'s slope right after the reversal is kept.
            let (x0, x1) = (
                (self.u - self.start_u) * self.inv_span,
                (u1 - self.start_u) * self.inv_span,
            );
            let on_branch = self.d - self.k * x0 * x0;
            let w0 = on_branch - p.a_um_v * self.u - c;
            self.d += p.a_um_v * du
                + w0 * (-p.alpha_per_v * du.abs()).exp_m1()
                + self.k * (x1 * x1 - x0 * x0);
            self.u = u1;
            return self.d;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coleman::{Coleman, ColemanReading};

    fn params() -> ColemanParams {
        ColemanParams::paper(ColemanReading::AmplifierInputVolts)
    }

    /// U going `from -> to -> from`, `cycles` times, in 1 V steps.
    fn cycles(h: &mut impl FnMut(f64) -> f64, from: f64, to: f64, n: usize) -> Vec<f64> {
        let mut at_start = Vec::new();
        let steps = ((to - from).abs()).ceil() as usize;
        for _ in 0..n {
            at_start.push(h(from));
            for k in 1..=steps {
                h(from + (to - from) * k as f64 / steps as f64);
            }
            for k in 1..=steps {
                h(to + (from - to) * k as f64 / steps as f64);
            }
        }
        at_start.push(h(from));
        at_start
    }

    #[test]
    fn minor_loops_close_where_bare_eq_6_ratchets() {
        let p = params();
        // To 90 V, then 500 cycles between 90 V and 80 V.
        let mut bare = Coleman::new(p);
        let mut memo = Hysteresis::new(p);
        for k in 0..=90 {
            bare.step(k as f64);
            memo.step(k as f64);
        }
        let b = cycles(&mut |u| bare.step(u), 90.0, 80.0, 500);
        let m = cycles(&mut |u| memo.step(u), 90.0, 80.0, 500);
        // Bare eq (6): delta climbs by ~0.2 um per cycle toward a U (90 um).
        assert!(
            b[500] - b[0] > 50.0,
            "bare eq 6 ratchets: {} -> {}",
            b[0],
            b[500]
        );
        // With return-point memory every cycle ends where it started.
        for w in m.windows(2) {
            assert!((w[1] - w[0]).abs() < 1e-9, "{} -> {}", w[0], w[1]);
        }
        assert!(b[0] == m[0], "the same virgin branch up to 90 V");
        assert!(
            memo.memory() <= 2,
            "wiped out as it goes: {}",
            memo.memory()
        );
    }

    #[test]
    fn the_first_branch_and_the_major_loop_are_eq_6() {
        let p = params();
        let mut bare = Coleman::new(p);
        let mut memo = Hysteresis::new(p);
        // The virgin branch up to 100 V and the first branch down to -100 V have nothing to
        // close onto: eq (6) unchanged.
        for k in 0..=100 {
            let u = k as f64;
            assert_eq!(bare.step(u), memo.step(u));
        }
        for k in (-100..100).rev() {
            let u = k as f64;
            let (x, y) = (bare.step(u), memo.step(u));
            assert!((x - y).abs() < 1e-12, "{u}: {x} vs {y}");
        }
        // Back up: the branch closes on the 100 V reversal exactly.
        for k in -99..=100 {
            memo.step(k as f64);
        }
        let top = {
            let mut again = Hysteresis::new(p);
            for k in 0..=100 {
                again.step(k as f64);
            }
            again.output_um()
        };
        assert!((memo.output_um() - top).abs() < 1e-12);
    }

    #[test]
    fn after_chatter_at_high_voltage_it_returns_toward_its_remanence() {
        let p = params();
        let mut h = Hysteresis::new(p);
        // The major loop, to know its remanence at 0 V on the way down.
        for k in 0..=100 {
            h.step(k as f64);
        }
        for k in (0..100).rev() {
            h.step(k as f64);
        }
        let remanence = h.output_um();
        for k in 1..=100 {
            h.step(k as f64);
        }
        // Chatter: 20 000 small oscillations around 90 V (a resonating loop's), then 0 V.
        h.step(90.0);
        for k in 0..20_000 {
            let a = 0.5 + (k % 7) as f64 * 0.3;
            h.step(90.0 + a);
            h.step(90.0 - a);
        }
        for k in (0..90).rev() {
            h.step(k as f64);
        }
        assert!(
            (h.output_um() - remanence).abs() < 1e-9,
            "{} vs remanence {remanence}",
            h.output_um()
        );
    }

    #[test]
    fn a_step_split_anywhere_gives_the_same_result() {
        let p = params();
        let path = [0.0, 60.0, 20.0, 45.0, 30.0, 70.0, -10.0, 35.0];
        let mut one = Hysteresis::new(p);
        let mut many = Hysteresis::new(p);
        let mut prev = 0.0;
        for &u in &path[1..] {
            one.step(u);
            for k in 1..=37 {
                many.step(prev + (u - prev) * k as f64 / 37.0);
            }
            prev = u;
            assert!((one.output_um() - many.output_um()).abs() < 1e-9, "{u}");
        }
    }
}
