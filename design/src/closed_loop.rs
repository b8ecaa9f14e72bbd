//! Closed-loop simulation of the runtime controllers on the full nonlinear simulated arm
//! (the same objects the daemon steps), for step responses (Figs. 18 and 20).

use crate::design::{DesignSetup, FeedforwardDesign};
use microgrip_control::analysis::{Response, StepMetrics, step_metrics_from};
use microgrip_control::arm::{
    ArmController, ArmControllerDesign, ArmControllerParams, ArmFeedforwardParams, Mode,
    NoIntegralGuard,
};
use microgrip_control::error::DesignError;
use microgrip_control::feedforward::FeedforwardParams;
use microgrip_control::hysteresis::HysteresisParams;
use microgrip_control::loops::runtime_delay_s;
use microgrip_control::runtime::OutputLimits;
use microgrip_core::{ArmLoop, ArmLoopCommand, ArmLoopParams, ModeTable};
use microgrip_plant_sim::arm::{ArmPlant, ArmPlantParams};
use microgrip_plant_sim::coleman::ColemanParams;
use microgrip_wire::Shaping;

/// A step of `step_um` at `t_step_s` in `mode`, simulated for `t_end_s`; returns the measured
/// (filtered, sensor) deflection.
pub fn simulate_step(
    s: &DesignSetup,
    mode: Mode,
    step_um: f64,
    t_step_s: f64,
    t_end_s: f64,
) -> Result<Response, DesignError> {
    Ok(simulate_case(
        s,
        &StepCase {
            step_um,
            t_step_s,
            t_end_s,
            ..StepCase::new(mode)
        },
    )?
    .response)
}

/// One simulated step on the full nonlinear arm: the controller (with or without the
/// feedforward), the plant's truth (perturbed or not), where on the hysteresis loop it starts.
#[derive(Clone, Debug)]
pub struct StepCase {
    pub mode: Mode,
    /// The mode's feedforward; None: feedback alone.
    pub feedforward: Option<FeedforwardDesign>,
    /// Compensate the hysteresis branch in the feedforward.
    pub hysteresis_compensation: bool,
    /// The plant's static gain and modal frequencies against the controller's model.
    pub gain_scale: f64,
    pub frequency_scale: f64,
    /// Sensor noise (um rms) and its generator's seed.
    pub noise_rms_um: f64,
    pub noise_seed: u64,
    /// The slew limit of the command (V/s).
    pub slew_v_per_s: f64,
    /// The setpoint's rate limit (um/s, the daemon's `max_speed_um_s`); None: a bare step.
    pub max_speed_um_s: Option<f64>,
    /// Before the step, the arm moves to `-pre_move_um`, then back to 0, settling each time:
    /// the step then starts from another point of the hysteresis loop.
    pub pre_move_um: f64,
    pub step_um: f64,
    pub t_step_s: f64,
    pub t_end_s: f64,
}

impl StepCase {
    /// The design report's step (5 um, feedback alone, the nominal plant, no noise, no slew
    /// limit to speak of).
    pub fn new(mode: Mode) -> StepCase {
        StepCase {
            mode,
            feedforward: None,
            hysteresis_compensation: false,
            gain_scale: 1.0,
            frequency_scale: 1.0,
            noise_rms_um: 0.0,
            noise_seed: 1,
            slew_v_per_s: 1.0e6,
            max_speed_um_s: None,
            pre_move_um: 0.0,
            step_um: 5.0,
            t_step_s: 0.01,
            t_end_s: 0.08,
        }
    }
}

/// A simulated step and what its command did.
#[derive(Clone, Debug)]
pub struct CaseResult {
    /// From the step's own start (the pre-move is not in it).
    pub response: Response,
    /// The reference the feedback tracked and the feedforward voltage, per tick.
    pub reference_um: Vec<f64>,
    pub feedforward_v: Vec<f64>,
    pub command_v: Vec<f64>,
    pub max_abs_v: f64,
    pub max_slew_v_per_s: f64,
    /// Ticks the command spent at a voltage or slew limit.
    pub limited_ticks: usize,
}

