//! The margins of a closed loop measured on the backend (issue #17's verification): a sine
//! added to the arm's command while the tuned controller holds the setpoint, swept around the
//! design's gain and phase crossovers. At each frequency the plant's response G = Y/U is
//! fitted from the command actually applied and the deflection actually measured (the
//! excitation is exogenous, so the estimate is the plant's even with the loop closed, its
//! exchange delay and hysteresis included). The loop is then that measured G under the
//! controller's own transfer functions, and its crossings give the measured margins.

use crate::identify::{Driver, MAX_DISTURBED_SHARE, MEASURE_ATTEMPTS, Progress, SineFit};
use microgrip_config::Spec;
use microgrip_control::Complex;
use microgrip_control::analysis::{phase_deg, wrap_deg};
use microgrip_control::arm::{ArmController, ArmControllerDesign, Mode};
use microgrip_control::loops::{LoopCheck, check_hac_lac, check_rst, runtime_delay_s};
use microgrip_control::models::Dynamics;
use microgrip_core::{ArmLoop, ArmLoopCommand, ArmLoopParams};
use microgripd::backend::Backend;
use serde::Serialize;
use std::f64::consts::PI;

/// The excitation added to the command (piezo volts): small against the +-100 V range, some
/// 0.1-0.3 um of deflection near the crossovers, well above the sensor's noise.
pub const EXCITATION_V: f64 = 4.0;
/// Points measured on either side of each crossover, on a log grid over x1/1.6 .. x1.6.
const POINTS_PER_CROSSOVER: usize = 9;
const SPAN: f64 = 1.6;
/// Points added where neighbours differ too much to interpolate between.
const MAX_REFINEMENTS: usize = 24;

/// One measured point of the loop.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct LoopPoint {
    pub w_rad_s: f64,
    pub magnitude_db: f64,
    pub phase_deg: f64,
}

/// A loop's margins as designed (at the identified alpha0) and as measured.
#[derive(Clone, Debug, Serialize)]
pub struct MarginCheck {
    pub mode: &'static str,
    pub designed_gain_margin_db: Option<f64>,
    pub designed_phase_margin_deg: Option<f64>,
    pub designed_crossover_rad_s: Option<f64>,
    pub measured_gain_margin_db: Option<f64>,
    pub measured_phase_margin_deg: Option<f64>,
    pub measured_crossover_rad_s: Option<f64>,
    pub points: Vec<LoopPoint>,
}

impl MarginCheck {
    /// Measured and designed within `db` and `deg` of each other; a margin the design has but
    /// the sweep did not find (or the other way round) does not agree.
    pub fn agrees(&self, db: f64, deg: f64) -> Result<(), String> {
        let near = |what: &str, a: Option<f64>, b: Option<f64>, tol: f64, unit: &str| match (a, b) {
            (Some(a), Some(b)) if (a - b).abs() <= tol => Ok(()),
            (None, None) => Ok(()),
            _ => Err(format!(
                "{} {what}: measured {} against {} designed (tolerance {tol} {unit})",
                self.mode,
                show(a, unit),
                show(b, unit)
            )),
        };
        near(
            "gain margin",
            self.measured_gain_margin_db,
            self.designed_gain_margin_db,
            db,
            "dB",
        )?;
        near(
            "phase margin",
            self.measured_phase_margin_deg,
            self.designed_phase_margin_deg,
            deg,
            "deg",
        )
    }
}

fn show(x: Option<f64>, unit: &str) -> String {
    x.map_or("none".to_string(), |x| format!("{x:.1} {unit}"))
}

/// The designed loop of `mode` on the arm's model at `alpha_um_v`.
pub fn designed_loop(
    tuned: &Spec,
    i: usize,
    mode: Mode,
    alpha_um_v: f64,
    dynamics: &Dynamics,
) -> Result<LoopCheck, String> {
    let p = &tuned.controller.arms[i];
    let h = tuned.tick_s();
    let tau = runtime_delay_s(h, 1);
    match mode {
        Mode::Rst => check_rst(alpha_um_v, dynamics, &p.rst, h, tau).map_err(|e| e.to_string()),
        _ => Ok(check_hac_lac(alpha_um_v, dynamics, &p.ppf, &p.hac, h, tau)),
    }
}

