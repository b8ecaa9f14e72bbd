//! Design of the runtime controllers: [`Design::new`] computes their coefficients (Tustin
//! images, the RST's realization and steady states) through `Result`; the controllers
//! themselves, whose `step` is allocation-free, are `microgrip-core`'s.

use crate::bezout::RstDesign;
use crate::error::{DesignError, require_positive};
use crate::models::{HacParams, PpfParams};
use crate::sos::BiquadDesign;
use microgrip_core::biquad::Biquad;
pub use microgrip_core::controllers::{
    Hac, OutputLimits, Ppf, RST_MAX_STATES, RateLimiter, Rst, RstCoefficients,
};
use nalgebra::DMatrix;

/// A runtime controller designed from its parameters at the tick `h_s`.
pub trait Design: Sized {
    type Params: ?Sized;
    fn new(p: &Self::Params, h_s: f64) -> Result<Self, DesignError>;
}

/// PPF (LAC): `K(z)`, the Tustin image of `+g / (1 + 2 xi_f s/w_f + s^2/w_f^2)` prewarped at
/// `w_f`. Its output is added to the command (positive position feedback).
impl Design for Ppf {
    type Params = PpfParams;
    fn new(p: &PpfParams, h_s: f64) -> Result<Self, DesignError> {
        p.validate()?;
        Ok(Ppf::from_filter(Biquad::tustin(
            [p.gain, 0.0, 0.0],
            p.den_ascending(),
            h_s,
            Some(p.wf_rad_s),
        )?))
    }
}

/// HAC: the Tustin image of `k/s` followed by the lag network `(1 + lead s)/(1 + lag s)` of
/// eq (16).
impl Design for Hac {
    type Params = HacParams;
    fn new(p: &HacParams, h_s: f64) -> Result<Self, DesignError> {
        p.validate()?;
        require_positive("h_s", h_s)?;
        let lag = Biquad::tustin([1.0, p.lead_s, 0.0], [1.0, p.lag_s, 0.0], h_s, None)?;
        Ok(Hac::from_coefficients(p.gain_per_s, h_s, lag)?)
    }
}

/// RST `S u = T r - R y` as a discrete state space (Tustin of the balanced continuous
/// realization), with precomputed steady states for a bumpless start.
impl Design for Rst {
    type Params = RstDesign;
    fn new(design: &RstDesign, h_s: f64) -> Result<Self, DesignError> {
        Ok(Rst::from_coefficients(&rst_coefficients(design, h_s)?)?)
    }
}

/// The RST's runtime coefficients.
pub fn rst_coefficients(design: &RstDesign, h_s: f64) -> Result<RstCoefficients, DesignError> {
    let ss = design.controller_ss().c2d_tustin(h_s, None)?;
    let n = ss.order();
    if n > RST_MAX_STATES {
        return Err(DesignError::TooManyStates {
            needed: n,
            max: RST_MAX_STATES,
        });
    }
    let mut k = RstCoefficients {
        n,
        a: [[0.0; RST_MAX_STATES]; RST_MAX_STATES],
        b_r: [0.0; RST_MAX_STATES],
        b_y: [0.0; RST_MAX_STATES],
        c: [0.0; RST_MAX_STATES],
        d_r: ss.d[(0, 0)],
        d_y: ss.d[(0, 1)],
        settle_y: [0.0; RST_MAX_STATES],
        settle_u: [0.0; RST_MAX_STATES],
    };
    for i in 0..n {
        for j in 0..n {
            k.a[i][j] = ss.a[(i, j)];
        }
        k.b_r[i] = ss.b[(i, 0)];
        k.b_y[i] = ss.b[(i, 1)];
        k.c[i] = ss.c[(0, i)];
    }
    // Steady states: [(I - A); C] x = [(b_r + b_y) y; u - (d_r + d_y) y], least squares
    // (I - A is singular: the integrator). Two right-hand sides: (y=1,u=0) and (y=0,u=1).
    let mut m = DMatrix::<f64>::zeros(n + 1, n);
    let mut rhs = DMatrix::<f64>::zeros(n + 1, 2);
    for i in 0..n {
        for j in 0..n {
            m[(i, j)] = if i == j { 1.0 } else { 0.0 } - ss.a[(i, j)];
        }
        m[(n, i)] = ss.c[(0, i)];
        rhs[(i, 0)] = ss.b[(i, 0)] + ss.b[(i, 1)];
    }
    rhs[(n, 0)] = -(k.d_r + k.d_y);
    rhs[(n, 1)] = 1.0;
    let sol = m
        .svd(true, true)
        .solve(&rhs, 1e-12)
        .map_err(|_| DesignError::Singular {
            what: "RST steady state",
        })?;
    for i in 0..n {
        k.settle_y[i] = sol[(i, 0)];
        k.settle_u[i] = sol[(i, 1)];
    }
    Ok(k)
}
