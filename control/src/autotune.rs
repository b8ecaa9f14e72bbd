//! The paper's design method as a tool (issue #17): on one arm's model (alpha0 +- alphaE and
//! D(s)), the PPF that damps the first mode most over the model's uncertainty, the HAC with
//! the largest crossover that keeps the required margins over the static-gain range, and the
//! RST's horizon by a stated rule. Every choice carries the criterion that made it (`why`).
//! Design time only (allocates freely).

use crate::analysis::{Mode, is_stable_continuous, oscillatory_modes};
use crate::bezout::{RstDesign, design_rst};
use crate::error::DesignError;
use crate::loops;
use crate::models::{Dynamics, HacParams, PpfParams, damped_plant_ss, plant_tf};
use crate::optimize::nelder_mead;
use crate::paper;
use core::fmt;

/// What a design must hold, over the model's uncertainty.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TuneTargets {
    /// HAC/LAC margins at every static gain of alpha0 +- alphaE (runtime delay included).
    pub min_gain_margin_db: f64,
    pub min_phase_margin_deg: f64,
    /// The relative uncertainty of the modal frequencies the PPF must be robust to.
    pub frequency_spread: f64,
    /// The PPF's distance (dB) to its negative-imaginary DC condition `g alpha < 1` at the
    /// highest static gain alpha0 + alphaE, and the least gain margin of its loop (with the
    /// runtime's delay) over the uncertainty set.
    pub ppf_dc_margin_db: f64,
    /// The lowest first mode the method handles (rad/s): below it the PPF's filter and the
    /// integral's crossover meet.
    pub min_first_mode_rad_s: f64,
}

impl Default for TuneTargets {
    /// Issue #17's: 10 dB and 60 deg over alpha0 +- alphaE, +-10 % in the modal frequencies.
    fn default() -> Self {
        TuneTargets {
            min_gain_margin_db: 10.0,
            min_phase_margin_deg: 60.0,
            frequency_spread: 0.10,
            // 1 dB over what validation requires (`loops::MIN_PPF_GAIN_MARGIN_DB`): the
            // identified range is not the truth's, by some percent.
            ppf_dc_margin_db: loops::MIN_PPF_GAIN_MARGIN_DB + 1.0,
            min_first_mode_rad_s: 500.0,
        }
    }
}

/// One arm's design model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmModel {
    pub alpha0_um_v: f64,
    pub alpha_e_um_v: f64,
    pub dynamics: Dynamics,
}

impl ArmModel {
    /// The static gains the loops must hold: the quadrilateral's edges and its centre.
    pub fn alphas(&self) -> [f64; 3] {
        [
            self.alpha0_um_v - self.alpha_e_um_v,
            self.alpha0_um_v,
            self.alpha0_um_v + self.alpha_e_um_v,
        ]
    }
}

/// Why the method cannot design for a model.
#[derive(Clone, Debug, PartialEq)]
pub enum TuneError {
    /// The model is outside what the method handles, with what was found.
    Unsupported(String),
    /// No candidate met the targets, with the best that was found.
    Infeasible(String),
    Design(DesignError),
}

