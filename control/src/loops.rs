//! The three feedback loops of the paper as open-loop frequency responses, for margins:
//! the PPF loop (positive feedback, section V.A), HAC/LAC (eq 16 on the damped plant) and RST
//! (section VI). Used by the design report and by the configuration's validation, which refuses
//! any controller that is not stable with margins over the whole static-gain range (eq 14),
//! with the runtime's delays included.

use crate::Complex;
use crate::analysis::{Margins, is_stable_continuous, log_grid, margins, margins_sampled};
use crate::bezout::RstDesign;
use crate::error::DesignError;
use crate::models::{
    Dynamics, HacParams, PpfParams, damped_plant_ss, hac_lac_closed_loop_ss, plant_ss, plant_tf,
};

/// Margins the validation requires of the tracking loops (HAC/LAC, RST) at every alpha of the
/// range: below these, the hysteresis' gain spread or an unmodelled delay can destabilize it.
pub const MIN_GAIN_MARGIN_DB: f64 = 6.0;
pub const MIN_PHASE_MARGIN_DEG: f64 = 30.0;
/// The gain margin the validation requires of the PPF loop alone (its static limit
/// g alpha < 1 is 10.4 dB away at alpha0 for the paper's g = 4.7, 4.5 dB at alpha0 + alphaE).
pub const MIN_PPF_GAIN_MARGIN_DB: f64 = 2.0;

/// The runtime's delay in the loop (s): the zero-order hold's half sample plus `ticks` whole
/// samples (the card's exchange writes a tick's outputs at the next tick's edge).
pub fn runtime_delay_s(tick_s: f64, ticks: u32) -> f64 {
    tick_s * (0.5 + ticks as f64)
}

fn delay(w: f64, tau_s: f64) -> Complex {
    Complex::from_polar(1.0, -w * tau_s)
}

/// L = -K G e^{-s tau}: the PPF loop as a negative-feedback loop (u = v + K y).
pub fn ppf_loop(alpha: f64, d: &Dynamics, ppf: &PpfParams, tau_s: f64) -> impl Fn(f64) -> Complex {
    let (g, k) = (plant_tf(alpha, d), ppf.tf());
    move |w| -k.freq(w) * g.freq(w) * delay(w, tau_s)
}

/// L = H_L G_d, G_d = G e^{-s tau} / (1 - K G e^{-s tau}): the HAC/LAC loop.
pub fn hac_lac_loop(
    alpha: f64,
    d: &Dynamics,
    ppf: &PpfParams,
    hac: &HacParams,
    tau_s: f64,
) -> impl Fn(f64) -> Complex {
    let (g, k, h) = (plant_tf(alpha, d), ppf.tf(), hac.tf());
    move |w| {
        let gg = g.freq(w) * delay(w, tau_s);
        h.freq(w) * (gg / (Complex::new(1.0, 0.0) - k.freq(w) * gg))
    }
}

/// L = (R/S) G e^{-s tau}: the RST loop.
pub fn rst_loop(alpha: f64, d: &Dynamics, rst: &RstDesign, tau_s: f64) -> impl Fn(f64) -> Complex {
    let g = plant_tf(alpha, d);
    let rst = rst.clone();
    move |w| rst.feedback_tf(Complex::new(0.0, w)) * g.freq(w) * delay(w, tau_s)
}

/// One loop at one alpha: stable (closed-loop poles, delay-free) and its margins (delay
/// included).
#[derive(Clone, Debug)]
pub struct LoopCheck {
    pub alpha_um_v: f64,
    pub stable: bool,
    pub margins: Margins,
}

impl LoopCheck {
    pub fn gain_margin_db(&self) -> Option<f64> {
        self.margins.gain_margin_db.map(|c| c.margin)
    }

    pub fn phase_margin_deg(&self) -> Option<f64> {
        self.margins.phase_margin_deg.map(|c| c.margin)
    }

    /// The least phase margin over every gain crossing (deg), not only the headline one: a
    /// lightly damped mode's peak of the loop that reaches 0 dB crosses with a phase of its own,
    /// and the headline (the crossing nearest to instability by absolute margin) may then be
    /// either crossing as the gain moves by a hair.
    pub fn least_phase_margin_deg(&self) -> Option<f64> {
        self.margins
            .gain_crossings
            .iter()
            .map(|c| c.margin)
            .reduce(f64::min)
    }

    /// The least gain margin over every phase crossing (dB).
    pub fn least_gain_margin_db(&self) -> Option<f64> {
        self.margins
            .phase_crossings
            .iter()
            .map(|c| c.margin)
            .reduce(f64::min)
    }

