//! The design report: the paper's analyses computed from this code's models (section IV-VI),
//! continuous and discretized at the tick rate.

use crate::hysteresis::{Quadrilateral, identify_static};
use microgrip_control::Complex;
use microgrip_control::analysis::{
    Margins, Mode as PoleMode, Response, continuation_of, is_stable_continuous, is_stable_discrete,
    margins, oscillatory_modes, step_metrics, step_response,
};
use microgrip_control::arm::{Mode, ModeTable};
use microgrip_control::bezout::{RstDesign, design_rst};
use microgrip_control::error::DesignError;
use microgrip_control::feedforward::Tracking;
use microgrip_control::models::{
    Dynamics, HacParams, PlantVariant, PpfParams, damped_plant_ss, filter_tf,
    hac_lac_closed_loop_ss, plant_ss, plant_tf,
};
use microgrip_control::paper;
use microgrip_control::ss::StateSpace;
use microgrip_plant_sim::coleman::{ColemanParams, ColemanReading};
use serde::Serialize;

/// What the report is computed for (defaults: the paper with the conventions' readings).
#[derive(Clone, Debug)]
pub struct DesignSetup {
    /// The design model's D(s).
    pub dynamics: Dynamics,
    /// Its name in reports ("modal", "n-corrected", "eq5-printed", "identified").
    pub dynamics_name: String,
    pub coleman: ColemanReading,
    pub alpha0_um_v: f64,
    pub alpha_e_um_v: f64,
    pub ppf: PpfParams,
    pub hac: HacParams,
    pub rst_tc_s: f64,
    pub rst_tf_s: f64,
    pub rate_hz: f64,
    /// Each mode's feedforward (`sim.ron`'s `controller.feedforward`), None for a mode
    /// without one.
    pub feedforwards: ModeTable<Option<FeedforwardDesign>>,
    /// The RST's alternative compared in the report: its reference model.
    pub rst_reference_model: FeedforwardDesign,
}

impl Default for DesignSetup {
    fn default() -> Self {
        DesignSetup {
            dynamics: Dynamics::paper(PlantVariant::Modal),
            dynamics_name: PlantVariant::Modal.name().to_string(),
            coleman: ColemanReading::AmplifierInputVolts,
            alpha0_um_v: paper::ALPHA0_UM_V,
            alpha_e_um_v: paper::ALPHA_E_UM_V,
            ppf: PpfParams::default(),
            hac: HacParams::default(),
            rst_tc_s: paper::RST_TC_S,
            rst_tf_s: 1.0e3,
            rate_hz: paper::SAMPLE_RATE_HZ,
            feedforwards: ModeTable::with([
                (Mode::HacLac, FeedforwardDesign::exact_inverse(2.5e-3)),
                (
                    Mode::Rst,
                    FeedforwardDesign {
                        min_zero_damping: 0.035,
                        min_mode_damping: 0.03,
                        ..FeedforwardDesign::exact_inverse(2.5e-3)
                    },
                ),
            ]),
            rst_reference_model: FeedforwardDesign {
                tracking: Tracking::ReferenceModel,
                ..FeedforwardDesign::exact_inverse(4.0e-3)
            },
        }
    }
}

/// One mode's feedforward: its form, trajectory t5 and damping floors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeedforwardDesign {
    pub tracking: Tracking,
    pub t5_s: f64,
    pub min_zero_damping: f64,
    pub min_mode_damping: f64,
}

impl FeedforwardDesign {
    pub fn exact_inverse(t5_s: f64) -> Self {
        FeedforwardDesign {
            tracking: Tracking::Inverse,
            t5_s,
            min_zero_damping: 0.0,
            min_mode_damping: 0.0,
        }
    }
}

impl DesignSetup {
    pub fn tick_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// The setup with one of the paper's readings of D(s).
    pub fn with_variant(self, v: PlantVariant) -> Self {
        DesignSetup {
            dynamics: Dynamics::paper(v),
            dynamics_name: v.name().to_string(),
            ..self
        }
    }