/// [`plant_at`], measured again when the host disturbed more than
/// [`MAX_DISTURBED_SHARE`] of its ticks (as the open-loop swept sine's points are), at most
/// [`MEASURE_ATTEMPTS`] times; the least disturbed is kept, and each retry is said.
fn undisturbed_plant_at<B: Backend>(
    d: &mut Driver<B>,
    arm: &mut ArmLoop,
    w: f64,
    settle_s: f64,
    progress: &mut Progress,
) -> Result<Complex, String> {
    let mut best: Option<(f64, Complex)> = None;
    for attempt in 1..=MEASURE_ATTEMPTS {
        let (disturbed0, periods0) = (d.disturbed(), d.periods());
        let g = plant_at(d, arm, w, settle_s)?;
        let share = (d.disturbed() - disturbed0) as f64 / (d.periods() - periods0).max(1) as f64;
        if share <= MAX_DISTURBED_SHARE {
            return Ok(g);
        }
        if best.is_none_or(|(s, _)| share < s) {
            best = Some((share, g));
        }
        progress.say(&format!(
            "{w:.0} rad/s: {:.1} % of its periods in stalls of the card or of the loop of 200 us or more{}",
            share * 100.0,
            if attempt < MEASURE_ATTEMPTS {
                format!(": measuring it again (attempt {} of {MEASURE_ATTEMPTS})", attempt + 1)
            } else {
                "; every attempt had a stall, the least disturbed is kept".to_string()
            }
        ));
    }
    Ok(best.expect("at least one attempt").1)
}

/// The plant's response at `w` with the loop closed in `mode` at setpoint 0 and the
/// excitation added to the command: Y/U from the applied command and the measurement.
fn plant_at<B: Backend>(
    d: &mut Driver<B>,
    arm: &mut ArmLoop,
    w: f64,
    settle_s: f64,
) -> Result<Complex, String> {
    let h = d.tick_s();
    let settle = (settle_s / h).round() as usize;
    let period_s = 2.0 * PI / w;
    let measure = ((0.05 / period_s).ceil().max(4.0) * period_s / h).round() as usize;
    let (mut u, mut y);
    let mut fit_u = SineFit::default();
    let mut fit_y = SineFit::default();
    u = arm.controller().last_command_v();
    for k in 0..settle + measure {
        y = d.step(u)?;
        if k >= settle {
            let t = k as f64 * h;
            fit_y.add(w * t, y);
            // The command this tick's measurement answers was written a tick before; both
            // series keep their own time and the delay stays in Y/U, as in the loop.
            fit_u.add(w * t, u);
        }
        let t_next = (k + 1) as f64 * h;
        u = arm.step(y).command_v + EXCITATION_V * (w * t_next).sin();
    }
    let too_few = || "too few samples for the fit".to_string();
    let (yc, uc) = (
        fit_y.solve().ok_or_else(too_few)?,
        fit_u.solve().ok_or_else(too_few)?,
    );
    Ok(yc / uc)
}

/// How long each frequency settles before it is measured (s): five time constants of the
/// model's least damped mode (zeta w), at least 40 ms, at most 0.5 s. The RST leaves the
/// modes' poles where they are, so its loop rings with the plant's own damping (a first mode
/// at zeta 0.012 and 1446 rad/s decays in 57 ms); a shorter wait leaves the last frequency's
/// transient in the fit, and near the phase crossover that scattered the gain by 3 dB.
pub fn settle_time_s(d: &Dynamics) -> f64 {
    let decay = match d {
        Dynamics::Modal(m) => m
            .iter()
            .map(|t| t.zeta * t.wn_rad_s)
            .fold(f64::INFINITY, f64::min),
        Dynamics::Rational { .. } => 1.0 / 0.04 * 5.0,
    };
    (5.0 / decay).clamp(0.04, 0.5)
}

