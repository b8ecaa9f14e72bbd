//! The piezo's hysteresis model (eq 6 with return-point memory): the runtime is
//! `microgrip-core`'s [`microgrip_core::hysteresis`] (its comment has the model); these are its tests.

pub use microgrip_core::hysteresis::*;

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
