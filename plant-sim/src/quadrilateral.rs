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
/// (eqs 8-9). Each vertex is one sample (a tip) or two interpolated (a crossing): exact on a
/// noiseless loop.
pub fn fit_quadrilateral(
    u_v: &[f64],
    delta_um: &[f64],
    amplitude_v: f64,
    frequency_hz: f64,
    periods: usize,
) -> Quadrilateral {
    from_vertices(
        vertices(u_v, delta_um, 0),
        amplitude_v,
        frequency_hz,
        periods,
    )
}

/// [`fit_quadrilateral`] on a measured loop: each vertex from the `half_window` samples on
/// either side of it, so that the sensor's noise averages out. A tip is the mean deflection
/// there (the input turns within a few 1e-4 of the amplitude over a window of a 400th of the
/// period); a crossing is a straight line fitted to deflection against voltage there,
/// evaluated at 0 V. With single samples (0.002 um rms noise), the loop's width moved by
/// several nm from one period to the next, and whether it "closed" within 3 nm was chance.
pub fn fit_quadrilateral_averaged(
    u_v: &[f64],
    delta_um: &[f64],
    amplitude_v: f64,
    frequency_hz: f64,
    periods: usize,
    half_window: usize,
) -> Quadrilateral {
    from_vertices(
        vertices(u_v, delta_um, half_window),
        amplitude_v,
        frequency_hz,
        periods,
    )
}

/// (U, deflection) at the upper and lower tips, and the deflections where the ascending and
/// the descending branch cross U = 0.
struct Vertices {
    hi: (f64, f64),
    lo: (f64, f64),
    asc0: f64,
    desc0: f64,
}

fn vertices(u_v: &[f64], delta_um: &[f64], half_window: usize) -> Vertices {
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
    // The samples within `half_window` of index i (cyclic: one period).
    let around = |i: usize| {
        let h = half_window.min(n.saturating_sub(1) / 2);
        (0..=2 * h).map(move |k| (i + n + k - h) % n)
    };
    let tip = |i: usize| {
        let (mut su, mut sd, mut m) = (0.0, 0.0, 0.0);
        for j in around(i) {
            su += u_v[j];
            sd += delta_um[j];
            m += 1.0;
        }
        (su / m, sd / m)
    };
    // Zero crossings of U, with the direction of U.
    let (mut asc0, mut desc0) = (f64::NAN, f64::NAN);
    for i in 0..n {
        let j = (i + 1) % n;
        let (u0, u1) = (u_v[i], u_v[j]);
        if (u0 <= 0.0 && u1 > 0.0) || (u0 >= 0.0 && u1 < 0.0) {
            let d = if half_window == 0 {
                let f = u0 / (u0 - u1);
                delta_um[i] + f * (delta_um[j] - delta_um[i])
            } else {
                // Least squares of d = a + b u over the window: a is d at 0 V.
                let (mut m, mut su, mut sd, mut suu, mut sud) = (0.0, 0.0, 0.0, 0.0, 0.0);
                for k in around(i) {
                    let (u, d) = (u_v[k], delta_um[k]);
                    m += 1.0;
                    su += u;
                    sd += d;
                    suu += u * u;
                    sud += u * d;
                }
                let det = m * suu - su * su;
                if det.abs() > f64::MIN_POSITIVE {
                    (sd * suu - su * sud) / det
                } else {
                    sd / m
                }
            };
            if u1 > u0 {
                asc0 = d;
            } else {
                desc0 = d;
            }
        }
    }
    Vertices {
        hi: tip(i_max),
        lo: tip(i_min),
        asc0,
        desc0,
    }
}

fn from_vertices(
    v: Vertices,
    amplitude_v: f64,
    frequency_hz: f64,
    periods: usize,
) -> Quadrilateral {
    let Vertices {
        hi: (u_hi, d_hi),
        lo: (u_lo, d_lo),
        asc0,
        desc0,
    } = v;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::noise::SplitMix64;

    /// The paper's loop at the identification's rate (20 kHz, 0.5 Hz: 40 000 samples).
    fn loop_40k() -> (Vec<f64>, Vec<f64>) {
        let (u, d, _) = stationary_loop(
            ColemanParams::paper(crate::coleman::ColemanReading::default()),
            30.0,
            40_000,
            1e-9,
            2000,
        );
        (u, d)
    }

    #[test]
    fn the_averaged_fit_agrees_with_the_exact_one_on_a_noiseless_loop() {
        let (u, d) = loop_40k();
        let exact = fit_quadrilateral(&u, &d, 30.0, 0.5, 1);
        let averaged = fit_quadrilateral_averaged(&u, &d, 30.0, 0.5, 1, 100);
        for (a, b) in [
            (exact.alpha0_um_v, averaged.alpha0_um_v),
            (exact.alpha_e_um_v, averaged.alpha_e_um_v),
        ] {
            assert!((a / b - 1.0).abs() < 1e-3, "{exact:?} against {averaged:?}");
        }
    }

    /// The loop's width (alphaE x A) that identification watches for closure: with the
    /// sensor's 2 nm rms noise on each sample it scatters by more than the 3 nm closure test
    /// from one sample per vertex, and by a fraction of it from the averaged vertices.
    #[test]
    fn averaged_vertices_hold_the_loop_width_still_under_sensor_noise() {
        let (u, d) = loop_40k();
        let mut rng = SplitMix64::new(7);
        let (mut single, mut averaged) = (Vec::new(), Vec::new());
        for _ in 0..30 {
            let noisy: Vec<f64> = d.iter().map(|x| x + 0.002 * rng.gaussian()).collect();
            single.push(fit_quadrilateral(&u, &noisy, 30.0, 0.5, 1).alpha_e_um_v * 30.0);
            averaged.push(
                fit_quadrilateral_averaged(&u, &noisy, 30.0, 0.5, 1, 100).alpha_e_um_v * 30.0,
            );
        }
        let spread = |w: &[f64]| {
            w.iter().cloned().fold(f64::MIN, f64::max) - w.iter().cloned().fold(f64::MAX, f64::min)
        };
        assert!(
            spread(&single) > 3e-3,
            "single samples: {:.2} nm",
            spread(&single) * 1e3
        );
        assert!(
            spread(&averaged) < 1e-3,
            "averaged: {:.2} nm",
            spread(&averaged) * 1e3
        );
    }
}
