//! Two-degree-of-freedom tracking (issue #11): the feedback loops stay exactly as designed and
//! the reference path gets its own dynamics.
//!
//! - A reference filter `R(s) = 1 / (tau s + 1)^6` (binomial: no overshoot, relative degree 6,
//!   `tau` from the requested 5 % settling time) turns the rate-limited setpoint into a smooth
//!   trajectory `w`.
//! - The feedforward voltage is `R(s) / G(s)` applied to the same setpoint, where `G = alpha0 D
//!   F` is the nominal bare plant: the voltage the piezo needs to follow `w`, whatever the loop
//!   (`arm.rs` removes the PPF's own response to `w` in HAC/LAC). `G` has relative degree 6 (D:
//!   4 poles, 2 zeros; F: 4 poles), so `R / G` is proper. Its poles are R's and G's zeros,
//!   its zeros G's poles.
//! - Two damping floors make the inverse approximate where the plant is lightly damped. G's
//!   zeros (D's antiresonance, zeta 0.019 at 1685 rad/s) become poles of the inverse, which
//!   rings with their damping for tens of milliseconds, and G's first mode (zeta 0.0197 at
//!   1597 rad/s) sits 5 % below: with the modes 5 % up, that mode is where the inverse rings.
//!   The poles get at least `min_zero_damping` and the zeros at least `min_mode_damping`.
//!   Each floor costs the nominal plant a small ringing of its own (the plant's zero and the
//!   inverse's pole no longer cancel exactly), so they are chosen together by the design
//!   tool's perturbed cases. The design refuses a non-minimum-phase plant.
//! - The loop tracks `w` delayed by the runtime's delay (the card's one-tick exchange plus the
//!   zero-order hold's half tick), so that with a perfect model the measurement follows the
//!   delayed `w` and the feedback sees no error: it corrects only what the model misses.
//! - The hysteresis: the linear inverse assumes the static gain `alpha0`; the piezo's gain is
//!   the slope of the branch it is on (eq. 6 with return-point memory, `hysteresis.rs`): 0.0635
//!   um/V at rest, up to ~0.08 um/V far along a branch, less right after a reversal, and bent
//!   toward the reversal point a minor loop closes onto. A copy of that model, driven by the
//!   command applied, knows the branch; each increment of the linear inverse is divided by
//!   the slope in the increment's own direction (times `alpha0`, the slope bounded to
//!   [b/2, 2b]): an incremental inverse of the hysteresis.
//! - The alternative form, [`Tracking::ReferenceModel`], never inverts G's zeros: the
//!   trajectory carries them and the feedforward has no lightly damped pole (the RST's
//!   reference model).
//! - A move's speed is planned so that the inverse's voltage stays within a share of the slew
//!   limit ([`Feedforward::speed_within_slew_um_s`]): a long move is slowed instead of asking
//!   for a voltage the loop cannot follow.
//!
//! The feedforward is outside the loop: the loop's transfer functions, hence its margins, do not
//! change. Everything here is built through `Result`; `step` allocates nothing.

use crate::Complex;
use crate::error::{DesignError, require_positive};
use crate::models::{Dynamics, plant_ss};
use crate::sos::{Biquad, BiquadDesign, BiquadState};
pub use microgrip_core::feedforward::{
    DELAY_CAPACITY, Feedforward, FeedforwardOut, FeedforwardParts, FeedforwardState, MAX_SECTIONS,
    RISE_TABLE, rise_window_ticks,
};