impl fmt::Display for TuneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TuneError::Unsupported(s) => write!(f, "the method cannot handle this arm: {s}"),
            TuneError::Infeasible(s) => write!(f, "no design meets the targets: {s}"),
            TuneError::Design(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for TuneError {}

impl From<DesignError> for TuneError {
    fn from(e: DesignError) -> Self {
        TuneError::Design(e)
    }
}

/// The PPF chosen, and why.
#[derive(Clone, Debug)]
pub struct PpfChoice {
    pub params: PpfParams,
    /// The least damping ratio of the first mode's band over the uncertainty set.
    pub worst_damping: f64,
    pub why: String,
}

/// The HAC chosen, and why.
#[derive(Clone, Debug)]
pub struct HacChoice {
    pub params: HacParams,
    /// The lowest gain crossover over alpha0 +- alphaE (rad/s).
    pub crossover_rad_s: f64,
    /// The least gain and phase margins over alpha0 +- alphaE.
    pub gain_margin_db: f64,
    pub phase_margin_deg: f64,
    pub why: String,
}

/// The RST's horizons, and why.
#[derive(Clone, Debug)]
pub struct RstChoice {
    pub tc_s: f64,
    pub tf_s: f64,
    pub design: RstDesign,
    pub gain_margin_db: f64,
    pub phase_margin_deg: f64,
    pub why: String,
}

/// A whole arm's automatic design.
#[derive(Clone, Debug)]
pub struct ArmTuning {
    pub ppf: PpfChoice,
    pub hac: HacChoice,
    pub rst: RstChoice,
}

/// The first mode's natural frequency and the second's, when the model has two distinct
/// lightly damped modes the method can work with.
fn first_modes(m: &ArmModel, t: &TuneTargets) -> Result<(f64, f64), TuneError> {
    if !(m.alpha0_um_v > 0.0 && m.alpha_e_um_v >= 0.0 && m.alpha_e_um_v < m.alpha0_um_v) {
        return Err(TuneError::Unsupported(format!(
            "the static gain alpha0 = {} um/V, alphaE = {} um/V is not a positive quadrilateral (a sign reversal, or no response)",
            m.alpha0_um_v, m.alpha_e_um_v
        )));
    }
    let modes = oscillatory_modes(&m.dynamics.tf().poles());
    let w: Vec<f64> = modes.iter().map(|p| p.wn_rad_s).collect();
    let (w1, w2) = match w.as_slice() {
        [w1, w2, ..] => (*w1, *w2),
        [w1] => (*w1, f64::INFINITY),
        [] => {
            return Err(TuneError::Unsupported(
                "the model has no lightly damped mode for the PPF to damp".into(),
            ));
        }
    };
    if w1 < t.min_first_mode_rad_s {
        return Err(TuneError::Unsupported(format!(
            "its first mode is at {w1:.0} rad/s, under {} rad/s: the PPF's filter would sit on the tracking loop's crossover",
            t.min_first_mode_rad_s
        )));
    }
    if w2 / w1 < 1.5 {
        return Err(TuneError::Unsupported(format!(
            "a second mode at {w2:.0} rad/s is within a factor 1.5 of the first ({w1:.0} rad/s): one PPF cannot damp the first without exciting the other"
        )));
    }
    Ok((w1, w2))
}

/// The plants the PPF must hold: each static gain of the range with the modal frequencies at
/// their nominal value and at +- the spread.
fn uncertainty_set(m: &ArmModel, t: &TuneTargets) -> Vec<(f64, Dynamics)> {
    let mut set = Vec::new();
    for k in [1.0 - t.frequency_spread, 1.0, 1.0 + t.frequency_spread] {
        let d = m.dynamics.frequency_scaled(k);
        for a in m.alphas() {
            set.push((a, d));
        }
    }
    set
}

/// The least damping ratio of the closed-loop poles in the first mode's band (the first
/// mode and the PPF's filter, which couple: everything up to halfway to the second mode, so
/// that a filter tuned low cannot hide a lightly damped pole under the band), or `None` when
/// the damped plant is unstable.
fn band_damping(a: f64, d: &Dynamics, ppf: &PpfParams, band: (f64, f64)) -> Option<f64> {
    let poles = damped_plant_ss(a, d, ppf).ok()?.poles();
    if !is_stable_continuous(&poles) {
        return None;
    }
    let least = poles
        .iter()
        .map(|p| Mode::of_pole(*p))
        .filter(|m| m.wn_rad_s >= band.0 && m.wn_rad_s <= band.1 && m.zeta < 1.0)
        .map(|m| m.zeta)
        .fold(1.0, f64::min);
    Some(least)
}

/// The worst first-mode damping of `ppf` over the uncertainty set (`None`: unstable
/// somewhere).
fn worst_damping(
    set: &[(f64, Dynamics)],
    ppf: &PpfParams,
    w1: f64,
    w2: f64,
    spread: f64,
) -> Option<f64> {
    let band = (0.0, 0.5 * (w1 + w2.min(4.0 * w1)) * (1.0 + spread));
    let mut worst = f64::INFINITY;
    for (a, d) in set {
        worst = worst.min(band_damping(*a, d, ppf, band)?);
    }
    Some(worst)
}

/// The PPF search's space and its uncertainty set: x = (ln(wf / w1), ln zeta_f, ln(g / g_max)).
struct PpfSearch<'a> {
    m: &'a ArmModel,
    t: &'a TuneTargets,
    tick_s: f64,
    w1: f64,
    w2: f64,
    g_max: f64,
    set: Vec<(f64, Dynamics)>,
}

