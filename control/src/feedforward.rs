//! Two-degree-of-freedom tracking (issue #11): the feedback loops stay exactly as designed and
//! the reference path gets its own dynamics.
//!
//! - A reference filter `R(s) = 1 / (tau s + 1)^6` (binomial: no overshoot, relative degree 6,
//!   `tau` from the requested 5 % settling time) turns the rate-limited setpoint into a smooth
//!   trajectory `w`.
//! - The feedforward voltage is `R(s) / G(s)` applied to the same setpoint, where `G = alpha0 D
//!   F` is the nominal bare plant: the voltage the piezo needs to follow `w`, whatever the loop
//!   (`arm.rs` removes the PPF's own response to `w` in HAC/LAC). `G` has relative degree 6 (D:
//!   4 poles, 2 zeros; F: 4 poles), so `R / G` is proper. Its poles are R's and G's zeros;
//!   G's zeros (D's antiresonance, zeta 0.019 at 1685 rad/s) are lightly damped, and an exact
//!   inverse rings with that damping for tens of milliseconds as soon as the modes are a few
//!   percent off the model: they get at least `min_zero_damping`, and the inverse is
//!   approximate there. The design refuses a non-minimum-phase plant.
//! - The loop tracks `w` delayed by the runtime's delay (the card's one-tick exchange plus the
//!   zero-order hold's half tick), so that with a perfect model the measurement follows the
//!   delayed `w` and the feedback sees no error: it corrects only what the model misses.
//! - The hysteresis: the linear inverse assumes the static gain `alpha0`; the piezo's gain is
//!   that of the Coleman branch it is on (eq. 6), 0.0635 um/V at rest and up to ~0.08 um/V far
//!   along a branch. A Coleman model driven by the applied command (`BranchModel`) tracks the
//!   branch, and each feedforward increment is scaled by `alpha0 / slope` of the branch in the
//!   direction the trajectory moves.
//!
//! The feedforward is outside the loop: the loop's transfer functions, hence its margins, do not
//! change. Everything here is built through `Result`; `step` allocates nothing.

use crate::Complex;
use crate::error::{DesignError, require_positive};
use crate::models::{Dynamics, plant_ss};
use crate::sos::Biquad;

/// Order of the reference filter: the plant's relative degree, so that `R / G` is proper.
pub const REFERENCE_ORDER: usize = 6;
/// Second-order sections of the feedforward filter, at most (`R / G` needs 4 for a plant of
/// 8 poles and 2 zeros, the form every `Dynamics` has; one spare).
pub const MAX_SECTIONS: usize = 5;
/// Where the trajectory counts as arrived (um): ~40 tau after a 5 um step.
const ARRIVED_UM: f64 = 1e-9;
/// Longest delay of the loop's reference (ticks).
const DELAY_CAPACITY: usize = 4;

/// The 5 % settling time of `1 / (s + 1)^6` (in units of tau): the solution of
/// `P(6, x) = 0.95` for the regularized lower incomplete gamma function.
pub fn binomial_t5_per_tau() -> f64 {
    let cdf = |x: f64| {
        let (mut term, mut sum) = (1.0, 1.0);
        for i in 1..REFERENCE_ORDER {
            term *= x / i as f64;
            sum += term;
        }
        1.0 - (-x).exp() * sum
    };
    let (mut lo, mut hi) = (0.0, 50.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if cdf(mid) < 0.95 { lo = mid } else { hi = mid }
    }
    0.5 * (lo + hi)
}

/// The plant a feedforward inverts: its poles, zeros and static gain.
#[derive(Clone, Debug, PartialEq)]
pub struct InvertedPlant {
    pub poles: Vec<Complex>,
    pub zeros: Vec<Complex>,
    pub dc_gain: f64,
}

impl InvertedPlant {
    /// The bare plant `G = alpha0 D F`.
    pub fn bare(alpha0_um_v: f64, d: &Dynamics) -> Result<Self, DesignError> {
        let ss = plant_ss(alpha0_um_v, d);
        Ok(InvertedPlant {
            poles: ss.poles(),
            zeros: d.tf().zeros(),
            dc_gain: ss.eval(Complex::new(0.0, 0.0), 0).re,
        })
    }
}

/// The Coleman parameters (eq. 6, piezo volts) of the hysteresis the feedforward compensates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BranchModelParams {
    pub a_um_v: f64,
    pub b_um_v: f64,
    pub alpha_per_v: f64,
}