    /// Stable, and every margin at least the given ones (a margin that does not exist, no
    /// phase or gain crossing at all, does not limit).
    pub fn holds(&self, min_gm_db: f64, min_pm_deg: f64) -> bool {
        self.stable
            && self.gain_margin_db().is_none_or(|g| g >= min_gm_db)
            && self.phase_margin_deg().is_none_or(|p| p >= min_pm_deg)
    }
}

/// The grid of the checks: 1 rad/s to the Nyquist frequency.
const CHECK_W_LO_RAD_S: f64 = 1.0;
const CHECK_POINTS: usize = 4000;

fn check_w_hi_rad_s(tick_s: f64) -> f64 {
    0.999 * core::f64::consts::PI / tick_s
}

fn check(alpha: f64, stable: bool, l: impl Fn(f64) -> Complex, tick_s: f64) -> LoopCheck {
    LoopCheck {
        alpha_um_v: alpha,
        stable,
        margins: margins(l, CHECK_W_LO_RAD_S, check_w_hi_rad_s(tick_s), CHECK_POINTS),
    }
}

pub fn check_ppf(alpha: f64, d: &Dynamics, ppf: &PpfParams, tick_s: f64, tau_s: f64) -> LoopCheck {
    let stable = ppf.gain * alpha < 1.0
        && damped_plant_ss(alpha, d, ppf).is_ok_and(|s| is_stable_continuous(&s.poles()));
    check(alpha, stable, ppf_loop(alpha, d, ppf, tau_s), tick_s)
}

pub fn check_hac_lac(
    alpha: f64,
    d: &Dynamics,
    ppf: &PpfParams,
    hac: &HacParams,
    tick_s: f64,
    tau_s: f64,
) -> LoopCheck {
    let stable =
        hac_lac_closed_loop_ss(alpha, d, ppf, hac).is_ok_and(|s| is_stable_continuous(&s.poles()));
    check(
        alpha,
        stable,
        hac_lac_loop(alpha, d, ppf, hac, tau_s),
        tick_s,
    )
}

pub fn check_rst(
    alpha: f64,
    d: &Dynamics,
    rst: &RstDesign,
    tick_s: f64,
    tau_s: f64,
) -> Result<LoopCheck, DesignError> {
    let cl = plant_ss(alpha, d).close_two_input(&rst.controller_ss())?;
    let stable = is_stable_continuous(&cl.poles());
    Ok(check(alpha, stable, rst_loop(alpha, d, rst, tau_s), tick_s))
}

/// `check_hac_lac` for many HACs on one damped plant (a HAC design's search): the damped
/// plant G_d is sampled on the checks' grid once, so that each HAC costs its own first-order
/// factor per point. Same grid, same refinement, same result as `check_hac_lac`.
pub struct HacLacChecker {
    alpha_um_v: f64,
    dynamics: Dynamics,
    ppf: PpfParams,
    tau_s: f64,
    ws: Vec<f64>,
    damped: Vec<Complex>,
}

impl HacLacChecker {
    pub fn new(alpha: f64, d: &Dynamics, ppf: &PpfParams, tick_s: f64, tau_s: f64) -> Self {
        let ws = log_grid(CHECK_W_LO_RAD_S, check_w_hi_rad_s(tick_s), CHECK_POINTS);
        let (g, k) = (plant_tf(alpha, d), ppf.tf());
        let damped = ws
            .iter()
            .map(|&w| {
                let gg = g.freq(w) * delay(w, tau_s);
                gg / (Complex::new(1.0, 0.0) - k.freq(w) * gg)
            })
            .collect();
        HacLacChecker {
            alpha_um_v: alpha,
            dynamics: *d,
            ppf: *ppf,
            tau_s,
            ws,
            damped,
        }
    }

    pub fn check(&self, hac: &HacParams) -> LoopCheck {
        let (a, d, ppf) = (self.alpha_um_v, &self.dynamics, &self.ppf);
        let stable =
            hac_lac_closed_loop_ss(a, d, ppf, hac).is_ok_and(|s| is_stable_continuous(&s.poles()));
        let h = hac.tf();
        let vals: Vec<Complex> = self
            .ws
            .iter()
            .zip(&self.damped)
            .map(|(&w, gd)| h.freq(w) * gd)
            .collect();
        LoopCheck {
            alpha_um_v: a,
            stable,
            margins: margins_sampled(&self.ws, &vals, hac_lac_loop(a, d, ppf, hac, self.tau_s)),
        }
    }
}
