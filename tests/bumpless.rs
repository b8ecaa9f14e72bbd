//! Bumpless transfer: switching controllers while running does not jump the command beyond
//! what the controllers themselves command in one tick, on the full nonlinear plant.

use microgrip_config::Config;
use microgrip_control::arm::ArmControllerDesign;
use microgrip_control::arm::{ArmController, Mode};
use microgrip_control::runtime::RateLimiter;
use microgrip_plant_sim::arm::ArmPlant;

/// Runs `from` to a steady state at 2.5 um, switches to `to`, and returns (the largest
/// tick-to-tick change of the command in the 200 ticks before the switch while still moving,
/// the change at the switch tick, and the largest change in the 50 ticks after it).
fn switch(from: Mode, to: Mode) -> (f64, f64, f64) {
    let cfg = Config::embedded_default();
    let mut plant = ArmPlant::new(cfg.sim_plant().unwrap().arms[0]);
    let mut c = ArmController::new(&cfg.controller.arms[0]).unwrap();
    let k_v = cfg.gripper.arms[0].physics.sensor_v_per_um;
    let gain = cfg.gripper.arms[0].physics.amplifier_gain;
    c.switch_mode(from, 0.0, 0.0);
    let mut prev = 0.0;
    let mut moving_max = 0.0f64;
    let mut y = 0.0;
    // Step to 2.5 um and settle for 0.1 s; record the per-tick change during the transient.
    for k in 0..2000 {
        y = plant.read().adc_v / k_v;
        let u = c.step(2.5, y).command_v;
        if k < 200 {
            moving_max = moving_max.max((u - prev).abs());
        }
        prev = u;
        plant.write(u / gain, 0.0);
    }
    // As the daemon's Tick::set_mode does: an integrating controller starts with the shaped
    // reference at the measurement, which then moves to the setpoint at the configured speed.
    let mut shaper = RateLimiter::new(2.5, cfg.controller.max_speed_um_s, cfg.tick_s()).unwrap();
    if to.has_integral_action() {
        shaper.reset_to(y);
    }
    c.switch_mode(to, shaper.value(), y);
    let mut at_switch = 0.0;
    let mut after = 0.0f64;
    for k in 0..50 {
        y = plant.read().adc_v / k_v;
        let u = c.step(shaper.step(2.5), y).command_v;
        if k == 0 {
            at_switch = (u - prev).abs();
        } else {
            after = after.max((u - prev).abs());
        }
        prev = u;
        plant.write(u / gain, 0.0);
    }
    (moving_max, at_switch, after)
}

#[test]
fn switches_between_controllers_are_bumpless() {
    for (from, to) in [
        (Mode::HacLac, Mode::Rst),
        (Mode::Rst, Mode::HacLac),
        (Mode::HacLac, Mode::Ppf),
        (Mode::OpenLoop, Mode::HacLac),
        (Mode::Ppf, Mode::Rst),
    ] {
        let (moving, at, after) = switch(from, to);
        eprintln!(
            "{from} -> {to}: moving {moving:.3} V/tick, at switch {at:.4} V, after {after:.4} V/tick"
        );
        // The switch tick moves the command no more than the new controller itself commands
        // per tick just after (10 mV floor: sensor noise), and far less than a transient tick.
        assert!(
            at <= after.max(0.01),
            "{from} -> {to}: {at} V at the switch vs {after} V/tick after"
        );
        assert!(
            at < 0.05 * moving,
            "{from} -> {to}: {at} V at the switch vs {moving} V/tick moving"
        );
        assert!(
            after < 0.2,
            "{from} -> {to}: {after} V/tick after the switch"
        );
    }
}

#[test]
fn a_switch_without_the_bumpless_start_would_jump() {
    // The check above can fail: switching HAC/LAC -> RST with the RST state left at zero (a
    // controller that never ran) jumps by volts.
    let cfg = Config::embedded_default();
    let mut plant = ArmPlant::new(cfg.sim_plant().unwrap().arms[0]);
    let mut hac = ArmController::new(&cfg.controller.arms[0]).unwrap();
    let mut rst_cold = ArmController::new(&cfg.controller.arms[0]).unwrap();
    hac.switch_mode(Mode::HacLac, 0.0, 0.0);
    rst_cold.switch_mode(Mode::Rst, 0.0, 0.0);
    let k_v = cfg.gripper.arms[0].physics.sensor_v_per_um;
    let mut u = 0.0;
    let mut y = 0.0;
    for _ in 0..2000 {
        y = plant.read().adc_v / k_v;
        u = hac.step(2.5, y).command_v;
        plant.write(u / 50.0, 0.0);
    }
    let cold = rst_cold.step(2.5, y).command_v;
    assert!(
        (cold - u).abs() > 1.0,
        "cold start {cold} V vs running {u} V"
    );
}
