//! The per-tick sequence of one arm, written once: the setpoint's rate limiter (or the move's
//! trajectory, behind the controller), the controller's step with its limits, and what a
//! command does to them (a mode switch, a move, a stop). The daemon's tick runs two of these
//! between its I/O conversion and its supervision; the design tool, the validation, the
//! no-allocation test and the firmware run the same type.
//!
//! The exchange with the card is the caller's: [`ArmLoop::step`] takes this tick's measurement
//! and returns the command to write at the next exchange.

use crate::arm::{ArmCommand, ArmController, Mode};
use crate::controllers::RateLimiter;
use crate::error::{ParamError, require_positive};
use crate::mode_table::ModeTable;
use microgrip_wire::Shaping;
use serde::{Deserialize, Serialize};

/// The most missed periods the shaped reference path catches up after an overrun (3.2 ms at
/// 20 kHz; ~250 instructions a period per shaped arm). A longer stall leaves the feedforward
/// late by the rest, and the feedback corrects what that costs.
pub const MAX_CATCH_UP_TICKS: u64 = 64;

/// What an arm's loop is configured with beyond its controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArmLoopParams {
    pub tick_s: f64,
    /// The speed of a move that names none (um/s).
    pub max_speed_um_s: f64,
    /// The deflections a setpoint may take (um): a loop leaving mode off holds the measured
    /// deflection, clamped into them.
    pub min_deflection_um: f64,
    pub max_deflection_um: f64,
    /// Per mode: does a move with the default shaping go through the feedforward?
    pub shaped_by_default: ModeTable<bool>,
    /// The mode the loop starts in (at 0 um, 0 V).
    #[serde(with = "crate::serde_mode")]
    pub start_mode: Mode,
}

impl ArmLoopParams {
    /// A loop for tools that step the setpoint themselves (design, commissioning): no rate
    /// limit (a move's setpoint steps, and when shaped the trajectory alone smooths it), no
    /// stroke to clamp to, and the two integral modes shaped by default when `shaped`.
    pub fn unlimited(tick_s: f64, start_mode: Mode, shaped: bool) -> Self {
        ArmLoopParams {
            tick_s,
            max_speed_um_s: f64::INFINITY,
            min_deflection_um: f64::NEG_INFINITY,
            max_deflection_um: f64::INFINITY,
            shaped_by_default: ModeTable::from_fn(|m| shaped && m.has_integral_action()),
            start_mode,
        }
    }
}

/// What a command does to one arm's loop. Range checks are the caller's (the configuration's
/// stroke, the speed limit); the loop does what it is told, bumplessly.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ArmLoopCommand {
    /// Switches the mode bumplessly ([`ArmLoop::command`]); into off at the slew limit (a stop
    /// that ramps is [`ArmLoopCommand::Stop`]).
    SetMode(#[serde(with = "crate::serde_mode")] Mode),
    /// Moves the setpoint to `um` at `speed_um_s` (0: the configured speed), through the
    /// feedforward or not.
    MoveTo {
        um: f64,
        speed_um_s: f64,
        #[serde(with = "serde_shaping")]
        shaping: Shaping,
    },
    /// Ramps the command to 0 V over `ramp_ticks`, then mode off (a running ramp goes on).
    Stop { ramp_ticks: u64 },
    /// Drives the command to 0 V at the slew limit from now on (a stroke fault's reaction).
    StopAtSlewLimit,
}

/// One arm's loop: controller, setpoint and its shaping.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArmLoop {
    ctrl: ArmController,
    shaper: RateLimiter,
    setpoint_um: f64,
    /// The measurement of the last step (the caller holds the last good one when a sample is
    /// missing).
    last_y_um: f64,
    p: ArmLoopParams,
}

impl ArmLoop {
    /// The loop of `ctrl` (fresh, in mode off), started in `p.start_mode` at rest at 0 um.
    pub fn new(mut ctrl: ArmController, p: ArmLoopParams) -> Result<Self, ParamError> {
        require_positive("tick_s", p.tick_s)?;
        let (lo, hi) = (p.min_deflection_um, p.max_deflection_um);
        if lo.is_nan() || hi.is_nan() || lo > hi {
            return Err(ParamError {
                name: "min_deflection_um",
                value: p.min_deflection_um,
                reason: "must be at most max_deflection_um",
            });
        }
        let shaper = RateLimiter::new(0.0, p.max_speed_um_s, p.tick_s)?;
        ctrl.switch_mode(p.start_mode, 0.0, 0.0);
        ctrl.set_shaping(p.shaped_by_default[p.start_mode], 0.0, 0.0);
        Ok(ArmLoop {
            ctrl,
            shaper,
            setpoint_um: 0.0,
            last_y_um: 0.0,
            p,
        })
    }

    /// Applies a command now (before the next step). O(1), allocation-free.
    ///
    /// A mode switch is bumpless. From a mode without integral action (which may hold a static
    /// error) into one with it, the reference restarts from the measurement, so that the
    /// integrating controller starts from a steady state; between the two integral modes the
    /// motion under way goes on (`ArmController::switch_mode`). Out of mode off (after a stop,
    /// or a fault cleared) the arm holds where it is: the setpoint becomes the measured
    /// deflection. The setpoint from before the stop is stale (the sample may have moved, or
    /// been taken out), and going back to it unasked would move the arm by surprise.
    pub fn command(&mut self, c: ArmLoopCommand) {
        match c {
            ArmLoopCommand::SetMode(mode) => self.set_mode(mode),
            ArmLoopCommand::MoveTo {
                um,
                speed_um_s,
                shaping,
            } => self.move_to(um, speed_um_s, shaping),
            ArmLoopCommand::Stop { ramp_ticks } => self.ctrl.stop(ramp_ticks),
            ArmLoopCommand::StopAtSlewLimit => self.ctrl.stop_at_slew_limit(),
        }
    }

