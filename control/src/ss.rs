//! State-space models (dense, design time), interconnections, and discretization
//! (ZOH through the matrix exponential; Tustin with optional prewarping).

use crate::Complex;
use crate::error::DesignError;
use crate::tf::Tf;
use nalgebra::{DMatrix, DVector};

/// `x' = A x + B u, y = C x + D u` (or `x[k+1] = ...` for a discrete model).
#[derive(Clone, Debug, PartialEq)]
pub struct StateSpace {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
}

impl StateSpace {
    pub fn new(a: DMatrix<f64>, b: DMatrix<f64>, c: DMatrix<f64>, d: DMatrix<f64>) -> Self {
        assert_eq!(a.nrows(), a.ncols(), "A must be square");
        assert_eq!(b.nrows(), a.nrows(), "B rows");
        assert_eq!(c.ncols(), a.nrows(), "C cols");
        assert_eq!(d.nrows(), c.nrows(), "D rows");
        assert_eq!(d.ncols(), b.ncols(), "D cols");
        StateSpace { a, b, c, d }
    }

    /// A static gain (no state).
    pub fn gain(k: f64) -> Self {
        StateSpace::new(
            DMatrix::zeros(0, 0),
            DMatrix::zeros(0, 1),
            DMatrix::zeros(1, 0),
            DMatrix::from_element(1, 1, k),
        )
    }

    pub fn order(&self) -> usize {
        self.a.nrows()
    }

