//! Validation: every check names the field and the problem, and the runtime parameters are
//! derived here, once, into a [`Spec`]: the daemon's only source of configuration.

use crate::schema::*;
use core::fmt;
use microgrip_control::arm::{
    ArmController, ArmControllerDesign, ArmControllerParams, ArmFeedforwardParams, Mode,
    NoIntegralGuard,
};
use microgrip_control::bezout::{RstDesign, design_rst};
use microgrip_control::check::{Checker, FieldError, quote, short};
use microgrip_control::error::DesignError;
use microgrip_control::feedforward::FeedforwardDesign;
use microgrip_control::feedforward::{Feedforward, FeedforwardParams, InvertedPlant};
use microgrip_control::hysteresis::HysteresisParams;
use microgrip_control::loops;
use microgrip_control::models::{Dynamics, HacParams, PpfParams, plant_tf};
use microgrip_control::runtime::OutputLimits;
use microgrip_core::{ArmLoop, ArmLoopCommand, ArmLoopParams};
use microgrip_plant_sim::config::ArmPhysics;
use microgrip_plant_sim::gripper::GripperPlantParams;
use microgrip_wire::services::check_gripper_name;

/// A configuration problem: which file, which field (dotted path), what is wrong.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConfigError {
    pub file: String,
    pub field: String,
    pub problem: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.field.is_empty() {
            write!(f, "{}: {}", self.file, self.problem)
        } else {
            write!(f, "{}: field `{}`: {}", self.file, self.field, self.problem)
        }
    }
}

impl std::error::Error for ConfigError {}

impl ConfigError {
    pub fn at(file: &str, e: FieldError) -> ConfigError {
        ConfigError {
            file: file.to_string(),
            field: e.field,
            problem: e.problem,
        }
    }
}

/// The loop's timing and real-time set-up.
#[derive(Clone, Debug, PartialEq)]
pub struct LoopSpec {
    pub rate_hz: u32,
    pub period_ns: i64,
    pub tick_s: f64,
    pub cpu: u32,
    pub sched_fifo_priority: u8,
    pub spin_ns: i64,
    pub max_consecutive_overruns: u32,
    pub require_realtime: bool,
}

/// One arm: its physics (sensor, amplifier) and its limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmSpec {
    pub physics: ArmPhysics,
    pub limits: OutputLimits,
    pub min_deflection_um: f64,
    pub max_deflection_um: f64,
}

impl ArmSpec {
    /// Deflection (um) -> the sensor's volts at the card's input.
    #[inline(always)]
    pub fn adc_v(&self, deflection_um: f64) -> f64 {
        deflection_um * self.physics.sensor_v_per_um + self.physics.sensor_offset_v
    }

    /// Measured volts at the card's input -> deflection (um).
    #[inline(always)]
    pub fn deflection_um(&self, adc_v: f64) -> f64 {
        (adc_v - self.physics.sensor_offset_v) / self.physics.sensor_v_per_um
    }

    /// Piezo volts -> volts at the card's output.
    #[inline(always)]
    pub fn dac_v(&self, piezo_v: f64) -> f64 {
        piezo_v / self.physics.amplifier_gain
    }
}

/// The gripper: geometry and both arms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GripperSpec {
    pub rest_gap_um: f64,
    pub arms: [ArmSpec; 2],
}

impl GripperSpec {
    /// The opening between the jaws for the arms' inward deflections: the one place this
    /// geometry is written.
    #[inline(always)]
    pub fn opening_um(&self, deflections_um: [f64; 2]) -> f64 {
        self.rest_gap_um - deflections_um[0] - deflections_um[1]
    }

    /// The symmetric deflections that give `opening_um`.
    pub fn deflections_for(&self, opening_um: f64) -> [f64; 2] {
        let d = (self.rest_gap_um - opening_um) / 2.0;
        [d, d]
    }
}

/// How the gripper is reached, validated. (Built once at start; the size difference between
/// the variants costs nothing.)
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum BackendSpec {
    Sim(GripperPlantParams),
    Comedi(ComediSpec),
}

impl BackendSpec {
    pub fn name(&self) -> &'static str {
        match self {
            BackendSpec::Sim(_) => "sim",
            BackendSpec::Comedi(_) => "comedi",
        }
    }
}

