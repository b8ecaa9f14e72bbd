//! `microgrip-design plot --out DIR`: the paper's figures, computed from this code.

use crate::closed_loop::{StepCase, daemon_like_step, simulate_case};
use crate::design::{DesignSetup, hac_lac_loop};
use crate::hysteresis::{fit_quadrilateral, stationary_loop};
use crate::svg::{Band, Mark, Note, Plot, RefLine, Series, render_stacked};
use microgrip_control::Complex;
use microgrip_control::analysis::root_locus;
use microgrip_control::arm::Mode;
use microgrip_control::models::plant_tf;
use microgrip_plant_sim::coleman::ColemanParams;
use std::path::Path;

fn logspace(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| lo * (hi / lo).powf(i as f64 / (n - 1) as f64))
        .collect()
}

/// A named frequency response, evaluated at w (rad/s).
type Curve<'a> = (&'static str, Box<dyn Fn(f64) -> Complex + 'a>);

/// A frequency response turned into plotted points (its magnitude, its phase).
type Evaluate<'a> = dyn Fn(&dyn Fn(f64) -> Complex) -> Vec<(f64, f64)> + 'a;

fn db(z: Complex) -> f64 {
    20.0 * z.norm().log10()
}

/// Unwrapped phase (deg) of `f` along `ws`.
fn unwrapped_phase(ws: &[f64], f: &dyn Fn(f64) -> Complex) -> Vec<(f64, f64)> {
    let mut prev = 0.0;
    let mut acc = 0.0;
    ws.iter()
        .enumerate()
        .map(|(i, &w)| {
            let p = f(w).arg().to_degrees();
            if i == 0 {
                acc = p;
            } else {
                acc += microgrip_control::analysis::wrap_deg(p - prev);
            }
            prev = p;
            (w, acc)
        })
        .collect()
}

/// Bode diagrams of G, G_d and the HAC/LAC loop (Figs. 9 and 17), in one figure: the plant's
/// magnitudes (um/V), the loop's magnitude (no unit) and the phases, on one frequency axis,
/// with the loop's crossovers and margins marked.
fn bode(s: &DesignSetup) -> String {
    let (w_lo, w_hi) = (10.0, 6.0e4);
    let ws = logspace(w_lo, w_hi, 1500);
    let g = plant_tf(s.alpha0_um_v, &s.dynamics);
    let k = s.ppf.tf();
    let l = hac_lac_loop(s, s.alpha0_um_v);
    let gd = |w: f64| g.freq(w) / (Complex::new(1.0, 0.0) - k.freq(w) * g.freq(w));
    let curves: [Curve; 3] = [
        ("G = alpha0 D F (plant)", Box::new(|w| g.freq(w))),
        ("G_d = G / (1 - K G) (PPF-damped)", Box::new(gd)),
        ("L = H_L G_d (HAC loop)", Box::new(&l)),
    ];
    let m = microgrip_control::analysis::margins(&l, w_lo, w_hi, 6000);
    // The loop's crossovers: |L| = 0 dB with its phase margin, -180 deg with its gain margin.
    let mut vlines = Vec::new();
    for c in &m.gain_crossings {
        vlines.push(RefLine {
            at: c.w_rad_s,
            label: format!(
                "|L| = 0 dB at {:.0} rad/s: phase margin {:.1} deg",
                c.w_rad_s, c.margin
            ),
        });
    }
    for c in &m.phase_crossings {
        vlines.push(RefLine {
            at: c.w_rad_s,
            label: format!(
                "L at -180 deg at {:.0} rad/s: gain margin {:.1} dB",
                c.w_rad_s, c.margin
            ),
        });
    }
    let series = |range: std::ops::Range<usize>, f: &Evaluate| {
        range
            .map(|i| Series {
                name: curves[i].0.to_string(),
                points: f(&*curves[i].1),
                color: Some(i),
                ..Series::default()
            })
            .collect::<Vec<_>>()
    };
    let mag = |f: &dyn Fn(f64) -> Complex| ws.iter().map(|&w| (w, db(f(w)))).collect();
    let x_range = Some((w_lo, w_hi));
    let plant = Plot {
        title: "Bode diagrams (Figs. 9, 17): the plant, damped by the PPF".into(),
        x_label: "w (rad/s)".into(),
        y_label: "|G|, |G_d| (dB re 1 um/V)".into(),
        log_x: true,
        x_range,
        series: series(0..2, &mag),
        ..Plot::default()
    };
    let notes = m
        .gain_crossings
        .iter()
        .map(|c| Note {
            x: c.w_rad_s,
            y: 0.0,
            text: format!("wc {:.0} rad/s", c.w_rad_s),
        })
        .collect();
    let loop_mag = Plot {
        title: "The HAC loop L = H_L G_d: magnitude".into(),
        x_label: "w (rad/s)".into(),
        y_label: "|L| (dB, no unit)".into(),
        log_x: true,
        x_range,
        series: series(2..3, &mag),
        hlines: vec![RefLine {
            at: 0.0,
            label: "0 dB".into(),
        }],
        vlines: vlines.clone(),
        notes,
        ..Plot::default()
    };
    let phase = Plot {
        title: "Phases".into(),
        x_label: "w (rad/s)".into(),
        y_label: "phase (deg)".into(),
        log_x: true,
        x_range,
        series: series(0..3, &|f| unwrapped_phase(&ws, f)),
        hlines: vec![RefLine {
            at: -180.0,
            label: "-180 deg".into(),
        }],
        // The same crossovers, listed once (in the loop's panel).
        vlines: vlines
            .into_iter()
            .map(|v| RefLine {
                label: String::new(),
                ..v
            })
            .collect(),
        ..Plot::default()
    };
    render_stacked(&[plant, loop_mag, phase])
}