    /// `k wn^2/(s^2 + 2 zeta wn s + wn^2)` with states `[y/k, y'/(k wn)]`, so that every
    /// entry of A is of the order of `wn` (well scaled, unlike a companion form).
    pub fn second_order(k: f64, wn_rad_s: f64, zeta: f64) -> Self {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, wn_rad_s, -wn_rad_s, -2.0 * zeta * wn_rad_s]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, wn_rad_s]);
        let c = DMatrix::from_row_slice(1, 2, &[k, 0.0]);
        StateSpace::new(a, b, c, DMatrix::zeros(1, 1))
    }

    /// Controllable canonical realization of a proper SISO transfer function, then
    /// diagonally balanced (Parlett-Reinsch) to tame coefficients spanning many decades.
    pub fn from_tf(tf: &Tf) -> Result<Self, DesignError> {
        if !tf.is_proper() {
            return Err(DesignError::Improper {
                num_degree: tf.num.degree(),
                den_degree: tf.den.degree(),
            });
        }
        let n = tf.den.degree();
        let lead = tf.den.leading();
        let den: Vec<f64> = tf.den.coeffs().iter().map(|v| v / lead).collect();
        let num: Vec<f64> = (0..=n).map(|i| tf.num.get(i) / lead).collect();
        let d0 = num[n];
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, 1);
        let mut c = DMatrix::zeros(1, n);
        if n > 0 {
            for i in 0..n - 1 {
                a[(i, i + 1)] = 1.0;
            }
            for j in 0..n {
                a[(n - 1, j)] = -den[j];
                c[(0, j)] = num[j] - d0 * den[j];
            }
            b[(n - 1, 0)] = 1.0;
        }
        Ok(StateSpace::new(a, b, c, DMatrix::from_element(1, 1, d0)).balanced())
    }

    /// Similarity by a diagonal of powers of two that equalizes row and column norms of A.
    pub fn balanced(self) -> Self {
        let n = self.order();
        let mut t = vec![1.0f64; n];
        let mut a = self.a.clone();
        for _ in 0..100 {
            let mut converged = true;
            for i in 0..n {
                let (mut r, mut c) = (0.0, 0.0);
                for j in 0..n {
                    if j != i {
                        r += a[(i, j)].abs();
                        c += a[(j, i)].abs();
                    }
                }
                if r == 0.0 || c == 0.0 {
                    continue;
                }
                let mut f = 1.0;
                let s = r + c;
                let (mut rr, mut cc) = (r, c);
                while cc < rr / 2.0 {
                    f *= 2.0;
                    cc *= 2.0;
                    rr /= 2.0;
                }
                while cc >= rr * 2.0 {
                    f /= 2.0;
                    cc /= 2.0;
                    rr *= 2.0;
                }
                if (rr + cc) < 0.95 * s {
                    converged = false;
                    t[i] *= f;
                    for j in 0..n {
                        a[(i, j)] /= f;
                        a[(j, i)] *= f;
                    }
                }
            }
            if converged {
                break;
            }
        }
        // x = T z: A' = T^-1 A T, B' = T^-1 B, C' = C T.
        let mut b = self.b.clone();
        let mut c = self.c.clone();
        for i in 0..n {
            for k in 0..b.ncols() {
                b[(i, k)] /= t[i];
            }
            for k in 0..c.nrows() {
                c[(k, i)] *= t[i];
            }
        }
        StateSpace::new(a, b, c, self.d)
    }

    /// `u -> self -> next -> y`.
    pub fn series(&self, next: &StateSpace) -> StateSpace {
        let (n1, n2) = (self.order(), next.order());
        let mut a = DMatrix::zeros(n1 + n2, n1 + n2);
        a.view_mut((0, 0), (n1, n1)).copy_from(&self.a);
        a.view_mut((n1, n1), (n2, n2)).copy_from(&next.a);
        a.view_mut((n1, 0), (n2, n1))
            .copy_from(&(&next.b * &self.c));
        let mut b = DMatrix::zeros(n1 + n2, self.b.ncols());
        b.view_mut((0, 0), (n1, self.b.ncols())).copy_from(&self.b);
        b.view_mut((n1, 0), (n2, self.b.ncols()))
            .copy_from(&(&next.b * &self.d));
        let mut c = DMatrix::zeros(next.c.nrows(), n1 + n2);
        c.view_mut((0, 0), (next.c.nrows(), n1))
            .copy_from(&(&next.d * &self.c));
        c.view_mut((0, n1), (next.c.nrows(), n2)).copy_from(&next.c);
        StateSpace::new(a, b, c, &next.d * &self.d)
    }

    /// Sum of two SISO systems driven by the same input.
    pub fn parallel(&self, other: &StateSpace) -> StateSpace {
        let (n1, n2) = (self.order(), other.order());
        let mut a = DMatrix::zeros(n1 + n2, n1 + n2);
        a.view_mut((0, 0), (n1, n1)).copy_from(&self.a);
        a.view_mut((n1, n1), (n2, n2)).copy_from(&other.a);
        let mut b = DMatrix::zeros(n1 + n2, 1);
        b.view_mut((0, 0), (n1, 1)).copy_from(&self.b);
        b.view_mut((n1, 0), (n2, 1)).copy_from(&other.b);
        let mut c = DMatrix::zeros(1, n1 + n2);
        c.view_mut((0, 0), (1, n1)).copy_from(&self.c);
        c.view_mut((0, n1), (1, n2)).copy_from(&other.c);
        StateSpace::new(a, b, c, &self.d + &other.d)
    }

    /// Closed loop of a SISO `plant` with `ctrl` in its feedback path:
    /// `u = r + sign * ctrl(y)`, `y = plant(u)`; input r, output y.
    /// `sign = +1.0` is positive feedback (the PPF), `-1.0` the usual negative feedback.
    pub fn feedback(&self, ctrl: &StateSpace, sign: f64) -> Result<StateSpace, DesignError> {
        let (np, nc) = (self.order(), ctrl.order());
        let dp = self.d[(0, 0)];
        let dc = ctrl.d[(0, 0)];
        let e = 1.0 - sign * dp * dc;
        if e.abs() < 1e-12 {
            return Err(DesignError::Singular {
                what: "algebraic loop of the feedback",
            });
        }
        // y = (Cp xp + Dp r + sign Dp Cc xc) / e ; u = r + sign (Cc xc + Dc y)
        let cy_p = &self.c / e;
        let cy_c = &ctrl.c * (sign * dp / e);
        let dy = dp / e;
        let n = np + nc;
        let mut a = DMatrix::zeros(n, n);
        let mut b = DMatrix::zeros(n, 1);
        let mut c = DMatrix::zeros(1, n);
        // u = (1 + sign Dc dy) r + sign Dc cy_p xp + sign (Cc + Dc cy_c) xc
        let du = 1.0 + sign * dc * dy;
        let cu_p = &cy_p * (sign * dc);
        let cu_c = (&ctrl.c + &cy_c * dc) * sign;
        a.view_mut((0, 0), (np, np))
            .copy_from(&(&self.a + &self.b * &cu_p));
        a.view_mut((0, np), (np, nc)).copy_from(&(&self.b * &cu_c));
        a.view_mut((np, 0), (nc, np)).copy_from(&(&ctrl.b * &cy_p));
        a.view_mut((np, np), (nc, nc))
            .copy_from(&(&ctrl.a + &ctrl.b * &cy_c));
        b.view_mut((0, 0), (np, 1)).copy_from(&(&self.b * du));
        b.view_mut((np, 0), (nc, 1)).copy_from(&(&ctrl.b * dy));
        c.view_mut((0, 0), (1, np)).copy_from(&cy_p);
        c.view_mut((0, np), (1, nc)).copy_from(&cy_c);
        Ok(StateSpace::new(a, b, c, DMatrix::from_element(1, 1, dy)))
    }

    /// Closed loop of a two-input controller `u = ctrl([r, y])` (e.g. an RST) around a
    /// strictly proper SISO plant `y = self(u)`; input r, output y. Works for continuous and
    /// discrete models alike.
    pub fn close_two_input(&self, ctrl: &StateSpace) -> Result<StateSpace, DesignError> {
        if self.d[(0, 0)] != 0.0 {
            return Err(DesignError::InvalidParameter {
                name: "plant D",
                value: self.d[(0, 0)],
                reason: "plant must be strictly proper",
            });
        }
        let (np, nc) = (self.order(), ctrl.order());
        let br = ctrl.b.column(0).into_owned();
        let by = ctrl.b.column(1).into_owned();
        let (dr, dy) = (ctrl.d[(0, 0)], ctrl.d[(0, 1)]);
        let n = np + nc;
        let mut a = DMatrix::zeros(n, n);
        a.view_mut((0, 0), (np, np))
            .copy_from(&(&self.a + &self.b * &self.c * dy));
        a.view_mut((0, np), (np, nc))
            .copy_from(&(&self.b * &ctrl.c));
        a.view_mut((np, 0), (nc, np)).copy_from(&(&by * &self.c));
        a.view_mut((np, np), (nc, nc)).copy_from(&ctrl.a);
        let mut b = DMatrix::zeros(n, 1);
        b.view_mut((0, 0), (np, 1)).copy_from(&(&self.b * dr));
        b.view_mut((np, 0), (nc, 1)).copy_from(&br);
        let mut c = DMatrix::zeros(1, n);
        c.view_mut((0, 0), (1, np)).copy_from(&self.c);
        Ok(StateSpace::new(a, b, c, DMatrix::zeros(1, 1)))
    }

    /// The eigenvalues of A, after balancing: a composed system (series, feedback) mixes
    /// states of very different scales (a lag's 1e-4 s against a mode's 1e-7 s^2), whose
    /// unbalanced eigenvalues can be off by hundreds of rad/s (a slow real pole wrongly in
    /// the right half-plane).
    pub fn poles(&self) -> Vec<Complex> {
        if self.order() == 0 {
            return Vec::new();
        }
        self.clone()
            .balanced()
            .a
            .complex_eigenvalues()
            .iter()
            .copied()
            .collect()
    }

    /// Transfer from input `input` to output 0 at complex frequency `x` (s or z):
    /// `C (x I - A)^-1 B + D`.
    pub fn eval(&self, x: Complex, input: usize) -> Complex {
        let n = self.order();
        let d = Complex::new(self.d[(0, input)], 0.0);
        if n == 0 {
            return d;
        }
        let m = DMatrix::<Complex>::from_fn(n, n, |i, j| {
            let diag = if i == j { x } else { Complex::new(0.0, 0.0) };
            diag - Complex::new(self.a[(i, j)], 0.0)
        });
        let rhs = DVector::<Complex>::from_fn(n, |i, _| Complex::new(self.b[(i, input)], 0.0));
        match m.lu().solve(&rhs) {
            Some(v) => (0..n).map(|i| v[i] * self.c[(0, i)]).sum::<Complex>() + d,
            None => Complex::new(f64::INFINITY, 0.0),
        }
    }

    /// Exact zero-order-hold discretization with period `h_s`, through the exponential of
    /// the augmented matrix `[[A, B], [0, 0]] h`.
    pub fn c2d_zoh(&self, h_s: f64) -> StateSpace {
        let (n, m) = (self.order(), self.b.ncols());
        let mut aug = DMatrix::zeros(n + m, n + m);
        aug.view_mut((0, 0), (n, n)).copy_from(&(&self.a * h_s));
        aug.view_mut((0, n), (n, m)).copy_from(&(&self.b * h_s));
        let e = aug.exp();
        StateSpace::new(
            e.view((0, 0), (n, n)).into_owned(),
            e.view((0, n), (n, m)).into_owned(),
            self.c.clone(),
            self.d.clone(),
        )
    }

    /// Tustin (bilinear) discretization with period `h_s`, prewarped at `prewarp_rad_s` when
    /// given (the response matches the continuous one exactly at that frequency).
    pub fn c2d_tustin(
        &self,
        h_s: f64,
        prewarp_rad_s: Option<f64>,
    ) -> Result<StateSpace, DesignError> {
        let h = tustin_effective_period(h_s, prewarp_rad_s)?;
        let n = self.order();
        let eye = DMatrix::<f64>::identity(n, n);
        let ima = &eye - &self.a * (h / 2.0);
        let lu = ima.clone().lu();
        let ad = lu
            .solve(&(&eye + &self.a * (h / 2.0)))
            .ok_or(DesignError::Singular {
                what: "Tustin (I - A h/2)",
            })?;
        let bd = lu
            .solve(&(&self.b * h))
            .ok_or(DesignError::Singular { what: "Tustin B" })?;
        let cd = ima
            .transpose()
            .lu()
            .solve(&self.c.transpose())
            .ok_or(DesignError::Singular { what: "Tustin C" })?
            .transpose();
        let dd = &self.d + &self.c * &bd * 0.5;
        Ok(StateSpace::new(ad, bd, cd, dd))
    }

    /// Response of a discrete model to a sequence of one input (all other inputs held 0).
    pub fn simulate_discrete(&self, input: usize, u: impl Iterator<Item = f64>) -> Vec<f64> {
        let mut x = DVector::<f64>::zeros(self.order());
        let bcol = self.b.column(input).into_owned();
        let crow = self.c.row(0).into_owned();
        let d = self.d[(0, input)];
        let mut out = Vec::new();
        for uk in u {
            out.push((&crow * &x)[(0, 0)] + d * uk);
            x = &self.a * &x + &bcol * uk;
        }
        out
    }
}