/// The loop `mode` closes, from the plant's measured response at `w`.
fn loop_from_plant(tuned: &Spec, i: usize, mode: Mode, w: f64, g: Complex) -> Complex {
    let p = &tuned.controller.arms[i];
    match mode {
        Mode::Rst => p.rst.feedback_tf(Complex::new(0.0, w)) * g,
        _ => {
            let (k, hac) = (p.ppf.tf().freq(w), p.hac.tf().freq(w));
            hac * g / (Complex::new(1.0, 0.0) - k * g)
        }
    }
}

fn log_grid(center: f64) -> impl Iterator<Item = f64> {
    let n = POINTS_PER_CROSSOVER;
    (0..n).map(move |k| center * SPAN.powf(2.0 * k as f64 / (n - 1) as f64 - 1.0))
}

/// Measures the loop of `mode` on the backend around the crossovers the design puts at the
/// identified `alpha_um_v`, and compares.
pub fn measure_margins<B: Backend>(
    b: &mut B,
    tuned: &Spec,
    i: usize,
    mode: Mode,
    alpha_um_v: f64,
    dynamics: &Dynamics,
    quiet: bool,
) -> Result<MarginCheck, String> {
    let designed = designed_loop(tuned, i, mode, alpha_um_v, dynamics)?;
    let dm = &designed.margins;
    let mut ws: Vec<f64> = Vec::new();
    for c in [dm.phase_margin_deg, dm.gain_margin_db]
        .into_iter()
        .flatten()
    {
        ws.extend(log_grid(c.w_rad_s));
    }
    ws.sort_by(f64::total_cmp);
    let settle_s = settle_time_s(dynamics);
    // The daemon's loop, held at setpoint 0 (the excitation is added to its command).
    let ctrl = ArmController::new(&tuned.controller.arms[i]).map_err(|e| e.to_string())?;
    let mut arm = ArmLoop::new(ctrl, ArmLoopParams::unlimited(tuned.tick_s(), mode, false))
        .map_err(|e| e.to_string())?;
    let mut d = Driver::new(b, tuned, i);
    d.phase(match mode {
        Mode::Rst => "loop_sweep_rst",
        _ => "loop_sweep_hac_lac",
    })?;
    let mut measured: Vec<(f64, Complex)> = Vec::with_capacity(ws.len() + MAX_REFINEMENTS);
    // The bar's total is the grid and every refinement the sweep may add; it ends at 100 %.
    let what = match mode {
        Mode::Rst => "verify: rst loop sweep",
        _ => "verify: hac-lac loop sweep",
    };
    let mut progress = Progress::new(what, ws.len() + MAX_REFINEMENTS, quiet);
    for &w in &ws {
        let g = undisturbed_plant_at(&mut d, &mut arm, w, settle_s, &mut progress)?;
        measured.push((w, loop_from_plant(tuned, i, mode, w, g)));
        progress.update(measured.len(), &format!("{w:.0} rad/s"));
    }
    // A sharp feature between two points (the antiresonance an RST leaves undamped turns the
    // phase by 180 deg within a few percent of frequency) would hide a crossing from the
    // interpolation: measure between neighbours whose phase or magnitude jumps, until none
    // does.
    for _ in 0..MAX_REFINEMENTS {
        let gap = measured.windows(2).position(|p| {
            let (w0, l0) = p[0];
            let (w1, l1) = p[1];
            w1 / w0 > 1.005
                && (wrap_deg(phase_deg(l1) - phase_deg(l0)).abs() > 20.0
                    || 20.0 * (l1.norm() / l0.norm()).log10().abs() > 3.0)
        });
        let Some(k) = gap else { break };
        let w = (measured[k].0 * measured[k + 1].0).sqrt();
        let g = undisturbed_plant_at(&mut d, &mut arm, w, settle_s, &mut progress)?;
        measured.insert(k + 1, (w, loop_from_plant(tuned, i, mode, w, g)));
        progress.update(measured.len(), &format!("{w:.0} rad/s (refined)"));
    }
    progress.update(ws.len() + MAX_REFINEMENTS, "done");
    let ws: Vec<f64> = measured.iter().map(|p| p.0).collect();
    let values: Vec<Complex> = measured.iter().map(|p| p.1).collect();
    let points = measured
        .iter()
        .map(|&(w, l)| LoopPoint {
            w_rad_s: w,
            magnitude_db: 20.0 * l.norm().log10(),
            phase_deg: phase_deg(l),
        })
        .collect();
    d.step(arm.controller().last_command_v())?;
    arm.command(ArmLoopCommand::SetMode(Mode::Off));
    d.rest()?;
    let (gm, pm, wc) = crossings(&ws, &values);
    Ok(MarginCheck {
        mode: mode.name(),
        designed_gain_margin_db: designed.gain_margin_db(),
        designed_phase_margin_deg: designed.phase_margin_deg(),
        designed_crossover_rad_s: dm.phase_margin_deg.map(|c| c.w_rad_s),
        measured_gain_margin_db: gm,
        measured_phase_margin_deg: pm,
        measured_crossover_rad_s: wc,
        points,
    })
}

