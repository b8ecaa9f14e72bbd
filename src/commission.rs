//! `microgrip-design commission` (issue #17): a new gripper of this family made usable from
//! its config, on whatever backend the config names (the simulation, the emulated card, a
//! real card). Per arm:
//! 1. sanity: the sign and the static gain of actuator plus sensor from small steps, and a
//!    stop with the reason when the wiring is wrong (no response, sign reversed, saturated
//!    sensor);
//! 2. identification (`identify.rs`): the hysteresis quadrilateral with an excitation held
//!    inside the stroke (from the sanity's gain), and the swept sine's modal fit;
//! 3. the automatic design (`microgrip_control::autotune`), each choice with its criterion;
//! 4. verification on the backend: a closed-loop step per integral mode, its t5 and
//!    overshoot measured against the design's prediction.
//!
//! The config with each arm's own design is validated before it is written, so a config that
//! would not run is never written.

use crate::design::discrete_report;
use crate::identify::{Driver, identify_hysteresis, identify_modes};
use microgrip_config::{
    ArmDesignConfig, ArmSpec, Config, FeedforwardConfig, HysteresisCompensationConfig, SafetySpec,
    Spec,
};
use microgrip_control::analysis::{Response, step_metrics_from};
use microgrip_control::arm::{ArmController, Mode};
use microgrip_control::autotune::{ArmModel, ArmTuning, TuneTargets, tune_arm};
use microgrip_control::models::Dynamics;
use microgrip_plant_sim::coleman::ColemanParams;
use microgrip_plant_sim::quadrilateral::{Quadrilateral, identify_static};
use microgripd::backend::Backend;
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

/// A closed-loop step measured on the backend against its prediction.
#[derive(Clone, Copy, Debug)]
pub struct StepCheck {
    pub mode: Mode,
    pub t5_ms: Option<f64>,
    pub overshoot_pct: f64,
    pub predicted_t5_ms: Option<f64>,
    pub predicted_overshoot_pct: f64,
}