/// A Comedi range as asked for (resolved against the device at start).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RangeSelect {
    Index(u32),
    /// The narrowest range containing `[min_v, max_v]`.
    Volts(f64, f64),
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelsSpec {
    /// The config section, for messages (`backend.Comedi.analog_input`).
    pub field: &'static str,
    pub subdevice: u32,
    pub channels: [u32; 2],
    pub range: RangeSelect,
    /// `AREF_*` value.
    pub aref: u32,
}

#[derive(Clone, Debug, PartialEq)]
pub enum CalibrationSpec {
    Auto,
    Linear,
    File(String),
}

#[derive(Clone, Debug, PartialEq)]
pub struct ComediSpec {
    pub device: String,
    pub analog_input: ChannelsSpec,
    pub analog_output: ChannelsSpec,
    pub calibration: CalibrationSpec,
    pub conversion_clock: ConversionClockConfig,
    /// The loop's rate (Hz): what a card's own conversion clock must run at.
    pub loop_rate_hz: u32,
}

/// One arm's design model and the loops designed on it.
#[derive(Clone, Debug)]
pub struct ArmDesignSpec {
    pub dynamics: Dynamics,
    pub alpha0_um_v: f64,
    pub alpha_e_um_v: f64,
    pub ppf: PpfParams,
    pub hac: HacParams,
    pub rst: RstDesign,
    /// Where it is written: `controller` (shared) or `controller.left` / `controller.right`.
    pub section: String,
}

/// The controllers of both arms and their design models (left, right: issue #17, the arms
/// of one gripper differ).
#[derive(Clone, Debug)]
pub struct ControllerSpec {
    pub start_mode: Mode,
    pub designs: [ArmDesignSpec; 2],
    pub arms: [ArmControllerParams; 2],
    pub max_speed_um_s: f64,
    /// The modes whose motion commands go through the feedforward by default.
    pub shaping_default: ShapingDefault,
}

/// Per mode: does a motion command with the default shaping use the feedforward?
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ShapingDefault {
    pub hac_lac: bool,
    pub rst: bool,
}

impl ShapingDefault {
    pub fn for_mode(&self, m: Mode) -> bool {
        match m {
            Mode::HacLac => self.hac_lac,
            Mode::Rst => self.rst,
            _ => false,
        }
    }

    /// The same, as the table `ArmLoopParams::shaped_by_default` (indexed by mode code).
    pub fn table(&self) -> [bool; Mode::ALL.len()] {
        Mode::ALL.map(|m| self.for_mode(m))
    }
}

