//! One arm's two-degree-of-freedom reference path at runtime: the trajectory, the linear
//! inverse of the plant and its hysteresis-compensated voltage, the loop's delayed reference
//! and the speed planning of a move. `microgrip-control`'s `feedforward` designs it (its
//! comment has the whole construction); `step` allocates nothing. The coefficients
//! ([`Feedforward`]) are apart from the state they run ([`FeedforwardState`]): an arm holds a
//! feedforward per mode and one state, that of the move in progress.

use crate::biquad::{Biquad, BiquadState};
use crate::error::{ParamError, require_finite, require_positive};
use crate::hysteresis::Hysteresis;
use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

/// Second-order sections of the feedforward filter, at most (`R / G` needs 4 for a plant of
/// 8 poles and 2 zeros, the form every `Dynamics` has; one spare).
pub const MAX_SECTIONS: usize = 5;
/// Where the trajectory counts as arrived (um): ~40 tau after a 5 um step.
const ARRIVED_UM: f64 = 1e-9;
/// How close to its static value the linear inverse's voltage is once its ringing has died
/// out (V): a tenth of a 16-bit DAC step behind a x50 amplifier.
const QUIET_V: f64 = 1e-3;
/// Windows of the voltage-rise table: every length from 1 to 64 ticks, then doubling to 2^15
/// ticks (1.6 s at 20 kHz; longer ones take the last, the largest).
pub const RISE_EXACT: usize = 64;
pub const RISE_TABLE: usize = RISE_EXACT + 9;

/// The window length (ticks) of entry `i` of the voltage-rise table.
pub fn rise_window_ticks(i: usize) -> usize {
    if i < RISE_EXACT {
        i + 1
    } else {
        RISE_EXACT << (i + 1 - RISE_EXACT)
    }
}

/// The first entry whose window is at least `ticks` long (the last one beyond).
fn rise_window_index(ticks: f64) -> usize {
    if ticks <= RISE_EXACT as f64 {
        (ticks as usize).max(1) - 1
    } else {
        let doublings = libm::ceil(libm::log2(ticks / RISE_EXACT as f64)) as usize;
        (RISE_EXACT - 1 + doublings).min(RISE_TABLE - 1)
    }
}
/// Longest delay of the loop's reference (ticks).
pub const DELAY_CAPACITY: usize = 4;

/// What one tick of the feedforward gives the loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeedforwardOut {
    /// The reference the feedback tracks (um): the trajectory, delayed.
    pub reference_um: f64,
    /// The feedforward voltage (V).
    pub command_v: f64,
}

/// One arm's reference filter and feedforward, its coefficients: allocation-free `step` of a
/// [`FeedforwardState`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Feedforward {
    reference: [Biquad; MAX_SECTIONS],
    reference_sections: usize,
    inverse: [Biquad; MAX_SECTIONS],
    inverse_sections: usize,
    inverse_gain: f64,
    /// The linear inverse's largest rise of its unit step response (V/um) over each window of
    /// `rise_window_ticks`, nondecreasing: what a move's speed is planned from.
    #[serde(with = "BigArray")]
    window_rise_v_per_um: [f64; RISE_TABLE],
    tick_s: f64,
    delay_whole: usize,
    delay_frac: f64,
    alpha0_um_v: f64,
    /// The linear inverse's static gain (V/um): where it settles for a constant setpoint.
    static_v_per_um: f64,
}

/// What a [`Feedforward`] remembers from tick to tick: its sections' states, the trajectory's
/// recent samples (the loop's delay), and the voltage it has added up.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FeedforwardState {
    reference: [BiquadState; MAX_SECTIONS],
    inverse: [BiquadState; MAX_SECTIONS],
    /// Trajectory samples, newest at `head`.
    history: [f64; DELAY_CAPACITY],
    head: usize,
    linear_prev_v: f64,
    command_v: f64,
    /// The trajectory has arrived and the inverse's ringing has died out (last step).
    quiet: bool,
}