impl<'a> PpfSearch<'a> {
    fn new(m: &'a ArmModel, t: &'a TuneTargets, tick_s: f64) -> Result<Self, TuneError> {
        let (w1, w2) = first_modes(m, t)?;
        let alpha_max = m.alpha0_um_v + m.alpha_e_um_v;
        Ok(PpfSearch {
            m,
            t,
            tick_s,
            w1,
            w2,
            g_max: 10f64.powf(-t.ppf_dc_margin_db / 20.0) / alpha_max,
            set: uncertainty_set(m, t),
        })
    }

    fn params(&self, x: &[f64]) -> PpfParams {
        PpfParams {
            wf_rad_s: self.w1 * x[0].exp(),
            zeta: x[1].exp(),
            gain: self.g_max * x[2].exp().min(1.0),
        }
    }

    /// Minus the worst first-mode damping over the set (1 outside the space or unstable).
    fn cost(&self, x: &[f64]) -> f64 {
        let p = self.params(x);
        if !(0.1..=1.2).contains(&p.zeta) || !(0.5..=3.0).contains(&(p.wf_rad_s / self.w1)) {
            return 1.0;
        }
        match worst_damping(&self.set, &p, self.w1, self.w2, self.t.frequency_spread) {
            Some(z) => -z,
            None => 1.0,
        }
    }

    /// The PPF loop itself, with the runtime's delay, at every plant of the set: what the
    /// damping alone does not see (a filter so sharp that the delay takes its margin).
    fn holds(&self, p: &PpfParams) -> bool {
        let tau = loops::runtime_delay_s(self.tick_s, 1);
        self.set.iter().all(|(a, d)| {
            loops::check_ppf(*a, d, p, self.tick_s, tau).holds(self.t.ppf_dc_margin_db, -180.0)
        })
    }

    /// Every point of a log grid over (wf / w1 in 0.5..3, zeta_f in 0.1..1.2, g / g_max in
    /// 0.1..1) that damps every plant of the set, best damped first (not yet checked by
    /// `holds`).
    fn ranked_grid(&self) -> Vec<(f64, Vec<f64>)> {
        let mut ranked: Vec<(f64, Vec<f64>)> = Vec::new();
        for i in 0..12 {
            let r = 0.5 * (3.0f64 / 0.5).powf(i as f64 / 11.0);
            for j in 0..8 {
                let z = 0.1 * (1.2f64 / 0.1).powf(j as f64 / 7.0);
                for k in 0..8 {
                    let gr = 0.1 * (1.0f64 / 0.1).powf(k as f64 / 7.0);
                    let x = vec![r.ln(), z.ln(), gr.ln()];
                    let c = self.cost(x.as_slice());
                    if c < 0.0 {
                        ranked.push((c, x));
                    }
                }
            }
        }
        ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
        ranked
    }

    /// The criterion's common words: the condition and the filter's place.
    fn conditions(&self, p: &PpfParams) -> String {
        let alpha_max = self.m.alpha0_um_v + self.m.alpha_e_um_v;
        format!(
            "over alpha0 +- alphaE = {:.4} +- {:.4} um/V and modal frequencies +-{:.0} %; g = {:.3} keeps g (alpha0 + alphaE) = {:.3} < 1 by {:.1} dB (the negative-imaginary DC condition); wf = {:.2} x the first mode ({:.0} rad/s)",
            self.m.alpha0_um_v,
            self.m.alpha_e_um_v,
            100.0 * self.t.frequency_spread,
            p.gain,
            p.gain * alpha_max,
            -20.0 * (p.gain * alpha_max).log10(),
            p.wf_rad_s / self.w1,
            self.w1
        )
    }
}

