//! Second-order sections (biquads) for the runtime: coefficients are built once through
//! `Result`, `step` is allocation-free, branch-free straight-line arithmetic.

use crate::error::{DesignError, require_finite};
use crate::ss::tustin_effective_period;

/// Transposed direct form II biquad `H(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Biquad {
    pub b0: f64,
    pub b1: f64,
    pub b2: f64,
    pub a1: f64,
    pub a2: f64,
    s1: f64,
    s2: f64,
}

impl Biquad {
    pub fn new(b: [f64; 3], a: [f64; 3]) -> Result<Self, DesignError> {
        for v in b.iter().chain(a.iter()) {
            require_finite("biquad coefficient", *v)?;
        }
        if a[0] == 0.0 {
            return Err(DesignError::InvalidParameter {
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
            s1: 0.0,
            s2: 0.0,
        })
    }

    /// Tustin discretization of `(n0 + n1 s + n2 s^2) / (d0 + d1 s + d2 s^2)` (ascending
    /// coefficients in s), prewarped at `prewarp_rad_s` when given.
    pub fn tustin(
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
        Biquad::new(map(num), map(den))
    }

    #[inline(always)]
    pub fn step(&mut self, x: f64) -> f64 {
        let y = self.b0 * x + self.s1;
        self.s1 = self.b1 * x - self.a1 * y + self.s2;
        self.s2 = self.b2 * x - self.a2 * y;
        y
    }

    /// The output the next `step(x)` would give, without changing state.
    #[inline(always)]
    pub fn peek(&self, x: f64) -> f64 {
        self.b0 * x + self.s1
    }

    /// Static gain `H(1)`.
    pub fn dc_gain(&self) -> f64 {
        (self.b0 + self.b1 + self.b2) / (1.0 + self.a1 + self.a2)
    }

    /// Puts the section in the steady state of a constant input `x` (output `dc_gain * x`).
    pub fn settle_at(&mut self, x: f64) {
        let y = self.dc_gain() * x;
        self.s2 = self.b2 * x - self.a2 * y;
        self.s1 = self.b1 * x - self.a1 * y + self.s2;
    }

    pub fn reset(&mut self) {
        self.s1 = 0.0;
        self.s2 = 0.0;
    }

    /// Adds the steady state of a constant input `x` to the present state: the filter is
    /// linear, so fed `x` more from now on, its output is what it would have been had every
    /// input been `x` larger: `dc_gain() * x` more, with no transient.
    pub fn add_steady(&mut self, x: f64) {
        let y = self.dc_gain() * x;
        let s2 = self.b2 * x - self.a2 * y;
        self.s2 += s2;
        self.s1 += self.b1 * x - self.a1 * y + s2;
    }

    /// `H(e^{jw h})`.
    pub fn freq(&self, w_rad_s: f64, h_s: f64) -> crate::Complex {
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
        let mut bq = Biquad::new([0.2, 0.3, 0.1], [1.0, -0.5, 0.25]).unwrap();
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
            assert!((bq.step(x[n]) - y_ref[n]).abs() < 1e-15);
        }
    }

    #[test]
    fn settle_at_holds_the_output() {
        let mut bq = Biquad::new([0.2, 0.3, 0.1], [1.0, -0.5, 0.25]).unwrap();
        bq.settle_at(2.0);
        for _ in 0..10 {
            assert!((bq.step(2.0) - 2.0 * bq.dc_gain()).abs() < 1e-12);
        }
        let _ = Complex::new(0.0, 0.0);
    }

    #[test]
    fn add_steady_shifts_the_output_by_the_static_gain_without_a_transient() {
        let mut a = Biquad::new([0.2, 0.3, 0.1], [1.0, -0.5, 0.25]).unwrap();
        let mut b = a;
        for k in 0..7 {
            let x = (k as f64 * 0.7).sin();
            a.step(x);
            b.step(x);
        }
        // As if every past input had been 1.5 larger, and from now on it is.
        b.add_steady(1.5);
        for k in 0..50 {
            let x = (k as f64 * 0.3).cos();
            let (ya, yb) = (a.step(x), b.step(x + 1.5));
            assert!(
                (yb - ya - 1.5 * a.dc_gain()).abs() < 1e-12,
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
