//! Bezout identity `A S + B R = D` through a scaled Sylvester matrix, and the RST design by
//! robust pole placement with control and filtering horizons (paper section VI, as re-derived
//! in `docs/paper-conventions.md`).

use crate::Complex;
use crate::error::DesignError;
use crate::poly::Poly;
use crate::ss::StateSpace;
use nalgebra::{DMatrix, DVector};

/// A solution of `A S + B R = D`, with its relative residual `||M x - d|| / ||d||`
/// computed on the scaled Sylvester system.
#[derive(Clone, Debug, PartialEq)]
pub struct BezoutSolution {
    pub s: Poly,
    pub r: Poly,
    pub relative_residual: f64,
}

/// Solves `A S + B R = D` for `S` of degree `deg_s` and `R` of degree `deg_r`, in the scaled
/// variable `p = x / w0` (pass the polynomials in x; the result is in x).
pub fn solve_bezout(
    a: &Poly,
    b: &Poly,
    d: &Poly,
    deg_s: usize,
    deg_r: usize,
    w0: f64,
) -> Result<BezoutSolution, DesignError> {
    crate::error::require_positive("w0", w0)?;
    let unknowns = deg_s + deg_r + 2;
    let rows = (a.degree() + deg_s).max(b.degree() + deg_r).max(d.degree()) + 1;
    if rows != unknowns {
        return Err(DesignError::InvalidParameter {
            name: "deg_s + deg_r",
            value: (deg_s + deg_r) as f64,
            reason: "Sylvester system must be square: deg S + deg R + 2 = deg D + 1",
        });
    }
    let (ap, bp, dp) = (a.scale_var(w0), b.scale_var(w0), d.scale_var(w0));
    let mut m = DMatrix::<f64>::zeros(rows, unknowns);
    for j in 0..=deg_s {
        for (i, &c) in ap.coeffs().iter().enumerate() {
            m[(i + j, j)] = c;
        }
    }
    for j in 0..=deg_r {
        for (i, &c) in bp.coeffs().iter().enumerate() {
            m[(i + j, deg_s + 1 + j)] = c;
        }
    }
    let rhs = DVector::<f64>::from_fn(rows, |i, _| dp.get(i));
    let x = m
        .clone()
        .full_piv_lu()
        .solve(&rhs)
        .ok_or(DesignError::Singular {
            what: "Sylvester matrix (A and B have a common factor)",
        })?;
    let relative_residual = (&m * &x - &rhs).norm() / rhs.norm();
    let unscale = |v: &[f64]| {
        let mut k = 1.0;
        Poly::new(
            v.iter()
                .map(|c| {
                    let out = c / k;
                    k *= w0;
                    out
                })
                .collect(),
        )
    };
    let xs: Vec<f64> = x.iter().copied().collect();
    Ok(BezoutSolution {
        s: unscale(&xs[..=deg_s]),
        r: unscale(&xs[deg_s + 1..]),
        relative_residual,
    })
}

/// An RST controller `S u = T r - R y` with integral action (`S = s S0`), all polynomials in
/// the scaled variable `p = s / w0`.
#[derive(Clone, Debug, PartialEq)]
pub struct RstDesign {
    pub w0_rad_s: f64,
    pub r: Poly,
    pub s: Poly,
    pub t: Poly,
    /// Assigned closed-loop polynomial `D_s = A_c A_o` (in p).
    pub ds: Poly,
    pub control_poles: Vec<Complex>,
    pub filter_poles: Vec<Complex>,
    pub bezout_residual: f64,
}

/// Moves every pole's real part to at most `-1/horizon` (a pole already faster stays).
fn move_poles(poles: &[Complex], horizon_s: f64) -> Vec<Complex> {
    let limit = -1.0 / horizon_s;
    poles
        .iter()
        .map(|p| Complex::new(p.re.min(limit), p.im))
        .collect()
}

/// RST by robust pole placement with horizons: control poles are the plant poles moved to
/// `Re <= -1/tc` plus the integrator's pole at `-1/tc`; filter (observer) poles are the plant
/// poles moved to `Re <= -1/tf`; `T = t0 A_o` gives unit static gain and tracking `t0 B / A_c`.
/// `a`, `b` are the plant `B/A` in s; `w0` scales the Sylvester system (5000 rad/s suits here).
pub fn design_rst(
    a: &Poly,
    b: &Poly,
    tc_s: f64,
    tf_s: f64,
    w0_rad_s: f64,
) -> Result<RstDesign, DesignError> {
    crate::error::require_positive("tc_s", tc_s)?;
    crate::error::require_positive("tf_s", tf_s)?;
    let plant_poles = a.roots();
    let mut control_poles = move_poles(&plant_poles, tc_s);
    control_poles.push(Complex::new(-1.0 / tc_s, 0.0));
    let filter_poles = move_poles(&plant_poles, tf_s);
    let scaled = |v: &[Complex]| v.iter().map(|p| p / w0_rad_s).collect::<Vec<_>>();
    let ac = Poly::from_roots(&scaled(&control_poles));
    let ao = Poly::from_roots(&scaled(&filter_poles));
    let ds = ac.mul(&ao);
    let (ap, bp) = (a.scale_var(w0_rad_s), b.scale_var(w0_rad_s));
    // Integral action: S = p S0, i.e. solve (p A) S0 + B R = D_s.
    let pa = ap.mul(&Poly::x());
    let deg_r = a.degree();
    let deg_s0 = ds.degree() - pa.degree();
    let sol = solve_bezout(&pa, &bp, &ds, deg_s0, deg_r, 1.0)?;
    let s = sol.s.mul(&Poly::x());
    let t0 = ac.get(0) / bp.get(0);
    Ok(RstDesign {
        w0_rad_s,
        r: sol.r,
        s,
        t: ao.scale(t0),
        ds,
        control_poles,
        filter_poles,
        bezout_residual: sol.relative_residual,
    })
}

