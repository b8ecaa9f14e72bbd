//! The checks that need the models: the stroke within reach of the voltage range, the loops'
//! margins over the design's uncertainty, and the controllers on the simulated plant, whose
//! truth is known (its loops, and the shaped moves inside the stroke's envelope).

use super::*;
use microgrip_control::arm::{Mode, NoIntegralGuard};
use microgrip_control::bezout::RstDesign;
use microgrip_control::check::{Checker, FieldError, short};
use microgrip_control::hysteresis::HysteresisParams;
use microgrip_control::loops;
use microgrip_control::models::{Dynamics, HacParams, PpfParams};
use microgrip_core::ArmLoopCommand;

/// What a stroke's reach is checked on.
pub(super) enum StrokeModel {
    /// A hysteresis model with its static gain's scale, and what it is (for the message).
    Hysteresis(HysteresisParams, f64, String),
    /// A linear static gain (um/V): the quadrilateral's lowest, `alpha0 - alphaE`.
    Linear(f64),
}

/// The stroke's edges must be held inside the voltage limits after any history: on the worst
/// branches of the hysteresis (`microgrip_control::reach`), or at the lowest static gain. The
/// message names the field, the voltage the worst branch needs, and the stroke that fits.
pub(super) fn check_stroke_reach(
    c: &Checker,
    a: &ArmSpec,
    model: StrokeModel,
) -> Result<(), FieldError> {
    let (lo, hi) = (a.min_deflection_um, a.max_deflection_um);
    let (min_v, max_v) = (a.limits.min_v, a.limits.max_v);
    let (up_v, down_v, what, holdable) = match model {
        StrokeModel::Linear(gain) => (
            hi / gain,
            lo / gain,
            format!("at the lowest static gain alpha0 - alphaE = {gain:.4} um/V"),
            (min_v * gain, max_v * gain),
        ),
        StrokeModel::Hysteresis(h, gain, name) => {
            let holdable = microgrip_control::reach::holdable_stroke(h, gain, min_v, max_v);
            match microgrip_control::reach::edge_voltages(h, gain, lo, hi, min_v, max_v) {
                Some(e) => (
                    e.up_v,
                    e.down_v,
                    format!("on {name}, after any history inside the voltage limits"),
                    holdable,
                ),
                None => (
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    format!("on {name}"),
                    holdable,
                ),
            }
        }
    };
    let fits = format!(
        "the edges that can be held are {:.2} to {:.2} um",
        holdable.0, holdable.1
    );
    if up_v > max_v {
        return Err(c.err(
            "max_deflection_um",
            format!(
                "{} um is out of reach {what}: it needs {up_v:.1} V, beyond max_v = {max_v} V; {fits}",
                short(hi)
            ),
        ));
    }
    if down_v < min_v {
        return Err(c.err(
            "min_deflection_um",
            format!(
                "{} um is out of reach {what}: it needs {down_v:.1} V, beyond min_v = {min_v} V; {fits}",
                short(lo)
            ),
        ));
    }
    Ok(())
}

/// The envelope of the modes without integral action (`NoIntegralGuard`): the voltages at
/// which the steepest branch of the quadrilateral (`alpha0 + alphaE`, eq. 14's upper static
/// gain) reaches the stroke's edges, inside the output limits.
pub(super) fn no_integral_guard(a: &ArmSpec, steep_um_v: f64, speed_um_s: f64) -> NoIntegralGuard {
    NoIntegralGuard {
        min_v: (a.min_deflection_um / steep_um_v).max(a.limits.min_v),
        max_v: (a.max_deflection_um / steep_um_v).min(a.limits.max_v),
        max_speed_um_s: speed_um_s,
    }
}

/// The reference speed of the modes without integral action: a ramp at `v` into a lightly
/// damped mode of natural frequency `w` rings with an amplitude of about `v / w`, which must
/// stay inside half the stroke's margin for the design model's lowest mode. At most the
/// configured `max_speed_um_s`, at least 1 um/s.
pub(super) fn no_integral_speed_um_s(d: &Dynamics, margin_um: f64, max_speed_um_s: f64) -> f64 {
    let lowest_rad_s = d
        .ss()
        .poles()
        .iter()
        .filter(|p| p.im > 0.0)
        .map(|p| p.norm())
        .fold(f64::INFINITY, f64::min);
    (0.5 * margin_um * lowest_rad_s)
        .min(max_speed_um_s)
        .max(1.0)
}

/// Why a loop does not hold: the controller field at fault (under `controller.`) and the
/// problem.
pub(super) struct LoopRefusal {
    pub(super) field: &'static str,
    pub(super) problem: String,
}

