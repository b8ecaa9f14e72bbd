//! `microgrip-design commission --report DIR`: what commissioning found, designed and
//! measured, as text (`report.txt`), as JSON (`report.json`) and as SVG plots per arm: the
//! measured against the fitted frequency response, the PPF root locus with the chosen gain,
//! and the predicted against the measured steps.

use crate::commission::{ArmCommissioning, Commissioned, utc_date};
use crate::loop_sweep::MarginCheck;
use crate::plots::locus;
use crate::svg::{Mark, Plot, Series};
use microgrip_config::Spec;
use microgrip_control::models::Dynamics;
use serde::Serialize;
use std::path::Path;

#[derive(Serialize)]
struct StepJson {
    mode: &'static str,
    shaped: bool,
    measured_t5_ms: Option<f64>,
    measured_overshoot_pct: f64,
    predicted_t5_ms: Option<f64>,
    predicted_overshoot_pct: f64,
    linear_model_t5_ms: Option<f64>,
    linear_model_overshoot_pct: f64,
}

#[derive(Serialize)]
struct ChoiceJson {
    what: &'static str,
    params: Vec<(&'static str, f64)>,
    why: String,
}

#[derive(Serialize)]
struct ArmJson<'a> {
    arm: &'static str,
    sanity_gain_um_v: f64,
    sanity_noise_um: f64,
    alpha0_um_v: f64,
    alpha_e_um_v: f64,
    hysteresis_amplitude_v: f64,
    modes: Vec<(f64, f64)>,
    choices: Vec<ChoiceJson>,
    /// Where the automatic design differs from the paper's hand design on this arm, and why.
    against_paper: &'a [String],
    /// Measurements taken again after a first one disagreed (real clock only), with it.
    remeasured: &'a [String],
    steps: Vec<StepJson>,
    margins: &'a [MarginCheck],
    phases_s: &'a [(&'static str, f64)],
}

#[derive(Serialize)]
struct ReportJson<'a> {
    date_utc: String,
    config: &'a str,
    backend: &'a str,
    verified: bool,
    disagreements: &'a [String],
    /// The trajectories commissioning lengthened for a shaped step to follow them
    /// (`ArmCommissioning::trajectory_changes`).
    trajectory_changes: Vec<String>,
    arms: Vec<ArmJson<'a>>,
}

/// (natural frequency rad/s, damping) of each mode of a modal model.
fn modes(d: &Dynamics) -> Vec<(f64, f64)> {
    match d {
        Dynamics::Modal(m) => m.iter().map(|t| (t.wn_rad_s, t.zeta)).collect(),
        Dynamics::Rational { .. } => Vec::new(),
    }
}

fn arm_json(a: &ArmCommissioning) -> ArmJson<'_> {
    let t = &a.tuning;
    ArmJson {
        arm: a.name,
        sanity_gain_um_v: a.sanity.gain_um_v,
        sanity_noise_um: a.sanity.noise_um,
        alpha0_um_v: a.model.alpha0_um_v,
        alpha_e_um_v: a.model.alpha_e_um_v,
        hysteresis_amplitude_v: a.quadrilateral.amplitude_v,
        modes: modes(&a.model.dynamics),
        choices: vec![
            ChoiceJson {
                what: "ppf",
                params: vec![
                    ("gain", t.ppf.params.gain),
                    ("wf_rad_s", t.ppf.params.wf_rad_s),
                    ("zeta", t.ppf.params.zeta),
                    ("worst_first_mode_damping", t.ppf.worst_damping),
                ],
                why: t.ppf.why.clone(),
            },
            ChoiceJson {
                what: "hac",
                params: vec![
                    ("gain_per_s", t.hac.params.gain_per_s),
                    ("lead_s", t.hac.params.lead_s),
                    ("lag_s", t.hac.params.lag_s),
                    ("least_gain_margin_db", t.hac.gain_margin_db),
                    ("least_phase_margin_deg", t.hac.phase_margin_deg),
                    ("lowest_crossover_rad_s", t.hac.crossover_rad_s),
                ],
                why: t.hac.why.clone(),
            },
            ChoiceJson {
                what: "rst",
                params: vec![
                    ("tc_ms", t.rst.tc_s * 1e3),
                    ("least_gain_margin_db", t.rst.gain_margin_db),
                    ("least_phase_margin_deg", t.rst.phase_margin_deg),
                ],
                why: t.rst.why.clone(),
            },
        ],
        against_paper: &a.against_paper.differences,
        remeasured: &a.remeasured,
        steps: a
            .steps
            .iter()
            .map(|c| StepJson {
                mode: c.mode.name(),
                shaped: c.shaped,
                measured_t5_ms: c.measured.t5_ms,
                measured_overshoot_pct: c.measured.overshoot_pct,
                predicted_t5_ms: c.predicted.t5_ms,
                predicted_overshoot_pct: c.predicted.overshoot_pct,
                linear_model_t5_ms: c.linear_t5_ms,
                linear_model_overshoot_pct: c.linear_overshoot_pct,
            })
            .collect(),
        margins: &a.margins,
        phases_s: &a.phases_s,
    }
}