/// The PPF (wf, zeta_f, g) that maximises the first mode's worst closed-loop damping over
/// alpha0 +- alphaE and +- the modal spread, under the negative-imaginary DC condition
/// `g (alpha0 + alphaE) < 1` with `ppf_dc_margin_db`, and the PPF loop's gain margin with
/// the runtime's delay at every plant of the set. A grid over (wf / w1, zeta_f, g / g_max),
/// then Nelder-Mead from the best point. `tune_arm` starts from it and may trade some of this
/// damping for tracking speed (`design_ppf_and_hac`).
pub fn design_ppf(m: &ArmModel, t: &TuneTargets, tick_s: f64) -> Result<PpfChoice, TuneError> {
    let s = PpfSearch::new(m, t, tick_s)?;
    most_damping_ppf(&s, &s.ranked_grid())
}

/// `design_ppf` on a search's ranked grid (the joint design reuses the grid).
fn most_damping_ppf(s: &PpfSearch, ranked: &[(f64, Vec<f64>)]) -> Result<PpfChoice, TuneError> {
    // The best grid point whose loop holds, then Nelder-Mead from it among points whose loop
    // holds too (checked only for a point that would be an improvement).
    let Some((c0, x0)) = ranked.iter().find(|(_, x)| s.holds(&s.params(x))).cloned() else {
        return Err(TuneError::Infeasible(
            "no PPF of the grid keeps every plant of the uncertainty set stable with its loop's gain margin".into(),
        ));
    };
    let refined = |x: &[f64]| -> f64 {
        let c = s.cost(x);
        if c < c0 && !s.holds(&s.params(x)) {
            1.0
        } else {
            c
        }
    };
    let (x, c) = nelder_mead(refined, &x0, &[0.1, 0.1, 0.1], 1e-6, 150);
    let (x, c) = if c < c0 { (x, c) } else { (x0, c0) };
    let p = s.params(&x);
    let why = format!(
        "maximises the first mode's least closed-loop damping ({:.3}) {}",
        -c,
        s.conditions(&p)
    );
    Ok(PpfChoice {
        params: p,
        worst_damping: -c,
        why,
    })
}

/// The share of the best achievable first-mode damping (`design_ppf`'s) that the joint design
/// keeps at least. The most damping and the fastest tracking pull the PPF apart: the PPF that
/// damps most raises the damped plant's gain below the mode, so that at high margins the HAC's
/// crossover falls (on the paper's model at 16.6 dB / 78.6 deg: 126 rad/s, against 166 rad/s
/// for a PPF that keeps 53 % of the damping; BENCHMARKS.md has the steps on the simulated
/// arm). Half the damping raises the first mode's closed-loop resonance by at most
/// 6 dB over the best PPF's, which the HAC's gain margin, checked over alpha0 +- alphaE,
/// already accounts for.
pub const MIN_DAMPING_SHARE: f64 = 0.5;

/// The lead/lag shapes (x 1 / w1) of the HAC's search: the full grid, and the coarse one the
/// joint design screens PPFs with.
const HAC_LEADS: [f64; 6] = [0.0, 0.05, 0.1, 0.2, 0.4, 0.8];
const HAC_LAGS: [f64; 7] = [0.02, 0.05, 0.1, 0.2, 0.4, 0.8, 1.6];
const HAC_SCREEN_LEADS: [f64; 3] = [0.0, 0.1, 0.4];
const HAC_SCREEN_LAGS: [f64; 3] = [0.02, 0.1, 0.4];
/// How many of the best screened PPFs the joint design designs the HAC for in full.
const JOINT_FINALISTS: usize = 3;