/// Checks the three loops a controller closes (PPF, HAC/LAC, RST) on a plant of `dynamics` at
/// each static gain of `alphas` (um/V), with the runtime's delay `tau_s`. On failure: the
/// controller field at fault (under `controller.`) and the problem.
pub(super) fn check_loops(
    dynamics: &Dynamics,
    alphas: [f64; 3],
    ppf: &PpfParams,
    hac: &HacParams,
    rst: &RstDesign,
    tick_s: f64,
    tau_s: f64,
) -> Result<(), LoopRefusal> {
    // An unstable loop's margins mean nothing; a stable one's say how close it is.
    let verdict = |l: &loops::LoopCheck, min_pm: Option<f64>| {
        if !l.stable {
            return format!(
                "unstable at alpha = {:.4} um/V (closed-loop poles in the right half-plane)",
                l.alpha_um_v
            );
        }
        let gm = l
            .gain_margin_db()
            .map_or("none".into(), |v| format!("{v:.1} dB"));
        match min_pm {
            Some(pm) => format!(
                "too close to instability at alpha = {:.4} um/V (gain margin {gm}, phase margin {}; required: {} dB, {pm} deg)",
                l.alpha_um_v,
                l.phase_margin_deg()
                    .map_or("none".into(), |v| format!("{v:.1} deg")),
                loops::MIN_GAIN_MARGIN_DB,
            ),
            None => format!(
                "too close to instability at alpha = {:.4} um/V (gain margin {gm}; required {} dB)",
                l.alpha_um_v,
                loops::MIN_PPF_GAIN_MARGIN_DB
            ),
        }
    };
    for a in alphas {
        if ppf.gain * a >= 1.0 {
            return Err(LoopRefusal {
                field: "ppf.gain",
                problem: format!(
                    "g * alpha = {:.3} >= 1 at alpha = {a:.4} um/V: the positive feedback is statically unstable",
                    ppf.gain * a
                ),
            });
        }
        // The PPF loop's own gain crossings (around the damped mode) carry no phase margin
        // meaning; its gain margin is the distance to its static and spillover limits.
        let l = loops::check_ppf(a, dynamics, ppf, tick_s, tau_s);
        if !l.holds(loops::MIN_PPF_GAIN_MARGIN_DB, -180.0) {
            return Err(LoopRefusal {
                field: "ppf",
                problem: format!("the PPF loop is {}", verdict(&l, None)),
            });
        }
        // The tracking loops: the design margins, or the field at fault and the verdict.
        let tracking = |field: &'static str, name: &str, l: &loops::LoopCheck| {
            if l.holds(loops::MIN_GAIN_MARGIN_DB, loops::MIN_PHASE_MARGIN_DEG) {
                Ok(())
            } else {
                let v = verdict(l, Some(loops::MIN_PHASE_MARGIN_DEG));
                Err(LoopRefusal {
                    field,
                    problem: format!("the {name} loop is {v}"),
                })
            }
        };
        tracking(
            "hac",
            "HAC/LAC",
            &loops::check_hac_lac(a, dynamics, ppf, hac, tick_s, tau_s),
        )?;
        let l = loops::check_rst(a, dynamics, rst, tick_s, tau_s).map_err(|e| LoopRefusal {
            field: "rst",
            problem: e.to_string(),
        })?;
        tracking("rst", "RST", &l)?;
    }
    Ok(())
}

