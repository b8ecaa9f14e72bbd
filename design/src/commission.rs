//! `microgrip-design commission` (issue #17): a new gripper of this family made usable from
//! its config, on whatever backend the config names (the simulation, the emulated card, a
//! real card). Per arm:
//! 1. sanity: the sign and the static gain of actuator plus sensor from small steps, and a
//!    stop with the reason when the wiring is wrong (no response, sign reversed, saturated
//!    sensor);
//! 2. identification (`identify.rs`): the hysteresis quadrilateral with an excitation held
//!    inside the stroke (from the sanity's gain), and the swept sine's modal fit;
//! 3. the automatic design (`microgrip_control::autotune`), each choice with its criterion,
//!    over a gain range that includes the hysteresis model's full-voltage loop, the HAC then
//!    lowered until its step on the design's model overshoots at most 3 %;
//! 4. verification on the backend, per integral mode: a step fed back alone against the same
//!    step on the design's model (driven first through the rig's history), a shaped step
//!    against the feedforward's trajectory, and the margins measured by a closed-loop sine
//!    sweep (`loop_sweep.rs`) against the designed ones.
//!
//! The config with each arm's own design is validated in full, and written only when the
//! verification agrees: a config that would not run, or that runs otherwise than designed, is
//! never written.

use crate::design::discrete_report;
use crate::identify::{Driver, identify_hysteresis, identify_modes};
use crate::loop_sweep::{MarginCheck, measure_margins, settle_time_s};
use microgrip_config::{
    ArmDesignConfig, ArmSpec, Config, FeedforwardConfig, HysteresisCompensationConfig, SafetySpec,
    Spec,
};
use microgrip_control::analysis::Mode as PoleMode;
use microgrip_control::analysis::{Response, step_metrics_from};
use microgrip_control::arm::{ArmController, ArmControllerDesign, ArmControllerParams, Mode};
use microgrip_control::autotune::{
    ArmModel, ArmTuning, PaperComparison, TuneTargets, against_paper, hac_margins, tune_arm,
};
use microgrip_control::models::Dynamics;
use microgrip_core::{ArmLoop, ArmLoopCommand, ArmLoopParams};
use microgrip_plant_sim::arm::{ArmPlantParams, SensorParams};
use microgrip_plant_sim::coleman::{ColemanParams, ColemanReading};
use microgrip_plant_sim::gripper::GripperPlantParams;
use microgrip_plant_sim::quadrilateral::{Quadrilateral, identify_static};
use microgrip_wire::Shaping;
use microgripd::backend::sim::SimBackend;
use microgripd::backend::{Backend, BackendClock};
use std::time::Instant;

/// What the small steps showed.
#[derive(Clone, Copy, Debug)]
pub struct Sanity {
    /// Deflection per piezo volt between the +- steps (um/V): the sign and size of actuator,
    /// amplifier and sensor together.
    pub gain_um_v: f64,
    /// The measurement's noise at rest (um rms).
    pub noise_um: f64,
    pub step_v: f64,
}

