//! Loop analysis: gain/phase margins with every crossing, step metrics, modal damping,
//! root locus. Design time only (allocates freely).

use crate::Complex;
use crate::ss::StateSpace;

/// One crossing of the loop's Nyquist plot used for a stability margin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crossing {
    pub w_rad_s: f64,
    /// Gain margin (dB) at a phase crossover, or phase margin (deg) at a gain crossover.
    pub margin: f64,
}

/// All crossings and the headline margins (smallest |GM| in dB, smallest |PM| in deg:
/// the usual `margin` convention).
#[derive(Clone, Debug, PartialEq)]
pub struct Margins {
    pub gain_crossings: Vec<Crossing>,
    pub phase_crossings: Vec<Crossing>,
    /// Headline gain margin (dB) and its phase-crossover frequency; `None` if the phase
    /// never crosses -180 deg in the range.
    pub gain_margin_db: Option<Crossing>,
    /// Headline phase margin (deg) and its gain-crossover frequency.
    pub phase_margin_deg: Option<Crossing>,
}

/// Wraps an angle in degrees to (-180, 180].
pub fn wrap_deg(a: f64) -> f64 {
    let mut x = a % 360.0;
    if x <= -180.0 {
        x += 360.0;
    }
    if x > 180.0 {
        x -= 360.0;
    }
    x
}

pub fn phase_deg(z: Complex) -> f64 {
    z.im.atan2(z.re).to_degrees()
}

/// Margins of the loop `l(w)` (its value at s = jw or z = e^{jwh}) over `[w_lo, w_hi]`,
/// sampled on `points` log-spaced frequencies and refined by bisection.
pub fn margins(l: impl Fn(f64) -> Complex, w_lo: f64, w_hi: f64, points: usize) -> Margins {
    let ws = log_grid(w_lo, w_hi, points);
    let vals: Vec<Complex> = ws.iter().map(|&w| l(w)).collect();
    margins_sampled(&ws, &vals, l)
}

/// `points` log-spaced frequencies from `w_lo` to `w_hi`, the grid of `margins`.
pub fn log_grid(w_lo: f64, w_hi: f64, points: usize) -> Vec<f64> {
    (0..points)
        .map(|i| w_lo * (w_hi / w_lo).powf(i as f64 / (points - 1) as f64))
        .collect()
}

/// `margins` from the loop's values `vals` already sampled at `ws` (a search that varies one
/// factor of the loop reuses the others' samples); `l` refines the crossings.
pub fn margins_sampled(ws: &[f64], vals: &[Complex], l: impl Fn(f64) -> Complex) -> Margins {
    let points = ws.len();
    // Each sample's phase once, then unwrapped along the grid.
    let raw: Vec<f64> = vals.iter().map(|v| phase_deg(*v)).collect();
    let mut ph = Vec::with_capacity(points);
    ph.push(raw[0]);
    for i in 1..points {
        let step = wrap_deg(raw[i] - raw[i - 1]);
        ph.push(ph[i - 1] + step);
    }
    let above: Vec<bool> = vals.iter().map(|v| v.norm_sqr() > 1.0).collect();
    let mut gain_crossings = Vec::new();
    let mut phase_crossings = Vec::new();
    for i in 0..points - 1 {
        if above[i] != above[i + 1] {
            let side = if above[i] { 1.0 } else { -1.0 };
            let w = bisect(ws[i], ws[i + 1], |w| l(w).norm().ln(), side);
            let pm = wrap_deg(phase_deg(l(w)) + 180.0);
            gain_crossings.push(Crossing {
                w_rad_s: w,
                margin: pm,
            });
        }
        // Phase crossings of -180 + 360 k.
        let k0 = ((ph[i] + 180.0) / 360.0).floor();
        let k1 = ((ph[i + 1] + 180.0) / 360.0).floor();
        if k0 != k1 {
            let target = -180.0 + 360.0 * k0.max(k1);
            let p_left = ph[i];
            let raw_left = raw[i];
            let f = |w: f64| p_left + wrap_deg(phase_deg(l(w)) - raw_left) - target;
            let w = bisect(ws[i], ws[i + 1], f, p_left - target);
            let gm = -20.0 * l(w).norm().log10();
            phase_crossings.push(Crossing {
                w_rad_s: w,
                margin: gm,
            });
        }
    }
    let pick = |v: &Vec<Crossing>| {
        v.iter()
            .copied()
            .min_by(|a, b| a.margin.abs().total_cmp(&b.margin.abs()))
    };
    Margins {
        gain_margin_db: pick(&phase_crossings),
        phase_margin_deg: pick(&gain_crossings),
        gain_crossings,
        phase_crossings,
    }
}

