//! One arm's controller: the mode state machine (off, open loop, PPF, HAC/LAC, RST), output
//! limits, and bumpless transfer between modes. Stepped once per tick, allocation-free.
//! `microgrip-control`'s `arm` designs its parts ([`ArmControllerParts`]).

use crate::controllers::{Hac, OutputLimits, Ppf, Rst};
use crate::error::{ParamError, require_positive};
use crate::feedforward::{Feedforward, FeedforwardOut, FeedforwardState};
use crate::hysteresis::{Hysteresis, HysteresisParams};
use crate::mode_table::ModeTable;
use serde::{Deserialize, Serialize};

pub use microgrip_wire::Mode;

/// The envelope of the modes without integral action (open loop, PPF). Their deflection is
/// the branch's static gain times the voltage (times the PPF's positive-feedback
/// amplification `1 / (1 - g alpha)`), and their steps ring with the plant's modes; nothing
/// measures the position error and takes it back. So their command stays inside a voltage
/// window at whose edges the steepest branch reaches the stroke's edges, and their reference
/// moves no faster than a speed whose ringing stays inside the stroke's margin
/// (`microgrip-config` derives both from the design model and the stroke).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoIntegralGuard {
    pub min_v: f64,
    pub max_v: f64,
    pub max_speed_um_s: f64,
}

impl NoIntegralGuard {
    /// No guard beyond the output limits (for tools that drive a bare controller).
    pub fn unguarded(limits: &OutputLimits) -> Self {
        NoIntegralGuard {
            min_v: limits.min_v,
            max_v: limits.max_v,
            max_speed_um_s: f64::INFINITY,
        }
    }

    /// Clamps `u` into the window, moving toward it from `prev` by at most `max_step_v` (a
    /// command outside it, as a bumpless switch from HAC/LAC can leave, comes back at the
    /// slew limit). The flag is true when the window acted.
    #[inline(always)]
    pub fn apply(&self, u: f64, prev: f64, max_step_v: f64) -> (f64, bool) {
        let hi = self.max_v.max(prev - max_step_v);
        let lo = self.min_v.min(prev + max_step_v);
        if u > hi {
            (hi, true)
        } else if u < lo {
            (lo, true)
        } else {
            (u, false)
        }
    }
}

/// The designed parts of an arm's controller (`microgrip-control`'s `arm` computes them).
#[derive(Clone, Debug)]
pub struct ArmControllerParts {
    pub tick_s: f64,
    pub ppf: Ppf,
    pub hac: Hac,
    pub rst: Rst,
    pub limits: OutputLimits,
    pub guard: NoIntegralGuard,
    /// The feed-forward of open loop, `1 / alpha0` (V/um).
    pub open_loop_v_per_um: f64,
    /// The feed-forward of PPF, `(1 - g alpha0) / alpha0` (V/um): `G_d(0) = alpha0 / (1 - g
    /// alpha0)` puts y at r statically.
    pub ppf_ff_v_per_um: f64,
    /// The bumpless offset's decay per tick, `exp(-tick / fade)`.
    pub bias_decay: f64,
    pub two_dof: Option<TwoDofParts>,
}

/// The designed parts of the two-degree-of-freedom path.
#[derive(Clone, Debug)]
pub struct TwoDofParts {
    /// Per mode, its feedforward (`None`: the mode is not shaped). At least one.
    pub feedforwards: ModeTable<Option<Feedforward>>,
    /// The PPF again (its response to the trajectory is taken off, HAC/LAC).
    pub ppf_on_reference: Ppf,
    /// The RST with `T = R` (it acts on the error; the reference path is the feedforward's).
    pub rst_on_error: Rst,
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
    /// True when the envelope of a mode without integral action held the command
    /// ([`NoIntegralGuard`]): the command is clamped with a reason, not saturated.
    pub at_envelope: bool,
}