fn mean_rms(xs: &[f64]) -> (f64, f64) {
    let n = xs.len().max(1) as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Holds 0 V, then `+step_v`, then `-step_v` for 50 ms each, and back to rest: the gain
/// between the steps' settled halves. Refuses no response (below six noise deviations),
/// a reversed sign, and a sensor at its range's edge.
pub fn sanity<B: Backend>(
    d: &mut Driver<B>,
    arm: &ArmSpec,
    safety: &SafetySpec,
    name: &str,
    step_v: f64,
) -> Result<Sanity, String> {
    let hold_s = 0.05;
    let settled = |v: &[f64]| mean_rms(&v[v.len() / 2..]);
    let (mut rest, mut up, mut down) = (Vec::new(), Vec::new(), Vec::new());
    d.drive(hold_s, |_| 0.0, |_, _, y| rest.push(y))?;
    d.drive(hold_s, |_| step_v, |_, _, y| up.push(y))?;
    d.drive(2.0 * hold_s, |_| -step_v, |_, _, y| down.push(y))?;
    d.rest()?;
    let span = safety.sensor_max_v - safety.sensor_min_v;
    let at_edge = |y: &f64| {
        let v = arm.adc_v(*y);
        v >= safety.sensor_max_v - 0.01 * span || v <= safety.sensor_min_v + 0.01 * span
    };
    let all: Vec<f64> = rest.iter().chain(&up).chain(&down).copied().collect();
    let edge = all.iter().filter(|y| at_edge(y)).count();
    if 2 * edge > all.len() {
        let (m, _) = mean_rms(&all);
        return Err(format!(
            "the {name} arm's sensor is saturated: it reads {:.3} V, at the edge of safety.sensor_min_v..sensor_max_v ({} to {} V), whatever the piezo does; check the sensor's range and gripper.{name}.sensor_offset_v",
            arm.adc_v(m),
            safety.sensor_min_v,
            safety.sensor_max_v
        ));
    }
    let (_, noise) = settled(&rest);
    let ((yu, _), (yd, _)) = (settled(&up), settled(&down));
    let gain = (yu - yd) / (2.0 * step_v);
    let detectable = 6.0 * noise.max(1e-4) / step_v;
    if gain.abs() < detectable {
        return Err(format!(
            "no response from the {name} arm: +-{step_v} V moved it by {:.4} um (noise {:.4} um rms); check the amplifier, the piezo's connection and the sensor's wiring",
            yu - yd,
            noise
        ));
    }
    if gain < 0.0 {
        return Err(format!(
            "the {name} arm's sign is reversed: +{step_v} V moved it by {:+.4} um against -{step_v} V (gain {gain:.4} um/V); a positive voltage must close the arm: swap the sensor's polarity (gripper.{name}.sensor_v_per_um) or the amplifier's wiring",
            yu - yd
        ));
    }
    Ok(Sanity {
        gain_um_v: gain,
        noise_um: noise,
        step_v,
    })
}

/// A closed-loop step measured on the backend against its prediction: the same step, run by
/// the same code, on the design's model of the arm (`design_model_plant`: the identified
/// dynamics and static gain, the design's hysteresis model, no noise), so the prediction
/// carries the hysteresis the linear model lacks. The linear model's own step
/// (`discrete_report`) is kept beside it.
#[derive(Clone, Debug)]
pub struct StepCheck {
    pub mode: Mode,
    /// Through the feedforward (the step a motion command makes by default), or feedback
    /// alone.
    pub shaped: bool,
    pub measured: StepRun,
    pub predicted: StepRun,
    pub linear_t5_ms: Option<f64>,
    pub linear_overshoot_pct: f64,
}

/// One closed-loop step: its t5 and overshoot, and the deflection from the step's tick.
#[derive(Clone, Debug)]
pub struct StepRun {
    pub t5_ms: Option<f64>,
    pub overshoot_pct: f64,
    pub tick_s: f64,
    /// The deflection just before the step.
    pub y0_um: f64,
    pub y_um: Vec<f64>,
    /// The reference the loop tracked at each tick (from 0 to the step): the step itself
    /// fed back alone, the feedforward's trajectory when shaped.
    pub reference_um: Vec<f64>,
    /// Periods of the step inside stalls of the card or of the loop (`Driver::disturbed`),
    /// of `periods` (0 of the ticks on a simulated clock).
    pub disturbed: u64,
    pub periods: u64,
}

impl StepRun {
    /// A step's response `y_um` from `y0_um`, and the reference its loop tracked.
    pub fn new(tick_s: f64, y0_um: f64, y_um: Vec<f64>, reference_um: Vec<f64>) -> StepRun {
        let r = Response {
            t_s: (0..y_um.len()).map(|k| k as f64 * tick_s).collect(),
            y: y_um,
        };
        // The loop's setpoint is VERIFY_STEP_UM itself (y0 is 0 up to the noise).
        let m = step_metrics_from(&r, y0_um, VERIFY_STEP_UM, 0.0);
        StepRun {
            t5_ms: m.t5_s.map(|t| t * 1e3),
            overshoot_pct: m.overshoot_pct,
            tick_s,
            y0_um,
            periods: r.y.len() as u64,
            y_um: r.y,
            reference_um,
            disturbed: 0,
        }
    }

    /// What the host disturbed of this step, for the account: "" when nothing.
    pub fn disturbance(&self) -> String {
        if self.disturbed == 0 {
            String::new()
        } else {
            format!(
                " ({} of its {} periods disturbed by the host)",
                self.disturbed, self.periods
            )
        }
    }

    /// The response the design promises a shaped step: the feedforward's trajectory itself
    /// (an exact inverse makes the arm follow it).
    pub fn trajectory(&self) -> StepRun {
        StepRun::new(
            self.tick_s,
            0.0,
            self.reference_um.clone(),
            self.reference_um.clone(),
        )
    }

    /// The time of the last exit from a band of `band` x the step around the setpoint (ms,
    /// to the tick); `None` if still outside at the end.
    pub fn settling_ms(&self, band: f64) -> Option<f64> {
        let edge = band * VERIFY_STEP_UM;
        let target = VERIFY_STEP_UM;
        match self.y_um.iter().rposition(|y| (y - target).abs() > edge) {
            None => Some(0.0),
            Some(k) if k + 1 >= self.y_um.len() => None,
            Some(k) => Some((k + 1) as f64 * self.tick_s * 1e3),
        }
    }
}

/// Ticks the measured response may lag the predicted one by in `largest_gap_pct`: the
/// runtime's delay is 1.5 ticks, which the feedforward's trajectory (the shaped prediction,
/// the reference the loop tracks) does not carry; on a 2.5 ms trajectory a tick is 3 % of
/// the step.
pub const MAX_LAG_TICKS: usize = 3;

/// The largest gap between a measured response `a` and a predicted one `b` (% of the step;
/// both go from about 0 to the same setpoint), at the lag of up to `MAX_LAG_TICKS` that
/// aligns them best.
pub fn largest_gap_pct(a: &StepRun, b: &StepRun) -> f64 {
    let gap = |lag: usize| {
        a.y_um[lag..]
            .iter()
            .zip(&b.y_um)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    (0..=MAX_LAG_TICKS).map(gap).fold(f64::INFINITY, f64::min) / VERIFY_STEP_UM * 100.0
}

/// Measurements of one step on a real clock at most, when they disagree with the prediction
/// (a host stall can spoil one; a wrong design disagrees every time).
pub const STEP_ATTEMPTS: usize = 3;

/// How far the measured step may be from the predicted one at any instant (% of the step).
pub const MAX_STEP_GAP_PCT: f64 = 5.0;

impl StepCheck {
    /// "shaped" or "feedback only", for messages.
    pub fn kind(&self) -> &'static str {
        if self.shaped {
            "shaped"
        } else {
            "feedback only"
        }
    }

    /// The measured t5 against the prediction, within `T5_TOLERANCE` (issue #17's test). t5
    /// jumps where a response rings or creeps along the band's edge (a hundredth of a
    /// micrometre moves it by milliseconds), so a t5 outside that is still taken when the
    /// measured and the predicted settling times for bands of 6 to 4 % overlap within
    /// `T5_TOLERANCE`, provided the two responses agree at every instant within
    /// `MAX_STEP_GAP_PCT` of the step: the widened range must not hide a different response.
    pub fn agreement(&self) -> Result<(), String> {
        let show = |x: Option<f64>| x.map_or("none".into(), |x| format!("{x:.2}"));
        let t5 = self.measured.t5_ms;
        if let (Some(m), Some(p)) = (t5, self.predicted.t5_ms)
            && (m / p - 1.0).abs() <= T5_TOLERANCE
        {
            return Ok(());
        }
        // Both responses are ill-conditioned at the same edge: a peak that the prediction keeps
        // at 3 % and the arm takes to 5.3 % moves t5 by 2 ms. So the two ranges of settling
        // times for bands of 6 to 4 % are compared: they must meet, within the tolerance.
        let band_range = |r: &StepRun| (r.settling_ms(0.06), r.settling_ms(0.04));
        let (lo, hi) = band_range(&self.predicted);
        let (m_lo, m_hi) = band_range(&self.measured);
        let within = match (m_lo, m_hi, lo, hi) {
            (Some(m_lo), Some(m_hi), Some(lo), Some(hi)) => {
                m_hi >= (1.0 - T5_TOLERANCE) * lo && m_lo <= (1.0 + T5_TOLERANCE) * hi
            }
            _ => false,
        };
        let said = format!(
            "{} {}: step t5 measured {} ms ({} to {} ms for bands of 6 to 4 %) against {} ms predicted ({} to {} ms; tolerance {:.0} %)",
            self.mode.name(),
            self.kind(),
            show(t5),
            show(m_lo),
            show(m_hi),
            show(self.predicted.t5_ms),
            show(lo),
            show(hi),
            T5_TOLERANCE * 100.0
        );
        if !within {
            return Err(said);
        }
        let gap = largest_gap_pct(&self.measured, &self.predicted);
        if gap > MAX_STEP_GAP_PCT {
            return Err(format!(
                "{said}, inside the bands' range only, and the measured step departs from the predicted one by {gap:.1} % of the step (at most {MAX_STEP_GAP_PCT} % for that)"
            ));
        }
        Ok(())
    }
}

/// One arm commissioned.
#[derive(Clone, Debug)]
pub struct ArmCommissioning {
    pub name: &'static str,
    /// What the design was held to.
    pub targets: TuneTargets,
    pub sanity: Sanity,
    /// The hysteresis loop identified inside the stroke.
    pub quadrilateral: Quadrilateral,
    /// The design's hysteresis model (`hysteresis_model`), the feedforward's and the
    /// prediction's.
    pub hysteresis: ColemanParams,
    pub model: ArmModel,
    pub tuning: ArmTuning,
    /// The paper's hand design on this arm's model beside the automatic one.
    pub against_paper: PaperComparison,
    pub design: ArmDesignConfig,
    /// Wall time per phase (s).
    pub phases_s: Vec<(&'static str, f64)>,
    /// The swept sine's measured |D| (normalized), for the report's plot.
    pub sweep: Vec<(f64, f64)>,
    /// Every voltage the identification applied to the arm, one per tick (piezo volts): the
    /// design's model goes through it too before it predicts (`condition_model_arm`).
    pub history: Vec<f32>,
    pub steps: Vec<StepCheck>,
    pub margins: Vec<MarginCheck>,
    /// Each trajectory commissioning lengthened, and why (`TRAJECTORY_LENGTHENING`).
    pub trajectory_changes: Vec<String>,
    /// Measurements taken again on a real clock after one disagreed, with the disagreeing
    /// one's figures (the last measurement decides).
    pub remeasured: Vec<String>,
    /// Modes the swept sine found beyond eq (4)'s two, far enough from the first to be left
    /// out of the design model (`refuse_unmodelled_modes`); said in the account.
    pub unmodelled_modes: Vec<PoleMode>,
}

/// How close the verification on the backend must come to the design (issue #17).
pub const T5_TOLERANCE: f64 = 0.2;
pub const GAIN_MARGIN_TOLERANCE_DB: f64 = 2.0;
pub const PHASE_MARGIN_TOLERANCE_DEG: f64 = 10.0;

impl ArmCommissioning {
    /// Every way the backend's behaviour departs from the design's by more than the
    /// tolerances, and every designed margin under the targets; empty when it all holds. A
    /// config is written only then. A shaped step is judged against the trajectory its
    /// feedforward was finally given (`trajectory_changes`).
    pub fn disagreements(&self) -> Vec<String> {
        let mut out = Vec::new();
        let t = self.targets;
        let designed = [
            (
                "hac-lac",
                self.tuning.hac.gain_margin_db,
                self.tuning.hac.phase_margin_deg,
            ),
            (
                "rst",
                self.tuning.rst.gain_margin_db,
                self.tuning.rst.phase_margin_deg,
            ),
        ];
        for (mode, gm, pm) in designed {
            if gm < t.min_gain_margin_db || pm < t.min_phase_margin_deg {
                out.push(format!(
                    "{} arm, {mode}: designed margins {gm:.1} dB / {pm:.1} deg, under {} dB / {} deg",
                    self.name, t.min_gain_margin_db, t.min_phase_margin_deg
                ));
            }
        }
        for c in &self.steps {
            if let Err(e) = c.agreement() {
                out.push(format!("{} arm, {e}", self.name));
            }
        }
        for m in &self.margins {
            if let Err(e) = m.agrees(GAIN_MARGIN_TOLERANCE_DB, PHASE_MARGIN_TOLERANCE_DEG) {
                out.push(format!("{} arm, {e}", self.name));
            }
        }
        out
    }
}

/// The design's hysteresis model of this arm: the configured feedforward's Coleman
/// parameters (the paper's when it has none) scaled to the identified static gain. Eq. 6 is
/// linear in (w, a, b), so (a, b) times the ratio of the identified alpha0 to the model's own
/// alpha0 on a loop of the same amplitude.
fn hysteresis_model(f: Option<&FeedforwardConfig>, identified: &Quadrilateral) -> ColemanParams {
    let base = match f.map(|f| f.hysteresis) {
        Some(HysteresisCompensationConfig::Coleman {
            a_um_v,
            b_um_v,
            alpha_per_v,
        }) => ColemanParams {
            a_um_v,
            b_um_v,
            alpha_per_v,
        },
        _ => ColemanParams::paper(ColemanReading::AmplifierInputVolts),
    };
    let model = identify_static(base, identified.amplitude_v, identified.frequency_hz);
    let k = identified.alpha0_um_v / model.alpha0_um_v;
    ColemanParams {
        a_um_v: base.a_um_v * k,
        b_um_v: base.b_um_v * k,
        alpha_per_v: base.alpha_per_v,
    }
}

/// The design's alphaE: the half-width of the static gains the arm can show around the
/// identified alpha0, the loop inside the stroke (measured) and the full-voltage loop (the
/// hysteresis model's, which the stroke-bounded identification cannot drive) together. The
/// inner loop alone is narrower than what the arm does after a history near its voltage
/// limits, which validation (and the piezo) hold the controllers to.
fn gain_spread_um_v(q: &Quadrilateral, model: ColemanParams, max_amplitude_v: f64) -> f64 {
    let full = identify_static(model, max_amplitude_v, q.frequency_hz);
    let lo = (q.alpha0_um_v - q.alpha_e_um_v).min(full.alpha0_um_v - full.alpha_e_um_v);
    let hi = (q.alpha0_um_v + q.alpha_e_um_v).max(full.alpha0_um_v + full.alpha_e_um_v);
    (q.alpha0_um_v - lo).max(hi - q.alpha0_um_v)
}

/// The config's feedforward for this arm with the hysteresis model it compensates replaced
/// by the identified one (a feedforward without hysteresis compensation stays without).
fn scaled_feedforward(
    f: Option<FeedforwardConfig>,
    model: ColemanParams,
) -> Option<FeedforwardConfig> {
    let mut f = f?;
    if let HysteresisCompensationConfig::Coleman { .. } = f.hysteresis {
        f.hysteresis = HysteresisCompensationConfig::Coleman {
            a_um_v: model.a_um_v,
            b_um_v: model.b_um_v,
            alpha_per_v: model.alpha_per_v,
        };
    }
    Some(f)
}

/// How close (as a ratio of natural frequencies) a mode beyond eq (4)'s two may come to the
/// first before commissioning refuses the arm: the PPF's band is the first mode's, and the
/// design's own limit for the second mode (`autotune`) is the same factor.
pub const NEAR_FIRST_MODE_RATIO: f64 = 1.5;

/// Refuses an arm whose swept sine found more lightly damped modes than eq (4)'s two with one
/// of them near the first: the design model would hold two of the three, and one PPF tuned
/// to the first mode excites its neighbour. Every mode found is named.
fn refuse_unmodelled_modes(name: &str, modes: &[PoleMode]) -> Result<(), String> {
    let [first, rest @ ..] = modes else {
        return Ok(());
    };
    if rest.len() < 2 {
        return Ok(());
    }
    let list = modes
        .iter()
        .map(|m| format!("{:.0} rad/s (zeta {:.3})", m.wn_rad_s, m.zeta))
        .collect::<Vec<_>>()
        .join(", ");
    match rest
        .iter()
        .find(|m| m.wn_rad_s / first.wn_rad_s < NEAR_FIRST_MODE_RATIO)
    {
        Some(near) => Err(format!(
            "the {name} arm: the method cannot handle this arm: its swept sine found {} lightly damped modes ({list}), where eq (4) has two; the one at {:.0} rad/s is within a factor {NEAR_FIRST_MODE_RATIO} of the first ({:.0} rad/s), so one PPF cannot damp the first without exciting it",
            modes.len(),
            near.wn_rad_s,
            first.wn_rad_s
        )),
        None => Ok(()),
    }
}

/// Sanity, identification and design of arm `i` on an open backend.
pub fn commission_arm<B: Backend>(
    b: &mut B,
    spec: &Spec,
    i: usize,
    points: usize,
    quiet: bool,
    targets: &TuneTargets,
) -> Result<ArmCommissioning, String> {
    let name = ["left", "right"][i];
    let arm = spec.gripper.arms[i];
    let mut phases = Vec::new();
    let mut d = Driver::new(b, spec, i);
    d.record();
    d.phase("sanity")?;
    let t = Instant::now();
    let step_v = 10.0_f64.min(d.max_amplitude_v());
    let s = sanity(&mut d, &arm, &spec.safety, name, step_v)?;
    phases.push(("sanity", t.elapsed().as_secs_f64()));
    // The quadrilateral inside the stroke: the steepest branch is about 1.3 x the mean slope
    // (the paper's alpha_M / alpha0 is 1.19), kept to 90 % of the nearer stroke's edge.
    let stroke_um = arm.max_deflection_um.min(-arm.min_deflection_um);
    let amp = d
        .max_amplitude_v()
        .min(0.9 * stroke_um / (1.3 * s.gain_um_v));
    let t = Instant::now();
    let q = identify_hysteresis(&mut d, amp, 0.5, quiet)?;
    d.rest()?;
    phases.push(("hysteresis", t.elapsed().as_secs_f64()));
    let t = Instant::now();
    let m = identify_modes(&mut d, 2.0, points, quiet)?;
    let history = d.take_history();
    phases.push(("swept sine", t.elapsed().as_secs_f64()));
    refuse_unmodelled_modes(name, &m.modes)?;
    let dynamics = m.dynamics().ok_or_else(|| {
        format!(
            "the {name} arm's swept sine found {} lightly damped mode(s), not the two of eq (4) with an antiresonance",
            m.modes.len()
        )
    })?;
    let (configured, _) = spec.config.controller.arm_design(i);
    let hysteresis = hysteresis_model(configured.feedforward.as_ref(), &q);
    let model = ArmModel {
        alpha0_um_v: q.alpha0_um_v,
        alpha_e_um_v: gain_spread_um_v(&q, hysteresis, d.max_amplitude_v()),
        dynamics,
    };
    let t = Instant::now();
    let (tuning, against_paper) = off_the_control_cpu(|| {
        let mut tuning =
            tune_arm(&model, targets, spec.tick_s()).map_err(|e| format!("the {name} arm: {e}"))?;
        limit_hac_overshoot(spec, i, &model, hysteresis, &mut tuning)?;
        let against_paper = against_paper(&model, targets, spec.tick_s(), &tuning);
        Ok::<_, String>((tuning, against_paper))
    })?;
    phases.push(("design", t.elapsed().as_secs_f64()));
    let feedforward = scaled_feedforward(configured.feedforward, hysteresis);
    let design = crate::tune_fragment::arm_design(&model, "identified", &tuning, feedforward)?;
    Ok(ArmCommissioning {
        name,
        targets: *targets,
        sanity: s,
        quadrilateral: q,
        hysteresis,
        model,
        tuning,
        against_paper,
        design,
        phases_s: phases,
        sweep: m.points,
        history,
        steps: Vec::new(),
        margins: Vec::new(),
        trajectory_changes: Vec::new(),
        remeasured: Vec::new(),
        unmodelled_modes: m.modes.iter().skip(2).copied().collect(),
    })
}

/// The config with each arm's own design, as RON, validated (the file name is for messages).
pub fn commissioned_config(
    spec: &Spec,
    arms: &[ArmCommissioning; 2],
    file: &str,
) -> Result<(String, Spec), String> {
    let mut c: Config = spec.config.clone();
    c.controller.left = Some(arms[0].design.clone());
    c.controller.right = Some(arms[1].design.clone());
    let text = ron::ser::to_string_pretty(&c, ron::ser::PrettyConfig::default())
        .map_err(|e| e.to_string())?;
    let text = format!("{text}\n");
    let tuned = Config::from_ron(&text, file).map_err(|e| {
        format!("the commissioned config does not validate, so it was not written: {e}")
    })?;
    Ok((text, tuned))
}

/// Today's date (UTC) as YYYY-MM-DD, from the system clock (days to civil date, H. Hinnant's
/// algorithm).
pub fn utc_date() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64);
    let z = secs.div_euclid(86_400) + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

/// The header of the written config: when, on what, and what was measured.
pub fn config_header(spec: &Spec, backend: &str, arms: &[ArmCommissioning; 2]) -> String {
    let mut h = format!(
        "// Commissioned by `microgrip-design commission` (issue #17) on {} from {}, backend {backend}:\n// each arm's model identified on the backend, its controllers designed automatically,\n// then verified on the backend against the design.\n",
        utc_date(),
        spec.origin
    );
    for a in arms {
        h += &format!(
            "// {} arm: alpha0 {:.4} +- {:.4} um/V, first mode {:.0} rad/s; PPF g {:.3} wf {:.0} rad/s zeta {:.3}; HAC k {:.0} /s; RST tc {:.3} ms\n",
            a.name,
            a.model.alpha0_um_v,
            a.model.alpha_e_um_v,
            first_mode_rad_s(&a.model.dynamics),
            a.tuning.ppf.params.gain,
            a.tuning.ppf.params.wf_rad_s,
            a.tuning.ppf.params.zeta,
            a.tuning.hac.params.gain_per_s,
            a.tuning.rst.tc_s * 1e3
        );
        for c in &a.steps {
            h += &format!(
                "//   {}, {}: {VERIFY_STEP_UM} um step t5 {} ms measured, {} predicted; overshoot {:.1} %\n",
                c.mode.name(),
                c.kind(),
                c.measured.t5_ms.map_or("-".into(), |x| format!("{x:.2}")),
                c.predicted.t5_ms.map_or("-".into(), |x| format!("{x:.2}")),
                c.measured.overshoot_pct
            );
        }
        for why in a.trajectory_changes.iter().chain(&a.remeasured) {
            h += &format!("//   {why}\n");
        }
        for m in &a.margins {
            h += &format!(
                "//   {}: margins measured {} dB / {} deg, designed {} dB / {} deg (at alpha0)\n",
                m.mode,
                m.measured_gain_margin_db
                    .map_or("-".into(), |x| format!("{x:.1}")),
                m.measured_phase_margin_deg
                    .map_or("-".into(), |x| format!("{x:.1}")),
                m.designed_gain_margin_db
                    .map_or("-".into(), |x| format!("{x:.1}")),
                m.designed_phase_margin_deg
                    .map_or("-".into(), |x| format!("{x:.1}")),
            );
        }
    }
    h
}

/// How much slower each retry makes a trajectory that the arm's shaped step did not follow
/// within the tolerances, and how many retries there are (x2.44 at most): the configured
/// trajectory t5 is the user's wish, the written one the fastest of that ladder the arm
/// follows. A shaped step that follows none of them is a disagreement.
pub const TRAJECTORY_LENGTHENING: f64 = 1.25;
pub const MAX_TRAJECTORY_LENGTHENINGS: usize = 4;
/// The verification step's size (um): half of issue #17's 5 um opening step, per arm.
pub const VERIFY_STEP_UM: f64 = 2.5;

/// A `VERIFY_STEP_UM` closed-loop step of arm `i` (feedback only) in `mode` on a backend, with
/// the tuned config's controller. First 20 ms at rest in the mode, then a cycle to
/// +`VERIFY_STEP_UM`, to -`VERIFY_STEP_UM` and back to 0 (30 ms each): the step then starts on
/// the branch that cycle set, the same on the rig and on the model whatever came before (a
/// single reversal left the rig's first shaped step at 3.4 ms against its 2.5 ms trajectory,
/// the identification's large loops still in its hysteresis state). Each hold lasts at least `settle_s` (`loop_sweep::settle_time_s` of the
/// arm's model): the RST leaves the modes as damped as the plant has them, and a step taken
/// while the reversal still rings starts from somewhere else on the rig than on the model.
/// Then the step, for 60 ms.
pub fn closed_loop_step<B: Backend>(
    b: &mut B,
    spec: &Spec,
    p: &ArmControllerParams,
    i: usize,
    mode: Mode,
    shaped: bool,
    settle_s: f64,
) -> Result<StepRun, String> {
    let h = spec.tick_s();
    // The daemon's loop, without its rate limit: each hold's setpoint steps.
    let ctrl = ArmController::new(p).map_err(|e| e.to_string())?;
    let mut arm =
        ArmLoop::new(ctrl, ArmLoopParams::unlimited(h, mode, shaped)).map_err(|e| e.to_string())?;
    let mut d = Driver::new(b, spec, i);
    d.phase(match (mode, shaped) {
        (Mode::Rst, false) => "step_rst",
        (Mode::Rst, true) => "step_rst_shaped",
        (_, false) => "step_hac_lac",
        (_, true) => "step_hac_lac_shaped",
    })?;
    // Shaped as the daemon shapes motion commands by default: every move of the sequence, the
    // cycle before the step included, goes through the feedforward, as a user's moves would.
    if shaped && !arm.is_shaped() {
        return Err(format!(
            "the {} arm has no feedforward to shape a step with",
            ["left", "right"][i]
        ));
    }
    let move_to = |um: f64| ArmLoopCommand::MoveTo {
        um,
        speed_um_s: 0.0,
        shaping: Shaping::Default,
    };
    let (mut u, mut y) = (0.0, 0.0);
    let ticks = |s: f64| (s / h).round() as usize;
    for (r, hold_s) in [
        (0.0, 0.02),
        (VERIFY_STEP_UM, 0.03),
        (-VERIFY_STEP_UM, 0.03),
        (0.0, 0.03),
    ] {
        arm.command(move_to(r));
        for _ in 0..ticks(f64::max(hold_s, settle_s)) {
            y = d.step(u)?;
            u = arm.step(y).command_v;
        }
    }
    let y0 = y;
    let (disturbed0, periods0) = (d.disturbed(), d.periods());
    let n = ticks(0.06);
    let mut ys = Vec::with_capacity(n);
    let mut refs = Vec::with_capacity(n);
    arm.command(move_to(VERIFY_STEP_UM));
    for _ in 0..n {
        y = d.step(u)?;
        ys.push(y);
        let c = arm.step(y);
        refs.push(c.reference_um);
        u = c.command_v;
    }
    let (disturbed, periods) = (d.disturbed() - disturbed0, d.periods() - periods0);
    arm.command(ArmLoopCommand::SetMode(Mode::Off));
    d.rest()?;
    let mut run = StepRun::new(h, y0, ys, refs);
    (run.disturbed, run.periods) = (disturbed, periods);
    Ok(run)
}

/// The design's model of arm `i` as a simulated arm: its identified dynamics and its design's
/// hysteresis model at the calibrated sensor, no noise, no creep.
pub fn design_model_arm(
    spec: &Spec,
    i: usize,
    dynamics: Dynamics,
    hysteresis: ColemanParams,
) -> ArmPlantParams {
    let physics = spec.gripper.arms[i].physics;
    let d = ArmPlantParams::paper_default();
    ArmPlantParams {
        tick_s: spec.tick_s(),
        dynamics,
        coleman: hysteresis,
        gain_scale: 1.0,
        amplifier_gain: physics.amplifier_gain,
        amplifier_max_v: physics.amplifier_max_v,
        sensor: SensorParams {
            resolution_um: 1e-6,
            noise_rms_um: 0.0,
            v_per_um: physics.sensor_v_per_um,
            offset_v: physics.sensor_offset_v,
            ..d.sensor
        },
        creep_gain: 0.0,
        ..d
    }
}

/// The design's model of the whole gripper (`design_model_arm` for each arm), no object.
pub fn design_model_plant(tuned: &Spec, arms: &[ArmCommissioning; 2]) -> GripperPlantParams {
    let mut p = GripperPlantParams::paper_default();
    for (i, a) in arms.iter().enumerate() {
        p.arms[i] = design_model_arm(tuned, i, a.model.dynamics, a.hysteresis);
    }
    p.rest_gap_um = tuned.gripper.rest_gap_um;
    p.object = None;
    p
}

/// The largest overshoot the HAC/LAC step on the design's model may have (%): a step that
/// rises to the 5 % band's edge has a t5 that a hundredth of a micrometre moves by
/// milliseconds, and a fragile sample does not want it either.
pub const MAX_PREDICTED_OVERSHOOT_PCT: f64 = 3.0;

/// The margin-limited HAC (`design_hac`, linear) lowered in 10 % steps until its step on the
/// design's model, hysteresis included, overshoots at most `MAX_PREDICTED_OVERSHOOT_PCT`: the
/// hysteresis' slow branch makes an integral loop at its margin limit overshoot more than the
/// linear model says (up to 15 % on the randomized set). Lowering k only raises the margins.
fn limit_hac_overshoot(
    spec: &Spec,
    i: usize,
    model: &ArmModel,
    hysteresis: ColemanParams,
    tuning: &mut ArmTuning,
) -> Result<(), String> {
    let mut plant = GripperPlantParams::paper_default();
    plant.arms[i] = design_model_arm(spec, i, model.dynamics, hysteresis);
    let mut p = spec.controller.arms[i].clone();
    p.alpha0_um_v = model.alpha0_um_v;
    p.ppf = tuning.ppf.params;
    p.rst = tuning.rst.design.clone();
    p.feedforward = None;
    let k0 = tuning.hac.params.gain_per_s;
    let mut first = None;
    for n in 0..20 {
        p.hac = tuning.hac.params;
        p.hac.gain_per_s = k0 * 0.9f64.powi(n);
        let r = closed_loop_step(
            &mut SimBackend::open(&plant),
            spec,
            &p,
            i,
            Mode::HacLac,
            false,
            settle_time_s(&model.dynamics),
        )?;
        let first_pct = *first.get_or_insert(r.overshoot_pct);
        if r.overshoot_pct <= MAX_PREDICTED_OVERSHOOT_PCT {
            if n > 0 {
                let (gm, pm, wc) = hac_margins(model, &tuning.ppf.params, &p.hac, spec.tick_s())
                    .ok_or("the lowered HAC is not stable: a design error")?;
                tuning.hac.params = p.hac;
                tuning.hac.gain_margin_db = gm;
                tuning.hac.phase_margin_deg = pm;
                tuning.hac.crossover_rad_s = wc;
                tuning.hac.why += &format!(
                    "; then lowered to k = {:.0} /s (x0.9^{n}): its {VERIFY_STEP_UM} um step on the design's model, hysteresis included, overshoots {:.1} % <= {MAX_PREDICTED_OVERSHOOT_PCT} % (at k = {k0:.0} /s: {first_pct:.1} %); margins now {gm:.1} dB / {pm:.1} deg, crossover {wc:.0} rad/s",
                    p.hac.gain_per_s, r.overshoot_pct
                );
            } else {
                tuning.hac.why += &format!(
                    "; its {VERIFY_STEP_UM} um step on the design's model, hysteresis included, overshoots {:.1} % <= {MAX_PREDICTED_OVERSHOOT_PCT} %",
                    r.overshoot_pct
                );
            }
            return Ok(());
        }
    }
    Err(format!(
        "the {} arm: no HAC gain down to 0.9^19 of {k0:.0} /s keeps the step on the design's model under {MAX_PREDICTED_OVERSHOOT_PCT} % overshoot",
        ["left", "right"][i]
    ))
}

/// Puts arm `i` of the design's model (a backend on `design_model_plant`) in the state the
/// rig's arm is in. The piezo's hysteresis remembers its history: the identification's loop
/// (which a Duhem state reaches only over tens of periods at small amplitudes) and then the
/// swept sine's thousands of small cycles (which pull it towards a loop around 0 V) leave the
/// rig's arm at another point of its branches than a fresh model, and a shaped step, whose
/// feedforward inverts one branch, sees the difference. So the model is driven through every
/// voltage the rig's arm was (`ArmCommissioning::history`); from then on it goes through what
/// the rig goes through, step by step (the margin sweeps, which would move it elsewhere,
/// come after every step).
pub fn condition_model_arm(
    model: &mut SimBackend,
    tuned: &Spec,
    i: usize,
    history: &[f32],
) -> Result<(), String> {
    let mut d = Driver::new(model, tuned, i);
    for &u in history {
        d.step(f64::from(u))?;
    }
    d.rest()
}

/// Whether arm `i`'s shaped step in `mode` keeps to its trajectory on a fresh copy of the
/// design's model (noise-free, its hysteresis at the origin as the feedforward's model starts):
/// if not, and fewer than `MAX_TRAJECTORY_LENGTHENINGS` were made, the trajectory's t5 is
/// lengthened by `TRAJECTORY_LENGTHENING` in the arm's design, and the change is returned with
/// why. A trajectory faster than the arm's modes and slew limit allow makes the inverse ask
/// for voltage the limits clip, and the step then settles many times slower. On the model
/// rather than the rig: a clipped step leaves the rig's hysteresis on branches (return-point
/// memory beyond the stroke's voltage) that the following steps would inherit.
fn lengthen_trajectory(
    tuned: &Spec,
    arms: &mut [ArmCommissioning; 2],
    i: usize,
    mode: Mode,
) -> Result<Option<String>, String> {
    let Some(ff) = arms[i].design.feedforward.as_ref() else {
        return Ok(None);
    };
    let Some((_, ff_mode)) = ff.section(mode) else {
        return Ok(None);
    };
    let from_ms = ff_mode.t5_ms;
    if arms[i]
        .trajectory_changes
        .iter()
        .filter(|c| c.starts_with(mode.name()))
        .count()
        >= MAX_TRAJECTORY_LENGTHENINGS
    {
        return Ok(None);
    }
    let mut model = SimBackend::open(&design_model_plant(tuned, arms));
    let p = &tuned.controller.arms[i];
    let settle_s = settle_time_s(&arms[i].model.dynamics);
    let measured = closed_loop_step(&mut model, tuned, p, i, mode, true, settle_s)?;
    let check = StepCheck {
        mode,
        shaped: true,
        predicted: measured.trajectory(),
        measured,
        linear_t5_ms: None,
        linear_overshoot_pct: f64::NAN,
    };
    let Err(why) = check.agreement() else {
        return Ok(None);
    };
    let ff = arms[i].design.feedforward.as_mut().expect("checked above");
    let (_, m) = ff.section_mut(mode).expect("checked above");
    m.t5_ms = (from_ms * TRAJECTORY_LENGTHENING * 1e3).round() / 1e3;
    Ok(Some(format!(
        "{}: trajectory t5 lengthened from {from_ms} to {} ms (x{TRAJECTORY_LENGTHENING}): on the design's model, {why}",
        mode.name(),
        m.t5_ms
    )))
}

/// `f` on a thread of its own at SCHED_OTHER on every CPU. The drive runs SCHED_FIFO pinned
/// to the control CPU (`drive_like_the_daemon`), and the design's workers would inherit that:
/// both on one CPU at real-time priority for seconds, holding that CPU from everything else
/// (the kernel's throttling of real-time work stops such a CPU for 50 ms). When the thread
/// cannot leave real time, that is said and the design runs anyway (the same design).
fn off_the_control_cpu<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    std::thread::scope(|s| {
        s.spawn(|| {
            if let Err(e) = microgripd::rt::setup_compute_thread() {
                eprintln!("commission: WARNING: the design stays on the drive's scheduling: {e}");
            }
            f()
        })
        .join()
        .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    })
}

