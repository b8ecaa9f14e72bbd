//! The simulated piezo's static hysteresis: `microgrip_control::hysteresis` (eq (6)'s branches
//! with return-point memory), the same model the feedforward inverts. Its tests against bare
//! eq (6) live here, beside `coleman.rs`.

pub use microgrip_control::hysteresis::{DEPTH, Hysteresis};

use crate::coleman::ColemanParams;
use microgrip_control::hysteresis::HysteresisParams;

impl From<ColemanParams> for HysteresisParams {
    fn from(p: ColemanParams) -> Self {
        HysteresisParams {
            a_um_v: p.a_um_v,
            b_um_v: p.b_um_v,
            alpha_per_v: p.alpha_per_v,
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
        let mut memo = Hysteresis::new(p.into());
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
        assert!(
            (b[0] - m[0]).abs() < 1e-9,
            "the same virgin branch up to 90 V"
        );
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
        let mut memo = Hysteresis::new(p.into());
        // The virgin branch up to 100 V and the first branch down to -100 V have nothing to
        // close onto: eq (6) unchanged.
        for k in 0..=100 {
            let u = k as f64;
            let (x, y) = (bare.step(u), memo.step(u));
            assert!((x - y).abs() < 1e-9, "{u}: {x} vs {y}");
        }
        for k in (-100..100).rev() {
            let u = k as f64;
            let (x, y) = (bare.step(u), memo.step(u));
            assert!((x - y).abs() < 1e-9, "{u}: {x} vs {y}");
        }
        // Back up: the branch closes on the 100 V reversal exactly.
        for k in -99..=100 {
            memo.step(k as f64);
        }
        let top = {
            let mut again = Hysteresis::new(p.into());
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
        let mut h = Hysteresis::new(p.into());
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
        let mut one = Hysteresis::new(p.into());
        let mut many = Hysteresis::new(p.into());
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