impl ControllerSpec {
    /// Arm `i`'s loop (0 left, 1 right), started in `start_mode`: the one per-tick sequence
    /// that the daemon, the validation and the tests run (`microgrip-core`'s `ArmLoop`).
    pub fn arm_loop(
        &self,
        i: usize,
        gripper: &GripperSpec,
        start_mode: Mode,
    ) -> Result<ArmLoop, DesignError> {
        let p = &self.arms[i];
        let stroke = &gripper.arms[i];
        Ok(ArmLoop::new(
            ArmController::new(p)?,
            ArmLoopParams {
                tick_s: p.tick_s,
                max_speed_um_s: self.max_speed_um_s,
                min_deflection_um: stroke.min_deflection_um,
                max_deflection_um: stroke.max_deflection_um,
                shaped_by_default: self.shaping_default.table(),
                start_mode,
            },
        )?)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct IpcSpec {
    pub name: String,
    pub domain: microgrip_wire::domain::Domain,
    pub wake: WakeConfig,
    pub sched_fifo_priority: u8,
    pub max_clients: u32,
    pub max_recorders: u32,
}

/// The most connections a config may admit (each costs a few kB of shared memory per service).
pub const MAX_IPC_CLIENTS: u32 = 1024;
/// The most recorders a config may admit (each reserves 2.9 MB of locked telemetry buffer).
pub const MAX_IPC_RECORDERS: u32 = 64;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetySpec {
    pub sensor_min_v: f64,
    pub sensor_max_v: f64,
    pub stale_sample_limit: u32,
    pub stop_ramp_ticks: u64,
    pub stroke_margin_um: f64,
    pub saturation_limit_ticks: u32,
}

/// A configuration that passed every check, with everything derived from it.
#[derive(Clone, Debug)]
pub struct Spec {
    /// The file it came from (for messages).
    pub origin: String,
    /// The configuration as written.
    pub config: Config,
    pub loop_: LoopSpec,
    pub gripper: GripperSpec,
    pub backend: BackendSpec,
    pub controller: ControllerSpec,
    pub ipc: IpcSpec,
    pub safety: SafetySpec,
}

impl Spec {
    pub fn tick_s(&self) -> f64 {
        self.loop_.tick_s
    }

    /// The simulated plant, when the backend is the simulation.
    pub fn sim_plant(&self) -> Option<&GripperPlantParams> {
        match &self.backend {
            BackendSpec::Sim(p) => Some(p),
            BackendSpec::Comedi(_) => None,
        }
    }

    /// The same spec serving another gripper name (only the name is checked again).
    pub fn with_name(mut self, name: &str, origin: &str) -> Result<Spec, ConfigError> {
        check_gripper_name(name).map_err(|problem| ConfigError {
            file: origin.to_string(),
            field: "ipc.name".into(),
            problem,
        })?;
        self.ipc.name = name.to_string();
        self.config.ipc.name = name.to_string();
        self.origin = origin.to_string();
        Ok(self)
    }
}

fn arm(c: &Checker, a: &ArmConfig, tick_s: f64) -> Result<ArmSpec, FieldError> {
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

fn channels(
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

fn comedi(c: &Checker, k: &ComediConfig, loop_rate_hz: u32) -> Result<ComediSpec, FieldError> {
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

fn controller(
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
    let mut designs: Vec<(ArmDesignSpec, Option<FeedforwardSpec>)> = Vec::with_capacity(2);
    let mut arms = Vec::with_capacity(2);
    for (i, name) in ["left", "right"].iter().enumerate() {
        let (config, own) = k.arm_design(i);
        // An arm's own section is checked under its own name (`controller.left.ppf`), the
        // shared one under the section's (`controller.ppf`), so that a message names the
        // field as it is written; the shared one is designed once.
        let d = match (own, designs.first()) {
            (None, Some(first)) if first.0.section == c.prefix => first.clone(),
            (None, _) => design(c, &config, tick_s)?,
            (Some(n), _) => design(&c.sub(n), &config, tick_s)?,
        };
        arms.push(arm_controller(
            &d.0,
            &d.1,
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
        .map(|(_, f)| f.as_ref().map(|f| f.default_on))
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
        .map(|(d, _)| d)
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

fn describe_shaping(s: Option<ShapingDefault>) -> String {
    match s {
        None => "none".into(),
        Some(d) => format!(
            "one, by default in hac-lac {} and in rst {}",
            d.hac_lac, d.rst
        ),
    }
}

/// A design: its model checked, its loops checked with margins over its static-gain range,
/// its feedforward built. `c` names the section the design is written in.
fn design(
    c: &Checker,
    k: &ArmDesignConfig,
    tick_s: f64,
) -> Result<(ArmDesignSpec, Option<FeedforwardSpec>), FieldError> {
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
        .map_err(|(field, problem)| c.err(field, problem))?;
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
    Ok((design, feedforward))
}

/// One arm's controller from its design: its stroke checked for reach, its no-integral guard,
/// its limits. `name` is the arm's.
fn arm_controller(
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

/// What a stroke's reach is checked on.
enum StrokeModel {
    /// A hysteresis model with its static gain's scale, and what it is (for the message).
    Hysteresis(HysteresisParams, f64, String),
    /// A linear static gain (um/V): the quadrilateral's lowest, `alpha0 - alphaE`.
    Linear(f64),
}

/// The stroke's edges must be held inside the voltage limits after any history: on the worst
/// branches of the hysteresis (`microgrip_control::reach`), or at the lowest static gain. The
/// message names the field, the voltage the worst branch needs, and the stroke that fits.
fn check_stroke_reach(c: &Checker, a: &ArmSpec, model: StrokeModel) -> Result<(), FieldError> {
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
fn no_integral_guard(a: &ArmSpec, steep_um_v: f64, speed_um_s: f64) -> NoIntegralGuard {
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
fn no_integral_speed_um_s(d: &Dynamics, margin_um: f64, max_speed_um_s: f64) -> f64 {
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

/// A validated feedforward: the arms' parameters and the modes that shape by default.
#[derive(Clone, Debug)]
struct FeedforwardSpec {
    arm: ArmFeedforwardParams,
    default_on: ShapingDefault,
}

fn feedforward(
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
        hac_lac: mode("hac_lac", &f.hac_lac)?,
        rst: mode("rst", &f.rst)?,
        dynamics: *dynamics,
        hysteresis,
    };
    Ok(FeedforwardSpec {
        arm,
        default_on: ShapingDefault {
            hac_lac: f.hac_lac.by_default,
            rst: f.rst.by_default,
        },
    })
}

/// Checks the three loops a controller closes (PPF, HAC/LAC, RST) on a plant of `dynamics` at
/// each static gain of `alphas` (um/V), with the runtime's delay `tau_s`. On failure: the
/// controller field at fault (under `controller.`) and the problem.
fn check_loops(
    dynamics: &Dynamics,
    alphas: [f64; 3],
    ppf: &PpfParams,
    hac: &HacParams,
    rst: &RstDesign,
    tick_s: f64,
    tau_s: f64,
) -> Result<(), (&'static str, String)> {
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
            return Err((
                "ppf.gain",
                format!(
                    "g * alpha = {:.3} >= 1 at alpha = {a:.4} um/V: the positive feedback is statically unstable",
                    ppf.gain * a
                ),
            ));
        }
        // The PPF loop's own gain crossings (around the damped mode) carry no phase margin
        // meaning; its gain margin is the distance to its static and spillover limits.
        let l = loops::check_ppf(a, dynamics, ppf, tick_s, tau_s);
        if !l.holds(loops::MIN_PPF_GAIN_MARGIN_DB, -180.0) {
            return Err(("ppf", format!("the PPF loop is {}", verdict(&l, None))));
        }
        // The tracking loops: the design margins, or the field at fault and the verdict.
        let tracking = |field: &'static str, name: &str, l: &loops::LoopCheck| {
            if l.holds(loops::MIN_GAIN_MARGIN_DB, loops::MIN_PHASE_MARGIN_DEG) {
                Ok(())
            } else {
                let v = verdict(l, Some(loops::MIN_PHASE_MARGIN_DEG));
                Err((field, format!("the {name} loop is {v}")))
            }
        };
        tracking(
            "hac",
            "HAC/LAC",
            &loops::check_hac_lac(a, dynamics, ppf, hac, tick_s, tau_s),
        )?;
        let l = loops::check_rst(a, dynamics, rst, tick_s, tau_s)
            .map_err(|e| ("rst", e.to_string()))?;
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
fn check_shaped_moves_on_the_simulated_plant(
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
fn check_loops_on_the_simulated_plant(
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
            |(field, problem)| {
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

/// The longest stop ramp a configuration may ask for (ms): it must end well inside the
/// systemd unit's stop timeout (`TimeoutStopSec=10` in config/microgripd.service).
pub const MAX_STOP_RAMP_MS: f64 = 5_000.0;

/// The CPUs this process may be pinned to (its affinity mask).
fn allowed_cpus() -> Vec<usize> {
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

/// Whether validation checks the controllers against the simulated plant's truth.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TruthChecks {
    Check,
    /// Only for a config that is about to be commissioned (its controllers replaced).
    Skip,
}

impl Config {
    pub fn validate(self, file: &str) -> Result<Spec, ConfigError> {
        self.validate_with(file, TruthChecks::Check)
    }

    pub fn validate_with(self, file: &str, truth: TruthChecks) -> Result<Spec, ConfigError> {
        self.checked(truth)
            .map_err(|e| ConfigError::at(file, e))
            .map(|(parts, config)| Spec {
                origin: file.to_string(),
                config,
                loop_: parts.0,
                gripper: parts.1,
                backend: parts.2,
                controller: parts.3,
                ipc: parts.4,
                safety: parts.5,
            })
    }

    #[allow(clippy::type_complexity)]
    fn checked(
        self,
        truth: TruthChecks,
    ) -> Result<
        (
            (
                LoopSpec,
                GripperSpec,
                BackendSpec,
                ControllerSpec,
                IpcSpec,
                SafetySpec,
            ),
            Config,
        ),
        FieldError,
    > {
        let top = Checker::new("");
        let c = top.sub("loop");
        let l = &self.loop_;
        c.int_range("rate_hz", l.rate_hz, 1_000, 100_000, "Hz")?;
        let tick_s = 1.0 / l.rate_hz as f64;
        c.int_range("sched_fifo_priority", l.sched_fifo_priority, 1, 99, "")?;
        c.range(
            "spin_margin_us",
            l.spin_margin_us,
            0.0,
            tick_s * 1e6,
            "us (0 to one period)",
        )?;
        c.int_range(
            "max_consecutive_overruns",
            l.max_consecutive_overruns,
            0,
            1_000_000,
            "periods",
        )?;
        let cpus = allowed_cpus();
        if !cpus.is_empty() && !cpus.contains(&(l.cpu as usize)) {
            return Err(c.err(
                "cpu",
                format!(
                    "CPU {} is not available to this process (allowed: {})",
                    l.cpu,
                    cpus.iter()
                        .map(|c| c.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
        let loop_ = LoopSpec {
            rate_hz: l.rate_hz,
            period_ns: (1e9 / l.rate_hz as f64).round() as i64,
            tick_s,
            cpu: l.cpu,
            sched_fifo_priority: l.sched_fifo_priority,
            spin_ns: (l.spin_margin_us * 1e3).round() as i64,
            max_consecutive_overruns: l.max_consecutive_overruns,
            require_realtime: l.require_realtime,
        };

        let c = top.sub("gripper");
        let g = &self.gripper;
        c.range("rest_gap_um", g.rest_gap_um, 1.0, 1e4, "um")?;
        let gripper = GripperSpec {
            rest_gap_um: g.rest_gap_um,
            arms: [
                arm(&c.sub("left"), &g.left, tick_s)?,
                arm(&c.sub("right"), &g.right, tick_s)?,
            ],
        };

        let s = &self.safety;
        let c = top.sub("safety");
        c.range("sensor_min_v", s.sensor_min_v, -100.0, 100.0, "V")?;
        c.range("sensor_max_v", s.sensor_max_v, -100.0, 100.0, "V")?;
        if s.sensor_max_v <= s.sensor_min_v {
            return Err(c.err(
                "sensor_max_v",
                format!(
                    "{} V must be above sensor_min_v ({} V)",
                    s.sensor_max_v, s.sensor_min_v
                ),
            ));
        }
        c.int_range(
            "stale_sample_limit",
            s.stale_sample_limit,
            1,
            100_000,
            "ticks",
        )?;
        c.range(
            "stop_ramp_ms",
            s.stop_ramp_ms,
            1.0,
            MAX_STOP_RAMP_MS,
            "ms (it must end inside the unit's stop timeout)",
        )?;
        c.range("stroke_margin_um", s.stroke_margin_um, 0.0, 10.0, "um")?;
        c.range(
            "saturation_limit_ms",
            s.saturation_limit_ms,
            1.0,
            10_000.0,
            "ms",
        )?;
        for (name, a) in ["left", "right"].iter().zip(&gripper.arms) {
            let ac = top.sub(&format!("gripper.{name}"));
            // The sensor must show the stroke with its margin, so that the stroke fault, not
            // the sensor's range, catches an arm beyond it.
            let (lo_um, hi_um) = (
                a.min_deflection_um - s.stroke_margin_um,
                a.max_deflection_um + s.stroke_margin_um,
            );
            let (v_lo, v_hi) = (a.adc_v(lo_um), a.adc_v(hi_um));
            let (v_lo, v_hi) = (v_lo.min(v_hi), v_lo.max(v_hi));
            if v_lo < s.sensor_min_v || v_hi > s.sensor_max_v {
                return Err(ac.err(
                    "sensor_v_per_um",
                    format!(
                        "{} V/um (offset {} V) puts the stroke with its margin ({lo_um} to {hi_um} um) at {v_lo:.3} to {v_hi:.3} V, outside safety.sensor_min_v..sensor_max_v = {} to {} V",
                        short(a.physics.sensor_v_per_um),
                        a.physics.sensor_offset_v,
                        s.sensor_min_v,
                        s.sensor_max_v
                    ),
                ));
            }
            let slew = a.limits.max_step_v / tick_s;
            // The stop ramp must be able to reach 0 V in its time at the slew limit.
            let swing = a.limits.max_v.max(-a.limits.min_v);
            let need = swing / (s.stop_ramp_ms * 1e-3);
            if slew < need * (1.0 - 1e-9) {
                return Err(ac.err(
                    "slew_v_per_s",
                    format!(
                        "{slew} V/s cannot ramp {swing} V to 0 V within safety.stop_ramp_ms = {} ms (it needs at least {need} V/s)",
                        s.stop_ramp_ms
                    ),
                ));
            }
            // A full swing at the slew limit must not count as saturation.
            let full_swing_ms = (a.limits.max_v - a.limits.min_v) / slew * 1e3;
            if s.saturation_limit_ms < 2.0 * full_swing_ms {
                return Err(c.err(
                    "saturation_limit_ms",
                    format!(
                        "{} ms is shorter than twice the {name} arm's full swing at its slew limit ({full_swing_ms:.2} ms)",
                        s.saturation_limit_ms
                    ),
                ));
            }
        }
        let safety = SafetySpec {
            sensor_min_v: s.sensor_min_v,
            sensor_max_v: s.sensor_max_v,
            stale_sample_limit: s.stale_sample_limit,
            stop_ramp_ticks: (s.stop_ramp_ms * 1e-3 / tick_s).ceil() as u64,
            stroke_margin_um: s.stroke_margin_um,
            saturation_limit_ticks: (s.saturation_limit_ms * 1e-3 / tick_s).ceil() as u32,
        };

        let backend = match &self.backend {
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
        };

        let controller = controller(
            &top.sub("controller"),
            &self.controller,
            &gripper,
            &safety,
            tick_s,
        )?;
        if let (BackendSpec::Sim(plant), BackendConfig::Sim(sim), TruthChecks::Check) =
            (&backend, &self.backend, truth)
        {
            check_loops_on_the_simulated_plant(
                &top.sub("backend.Sim.plant"),
                &sim.plant,
                plant,
                &gripper,
                &controller,
                tick_s,
            )?;
            check_shaped_moves_on_the_simulated_plant(
                &sim.plant,
                plant,
                &gripper,
                &controller,
                &safety,
            )?;
        }
        check_gripper_name(&self.ipc.name).map_err(|p| top.err("ipc.name", p))?;
        let ic = top.sub("ipc");
        let domain = match &self.ipc.domain {
            DomainConfig::Default => microgrip_wire::domain::Domain::Default,
            DomainConfig::Dir(d) => {
                let ok = d.starts_with('/')
                    && d.len() <= 128
                    && d.chars()
                        .all(|c| c.is_ascii_alphanumeric() || "/-_.".contains(c))
                    && !d.split('/').any(|part| part == "..");
                if !ok {
                    return Err(ic.err(
                        "domain",
                        format!(
                            "Dir({}) must be an absolute path of at most 128 characters of [A-Za-z0-9/_.-] without ..",
                            quote(d)
                        ),
                    ));
                }
                microgrip_wire::domain::Domain::Dir(d.into())
            }
        };
        ic.int_range(
            "sched_fifo_priority",
            self.ipc.sched_fifo_priority,
            1,
            self.loop_.sched_fifo_priority.saturating_sub(1).max(1),
            "(below loop.sched_fifo_priority)",
        )?;
        if self.ipc.sched_fifo_priority >= self.loop_.sched_fifo_priority {
            return Err(ic.err(
                "sched_fifo_priority",
                format!(
                    "{} must be below loop.sched_fifo_priority ({}): the IPC thread must never preempt the control thread",
                    self.ipc.sched_fifo_priority, self.loop_.sched_fifo_priority
                ),
            ));
        }
        if let WakeConfig::Poll(us) = self.ipc.wake {
            ic.int_range("wake", us, 50, 10_000, "us (Poll)")?;
        }
        let ipc = IpcSpec {
            name: self.ipc.name.clone(),
            domain,
            wake: self.ipc.wake,
            sched_fifo_priority: self.ipc.sched_fifo_priority,
            max_clients: ic.int_range(
                "max_clients",
                self.ipc.max_clients,
                1,
                MAX_IPC_CLIENTS,
                "",
            )?,
            max_recorders: ic.int_range(
                "max_recorders",
                self.ipc.max_recorders,
                1,
                MAX_IPC_RECORDERS,
                "",
            )?,
        };
        Ok(((loop_, gripper, backend, controller, ipc, safety), self))
    }
}
