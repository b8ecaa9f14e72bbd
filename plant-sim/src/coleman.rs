//! Coleman-Hodgdon hysteresis, eq (6): d delta/dt = alpha |dU/dt| (a U - delta) + b dU/dt,
//! integrated exactly in the U domain (the model is rate-independent).

use core::fmt;
use core::str::FromStr;
use microgrip_control::paper;

/// Which reading of eq (6)'s alpha to use (see `docs/paper-conventions.md`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ColemanReading {
    /// alpha is per amplifier-input volt (x50): 0.014/50 per piezo volt. Reproduces the
    /// paper's quadrilateral alpha0 and alphaE. The default.
    #[default]
    AmplifierInputVolts,
    /// alpha = 0.014 per piezo volt, as printed (loop reaches +-40.8 um, non-physical).
    AsPrinted,
}

impl ColemanReading {
    pub const NAMES: [&'static str; 2] = ["default", "as-printed"];

    pub fn name(self) -> &'static str {
        match self {
            ColemanReading::AmplifierInputVolts => "default",
            ColemanReading::AsPrinted => "as-printed",
        }
    }

    /// alpha of eq (6) per piezo volt.
    pub fn alpha_per_v(self) -> f64 {
        match self {
            ColemanReading::AmplifierInputVolts => {
                paper::COLEMAN_ALPHA_PER_V / paper::AMPLIFIER_GAIN
            }
            ColemanReading::AsPrinted => paper::COLEMAN_ALPHA_PER_V,
        }
    }
}

impl fmt::Display for ColemanReading {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ColemanReading {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "default" => Ok(ColemanReading::AmplifierInputVolts),
            "as-printed" => Ok(ColemanReading::AsPrinted),
            _ => Err(format!(
                "unknown Coleman reading {} (expected one of {:?})",
                microgrip_control::check::quote(s),
                ColemanReading::NAMES
            )),
        }
    }
}

/// Parameters of eq (6) in piezo volts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColemanParams {
    pub a_um_v: f64,
    pub b_um_v: f64,
    pub alpha_per_v: f64,
}

impl ColemanParams {
    pub fn paper(reading: ColemanReading) -> Self {
        ColemanParams {
            a_um_v: paper::COLEMAN_A_UM_V,
            b_um_v: paper::COLEMAN_B_UM_V,
            alpha_per_v: reading.alpha_per_v(),
        }
    }
}

/// The hysteresis state: last input and output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Coleman {
    p: ColemanParams,
    u_v: f64,
    delta_um: f64,
}

impl Coleman {
    pub fn new(p: ColemanParams) -> Self {
        Coleman {
            p,
            u_v: 0.0,
            delta_um: 0.0,
        }
    }

    pub fn output_um(&self) -> f64 {
        self.delta_um
    }

    pub fn input_v(&self) -> f64 {
        self.u_v
    }

    pub fn params(&self) -> &ColemanParams {
        &self.p
    }

    /// Moves the input to `u1` (any path that is monotone between the two values gives the
    /// same result). With sigma = sign(u1 - u0) and c = sigma (b - a) / alpha:
    /// delta1 = a u1 + c + (delta0 - a u0 - c) exp(-alpha |u1 - u0|).
    #[inline]
    pub fn step(&mut self, u1_v: f64) -> f64 {
        let du = u1_v - self.u_v;
        if du != 0.0 {
            let p = &self.p;
            let c = du.signum() * (p.b_um_v - p.a_um_v) / p.alpha_per_v;
            // Written as an increment with expm1: |c| is ~3300 um, and the plain form loses
            // ~1e-12 um per tick to cancellation.
            let w0 = self.delta_um - p.a_um_v * self.u_v - c;
            self.delta_um += p.a_um_v * du + w0 * (-p.alpha_per_v * du.abs()).exp_m1();
            self.u_v = u1_v;
        }
        self.delta_um
    }
}