/// The two-degree-of-freedom path of one arm: a feedforward per mode that has one, the RST
/// acting on the error (T = R: the reference path is the feedforward's), and the hysteresis
/// branch of the applied command.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct TwoDof {
    /// Per mode, the reference filter and the inverse of the bare plant: the voltage the piezo
    /// needs to follow the trajectory, whatever the loop. Their damping floors differ: the PPF
    /// damps the modes an exact inverse excites when they are off the model, the RST does
    /// not (BENCHMARKS.md). A mode without one is not shaped. Coefficients only: the move in
    /// progress is `state`, run by the active mode's.
    feedforwards: ModeTable<Option<Feedforward>>,
    /// The state of the move in progress, on the active feedforward (one move at a time: a
    /// hand-over starts the next mode's at rest where the trajectory arrived).
    state: FeedforwardState,
    /// The PPF's own response to the trajectory (HAC/LAC): subtracted from the feedforward
    /// so that the positive feedback acts on the tracking error only, and the whole voltage
    /// the piezo needs comes through the hysteresis-compensated inverse.
    ppf_on_reference: Ppf,
    /// Its output when the trajectory started (only its change since counts), and its last.
    ppf_on_reference_start_v: f64,
    ppf_on_reference_last_v: f64,
    rst_on_error: Rst,
    /// The piezo's hysteresis, driven by the command applied: where on which branch it is.
    branch: Option<Hysteresis>,
    /// Whose feedforward the move runs on (HAC/LAC's or the RST's): the mode's when the
    /// trajectory starts; a switch between the two modes keeps it (`continue_in`). Always a
    /// mode with a feedforward.
    #[serde(with = "crate::serde_mode")]
    active: Mode,
    /// The reference the feedback tracked and the feedforward voltage, at the last step.
    last_reference_um: f64,
    last_feedforward_v: f64,
}

impl TwoDof {
    /// True when `mode` has a feedforward.
    #[inline]
    fn shapes(&self, mode: Mode) -> bool {
        self.feedforwards[mode].is_some()
    }

    /// The active feedforward's coefficients.
    #[inline]
    fn feedforward(&self) -> &Feedforward {
        self.feedforwards[self.active]
            .as_ref()
            .expect("the active mode has a feedforward")
    }

    /// One step of the active feedforward, on the branch the piezo is on.
    #[inline]
    fn step_feedforward(&mut self, r_um: f64) -> FeedforwardOut {
        let f = self.feedforwards[self.active]
            .as_ref()
            .expect("the active mode has a feedforward");
        f.step(&mut self.state, r_um, self.branch.as_ref())
    }

    /// Starts the move's state at rest at `r_um` on the active feedforward.
    fn start_at(&mut self, r_um: f64) {
        self.state = self.feedforward().at_rest(r_um);
    }

    /// The PPF's response to the trajectory is removed from here on (HAC/LAC): it starts
    /// in steady state at `reference_um`, contributing nothing yet.
    fn restart_ppf_on_reference(&mut self, reference_um: f64) {
        self.ppf_on_reference.settle_at(reference_um);
        self.ppf_on_reference_start_v = self.ppf_on_reference.dc_gain() * reference_um;
        self.ppf_on_reference_last_v = self.ppf_on_reference_start_v;
    }
}

/// The share of the slew limit a shaped move's feedforward may use.
pub const SHAPED_SLEW_FRACTION: f64 = 0.7;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArmController {
    #[serde(with = "crate::serde_mode")]
    mode: Mode,
    ppf: Ppf,
    hac: Hac,
    rst: Rst,
    limits: OutputLimits,
    guard: NoIntegralGuard,
    open_loop_v_per_um: f64,
    ppf_ff_v_per_um: f64,
    bias_v: f64,
    bias_decay: f64,
    off_step_v: f64,
    last_v: f64,
    limited: f64,
    two_dof: Option<TwoDof>,
    shaping: bool,
    slew_v_per_s: f64,
}