/// Tracks the Coleman branch of the applied command: `d delta / dU = alpha sgn(dU) (a U -
/// delta) + b`. Per tick the input moves by at most the slew limit (2.5 V at 50 kV/s), where
/// `x = alpha |dU|` is below 1e-3: the exact update's `exp(-x) - 1` to third order leaves
/// `x^4 / 24` times `|a U - delta - c|` (~3300 um), 3e-11 um per tick, without a libm call.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BranchModel {
    p: BranchModelParams,
    u_v: f64,
    delta_um: f64,
}

impl BranchModel {
    pub fn new(p: BranchModelParams) -> Result<Self, DesignError> {
        require_positive("hysteresis.a_um_v", p.a_um_v)?;
        require_positive("hysteresis.b_um_v", p.b_um_v)?;
        require_positive("hysteresis.alpha_per_v", p.alpha_per_v)?;
        Ok(BranchModel {
            p,
            u_v: 0.0,
            delta_um: 0.0,
        })
    }

    /// Moves the model's input to `u1_v` (the command applied this tick).
    #[inline(always)]
    pub fn update(&mut self, u1_v: f64) {
        let du = u1_v - self.u_v;
        let p = &self.p;
        let c = if du >= 0.0 { 1.0 } else { -1.0 } * (p.b_um_v - p.a_um_v) / p.alpha_per_v;
        let x = -p.alpha_per_v * du.abs();
        let w0 = self.delta_um - p.a_um_v * self.u_v - c;
        self.delta_um += p.a_um_v * du + w0 * (x * (1.0 + x * (0.5 + x * (1.0 / 6.0))));
        self.u_v = u1_v;
    }

    /// The branch's slope (um/V) for a move in the direction of `sign` (> 0 up).
    #[inline(always)]
    pub fn slope_um_v(&self, sign: f64) -> f64 {
        let p = &self.p;
        let s = if sign >= 0.0 { 1.0 } else { -1.0 };
        p.alpha_per_v * s * (p.a_um_v * self.u_v - self.delta_um) + p.b_um_v
    }

    pub fn output_um(&self) -> f64 {
        self.delta_um
    }
}

/// Everything a feedforward is built from.
#[derive(Clone, Debug)]
pub struct FeedforwardParams {
    pub tick_s: f64,
    /// The reference filter's 5 % settling time (s).
    pub t5_s: f64,
    /// The loop's delay (s): the reference the loop tracks lags the trajectory by it.
    pub delay_s: f64,
    /// The nominal static gain the linear inverse assumes (um/V).
    pub alpha0_um_v: f64,
    /// The least damping ratio of the inverse's poles (the plant's zeros).
    pub min_zero_damping: f64,
    /// Hysteresis compensation (None: the linear inverse alone).
    pub hysteresis: Option<BranchModelParams>,
}

/// What one tick of the feedforward gives the loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeedforwardOut {
    /// The reference the feedback tracks (um): the trajectory, delayed.
    pub reference_um: f64,
    /// The feedforward voltage (V).
    pub command_v: f64,
}

/// One arm's reference filter and feedforward; allocation-free `step`.
#[derive(Clone, Copy, Debug)]
pub struct Feedforward {
    reference: [Biquad; REFERENCE_ORDER / 2],
    inverse: [Biquad; MAX_SECTIONS],
    sections: usize,
    inverse_gain: f64,
    /// Trajectory samples, newest at `head`.
    history: [f64; DELAY_CAPACITY],
    head: usize,
    delay_whole: usize,
    delay_frac: f64,
    alpha0_um_v: f64,
    /// +1 while the trajectory moves up (or last moved up), -1 down.
    direction: f64,
    linear_prev_v: f64,
    command_v: f64,
}

