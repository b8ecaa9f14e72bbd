//! The checks of each section of a configuration, into its part of the [`Spec`](super::Spec).

use super::*;
use microgrip_control::arm::{ArmControllerParams, ArmFeedforwardParams, Mode};
use microgrip_control::bezout::design_rst;
use microgrip_control::check::{Checker, FieldError};
use microgrip_control::feedforward::FeedforwardDesign;
use microgrip_control::feedforward::{Feedforward, FeedforwardParams, InvertedPlant};
use microgrip_control::hysteresis::HysteresisParams;
use microgrip_control::loops;
use microgrip_control::models::{Dynamics, HacParams, PpfParams, plant_tf};
use microgrip_control::runtime::OutputLimits;
use microgrip_plant_sim::config::ArmPhysics;

pub(super) fn arm(c: &Checker, a: &ArmConfig, tick_s: f64) -> Result<ArmSpec, FieldError> {
    c.range("sensor_v_per_um", a.sensor_v_per_um, 1e-3, 100.0, "V/um")?;
    c.range("sensor_offset_v", a.sensor_offset_v, -10.0, 10.0, "V")?;
    c.range("amplifier_gain", a.amplifier_gain, 0.1, 1000.0, "V/V")?;
    c.range("amplifier_max_v", a.amplifier_max_v, 1.0, 1000.0, "V")?;
    c.range(
        "max_v",
        a.max_v,
        0.0,
        a.amplifier_max_v,
        "V (0 to the amplifier's maximum)",
    )?;
    c.range(
        "min_v",
        a.min_v,
        -a.amplifier_max_v,
        0.0,
        "V (the amplifier's minimum to 0)",
    )?;
    if a.max_v <= a.min_v {
        return Err(c.err("max_v", "must be above min_v"));
    }
    c.range("slew_v_per_s", a.slew_v_per_s, 1.0, 1e7, "V/s")?;
    c.range("min_deflection_um", a.min_deflection_um, -50.0, 0.0, "um")?;
    c.range("max_deflection_um", a.max_deflection_um, 0.0, 50.0, "um")?;
    let limits = OutputLimits::new(a.min_v, a.max_v, a.slew_v_per_s, tick_s)
        .map_err(|e| c.err("min_v", e.to_string()))?;
    Ok(ArmSpec {
        physics: ArmPhysics {
            sensor_v_per_um: a.sensor_v_per_um,
            sensor_offset_v: a.sensor_offset_v,
            amplifier_gain: a.amplifier_gain,
            amplifier_max_v: a.amplifier_max_v,
        },
        limits,
        min_deflection_um: a.min_deflection_um,
        max_deflection_um: a.max_deflection_um,
    })
}

pub(super) fn channels(
    c: &Checker,
    field: &'static str,
    ch: &ComediChannels,
) -> Result<ChannelsSpec, FieldError> {
    let c = c.sub(field.rsplit('.').next().unwrap_or(field));
    if ch.left_channel == ch.right_channel {
        return Err(c.err("right_channel", "both arms use the same channel"));
    }
    let range = match ch.range {
        RangeConfig::Index(i) => RangeSelect::Index(i),
        RangeConfig::Volts(lo, hi) => {
            if !(lo.is_finite() && hi.is_finite() && lo < hi && lo.abs() <= 1e3 && hi.abs() <= 1e3)
            {
                return Err(c.err(
                    "range",
                    format!(
                        "Volts({lo}, {hi}) must have min < max, both finite and within +-1000 V"
                    ),
                ));
            }
            RangeSelect::Volts(lo, hi)
        }
    };
    use microgrip_comedi_abi::*;
    let aref = match ch.aref {
        ArefConfig::Ground => AREF_GROUND,
        ArefConfig::Common => AREF_COMMON,
        ArefConfig::Diff => AREF_DIFF,
        ArefConfig::Other => AREF_OTHER,
    };
    Ok(ChannelsSpec {
        field,
        subdevice: ch.subdevice,
        channels: [ch.left_channel, ch.right_channel],
        range,
        aref,
    })
}

