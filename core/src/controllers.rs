//! Runtime controllers, one instance per arm, stepped at the tick rate. Their coefficients
//! come from design (`microgrip-control`'s `runtime`, through `Result`); every `step` is
//! allocation-free and branch-light.

use crate::biquad::{Biquad, BiquadState};
use crate::error::{ParamError, require_positive};
use serde::{Deserialize, Serialize};

/// PPF (LAC): `K(z)`, the Tustin image of `+g / (1 + 2 xi_f s/w_f + s^2/w_f^2)` prewarped at
/// `w_f`. Its output is added to the command (positive position feedback).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ppf {
    filter: Biquad,
    state: BiquadState,
}

impl Ppf {
    /// The PPF of the Tustin section `filter` (`Design::new` in `microgrip-control` builds it),
    /// at rest.
    pub fn from_filter(filter: Biquad) -> Self {
        Ppf {
            filter,
            state: BiquadState::default(),
        }
    }

    #[inline(always)]
    pub fn step(&mut self, y_um: f64) -> f64 {
        self.filter.process(&mut self.state, y_um)
    }

    /// Steady state at a constant measurement (output `g * y`).
    pub fn settle_at(&mut self, y_um: f64) {
        self.state = self.filter.steady_state(y_um);
    }

    /// The output the next `step(y_um)` would give, without changing state.
    pub fn peek(&self, y_um: f64) -> f64 {
        self.filter.peek(&self.state, y_um)
    }

    pub fn dc_gain(&self) -> f64 {
        self.filter.dc_gain()
    }

    /// The coefficients (a second state runs on them: the PPF's response to the trajectory).
    pub fn biquad(&self) -> &Biquad {
        &self.filter
    }
}

/// HAC: the Tustin image of `k/s` followed by the lag network `(1 + lead s)/(1 + lag s)` of
/// eq (16). Anti-windup by conditional integration: the integrator holds while the command is
/// limited and the error would push it further into the limit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hac {
    k_h_2: f64,
    integ: f64,
    e_prev: f64,
    lag: Biquad,
    lag_state: BiquadState,
}

impl Hac {
    /// The HAC of integral gain `gain_per_s` at tick `h_s`, followed by the lag network
    /// `lag` (eq 16's, Tustin), at rest.
    pub fn from_coefficients(gain_per_s: f64, h_s: f64, lag: Biquad) -> Result<Self, ParamError> {
        require_positive("hac.gain_per_s", gain_per_s)?;
        require_positive("h_s", h_s)?;
        Ok(Hac {
            k_h_2: gain_per_s * h_s / 2.0,
            integ: 0.0,
            e_prev: 0.0,
            lag,
            lag_state: BiquadState::default(),
        })
    }

    /// One tick. `limited` is the sign of the previous command's limiting (+1 high, -1 low,
    /// 0 free): integration stops only in the direction that deepens the limit.
    #[inline(always)]
    pub fn step(&mut self, e_um: f64, limited: f64) -> f64 {
        let inc = self.k_h_2 * (e_um + self.e_prev);
        self.e_prev = e_um;
        // inc * limited > 0 means the increment drives further into the active limit.
        if inc * limited <= 0.0 {
            self.integ += inc;
        }
        self.lag.process(&mut self.lag_state, self.integ)
    }

    /// Bumpless start: the output holds `v` (integrator and lag in steady state at `v`).
    pub fn start_from(&mut self, v: f64, e_um: f64) {
        self.integ = v;
        self.e_prev = e_um;
        self.lag_state = self.lag.steady_state(v);
    }

    /// Adds `v` to the output from now on, as if the integrator had always held `v` more:
    /// the response to the error is unchanged (no transient), only the level moves.
    pub fn shift_output(&mut self, v: f64) {
        self.integ += v;
        self.lag.add_steady(&mut self.lag_state, v);
    }
}

/// Maximum controller order of the runtime RST form.
pub const RST_MAX_STATES: usize = 12;