impl FeedforwardState {
    /// Every feedforward at rest at 0 um (the state `Feedforward::at_rest(0.0)` gives).
    pub const ZERO: FeedforwardState = FeedforwardState {
        reference: [BiquadState::ZERO; MAX_SECTIONS],
        inverse: [BiquadState::ZERO; MAX_SECTIONS],
        history: [0.0; DELAY_CAPACITY],
        head: 0,
        linear_prev_v: 0.0,
        command_v: 0.0,
        quiet: true,
    };

    /// Takes the voltage the hysteresis inverse has added up so far and starts it again from
    /// 0 V; the trajectory and the linear inverse go on untouched (`ArmController` hands the
    /// voltage to the feedback, so the command does not change).
    pub fn take_voltage(&mut self) -> f64 {
        core::mem::take(&mut self.command_v)
    }

    /// The feedforward voltage of the last step (V).
    pub fn command_v(&self) -> f64 {
        self.command_v
    }

    /// True when, at the last step, the trajectory had arrived at the setpoint and the
    /// inverse's ringing had died out (its voltage within `QUIET_V` of its static value): a
    /// move is over, and another feedforward could take over without a bump in the motion.
    pub fn is_quiet(&self) -> bool {
        self.quiet
    }
}

/// What a feedforward is built from (design computes it: `microgrip-control`'s
/// `feedforward`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeedforwardParts {
    /// The trajectory's sections (the first `reference_sections` are used).
    pub reference: [Biquad; MAX_SECTIONS],
    pub reference_sections: usize,
    /// The inverse's sections (the first `inverse_sections`), after the gain `inverse_gain`.
    pub inverse: [Biquad; MAX_SECTIONS],
    pub inverse_sections: usize,
    pub inverse_gain: f64,
    /// The linear inverse's largest rise of its unit step response (V/um) over each window of
    /// [`rise_window_ticks`], nondecreasing.
    pub window_rise_v_per_um: [f64; RISE_TABLE],
    pub tick_s: f64,
    /// The loop's delay in ticks (at most `DELAY_CAPACITY - 1`).
    pub delay_ticks: f64,
    /// The nominal static gain the linear inverse assumes (um/V).
    pub alpha0_um_v: f64,
}

impl Feedforward {
    /// The feedforward of `p` (its state starts as [`FeedforwardState::ZERO`] or
    /// [`Feedforward::at_rest`]).
    pub fn from_parts(p: &FeedforwardParts) -> Result<Self, ParamError> {
        if !(p.reference_sections <= MAX_SECTIONS && p.inverse_sections <= MAX_SECTIONS) {
            return Err(ParamError {
                name: "feedforward sections",
                value: p.reference_sections.max(p.inverse_sections) as f64,
                reason: "more than MAX_SECTIONS",
            });
        }
        if !(p.delay_ticks >= 0.0 && p.delay_ticks <= (DELAY_CAPACITY - 1) as f64) {
            return Err(ParamError {
                name: "feedforward delay",
                value: p.delay_ticks,
                reason: "must be between 0 and 3 ticks",
            });
        }
        require_positive("tick_s", p.tick_s)?;
        require_positive("alpha0_um_v", p.alpha0_um_v)?;
        require_finite("inverse_gain", p.inverse_gain)?;
        let whole = libm::floor(p.delay_ticks);
        Ok(Feedforward {
            reference: p.reference,
            reference_sections: p.reference_sections,
            inverse: p.inverse,
            inverse_sections: p.inverse_sections,
            inverse_gain: p.inverse_gain,
            window_rise_v_per_um: p.window_rise_v_per_um,
            tick_s: p.tick_s,
            delay_whole: whole as usize,
            delay_frac: p.delay_ticks - whole,
            alpha0_um_v: p.alpha0_um_v,
            static_v_per_um: p.inverse[..p.inverse_sections]
                .iter()
                .fold(p.inverse_gain, |g, s| g * s.dc_gain()),
        })
    }