/// Arm `i`'s step in `mode` on the backend and on the design's model, with the linear
/// model's prediction beside them.
pub fn verify_step<B: Backend>(
    b: &mut B,
    model: &mut SimBackend,
    tuned: &Spec,
    i: usize,
    mode: Mode,
    shaped: bool,
    dynamics: &Dynamics,
) -> Result<StepCheck, String> {
    let p = &tuned.controller.arms[i];
    let settle_s = settle_time_s(dynamics);
    let measured = closed_loop_step(b, tuned, p, i, mode, shaped, settle_s)?;
    // Feedback alone, the prediction is the same step on the design's model. Shaped, it is
    // the trajectory the feedforward makes the arm follow: that is what the design promises,
    // and a simulation of it would hang on where the rig's hysteresis state is (the model in
    // the rig's history overshot by 5 % where the rig followed the trajectory, and a shaped
    // step's t5 jumps at the band's edge).
    let predicted = if shaped {
        measured.trajectory()
    } else {
        closed_loop_step(model, tuned, p, i, mode, shaped, settle_s)?
    };
    // The linear model's closed loop is feedback alone; a shaped step has no linear figure,
    // so the discrete design report is computed for the feedback-only steps only.
    let (linear_t5_ms, linear_overshoot_pct) = if shaped {
        (None, f64::NAN)
    } else {
        let setup = crate::config_setup::from_spec(tuned, i);
        let rst = setup.rst_design().map_err(|e| e.to_string())?;
        let linear = discrete_report(&setup, &rst).map_err(|e| e.to_string())?;
        let loop_ = match mode {
            Mode::Rst => &linear.rst.closed_loop,
            _ => &linear.hac_lac.closed_loop,
        };
        (loop_.t5_ms, loop_.overshoot_pct)
    };
    Ok(StepCheck {
        mode,
        shaped,
        measured,
        predicted,
        linear_t5_ms,
        linear_overshoot_pct,
    })
}