/// Groups roots into real polynomials of degree 1 or 2 (ascending, unit static gain): complex
/// pairs together, real roots two by two. A complex pair damped less than `min_zeta` gets
/// `min_zeta` at the same natural frequency.
fn real_factors(
    roots: &[Complex],
    what: &'static str,
    min_zeta: f64,
) -> Result<Vec<[f64; 3]>, DesignError> {
    let mut reals: Vec<f64> = Vec::new();
    let mut out = Vec::new();
    for z in roots {
        if z.re >= 0.0 {
            return Err(DesignError::InvalidParameter {
                name: what,
                value: z.re,
                reason: "a root in the closed right half-plane: the inverse would be unstable (non-minimum-phase plant) or not static-gain normalizable",
            });
        }
        let scale = z.norm();
        if z.im.abs() <= 1e-9 * scale {
            reals.push(z.re);
        } else if z.im > 0.0 {
            // (s - z)(s - conj z) / |z|^2 = 1 + 2 zeta s / wn + s^2 / wn^2.
            let wn = z.norm();
            let zeta = (-z.re / wn).max(min_zeta);
            out.push([1.0, 2.0 * zeta / wn, 1.0 / (wn * wn)]);
        }
    }
    reals.sort_by(|a, b| a.total_cmp(b));
    for pair in reals.chunks(2) {
        out.push(match pair {
            [p] => [1.0, -1.0 / p, 0.0],
            [p, q] => [1.0, -(p + q) / (p * q), 1.0 / (p * q)],
            _ => unreachable!("chunks of two"),
        });
    }
    Ok(out)
}

impl Feedforward {
    /// Designs the feedforward that inverts `plant` behind a sixth-order reference filter.
    pub fn new(p: &FeedforwardParams, plant: &InvertedPlant) -> Result<Self, DesignError> {
        require_positive("tick_s", p.tick_s)?;
        require_positive("feedforward.t5_ms", p.t5_s)?;
        require_positive("alpha0_um_v", p.alpha0_um_v)?;
        if !(p.delay_s >= 0.0 && p.delay_s <= (DELAY_CAPACITY - 1) as f64 * p.tick_s) {
            return Err(DesignError::InvalidParameter {
                name: "feedforward delay_s",
                value: p.delay_s,
                reason: "must be between 0 and 3 ticks",
            });
        }
        if !(plant.dc_gain.is_finite() && plant.dc_gain > 0.0) {
            return Err(DesignError::InvalidParameter {
                name: "plant static gain",
                value: plant.dc_gain,
                reason: "must be finite and positive",
            });
        }
        let tau = p.t5_s / binomial_t5_per_tau();
        // Tustin maps the poles faithfully only well below Nyquist.
        if 1.0 / tau > 0.25 * std::f64::consts::PI / p.tick_s {
            return Err(DesignError::InvalidParameter {
                name: "feedforward.t5_ms",
                value: p.t5_s * 1e3,
                reason: "too fast for the tick: the reference filter's poles must stay below a quarter of Nyquist",
            });
        }
        let section = [1.0, 2.0 * tau, tau * tau];
        let reference = [Biquad::tustin([1.0, 0.0, 0.0], section, p.tick_s, None)?; 3];
        // R / G: numerators from G's poles, denominators from G's zeros and R's poles.
        let nums = real_factors(&plant.poles, "plant pole", p.min_zero_damping)?;
        // The plant's zeros become the feedforward's poles, damped to `min_zero_damping`
        // (the module's comment); its lightly damped poles, the feedforward's zeros, get the
        // same floor so that the pair stays matched.
        if !(0.0..1.0).contains(&p.min_zero_damping) {
            return Err(DesignError::InvalidParameter {
                name: "feedforward.min_zero_damping",
                value: p.min_zero_damping,
                reason: "must be in [0, 1)",
            });
        }
        let mut dens = real_factors(&plant.zeros, "plant zero", p.min_zero_damping)?;
        let relative_degree = plant.poles.len() as isize - plant.zeros.len() as isize;
        if relative_degree > REFERENCE_ORDER as isize {
            return Err(DesignError::Improper {
                num_degree: plant.poles.len(),
                den_degree: plant.zeros.len() + REFERENCE_ORDER,
            });
        }
        dens.extend(std::iter::repeat_n(section, REFERENCE_ORDER / 2));
        if nums.len() > MAX_SECTIONS || dens.len() > MAX_SECTIONS {
            return Err(DesignError::TooManyStates {
                needed: 2 * nums.len().max(dens.len()),
                max: 2 * MAX_SECTIONS,
            });
        }
        // Pair the factors section by section; a side with fewer factors gets unit ones.
        let sections = nums.len().max(dens.len());
        let unit = [1.0, 0.0, 0.0];
        let mut inverse = [Biquad::new(unit, unit)?; MAX_SECTIONS];
        for i in 0..sections {
            let n = nums.get(i).copied().unwrap_or(unit);
            let d = dens.get(i).copied().unwrap_or(unit);
            inverse[i] = Biquad::tustin(n, d, p.tick_s, None)?;
        }
        let delay_ticks = p.delay_s / p.tick_s;
        Ok(Feedforward {
            reference,
            inverse,
            sections,
            inverse_gain: 1.0 / plant.dc_gain,
            history: [0.0; DELAY_CAPACITY],
            head: 0,
            delay_whole: delay_ticks.floor() as usize,
            delay_frac: delay_ticks - delay_ticks.floor(),
            alpha0_um_v: p.alpha0_um_v,
            direction: 1.0,
            linear_prev_v: 0.0,
            command_v: 0.0,
        })
    }

