//! Real polynomials with ascending coefficients, and their roots.

use crate::Complex;
use nalgebra::DMatrix;

/// A real polynomial `c[0] + c[1] x + ... + c[n] x^n` (ascending coefficients).
#[derive(Clone, Debug, PartialEq)]
pub struct Poly {
    c: Vec<f64>,
}

impl Poly {
    /// From ascending coefficients; trailing (highest-order) exact zeros are dropped.
    pub fn new(ascending: Vec<f64>) -> Self {
        let mut c = ascending;
        while c.len() > 1 && c[c.len() - 1] == 0.0 {
            c.pop();
        }
        if c.is_empty() {
            c.push(0.0);
        }
        Poly { c }
    }

    /// From descending coefficients (the `[s^n, ..., s, 1]` order of textbooks and MATLAB).
    pub fn from_descending(descending: &[f64]) -> Self {
        Poly::new(descending.iter().rev().copied().collect())
    }

    pub fn constant(k: f64) -> Self {
        Poly::new(vec![k])
    }

    /// The monomial `x`.
    pub fn x() -> Self {
        Poly::new(vec![0.0, 1.0])
    }

    /// Monic polynomial with the given roots; complex roots must come in conjugate pairs
    /// (the imaginary part of the product is discarded).
    pub fn from_roots(roots: &[Complex]) -> Self {
        let mut acc = vec![Complex::new(1.0, 0.0)];
        for r in roots {
            let mut next = vec![Complex::new(0.0, 0.0); acc.len() + 1];
            for (i, a) in acc.iter().enumerate() {
                next[i] -= a * r;
                next[i + 1] += a;
            }
            acc = next;
        }
        Poly::new(acc.iter().map(|z| z.re).collect())
    }

    pub fn coeffs(&self) -> &[f64] {
        &self.c
    }

    pub fn degree(&self) -> usize {
        self.c.len() - 1
    }

    pub fn leading(&self) -> f64 {
        self.c[self.c.len() - 1]
    }

    pub fn is_zero(&self) -> bool {
        self.c.iter().all(|&v| v == 0.0)
    }

    pub fn eval(&self, x: f64) -> f64 {
        self.c.iter().rev().fold(0.0, |acc, &k| acc * x + k)
    }

    pub fn eval_c(&self, z: Complex) -> Complex {
        self.c
            .iter()
            .rev()
            .fold(Complex::new(0.0, 0.0), |acc, &k| acc * z + k)
    }

    pub fn scale(&self, k: f64) -> Poly {
        Poly::new(self.c.iter().map(|v| v * k).collect())
    }

    pub fn mul(&self, other: &Poly) -> Poly {
        let mut out = vec![0.0; self.c.len() + other.c.len() - 1];
        for (i, a) in self.c.iter().enumerate() {
            for (j, b) in other.c.iter().enumerate() {
                out[i + j] += a * b;
            }
        }
        Poly::new(out)
    }

    pub fn add(&self, other: &Poly) -> Poly {
        let n = self.c.len().max(other.c.len());
        Poly::new((0..n).map(|i| self.get(i) + other.get(i)).collect())
    }

    pub fn sub(&self, other: &Poly) -> Poly {
        self.add(&other.scale(-1.0))
    }

    /// Coefficient of `x^i` (0 beyond the degree).
    pub fn get(&self, i: usize) -> f64 {
        self.c.get(i).copied().unwrap_or(0.0)
    }

    pub fn derivative(&self) -> Poly {
        if self.c.len() == 1 {
            return Poly::constant(0.0);
        }
        Poly::new(
            self.c
                .iter()
                .enumerate()
                .skip(1)
                .map(|(i, v)| v * i as f64)
                .collect(),
        )
    }

    /// The polynomial in the scaled variable: `q(p) = self(w0 * p)`.
    /// Used to condition problems in rad/s (s = 5000 p keeps coefficients near 1).
    pub fn scale_var(&self, w0: f64) -> Poly {
        let mut k = 1.0;
        Poly::new(
            self.c
                .iter()
                .map(|v| {
                    let out = v * k;
                    k *= w0;
                    out
                })
                .collect(),
        )
    }

    /// Roots from the eigenvalues of the companion matrix of the polynomial in a scaled
    /// variable (so that coefficients spanning many decades stay well conditioned).
    pub fn roots(&self) -> Vec<Complex> {
        let n = self.degree();
        if n == 0 {
            return Vec::new();
        }
        // Exact zero roots first: they make the scale estimate below meaningless.
        let zeros = self.c.iter().take_while(|v| **v == 0.0).count();
        let reduced = Poly::new(self.c[zeros..].to_vec());
        let mut out = vec![Complex::new(0.0, 0.0); zeros];
        let m = reduced.degree();
        if m == 0 {
            return out;
        }
        let w0 = (reduced.c[0] / reduced.leading())
            .abs()
            .powf(1.0 / m as f64);
        let w0 = if w0.is_finite() && w0 > 0.0 { w0 } else { 1.0 };
        let q = reduced.scale_var(w0);
        let lead = q.leading();
        let mut comp = DMatrix::<f64>::zeros(m, m);
        for i in 0..m {
            comp[(0, i)] = -q.c[m - 1 - i] / lead;
        }
        for i in 1..m {
            comp[(i, i - 1)] = 1.0;
        }
        out.extend(comp.complex_eigenvalues().iter().map(|z| z * w0));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roots_of_known_polynomial() {
        // (s + 1)(s + 2)(s^2 + 2 s + 5): roots -1, -2, -1 +- 2j
        let p = Poly::from_descending(&[1.0, 5.0, 13.0, 19.0, 10.0]);
        let r = p.roots();
        assert_eq!(r.len(), 4);
        for (re, im) in [(-2.0, 0.0), (-1.0, -2.0), (-1.0, 0.0), (-1.0, 2.0)] {
            let want = Complex::new(re, im);
            assert!(
                r.iter().any(|z| (z - want).norm() < 1e-9),
                "{want} not in {r:?}"
            );
        }
    }

    #[test]
    fn roots_survive_wide_coefficient_range() {
        // Poles of the paper's D(s) denominator scale: 1e-14 s^4 ... 1.
        let p = Poly::from_roots(&[
            Complex::new(-31.5, 1596.8),
            Complex::new(-31.5, -1596.8),
            Complex::new(-125.8, 5932.8),
            Complex::new(-125.8, -5932.8),
        ]);
        let p = p.scale(1.0 / p.get(0));
        for z in p.roots() {
            assert!(p.eval_c(z).norm() < 1e-9, "residual at {z}");
        }
    }

    #[test]
    fn from_roots_and_products_agree() {
        let a = Poly::from_roots(&[Complex::new(-3.0, 0.0)]);
        let b = Poly::from_roots(&[Complex::new(-4.0, 0.0)]);
        assert_eq!(a.mul(&b).coeffs(), &[12.0, 7.0, 1.0]);
        assert_eq!(a.scale_var(2.0).coeffs(), &[3.0, 2.0]);
        assert_eq!(a.mul(&b).derivative().coeffs(), &[7.0, 2.0]);
    }
}