pub(super) fn comedi(
    c: &Checker,
    k: &ComediConfig,
    loop_rate_hz: u32,
) -> Result<ComediSpec, FieldError> {
    if !k.device.starts_with('/') || k.device.len() > 200 || k.device.contains('\0') {
        return Err(c.err("device", "must be an absolute path of at most 200 bytes"));
    }
    let calibration = match &k.calibration {
        CalibrationConfig::Auto => CalibrationSpec::Auto,
        CalibrationConfig::Linear => CalibrationSpec::Linear,
        CalibrationConfig::File(p) => {
            if !p.starts_with('/') || p.contains('\0') {
                return Err(c.err("calibration", "File(..) needs an absolute path"));
            }
            CalibrationSpec::File(p.clone())
        }
    };
    Ok(ComediSpec {
        device: k.device.clone(),
        analog_input: channels(c, "backend.Comedi.analog_input", &k.analog_input)?,
        analog_output: channels(c, "backend.Comedi.analog_output", &k.analog_output)?,
        calibration,
        conversion_clock: k.conversion_clock,
        loop_rate_hz,
    })
}

pub(super) fn controller(
    c: &Checker,
    k: &ControllerConfig,
    gripper: &GripperSpec,
    safety: &SafetySpec,
    tick_s: f64,
) -> Result<ControllerSpec, FieldError> {
    let start_mode: Mode = k
        .start_mode
        .parse()
        .map_err(|e: String| c.err("start_mode", e))?;
    c.range("max_speed_um_s", k.max_speed_um_s, 1e-3, 1e6, "um/s")?;
    c.range("bumpless_fade_ms", k.bumpless_fade_ms, 0.1, 1e4, "ms")?;
    let mut designs: Vec<DesignedArm> = Vec::with_capacity(2);
    let mut arms = Vec::with_capacity(2);
    for (i, name) in ["left", "right"].iter().enumerate() {
        let (config, own) = k.arm_design(i);
        // An arm's own section is checked under its own name (`controller.left.ppf`), the
        // shared one under the section's (`controller.ppf`), so that a message names the
        // field as it is written; the shared one is designed once.
        let d = match (own, designs.first()) {
            (None, Some(first)) if first.design.section == c.prefix => first.clone(),
            (None, _) => design(c, &config, tick_s)?,
            (Some(n), _) => design(&c.sub(n), &config, tick_s)?,
        };
        arms.push(arm_controller(
            &d.design,
            &d.feedforward,
            &gripper.arms[i],
            name,
            safety,
            k,
            tick_s,
        )?);
        designs.push(d);
    }
    let shaping: Vec<Option<ShapingDefault>> = designs
        .iter()
        .map(|d| d.feedforward.as_ref().map(|f| f.default_on))
        .collect();
    // A command shapes both arms or neither: the arms agree on having a feedforward, and on
    // which modes use it by default.
    if shaping[0] != shaping[1] {
        let field = if k.right.is_some() {
            "right.feedforward"
        } else {
            "left.feedforward"
        };
        return Err(c.err(
            field,
            format!(
                "the arms disagree on the feedforward (left: {}, right: {}): a motion command shapes both arms or neither, so both have one with the same by_default, or neither",
                describe_shaping(shaping[0]),
                describe_shaping(shaping[1])
            ),
        ));
    }
    let [d0, d1]: [ArmDesignSpec; 2] = designs
        .into_iter()
        .map(|d| d.design)
        .collect::<Vec<_>>()
        .try_into()
        .expect("two arms");
    let [a0, a1]: [ArmControllerParams; 2] = arms.try_into().expect("two arms");
    Ok(ControllerSpec {
        start_mode,
        designs: [d0, d1],
        arms: [a0, a1],
        max_speed_um_s: k.max_speed_um_s,
        shaping_default: shaping[0].unwrap_or_default(),
    })
}

pub(super) fn describe_shaping(s: Option<ShapingDefault>) -> String {
    match s {
        None => "none".into(),
        Some(d) => {
            let on: Vec<&str> = d
                .iter()
                .filter(|(_, on)| **on)
                .map(|(m, _)| m.name())
                .collect();
            if on.is_empty() {
                "one, off by default in every mode".into()
            } else {
                format!("one, on by default in {}", on.join(" and "))
            }
        }
    }
}

/// An arm's validated design and its feedforward, when configured.
#[derive(Clone, Debug)]
pub(super) struct DesignedArm {
    pub(super) design: ArmDesignSpec,
    pub(super) feedforward: Option<FeedforwardSpec>,
}