/// Closed-loop poles of the PPF loop for g from 0 to 3x the chosen gain (Figs. 14, 15), on
/// the s-plane at equal scales: the open-loop poles (x) and zeros (o) where the branches
/// start and end, the chosen gain's poles, the region of the first mode and the PPF.
fn locus_panels(s: &DesignSetup) -> [Plot; 2] {
    let plant = microgrip_control::models::plant_ss(s.alpha0_um_v, &s.dynamics);
    let mut unit = s.ppf;
    unit.gain = 1.0;
    let gains: Vec<f64> = (0..=600)
        .map(|i| 3.0 * s.ppf.gain * i as f64 / 600.0)
        .collect();
    let loc = root_locus(&plant, &unit.ss(), 1.0, &gains);
    let upper = |v: &[Complex]| -> Vec<(f64, f64)> {
        v.iter()
            .filter(|z| z.im >= 0.0)
            .map(|z| (z.re, z.im))
            .collect()
    };
    let pts = loc.iter().flat_map(|(_, p)| upper(p)).collect();
    let open_poles = upper(&loc[0].1);
    let g = plant_tf(s.alpha0_um_v, &s.dynamics);
    let mut zeros = g.num.roots();
    zeros.extend(unit.tf().num.roots());
    let chosen = root_locus(&plant, &unit.ss(), 1.0, &[s.ppf.gain]);
    let cp = upper(&chosen[0].1);
    // The region that matters: the first mode and the PPF's own poles.
    // The first mode: the slowest oscillatory open-loop pole.
    let w1 = open_poles
        .iter()
        .filter(|p| p.1 > 1.0)
        .map(|p| p.0.hypot(p.1))
        .fold(f64::INFINITY, f64::min)
        .min(1e6);
    let y_hi = 1.5 * w1.max(s.ppf.wf_rad_s);
    let x_lo = -1.6 * (s.ppf.wf_rad_s * s.ppf.zeta).max(0.3 * w1);
    // The first mode's own branch moves little at this scale: a second panel zooms on it.
    let first = cp
        .iter()
        .copied()
        .filter(|p| p.1 > 1.0)
        .min_by(|a, b| {
            (a.0.hypot(a.1) - w1)
                .abs()
                .total_cmp(&(b.0.hypot(b.1) - w1).abs())
        })
        .unwrap_or((0.0, w1));
    let half = (3.0 * first.0.abs()).max(0.03 * w1);
    let overview = Plot {
        title: format!(
            "PPF root locus, g = 0 .. {:.1} (Figs. 14, 15); higher modes are above the plot",
            3.0 * s.ppf.gain
        ),
        x_label: "Re s (rad/s)".into(),
        y_label: "Im s (rad/s)".into(),
        x_range: Some((x_lo, -0.25 * x_lo)),
        y_range: Some((-0.05 * y_hi, y_hi)),
        equal_aspect: true,
        vlines: vec![RefLine {
            at: 0.0,
            label: "Re s = 0: the stability boundary".into(),
        }],
        series: vec![
            Series {
                name: "closed-loop poles as g grows".into(),
                points: pts,
                mark: Mark::Dots,
                color: Some(0),
                ..Series::default()
            },
            Series {
                name: "open-loop poles (g = 0)".into(),
                points: open_poles,
                mark: Mark::Cross,
                color: Some(9),
                ..Series::default()
            },
            Series {
                name: "open-loop zeros (g -> infinity)".into(),
                points: upper(&zeros),
                mark: Mark::Ring,
                color: Some(9),
                ..Series::default()
            },
            Series {
                name: format!("the chosen g = {}", s.ppf.gain),
                points: cp,
                mark: Mark::Big,
                color: Some(1),
                ..Series::default()
            },
        ],
        ..Plot::default()
    };
    let zoom = Plot {
        title: format!(
            "The first mode's poles, zoomed: the chosen g = {} moves them to damping {:.3}",
            s.ppf.gain,
            -first.0 / first.0.hypot(first.1)
        ),
        x_range: Some((-2.0 * half, 0.25 * half)),
        y_range: Some((first.1 - half, first.1 + half)),
        ..overview.clone()
    };
    [overview, zoom]
}