/// The period that, used in `s = (2/h)(z-1)/(z+1)`, makes Tustin exact at `prewarp_rad_s`.
pub fn tustin_effective_period(h_s: f64, prewarp_rad_s: Option<f64>) -> Result<f64, DesignError> {
    crate::error::require_positive("h_s", h_s)?;
    match prewarp_rad_s {
        None => Ok(h_s),
        Some(w) => {
            crate::error::require_positive("prewarp_rad_s", w)?;
            if w * h_s / 2.0 >= core::f64::consts::FRAC_PI_2 {
                return Err(DesignError::InvalidParameter {
                    name: "prewarp_rad_s",
                    value: w,
                    reason: "must be below the Nyquist frequency",
                });
            }
            Ok(2.0 * (w * h_s / 2.0).tan() / w)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::poly::Poly;

    #[test]
    fn zoh_of_first_order_lag_matches_closed_form() {
        // 1/(tau s + 1): a = exp(-h/tau), b = 1 - a.
        let tau = 0.01;
        let h = 0.001;
        let g =
            StateSpace::from_tf(&Tf::new(Poly::constant(1.0), Poly::new(vec![1.0, tau]))).unwrap();
        let gd = g.c2d_zoh(h);
        let a = (-h / tau).exp();
        let pole = gd.a[(0, 0)];
        let gain = (gd.c[(0, 0)] * gd.b[(0, 0)]) / (1.0 - a);
        assert!((pole - a).abs() < 1e-14, "pole {pole} vs {a}");
        assert!((gain - 1.0).abs() < 1e-12, "dc gain {gain}");
    }

    #[test]
    fn zoh_of_integrator_and_double_integrator() {
        // 1/s^2 with h: Ad = [[1, h], [0, 1]] in (pos, vel); step response y[k] = h^2 k^2 / 2.
        let g = StateSpace::from_tf(&Tf::new(
            Poly::constant(1.0),
            Poly::new(vec![0.0, 0.0, 1.0]),
        ))
        .unwrap();
        let h = 0.1;
        let y = g
            .c2d_zoh(h)
            .simulate_discrete(0, std::iter::repeat_n(1.0, 6));
        for (k, yk) in y.iter().enumerate() {
            let want = h * h * (k * k) as f64 / 2.0;
            assert!((yk - want).abs() < 1e-12, "k={k}: {yk} vs {want}");
        }
    }

    #[test]
    fn tustin_of_first_order_matches_hand_formula() {
        // a/(s + a) -> (a h/2)(1 + z^-1) / ((1 + a h/2) - (1 - a h/2) z^-1)
        let a = 100.0;
        let h = 0.001;
        let g = StateSpace::from_tf(&Tf::new(Poly::constant(a), Poly::new(vec![a, 1.0]))).unwrap();
        let gd = g.c2d_tustin(h, None).unwrap();
        let pole = gd.a[(0, 0)];
        let want = (1.0 - a * h / 2.0) / (1.0 + a * h / 2.0);
        assert!((pole - want).abs() < 1e-14);
        let z = Complex::from_polar(1.0, 0.3);
        let want_resp = (z + 1.0) * (a * h / 2.0) / (z * (1.0 + a * h / 2.0) - (1.0 - a * h / 2.0));
        assert!((gd.eval(z, 0) - want_resp).norm() < 1e-12);
    }

    #[test]
    fn prewarped_tustin_is_exact_at_the_prewarp_frequency() {
        let g = StateSpace::second_order(1.0, 2258.0, 0.5);
        let h = 50e-6;
        let w = 2258.0;
        let gd = g.c2d_tustin(h, Some(w)).unwrap();
        let z = Complex::from_polar(1.0, w * h);
        let cont = g.eval(Complex::new(0.0, w), 0);
        assert!(
            (gd.eval(z, 0) - cont).norm() < 1e-10,
            "{} vs {}",
            gd.eval(z, 0),
            cont
        );
    }

    #[test]
    fn feedback_of_integrator_is_first_order() {
        // 1/s under unity negative feedback -> 1/(s + 1)
        let g =
            StateSpace::from_tf(&Tf::new(Poly::constant(1.0), Poly::new(vec![0.0, 1.0]))).unwrap();
        let cl = g.feedback(&StateSpace::gain(1.0), -1.0).unwrap();
        let p = cl.poles();
        assert!((p[0].re + 1.0).abs() < 1e-12 && p[0].im.abs() < 1e-12);
        // Positive feedback of the same gain: 1/(s - 1), unstable.
        let cl = g.feedback(&StateSpace::gain(1.0), 1.0).unwrap();
        assert!((cl.poles()[0].re - 1.0).abs() < 1e-12);
    }

    #[test]
    fn from_tf_preserves_the_frequency_response() {
        let tf = Tf::new(
            Poly::new(vec![1.0, 2.290625e-5, 3.521875e-7]),
            Poly::new(vec![1.0, 3.178e-5, 4.206e-7, 3.499e-12, 1.113e-14]),
        );
        let ss = StateSpace::from_tf(&tf).unwrap();
        for w in [10.0, 1597.0, 1685.0, 5934.0, 3e4] {
            let s = Complex::new(0.0, w);
            let (a, b) = (tf.eval(s), ss.eval(s, 0));
            assert!(
                (a - b).norm() < 1e-9 * a.norm().max(1.0),
                "w={w}: {a} vs {b}"
            );
        }
    }
}