/// The PPF and the HAC together, by issue #17's two criteria in order: of the PPFs that keep
/// at least `MIN_DAMPING_SHARE` of the best achievable first-mode damping over the set (and
/// whose loop holds), the one whose HAC (`design_hac`) reaches the largest crossover at the
/// targets. Every grid point over the floor is screened with a coarse lead/lag grid, then the
/// best few designed in full; the damping-only PPF is always a finalist, so the result never
/// crosses lower than it.
pub fn design_ppf_and_hac(
    m: &ArmModel,
    t: &TuneTargets,
    tick_s: f64,
) -> Result<(PpfChoice, HacChoice), TuneError> {
    let s = PpfSearch::new(m, t, tick_s)?;
    let ranked = s.ranked_grid();
    let best = most_damping_ppf(&s, &ranked)?;
    let floor = MIN_DAMPING_SHARE * best.worst_damping;
    // Every grid point over the floor (a few dozen: the grid's 768 points mostly damp less).
    let picked: Vec<(f64, PpfParams)> = ranked
        .into_iter()
        .filter(|(c, _)| -c >= floor)
        .map(|(c, x)| (-c, s.params(&x)))
        .collect();
    let screen = |(z, p): &(f64, PpfParams)| -> Option<(f64, f64, PpfParams)> {
        if !s.holds(p) {
            return None;
        }
        let h = design_hac_over(m, p, t, tick_s, &HAC_SCREEN_LEADS, &HAC_SCREEN_LAGS, 10).ok()?;
        Some((h.crossover_rad_s, *z, *p))
    };
    let mut screened: Vec<(f64, f64, PpfParams)> = parallel_map(&picked, screen)
        .into_iter()
        .flatten()
        .collect();
    screened.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut finalists: Vec<(f64, PpfParams)> = screened
        .iter()
        .take(JOINT_FINALISTS)
        .map(|(_, z, p)| (*z, *p))
        .collect();
    finalists.push((best.worst_damping, best.params));
    let designed = parallel_map(&finalists, |(z, p)| {
        design_hac(m, p, t, tick_s).ok().map(|h| (*z, *p, h))
    });
    let damping_only_wc = designed
        .last()
        .and_then(|d| d.as_ref())
        .map(|(_, _, h)| h.crossover_rad_s);
    let Some((z, p, h)) = designed.into_iter().flatten().max_by(|a, b| {
        a.2.crossover_rad_s
            .total_cmp(&b.2.crossover_rad_s)
            .then(a.0.total_cmp(&b.0))
    }) else {
        return Err(TuneError::Infeasible(format!(
            "no HAC keeps {} dB and {} deg over alpha0 +- alphaE with any PPF that keeps {:.0} % of the best first-mode damping",
            t.min_gain_margin_db,
            t.min_phase_margin_deg,
            100.0 * MIN_DAMPING_SHARE
        )));
    };
    let traded = match damping_only_wc {
        Some(wc0) if p != best.params => format!(
            "; it trades damping for tracking: the PPF of the most damping ({:.3}) let the HAC reach only {wc0:.0} rad/s against {:.0} rad/s",
            best.worst_damping, h.crossover_rad_s
        ),
        None if p != best.params => format!(
            "; it trades damping for tracking: the PPF of the most damping ({:.3}) let no HAC meet the targets",
            best.worst_damping
        ),
        _ => String::new(),
    };
    let why = format!(
        "of the PPFs keeping at least {:.0} % of the best achievable first-mode least damping ({:.3}), the one whose HAC reaches the largest crossover ({:.0} rad/s; {} screened on a coarse lead/lag grid, {} designed in full); its least damping {z:.3} {}{traded}",
        100.0 * MIN_DAMPING_SHARE,
        best.worst_damping,
        h.crossover_rad_s,
        picked.len(),
        finalists.len(),
        s.conditions(&p)
    );
    Ok((
        PpfChoice {
            params: p,
            worst_damping: z,
            why,
        },
        h,
    ))
}

/// `f` over `items` on the machine's cores (design time: at most two threads here, the
/// control loop's CPU is not the design's concern while commissioning waits for it).
fn parallel_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(items.len().max(1));
    let chunk = items.len().div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        let handles: Vec<_> = items
            .chunks(chunk)
            .map(|c| {
                let f = &f;
                scope.spawn(move || c.iter().map(f).collect::<Vec<R>>())
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("a design thread panicked"))
            .collect()
    })
}

/// The least margins of the HAC/LAC loop over alpha0 +- alphaE, and its lowest crossover;
/// `None` when a loop is unstable or has no gain crossover.
pub fn hac_margins(
    m: &ArmModel,
    ppf: &PpfParams,
    hac: &HacParams,
    tick_s: f64,
) -> Option<(f64, f64, f64)> {
    let tau = loops::runtime_delay_s(tick_s, 1);
    let checks = m
        .alphas()
        .map(|a| loops::check_hac_lac(a, &m.dynamics, ppf, hac, tick_s, tau));
    least_margins(&checks)
}

