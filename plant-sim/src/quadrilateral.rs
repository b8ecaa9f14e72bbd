//! The paper's quadrilateral identification of the static hysteresis (section IV.C, Fig. 12):
//! the design tool reports it, identification fits it to measurements, and validation takes the
//! simulated plant's static-gain range from it.

use crate::coleman::{Coleman, ColemanParams};
use serde::Serialize;

/// Result of the quadrilateral fit of one stationary loop.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Quadrilateral {
    pub amplitude_v: f64,
    pub frequency_hz: f64,
    pub alpha_max_um_v: f64,
    pub alpha_min_um_v: f64,
    pub alpha0_um_v: f64,
    pub alpha_e_um_v: f64,
    /// Half the peak-to-peak deflection of the loop.
    pub stroke_um: f64,
    /// Periods simulated until the loop closed on itself.
    pub periods: usize,
}

/// The four vertices of the quadrilateral: the two loop tips (U = +-A) and the two
/// crossings of U = 0 (ascending and descending branches). The steep sides join a tip to the
/// far branch's zero crossing, the shallow ones to the near branch's: alpha_M and alpha_m
/// are their mean slopes, alpha0 = (alpha_M + alpha_m)/2, alphaE = (alpha_M - alpha_m)/2
/// (eqs 8-9).
pub fn fit_quadrilateral(
    u_v: &[f64],
    delta_um: &[f64],
    amplitude_v: f64,
    frequency_hz: f64,
    periods: usize,
) -> Quadrilateral {
    let n = u_v.len();
    let (mut i_max, mut i_min) = (0, 0);
    for i in 0..n {
        if u_v[i] > u_v[i_max] {
            i_max = i;
        }
        if u_v[i] < u_v[i_min] {
            i_min = i;
        }
    }
    // Zero crossings of U, interpolated, with the direction of U.
    let (mut asc0, mut desc0) = (f64::NAN, f64::NAN);
    for i in 0..n {
        let j = (i + 1) % n;
        let (u0, u1) = (u_v[i], u_v[j]);
        if (u0 <= 0.0 && u1 > 0.0) || (u0 >= 0.0 && u1 < 0.0) {
            let f = u0 / (u0 - u1);
            let d = delta_um[i] + f * (delta_um[j] - delta_um[i]);
            if u1 > u0 {
                asc0 = d;
            } else {
                desc0 = d;
            }
        }
    }
    let (u_hi, d_hi, u_lo, d_lo) = (u_v[i_max], delta_um[i_max], u_v[i_min], delta_um[i_min]);
    // Ascending branch: (u_lo, d_lo) -> (0, asc0) -> (u_hi, d_hi); descending: back via desc0.
    let s_lo_asc = (asc0 - d_lo) / -u_lo;
    let s_asc_hi = (d_hi - asc0) / u_hi;
    let s_hi_desc = (d_hi - desc0) / u_hi;
    let s_desc_lo = (desc0 - d_lo) / -u_lo;
    let steep = (s_asc_hi + s_desc_lo) / 2.0;
    let shallow = (s_lo_asc + s_hi_desc) / 2.0;
    let (alpha_max, alpha_min) = (steep.max(shallow), steep.min(shallow));
    Quadrilateral {
        amplitude_v,
        frequency_hz,
        alpha_max_um_v: alpha_max,
        alpha_min_um_v: alpha_min,
        alpha0_um_v: (alpha_max + alpha_min) / 2.0,
        alpha_e_um_v: (alpha_max - alpha_min) / 2.0,
        stroke_um: (d_hi - d_lo) / 2.0,
        periods,
    }
}

/// Runs the static hysteresis with a sine `amplitude * sin(2 pi f t)` until the loop closes on
/// itself (successive periods agree within `tol_um`), and returns the last period's samples.
pub fn stationary_loop(
    p: ColemanParams,
    amplitude_v: f64,
    samples_per_period: usize,
    tol_um: f64,
    max_periods: usize,
) -> (Vec<f64>, Vec<f64>, usize) {
    let mut c = Coleman::new(p);
    let u: Vec<f64> = (0..samples_per_period)
        .map(|k| {
            amplitude_v * (2.0 * core::f64::consts::PI * k as f64 / samples_per_period as f64).sin()
        })
        .collect();
    let mut prev: Vec<f64> = vec![f64::INFINITY; samples_per_period];
    for period in 1..=max_periods {
        let d: Vec<f64> = u.iter().map(|&uk| c.step(uk)).collect();
        let change = d
            .iter()
            .zip(&prev)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        if change < tol_um {
            return (u, d, period);
        }
        prev = d;
    }
    (u, prev, max_periods)
}

/// The paper's identification on the simulated static hysteresis: 0.5 Hz, +-100 V.
pub fn identify_static(p: ColemanParams, amplitude_v: f64, frequency_hz: f64) -> Quadrilateral {
    let (u, d, periods) = stationary_loop(p, amplitude_v, 4000, 1e-9, 2000);
    fit_quadrilateral(&u, &d, amplitude_v, frequency_hz, periods)
}

/// The simulated static gain range (um/V) of eq (6) on its major loop of `amplitude_v`:
/// the quadrilateral's (alpha_m, alpha_M).
pub fn static_gain_range_um_v(p: ColemanParams, amplitude_v: f64) -> (f64, f64) {
    let q = identify_static(p, amplitude_v, 0.5);
    (q.alpha_min_um_v, q.alpha_max_um_v)
}
