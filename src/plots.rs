//! `microgrip-design plot --out DIR`: the paper's figures, computed from this code.

use crate::closed_loop::{StepCase, daemon_like_step, simulate_case, simulate_step};
use crate::design::{DesignSetup, hac_lac_loop};
use crate::hysteresis::{fit_quadrilateral, stationary_loop};
use crate::svg::{Plot, Series};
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

fn db(z: Complex) -> f64 {
    20.0 * z.norm().log10()
}

/// Bode magnitude and phase of G, G_d and the HAC/LAC loop (Figs. 9 and 17).
fn bode(s: &DesignSetup) -> [Plot; 2] {
    let ws = logspace(10.0, 6.0e4, 1500);
    let g = plant_tf(s.alpha0_um_v, &s.dynamics);
    let k = s.ppf.tf();
    let l = hac_lac_loop(s, s.alpha0_um_v);
    let gd = |w: f64| g.freq(w) / (Complex::new(1.0, 0.0) - k.freq(w) * g.freq(w));
    let curves: [Curve; 3] = [
        ("G = alpha D F", Box::new(|w| g.freq(w))),
        ("G_d = G / (1 - K G)", Box::new(gd)),
        ("L = H_L G_d", Box::new(l)),
    ];
    let mag = curves
        .iter()
        .map(|(n, f)| Series {
            name: n.to_string(),
            points: ws.iter().map(|&w| (w, db(f(w)))).collect(),
            markers: false,
        })
        .collect();
    let phase = curves
        .iter()
        .map(|(n, f)| {
            let mut prev = 0.0;
            let mut acc = 0.0;
            let pts = ws
                .iter()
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
                .collect();
            Series {
                name: n.to_string(),
                points: pts,
                markers: false,
            }
        })
        .collect();
    [
        Plot {
            title: "Bode magnitude (Figs. 9, 17)".into(),
            x_label: "w (rad/s)".into(),
            y_label: "|.| (dB, um/V)".into(),
            log_x: true,
            series: mag,
        },
        Plot {
            title: "Bode phase".into(),
            x_label: "w (rad/s)".into(),
            y_label: "phase (deg)".into(),
            log_x: true,
            series: phase,
        },
    ]
}

/// Closed-loop poles of the PPF loop for g from 0 to 3x the chosen gain (Figs. 14, 15).
pub fn locus(s: &DesignSetup) -> Plot {
    let plant = microgrip_control::models::plant_ss(s.alpha0_um_v, &s.dynamics);
    let mut unit = s.ppf;
    unit.gain = 1.0;
    let gains: Vec<f64> = (0..=600)
        .map(|i| 3.0 * s.ppf.gain * i as f64 / 600.0)
        .collect();
    let loc = root_locus(&plant, &unit.ss(), 1.0, &gains);
    let pts = loc
        .iter()
        .flat_map(|(_, p)| p.iter().filter(|z| z.im >= 0.0).map(|z| (z.re, z.im)))
        .collect();
    let chosen = root_locus(&plant, &unit.ss(), 1.0, &[s.ppf.gain]);
    let cp = chosen[0]
        .1
        .iter()
        .filter(|z| z.im >= 0.0)
        .map(|z| (z.re, z.im))
        .collect();
    Plot {
        title: format!(
            "PPF root locus, g = 0 .. {:.1} (Figs. 14, 15)",
            3.0 * s.ppf.gain
        ),
        x_label: "Re (1/s)".into(),
        y_label: "Im (rad/s)".into(),
        log_x: false,
        series: vec![
            Series {
                name: "closed-loop poles".into(),
                points: pts,
                markers: true,
            },
            Series {
                name: format!("g = {}", s.ppf.gain),
                points: cp,
                markers: true,
            },
        ],
    }
}

/// 5 um steps on the full nonlinear simulated arm (Figs. 18, 20).
fn steps(s: &DesignSetup) -> Result<Plot, String> {
    let mut series = Vec::new();
    for (name, mode) in [
        ("open loop", Mode::OpenLoop),
        ("HAC/LAC", Mode::HacLac),
        ("RST", Mode::Rst),
    ] {
        let r = simulate_step(s, mode, 5.0, 0.01, 0.08).map_err(|e| e.to_string())?;
        series.push(Series {
            name: name.into(),
            points: r
                .t_s
                .iter()
                .zip(&r.y)
                .step_by(4)
                .map(|(t, y)| (t * 1e3, *y))
                .collect(),
            markers: false,
        });
    }
    Ok(Plot {
        title: "5 um steps on the nonlinear plant (Figs. 18, 20)".into(),
        x_label: "t (ms)".into(),
        y_label: "measured deflection (um)".into(),
        log_x: false,
        series,
    })
}

/// 5 um opening steps with the feedforward beside feedback alone, nominal and perturbed
/// (issue #11; next to Figs. 18 and 20).
fn feedforward_steps(s: &DesignSetup) -> Result<Plot, String> {
    let mut series = Vec::new();
    for mode in [Mode::HacLac, Mode::Rst] {
        for (name, ff, gain, freq) in [
            ("feedback only", false, 1.0, 1.0),
            ("feedforward", true, 1.0, 1.0),
            ("feedforward, gain +10 %", true, 1.1, 1.0),
            ("feedforward, modes -5 %", true, 1.0, 0.95),
        ] {
            let c = StepCase {
                gain_scale: gain,
                frequency_scale: freq,
                ..daemon_like_step(s, mode, ff)
            };
            let r = simulate_case(s, &c).map_err(|e| e.to_string())?;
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
                markers: false,
            });
        }
    }
    Ok(Plot {
        title: "2.5 um per arm (5 um opening): feedforward vs feedback alone".into(),
        x_label: "t after the step (ms)".into(),
        y_label: "measured deflection (um)".into(),
        log_x: false,
        series,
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
        x_label: "U (V)".into(),
        y_label: "delta (um)".into(),
        log_x: false,
        series: vec![
            Series {
                name: "Coleman, stationary loop".into(),
                points: u.iter().copied().zip(d.iter().copied()).collect(),
                markers: false,
            },
            Series {
                name: "quadrilateral".into(),
                points: quad,
                markers: false,
            },
        ],
    }
}

pub fn write_all(s: &DesignSetup, dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let [mag, phase] = bode(s);
    let figures = [
        ("bode_magnitude.svg", mag),
        ("bode_phase.svg", phase),
        ("ppf_root_locus.svg", locus(s)),
        ("steps.svg", steps(s)?),
        ("feedforward_steps.svg", feedforward_steps(s)?),
        ("hysteresis.svg", hysteresis(s)),
    ];
    for (name, plot) in figures {
        let path = dir.join(name);
        std::fs::write(&path, plot.render()).map_err(|e| format!("{}: {e}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