/// RST `S u = T r - R y` as a discrete state space (Tustin of the balanced continuous
/// realization), with precomputed steady states for a bumpless start: its coefficients
/// ([`RstCoefficients`]) and its state, apart. Anti-windup: the state holds while the command
/// is limited (see [`Rst::advance`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rst {
    k: RstCoefficients,
    x: [f64; RST_MAX_STATES],
}

/// The RST's discrete state space and its two steady states (design computes them: the
/// Tustin image of the controller's balanced realization, and a least-squares solve).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RstCoefficients {
    /// The order (at most [`RST_MAX_STATES`]); the arrays beyond it are unused.
    pub n: usize,
    pub a: [[f64; RST_MAX_STATES]; RST_MAX_STATES],
    pub b_r: [f64; RST_MAX_STATES],
    pub b_y: [f64; RST_MAX_STATES],
    pub c: [f64; RST_MAX_STATES],
    pub d_r: f64,
    pub d_y: f64,
    /// Steady state for r = y = 1 with output 0, and for output 1 with r = y = 0.
    pub settle_y: [f64; RST_MAX_STATES],
    pub settle_u: [f64; RST_MAX_STATES],
}

impl Rst {
    /// The RST of `k`, at rest.
    pub fn from_coefficients(k: &RstCoefficients) -> Result<Self, ParamError> {
        if k.n > RST_MAX_STATES {
            return Err(ParamError {
                name: "rst order",
                value: k.n as f64,
                reason: "more states than the runtime form holds (RST_MAX_STATES)",
            });
        }
        Ok(Rst {
            k: k.clone(),
            x: [0.0; RST_MAX_STATES],
        })
    }

    pub fn order(&self) -> usize {
        self.k.n
    }

    /// The command for this tick (no state change).
    #[inline]
    pub fn output(&self, r_um: f64, y_um: f64) -> f64 {
        let n = self.k.n.min(RST_MAX_STATES);
        let mut u = self.k.d_r * r_um + self.k.d_y * y_um;
        for i in 0..n {
            u += self.k.c[i] * self.x[i];
        }
        u
    }

    /// Advances the state by one tick. The caller skips this while the command is limited
    /// (anti-windup by freezing the controller state).
    #[inline]
    pub fn advance(&mut self, r_um: f64, y_um: f64) {
        let n = self.k.n.min(RST_MAX_STATES);
        let mut next = [0.0; RST_MAX_STATES];
        for (i, row) in self.k.a.iter().enumerate().take(n) {
            let mut acc = self.k.b_r[i] * r_um + self.k.b_y[i] * y_um;
            for (a, x) in row.iter().zip(&self.x).take(n) {
                acc += a * x;
            }
            next[i] = acc;
        }
        self.x = next;
    }

    /// Adds `v` to the output from now on (the integrator's direction of the state, which
    /// holds its output at r = y = 0): the response to the reference and the measurement is
    /// unchanged, only the level moves.
    pub fn shift_output(&mut self, v: f64) {
        for i in 0..self.k.n {
            self.x[i] += self.k.settle_u[i] * v;
        }
    }

    /// Bumpless start mid-motion: the state of a steady state at `y`, with the output
    /// `u` at the reference `r` (which may differ from `y`: the direct feedthrough of the
    /// tracking error is taken off).
    pub fn start_tracking(&mut self, y_um: f64, r_um: f64, u_v: f64) {
        self.start_from(y_um, u_v - self.k.d_r * (r_um - y_um));
    }

    /// Bumpless start at measurement `y` (with reference `r = y`) and command `u`.
    pub fn start_from(&mut self, y_um: f64, u_v: f64) {
        for i in 0..self.k.n {
            self.x[i] = self.k.settle_y[i] * y_um + self.k.settle_u[i] * u_v;
        }
    }

    pub fn reset(&mut self) {
        self.x = [0.0; RST_MAX_STATES];
    }
}

/// Voltage and slew limits of one arm's command (piezo volts).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct OutputLimits {
    pub min_v: f64,
    pub max_v: f64,
    /// Largest change of the command in one tick (V).
    pub max_step_v: f64,
}