    /// One tick: the setpoint (um, rate-limited) in, the loop's reference and the feedforward
    /// voltage out. `branch`: the hysteresis model that the caller drives with the applied
    /// command (None: the linear inverse alone).
    #[inline]
    pub fn step(&mut self, setpoint_um: f64, branch: Option<&BranchModel>) -> FeedforwardOut {
        let mut w = setpoint_um;
        for s in &mut self.reference {
            w = s.step(w);
        }
        // The trajectory arrives exactly: within 1e-9 um it is the setpoint (clients wait for
        // the reference to reach the setpoint; the binomial filter only approaches it).
        if (w - setpoint_um).abs() <= ARRIVED_UM {
            w = setpoint_um;
        }
        let mut v = setpoint_um * self.inverse_gain;
        for s in &mut self.inverse[..self.sections] {
            v = s.step(v);
        }
        let dv = v - self.linear_prev_v;
        self.linear_prev_v = v;
        // The direction the trajectory moves (kept while it rests): the branch the piezo
        // climbs. Not the increment's own sign: the inverse rings where the modes are, and
        // scaling the up and down swings of a ringing by different slopes would rectify it
        // into a drift.
        let heading = setpoint_um - w;
        if heading.abs() > 1e-9 {
            self.direction = heading.signum();
        }
        self.command_v += match branch {
            // The branch's slope in the direction of travel, against the nominal gain.
            Some(b) => dv * self.alpha0_um_v / b.slope_um_v(self.direction),
            None => dv,
        };
        self.head = (self.head + 1) % DELAY_CAPACITY;
        self.history[self.head] = w;
        let at = |k: usize| self.history[(self.head + DELAY_CAPACITY - k) % DELAY_CAPACITY];
        let older = at(self.delay_whole + 1);
        let newer = at(self.delay_whole);
        FeedforwardOut {
            reference_um: newer + self.delay_frac * (older - newer),
            command_v: self.command_v,
        }
    }

    /// Starts the trajectory at rest at `setpoint_um`, with no feedforward voltage yet (the
    /// feedback holds the present command; the feedforward adds only what moves from here).
    pub fn start_at(&mut self, setpoint_um: f64) {
        for s in &mut self.reference {
            s.settle_at(setpoint_um);
        }
        let v = setpoint_um * self.inverse_gain;
        let mut x = v;
        for s in &mut self.inverse[..self.sections] {
            s.settle_at(x);
            x *= s.dc_gain();
        }
        self.linear_prev_v = x;
        self.command_v = 0.0;
        self.history = [setpoint_um; DELAY_CAPACITY];
    }