pub fn simulate_case(s: &DesignSetup, c: &StepCase) -> Result<CaseResult, DesignError> {
    let h = s.tick_s();
    let mut plant_p = ArmPlantParams::paper_default();
    plant_p.tick_s = h;
    plant_p.dynamics = s.dynamics.frequency_scaled(c.frequency_scale);
    plant_p.coleman = ColemanParams::paper(s.coleman);
    plant_p.gain_scale = c.gain_scale;
    plant_p.sensor.noise_rms_um = c.noise_rms_um;
    plant_p.sensor.seed = c.noise_seed;
    plant_p.creep_gain = 0.0;
    let mut plant = ArmPlant::new(plant_p);
    let coleman = ColemanParams::paper(s.coleman);
    let feedforward = c.feedforward.map(|f| {
        let params = FeedforwardParams {
            tick_s: h,
            t5_s: f.t5_s,
            delay_s: runtime_delay_s(h, 1),
            alpha0_um_v: s.alpha0_um_v,
            min_zero_damping: f.min_zero_damping,
            min_mode_damping: f.min_mode_damping,
            tracking: f.tracking,
        };
        ArmFeedforwardParams {
            // The modes with integral action, both on the case's trajectory.
            per_mode: ModeTable::from_fn(|m| m.has_integral_action().then(|| params.clone())),
            dynamics: s.dynamics,
            hysteresis: c.hysteresis_compensation.then_some(HysteresisParams {
                a_um_v: coleman.a_um_v,
                b_um_v: coleman.b_um_v,
                alpha_per_v: coleman.alpha_per_v,
            }),
        }
    });
    let limits = OutputLimits::new(-100.0, 100.0, c.slew_v_per_s, h)?;
    let ctrl = ArmController::new(&ArmControllerParams {
        tick_s: h,
        alpha0_um_v: s.alpha0_um_v,
        ppf: s.ppf,
        hac: s.hac,
        rst: s.rst_design()?,
        limits,
        // The design's own cases: the bare controllers, as the paper ran them.
        guard: NoIntegralGuard::unguarded(&limits),
        bumpless_fade_s: 0.02,
        feedforward,
    })?;
    // The daemon's loop; without a speed limit the setpoint steps.
    let mut arm = ArmLoop::new(
        ctrl,
        ArmLoopParams {
            max_speed_um_s: c.max_speed_um_s.unwrap_or(f64::INFINITY),
            ..ArmLoopParams::unlimited(h, c.mode, false)
        },
    )?;
    // As in the daemon, the step's own command turns shaping on (bumplessly, at the step's
    // tick): the pre-move and the rest before the step are feedback alone.
    let shaped = c.feedforward.is_some();
    // The card's exchange, as the daemon's backends do it: each tick samples, then writes the
    // last tick's command (`ArmPlant::exchange`, the sim backend's).
    let mut pending_v = 0.0;
    let mut run = |r: f64, record: bool, out: &mut CaseResult| {
        let shape_now = shaped && record && r != 0.0 && !arm.is_shaped();
        if r != arm.setpoint_um() || shape_now {
            arm.command(ArmLoopCommand::MoveTo {
                um: r,
                speed_um_s: 0.0,
                shaping: if shape_now || arm.is_shaped() {
                    Shaping::On
                } else {
                    Shaping::Off
                },
            });
        }
        let y = plant
            .exchange(pending_v / plant_p.amplifier_gain, 0.0)
            .measured_um;
        let cmd = arm.step(y);
        if record {
            out.max_abs_v = out.max_abs_v.max(cmd.command_v.abs());
            out.max_slew_v_per_s = out
                .max_slew_v_per_s
                .max((cmd.command_v - pending_v).abs() / h);
            out.limited_ticks += (cmd.limited != 0.0) as usize;
            out.reference_um.push(cmd.reference_um);
            out.feedforward_v.push(cmd.feedforward_v);
            out.command_v.push(cmd.command_v);
        }
        pending_v = cmd.command_v;
        y
    };
    let n = (c.t_end_s / h).round() as usize;
    let mut out = CaseResult {
        response: Response {
            t_s: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
        },
        reference_um: Vec::with_capacity(n),
        feedforward_v: Vec::with_capacity(n),
        command_v: Vec::with_capacity(n),
        max_abs_v: 0.0,
        max_slew_v_per_s: 0.0,
        limited_ticks: 0,
    };
    if c.pre_move_um != 0.0 {
        let settle = (0.05 / h) as usize;
        for _ in 0..settle {
            run(-c.pre_move_um, false, &mut out);
        }
        for _ in 0..settle {
            run(0.0, false, &mut out);
        }
    }
    for k in 0..n {
        let t = k as f64 * h;
        let r = if t >= c.t_step_s { c.step_um } else { 0.0 };
        let y = run(r, true, &mut out);
        out.response.t_s.push(t);
        out.response.y.push(y);
    }
    Ok(out)
}

/// Step metrics of a simulated step, relative to the value just before the step and the
/// final value (the mean of the last 5 ms, since open loop settles off the setpoint).
pub fn metrics(r: &Response, t_step_s: f64) -> StepMetrics {
    let i0 = r.t_s.iter().position(|&t| t >= t_step_s).unwrap_or(0);
    let tail = (r.y.len() / 20).max(1);
    let final_value = r.y[r.y.len() - tail..].iter().sum::<f64>() / tail as f64;
    let after = Response {
        t_s: r.t_s[i0..].to_vec(),
        y: r.y[i0..].to_vec(),
    };
    step_metrics_from(&after, r.y[i0.saturating_sub(1)], final_value, t_step_s)
}