/// A root of `f` between two neighbours of the grid, whose sign at `lo` is `f_lo`'s. 48
/// geometric halvings of a grid cell (a ratio of at most a few percent) reach the last bit of
/// an f64.
fn bisect(mut lo: f64, mut hi: f64, f: impl Fn(f64) -> f64, f_lo: f64) -> f64 {
    let s_lo = f_lo > 0.0;
    for _ in 0..48 {
        let mid = (lo * hi).sqrt();
        if (f(mid) > 0.0) == s_lo {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (lo * hi).sqrt()
}

/// Natural frequency and damping ratio of a pole (a real pole has zeta = +-1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mode {
    pub wn_rad_s: f64,
    pub zeta: f64,
}

impl Mode {
    pub fn of_pole(p: Complex) -> Self {
        let wn = p.norm();
        Mode {
            wn_rad_s: wn,
            zeta: if wn > 0.0 { -p.re / wn } else { 1.0 },
        }
    }
}

/// The oscillatory modes (one per complex-conjugate pair), sorted by natural frequency.
pub fn oscillatory_modes(poles: &[Complex]) -> Vec<Mode> {
    let mut m: Vec<Mode> = poles
        .iter()
        .filter(|p| p.im > 1e-9 * p.norm())
        .map(|p| Mode::of_pole(*p))
        .collect();
    m.sort_by(|a, b| a.wn_rad_s.partial_cmp(&b.wn_rad_s).unwrap());
    m
}

/// The closed-loop mode that continues an open-loop structural mode: the lightly damped
/// pair (zeta < 0.2) nearest in natural frequency (log distance).
pub fn continuation_of(mode: Mode, modes: &[Mode]) -> Option<Mode> {
    modes
        .iter()
        .filter(|m| m.zeta < 0.2)
        .min_by(|a, b| {
            let da = (a.wn_rad_s / mode.wn_rad_s).ln().abs();
            let db = (b.wn_rad_s / mode.wn_rad_s).ln().abs();
            da.partial_cmp(&db).unwrap()
        })
        .copied()
}

pub fn is_stable_continuous(poles: &[Complex]) -> bool {
    poles.iter().all(|p| p.re < 0.0)
}

pub fn is_stable_discrete(poles: &[Complex]) -> bool {
    poles.iter().all(|p| p.norm() < 1.0)
}

/// A sampled time response.
#[derive(Clone, Debug, PartialEq)]
pub struct Response {
    pub t_s: Vec<f64>,
    pub y: Vec<f64>,
}

/// Unit-step response of a continuous model, exact at the samples (ZOH of a step is exact).
pub fn step_response(sys: &StateSpace, dt_s: f64, t_end_s: f64) -> Response {
    let n = (t_end_s / dt_s).round() as usize + 1;
    let y = sys
        .c2d_zoh(dt_s)
        .simulate_discrete(0, std::iter::repeat_n(1.0, n));
    Response {
        t_s: (0..n).map(|k| k as f64 * dt_s).collect(),
        y,
    }
}

/// Step metrics of a response that goes from `y[0]` to `final_value`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepMetrics {
    /// Settling time: the last exit from the +-5 % band around the final value (s),
    /// `None` if the response is still outside the band at its end.
    pub t5_s: Option<f64>,
    /// Peak overshoot in % of the step.
    pub overshoot_pct: f64,
}

pub fn step_metrics(r: &Response, final_value: f64) -> StepMetrics {
    step_metrics_from(r, r.y[0], final_value, 0.0)
}

