//! One arm's controller: the mode state machine (off, open loop, PPF, HAC/LAC, RST), output
//! limits, and bumpless transfer between modes. Stepped once per tick, allocation-free.

use crate::bezout::RstDesign;
use crate::error::{DesignError, require_positive};
use crate::models::{HacParams, PpfParams};
use crate::runtime::{Hac, OutputLimits, Ppf, Rst};

pub use microgrip_wire::Mode;

/// Everything needed to build an arm's controller.
#[derive(Clone, Debug)]
pub struct ArmControllerParams {
    pub tick_s: f64,
    /// Nominal static gain used by the feed-forward of the open-loop and PPF modes (um/V).
    pub alpha0_um_v: f64,
    pub ppf: PpfParams,
    pub hac: HacParams,
    pub rst: RstDesign,
    pub limits: OutputLimits,
    /// Time constant with which the bumpless offset of the modes without integral action
    /// (open loop, PPF) fades out (s).
    pub bumpless_fade_s: f64,
}

/// The command of one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmCommand {
    /// Piezo voltage to apply (V), after the voltage and slew limits.
    pub command_v: f64,
    /// +1 limited high, -1 limited low, 0 free.
    pub limited: f64,
}

#[derive(Clone, Debug)]
pub struct ArmController {
    mode: Mode,
    ppf: Ppf,
    hac: Hac,
    rst: Rst,
    limits: OutputLimits,
    open_loop_v_per_um: f64,
    ppf_ff_v_per_um: f64,
    bias_v: f64,
    bias_decay: f64,
    off_step_v: f64,
    last_v: f64,
    limited: f64,
}