    fn set_mode(&mut self, mode: Mode) {
        let from = self.ctrl.mode();
        let y = self.last_y_um;
        let leaving_off = from == Mode::Off && mode != Mode::Off;
        if leaving_off {
            self.setpoint_um = y.clamp(self.p.min_deflection_um, self.p.max_deflection_um);
        }
        // The reference starts from the measurement too: into a mode without integral action
        // as well, whose command follows the reference at once.
        if leaving_off || (mode.has_integral_action() && !from.has_integral_action()) {
            self.shaper.reset_to(y);
        }
        let r = self.shaper.value();
        self.ctrl.switch_mode(mode, r, y);
        // A new mode starts with its configured shaping for the next motion.
        self.ctrl.set_shaping(self.p.shaped_by_default[mode], r, y);
        // A move under way goes on at the new mode's speed (a mode without integral action has
        // its own, `NoIntegralGuard`).
        let speed = self.planned_speed_um_s(self.setpoint_um - r, self.p.max_speed_um_s);
        self.shaper.set_rate(speed, self.p.tick_s);
    }

    fn move_to(&mut self, um: f64, speed_um_s: f64, shaping: Shaping) {
        let speed = if speed_um_s > 0.0 {
            speed_um_s
        } else {
            self.p.max_speed_um_s
        };
        let shaped = match shaping {
            Shaping::On => true,
            Shaping::Off => false,
            Shaping::Default => self.p.shaped_by_default[self.ctrl.mode()],
        };
        // Bumpless: the trajectory starts where the reference is now. Without a feedforward,
        // on is refused by the controller (the caller admits `On` only when there is one).
        let r = self.shaper.value();
        self.ctrl.set_shaping(shaped, r, self.last_y_um);
        // The feedforward's voltage so far goes to the feedback (it cannot pile up over many
        // moves).
        self.ctrl.rebase_feedforward();
        // A shaped move no faster than its feedforward can follow the slew limit.
        let speed = self.planned_speed_um_s(um - r, speed);
        self.shaper.set_rate(speed, self.p.tick_s);
        self.setpoint_um = um;
    }

    /// The speed of a move of `move_um` asked at `requested_um_s`: the controller's plan
    /// (`ArmController::move_speed_um_s`), except for an unlimited one
    /// ([`ArmLoopParams::unlimited`]), which steps.
    fn planned_speed_um_s(&self, move_um: f64, requested_um_s: f64) -> f64 {
        if requested_um_s.is_finite() {
            self.ctrl.move_speed_um_s(move_um, requested_um_s)
        } else {
            requested_um_s
        }
    }

    /// One tick: this tick's measurement in (um), the command to apply out.
    #[inline]
    pub fn step(&mut self, y_um: f64) -> ArmCommand {
        self.last_y_um = y_um;
        let r = self.shaper.step(self.setpoint_um);
        self.ctrl.step(r, y_um)
    }

    /// Periods the loop missed (`ticks` of them, after an overrun) while the plant's time went
    /// on: the shaped reference path (setpoint shaper, trajectory, feedforward) advances over
    /// them, at most [`MAX_CATCH_UP_TICKS`], so that it stays in time with the plant
    /// (`ArmController::advance_feedforward`). The feedback does not advance. Nothing when not
    /// shaped. O(min(ticks, cap)), allocation-free.
    pub fn skip(&mut self, ticks: u64) {
        if !self.ctrl.is_shaped() {
            return;
        }
        for _ in 0..ticks.min(MAX_CATCH_UP_TICKS) {
            let r = self.shaper.step(self.setpoint_um);
            self.ctrl.advance_feedforward(r);
        }
    }

    pub fn controller(&self) -> &ArmController {
        &self.ctrl
    }

    pub fn mode(&self) -> Mode {
        self.ctrl.mode()
    }

    pub fn setpoint_um(&self) -> f64 {
        self.setpoint_um
    }

    /// The rate-limited setpoint (where a new move starts from).
    pub fn shaped_setpoint_um(&self) -> f64 {
        self.shaper.value()
    }

    pub fn is_shaped(&self) -> bool {
        self.ctrl.is_shaped()
    }

    /// True once the command is at 0 V in mode off.
    pub fn is_parked(&self) -> bool {
        self.ctrl.mode() == Mode::Off && self.ctrl.last_command_v() == 0.0
    }

    pub fn params(&self) -> &ArmLoopParams {
        &self.p
    }
}

/// The vocabulary's `Shaping` by its wire code.
mod serde_shaping {
    use microgrip_wire::Shaping;
    use serde::{Deserialize, Deserializer, Serializer, de::Error};

    pub fn serialize<S: Serializer>(m: &Shaping, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u8(m.code())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Shaping, D::Error> {
        let c = u8::deserialize(d)?;
        Shaping::from_code(c).ok_or_else(|| D::Error::custom("unknown shaping code"))
    }
}