/// A design: its model checked, its loops checked with margins over its static-gain range,
/// its feedforward built. `c` names the section the design is written in.
pub(super) fn design(
    c: &Checker,
    k: &ArmDesignConfig,
    tick_s: f64,
) -> Result<DesignedArm, FieldError> {
    let dynamics = k.dynamics.build(&c.sub("dynamics"))?;
    c.range("alpha0_um_v", k.alpha0_um_v, 1e-3, 10.0, "um/V")?;
    c.range(
        "alpha_e_um_v",
        k.alpha_e_um_v,
        0.0,
        k.alpha0_um_v * 0.99,
        "um/V (below alpha0)",
    )?;
    let ppf = PpfParams {
        gain: k.ppf.gain,
        wf_rad_s: k.ppf.wf_rad_s,
        zeta: k.ppf.zeta,
    };
    ppf.validate().map_err(|e| c.err("ppf", e.to_string()))?;
    let hac = HacParams {
        gain_per_s: k.hac.gain_per_s,
        lead_s: k.hac.lead_s,
        lag_s: k.hac.lag_s,
    };
    hac.validate().map_err(|e| c.err("hac", e.to_string()))?;
    c.range("rst.tc_ms", k.rst.tc_ms, 1e-3, 1e4, "ms")?;
    c.range("rst.tf_ms", k.rst.tf_ms, 1e-3, 1e7, "ms")?;

    // Every loop must be stable with margins over the whole static-gain range (eq 14), with
    // the runtime's delays in it (the hold's half sample and the card's one-tick exchange).
    let g = plant_tf(k.alpha0_um_v, &dynamics);
    let rst = design_rst(
        &g.den,
        &g.num,
        k.rst.tc_ms * 1e-3,
        k.rst.tf_ms * 1e-3,
        5000.0,
    )
    .map_err(|e| c.err("rst", e.to_string()))?;
    let tau = loops::runtime_delay_s(tick_s, 1);
    let alphas = [
        k.alpha0_um_v - k.alpha_e_um_v,
        k.alpha0_um_v,
        k.alpha0_um_v + k.alpha_e_um_v,
    ];
    check_loops(&dynamics, alphas, &ppf, &hac, &rst, tick_s, tau)
        .map_err(|r| c.err(r.field, r.problem))?;
    let feedforward = match &k.feedforward {
        None => None,
        Some(f) => Some(feedforward(
            &c.sub("feedforward"),
            f,
            k.alpha0_um_v,
            &dynamics,
            tick_s,
        )?),
    };
    let design = ArmDesignSpec {
        dynamics,
        alpha0_um_v: k.alpha0_um_v,
        alpha_e_um_v: k.alpha_e_um_v,
        ppf,
        hac,
        rst,
        section: c.prefix.clone(),
    };
    Ok(DesignedArm {
        design,
        feedforward,
    })
}

/// One arm's controller from its design: its stroke checked for reach, its no-integral guard,
/// its limits. `name` is the arm's.
pub(super) fn arm_controller(
    d: &ArmDesignSpec,
    feedforward: &Option<FeedforwardSpec>,
    arm: &ArmSpec,
    name: &str,
    safety: &SafetySpec,
    shared: &ControllerConfig,
    tick_s: f64,
) -> Result<ArmControllerParams, FieldError> {
    // The stroke must be reachable inside the voltage limits after any history, or holding an
    // edge saturates: on the branches of the controllers' hysteresis model when there is one,
    // else at the quadrilateral's lowest static gain.
    let model = feedforward.as_ref().and_then(|f| f.arm.hysteresis);
    check_stroke_reach(
        &Checker::new(format!("gripper.{name}")),
        arm,
        match model {
            Some(h) => StrokeModel::Hysteresis(
                h,
                1.0,
                format!(
                    "the controllers' hysteresis model ({}.feedforward.hysteresis)",
                    d.section
                ),
            ),
            None => StrokeModel::Linear(d.alpha0_um_v - d.alpha_e_um_v),
        },
    )?;
    let guard_speed =
        no_integral_speed_um_s(&d.dynamics, safety.stroke_margin_um, shared.max_speed_um_s);
    Ok(ArmControllerParams {
        tick_s,
        alpha0_um_v: d.alpha0_um_v,
        ppf: d.ppf,
        hac: d.hac,
        rst: d.rst.clone(),
        limits: arm.limits,
        guard: no_integral_guard(arm, d.alpha0_um_v + d.alpha_e_um_v, guard_speed),
        bumpless_fade_s: shared.bumpless_fade_ms * 1e-3,
        feedforward: feedforward.as_ref().map(|f| f.arm.clone()),
    })
}

/// A validated feedforward: the arms' parameters and the modes that shape by default.
#[derive(Clone, Debug)]
pub(super) struct FeedforwardSpec {
    pub(super) arm: ArmFeedforwardParams,
    pub(super) default_on: ShapingDefault,
}