/// Step metrics of a step applied at `t_step_s` from `initial` to `final_value`.
pub fn step_metrics_from(
    r: &Response,
    initial: f64,
    final_value: f64,
    t_step_s: f64,
) -> StepMetrics {
    let size = final_value - initial;
    let band = 0.05 * size.abs();
    let outside = |y: f64| (y - final_value).abs() > band;
    let last_out = r.y.iter().rposition(|&y| outside(y));
    let t5_s = match last_out {
        None => Some(0.0),
        Some(i) if i + 1 >= r.y.len() => None,
        Some(i) => {
            // Interpolate the exit between sample i (outside) and i+1 (inside).
            let (y0, y1) = (r.y[i], r.y[i + 1]);
            let edge = if y0 > final_value {
                final_value + band
            } else {
                final_value - band
            };
            let frac = if (y1 - y0).abs() > 0.0 {
                ((edge - y0) / (y1 - y0)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            Some(r.t_s[i] + frac * (r.t_s[i + 1] - r.t_s[i]) - t_step_s)
        }
    };
    let peak =
        r.y.iter()
            .map(|&y| (y - initial) * size.signum())
            .fold(f64::NEG_INFINITY, f64::max);
    StepMetrics {
        t5_s,
        overshoot_pct: ((peak - size.abs()) / size.abs() * 100.0).max(0.0),
    }
}

/// Closed-loop poles of `plant` with `gain * ctrl` in its feedback path (sign as in
/// [`StateSpace::feedback`]) for each gain: the root locus.
pub fn root_locus(
    plant: &StateSpace,
    ctrl: &StateSpace,
    sign: f64,
    gains: &[f64],
) -> Vec<(f64, Vec<Complex>)> {
    gains
        .iter()
        .filter_map(|&g| {
            let mut k = ctrl.clone();
            k.c *= g;
            k.d *= g;
            plant.feedback(&k, sign).ok().map(|cl| (g, cl.poles()))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::poly::Poly;
    use crate::tf::Tf;

    #[test]
    fn margins_of_textbook_loop() {
        // L = K / (s (s + 1) (s + 2)) with K = 1: phase crossover at sqrt(2) rad/s where
        // |L| = 1/6, so GM = 20 log10(6) = 15.563 dB (Ogata). Gain crossover ~0.4457 rad/s,
        // PM ~ 53.4 deg.
        let l = Tf::new(
            Poly::constant(1.0),
            Poly::from_roots(&[0.0, -1.0, -2.0].map(|r| Complex::new(r, 0.0))),
        );
        let m = margins(|w| l.freq(w), 0.01, 100.0, 2000);
        let gm = m.gain_margin_db.unwrap();
        assert!((gm.w_rad_s - 2f64.sqrt()).abs() < 1e-6, "{gm:?}");
        assert!((gm.margin - 20.0 * 6f64.log10()).abs() < 1e-6, "{gm:?}");
        let pm = m.phase_margin_deg.unwrap();
        // |L(jw)| = 1 at w^2 (w^2+1)(w^2+4) = 1.
        let w = pm.w_rad_s;
        assert!((w * w * (w * w + 1.0) * (w * w + 4.0) - 1.0).abs() < 1e-9);
        let want_pm = 180.0 - 90.0 - w.atan().to_degrees() - (w / 2.0).atan().to_degrees();
        assert!(
            (pm.margin - want_pm).abs() < 1e-6,
            "{} vs {want_pm}",
            pm.margin
        );
    }

    #[test]
    fn step_metrics_of_first_order() {
        // 1 - exp(-t/tau) enters the 5 % band at t = tau ln 20.
        let tau = 0.01;
        let t: Vec<f64> = (0..10000).map(|k| k as f64 * 1e-5).collect();
        let y = t.iter().map(|t| 1.0 - (-t / tau).exp()).collect();
        let m = step_metrics(&Response { t_s: t, y }, 1.0);
        assert!((m.t5_s.unwrap() - tau * 20f64.ln()).abs() < 1e-7);
        assert_eq!(m.overshoot_pct, 0.0);
    }

    #[test]
    fn step_response_of_second_order_overshoot() {
        // zeta = 0.5: overshoot exp(-pi zeta / sqrt(1 - zeta^2)) = 16.30 %.
        let g = StateSpace::second_order(1.0, 100.0, 0.5);
        let r = step_response(&g, 1e-4, 0.5);
        let m = step_metrics(&r, 1.0);
        let want = (-core::f64::consts::PI * 0.5 / 0.75f64.sqrt()).exp() * 100.0;
        assert!(
            (m.overshoot_pct - want).abs() < 0.01,
            "{} vs {want}",
            m.overshoot_pct
        );
    }
}