/// The PPF root locus (`locus_panels`) as one SVG: the overview over the zoom.
pub fn locus(s: &DesignSetup) -> String {
    render_stacked(&locus_panels(s))
}

/// The +-5 % band around a step's final value, and its legend text.
fn settling_band(from_um: f64, step_um: f64) -> Band {
    let end = from_um + step_um;
    Band {
        y0: end - 0.05 * step_um.abs(),
        y1: end + 0.05 * step_um.abs(),
        label: "+-5 % of the step (t5 is the last exit)".into(),
    }
}

/// The stated convention of every step figure: a step of each arm's deflection, with the
/// opening change it makes (both arms move).
fn step_title(step_um: f64, what: &str) -> String {
    format!(
        "{step_um} um step of each arm's deflection (opening -{} um): {what}",
        2.0 * step_um
    )
}

/// 5 um per-arm steps on the full nonlinear simulated arm (Figs. 18, 20), with the reference.
fn steps(s: &DesignSetup) -> Result<Plot, String> {
    const STEP_UM: f64 = 5.0;
    let mut series = Vec::new();
    let mut reference = Vec::new();
    for (i, (name, mode)) in [
        ("open loop", Mode::OpenLoop),
        ("HAC/LAC", Mode::HacLac),
        ("RST", Mode::Rst),
    ]
    .into_iter()
    .enumerate()
    {
        let c = StepCase {
            step_um: STEP_UM,
            ..StepCase::new(mode)
        };
        let r = simulate_case(s, &c).map_err(|e| e.to_string())?;
        let t = |t: f64| (t - c.t_step_s) * 1e3;
        series.push(Series {
            name: name.into(),
            points: r
                .response
                .t_s
                .iter()
                .zip(&r.response.y)
                .step_by(4)
                .map(|(tt, y)| (t(*tt), *y))
                .collect(),
            color: Some(i),
            ..Series::default()
        });
        if reference.is_empty() {
            reference = r
                .response
                .t_s
                .iter()
                .zip(&r.reference_um)
                .step_by(4)
                .map(|(tt, y)| (t(*tt), *y))
                .collect();
        }
    }
    let from = reference.first().map_or(0.0, |p| p.1);
    series.insert(
        0,
        Series {
            name: "reference".into(),
            points: reference,
            color: Some(9),
            dashed: true,
            ..Series::default()
        },
    );
    Ok(Plot {
        title: step_title(STEP_UM, "the nonlinear plant (Figs. 18, 20)"),
        x_label: "t after the step (ms)".into(),
        y_label: "arm deflection (um)".into(),
        bands: vec![settling_band(from, STEP_UM)],
        series,
        ..Plot::default()
    })
}