pub(super) fn feedforward(
    c: &Checker,
    f: &FeedforwardConfig,
    alpha0_um_v: f64,
    dynamics: &Dynamics,
    tick_s: f64,
) -> Result<FeedforwardSpec, FieldError> {
    let hysteresis = match f.hysteresis {
        HysteresisCompensationConfig::None => None,
        HysteresisCompensationConfig::Coleman {
            a_um_v,
            b_um_v,
            alpha_per_v,
        } => {
            let h = c.sub("hysteresis");
            h.range("a_um_v", a_um_v, 1e-3, 100.0, "um/V")?;
            h.range("b_um_v", b_um_v, 1e-4, 10.0, "um/V")?;
            h.range("alpha_per_v", alpha_per_v, 1e-7, 1.0, "1/V")?;
            Some(HysteresisParams {
                a_um_v,
                b_um_v,
                alpha_per_v,
            })
        }
    };
    let plant =
        InvertedPlant::bare(alpha0_um_v, dynamics).map_err(|e| c.err("hac_lac", e.to_string()))?;
    // Each mode's feedforward is designed here once, so that a config whose feedforward
    // cannot be built (a trajectory too fast for the tick, a non-minimum-phase model) fails
    // before the daemon starts.
    let mode =
        |name: &'static str, m: &FeedforwardModeConfig| -> Result<FeedforwardParams, FieldError> {
            let c = c.sub(name);
            c.range("t5_ms", m.t5_ms, 0.5, 100.0, "ms")?;
            c.range("min_zero_damping", m.min_zero_damping, 0.0, 0.99, "")?;
            c.range("min_mode_damping", m.min_mode_damping, 0.0, 0.99, "")?;
            let params = FeedforwardParams {
                tick_s,
                t5_s: m.t5_ms * 1e-3,
                delay_s: loops::runtime_delay_s(tick_s, 1),
                alpha0_um_v,
                min_zero_damping: m.min_zero_damping,
                min_mode_damping: m.min_mode_damping,
                tracking: m.tracking.into(),
            };
            Feedforward::new(&params, &plant).map_err(|e| c.err("t5_ms", e.to_string()))?;
            Ok(params)
        };
    let arm = ArmFeedforwardParams {
        per_mode: f
            .per_mode()
            .try_map(|_, m| m.map(|(name, m)| mode(name, m)).transpose())?,
        dynamics: *dynamics,
        hysteresis,
    };
    Ok(FeedforwardSpec {
        arm,
        default_on: f
            .per_mode()
            .map(|_, m| m.is_some_and(|(_, m)| m.by_default)),
    })
}

/// The CPUs this process may be pinned to (its affinity mask).
pub(super) fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; sched_getaffinity fills it through a
    // valid pointer of the size given; CPU_ISSET reads inside it.
    unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        if libc::sched_getaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

/// The backend's section: the simulated plant (its converters must carry the gripper's
/// signals), or the card's channels and calibration.
pub(super) fn backend(
    top: &Checker,
    b: &BackendConfig,
    gripper: &GripperSpec,
    safety: &SafetySpec,
    loop_: &LoopSpec,
) -> Result<BackendSpec, FieldError> {
    let tick_s = loop_.tick_s;
    Ok(match b {
        BackendConfig::Sim(sim) => {
            let c = top.sub("backend.Sim");
            let physics = [gripper.arms[0].physics, gripper.arms[1].physics];
            let plant = sim.validate(&c, physics, gripper.rest_gap_um, tick_s)?;
            // The simulated card's converters must carry the gripper's signals.
            for (i, name) in ["left", "right"].iter().enumerate() {
                let a = &gripper.arms[i];
                let reach = a.physics.amplifier_gain * sim.dac.range_v;
                let ac = top.sub(&format!("gripper.{name}"));
                ac.range(
                    "max_v",
                    a.limits.max_v,
                    0.0,
                    reach,
                    "V (the amplifier gain times the simulated DAC range)",
                )?;
                ac.range(
                    "min_v",
                    a.limits.min_v,
                    -reach,
                    0.0,
                    "V (the amplifier gain times the simulated DAC range)",
                )?;
            }
            let adc = sim.adc.range_v;
            let sc = top.sub("safety");
            sc.range(
                "sensor_min_v",
                safety.sensor_min_v,
                -adc,
                adc,
                "V (the simulated ADC range)",
            )?;
            sc.range(
                "sensor_max_v",
                safety.sensor_max_v,
                -adc,
                adc,
                "V (the simulated ADC range)",
            )?;
            BackendSpec::Sim(plant)
        }
        BackendConfig::Comedi(k) => {
            BackendSpec::Comedi(comedi(&top.sub("backend.Comedi"), k, loop_.rate_hz)?)
        }
    })
}
