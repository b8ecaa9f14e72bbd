//! One arm's controller: the mode state machine (off, open loop, PPF, HAC/LAC, RST), output
//! limits, and bumpless transfer between modes. Stepped once per tick, allocation-free.

use crate::bezout::RstDesign;
use crate::error::{DesignError, require_positive};
use crate::feedforward::{Feedforward, FeedforwardParams, InvertedPlant};
use crate::hysteresis::{Hysteresis, HysteresisParams};
use crate::models::{Dynamics, HacParams, PpfParams};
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
    /// The two-degree-of-freedom path (None: the modes track with their feedback alone).
    pub feedforward: Option<ArmFeedforwardParams>,
}

/// The feedforwards of HAC/LAC and RST (`feedforward.rs`), on the design model.
#[derive(Clone, Debug)]
pub struct ArmFeedforwardParams {
    pub hac_lac: FeedforwardParams,
    pub rst: FeedforwardParams,
    /// The controllers' design model of D(s) (the feedforwards invert it).
    pub dynamics: Dynamics,
    /// The hysteresis both compensate (None: the linear inverse alone).
    pub hysteresis: Option<HysteresisParams>,
}

/// The command of one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmCommand {
    /// Piezo voltage to apply (V), after the voltage and slew limits.
    pub command_v: f64,
    /// +1 limited high, -1 limited low, 0 free.
    pub limited: f64,
    /// The reference the feedback tracked (um): the input, or the planned trajectory when
    /// shaped.
    pub reference_um: f64,
    /// The feedforward part of the command before the limits (V; 0 when not shaped).
    pub feedforward_v: f64,
    /// True when the two-degree-of-freedom path shaped this tick.
    pub shaped: bool,
}

/// The two-degree-of-freedom path of one arm: a feedforward per mode that has one, the RST
/// acting on the error (T = R: the reference path is the feedforward's), and the hysteresis
/// branch of the applied command.
#[derive(Clone, Debug)]
struct TwoDof {
    /// Per mode, the reference filter and the inverse of the bare plant: the voltage the piezo
    /// needs to follow the trajectory, whatever the loop. Their damping floors differ: the PPF
    /// damps the modes an exact inverse excites when they are off the model, the RST does
    /// not (BENCHMARKS.md).
    hac_lac: Feedforward,
    rst: Feedforward,
    /// The PPF's own response to the trajectory (HAC/LAC): subtracted from the feedforward
    /// so that the positive feedback acts on the tracking error only, and the whole voltage
    /// the piezo needs comes through the hysteresis-compensated inverse.
    ppf_on_reference: Ppf,
    /// Its output when the trajectory started (only its change since counts).
    ppf_on_reference_start_v: f64,
    rst_on_error: Rst,
    /// The piezo's hysteresis, driven by the command applied: where on which branch it is.
    branch: Option<Hysteresis>,
}