/// Gain margin (dB), phase margin (deg) and gain crossover (rad/s) of a loop known at
/// sorted frequencies: crossings interpolated linearly in log frequency, log magnitude and
/// unwrapped phase between neighbours; the smallest margin of each kind, as the design's.
pub fn crossings(ws: &[f64], l: &[Complex]) -> (Option<f64>, Option<f64>, Option<f64>) {
    let mut ph = Vec::with_capacity(l.len());
    for (k, v) in l.iter().enumerate() {
        let p = phase_deg(*v);
        ph.push(if k == 0 {
            p
        } else {
            ph[k - 1] + wrap_deg(p - phase_deg(l[k - 1]))
        });
    }
    let (mut gm, mut pm, mut wc): (Option<f64>, Option<f64>, Option<f64>) = (None, None, None);
    for k in 0..l.len().saturating_sub(1) {
        let (m0, m1) = (l[k].norm().ln(), l[k + 1].norm().ln());
        let (lw0, lw1) = (ws[k].ln(), ws[k + 1].ln());
        if (m0 > 0.0) != (m1 > 0.0) {
            let f = m0 / (m0 - m1);
            let p = wrap_deg(ph[k] + f * (ph[k + 1] - ph[k]) + 180.0);
            if pm.is_none_or(|x| p.abs() < x.abs()) {
                pm = Some(p);
                wc = Some((lw0 + f * (lw1 - lw0)).exp());
            }
        }
        let j0 = ((ph[k] + 180.0) / 360.0).floor();
        let j1 = ((ph[k + 1] + 180.0) / 360.0).floor();
        if j0 != j1 {
            let target = -180.0 + 360.0 * j0.max(j1);
            let f = (ph[k] - target) / (ph[k] - ph[k + 1]);
            let g = -20.0 * (m0 + f * (m1 - m0)) / std::f64::consts::LN_10;
            if gm.is_none_or(|x| g.abs() < x.abs()) {
                gm = Some(g);
            }
        }
    }
    (gm, pm, wc)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossings_of_a_known_loop_match_the_analysis_of_it() {
        // k e^{-s tau} / (s (1 + s/p)): an independent reference, `analysis::margins`.
        let l = |w: f64| {
            let s = Complex::new(0.0, w);
            Complex::from_polar(1.0, -w * 1e-4) * 300.0
                / (s * (Complex::new(1.0, 0.0) + s / 2000.0))
        };
        let reference = microgrip_control::analysis::margins(l, 1.0, 1e5, 4000);
        let wc = reference.phase_margin_deg.unwrap().w_rad_s;
        let w180 = reference.gain_margin_db.unwrap().w_rad_s;
        let mut ws: Vec<f64> = log_grid(wc).chain(log_grid(w180)).collect();
        ws.sort_by(f64::total_cmp);
        let vals: Vec<Complex> = ws.iter().map(|&w| l(w)).collect();
        let (gm, pm, c) = crossings(&ws, &vals);
        let (gm_ref, pm_ref) = (
            reference.gain_margin_db.unwrap().margin,
            reference.phase_margin_deg.unwrap().margin,
        );
        assert!((gm.unwrap() - gm_ref).abs() < 0.2, "{gm:?} vs {gm_ref}");
        assert!((pm.unwrap() - pm_ref).abs() < 1.0, "{pm:?} vs {pm_ref}");
        assert!((c.unwrap() / wc - 1.0).abs() < 0.02);
    }
}