/// The feedforward is open loop: on a plant whose gain is off the model's, a shaped move
/// overshoots by about that error times the move, and the loop takes it back only afterwards.
/// On the simulated plant (whose truth is known) every full-stroke shaped move, in each mode
/// with a feedforward, must stay inside the stroke's envelope (stroke plus
/// `safety.stroke_margin_um`, where the stroke fault parks the arm): simulated here, noise-free,
/// with the daemon's rate limit and one-tick exchange. A plant the feedforward does not fit is
/// refused, naming the mode, the arm and how far it went.
pub(super) fn check_shaped_moves_on_the_simulated_plant(
    sim: &microgrip_plant_sim::config::PlantModelConfig,
    plant: &microgrip_plant_sim::gripper::GripperPlantParams,
    gripper: &GripperSpec,
    ctl: &ControllerSpec,
    safety: &SafetySpec,
) -> Result<(), FieldError> {
    use microgrip_plant_sim::arm::ArmPlant;
    if ctl.arms[0].feedforward.is_none() {
        return Ok(());
    }
    for (i, name) in ["left", "right"].iter().enumerate() {
        let c = Checker::new(format!("{}.feedforward", ctl.designs[i].section));
        let stroke = &gripper.arms[i];
        let (lo, hi) = (
            stroke.min_deflection_um - safety.stroke_margin_um,
            stroke.max_deflection_um + safety.stroke_margin_um,
        );
        for (mode, field) in [(Mode::HacLac, "hac_lac"), (Mode::Rst, "rst")] {
            let mut arm_loop = ctl
                .arm_loop(i, gripper, mode)
                .map_err(|e| c.err(field, e.to_string()))?;
            let mut arm = plant.arms[i];
            arm.sensor.noise_rms_um = 0.0;
            let mut arm = ArmPlant::new(arm);
            let mut pending_v = 0.0;
            let (mut lowest, mut highest) = (0.0f64, 0.0f64);
            let settle = (0.03 / ctl.arms[i].tick_s).ceil() as usize;
            for target in [
                stroke.max_deflection_um,
                stroke.min_deflection_um,
                stroke.max_deflection_um,
            ] {
                arm_loop.command(ArmLoopCommand::MoveTo {
                    um: target,
                    speed_um_s: 0.0,
                    shaping: microgrip_wire::Shaping::On,
                });
                for _ in 0..settle {
                    let y = stroke.deflection_um(arm.exchange(stroke.dac_v(pending_v), 0.0).adc_v);
                    pending_v = arm_loop.step(y).command_v;
                    (lowest, highest) = (lowest.min(y), highest.max(y));
                }
            }
            if lowest < lo || highest > hi {
                return Err(c.err(
                    field,
                    format!(
                        "on the simulated plant (gain_scale {}, frequency_scale {}) a shaped full-stroke move of the {name} arm reaches {lowest:.3} to {highest:.3} um, outside the stroke's envelope {lo} to {hi} um (gripper.{name}.min/max_deflection_um and safety.stroke_margin_um): the feedforward does not fit this plant",
                        short(sim.gain_scale),
                        short(sim.frequency_scale)
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The simulated plant is known: the controllers must hold it too, not only their design
/// model (a `gain_scale` of 2 doubles the loop gain). Its static-gain range is the
/// quadrilateral of its own hysteresis on the major loop, times `gain_scale`.
pub(super) fn check_loops_on_the_simulated_plant(
    c: &Checker,
    sim: &microgrip_plant_sim::config::PlantModelConfig,
    plant: &microgrip_plant_sim::gripper::GripperPlantParams,
    gripper: &GripperSpec,
    ctl: &ControllerSpec,
    tick_s: f64,
) -> Result<(), FieldError> {
    let tau = loops::runtime_delay_s(tick_s, 1);
    for ((name, arm), limits) in ["left", "right"]
        .iter()
        .zip(&plant.arms)
        .zip(ctl.arms.iter().map(|a| a.limits))
    {
        // Its reach: the stroke held after any history, on the plant's own branches. The
        // stroke is measured: a sensor off its calibration (an arm's `sensor_scale`) scales
        // what the loop sees of the plant's gain.
        let stroke = &gripper.arms[if *name == "left" { 0 } else { 1 }];
        let sensed = arm.sensor.v_per_um / stroke.physics.sensor_v_per_um;
        if sensed <= 0.0 {
            return Err(c.err(
                &format!("{name}.sensor_scale"),
                format!(
                    "the {name} arm's simulated sensor is reversed against its calibration: no controller holds it (`microgrip-design commission` refuses it with the reason)"
                ),
            ));
        }
        check_stroke_reach(
            &Checker::new(format!("gripper.{name}")),
            &ArmSpec { limits, ..*stroke },
            StrokeModel::Hysteresis(
                arm.coleman.into(),
                arm.gain_scale * sensed,
                "the simulated plant's hysteresis (backend.Sim.plant, with its gain_scale)".into(),
            ),
        )
        .map_err(|e| c.err("", e.to_string()))?;
        let (lo, hi) = microgrip_plant_sim::quadrilateral::static_gain_range_um_v(
            arm.coleman,
            arm.amplifier_max_v,
        );
        let (lo, hi) = (lo * arm.gain_scale * sensed, hi * arm.gain_scale * sensed);
        let alphas = [lo, (lo + hi) / 2.0, hi];
        let d = &ctl.designs[if *name == "left" { 0 } else { 1 }];
        let own_truth = if *name == "left" {
            sim.left.is_some()
        } else {
            sim.right.is_some()
        };
        check_loops(&arm.dynamics, alphas, &d.ppf, &d.hac, &d.rst, tick_s, tau).map_err(
            |LoopRefusal { field, problem }| {
                c.err(
                    "",
                    format!(
                        "{}.{field} does not hold the simulated plant of the {name} arm (gain_scale {}, frequency_scale {}{}: static gain {lo:.4} to {hi:.4} um/V): {problem}",
                        d.section,
                        sim.gain_scale,
                        sim.frequency_scale,
                        if own_truth { ", with the arm's own truth" } else { "" }
                    ),
                )
            },
        )?;
    }
    Ok(())
}