impl ArmController {
    /// The controller of `p`, in mode off at 0 V.
    pub fn from_parts(p: ArmControllerParts) -> Result<Self, ParamError> {
        require_positive("tick_s", p.tick_s)?;
        let two_dof = match p.two_dof {
            None => None,
            Some(t) => Some(TwoDof {
                active: t.feedforwards.modes().next().ok_or(ParamError {
                    name: "feedforwards",
                    value: 0.0,
                    reason: "a two-degree-of-freedom path needs a mode with a feedforward",
                })?,
                feedforwards: t.feedforwards,
                state: FeedforwardState::ZERO,
                ppf_on_reference: t.ppf_on_reference,
                ppf_on_reference_start_v: 0.0,
                ppf_on_reference_last_v: 0.0,
                rst_on_error: t.rst_on_error,
                branch: match t.hysteresis {
                    Some(h) => {
                        h.validate()?;
                        Some(Hysteresis::new(h))
                    }
                    None => None,
                },
                last_reference_um: 0.0,
                last_feedforward_v: 0.0,
            }),
        };
        Ok(ArmController {
            mode: Mode::Off,
            ppf: p.ppf,
            hac: p.hac,
            rst: p.rst,
            limits: p.limits,
            guard: p.guard,
            open_loop_v_per_um: p.open_loop_v_per_um,
            ppf_ff_v_per_um: p.ppf_ff_v_per_um,
            bias_v: 0.0,
            bias_decay: p.bias_decay,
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
    /// In a mode without integral action, at most the guard's speed ([`NoIntegralGuard`]).
    pub fn move_speed_um_s(&self, move_um: f64, requested_um_s: f64) -> f64 {
        if matches!(self.mode, Mode::OpenLoop | Mode::Ppf) {
            return requested_um_s.min(self.guard.max_speed_um_s);
        }
        let (Some(t), true) = (&self.two_dof, self.is_shaped()) else {
            return requested_um_s;
        };
        t.feedforward().speed_within_slew_um_s(
            move_um,
            requested_um_s,
            SHAPED_SLEW_FRACTION * self.slew_v_per_s,
        )
    }

    /// Whose feedforward a shaped move runs on now: the mode's own, or after a switch mid-move
    /// the one the move started with, until it is over (None without a feedforward path).
    pub fn feedforward_mode(&self) -> Option<Mode> {
        self.two_dof.as_ref().map(|t| t.active)
    }

    /// True when this controller has a feedforward path (`feedforward` was configured).
    pub fn has_feedforward(&self) -> bool {
        self.two_dof.is_some()
    }

    /// True when the present mode tracks through the feedforward path.
    pub fn is_shaped(&self) -> bool {
        self.is_shaped_in(self.mode)
    }

    /// True when `mode` would track through the feedforward path (shaping on, and `mode` has
    /// a feedforward in the table).
    #[inline]
    fn is_shaped_in(&self, mode: Mode) -> bool {
        self.shaping && self.two_dof.as_ref().is_some_and(|t| t.shapes(mode))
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
            self.restart(self.mode, r_um, y_um);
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
        let f = t.step_feedforward(r_um);
        if self.mode == Mode::HacLac {
            t.ppf_on_reference_last_v = t.ppf_on_reference.step(f.reference_um);
        }
    }

    /// Hands the feedforward's voltage to the feedback's integral action, bumplessly (the
    /// command does not change, now or later): a new motion starts with the feedforward at
    /// 0 V. The hysteresis inverse adds up increments divided by the slope of the branch the
    /// applied command is on; around a cycle of moves they need not sum to zero, and the
    /// integral took up the difference: 5,100 alternations moved 70 V from one to the other
    /// (issue #21). Handed over at every move, the feedforward holds one move's voltage at
    /// most. The trajectory and the inverse's ringing go on untouched. Nothing when not
    /// shaped.
    pub fn rebase_feedforward(&mut self) {
        if !self.is_shaped() {
            return;
        }
        let t = self.two_dof.as_mut().expect("is_shaped checked it");
        let v = t.state.take_voltage();
        if self.mode == Mode::HacLac {
            let ppf_v = t.ppf_on_reference_last_v - t.ppf_on_reference_start_v;
            t.ppf_on_reference_start_v = t.ppf_on_reference_last_v;
            self.hac.shift_output(v - ppf_v);
        } else {
            t.rst_on_error.shift_output(v);
        }
        t.last_feedforward_v = 0.0;
    }

    /// After a switch between HAC/LAC and RST, the move goes on with the feedforward it
    /// started with; once it is over (the feedforward quiet), the mode's own takes over: the
    /// feedback takes the voltage (as at a new move), and the new feedforward starts at rest
    /// where the trajectory arrived. Bumpless; nothing when the active one is the mode's.
    fn hand_over_feedforward(&mut self) {
        self.rebase_feedforward();
        let mode = self.mode;
        if let Some(t) = &mut self.two_dof {
            if t.active == mode || !t.shapes(mode) {
                return;
            }
            t.active = mode;
            let at = t.last_reference_um;
            t.start_at(at);
            if mode == Mode::HacLac {
                t.restart_ppf_on_reference(at);
            }
        }
    }

    /// HAC/LAC or RST behind the feedforward: the feedback tracks the delayed trajectory and
    /// the feedforward voltage is added outside the loop.
    #[inline]
    fn step_shaped(&mut self, r_um: f64, y_um: f64) -> ArmCommand {
        if self
            .two_dof
            .as_ref()
            .is_some_and(|t| t.active != self.mode && t.state.is_quiet())
        {
            self.hand_over_feedforward();
        }
        let t = self.two_dof.as_mut().expect("is_shaped checked it");
        let mut f = t.step_feedforward(r_um);
        let raw = if self.mode == Mode::HacLac {
            t.ppf_on_reference_last_v = t.ppf_on_reference.step(f.reference_um);
            f.command_v -= t.ppf_on_reference_last_v - t.ppf_on_reference_start_v;
            let k = self.ppf.step(y_um);
            k + self.hac.step(f.reference_um - y_um, self.limited) + f.command_v
        } else {
            t.rst_on_error.output(f.reference_um, y_um) + f.command_v
        };
        t.last_reference_um = f.reference_um;
        t.last_feedforward_v = f.command_v;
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
            at_envelope: false,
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
        // The envelope first: a command it holds is not one the limits cut (the saturation
        // monitor counts only those).
        let (raw, at_envelope) = match self.mode {
            Mode::OpenLoop | Mode::Ppf => {
                self.guard.apply(raw, self.last_v, self.limits.max_step_v)
            }
            _ => (raw, false),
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
            at_envelope,
        }
    }

    /// Switches mode without a jump of the command: the new controller starts from the
    /// current command `last_command_v()` at the current reference and measurement. Between
    /// the two modes with integral action the motion goes on (`continue_in`) when both track
    /// alike (both through their feedforward, or both by feedback alone); any other switch
    /// restarts the reference path at `r_um` (`restart`): a move cannot go on across a change
    /// of reference path.
    pub fn switch_mode(&mut self, mode: Mode, r_um: f64, y_um: f64) {
        if self.mode.has_integral_action()
            && mode.has_integral_action()
            && self.is_shaped() == self.is_shaped_in(mode)
        {
            self.continue_in(mode, r_um, y_um);
        } else {
            self.restart(mode, r_um, y_um);
        }
    }

    /// A switch between HAC/LAC and RST, mid-move or not: the reference path (the
    /// rate-limited reference `r_um`, or the trajectory and the move's feedforward) goes on
    /// untouched, and only the feedback changes, taking over the present command at the
    /// present tracking error. Restarting the reference at the measurement, as a switch from
    /// a mode without integral action must, leaves a moving arm's momentum to nobody: a switch
    /// during a fast shaped move near the stroke's edge carried the arm 1.4 um past its
    /// trajectory, out of the envelope (issue #21's soak fault).
    fn continue_in(&mut self, mode: Mode, r_um: f64, y_um: f64) {
        if mode == self.mode {
            // The same controller goes on as it is.
            return;
        }
        let shaped = self.is_shaped();
        // The feedforward voltage the new mode adds at its next step, before that step's
        // increment: the move's accumulated voltage (HAC/LAC's PPF-on-reference correction
        // starts from here at 0 V).
        let (reference_um, feedforward_v) = match &mut self.two_dof {
            Some(t) if shaped => {
                if mode == Mode::HacLac {
                    t.restart_ppf_on_reference(t.last_reference_um);
                }
                (t.last_reference_um, t.state.command_v())
            }
            _ => (r_um, 0.0),
        };
        // What the new feedback must give now.
        let feedback_v = self.last_v - feedforward_v;
        match mode {
            Mode::HacLac => {
                // The PPF did not run under the RST: it starts in steady state.
                self.ppf.settle_at(y_um);
                let ppf_v = self.ppf.peek(y_um);
                self.hac.start_from(feedback_v - ppf_v, reference_um - y_um);
            }
            _ => {
                let rst = match &mut self.two_dof {
                    Some(t) if shaped => &mut t.rst_on_error,
                    _ => &mut self.rst,
                };
                rst.start_tracking(y_um, reference_um, feedback_v);
            }
        }
        self.mode = mode;
        // At rest, the new mode's feedforward takes over now (mid-move, when the move ends).
        if shaped && self.two_dof.as_ref().is_some_and(|t| t.state.is_quiet()) {
            self.hand_over_feedforward();
        }
    }

    /// The switch that restarts the reference path: the trajectory starts at rest at `r_um`,
    /// on the new mode's feedforward; the feedback holds the present command.
    fn restart(&mut self, mode: Mode, r_um: f64, y_um: f64) {
        let u = self.last_v;
        match mode {
            // Entering off (at start, or from a tool) goes to 0 V at the slew limit; staying
            // off keeps the ramp that runs (a stop is never shortened: `set_shaping` after a
            // stop comes through here).
            Mode::Off if self.mode != Mode::Off => self.off_step_v = self.limits.max_step_v,
            Mode::Off => {}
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
            if t.shapes(mode) {
                t.active = mode;
            }
            t.start_at(r_um);
            t.restart_ppf_on_reference(r_um);
            t.rst_on_error.start_from(y_um, u);
            t.last_reference_um = r_um;
            t.last_feedforward_v = 0.0;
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

    /// Drives the command to 0 V at the slew limit, from now on, whatever ramp runs (a fault
    /// whose cure is less voltage now, such as the stroke exceeded: the stop ramp would hold
    /// the arm outside for most of its length).
    pub fn stop_at_slew_limit(&mut self) {
        self.mode = Mode::Off;
        self.off_step_v = self.limits.max_step_v;
    }
}