    /// The feedforward voltage of the last step (V).
    pub fn command_v(&self) -> f64 {
        self.command_v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::PlantVariant;
    use crate::paper;

    fn params(t5_ms: f64) -> FeedforwardParams {
        FeedforwardParams {
            tick_s: 1.0 / paper::SAMPLE_RATE_HZ,
            t5_s: t5_ms * 1e-3,
            delay_s: 0.0,
            alpha0_um_v: paper::ALPHA0_UM_V,
            min_zero_damping: 0.0,
            hysteresis: None,
        }
    }

    fn bare() -> InvertedPlant {
        InvertedPlant::bare(paper::ALPHA0_UM_V, &Dynamics::paper(PlantVariant::Modal)).unwrap()
    }

    #[test]
    fn the_binomial_t5_is_the_erlang_quantile() {
        // Independent reference: the 95 % quantile of an Erlang(6, 1) distribution,
        // 10.513 (tables of the chi-square distribution: chi2_0.95(12) / 2 = 21.026 / 2).
        assert!(
            (binomial_t5_per_tau() - 10.513).abs() < 2e-3,
            "{}",
            binomial_t5_per_tau()
        );
    }

    #[test]
    fn the_plant_has_relative_degree_six_and_the_paper_gain() {
        let g = bare();
        assert_eq!(g.poles.len() - g.zeros.len(), 6);
        assert!(
            (g.dc_gain - paper::ALPHA0_UM_V).abs() < 1e-9,
            "{}",
            g.dc_gain
        );
    }

    /// With the inverse exact (no damping floor), the discretized plant driven by the
    /// feedforward follows R(s): checked against an independent ZOH simulation of the plant's
    /// state space. With the floor, the deviation stays small.
    #[test]
    fn the_feedforward_drives_the_nominal_plant_along_the_trajectory() {
        for (floor, tolerance_um) in [(0.0, 0.01), (0.03, 0.05)] {
            let p = FeedforwardParams {
                min_zero_damping: floor,
                ..params(2.5)
            };
            let mut ff = Feedforward::new(&p, &bare()).unwrap();
            let g = plant_ss(paper::ALPHA0_UM_V, &Dynamics::paper(PlantVariant::Modal))
                .c2d_zoh(p.tick_s);
            let n = 400;
            let (mut u, mut w) = (Vec::new(), Vec::new());
            for _ in 0..n {
                let o = ff.step(1.0, None);
                u.push(o.command_v);
                w.push(o.reference_um);
            }
            let y = g.simulate_discrete(0, u.iter().copied());
            // The ZOH lags by half a tick against the Tustin inverse: compare y(k) with the
            // trajectory half a tick earlier.
            let mut worst: f64 = 0.0;
            for k in 1..n {
                let w_half = 0.5 * (w[k] + w[k - 1]);
                worst = worst.max((y[k] - w_half).abs());
            }
            assert!(
                worst < tolerance_um,
                "floor {floor}: worst deviation {worst} um of 1 um"
            );
            let t5 = (0..n).rev().find(|&k| (w[k] - 1.0).abs() > 0.05).unwrap() + 1;
            let t5_ms = t5 as f64 * p.tick_s * 1e3;
            assert!((t5_ms - 2.5).abs() <= 0.05, "{t5_ms}");
        }
    }

    #[test]
    fn a_non_minimum_phase_plant_is_refused() {
        let mut g = bare();
        g.zeros[0] = Complex::new(100.0, 50.0);
        g.zeros[1] = Complex::new(100.0, -50.0);
        assert!(matches!(
            Feedforward::new(&params(2.5), &g),
            Err(DesignError::InvalidParameter {
                name: "plant zero",
                ..
            })
        ));
    }

    #[test]
    fn a_trajectory_too_fast_for_the_tick_is_refused() {
        assert!(Feedforward::new(&params(0.1), &bare()).is_err());
    }

    #[test]
    fn the_branch_model_follows_the_exact_coleman_update() {
        let p = BranchModelParams {
            a_um_v: paper::COLEMAN_A_UM_V,
            b_um_v: paper::COLEMAN_B_UM_V,
            alpha_per_v: paper::COLEMAN_ALPHA_PER_V / paper::AMPLIFIER_GAIN,
        };
        let mut m = BranchModel::new(p).unwrap();
        // Independent reference: the closed form with exp, one large monotone move.
        let exact = |u0: f64, d0: f64, u1: f64| {
            let s = (u1 - u0).signum();
            let c = s * (p.b_um_v - p.a_um_v) / p.alpha_per_v;
            p.a_um_v * u1 + c + (d0 - p.a_um_v * u0 - c) * (-p.alpha_per_v * (u1 - u0).abs()).exp()
        };
        for k in 1..=40 {
            m.update(2.5 * k as f64);
        }
        let up = exact(0.0, 0.0, 100.0);
        assert!(
            (m.output_um() - up).abs() < 1e-8,
            "{} vs {up}",
            m.output_um()
        );
        for k in 1..=40 {
            m.update(100.0 - 2.5 * k as f64);
        }
        let down = exact(100.0, up, 0.0);
        assert!(
            (m.output_um() - down).abs() < 1e-8,
            "{} vs {down}",
            m.output_um()
        );
        // At rest the slope is b; after the ascent, the branch down from the tip is steeper.
        assert!((BranchModel::new(p).unwrap().slope_um_v(1.0) - p.b_um_v).abs() < 1e-12);
        assert!(down > 0.0, "remanence after the loop");
    }
}
