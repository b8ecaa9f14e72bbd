//! Rational transfer functions `num(x) / den(x)` (x = s for continuous time, z for discrete).

use crate::Complex;
use crate::error::DesignError;
use crate::poly::Poly;

/// A SISO transfer function. The variable (s or z) is the caller's to track.
#[derive(Clone, Debug, PartialEq)]
pub struct Tf {
    pub num: Poly,
    pub den: Poly,
}

impl Tf {
    pub fn new(num: Poly, den: Poly) -> Self {
        Tf { num, den }
    }

    /// A constant gain.
    pub fn gain(k: f64) -> Self {
        Tf::new(Poly::constant(k), Poly::constant(1.0))
    }

    /// `k wn^2 / (s^2 + 2 zeta wn s + wn^2)`, the normalized second-order low-pass
    /// `k / (1 + 2 zeta s / wn + s^2 / wn^2)` of eqs (1), (4) and (13).
    pub fn second_order(k: f64, wn_rad_s: f64, zeta: f64) -> Result<Self, DesignError> {
        crate::error::require_positive("wn_rad_s", wn_rad_s)?;
        crate::error::require_finite("zeta", zeta)?;
        crate::error::require_finite("k", k)?;
        Ok(Tf::new(
            Poly::constant(k),
            Poly::new(vec![
                1.0,
                2.0 * zeta / wn_rad_s,
                1.0 / (wn_rad_s * wn_rad_s),
            ]),
        ))
    }

    pub fn eval(&self, x: Complex) -> Complex {
        self.num.eval_c(x) / self.den.eval_c(x)
    }

    /// Frequency response of a continuous-time transfer function at `w` rad/s.
    pub fn freq(&self, w_rad_s: f64) -> Complex {
        self.eval(Complex::new(0.0, w_rad_s))
    }

    /// Static gain `num(0) / den(0)` (infinite for a pure integrator).
    pub fn dc_gain(&self) -> f64 {
        self.num.get(0) / self.den.get(0)
    }

    pub fn series(&self, other: &Tf) -> Tf {
        Tf::new(self.num.mul(&other.num), self.den.mul(&other.den))
    }

    pub fn parallel(&self, other: &Tf) -> Tf {
        Tf::new(
            self.num.mul(&other.den).add(&other.num.mul(&self.den)),
            self.den.mul(&other.den),
        )
    }

    pub fn poles(&self) -> Vec<Complex> {
        self.den.roots()
    }

    pub fn zeros(&self) -> Vec<Complex> {
        self.num.roots()
    }

    pub fn is_proper(&self) -> bool {
        self.num.degree() <= self.den.degree()
    }
}
