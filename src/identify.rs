//! `microgrip-design identify`: the paper's identification procedure (section IV) run against
//! the simulated plant through the daemon's [`Backend`] interface, so the same code can be
//! pointed at a real card.

use crate::design::DesignSetup;
use crate::hysteresis::{Quadrilateral, fit_quadrilateral};
use microgrip_config::ValidConfig;
use microgrip_control::Complex;
use microgrip_control::analysis::Mode as PoleMode;
use microgrip_control::models::{d_tf, filter_tf};
use microgripd::backend::Backend;
use microgripd::backend::sim::SimBackend;
use std::f64::consts::PI;

/// Volts <-> um and V <-> DAQ volts for one arm, from the config's calibration.
#[derive(Clone, Copy, Debug)]
pub struct Calibration {
    pub sensor_v_per_um: f64,
    pub sensor_offset_v: f64,
    pub amplifier_gain: f64,
}

impl Calibration {
    pub fn of(c: &ValidConfig, arm: usize) -> Self {
        let a = if arm == 0 {
            &c.config.arms.left
        } else {
            &c.config.arms.right
        };
        Calibration {
            sensor_v_per_um: a.sensor_v_per_um,
            sensor_offset_v: a.sensor_offset_v,
            amplifier_gain: a.amplifier_gain,
        }
    }

    pub fn um(&self, v: f64) -> f64 {
        (v - self.sensor_offset_v) / self.sensor_v_per_um
    }
}