impl RstDesign {
    /// Order of the controller (degree of S).
    pub fn order(&self) -> usize {
        self.s.degree()
    }

    fn p(&self, s: Complex) -> Complex {
        s / self.w0_rad_s
    }

    /// `R(s)/S(s)`: the feedback part, so that the loop is `L = (R/S) G`.
    pub fn feedback_tf(&self, s: Complex) -> Complex {
        let p = self.p(s);
        self.r.eval_c(p) / self.s.eval_c(p)
    }

    /// Continuous two-input realization `u = (T r - R y) / S` (inputs `[r, y]`), observer
    /// canonical form in p, rescaled to s and balanced.
    pub fn controller_ss(&self) -> StateSpace {
        let n = self.s.degree();
        let lead = self.s.leading();
        let sc: Vec<f64> = self.s.coeffs().iter().map(|v| v / lead).collect();
        let num_t: Vec<f64> = (0..=n).map(|i| self.t.get(i) / lead).collect();
        let num_r: Vec<f64> = (0..=n).map(|i| -self.r.get(i) / lead).collect();
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, 2);
        let mut c = DMatrix::zeros(1, n);
        let mut d = DMatrix::zeros(1, 2);
        // Observer canonical: state i multiplies p^(n-1-i).
        for i in 0..n {
            a[(i, 0)] = -sc[n - 1 - i] * self.w0_rad_s;
            if i + 1 < n {
                a[(i, i + 1)] = self.w0_rad_s;
            }
        }
        c[(0, 0)] = 1.0;
        for (col, num) in [num_t, num_r].iter().enumerate() {
            let dn = num[n];
            d[(0, col)] = dn;
            for i in 0..n {
                b[(i, col)] = (num[n - 1 - i] - dn * sc[n - 1 - i]) * self.w0_rad_s;
            }
        }
        StateSpace::new(a, b, c, d).balanced()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bezout_small_case_by_hand() {
        // A = s + 1, B = 1, D = (s + 2)(s + 3) = s^2 + 5 s + 6, deg S = 1, deg R = 0:
        // (s + 1)(s + s0) + r0 = s^2 + (1 + s0) s + s0 + r0  ->  s0 = 4, r0 = 2.
        let sol = solve_bezout(
            &Poly::new(vec![1.0, 1.0]),
            &Poly::constant(1.0),
            &Poly::new(vec![6.0, 5.0, 1.0]),
            1,
            0,
            1.0,
        )
        .unwrap();
        assert!((sol.s.get(0) - 4.0).abs() < 1e-12 && (sol.s.get(1) - 1.0).abs() < 1e-12);
        assert!((sol.r.get(0) - 2.0).abs() < 1e-12);
        assert!(sol.relative_residual < 1e-14);
    }

    #[test]
    fn bezout_scaled_matches_unscaled() {
        // Second-order plant, second-order S and first-order R (deg D = 4), scaled by w0 = 1000.
        let a = Poly::new(vec![1e6, 100.0, 1.0]);
        let b = Poly::new(vec![2e6, 3.0]);
        let d = Poly::from_roots(&[-800.0, -900.0, -1000.0, -1100.0].map(|r| Complex::new(r, 0.0)));
        let sol = solve_bezout(&a, &b, &d, 2, 1, 1000.0).unwrap();
        let lhs = a.mul(&sol.s).add(&b.mul(&sol.r));
        for i in 0..=4 {
            assert!(
                (lhs.get(i) - d.get(i)).abs() < 1e-9 * d.get(i).abs().max(1.0),
                "coefficient {i}"
            );
        }
    }

    #[test]
    fn common_factor_is_singular() {
        let a = Poly::new(vec![1.0, 1.0]);
        let b = Poly::new(vec![1.0, 1.0]);
        let d = Poly::new(vec![6.0, 5.0, 1.0]);
        assert!(solve_bezout(&a, &b, &d, 0, 1, 1.0).is_err());
    }
}