/// 2.5 um per-arm steps with the feedforward beside feedback alone, nominal and perturbed
/// (issue #11; next to Figs. 18 and 20). A colour per case, solid for HAC/LAC and dashed for RST.
fn feedforward_steps(s: &DesignSetup) -> Result<Plot, String> {
    let mut series = Vec::new();
    let mut step = (0.0, 0.0);
    for mode in [Mode::HacLac, Mode::Rst] {
        for (k, (name, ff, gain, freq)) in [
            ("feedback only", false, 1.0, 1.0),
            ("feedforward", true, 1.0, 1.0),
            ("feedforward, gain +10 %", true, 1.1, 1.0),
            ("feedforward, modes -5 %", true, 1.0, 0.95),
        ]
        .into_iter()
        .enumerate()
        {
            let c = StepCase {
                gain_scale: gain,
                frequency_scale: freq,
                ..daemon_like_step(s, mode, ff)
            };
            step = (0.0, c.step_um);
            let r = simulate_case(s, &c).map_err(|e| e.to_string())?;
            if series.is_empty() {
                // The setpoint's rate-limited reference (the same for every case).
                series.push(Series {
                    name: "reference (rate-limited setpoint)".into(),
                    points: r
                        .response
                        .t_s
                        .iter()
                        .zip(&r.reference_um)
                        .step_by(2)
                        .map(|(t, y)| ((t - c.t_step_s) * 1e3, *y))
                        .filter(|(t, _)| *t >= -2.0 && *t <= 25.0)
                        .collect(),
                    color: Some(9),
                    dashed: true,
                    ..Series::default()
                });
            }
            series.push(Series {
                name: format!("{} {name}", mode.name()),
                points: r
                    .response
                    .t_s
                    .iter()
                    .zip(&r.response.y)
                    .step_by(2)
                    .map(|(t, y)| ((t - c.t_step_s) * 1e3, *y))
                    .filter(|(t, _)| *t >= -2.0 && *t <= 25.0)
                    .collect(),
                color: Some(k),
                dashed: mode == Mode::Rst,
                ..Series::default()
            });
        }
    }
    Ok(Plot {
        title: step_title(step.1, "feedforward vs feedback alone"),
        x_label: "t after the step (ms)".into(),
        y_label: "arm deflection (um)".into(),
        bands: vec![settling_band(step.0, step.1)],
        series,
        ..Plot::default()
    })
}

/// The stationary 0.5 Hz +-100 V loop and its quadrilateral (Fig. 12).
fn hysteresis(s: &DesignSetup) -> Plot {
    let (u, d, periods) = stationary_loop(ColemanParams::paper(s.coleman), 100.0, 4000, 1e-9, 2000);
    let q = fit_quadrilateral(&u, &d, 100.0, 0.5, periods);
    // Quadrilateral vertices from the fitted slopes: tips at +-stroke, zero crossings at +-(alphaE * A).
    let (a, st, r0) = (100.0, q.stroke_um, q.alpha_e_um_v * 100.0);
    let quad = vec![(-a, -st), (0.0, -r0), (a, st), (0.0, r0), (-a, -st)];
    Plot {
        title: format!(
            "Hysteresis and quadrilateral: alpha0 {:.4}, alphaE {:.4} um/V (Fig. 12)",
            q.alpha0_um_v, q.alpha_e_um_v
        ),
        x_label: "piezo voltage U (V)".into(),
        y_label: "arm deflection delta (um)".into(),
        log_x: false,
        series: vec![
            Series {
                name: "Coleman, stationary loop".into(),
                points: u.iter().copied().zip(d.iter().copied()).collect(),
                ..Series::default()
            },
            Series {
                name: "quadrilateral".into(),
                points: quad,
                dashed: true,
                ..Series::default()
            },
        ],
        ..Plot::default()
    }
}

pub fn write_all(s: &DesignSetup, dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let figures = [
        ("bode.svg", bode(s)),
        ("ppf_root_locus.svg", locus(s)),
        ("steps.svg", steps(s)?.render()),
        ("feedforward_steps.svg", feedforward_steps(s)?.render()),
        ("hysteresis.svg", hysteresis(s).render()),
    ];
    for (name, svg) in figures {
        let path = dir.join(name);
        std::fs::write(&path, svg).map_err(|e| format!("{}: {e}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