    pub fn rst_design(&self) -> Result<RstDesign, DesignError> {
        let g = plant_tf(self.alpha0_um_v, &self.dynamics);
        design_rst(&g.den, &g.num, self.rst_tc_s, self.rst_tf_s, 5000.0)
    }
}

#[derive(Clone, Copy, Debug, Serialize)]
pub struct ModeReport {
    pub wn_rad_s: f64,
    pub zeta: f64,
}

impl From<PoleMode> for ModeReport {
    fn from(m: PoleMode) -> Self {
        ModeReport {
            wn_rad_s: m.wn_rad_s,
            zeta: m.zeta,
        }
    }
}

#[derive(Clone, Copy, Debug, Serialize)]
pub struct CrossingReport {
    pub w_rad_s: f64,
    pub margin: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct PlantReport {
    pub variant: String,
    pub modes: Vec<ModeReport>,
    pub modal_gains: Vec<f64>,
    pub antiresonance_rad_s: f64,
    pub filter_wn_rad_s: f64,
    pub filter_zeta: f64,
    pub filter_attenuation_10khz_db: f64,
    pub alpha0_um_v: f64,
    pub alpha_e_um_v: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct StructuralMode {
    pub wn_rad_s: f64,
    pub zeta: f64,
    pub open_loop_wn_rad_s: f64,
    pub open_loop_zeta: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct PpfReport {
    pub gain: f64,
    pub wf_rad_s: f64,
    pub zeta_f: f64,
    pub structural_modes: Vec<StructuralMode>,
    pub all_modes: Vec<ModeReport>,
    pub stable: bool,
    /// Largest static gain alpha for which the PPF loop stays stable.
    pub stable_up_to_alpha_um_v: f64,
}

/// Margins, crossings, step metrics and stability of one tracking loop.
#[derive(Clone, Debug, Serialize)]
pub struct LoopReport {
    pub gain_margin_db: Option<f64>,
    pub phase_crossover_rad_s: Option<f64>,
    pub phase_margin_deg: Option<f64>,
    pub gain_crossover_rad_s: Option<f64>,
    pub gain_crossings: Vec<CrossingReport>,
    pub phase_crossings: Vec<CrossingReport>,
    pub t5_ms: Option<f64>,
    pub overshoot_pct: f64,
    pub stable: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct HacLacReport {
    #[serde(flatten)]
    pub closed_loop: LoopReport,
    pub open_loop_t5_ms: Option<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct SweepPoint {
    pub alpha_um_v: f64,
    #[serde(flatten)]
    pub closed_loop: LoopReport,
    pub open_loop_t5_ms: Option<f64>,
}

#[derive(Clone, Debug, Serialize)]
pub struct RstReport {
    pub tc_ms: f64,
    pub tf_ms: f64,
    pub order: usize,
    #[serde(flatten)]
    pub closed_loop: LoopReport,
    pub bezout_residual: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct DiscreteReport {
    pub rate_hz: f64,
    pub hac_lac: HacLacReport,
    pub rst: RstReport,
}

#[derive(Clone, Debug, Serialize)]
pub struct PublishedReport {
    pub hac_lac_gain_margin_db: f64,
    pub hac_lac_phase_margin_deg: f64,
    pub hac_lac_gain_crossover_rad_s: f64,
    pub ppf_mode1_zeta: f64,
    pub ppf_mode2_zeta: f64,
    pub hac_lac_t5_ms: f64,
    pub rst_gain_margin_db: f64,
    pub rst_phase_margin_deg: f64,
    pub rst_gain_crossover_rad_s: f64,
    pub rst_t5_ms: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub plant: PlantReport,
    pub ppf: PpfReport,
    pub hac_lac: HacLacReport,
    pub hac_lac_alpha_sweep: Vec<SweepPoint>,
    pub rst: RstReport,
    pub discrete: DiscreteReport,
    pub hysteresis: Quadrilateral,
    /// 5 um opening steps (2.5 um per arm) with and without the feedforward, on the nominal
    /// and the perturbed nonlinear plant (`closed_loop::feedforward_cases`).
    pub feedforward: Vec<crate::closed_loop::FeedforwardCaseReport>,
    pub paper: PublishedReport,
}

const W_LO: f64 = 1.0;
const W_HI: f64 = 1.0e5;
const GRID: usize = 20_000;
const STEP_DT_S: f64 = 1.0e-5;
const STEP_T_END_S: f64 = 0.15;

fn loop_report(m: &Margins, step: &Response, stable: bool) -> LoopReport {
    let c = |v: &Vec<microgrip_control::analysis::Crossing>| {
        v.iter()
            .map(|c| CrossingReport {
                w_rad_s: c.w_rad_s,
                margin: c.margin,
            })
            .collect()
    };
    let sm = step_metrics(step, 1.0);
    LoopReport {
        gain_margin_db: m.gain_margin_db.map(|c| c.margin),
        phase_crossover_rad_s: m.gain_margin_db.map(|c| c.w_rad_s),
        phase_margin_deg: m.phase_margin_deg.map(|c| c.margin),
        gain_crossover_rad_s: m.phase_margin_deg.map(|c| c.w_rad_s),
        gain_crossings: c(&m.gain_crossings),
        phase_crossings: c(&m.phase_crossings),
        t5_ms: sm.t5_s.map(|t| t * 1e3),
        overshoot_pct: sm.overshoot_pct,
        stable,
    }
}

/// L(jw) = H_L G_d, G_d = G / (1 - K G): the HAC/LAC loop, continuous.
pub fn hac_lac_loop(s: &DesignSetup, alpha: f64) -> impl Fn(f64) -> Complex {
    microgrip_control::loops::hac_lac_loop(alpha, &s.dynamics, &s.ppf, &s.hac, 0.0)
}

fn open_loop_t5_ms(alpha: f64, d: &Dynamics) -> Option<f64> {
    let r = step_response(&plant_ss(alpha, d), STEP_DT_S, 0.3);
    let y: Vec<f64> = r.y.iter().map(|y| y / alpha).collect();
    step_metrics(&Response { t_s: r.t_s, y }, 1.0)
        .t5_s
        .map(|t| t * 1e3)
}

pub fn hac_lac_continuous(s: &DesignSetup, alpha: f64) -> Result<HacLacReport, DesignError> {
    let cl = hac_lac_closed_loop_ss(alpha, &s.dynamics, &s.ppf, &s.hac)?;
    let m = margins(hac_lac_loop(s, alpha), W_LO, W_HI, GRID);
    let step = step_response(&cl, STEP_DT_S, STEP_T_END_S);
    Ok(HacLacReport {
        closed_loop: loop_report(&m, &step, is_stable_continuous(&cl.poles())),
        open_loop_t5_ms: open_loop_t5_ms(alpha, &s.dynamics),
    })
}

/// The discrete models the runtime uses: ZOH plant, Tustin PPF (prewarped at w_f), Tustin HAC.
pub struct DiscreteModels {
    pub plant: StateSpace,
    pub ppf: StateSpace,
    pub hac: StateSpace,
    pub rst: StateSpace,
}

pub fn discrete_models(s: &DesignSetup, rst: &RstDesign) -> Result<DiscreteModels, DesignError> {
    let h = s.tick_s();
    Ok(DiscreteModels {
        plant: plant_ss(s.alpha0_um_v, &s.dynamics).c2d_zoh(h),
        ppf: s.ppf.ss().c2d_tustin(h, Some(s.ppf.wf_rad_s))?,
        hac: s.hac.ss().c2d_tustin(h, None)?,
        rst: rst.controller_ss().c2d_tustin(h, None)?,
    })
}

fn discrete_step(cl: &StateSpace, h: f64) -> Response {
    let n = (STEP_T_END_S / h) as usize;
    Response {
        t_s: (0..n).map(|k| k as f64 * h).collect(),
        y: cl.simulate_discrete(0, std::iter::repeat_n(1.0, n)),
    }
}

pub fn discrete_report(s: &DesignSetup, rst: &RstDesign) -> Result<DiscreteReport, DesignError> {
    let h = s.tick_s();
    let d = discrete_models(s, rst)?;
    let z = |w: f64| Complex::from_polar(1.0, w * h);
    let w_hi = 0.999 * core::f64::consts::PI / h;
    // HAC/LAC
    let gd = d.plant.feedback(&d.ppf, 1.0)?;
    let cl = d.hac.series(&gd).feedback(&StateSpace::gain(1.0), -1.0)?;
    let l = |w: f64| {
        let (g, k) = (d.plant.eval(z(w), 0), d.ppf.eval(z(w), 0));
        d.hac.eval(z(w), 0) * g / (Complex::new(1.0, 0.0) - k * g)
    };
    let m = margins(l, W_LO, w_hi, GRID);
    let hac_lac = HacLacReport {
        closed_loop: loop_report(&m, &discrete_step(&cl, h), is_stable_discrete(&cl.poles())),
        open_loop_t5_ms: open_loop_t5_ms(s.alpha0_um_v, &s.dynamics),
    };
    // RST: L = (R/S) G, the controller's y channel is -R/S.
    let cl = d.plant.close_two_input(&d.rst)?;
    let l = |w: f64| -d.rst.eval(z(w), 1) * d.plant.eval(z(w), 0);
    let m = margins(l, W_LO, w_hi, GRID);
    let rst_rep = RstReport {
        tc_ms: s.rst_tc_s * 1e3,
        tf_ms: s.rst_tf_s * 1e3,
        order: rst.order(),
        closed_loop: loop_report(&m, &discrete_step(&cl, h), is_stable_discrete(&cl.poles())),
        bezout_residual: rst.bezout_residual,
    };
    Ok(DiscreteReport {
        rate_hz: s.rate_hz,
        hac_lac,
        rst: rst_rep,
    })
}

pub fn rst_continuous(s: &DesignSetup, rst: &RstDesign) -> Result<RstReport, DesignError> {
    let cl = plant_ss(s.alpha0_um_v, &s.dynamics).close_two_input(&rst.controller_ss())?;
    let m = margins(
        microgrip_control::loops::rst_loop(s.alpha0_um_v, &s.dynamics, rst, 0.0),
        W_LO,
        W_HI,
        GRID,
    );
    Ok(RstReport {
        tc_ms: s.rst_tc_s * 1e3,
        tf_ms: s.rst_tf_s * 1e3,
        order: rst.order(),
        closed_loop: loop_report(
            &m,
            &step_response(&cl, STEP_DT_S, STEP_T_END_S),
            is_stable_continuous(&cl.poles()),
        ),
        bezout_residual: rst.bezout_residual,
    })
}

fn ppf_stable(s: &DesignSetup, alpha: f64) -> bool {
    damped_plant_ss(alpha, &s.dynamics, &s.ppf)
        .map(|cl| is_stable_continuous(&cl.poles()))
        .unwrap_or(false)
}

pub fn ppf_report(s: &DesignSetup) -> Result<PpfReport, DesignError> {
    let cl = damped_plant_ss(s.alpha0_um_v, &s.dynamics, &s.ppf)?;
    let modes = oscillatory_modes(&cl.poles());
    let open = oscillatory_modes(&s.dynamics.tf().poles());
    let structural_modes = open
        .iter()
        .filter_map(|o| {
            continuation_of(*o, &modes).map(|m| StructuralMode {
                wn_rad_s: m.wn_rad_s,
                zeta: m.zeta,
                open_loop_wn_rad_s: o.wn_rad_s,
                open_loop_zeta: o.zeta,
            })
        })
        .collect();
    // Bisection for the stability limit in alpha (the conventions: ~0.128 um/V).
    let (mut lo, mut hi) = (s.alpha0_um_v, 1.0 / s.ppf.gain);
    if ppf_stable(s, hi) {
        lo = hi;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if ppf_stable(s, mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(PpfReport {
        gain: s.ppf.gain,
        wf_rad_s: s.ppf.wf_rad_s,
        zeta_f: s.ppf.zeta,
        structural_modes,
        all_modes: modes.into_iter().map(Into::into).collect(),
        stable: ppf_stable(s, s.alpha0_um_v),
        stable_up_to_alpha_um_v: lo,
    })
}

pub fn plant_report(s: &DesignSetup) -> PlantReport {
    let d = s.dynamics.tf();
    let (fw, fz) = paper::filter_section();
    let anti = d
        .zeros()
        .iter()
        .filter(|z| z.im > 0.0)
        .map(|z| z.norm())
        .fold(f64::NAN, f64::min);
    PlantReport {
        variant: s.dynamics_name.clone(),
        modes: oscillatory_modes(&d.poles())
            .into_iter()
            .map(Into::into)
            .collect(),
        modal_gains: s.dynamics.modal_gains(),
        antiresonance_rad_s: anti,
        filter_wn_rad_s: fw,
        filter_zeta: fz,
        filter_attenuation_10khz_db: -20.0
            * filter_tf()
                .freq(2.0 * core::f64::consts::PI * 10e3)
                .norm()
                .log10(),
        alpha0_um_v: s.alpha0_um_v,
        alpha_e_um_v: s.alpha_e_um_v,
    }
}

pub fn report(s: &DesignSetup) -> Result<Report, DesignError> {
    let rst = s.rst_design()?;
    let sweep = [
        s.alpha0_um_v - s.alpha_e_um_v,
        s.alpha0_um_v,
        s.alpha0_um_v + s.alpha_e_um_v,
    ]
    .iter()
    .map(|&a| {
        hac_lac_continuous(s, a).map(|r| SweepPoint {
            alpha_um_v: a,
            closed_loop: r.closed_loop,
            open_loop_t5_ms: r.open_loop_t5_ms,
        })
    })
    .collect::<Result<Vec<_>, _>>()?;
    Ok(Report {
        plant: plant_report(s),
        ppf: ppf_report(s)?,
        hac_lac: hac_lac_continuous(s, s.alpha0_um_v)?,
        hac_lac_alpha_sweep: sweep,
        rst: rst_continuous(s, &rst)?,
        discrete: discrete_report(s, &rst)?,
        hysteresis: identify_static(ColemanParams::paper(s.coleman), 100.0, 0.5),
        feedforward: crate::closed_loop::feedforward_cases(s)?,
        paper: PublishedReport {
            hac_lac_gain_margin_db: paper::published::HAC_LAC_GAIN_MARGIN_DB,
            hac_lac_phase_margin_deg: paper::published::HAC_LAC_PHASE_MARGIN_DEG,
            hac_lac_gain_crossover_rad_s: paper::published::HAC_LAC_GAIN_CROSSOVER_RAD_S,
            ppf_mode1_zeta: paper::published::PPF_MODE1_ZETA,
            ppf_mode2_zeta: paper::published::PPF_MODE2_ZETA,
            hac_lac_t5_ms: paper::published::HAC_LAC_T5_MS,
            rst_gain_margin_db: paper::published::RST_GAIN_MARGIN_DB,
            rst_phase_margin_deg: paper::published::RST_PHASE_MARGIN_DEG,
            rst_gain_crossover_rad_s: paper::published::RST_GAIN_CROSSOVER_RAD_S,
            rst_t5_ms: paper::published::RST_T5_MS,
        },
    })
}