impl ArmController {
    pub fn new(p: &ArmControllerParams) -> Result<Self, DesignError> {
        require_positive("tick_s", p.tick_s)?;
        require_positive("alpha0_um_v", p.alpha0_um_v)?;
        require_positive("bumpless_fade_s", p.bumpless_fade_s)?;
        let ppf = Ppf::new(&p.ppf, p.tick_s)?;
        let g_alpha = p.ppf.gain * p.alpha0_um_v;
        if g_alpha >= 1.0 {
            return Err(DesignError::InvalidParameter {
                name: "ppf.gain",
                value: p.ppf.gain,
                reason: "g * alpha0 must be < 1 (static stability of the positive feedback)",
            });
        }
        Ok(ArmController {
            mode: Mode::Off,
            ppf,
            hac: Hac::new(&p.hac, p.tick_s)?,
            rst: Rst::new(&p.rst, p.tick_s)?,
            limits: p.limits,
            open_loop_v_per_um: 1.0 / p.alpha0_um_v,
            // G_d(0) = alpha0 / (1 - g alpha0): feed-forward that puts y at r statically.
            ppf_ff_v_per_um: (1.0 - g_alpha) / p.alpha0_um_v,
            bias_v: 0.0,
            bias_decay: (-p.tick_s / p.bumpless_fade_s).exp(),
            off_step_v: p.limits.max_step_v,
            last_v: 0.0,
            limited: 0.0,
        })
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    pub fn last_command_v(&self) -> f64 {
        self.last_v
    }

    pub fn limits(&self) -> &OutputLimits {
        &self.limits
    }

    /// One tick: reference `r_um` (already shaped), measurement `y_um`.
    #[inline]
    pub fn step(&mut self, r_um: f64, y_um: f64) -> ArmCommand {
        self.bias_v *= self.bias_decay;
        let raw = match self.mode {
            Mode::Off => {
                let s = self.off_step_v;
                (0.0f64).clamp(self.last_v - s, self.last_v + s)
            }
            Mode::OpenLoop => r_um * self.open_loop_v_per_um + self.bias_v,
            Mode::Ppf => r_um * self.ppf_ff_v_per_um + self.ppf.step(y_um) + self.bias_v,
            Mode::HacLac => {
                let k = self.ppf.step(y_um);
                k + self.hac.step(r_um - y_um, self.limited)
            }
            Mode::Rst => self.rst.output(r_um, y_um),
        };
        let (u, limited) = self.limits.apply(raw, self.last_v);
        if self.mode == Mode::Rst && limited == 0.0 {
            self.rst.advance(r_um, y_um);
        }
        self.last_v = u;
        self.limited = limited;
        ArmCommand {
            command_v: u,
            limited,
        }
    }

    /// Switches mode without a jump of the command: the new controller starts from the
    /// current command `last_command_v()` at the current reference and measurement.
    pub fn switch_mode(&mut self, mode: Mode, r_um: f64, y_um: f64) {
        let u = self.last_v;
        match mode {
            Mode::Off => self.off_step_v = self.limits.max_step_v,
            Mode::OpenLoop => self.bias_v = u - r_um * self.open_loop_v_per_um,
            Mode::Ppf => {
                self.ppf.settle_at(y_um);
                self.bias_v = u - r_um * self.ppf_ff_v_per_um - self.ppf.dc_gain() * y_um;
            }
            Mode::HacLac => {
                self.ppf.settle_at(y_um);
                self.hac
                    .start_from(u - self.ppf.dc_gain() * y_um, r_um - y_um);
            }
            Mode::Rst => self.rst.start_from(y_um, u),
        }
        self.mode = mode;
    }

    /// Ramps the command linearly to 0 V over `ramp_ticks` ticks (at most at the slew limit),
    /// then holds 0 V (mode off). Already off (ramping or parked), it keeps the ramp that runs:
    /// restarting it from the remaining voltage at every stop would make it exponential.
    pub fn stop(&mut self, ramp_ticks: u64) {
        if self.mode == Mode::Off {
            return;
        }
        self.mode = Mode::Off;
        let per_tick = self.last_v.abs() / (ramp_ticks.max(1) as f64);
        self.off_step_v = per_tick.min(self.limits.max_step_v).max(1e-12);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bezout::design_rst;
    use crate::models::{PlantVariant, plant_tf};
    use crate::paper;

    pub(crate) fn params() -> ArmControllerParams {
        let g = plant_tf(paper::ALPHA0_UM_V, &PlantVariant::Modal.into());
        let rst = design_rst(&g.den, &g.num, paper::RST_TC_S, 1e3, 5000.0).unwrap();
        ArmControllerParams {
            tick_s: 1.0 / paper::SAMPLE_RATE_HZ,
            alpha0_um_v: paper::ALPHA0_UM_V,
            ppf: PpfParams::default(),
            hac: HacParams::default(),
            rst,
            limits: OutputLimits::new(-100.0, 100.0, 2e5, 1.0 / paper::SAMPLE_RATE_HZ).unwrap(),
            bumpless_fade_s: 0.02,
        }
    }

    #[test]
    fn mode_names_round_trip() {
        for m in Mode::ALL {
            assert_eq!(m.name().parse::<Mode>().unwrap(), m);
            assert_eq!(Mode::from_code(m as u8), Some(m));
        }
        assert!("hac".parse::<Mode>().is_err());
        assert_eq!(Mode::from_code(9), None);
    }

    #[test]
    fn off_ramps_to_zero_within_slew() {
        let mut c = ArmController::new(&params()).unwrap();
        c.switch_mode(Mode::OpenLoop, 0.0, 0.0);
        for _ in 0..1000 {
            c.step(3.0, 0.0);
        }
        let v0 = c.last_command_v();
        assert!((v0 - 3.0 / paper::ALPHA0_UM_V).abs() < 1e-6, "{v0}");
        c.stop(100);
        let mut prev = v0;
        for _ in 0..100 {
            let u = c.step(3.0, 0.0).command_v;
            assert!(u <= prev + 1e-12 && (prev - u) <= v0 / 100.0 + 1e-9);
            prev = u;
        }
        assert!(prev.abs() < 1e-9, "{prev}");
    }

    #[test]
    fn voltage_and_slew_limits_hold_in_every_mode() {
        for mode in Mode::ALL {
            let mut c = ArmController::new(&params()).unwrap();
            c.switch_mode(mode, 0.0, 0.0);
            let mut prev = 0.0;
            for k in 0..2000 {
                // Huge reference steps and a wild measurement.
                let r = if (k / 100) % 2 == 0 { 500.0 } else { -500.0 };
                let y = ((k * 7919) % 13) as f64 - 6.0;
                let u = c.step(r, y).command_v;
                assert!((-100.0..=100.0).contains(&u), "{mode}: {u}");
                assert!(
                    (u - prev).abs() <= c.limits().max_step_v + 1e-9,
                    "{mode}: slew"
                );
                prev = u;
            }
        }
    }
}