/// One case of the design report's feedforward table.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FeedforwardCaseReport {
    pub mode: String,
    /// "nominal", "gain +5 %", ..., "after 106 um" (an excursion to that opening and back,
    /// which the step continues), "after 94 um" (one the step reverses).
    pub case: String,
    pub feedforward: bool,
    /// "inverse" or "reference-model" (None: feedback alone).
    pub tracking: Option<String>,
    pub gain_scale: f64,
    pub frequency_scale: f64,
    /// The arm's excursion before the step (um; 0: the step starts from rest).
    pub pre_move_um: f64,
    /// Settling into +-5 % of the step around the setpoint, after the step (ms).
    pub t5_ms: Option<f64>,
    pub overshoot_pct: f64,
    pub max_abs_v: f64,
    pub max_slew_v_per_s: f64,
    pub limited_ticks: usize,
}

/// The perturbations of issue #11: the nominal plant, its gain and modal frequencies off,
/// and two other starting points on the hysteresis loop (an excursion to 106 um and back, and
/// one to 94 um and back, for a 100 um rest gap).
pub const FEEDFORWARD_CASES: [(&str, bool, f64, f64, f64); 11] = [
    ("nominal", true, 1.0, 1.0, 0.0),
    ("gain +5 %", true, 1.05, 1.0, 0.0),
    ("gain -5 %", true, 0.95, 1.0, 0.0),
    ("modes +5 %", true, 1.0, 1.05, 0.0),
    ("modes -5 %", true, 1.0, 0.95, 0.0),
    ("gain +10 %", true, 1.10, 1.0, 0.0),
    ("gain -10 %", true, 0.90, 1.0, 0.0),
    ("after 106 um", true, 1.0, 1.0, 3.0),
    ("after 94 um", true, 1.0, 1.0, -3.0),
    // Feedback alone, for comparison.
    ("nominal", false, 1.0, 1.0, 0.0),
    ("gain +10 %", false, 1.10, 1.0, 0.0),
];

/// A 2.5 um step of one arm (a 5 um opening) with the daemon's defaults around it: sensor
/// noise, the slew limit of `sim.ron`, the setpoint's rate limit, the card's one-tick delay.
pub fn daemon_like_step(s: &DesignSetup, mode: Mode, feedforward: bool) -> StepCase {
    StepCase {
        feedforward: s.feedforwards[mode].filter(|_| feedforward),
        hysteresis_compensation: true,
        noise_rms_um: 0.002,
        slew_v_per_s: 50_000.0,
        max_speed_um_s: Some(10_000.0),
        step_um: 2.5,
        t_step_s: 0.01,
        t_end_s: 0.06,
        ..StepCase::new(mode)
    }
}

/// Every case of [`FEEDFORWARD_CASES`] in both modes with each mode's feedforward, then the
/// RST's alternative (issue #11): the two-degree-of-freedom RST's reference model
/// (`DesignSetup::rst_reference_model`) on the same cases.
pub fn feedforward_cases(s: &DesignSetup) -> Result<Vec<FeedforwardCaseReport>, DesignError> {
    let mut out = Vec::new();
    // (mode, its feedforward, whether the feedback-alone cases run beside it: once per mode,
    // not again beside the reference model).
    let runs = s
        .feedforwards
        .iter()
        .filter_map(|(m, f)| f.map(|f| (m, f, true)))
        .chain([(Mode::Rst, s.rst_reference_model, false)]);
    for (mode, design, with_feedback_alone) in runs {
        for &(case, feedforward, gain_scale, frequency_scale, pre_move_um) in &FEEDFORWARD_CASES {
            if !feedforward && !with_feedback_alone {
                continue;
            }
            let c = StepCase {
                gain_scale,
                frequency_scale,
                pre_move_um,
                feedforward: feedforward.then_some(design),
                ..daemon_like_step(s, mode, feedforward)
            };
            let r = simulate_case(s, &c)?;
            // Around the setpoint (not the final value): what a user waiting for it sees.
            let m = step_metrics_from(&r.response, 0.0, c.step_um, c.t_step_s);
            out.push(FeedforwardCaseReport {
                mode: mode.name().to_string(),
                case: case.to_string(),
                feedforward,
                tracking: feedforward.then(|| design.tracking.name().to_string()),
                gain_scale,
                frequency_scale,
                pre_move_um,
                t5_ms: m.t5_s.map(|t| t * 1e3),
                overshoot_pct: m.overshoot_pct,
                max_abs_v: r.max_abs_v,
                max_slew_v_per_s: r.max_slew_v_per_s,
                limited_ticks: r.limited_ticks,
            });
        }
    }
    Ok(out)
}