/// The 5 % settling time of `1 / (s + 1)^n` (in units of tau): the solution of
/// `P(n, x) = 0.95` for the regularized lower incomplete gamma function.
pub fn binomial_t5_per_tau(order: usize) -> f64 {
    let cdf = |x: f64| {
        let (mut term, mut sum) = (1.0, 1.0);
        for i in 1..order {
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
    /// The least damping ratio of the inverse's poles (the plant's zeros, its antiresonance).
    pub min_zero_damping: f64,
    /// The least damping ratio of the inverse's zeros (the plant's lightly damped poles, its
    /// modes).
    pub min_mode_damping: f64,
    pub tracking: Tracking,
}

/// How the reference path treats the plant's zeros (D's antiresonance).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tracking {
    /// The trajectory is a binomial `M` of the relative degree; the feedforward inverts the
    /// whole plant, zeros included (its poles are their roots, damped at least
    /// `min_zero_damping`): the output follows `M`.
    Inverse,
    /// The two-degree-of-freedom RST's reference model: the output follows `M B / B(0)`, `M` a
    /// binomial of the plant's order and `B` the plant's zeros, which are never inverted. The
    /// feedforward `M A / B(0)` has no lightly damped pole; the trajectory carries the
    /// antiresonance. With the RST on the error this is exactly the RST with `T = A_c A_o /
    /// B(0)` behind `M` (tracking set by `M` and `B`, not by the regulation poles).
    ReferenceModel,
}

impl Tracking {
    pub fn name(self) -> &'static str {
        match self {
            Tracking::Inverse => "inverse",
            Tracking::ReferenceModel => "reference-model",
        }
    }
}