/// The least margins and the lowest crossover of the loops at each alpha (`hac_margins`).
fn least_margins(checks: &[loops::LoopCheck]) -> Option<(f64, f64, f64)> {
    let (mut gm, mut pm, mut wc) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    for l in checks {
        if !l.stable {
            return None;
        }
        // Every crossing counts: a mode's peak that reaches 0 dB must cross with margin too.
        pm = pm.min(l.least_phase_margin_deg()?);
        // The bandwidth: the first crossing.
        wc = wc.min(l.margins.gain_crossings.first()?.w_rad_s);
        gm = gm.min(l.least_gain_margin_db().unwrap_or(f64::INFINITY));
    }
    Some((gm, pm, wc))
}

/// The HAC (eq. 16: k (1 + lead s) / (s (1 + lag s))) with the largest lowest crossover over
/// alpha0 +- alphaE for which every loop of the range keeps `min_gain_margin_db` and
/// `min_phase_margin_deg` with the runtime's delay. For each (lead, lag) of a grid, the
/// largest such k by bisection (the margins fall as k rises).
pub fn design_hac(
    m: &ArmModel,
    ppf: &PpfParams,
    t: &TuneTargets,
    tick_s: f64,
) -> Result<HacChoice, TuneError> {
    design_hac_over(m, ppf, t, tick_s, &HAC_LEADS, &HAC_LAGS, 14)
}