/// One arm commissioned.
#[derive(Clone, Debug)]
pub struct ArmCommissioning {
    pub name: &'static str,
    pub sanity: Sanity,
    pub model: ArmModel,
    pub tuning: ArmTuning,
    pub design: ArmDesignConfig,
    /// Wall time per phase (s).
    pub phases_s: Vec<(&'static str, f64)>,
    pub steps: Vec<StepCheck>,
}

/// The feedforward of the config for this arm, its hysteresis model scaled to the identified
/// static gain: eq. 6 is linear in (w, a, b), so (a, b) times the ratio of the identified
/// alpha0 to the model's own alpha0 on a loop of the same amplitude.
fn scaled_feedforward(
    f: Option<FeedforwardConfig>,
    identified: &Quadrilateral,
) -> Option<FeedforwardConfig> {
    let mut f = f?;
    if let HysteresisCompensationConfig::Coleman {
        a_um_v,
        b_um_v,
        alpha_per_v,
    } = f.hysteresis
    {
        let model = identify_static(
            ColemanParams {
                a_um_v,
                b_um_v,
                alpha_per_v,
            },
            identified.amplitude_v,
            identified.frequency_hz,
        );
        let k = identified.alpha0_um_v / model.alpha0_um_v;
        f.hysteresis = HysteresisCompensationConfig::Coleman {
            a_um_v: a_um_v * k,
            b_um_v: b_um_v * k,
            alpha_per_v,
        };
    }
    Some(f)
}

/// Sanity, identification and design of arm `i` on an open backend.
pub fn commission_arm<B: Backend>(
    b: &mut B,
    spec: &Spec,
    i: usize,
    points: usize,
    quiet: bool,
) -> Result<ArmCommissioning, String> {
    let name = ["left", "right"][i];
    let arm = spec.gripper.arms[i];
    let mut phases = Vec::new();
    let mut d = Driver::new(b, spec, i);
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
    phases.push(("swept sine", t.elapsed().as_secs_f64()));
    let dynamics = m.dynamics().ok_or_else(|| {
        format!(
            "the {name} arm's swept sine found {} lightly damped mode(s), not the two of eq (4) with an antiresonance",
            m.modes.len()
        )
    })?;
    let model = ArmModel {
        alpha0_um_v: q.alpha0_um_v,
        alpha_e_um_v: q.alpha_e_um_v,
        dynamics,
    };
    let t = Instant::now();
    let tuning = tune_arm(&model, &TuneTargets::default(), spec.tick_s())
        .map_err(|e| format!("the {name} arm: {e}"))?;
    phases.push(("design", t.elapsed().as_secs_f64()));
    let (configured, _) = spec.config.controller.arm_design(i);
    let feedforward = scaled_feedforward(configured.feedforward, &q);
    let design = crate::tune_fragment::arm_design(&model, "identified", &tuning, feedforward)?;
    Ok(ArmCommissioning {
        name,
        sanity: s,
        model,
        tuning,
        design,
        phases_s: phases,
        steps: Vec::new(),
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
    let header = format!(
        "// Commissioned by `microgrip-design commission` from {} (issue #17): each arm's\n// model identified on the backend and its controllers designed automatically.\n",
        spec.origin
    );
    let text = format!("{header}{text}\n");
    let tuned = Config::from_ron(&text, file).map_err(|e| {
        format!("the commissioned config does not validate, so it was not written: {e}")
    })?;
    Ok((text, tuned))
}

/// A 2.5 um closed-loop step of arm `i` (feedback only) in `mode` on the backend, from rest,
/// with the tuned config's controller; t5 and overshoot against the discrete design's.
pub fn verify_step<B: Backend>(
    b: &mut B,
    tuned: &Spec,
    i: usize,
    mode: Mode,
) -> Result<StepCheck, String> {
    let step_um = 2.5;
    let p = &tuned.controller.arms[i];
    let mut ctrl = ArmController::new(p).map_err(|e| e.to_string())?;
    let mut d = Driver::new(b, tuned, i);
    ctrl.switch_mode(mode, 0.0, 0.0);
    let (mut u, mut y) = (0.0, 0.0);
    // 20 ms at rest in the mode, then the step for 60 ms.
    for _ in 0..(0.02 / tuned.tick_s()) as usize {
        y = d.step(u)?;
        u = ctrl.step(0.0, y).command_v;
    }
    let y0 = y;
    let n = (0.06 / tuned.tick_s()) as usize;
    let mut ys = Vec::with_capacity(n);
    for _ in 0..n {
        y = d.step(u)?;
        ys.push(y);
        u = ctrl.step(step_um, y).command_v;
    }
    ctrl.switch_mode(Mode::Off, 0.0, y);
    d.rest()?;
    let r = Response {
        t_s: (0..n).map(|k| k as f64 * tuned.tick_s()).collect(),
        y: ys,
    };
    let measured = step_metrics_from(&r, y0, step_um, 0.0);
    let setup = crate::config_setup::from_spec(tuned, i);
    let rst = setup.rst_design().map_err(|e| e.to_string())?;
    let predicted = discrete_report(&setup, &rst).map_err(|e| e.to_string())?;
    let loop_ = match mode {
        Mode::Rst => &predicted.rst.closed_loop,
        _ => &predicted.hac_lac.closed_loop,
    };
    Ok(StepCheck {
        mode,
        t5_ms: measured.t5_s.map(|t| t * 1e3),
        overshoot_pct: measured.overshoot_pct,
        predicted_t5_ms: loop_.t5_ms,
        predicted_overshoot_pct: loop_.overshoot_pct,
    })
}

/// The identified model's first mode (rad/s), for the report.
pub fn first_mode_rad_s(d: &Dynamics) -> f64 {
    match d {
        Dynamics::Modal([m1, _]) => m1.wn_rad_s,
        Dynamics::Rational { .. } => f64::NAN,
    }
}