impl OutputLimits {
    pub fn new(min_v: f64, max_v: f64, slew_v_per_s: f64, h_s: f64) -> Result<Self, ParamError> {
        crate::error::require_finite("min_v", min_v)?;
        crate::error::require_finite("max_v", max_v)?;
        require_positive("slew_v_per_s", slew_v_per_s)?;
        if min_v > 0.0 || max_v < 0.0 || min_v >= max_v {
            return Err(ParamError {
                name: "min_v..max_v",
                value: min_v,
                reason: "must contain 0 V",
            });
        }
        Ok(OutputLimits {
            min_v,
            max_v,
            max_step_v: slew_v_per_s * h_s,
        })
    }

    /// Clamps `u` to the voltage range and to one slew step from `prev`; returns the command
    /// and the sign of the limiting (+1 high, -1 low, 0 none).
    #[inline(always)]
    pub fn apply(&self, u: f64, prev: f64) -> (f64, f64) {
        let lo = self.min_v.max(prev - self.max_step_v);
        let hi = self.max_v.min(prev + self.max_step_v);
        if u > hi {
            (hi, 1.0)
        } else if u < lo {
            (lo, -1.0)
        } else {
            (u, 0.0)
        }
    }
}

/// Reference shaping: a rate limiter on the setpoint (um per tick).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct RateLimiter {
    value: f64,
    max_step: f64,
}

impl RateLimiter {
    /// `max_rate_per_s` may be infinite: no limit (a tool's setpoint that steps).
    pub fn new(initial: f64, max_rate_per_s: f64, h_s: f64) -> Result<Self, ParamError> {
        if max_rate_per_s.is_nan() || max_rate_per_s <= 0.0 {
            return Err(ParamError {
                name: "max_rate_per_s",
                value: max_rate_per_s,
                reason: "must be > 0 (infinite: no limit)",
            });
        }
        require_positive("h_s", h_s)?;
        Ok(RateLimiter {
            value: initial,
            max_step: max_rate_per_s * h_s,
        })
    }

    /// One tick toward `target`; the last step lands exactly on it (clients compare the
    /// reference with the setpoint for equality to know shaping is over).
    #[inline(always)]
    pub fn step(&mut self, target: f64) -> f64 {
        let d = target - self.value;
        self.value = if d.abs() <= self.max_step {
            target
        } else {
            self.value + self.max_step.copysign(d)
        };
        self.value
    }

    pub fn value(&self) -> f64 {
        self.value
    }

    pub fn reset_to(&mut self, v: f64) {
        self.value = v;
    }

    /// Changes the rate (a per-command speed); `max_rate_per_s` must be > 0.
    pub fn set_rate(&mut self, max_rate_per_s: f64, h_s: f64) {
        self.max_step = max_rate_per_s * h_s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unlimited_rate_limiter_passes_the_target_through() {
        let mut r = RateLimiter::new(0.0, f64::INFINITY, 50e-6).unwrap();
        assert_eq!(r.step(123.25), 123.25);
        assert_eq!(r.step(-7.5), -7.5);
        assert!(RateLimiter::new(0.0, f64::NAN, 50e-6).is_err());
        assert!(RateLimiter::new(0.0, 0.0, 50e-6).is_err());
    }

    #[test]
    fn rate_limiter_lands_exactly_on_the_target() {
        // 0.1 + (2.5 - 0.1) is not 2.5 in floating point for every pair; the limiter must be.
        for (start, target) in [(0.1, 2.5), (0.3, -1.7), (1.0 / 3.0, 2.0 / 7.0), (-4.9, 4.9)] {
            let mut r = RateLimiter::new(start, 1e4, 50e-6).unwrap();
            let mut n = 0;
            while r.step(target) != target {
                n += 1;
                assert!(n < 100, "never reached {target} from {start}");
            }
            // And the rate holds on the way: 0.5 um per tick here.
            let mut r = RateLimiter::new(start, 1e4, 50e-6).unwrap();
            let mut prev = start;
            for _ in 0..20 {
                let v = r.step(target);
                assert!((v - prev).abs() <= 0.5 + 1e-12);
                prev = v;
            }
        }
    }
}
