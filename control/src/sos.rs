//! Design of second-order sections: Tustin images and frequency responses of the runtime
//! [`Biquad`] (`microgrip-core`'s, whose `step` is branch-free straight-line arithmetic).

use crate::error::DesignError;
use crate::ss::tustin_effective_period;
pub use microgrip_core::biquad::{Biquad, BiquadState};

/// Design-time constructors and analysis of a [`Biquad`].
pub trait BiquadDesign: Sized {
    /// Tustin discretization of `(n0 + n1 s + n2 s^2) / (d0 + d1 s + d2 s^2)` (ascending
    /// coefficients in s), prewarped at `prewarp_rad_s` when given.
    fn tustin(
        num: [f64; 3],
        den: [f64; 3],
        h_s: f64,
        prewarp_rad_s: Option<f64>,
    ) -> Result<Self, DesignError>;

    /// `H(e^{jw h})`.
    fn freq(&self, w_rad_s: f64, h_s: f64) -> crate::Complex;
}

impl BiquadDesign for Biquad {
    fn tustin(
        num: [f64; 3],
        den: [f64; 3],
        h_s: f64,
        prewarp_rad_s: Option<f64>,
    ) -> Result<Self, DesignError> {
        let c = 2.0 / tustin_effective_period(h_s, prewarp_rad_s)?;
        let map = |p: [f64; 3]| {
            [
                p[0] + p[1] * c + p[2] * c * c,
                2.0 * p[0] - 2.0 * p[2] * c * c,
                p[0] - p[1] * c + p[2] * c * c,
            ]
        };
        Ok(Biquad::new(map(num), map(den))?)
    }

    fn freq(&self, w_rad_s: f64, h_s: f64) -> crate::Complex {
        let zi = crate::Complex::from_polar(1.0, -w_rad_s * h_s);
        let zi2 = zi * zi;
        (zi * self.b1 + zi2 * self.b2 + self.b0) / (zi * self.a1 + zi2 * self.a2 + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Complex;
    use crate::tf::Tf;

    #[test]
    fn tustin_biquad_matches_continuous_at_low_frequency_and_prewarp() {
        let h = 50e-6;
        let (wn, zeta) = (2258.0, 0.5);
        let tf = Tf::second_order(4.7, wn, zeta).unwrap();
        let bq = Biquad::tustin(
            [4.7, 0.0, 0.0],
            [1.0, 2.0 * zeta / wn, 1.0 / (wn * wn)],
            h,
            Some(wn),
        )
        .unwrap();
        assert!((bq.dc_gain() - 4.7).abs() < 1e-12);
        let exact = tf.freq(wn);
        assert!((bq.freq(wn, h) - exact).norm() < 1e-10 * exact.norm());
        let lo = tf.freq(100.0);
        assert!((bq.freq(100.0, h) - lo).norm() < 1e-3 * lo.norm());
    }

    #[test]
    fn impulse_response_matches_an_independent_recursion() {
        // y[n] = b0 x[n] + b1 x[n-1] + b2 x[n-2] - a1 y[n-1] - a2 y[n-2], direct form I.
        let bq = Biquad::new([0.2, 0.3, 0.1], [1.0, -0.5, 0.25]).unwrap();
        let mut st = BiquadState::default();
        let x: Vec<f64> = (0..50)
            .map(|k| {
                if k == 0 {
                    1.0
                } else if k == 7 {
                    -2.0
                } else {
                    0.0
                }
            })
            .collect();
        let mut y_ref = vec![0.0f64; 50];
        for n in 0..50 {
            let xm = |k: usize| if n >= k { x[n - k] } else { 0.0 };
            let ym = |k: usize, y: &Vec<f64>| if n >= k { y[n - k] } else { 0.0 };
            y_ref[n] = 0.2 * xm(0) + 0.3 * xm(1) + 0.1 * xm(2) + 0.5 * ym(1, &y_ref)
                - 0.25 * ym(2, &y_ref);
        }
        for n in 0..50 {
            assert!((bq.process(&mut st, x[n]) - y_ref[n]).abs() < 1e-15);
        }
    }

    #[test]
    fn the_steady_state_holds_the_output() {
        let bq = Biquad::new([0.2, 0.3, 0.1], [1.0, -0.5, 0.25]).unwrap();
        let mut st = bq.steady_state(2.0);
        for _ in 0..10 {
            assert!((bq.process(&mut st, 2.0) - 2.0 * bq.dc_gain()).abs() < 1e-12);
        }
        let _ = Complex::new(0.0, 0.0);
    }

    #[test]
    fn add_steady_shifts_the_output_by_the_static_gain_without_a_transient() {
        let bq = Biquad::new([0.2, 0.3, 0.1], [1.0, -0.5, 0.25]).unwrap();
        let (mut a, mut b) = (BiquadState::default(), BiquadState::default());
        for k in 0..7 {
            let x = (k as f64 * 0.7).sin();
            bq.process(&mut a, x);
            bq.process(&mut b, x);
        }
        // As if every past input had been 1.5 larger, and from now on it is.
        bq.add_steady(&mut b, 1.5);
        for k in 0..50 {
            let x = (k as f64 * 0.3).cos();
            let (ya, yb) = (bq.process(&mut a, x), bq.process(&mut b, x + 1.5));
            assert!(
                (yb - ya - 1.5 * bq.dc_gain()).abs() < 1e-12,
                "{k}: {ya} {yb}"
            );
        }
    }

    #[test]
    fn non_finite_coefficients_are_rejected() {
        assert!(Biquad::new([f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0]).is_err());
        assert!(Biquad::new([1.0, 0.0, 0.0], [0.0, 0.0, 0.0]).is_err());
    }
}