/// The identified model's first mode (rad/s), for the report.
pub fn first_mode_rad_s(d: &Dynamics) -> f64 {
    match d {
        Dynamics::Modal([m1, _]) => m1.wn_rad_s,
        Dynamics::Rational { .. } => f64::NAN,
    }
}

/// Both arms commissioned and verified, and the config that holds them.
pub struct Commissioned {
    pub arms: [ArmCommissioning; 2],
    /// The config as it is to be written, header included.
    pub config_text: String,
    pub tuned: Spec,
    /// Every line `say` was given, for the report.
    pub account: Vec<String>,
}

/// How a commissioning runs: the backend's and the output file's names (for the header and
/// messages), the swept sine's coarse points, whether progress is shown, and the targets.
#[derive(Clone, Copy, Debug)]
pub struct CommissionRun<'a> {
    pub backend_name: &'a str,
    pub file: &'a str,
    pub points: usize,
    pub quiet: bool,
    pub targets: TuneTargets,
}

/// The whole procedure on an open backend: each arm's sanity, identification and design, the
/// config validated, then each arm's steps and margins on the backend against the design.
/// `say` gets every line of the account. Whether the verification agrees is for the caller
/// (`ArmCommissioning::disagreements`): the report is written either way.
pub fn commission_gripper<B: Backend>(
    b: &mut B,
    spec: &Spec,
    run: &CommissionRun,
    say: &mut dyn FnMut(String),
) -> Result<Commissioned, String> {
    let CommissionRun {
        backend_name,
        file,
        points,
        quiet,
        ref targets,
    } = *run;
    let mut account = Vec::new();
    let mut say = |line: String| {
        account.push(line.clone());
        say(line);
    };
    let mut arms = Vec::new();
    for i in 0..2 {
        let a = commission_arm(b, spec, i, points, quiet, targets)?;
        let t = &a.tuning;
        say(format!(
            "{} arm: sanity: +-{} V gives {:.4} um/V, noise {:.4} um rms",
            a.name, a.sanity.step_v, a.sanity.gain_um_v, a.sanity.noise_um
        ));
        say(format!(
            "  model: alpha0 {:.4} +- {:.4} um/V (loop of +-{:.1} V), first mode {:.0} rad/s",
            a.model.alpha0_um_v,
            a.model.alpha_e_um_v,
            a.quadrilateral.amplitude_v,
            first_mode_rad_s(&a.model.dynamics)
        ));
        say(format!(
            "  PPF g {:.4} wf {:.1} rad/s zeta {:.4}: {}",
            t.ppf.params.gain, t.ppf.params.wf_rad_s, t.ppf.params.zeta, t.ppf.why
        ));
        say(format!(
            "  HAC k {:.1} /s lead {:.3e} s lag {:.3e} s: {}",
            t.hac.params.gain_per_s, t.hac.params.lead_s, t.hac.params.lag_s, t.hac.why
        ));
        say(format!(
            "  RST tc {:.4} ms: {}",
            t.rst.tc_s * 1e3,
            t.rst.why
        ));
        for u in &a.unmodelled_modes {
            say(format!(
                "  WARNING: a mode at {:.0} rad/s (zeta {:.3}) beyond eq (4)'s two is left out of the design model; the verification below measures the loops with it",
                u.wn_rad_s, u.zeta
            ));
        }
        for d in &a.against_paper.differences {
            say(format!("  against the paper's hand design: {d}"));
        }
        arms.push(a);
    }
    let mut arms: [ArmCommissioning; 2] = arms.try_into().map_err(|_| "two arms".to_string())?;
    let (mut text, mut tuned) = commissioned_config(spec, &arms, file)?;
    // Each trajectory the design's model cannot follow is lengthened before the backend runs.
    for i in 0..2 {
        for mode in [Mode::HacLac, Mode::Rst] {
            while let Some(change) = lengthen_trajectory(&tuned, &mut arms, i, mode)? {
                say(format!("{} arm, {change}", arms[i].name));
                arms[i].trajectory_changes.push(change);
                (text, tuned) = commissioned_config(spec, &arms, file)?;
            }
        }
    }
    let mut model = SimBackend::open(&design_model_plant(&tuned, &arms));
    let real_clock = b.clock() == BackendClock::Real;
    for (i, a) in arms.iter_mut().enumerate() {
        let t = Instant::now();
        condition_model_arm(&mut model, &tuned, i, &a.history)?;
        let shapes: &[bool] = if tuned.controller.arms[i].feedforward.is_some() {
            &[false, true]
        } else {
            &[false]
        };
        for mode in [Mode::HacLac, Mode::Rst] {
            for &shaped in shapes {
                let mut c = verify_step(b, &mut model, &tuned, i, mode, shaped, &a.model.dynamics)?;
                // On a real clock a host stall or a disturbance can spoil one measurement: a
                // disagreement is measured again, at most `STEP_ATTEMPTS` times in all, and
                // the last measurement decides. A design that is wrong disagrees every time;
                // every attempt is in the account, with what the host disturbed of it.
                for _ in 1..if real_clock { STEP_ATTEMPTS } else { 1 } {
                    let Err(why) = c.agreement() else { break };
                    let again = format!(
                        "{}: measured again after a disagreement: {why}{}",
                        c.kind(),
                        c.measured.disturbance()
                    );
                    say(format!("{} arm, {} {again}", a.name, mode.name()));
                    a.remeasured.push(format!("{} {again}", mode.name()));
                    c = verify_step(b, &mut model, &tuned, i, mode, shaped, &a.model.dynamics)?;
                }
                let o = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.2}"));
                say(format!(
                    "{} arm, {}, {}: {VERIFY_STEP_UM} um step, t5 {} ms (predicted {}, linear model {}), overshoot {:.1} % (predicted {:.1} %){}",
                    a.name,
                    mode.name(),
                    c.kind(),
                    o(c.measured.t5_ms),
                    o(c.predicted.t5_ms),
                    o(c.linear_t5_ms),
                    c.measured.overshoot_pct,
                    c.predicted.overshoot_pct,
                    c.measured.disturbance(),
                ));
                a.steps.push(c);
            }
        }
        // The margin sweeps come after every step. Their thousands of small cycles leave the
        // rig's hysteresis where neither the model nor a fresh feedforward is: with the RST
        // steps after the HAC/LAC sweep, an arm's RST steps measured 23 to 41 % slow (and a
        // shaped one 8.2 ms against its 2.55 ms trajectory) three times in a row in some
        // runs, with no stall inside them, while every step before a sweep agreed.
        for mode in [Mode::HacLac, Mode::Rst] {
            let measure = |b: &mut B| {
                measure_margins(
                    b,
                    &tuned,
                    i,
                    mode,
                    a.model.alpha0_um_v,
                    &a.model.dynamics,
                    quiet,
                )
            };
            let mut m = measure(b)?;
            if real_clock
                && let Err(first) = m.agrees(GAIN_MARGIN_TOLERANCE_DB, PHASE_MARGIN_TOLERANCE_DEG)
            {
                let again = format!("margins measured again after a disagreement: {first}");
                say(format!("{} arm, {} {again}", a.name, mode.name()));
                a.remeasured.push(format!("{} {again}", mode.name()));
                m = measure(b)?;
            }
            let o1 = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.1}"));
            say(format!(
                "{} arm, {}: margins measured {} dB / {} deg at {} rad/s, designed {} dB / {} deg at {} rad/s (alpha0)",
                a.name,
                mode.name(),
                o1(m.measured_gain_margin_db),
                o1(m.measured_phase_margin_deg),
                m.measured_crossover_rad_s
                    .map_or("-".into(), |x| format!("{x:.0}")),
                o1(m.designed_gain_margin_db),
                o1(m.designed_phase_margin_deg),
                m.designed_crossover_rad_s
                    .map_or("-".into(), |x| format!("{x:.0}")),
            ));
            a.margins.push(m);
        }
        a.phases_s.push(("verification", t.elapsed().as_secs_f64()));
        say(format!(
            "{} arm, time by phase: {} (total {:.2} s)",
            a.name,
            a.phases_s
                .iter()
                .map(|(p, s)| format!("{p} {s:.2} s"))
                .collect::<Vec<_>>()
                .join(", "),
            a.phases_s.iter().map(|p| p.1).sum::<f64>()
        ));
    }
    let config_text = format!("{}{text}", config_header(spec, backend_name, &arms));
    Ok(Commissioned {
        arms,
        config_text,
        tuned,
        account,
    })
}