/// The share of the slew limit a shaped move's feedforward may use.
pub const SHAPED_SLEW_FRACTION: f64 = 0.7;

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
    two_dof: Option<Box<TwoDof>>,
    shaping: bool,
    slew_v_per_s: f64,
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
        let two_dof = match &p.feedforward {
            None => None,
            Some(f) => {
                let error_design = RstDesign {
                    t: p.rst.r.clone(),
                    ..p.rst.clone()
                };
                let plant = InvertedPlant::bare(p.alpha0_um_v, &f.dynamics)?;
                Some(Box::new(TwoDof {
                    hac_lac: Feedforward::new(&f.hac_lac, &plant)?,
                    rst: Feedforward::new(&f.rst, &plant)?,
                    ppf_on_reference: Ppf::new(&p.ppf, p.tick_s)?,
                    ppf_on_reference_start_v: 0.0,
                    rst_on_error: Rst::new(&error_design, p.tick_s)?,
                    branch: match f.hysteresis {
                        Some(h) => {
                            h.validate()?;
                            Some(Hysteresis::new(h))
                        }
                        None => None,
                    },
                }))
            }
        };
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
            two_dof,
            shaping: false,
            slew_v_per_s: p.limits.max_step_v / p.tick_s,
        })
    }

    /// The speed (um/s) a move of `move_um` gets in the present mode: `requested_um_s`, or
    /// less when shaped, so that the feedforward's voltage moves at most
    /// [`SHAPED_SLEW_FRACTION`] of the slew limit (`Feedforward::speed_within_slew_um_s`):
    /// the rest is the feedback's.
    pub fn move_speed_um_s(&self, move_um: f64, requested_um_s: f64) -> f64 {
        let (Some(t), true) = (&self.two_dof, self.is_shaped()) else {
            return requested_um_s;
        };
        let f = if self.mode == Mode::HacLac {
            &t.hac_lac
        } else {
            &t.rst
        };
        f.speed_within_slew_um_s(
            move_um,
            requested_um_s,
            SHAPED_SLEW_FRACTION * self.slew_v_per_s,
        )
    }

    /// True when this controller has a feedforward path (`feedforward` was configured).
    pub fn has_feedforward(&self) -> bool {
        self.two_dof.is_some()
    }

    /// True when the present mode tracks through the feedforward path.
    pub fn is_shaped(&self) -> bool {
        self.shaping && matches!(self.mode, Mode::HacLac | Mode::Rst) && self.two_dof.is_some()
    }

    /// Turns the two-degree-of-freedom path on or off, bumplessly (the feedback takes over the
    /// present command, the trajectory starts at rest at `r_um`). Without a feedforward path,
    /// on is refused (false).
    pub fn set_shaping(&mut self, on: bool, r_um: f64, y_um: f64) -> bool {
        if on && self.two_dof.is_none() {
            return false;
        }
        if on != self.shaping {
            self.shaping = on;
            self.switch_mode(self.mode, r_um, y_um);
        }
        true
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    pub fn last_command_v(&self) -> f64 {
        self.last_v
    }

    /// The feedforward's hysteresis model, driven by the commands applied (None without a
    /// hysteresis-compensated feedforward).
    pub fn hysteresis_model(&self) -> Option<&Hysteresis> {
        self.two_dof.as_ref()?.branch.as_ref()
    }

    pub fn limits(&self) -> &OutputLimits {
        &self.limits
    }

    /// One tick: reference `r_um` (already rate-limited), measurement `y_um`.
    #[inline]
    pub fn step(&mut self, r_um: f64, y_um: f64) -> ArmCommand {
        let shaped = self.is_shaped();
        let out = if shaped {
            self.step_shaped(r_um, y_um)
        } else {
            self.step_feedback(r_um, y_um)
        };
        if let Some(t) = &mut self.two_dof
            && let Some(b) = &mut t.branch
        {
            // The branch the piezo is on, from the command applied, in every mode (so that it
            // is known when shaping starts). The model has the piezo's return-point memory:
            // the small loops that noise and ringing draw on the command close in both.
            b.step(out.command_v);
        }
        out
    }

    /// A period the loop missed (the tick did not run; the plant's time went on): the
    /// trajectory and the feedforward, which are open-loop in time, advance one tick with
    /// `r_um` (the setpoint's shaper advanced too), so that the inverse's voltage stays in
    /// phase with the plant it drives. Without it, the rest of the inverse's ringing (it
    /// cancels the plant's lightly damped antiresonance for tens of ms after a move) lands
    /// late on the plant and excites its first mode. The feedback does not advance: it
    /// answers the measurement when the loop runs again. Nothing when not shaped.
    #[inline]
    pub fn advance_feedforward(&mut self, r_um: f64) {
        if !self.is_shaped() {
            return;
        }
        let t = self.two_dof.as_mut().expect("is_shaped checked it");
        if self.mode == Mode::HacLac {
            let f = t.hac_lac.step(r_um, t.branch.as_ref());
            t.ppf_on_reference.step(f.reference_um);
        } else {
            t.rst.step(r_um, t.branch.as_ref());
        }
    }

    /// HAC/LAC or RST behind the feedforward: the feedback tracks the delayed trajectory and
    /// the feedforward voltage is added outside the loop.
    #[inline]
    fn step_shaped(&mut self, r_um: f64, y_um: f64) -> ArmCommand {
        let t = self.two_dof.as_mut().expect("is_shaped checked it");
        let (f, raw) = if self.mode == Mode::HacLac {
            let mut f = t.hac_lac.step(r_um, t.branch.as_ref());
            f.command_v -= t.ppf_on_reference.step(f.reference_um) - t.ppf_on_reference_start_v;
            let k = self.ppf.step(y_um);
            (
                f,
                k + self.hac.step(f.reference_um - y_um, self.limited) + f.command_v,
            )
        } else {
            let f = t.rst.step(r_um, t.branch.as_ref());
            (f, t.rst_on_error.output(f.reference_um, y_um) + f.command_v)
        };
        let (u, limited) = self.limits.apply(raw, self.last_v);
        if self.mode == Mode::Rst && limited == 0.0 {
            t.rst_on_error.advance(f.reference_um, y_um);
        }
        self.last_v = u;
        self.limited = limited;
        ArmCommand {
            command_v: u,
            limited,
            reference_um: f.reference_um,
            feedforward_v: f.command_v,
            shaped: true,
        }
    }

    #[inline]
    fn step_feedback(&mut self, r_um: f64, y_um: f64) -> ArmCommand {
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
            reference_um: r_um,
            feedforward_v: 0.0,
            shaped: false,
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
        if let Some(t) = &mut self.two_dof {
            // The trajectory starts at rest where the reference is; the feedback holds the
            // present command, the feedforward adds only what moves from here.
            t.hac_lac.start_at(r_um);
            t.rst.start_at(r_um);
            t.ppf_on_reference.settle_at(r_um);
            t.ppf_on_reference_start_v = t.ppf_on_reference.dc_gain() * r_um;
            t.rst_on_error.start_from(y_um, u);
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
    use crate::arm::ArmFeedforwardParams;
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
            feedforward: None,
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

    fn with_feedforward() -> ArmControllerParams {
        use crate::feedforward::{FeedforwardParams, Tracking};
        use crate::hysteresis::HysteresisParams;
        let tick_s = 1.0 / paper::SAMPLE_RATE_HZ;
        ArmControllerParams {
            feedforward: Some(ArmFeedforwardParams {
                hac_lac: FeedforwardParams {
                    tick_s,
                    t5_s: 2.5e-3,
                    delay_s: 1.5 * tick_s,
                    alpha0_um_v: paper::ALPHA0_UM_V,
                    min_zero_damping: 0.0,
                    min_mode_damping: 0.0,
                    tracking: Tracking::Inverse,
                },
                rst: FeedforwardParams {
                    tick_s,
                    t5_s: 2.5e-3,
                    delay_s: 1.5 * tick_s,
                    alpha0_um_v: paper::ALPHA0_UM_V,
                    min_zero_damping: 0.035,
                    min_mode_damping: 0.03,
                    tracking: Tracking::Inverse,
                },
                dynamics: PlantVariant::Modal.into(),
                hysteresis: Some(HysteresisParams {
                    a_um_v: paper::COLEMAN_A_UM_V,
                    b_um_v: paper::COLEMAN_B_UM_V,
                    alpha_per_v: paper::COLEMAN_ALPHA_PER_V / paper::AMPLIFIER_GAIN,
                }),
            }),
            ..params()
        }
    }

    /// The feedforward is outside the loop: at a constant reference, the controller's answer
    /// to whatever the measurement does is the same with and without it, in both modes that
    /// have one (so the loop's transfer functions and margins are those of the design).
    #[test]
    fn the_loop_answers_the_measurement_alike_with_and_without_the_feedforward() {
        for mode in [Mode::HacLac, Mode::Rst] {
            let mut plain = ArmController::new(&with_feedforward()).unwrap();
            let mut shaped = ArmController::new(&with_feedforward()).unwrap();
            for c in [&mut plain, &mut shaped] {
                c.switch_mode(mode, 1.0, 1.0);
            }
            assert!(shaped.set_shaping(true, 1.0, 1.0));
            let mut worst: f64 = 0.0;
            for k in 0..4000u64 {
                // A disturbance-like measurement: steps and a chirp around the reference.
                let t = k as f64 / paper::SAMPLE_RATE_HZ;
                let y = 1.0 + 0.3 * ((k / 500) % 2) as f64 + 0.05 * (2000.0 * t * t).sin();
                let (a, b) = (plain.step(1.0, y), shaped.step(1.0, y));
                assert!(b.shaped && !a.shaped);
                assert!(
                    b.feedforward_v.abs() < 1e-12,
                    "{mode}: no motion, no feedforward"
                );
                worst = worst.max((a.command_v - b.command_v).abs());
            }
            assert!(worst < 1e-9, "{mode}: the loop differs by {worst} V");
        }
    }

    #[test]
    fn shaping_needs_a_feedforward_and_switches_without_a_jump() {
        let mut c = ArmController::new(&params()).unwrap();
        assert!(!c.has_feedforward());
        assert!(!c.set_shaping(true, 0.0, 0.0), "no feedforward configured");
        let mut c = ArmController::new(&with_feedforward()).unwrap();
        c.switch_mode(Mode::HacLac, 0.0, 0.0);
        for _ in 0..2000 {
            c.step(2.0, 0.06 * c.last_command_v());
        }
        let before = c.last_command_v();
        assert!(c.set_shaping(true, 2.0, 0.06 * before));
        let after = c.step(2.0, 0.06 * before).command_v;
        assert!((after - before).abs() < 0.05, "{before} -> {after}");
        assert!(c.set_shaping(false, 2.0, 0.06 * after));
        let back = c.step(2.0, 0.06 * after).command_v;
        assert!((back - after).abs() < 0.05, "{after} -> {back}");
    }

    #[test]
    fn voltage_and_slew_limits_hold_in_every_mode() {
        for (mode, shaped) in Mode::ALL
            .into_iter()
            .map(|m| (m, false))
            .chain([(Mode::HacLac, true), (Mode::Rst, true)])
        {
            let mut c = ArmController::new(&with_feedforward()).unwrap();
            c.switch_mode(mode, 0.0, 0.0);
            c.set_shaping(shaped, 0.0, 0.0);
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