/// The tips `(delta at +u_max, delta at -u_max)` of eq (6)'s stationary loop at `+-u_max_v`
/// (iterated until it closes on itself to 1e-12 um).
pub fn stationary_loop_tips(p: ColemanParams, u_max_v: f64) -> (f64, f64) {
    let mut c = Coleman::new(p);
    let steps = 400;
    let (mut top, mut bottom) = (f64::NAN, f64::NAN);
    for _ in 0..2000 {
        for k in 0..=steps {
            c.step(u_max_v * (-1.0 + 2.0 * k as f64 / steps as f64));
        }
        let t = c.output_um();
        for k in 0..=steps {
            c.step(u_max_v * (1.0 - 2.0 * k as f64 / steps as f64));
        }
        let b = c.output_um();
        if (t - top).abs() < 1e-12 && (b - bottom).abs() < 1e-12 {
            break;
        }
        (top, bottom) = (t, b);
    }
    (top, bottom)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fine explicit RK4 integration of eq (6) along a time path of U (independent reference).
    fn ode_reference(
        p: ColemanParams,
        d0: f64,
        u: impl Fn(f64) -> f64,
        du: impl Fn(f64) -> f64,
        t_end: f64,
        steps: usize,
    ) -> f64 {
        let f =
            |t: f64, d: f64| p.alpha_per_v * du(t).abs() * (p.a_um_v * u(t) - d) + p.b_um_v * du(t);
        let h = t_end / steps as f64;
        let mut d = d0;
        for k in 0..steps {
            let t = k as f64 * h;
            let k1 = f(t, d);
            let k2 = f(t + h / 2.0, d + h / 2.0 * k1);
            let k3 = f(t + h / 2.0, d + h / 2.0 * k2);
            let k4 = f(t + h, d + h * k3);
            d += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        d
    }

    #[test]
    fn exact_update_matches_fine_ode_integration() {
        for reading in [
            ColemanReading::AmplifierInputVolts,
            ColemanReading::AsPrinted,
        ] {
            let p = ColemanParams::paper(reading);
            let w = 2.0 * core::f64::consts::PI * 0.5;
            let u = |t: f64| 100.0 * (w * t).sin();
            let du = |t: f64| 100.0 * w * (w * t).cos();
            let t_end = 1.7; // ends mid-branch after two reversals
            let want = ode_reference(p, 0.0, u, du, t_end, 400_000);
            let mut c = Coleman::new(p);
            let n = 2000;
            for k in 1..=n {
                c.step(u(t_end * k as f64 / n as f64));
            }
            let got = c.output_um();
            assert!(
                (got - want).abs() < 1e-6 * want.abs().max(1.0),
                "{reading}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn over_many_cycles_the_exact_update_and_a_fine_ode_agree_and_minor_loops_ratchet() {
        // 20 large cycles (+-100 V, 0.5 Hz) by RK4 at 2.5 us and by the exact update at 1 ms:
        // the same delta. Then, from 80 V, 200 minor cycles between 80 and 90 V (20 Hz): the
        // same again, and they drive delta far past the major loop (+-6.4 um). The drift is
        // eq (6)'s own, not the integrator's: the plant uses `hysteresis::Hysteresis`.
        let p = ColemanParams::paper(ColemanReading::AmplifierInputVolts);
        let w = 2.0 * core::f64::consts::PI * 0.5;
        let t_big = 40.0 - 1e-9;
        let big = |t: f64| 100.0 * (w * t).sin();
        let dbig = |t: f64| 100.0 * w * (w * t).cos();
        let mut c = Coleman::new(p);
        for k in 1..=40_000 {
            c.step(big(t_big * k as f64 / 40_000.0));
        }
        let ode = ode_reference(p, 0.0, big, dbig, t_big, 16_000_000);
        assert!(
            (c.output_um() - ode).abs() < 1e-5,
            "20 cycles: {} vs {ode}",
            c.output_um()
        );
        let w2 = 2.0 * core::f64::consts::PI * 20.0;
        let minor = |t: f64| 85.0 - 5.0 * (w2 * t).cos();
        let dminor = |t: f64| 5.0 * w2 * (w2 * t).sin();
        let mut m = Coleman::new(p);
        m.step(80.0);
        let d0 = m.output_um();
        for k in 1..=200_000 {
            m.step(minor(10.0 * k as f64 / 200_000.0));
        }
        let ode = ode_reference(p, d0, minor, dminor, 10.0, 4_000_000);
        assert!(
            (m.output_um() - ode).abs() < 1e-5 * ode.abs(),
            "minor: {} vs {ode}",
            m.output_um()
        );
        assert!(
            m.output_um() > 3.0 * 6.4,
            "minor cycles ratchet: {}",
            m.output_um()
        );
    }

    #[test]
    fn update_is_exact_for_any_subdivision_of_a_monotone_path() {
        let p = ColemanParams::paper(ColemanReading::AmplifierInputVolts);
        let mut one = Coleman::new(p);
        one.step(80.0);
        let mut many = Coleman::new(p);
        for k in 1..=1000 {
            many.step(80.0 * k as f64 / 1000.0);
        }
        assert!((one.output_um() - many.output_um()).abs() < 1e-11);
    }
}