#[cfg(test)]
mod agreement_tests {
    use super::*;

    /// A step of `VERIFY_STEP_UM` as a second-order response with `overshoot` (fraction)
    /// and natural frequency `wn` (rad/s), sampled at 20 kHz for 30 ms.
    fn run(overshoot: f64, wn: f64) -> StepRun {
        let tick_s = 50e-6;
        let zeta = {
            let l = overshoot.ln();
            -l / (std::f64::consts::PI.powi(2) + l * l).sqrt()
        };
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        let y: Vec<f64> = (0..600)
            .map(|k| {
                let t = k as f64 * tick_s;
                let e = (-zeta * wn * t).exp();
                VERIFY_STEP_UM * (1.0 - e * ((wd * t).cos() + zeta * wn / wd * (wd * t).sin()))
            })
            .collect();
        StepRun::new(tick_s, 0.0, y, vec![VERIFY_STEP_UM; 600])
    }

    fn check(measured: StepRun, predicted: StepRun) -> StepCheck {
        StepCheck {
            mode: Mode::HacLac,
            shaped: false,
            measured,
            predicted,
            linear_t5_ms: None,
            linear_overshoot_pct: 0.0,
        }
    }

    /// CI's case: predicted 3.0 % overshoot, measured 5.3 %: the measured t5 jumps past the
    /// peak's return into the band, the two 6-to-4 % ranges still meet and the waveforms
    /// agree within 5 %: accepted. A slower arm is not.
    #[test]
    fn overshoots_either_side_of_the_band_agree_and_a_slower_arm_does_not() {
        let predicted = run(0.030, 1000.0);
        let measured = run(0.053, 1000.0);
        let (m, p) = (measured.t5_ms.unwrap(), predicted.t5_ms.unwrap());
        assert!(
            (m / p - 1.0).abs() > T5_TOLERANCE,
            "the t5 test alone refuses: {m} vs {p}"
        );
        assert!(largest_gap_pct(&measured, &predicted) <= MAX_STEP_GAP_PCT);
        assert_eq!(check(measured, predicted.clone()).agreement(), Ok(()));
        let slow = run(0.030, 500.0);
        assert!(check(slow, predicted).agreement().is_err());
    }
}