/// The 5 % settling time (s) of `sections`' unit step response, simulated for `horizon_s`,
/// interpolated between ticks (from the last tick outside the band).
fn step_t5_s(sections: &[Biquad], tick_s: f64, horizon_s: f64) -> f64 {
    let n = (horizon_s / tick_s).ceil() as usize;
    let mut states = vec![BiquadState::default(); sections.len()];
    let (mut last_out, mut prev, mut exit_frac) = (0usize, 0.0, 0.0);
    for k in 1..=n {
        let mut y = 1.0;
        for (s, st) in sections.iter().zip(&mut states) {
            y = s.process(st, y);
        }
        if (y - 1.0f64).abs() > 0.05 {
            last_out = k;
        } else if last_out == k - 1 {
            let edge = if prev > 1.0 { 1.05 } else { 0.95 };
            exit_frac = ((edge - prev) / (y - prev)).clamp(0.0, 1.0);
        }
        prev = y;
    }
    (last_out as f64 - 1.0 + exit_frac) * tick_s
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

/// Design of a [`Feedforward`].
pub trait FeedforwardDesign: Sized {
    /// Designs the feedforward of `tracking` for `plant` (the module's comment).
    fn new(p: &FeedforwardParams, plant: &InvertedPlant) -> Result<Self, DesignError>;
}

impl FeedforwardDesign for Feedforward {
    fn new(p: &FeedforwardParams, plant: &InvertedPlant) -> Result<Self, DesignError> {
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
        for (name, value) in [
            ("feedforward.min_zero_damping", p.min_zero_damping),
            ("feedforward.min_mode_damping", p.min_mode_damping),
        ] {
            if !(0.0..1.0).contains(&value) {
                return Err(DesignError::InvalidParameter {
                    name,
                    value,
                    reason: "must be in [0, 1)",
                });
            }
        }
        // The feedforward's numerator: the plant's poles, its modes damped at least
        // `min_mode_damping`. The plant's zeros: the inverse's poles (damped at least
        // `min_zero_damping`), or the trajectory's zeros (a zero does not ring).
        let modes = real_factors(&plant.poles, "plant pole", p.min_mode_damping)?;
        let zeros = real_factors(
            &plant.zeros,
            "plant zero",
            match p.tracking {
                Tracking::Inverse => p.min_zero_damping,
                Tracking::ReferenceModel => 0.0,
            },
        )?;
        // Binomial sections (tau s + 1)^2: the relative degree's worth for the inverse, the
        // whole order for the reference model (so that P / M is proper).
        let binomial_sections = match p.tracking {
            Tracking::Inverse => (plant.poles.len().saturating_sub(plant.zeros.len())).div_ceil(2),
            Tracking::ReferenceModel => plant.poles.len().div_ceil(2),
        };
        let (reference_sections, inverse_sections) = match p.tracking {
            Tracking::Inverse => (
                binomial_sections,
                modes.len().max(zeros.len() + binomial_sections),
            ),
            Tracking::ReferenceModel => (
                zeros.len().max(binomial_sections),
                modes.len().max(binomial_sections),
            ),
        };
        if plant.zeros.len() >= plant.poles.len()
            || reference_sections > MAX_SECTIONS
            || inverse_sections > MAX_SECTIONS
        {
            return Err(DesignError::TooManyStates {
                needed: 2 * reference_sections.max(inverse_sections),
                max: 2 * MAX_SECTIONS,
            });
        }
        let unit = [1.0, 0.0, 0.0];
        let at = |v: &[[f64; 3]], i: usize| v.get(i).copied().unwrap_or(unit);
        let build =
            |tau: f64| -> Result<([Biquad; MAX_SECTIONS], [Biquad; MAX_SECTIONS]), DesignError> {
                let binomial = vec![[1.0, 2.0 * tau, tau * tau]; binomial_sections];
                let mut reference = [Biquad::new(unit, unit)?; MAX_SECTIONS];
                let mut inverse = reference;
                // The inverse's denominators: the plant's zeros then the binomial (Inverse), the
                // binomial alone (ReferenceModel); the trajectory's numerators: none, or the
                // plant's zeros.
                let inverse_dens: Vec<[f64; 3]> = match p.tracking {
                    Tracking::Inverse => zeros.iter().chain(&binomial).copied().collect(),
                    Tracking::ReferenceModel => binomial.clone(),
                };
                for i in 0..reference_sections {
                    let num = match p.tracking {
                        Tracking::Inverse => unit,
                        Tracking::ReferenceModel => at(&zeros, i),
                    };
                    reference[i] = Biquad::tustin(num, at(&binomial, i), p.tick_s, None)?;
                }
                for i in 0..inverse_sections {
                    inverse[i] =
                        Biquad::tustin(at(&modes, i), at(&inverse_dens, i), p.tick_s, None)?;
                }
                Ok((reference, inverse))
            };
        // tau such that the trajectory settles in t5: the binomial's own quantile, refined by
        // bisection on the discrete trajectory itself (the reference model's zeros move it).
        let guess = p.t5_s / binomial_t5_per_tau(2 * binomial_sections);
        let tau = match p.tracking {
            Tracking::Inverse => guess,
            Tracking::ReferenceModel => {
                let (mut lo, mut hi) = (0.25 * guess, 4.0 * guess);
                for _ in 0..40 {
                    let mid = 0.5 * (lo + hi);
                    let (reference, _) = build(mid)?;
                    if step_t5_s(&reference[..reference_sections], p.tick_s, 40.0 * p.t5_s) < p.t5_s
                    {
                        lo = mid
                    } else {
                        hi = mid
                    }
                }
                0.5 * (lo + hi)
            }
        };
        // Tustin maps the poles faithfully only well below Nyquist.
        if 1.0 / tau > 0.25 * std::f64::consts::PI / p.tick_s {
            return Err(DesignError::InvalidParameter {
                name: "feedforward.t5_ms",
                value: p.t5_s * 1e3,
                reason: "too fast for the tick: the reference filter's poles must stay below a quarter of Nyquist",
            });
        }
        let (reference, inverse) = build(tau)?;
        // The voltage rate of a move (the module's comment): a ramp at v um/s for N ticks moves
        // the linear inverse's voltage at v (s_k - s_(k-N)), s its unit step response (V/um).
        // Its largest N-tick rise, for N a power of two (and every N below: the envelope).
        let window_rise_v_per_um = {
            let n = (40.0 * p.t5_s / p.tick_s).ceil() as usize;
            let mut states = [BiquadState::default(); MAX_SECTIONS];
            let step: Vec<f64> = (0..n)
                .map(|_| {
                    let mut v = 1.0 / plant.dc_gain;
                    for (s, st) in inverse[..inverse_sections].iter().zip(&mut states) {
                        v = s.process(st, v);
                    }
                    v
                })
                .collect();
            let mut table = [0.0; RISE_TABLE];
            let mut envelope: f64 = 0.0;
            for (i, w) in table.iter_mut().enumerate() {
                let ticks = rise_window_ticks(i);
                let at = |k: usize| {
                    if k < step.len() {
                        step[k]
                    } else {
                        step[step.len() - 1]
                    }
                };
                let before = |k: usize| if k >= ticks { at(k - ticks) } else { 0.0 };
                let rise = (0..step.len() + ticks)
                    .map(|k| (at(k) - before(k)).abs())
                    .fold(0.0, f64::max);
                envelope = envelope.max(rise);
                *w = envelope;
            }
            table
        };
        Ok(Feedforward::from_parts(&FeedforwardParts {
            reference,
            reference_sections,
            inverse,
            inverse_sections,
            inverse_gain: 1.0 / plant.dc_gain,
            window_rise_v_per_um,
            tick_s: p.tick_s,
            delay_ticks: p.delay_s / p.tick_s,
            alpha0_um_v: p.alpha0_um_v,
        })?)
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
            min_mode_damping: 0.0,
            tracking: Tracking::Inverse,
        }
    }

    fn bare() -> InvertedPlant {
        InvertedPlant::bare(paper::ALPHA0_UM_V, &Dynamics::paper(PlantVariant::Modal)).unwrap()
    }

    #[test]
    fn the_binomial_t5_is_the_erlang_quantile() {
        // Independent reference: the 95 % quantiles of Erlang(6, 1) and Erlang(8, 1), from
        // tables of the chi-square distribution: chi2_0.95(12) / 2 = 21.026 / 2 and
        // chi2_0.95(16) / 2 = 26.296 / 2.
        for (order, quantile) in [(6, 10.513), (8, 13.148)] {
            let t = binomial_t5_per_tau(order);
            assert!((t - quantile).abs() < 2e-3, "order {order}: {t}");
        }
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
                min_mode_damping: floor,
                ..params(2.5)
            };
            let ff = Feedforward::new(&p, &bare()).unwrap();
            let mut st = FeedforwardState::ZERO;
            let g = plant_ss(paper::ALPHA0_UM_V, &Dynamics::paper(PlantVariant::Modal))
                .c2d_zoh(p.tick_s);
            let n = 400;
            let (mut u, mut w) = (Vec::new(), Vec::new());
            for _ in 0..n {
                let o = ff.step(&mut st, 1.0, None);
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

    /// A small step keeps its speed; a long move is slowed so that the inverse's voltage stays
    /// within the slew given: checked by running the move through the feedforward.
    #[test]
    fn a_long_move_is_slowed_to_what_the_slew_limit_allows() {
        let p = params(2.5);
        let ff = Feedforward::new(&p, &bare()).unwrap();
        let slew_v_per_s = 35_000.0;
        assert_eq!(
            ff.speed_within_slew_um_s(2.5, 10_000.0, slew_v_per_s),
            10_000.0
        );
        let speed = ff.speed_within_slew_um_s(-12.0, 10_000.0, slew_v_per_s);
        assert!(speed < 5_000.0, "{speed}");
        for (move_um, speed_um_s) in [(2.5, 10_000.0), (-12.0, speed)] {
            let mut st = FeedforwardState::ZERO;
            let mut shaper = crate::runtime::RateLimiter::new(0.0, speed_um_s, p.tick_s).unwrap();
            let mut prev = ff.step(&mut st, 0.0, None).command_v;
            let mut steepest: f64 = 0.0;
            for _ in 0..400 {
                let v = ff.step(&mut st, shaper.step(move_um), None).command_v;
                steepest = steepest.max((v - prev).abs() / p.tick_s);
                prev = v;
            }
            assert!(
                steepest <= slew_v_per_s,
                "{move_um} um at {speed_um_s} um/s: {steepest} V/s"
            );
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
}