/// `design_hac` over the given lead and lag grids (x 1 / w1) with `steps` bisections.
fn design_hac_over(
    m: &ArmModel,
    ppf: &PpfParams,
    t: &TuneTargets,
    tick_s: f64,
    leads: &[f64],
    lags: &[f64],
    steps: usize,
) -> Result<HacChoice, TuneError> {
    let (w1, _) = first_modes(m, t)?;
    let tau = loops::runtime_delay_s(tick_s, 1);
    let checkers = m
        .alphas()
        .map(|a| loops::HacLacChecker::new(a, &m.dynamics, ppf, tick_s, tau));
    let meets = |h: &HacParams| {
        least_margins(&checkers.each_ref().map(|c| c.check(h)))
            .filter(|(gm, pm, _)| *gm >= t.min_gain_margin_db && *pm >= t.min_phase_margin_deg)
    };
    let mut best: Option<(HacParams, (f64, f64, f64))> = None;
    // Lead and lag around the first mode's time scale (the paper's: 0.19 and 0.38 / w1).
    let scale = 1.0 / w1;
    for &lead_k in leads {
        for &lag_k in lags {
            let shape = |k: f64| HacParams {
                gain_per_s: k,
                lead_s: lead_k * scale,
                lag_s: lag_k * scale,
            };
            // Bisection on ln k between a gain whose crossover is far below the first mode
            // (about w1 / 100: k alpha0 ~ the crossover) and one far above it.
            let (mut lo, mut hi) = (
                (0.01 * w1 / m.alpha0_um_v).ln(),
                (100.0 * w1 / m.alpha0_um_v).ln(),
            );
            if meets(&shape(lo.exp())).is_none() {
                continue;
            }
            for _ in 0..steps {
                let mid = 0.5 * (lo + hi);
                if meets(&shape(mid.exp())).is_some() {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let h = shape(lo.exp());
            let Some(r) = meets(&h) else { continue };
            if best.as_ref().is_none_or(|(_, b)| r.2 > b.2) {
                best = Some((h, r));
            }
        }
    }
    let Some((h, (gm, pm, wc))) = best else {
        return Err(TuneError::Infeasible(format!(
            "no HAC keeps {} dB and {} deg over alpha0 +- alphaE with this PPF",
            t.min_gain_margin_db, t.min_phase_margin_deg
        )));
    };
    let why = format!(
        "the largest lowest crossover ({wc:.0} rad/s) over alpha0 +- alphaE of the lead/lag grid with every loop at gain margin >= {} dB (least {gm:.1} dB) and phase margin >= {} deg (least {pm:.1} deg), the runtime's delay included; k = {:.0} /s by bisection, lead {:.2e} s, lag {:.2e} s",
        t.min_gain_margin_db, t.min_phase_margin_deg, h.gain_per_s, h.lead_s, h.lag_s
    );
    Ok(HacChoice {
        params: h,
        crossover_rad_s: wc,
        gain_margin_db: gm,
        phase_margin_deg: pm,
        why,
    })
}

/// The RST's control horizon by a stated rule: the paper's horizon (section VI, 3.47 ms)
/// scaled by the ratio of the paper's first mode to this arm's, so that the control poles
/// keep the paper's place against the dynamics; if its loops miss the validation's margins
/// (6 dB, 30 deg) anywhere on alpha0 +- alphaE, the horizon is lengthened by steps of 25 %
/// until they hold. The filtering horizon stays the paper's 1e3 s (filter poles at the
/// plant's).
pub fn design_rst_horizon(
    m: &ArmModel,
    t: &TuneTargets,
    tick_s: f64,
) -> Result<RstChoice, TuneError> {
    let (w1, _) = first_modes(m, t)?;
    let tau = loops::runtime_delay_s(tick_s, 1);
    let g = plant_tf(m.alpha0_um_v, &m.dynamics);
    let tc0 = paper::RST_TC_S * paper::MODE1_WN_RAD_S / w1;
    let tf = 1e3;
    for step in 0..12 {
        let tc = tc0 * 1.25f64.powi(step);
        let design = design_rst(&g.den, &g.num, tc, tf, 5000.0)?;
        let (mut gm, mut pm, mut ok) = (f64::INFINITY, f64::INFINITY, true);
        for a in m.alphas() {
            let l = loops::check_rst(a, &m.dynamics, &design, tick_s, tau)?;
            let (lgm, lpm) = (
                l.least_gain_margin_db().unwrap_or(f64::INFINITY),
                l.least_phase_margin_deg().unwrap_or(f64::INFINITY),
            );
            if !l.stable || lgm < t.min_gain_margin_db || lpm < t.min_phase_margin_deg {
                ok = false;
                break;
            }
            gm = gm.min(lgm);
            pm = pm.min(lpm);
        }
        if ok {
            let why = format!(
                "the paper's horizon {:.2} ms x (paper's first mode {:.0} / this arm's {w1:.0} rad/s) = {:.3} ms{}; margins over alpha0 +- alphaE: least {gm:.1} dB, {pm:.1} deg (the targets: {} dB, {} deg)",
                paper::RST_TC_S * 1e3,
                paper::MODE1_WN_RAD_S,
                tc0 * 1e3,
                if step == 0 {
                    String::new()
                } else {
                    format!(
                        ", lengthened {step} x 25 % to {:.3} ms for the margins",
                        tc * 1e3
                    )
                },
                t.min_gain_margin_db,
                t.min_phase_margin_deg
            );
            return Ok(RstChoice {
                tc_s: tc,
                tf_s: tf,
                design,
                gain_margin_db: gm,
                phase_margin_deg: pm,
                why,
            });
        }
    }
    Err(TuneError::Infeasible(format!(
        "no RST horizon from {:.3} ms to {:.3} ms holds {} dB and {} deg over alpha0 +- alphaE",
        tc0 * 1e3,
        tc0 * 1e3 * 1.25f64.powi(11),
        t.min_gain_margin_db,
        t.min_phase_margin_deg
    )))
}

/// The whole arm: the PPF and the HAC on the plant it damps together, then the RST.
pub fn tune_arm(m: &ArmModel, t: &TuneTargets, tick_s: f64) -> Result<ArmTuning, TuneError> {
    let (ppf, hac) = design_ppf_and_hac(m, t, tick_s)?;
    let rst = design_rst_horizon(m, t, tick_s)?;
    Ok(ArmTuning { ppf, hac, rst })
}

/// The worst first-mode damping of a given PPF over the same uncertainty set the design
/// maximises (to compare a hand design with the automatic one).
pub fn ppf_worst_damping(m: &ArmModel, t: &TuneTargets, ppf: &PpfParams) -> Option<f64> {
    let (w1, w2) = first_modes(m, t).ok()?;
    worst_damping(&uncertainty_set(m, t), ppf, w1, w2, t.frequency_spread)
}

/// The paper's hand design (its PPF, HAC and RST horizon, `paper`) judged on this arm's model
/// by the criteria the automatic design is held to, beside the automatic one: issue #17 asks
/// the report to say where the two differ and why.
#[derive(Clone, Debug)]
pub struct PaperComparison {
    /// The paper's PPF's worst first-mode damping over the uncertainty set (`None`: a plant
    /// of the set is unstable with it).
    pub paper_ppf_worst_damping: Option<f64>,
    /// The paper's PPF and HAC: least GM (dB), PM (deg) and lowest crossover (rad/s) over
    /// alpha0 +- alphaE (`None`: a loop of the range is unstable).
    pub paper_hac_margins: Option<(f64, f64, f64)>,
    /// One sentence per controller: what differs and why.
    pub differences: Vec<String>,
}

pub fn against_paper(
    m: &ArmModel,
    t: &TuneTargets,
    tick_s: f64,
    chosen: &ArmTuning,
) -> PaperComparison {
    let (ppf, hac) = (PpfParams::default(), HacParams::default());
    let damping = ppf_worst_damping(m, t, &ppf);
    let margins = hac_margins(m, &ppf, &hac, tick_s);
    let dc = ppf.gain * (m.alpha0_um_v + m.alpha_e_um_v);
    let ppf_line = match damping {
        None => format!(
            "PPF: the paper's (g {:.2}, wf {:.0} rad/s, zeta {:.2}) leaves a plant of the uncertainty set (alpha0 +- alphaE, modes +-{:.0} %) unstable{}; the automatic one holds them all with least damping {:.3}",
            ppf.gain,
            ppf.wf_rad_s,
            ppf.zeta,
            100.0 * t.frequency_spread,
            if dc >= 1.0 {
                format!(
                    " (g (alpha0 + alphaE) = {dc:.2} breaks the negative-imaginary DC condition)"
                )
            } else {
                ": it is not robust to the modal spread the design must hold".into()
            },
            chosen.ppf.worst_damping
        ),
        Some(z) => format!(
            "PPF: the paper's (g {:.2}, wf {:.0} rad/s, zeta {:.2}) damps this arm's first mode to {z:.3} at worst over the uncertainty set, the automatic one (g {:.2}, wf {:.0} rad/s, zeta {:.2}) to {:.3}: chosen for the HAC's crossover among PPFs keeping {:.0} % of the best damping",
            ppf.gain,
            ppf.wf_rad_s,
            ppf.zeta,
            chosen.ppf.params.gain,
            chosen.ppf.params.wf_rad_s,
            chosen.ppf.params.zeta,
            chosen.ppf.worst_damping,
            100.0 * MIN_DAMPING_SHARE
        ),
    };
    let targets = format!(
        "{} dB / {} deg",
        t.min_gain_margin_db, t.min_phase_margin_deg
    );
    let hac_line = match margins {
        None => format!(
            "HAC: the paper's (k {:.0} /s) with the paper's PPF is unstable somewhere on alpha0 +- alphaE of this arm; the automatic one crosses at {:.0} rad/s with {:.1} dB / {:.1} deg (targets {targets})",
            hac.gain_per_s,
            chosen.hac.crossover_rad_s,
            chosen.hac.gain_margin_db,
            chosen.hac.phase_margin_deg
        ),
        Some((gm, pm, wc)) => format!(
            "HAC: the paper's (k {:.0} /s) with the paper's PPF holds {gm:.1} dB / {pm:.1} deg at its lowest crossover {wc:.0} rad/s on this arm, the runtime's delay included ({} the targets {targets}); the automatic one crosses at {:.0} rad/s with {:.1} dB / {:.1} deg",
            hac.gain_per_s,
            if gm >= t.min_gain_margin_db && pm >= t.min_phase_margin_deg {
                "meeting"
            } else {
                "missing"
            },
            chosen.hac.crossover_rad_s,
            chosen.hac.gain_margin_db,
            chosen.hac.phase_margin_deg
        ),
    };
    let rst_line = format!(
        "RST: the paper's horizon {:.2} ms against {:.3} ms here, scaled to this arm's first mode (the rule of `design_rst_horizon`)",
        paper::RST_TC_S * 1e3,
        chosen.rst.tc_s * 1e3
    );
    PaperComparison {
        paper_ppf_worst_damping: damping,
        paper_hac_margins: margins,
        differences: vec![ppf_line, hac_line, rst_line],
    }
}
