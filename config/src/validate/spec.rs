//! The validated configuration's types: what the daemon and the tools read ([`Spec`] and its
//! sections), and the error that names the file, the field and the problem.

use crate::schema::*;
use core::fmt;
use microgrip_control::arm::{ArmController, ArmControllerDesign, ArmControllerParams, Mode};
use microgrip_control::bezout::RstDesign;
use microgrip_control::error::DesignError;
use microgrip_control::models::{Dynamics, HacParams, PpfParams};
use microgrip_control::runtime::OutputLimits;
use microgrip_core::{ArmLoop, ArmLoopParams, ModeTable};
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

/// Per mode: does a motion command with the default shaping use the feedforward? (false for
/// a mode without one). `ArmLoopParams::shaped_by_default` takes it as it is.
pub type ShapingDefault = ModeTable<bool>;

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
                shaped_by_default: self.shaping_default,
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

/// The longest stop ramp a configuration may ask for (ms): it must end well inside the
/// systemd unit's stop timeout (`TimeoutStopSec=10` in config/microgripd.service).
pub const MAX_STOP_RAMP_MS: f64 = 5_000.0;

/// Whether validation checks the controllers against the simulated plant's truth.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TruthChecks {
    Check,
    /// Only for a config that is about to be commissioned (its controllers replaced).
    Skip,
}