/// The swept sine's measured |D| against the fitted model's.
fn frequency_response(a: &ArmCommissioning) -> Plot {
    let tf = a.model.dynamics.tf();
    let dc = tf.freq(1e-3).norm();
    let fitted = a
        .sweep
        .iter()
        .map(|&(w, _)| (w, 20.0 * (tf.freq(w).norm() / dc).log10()))
        .collect();
    Plot {
        title: format!("{} arm: |D(jw)| measured and fitted", a.name),
        x_label: "w (rad/s)".into(),
        y_label: "|D| (dB, static gain = 0 dB)".into(),
        log_x: true,
        series: vec![
            Series {
                name: "swept sine (F(s) compensated)".into(),
                points: a
                    .sweep
                    .iter()
                    .map(|&(w, m)| (w, 20.0 * m.log10()))
                    .collect(),
                mark: Mark::Big,
                ..Series::default()
            },
            Series {
                name: "fitted modal model".into(),
                points: fitted,
                ..Series::default()
            },
        ],
        ..Plot::default()
    }
}

/// Each mode's step on the backend against the design model's.
fn steps(a: &ArmCommissioning) -> Plot {
    // A colour per mode and kind of step; the measured solid, the prediction dashed.
    let mut series = Vec::new();
    for (k, c) in a.steps.iter().enumerate() {
        for (what, run, dashed) in [
            ("measured", &c.measured, false),
            ("predicted", &c.predicted, true),
        ] {
            series.push(Series {
                name: format!("{} {} {what}", c.mode.name(), c.kind()),
                points: run
                    .y_um
                    .iter()
                    .enumerate()
                    .map(|(k, y)| (k as f64 * run.tick_s * 1e3, *y))
                    .collect(),
                color: Some(k),
                dashed,
                ..Series::default()
            });
        }
    }
    Plot {
        title: format!(
            "{} arm: {} um steps of its deflection, measured on the backend and predicted",
            a.name,
            crate::commission::VERIFY_STEP_UM
        ),
        x_label: "t (ms)".into(),
        y_label: "arm deflection (um)".into(),
        series,
        ..Plot::default()
    }
}

/// The report as one JSON object (`report.json`, and `commission --json` on stdout).
pub fn json(
    spec: &Spec,
    backend: &str,
    c: &Commissioned,
    disagreements: &[String],
) -> Result<String, String> {
    let json = ReportJson {
        date_utc: utc_date(),
        config: &spec.origin,
        backend,
        verified: disagreements.is_empty(),
        disagreements,
        trajectory_changes: c
            .arms
            .iter()
            .flat_map(|a| {
                a.trajectory_changes
                    .iter()
                    .map(|w| format!("{} arm, {w}", a.name))
            })
            .collect(),
        arms: c.arms.iter().map(arm_json).collect(),
    };
    serde_json::to_string_pretty(&json).map_err(|e| e.to_string())
}

/// Writes report.txt, report.json and each arm's three plots into `dir` (created).
pub fn write(
    dir: &Path,
    spec: &Spec,
    backend: &str,
    c: &Commissioned,
    disagreements: &[String],
) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let put = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))
    };
    let mut text = format!(
        "commission of {} on backend {backend}, {}\n\n",
        spec.origin,
        utc_date()
    );
    for l in &c.account {
        text += l;
        text.push('\n');
    }
    text += if disagreements.is_empty() {
        "\nverified: every step and margin agrees with the design\n".to_string()
    } else {
        format!(
            "\nNOT verified, no config written:\n  {}\n",
            disagreements.join("\n  ")
        )
    }
    .as_str();
    put("report.txt", &text)?;
    put("report.json", &json(spec, backend, c, disagreements)?)?;
    for (i, a) in c.arms.iter().enumerate() {
        let setup = crate::config_setup::from_spec(&c.tuned, i);
        put(
            &format!("{}-frequency-response.svg", a.name),
            &frequency_response(a).render(),
        )?;
        put(&format!("{}-ppf-locus.svg", a.name), &locus(&setup))?;
        put(&format!("{}-steps.svg", a.name), &steps(a).render())?;
    }
    Ok(())
}