/// Drives the left arm with `u(t)` piezo volts for `ticks`, returning the measured um.
fn drive(
    b: &mut dyn Backend,
    cal: &Calibration,
    tick_s: f64,
    ticks: usize,
    u: impl Fn(f64) -> f64,
    mut sink: impl FnMut(f64, f64, f64),
) -> Result<(), String> {
    for k in 0..ticks {
        let t = k as f64 * tick_s;
        let y = cal.um(b.read().map_err(|e| e.to_string())?[0]);
        let uk = u(t);
        sink(t, uk, y);
        b.write([uk / cal.amplifier_gain, 0.0])
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// The 0.5 Hz +-100 V loop, repeated until the loop closes on itself (the mean deflection at
/// the two zero crossings changes by less than 1 nm over three periods), then fitted.
pub fn identify_hysteresis(
    b: &mut dyn Backend,
    cal: &Calibration,
    tick_s: f64,
    amplitude_v: f64,
    frequency_hz: f64,
) -> Result<Quadrilateral, String> {
    let per_period = (1.0 / (frequency_hz * tick_s)).round() as usize;
    let w = 2.0 * PI * frequency_hz;
    let mut last = f64::INFINITY;
    let mut calm = 0;
    for period in 1..=400 {
        let (mut us, mut ys) = (
            Vec::with_capacity(per_period),
            Vec::with_capacity(per_period),
        );
        drive(
            b,
            cal,
            tick_s,
            per_period,
            |t| amplitude_v * (w * t).sin(),
            |_, u, y| {
                us.push(u);
                ys.push(y);
            },
        )?;
        let q = fit_quadrilateral(&us, &ys, amplitude_v, frequency_hz, period);
        let marker = q.alpha_e_um_v * amplitude_v;
        calm = if (marker - last).abs() < 1e-3 {
            calm + 1
        } else {
            0
        };
        last = marker;
        if calm >= 3 {
            return Ok(q);
        }
    }
    Err("the hysteresis loop did not close within 400 periods".into())
}

/// One point of the swept sine: the fundamental of the response by correlation.
fn response_at(
    b: &mut dyn Backend,
    cal: &Calibration,
    tick_s: f64,
    w: f64,
    amp_v: f64,
) -> Result<Complex, String> {
    // Settle five time constants of the slowest mode (zeta ~ 2 %), then integrate whole periods.
    let settle = (0.16 / tick_s) as usize;
    let period_ticks = 2.0 * PI / w / tick_s;
    let periods = ((0.05 / tick_s) / period_ticks).ceil().max(4.0);
    let measure = (periods * period_ticks).round() as usize;
    drive(
        b,
        cal,
        tick_s,
        settle,
        |t| amp_v * (w * t).sin(),
        |_, _, _| {},
    )?;
    let t0 = settle as f64 * tick_s;
    let (mut re, mut im, mut mean) = (0.0, 0.0, 0.0);
    let mut ys = Vec::with_capacity(measure);
    drive(
        b,
        cal,
        tick_s,
        measure,
        |t| amp_v * (w * (t + t0)).sin(),
        |t, _, y| ys.push((t + t0, y)),
    )?;
    for (_, y) in &ys {
        mean += y / ys.len() as f64;
    }
    for (t, y) in &ys {
        re += (y - mean) * (w * t).sin();
        im += (y - mean) * (w * t).cos();
    }
    let n = ys.len() as f64;
    // Only the magnitude is used (peaks and bandwidths), so the tick's delay is not removed.
    Ok(Complex::new(2.0 * re / n, 2.0 * im / n) / amp_v)
}

/// Largest damping ratio the -3 dB method accepts as a structural mode.
pub const MAX_MODE_ZETA: f64 = 0.2;

/// Peaks of |D| and their -3 dB bandwidths: zeta = (w2 - w1) / (2 w_peak).
pub fn modes_from_response(ws: &[f64], mag: &[f64]) -> Vec<PoleMode> {
    let mut out = Vec::new();
    for i in 1..ws.len() - 1 {
        if mag[i] > mag[i - 1] && mag[i] >= mag[i + 1] {
            let half = mag[i] / 2f64.sqrt();
            let cross = |range: &mut dyn Iterator<Item = usize>| -> Option<f64> {
                let mut prev = i;
                for j in range {
                    if mag[j] < half {
                        let f = (mag[prev] - half) / (mag[prev] - mag[j]);
                        return Some(ws[prev] + f * (ws[j] - ws[prev]));
                    }
                    prev = j;
                }
                None
            };
            if let (Some(w1), Some(w2)) = (cross(&mut (0..i).rev()), cross(&mut (i + 1..ws.len())))
            {
                let zeta = (w2 - w1) / (2.0 * ws[i]);
                // Only lightly damped resonances are structural modes; a broad bump is noise
                // (where the F(s) compensation amplifies the sensor's quantization).
                if zeta < MAX_MODE_ZETA {
                    out.push(PoleMode {
                        wn_rad_s: ws[i] / (1.0 - 2.0 * zeta * zeta).sqrt(),
                        zeta,
                    });
                }
            }
        }
    }
    out
}

pub struct ModalIdentification {
    pub modes: Vec<PoleMode>,
    pub static_gain_um_v: f64,
}

/// Swept sine of small amplitude (hysteresis negligible), F(s) compensated (its components
/// are known), peaks and -3 dB bandwidths of |D|.
pub fn identify_modes(
    b: &mut dyn Backend,
    cal: &Calibration,
    tick_s: f64,
    amp_v: f64,
) -> Result<ModalIdentification, String> {
    let f = filter_tf();
    let dc =
        response_at(b, cal, tick_s, 2.0 * PI * 5.0, amp_v)?.norm() / f.freq(2.0 * PI * 5.0).norm();
    // 600 .. 10^4 rad/s holds both modes; above it F(s) attenuates the response into the noise.
    let mut ws: Vec<f64> = (0..120)
        .map(|i| 600.0 * (10_000.0f64 / 600.0).powf(i as f64 / 119.0))
        .collect();
    let coarse: Vec<f64> = ws
        .iter()
        .map(|&w| response_at(b, cal, tick_s, w, amp_v).map(|r| (r / f.freq(w)).norm()))
        .collect::<Result<_, _>>()?;
    // Refine around each coarse peak with a linear grid.
    let mut fine = Vec::new();
    for i in 1..ws.len() - 1 {
        if coarse[i] > coarse[i - 1] && coarse[i] >= coarse[i + 1] {
            let (lo, hi) = (ws[i - 1], ws[i + 1]);
            fine.extend((0..=60).map(|k| lo + (hi - lo) * k as f64 / 60.0));
        }
    }
    ws.extend(fine);
    ws.sort_by(|a, b| a.partial_cmp(b).unwrap());
    ws.dedup();
    let mag: Vec<f64> = ws
        .iter()
        .map(|&w| response_at(b, cal, tick_s, w, amp_v).map(|r| (r / f.freq(w)).norm() / dc))
        .collect::<Result<_, _>>()?;
    Ok(ModalIdentification {
        modes: modes_from_response(&ws, &mag),
        static_gain_um_v: dc,
    })
}

pub fn run(setup: &DesignSetup) -> Result<(), String> {
    let mut cfg = microgrip_config::Config::embedded_default();
    // The plant as the setup describes it, creep and noise as configured.
    for a in &mut cfg.plant.arms {
        a.variant = setup.variant;
        a.coleman = microgrip_plant_sim::coleman::ColemanParams::paper(setup.coleman);
    }
    let cal = Calibration::of(&cfg, 0);
    let mut backend = SimBackend::new(cfg.plant);
    println!(
        "identification against the simulated plant (backend {}), left arm",
        backend.name()
    );
    let q = identify_hysteresis(&mut backend, &cal, cfg.tick_s, 100.0, 0.5)?;
    println!(
        "hysteresis, 0.5 Hz +-100 V, stationary after {} periods:",
        q.periods
    );
    println!(
        "  alpha_M {:.4}  alpha_m {:.4}  alpha0 {:.4} [paper 0.0640]  alphaE {:.4} [paper 0.0122] um/V",
        q.alpha_max_um_v, q.alpha_min_um_v, q.alpha0_um_v, q.alpha_e_um_v
    );
    let mut backend = SimBackend::new(cfg.plant);
    let m = identify_modes(&mut backend, &cal, cfg.tick_s, 2.0)?;
    let configured = microgrip_control::analysis::oscillatory_modes(&d_tf(setup.variant).poles());
    println!(
        "swept sine, +-2 V, F(s) compensated: small-signal static gain {:.4} um/V",
        m.static_gain_um_v
    );
    println!(
        "  {:<8} {:>14} {:>14} {:>10} {:>10}",
        "mode", "wn fitted", "wn configured", "zeta fit", "zeta cfg"
    );
    for (i, fit) in m.modes.iter().enumerate() {
        let c = configured.get(i);
        println!(
            "  {:<8} {:>10.1} rad/s {:>8.1} rad/s {:>9.2} % {:>9.2} %",
            i + 1,
            fit.wn_rad_s,
            c.map(|c| c.wn_rad_s).unwrap_or(f64::NAN),
            fit.zeta * 100.0,
            c.map(|c| c.zeta * 100.0).unwrap_or(f64::NAN)
        );
    }
    Ok(())
}
