//! Closed-loop simulation of the runtime controllers on the full nonlinear simulated arm
//! (the same objects the daemon steps), for step responses (Figs. 18 and 20).

use crate::design::DesignSetup;
use microgrip_control::analysis::{Response, StepMetrics, step_metrics_from};
use microgrip_control::arm::{ArmController, ArmControllerParams, Mode};
use microgrip_control::error::DesignError;
use microgrip_control::runtime::OutputLimits;
use microgrip_plant_sim::arm::{ArmPlant, ArmPlantParams};
use microgrip_plant_sim::coleman::ColemanParams;

/// A step of `step_um` at `t_step_s` in `mode`, simulated for `t_end_s`; returns the measured
/// (filtered, sensor) deflection.
pub fn simulate_step(
    s: &DesignSetup,
    mode: Mode,
    step_um: f64,
    t_step_s: f64,
    t_end_s: f64,
) -> Result<Response, DesignError> {
    let h = s.tick_s();
    let mut plant_p = ArmPlantParams::paper_default();
    plant_p.tick_s = h;
    plant_p.dynamics = s.dynamics;
    plant_p.coleman = ColemanParams::paper(s.coleman);
    plant_p.creep_gain = 0.0;
    let mut plant = ArmPlant::new(plant_p);
    let mut ctrl = ArmController::new(&ArmControllerParams {
        tick_s: h,
        alpha0_um_v: s.alpha0_um_v,
        ppf: s.ppf,
        hac: s.hac,
        rst: s.rst_design()?,
        limits: OutputLimits::new(-100.0, 100.0, 1.0e6, h)?,
        bumpless_fade_s: 0.02,
    })?;
    ctrl.switch_mode(mode, 0.0, 0.0);
    let n = (t_end_s / h).round() as usize;
    let mut out = Response {
        t_s: Vec::with_capacity(n),
        y: Vec::with_capacity(n),
    };
    for k in 0..n {
        let t = k as f64 * h;
        let y = plant.read().measured_um;
        let r = if t >= t_step_s { step_um } else { 0.0 };
        let u = ctrl.step(r, y).command_v;
        plant.write(u / plant_p.amplifier_gain, 0.0);
        out.t_s.push(t);
        out.y.push(y);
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