    /// One tick: the setpoint (um, rate-limited) in, the loop's reference and the feedforward
    /// voltage out. `branch`: the hysteresis model that the caller drives with the applied
    /// command (None: the linear inverse alone).
    #[inline]
    pub fn step(
        &self,
        st: &mut FeedforwardState,
        setpoint_um: f64,
        branch: Option<&Hysteresis>,
    ) -> FeedforwardOut {
        let mut w = setpoint_um;
        let n = self.reference_sections;
        for (k, s) in self.reference[..n].iter().zip(&mut st.reference[..n]) {
            w = k.process(s, w);
        }
        // The trajectory arrives exactly: within 1e-9 um it is the setpoint (clients wait for
        // the reference to reach the setpoint; the binomial filter only approaches it).
        if (w - setpoint_um).abs() <= ARRIVED_UM {
            w = setpoint_um;
        }
        let mut v = setpoint_um * self.inverse_gain;
        let n = self.inverse_sections;
        for (k, s) in self.inverse[..n].iter().zip(&mut st.inverse[..n]) {
            v = k.process(s, v);
        }
        let dv = v - st.linear_prev_v;
        st.linear_prev_v = v;
        st.quiet = w == setpoint_um && (v - setpoint_um * self.static_v_per_um).abs() < QUIET_V;
        st.command_v += match branch {
            // The inverse of the hysteresis, increment by increment: the linear inverse asks
            // for `alpha0 dv` of deflection, which the branch the piezo takes in that direction
            // gives with `dv alpha0 / slope` volts. A ringing's reversals are the plant's too:
            // its minor loops take the reversal's slope, and close (return-point memory).
            Some(b) => dv * self.alpha0_um_v / b.bounded_slope_um_v(dv),
            None => dv,
        };
        st.head = (st.head + 1) % DELAY_CAPACITY;
        st.history[st.head] = w;
        let at = |k: usize| st.history[(st.head + DELAY_CAPACITY - k) % DELAY_CAPACITY];
        let older = at(self.delay_whole + 1);
        let newer = at(self.delay_whole);
        FeedforwardOut {
            reference_um: newer + self.delay_frac * (older - newer),
            command_v: st.command_v,
        }
    }

    /// The state of the trajectory at rest at `setpoint_um`, with no feedforward voltage yet
    /// (the feedback holds the present command; the feedforward adds only what moves from
    /// here).
    pub fn at_rest(&self, setpoint_um: f64) -> FeedforwardState {
        let mut st = FeedforwardState::ZERO;
        let n = self.reference_sections;
        for (k, s) in self.reference[..n].iter().zip(&mut st.reference[..n]) {
            *s = k.steady_state(setpoint_um);
        }
        let mut x = setpoint_um * self.inverse_gain;
        let n = self.inverse_sections;
        for (k, s) in self.inverse[..n].iter().zip(&mut st.inverse[..n]) {
            *s = k.steady_state(x);
            x *= k.dc_gain();
        }
        st.linear_prev_v = x;
        st.history = [setpoint_um; DELAY_CAPACITY];
        st
    }

    /// The largest speed (um/s, at most `requested_um_s`) for a move of `move_um` at which
    /// the linear inverse's voltage moves no faster than `slew_v_per_s`. A ramp of N ticks at
    /// v um/s moves it at up to `v rise(N)` V/s (`window_rise_v_per_um`, N rounded up to the
    /// next window of the table: never less); a short move at full speed is nearly a step, which the
    /// trajectory's smoothing spreads, a long one needs a slower ramp. Bisection on the speed;
    /// bounded work, no allocation (the daemon plans a move in its tick).
    pub fn speed_within_slew_um_s(
        &self,
        move_um: f64,
        requested_um_s: f64,
        slew_v_per_s: f64,
    ) -> f64 {
        let s = move_um.abs();
        let rate = |v: f64| {
            let ticks = libm::ceil(s / (v * self.tick_s)).max(1.0);
            v * self.window_rise_v_per_um[rise_window_index(ticks)]
        };
        if s == 0.0 || rate(requested_um_s) <= slew_v_per_s {
            return requested_um_s;
        }
        let (mut lo, mut hi) = (0.0, requested_um_s);
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if rate(mid) <= slew_v_per_s {
                lo = mid
            } else {
                hi = mid
            }
        }
        lo.max(1e-3)
    }
}
