//! Fixed-size discrete LTI blocks for the allocation-free plant step.

use microgrip_control::ss::StateSpace;

/// `x[k+1] = A x + B u`, with two outputs read from the state: the true tip deflection
/// (D's output) and the filtered measurement (F's output).
///
/// The plant is D (first `upper` states) in series with F, so A is block lower-triangular:
/// the first `upper` rows only read the first `upper` states. The step skips that zero block
/// (a quarter of the multiply-adds); the constructor checks the zeros are exact.
#[derive(Clone, Debug, PartialEq)]
pub struct DiscreteLti<const N: usize> {
    a: [[f64; N]; N],
    b: [f64; N],
    c_true: [f64; N],
    c_meas: [f64; N],
    x: [f64; N],
    upper: usize,
}

impl<const N: usize> DiscreteLti<N> {
    /// From a discrete state space with N states, one input, the two output rows, and the
    /// size of the leading block that does not read the later states.
    pub fn from_discrete(sys: &StateSpace, c_true: &[f64], c_meas: &[f64], upper: usize) -> Self {
        assert_eq!(sys.order(), N, "state count");
        assert!(upper <= N);
        // The block is zero in exact arithmetic (D feeds F, never the reverse); the matrix
        // exponential of some realizations leaves round-off there (4e-18 for a frequency-scaled
        // rational D), which the step then skips.
        let scale = sys.a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for i in 0..upper {
            for j in upper..N {
                assert!(
                    sys.a[(i, j)].abs() <= 1e-12 * scale,
                    "A must be block lower-triangular: a[{i}][{j}] = {}",
                    sys.a[(i, j)]
                );
            }
        }
        let mut me = DiscreteLti {
            a: [[0.0; N]; N],
            b: [0.0; N],
            c_true: [0.0; N],
            c_meas: [0.0; N],
            x: [0.0; N],
            upper,
        };
        for i in 0..N {
            for j in 0..N {
                me.a[i][j] = sys.a[(i, j)];
            }
            me.b[i] = sys.b[(i, 0)];
            me.c_true[i] = c_true[i];
            me.c_meas[i] = c_meas[i];
        }
        me
    }

    #[inline(always)]
    pub fn true_output(&self) -> f64 {
        dot(&self.c_true, &self.x)
    }

    #[inline(always)]
    pub fn measured_output(&self) -> f64 {
        dot(&self.c_meas, &self.x)
    }

    #[inline]
    pub fn step(&mut self, u: f64) {
        let mut next = [0.0; N];
        let upper = self.upper.min(N);
        for i in 0..upper {
            let mut acc = self.b[i] * u;
            for j in 0..upper {
                acc += self.a[i][j] * self.x[j];
            }
            next[i] = acc;
        }
        for i in upper..N {
            next[i] = dot(&self.a[i], &self.x) + self.b[i] * u;
        }
        self.x = next;
    }

    pub fn reset(&mut self) {
        self.x = [0.0; N];
    }
}

#[inline(always)]
fn dot<const N: usize>(a: &[f64; N], b: &[f64; N]) -> f64 {
    let mut s = 0.0;
    for i in 0..N {
        s += a[i] * b[i];
    }
    s
}
