//! The RON schema. Field names carry their units. What the gripper physically is (`gripper`)
//! is apart from how it is reached (`backend`), so one gripper description serves the
//! simulated plant, an emulated card and a real card alike.

pub use microgrip_control::models::DynamicsConfig;
use microgrip_core::{Mode, ModeTable};
pub use microgrip_plant_sim::config::{
    ArmTruthConfig, ConverterConfig, ObjectConfig, PlantModelConfig, SimConfig,
};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    #[serde(rename = "loop")]
    pub loop_: LoopConfig,
    pub gripper: GripperConfig,
    pub backend: BackendConfig,
    pub controller: ControllerConfig,
    pub ipc: IpcConfig,
    pub safety: SafetyConfig,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopConfig {
    pub rate_hz: u32,
    pub cpu: u32,
    pub sched_fifo_priority: u8,
    pub spin_margin_us: f64,
    pub max_consecutive_overruns: u32,
    pub require_realtime: bool,
}

/// The gripper as it physically is: geometry, sensors, amplifiers, and the limits the piezo
/// must never see exceeded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperConfig {
    /// Opening between the jaws with both arms at rest (um).
    pub rest_gap_um: f64,
    pub left: ArmConfig,
    pub right: ArmConfig,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// Calibration: measured volts = sensor_offset_v + sensor_v_per_um * deflection.
    pub sensor_v_per_um: f64,
    pub sensor_offset_v: f64,
    /// Piezo volts per DAQ output volt, and the amplifier's output range.
    pub amplifier_gain: f64,
    pub amplifier_max_v: f64,
    /// Command limits in piezo volts and V/s.
    pub min_v: f64,
    pub max_v: f64,
    pub slew_v_per_s: f64,
    /// Setpoint limits (inward deflection).
    pub min_deflection_um: f64,
    pub max_deflection_um: f64,
}

/// How the gripper is reached.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum BackendConfig {
    /// The in-process simulated plant (the default).
    Sim(SimConfig),
    /// A DAQ card through Comedi (a real card, or the emulated one of `microgrip-card`).
    Comedi(ComediConfig),
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComediConfig {
    /// The device node, e.g. "/dev/comedi0".
    pub device: String,
    /// The sensors: one channel per arm.
    pub analog_input: ComediChannels,
    /// The amplifier inputs: one channel per arm.
    pub analog_output: ComediChannels,
    pub calibration: CalibrationConfig,
    /// When the card converts its inputs.
    pub conversion_clock: ConversionClockConfig,
}

/// When a card converts its analog inputs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ConversionClockConfig {
    /// At each read: an instruction's read converts (a card driven by instructions).
    OnDemand,
    /// On a clock of its own, counted by a counter (`channel` of `subdevice`): a read returns
    /// the latest conversion. At start the backend measures the rate on the counter and
    /// refuses one that is not the loop's (every sample read many times, or conversions lost).
    Counter { subdevice: u32, channel: u32 },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComediChannels {
    pub subdevice: u32,
    pub left_channel: u32,
    pub right_channel: u32,
    pub range: RangeConfig,
    pub aref: ArefConfig,
}

/// A range of the device's table: by index, or the narrowest range that contains
/// `[min_v, max_v]` (resolved at start against the device).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum RangeConfig {
    Index(u32),
    Volts(f64, f64),
}

/// The analog reference (`AREF_*`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ArefConfig {
    Ground,
    Common,
    Diff,
    Other,
}

/// How codes become volts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum CalibrationConfig {
    /// The card's own: its soft-calibration file (the default path of `comedi_soft_calibrate`)
    /// on a soft-calibrated board (start fails if there is none), the range table's linear
    /// conversion on a hardware-calibrated one.
    Auto,
    /// The range table's linear conversion, whatever the board.
    Linear,
    /// A soft-calibration file at this path.
    File(String),
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// "off", "open-loop", "ppf", "hac-lac", "rst".
    pub start_mode: String,
    /// The design model's static gain and its uncertainty radius (eqs 8-10).
    pub alpha0_um_v: f64,
    pub alpha_e_um_v: f64,
    /// The design model's D(s): `Paper("modal")` or identified `Modal([..])`.
    pub dynamics: DynamicsConfig,
    pub ppf: PpfConfig,
    pub hac: HacConfig,
    pub rst: RstConfig,
    pub max_speed_um_s: f64,
    pub bumpless_fade_ms: f64,
    /// The two-degree-of-freedom path (`control/src/feedforward.rs`): `None` (the default,
    /// so that older configs still read), or `Some((..))`.
    #[serde(default)]
    pub feedforward: Option<FeedforwardConfig>,
    /// One arm's own design, replacing the shared one above for that arm (issue #17: the two
    /// arms of one gripper differ): `None` (the default: the arm uses the section's design)
    /// or `Some((..))`, complete in itself.
    #[serde(default)]
    pub left: Option<ArmDesignConfig>,
    #[serde(default)]
    pub right: Option<ArmDesignConfig>,
}

/// What one arm's controllers are designed from and with: its model (static gain and its
/// uncertainty, D(s)), its PPF, HAC and RST, and its feedforward.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmDesignConfig {
    pub alpha0_um_v: f64,
    pub alpha_e_um_v: f64,
    pub dynamics: DynamicsConfig,
    pub ppf: PpfConfig,
    pub hac: HacConfig,
    pub rst: RstConfig,
    /// `None` here means no feedforward for this arm; both arms must agree on having one.
    #[serde(default)]
    pub feedforward: Option<FeedforwardConfig>,
}

impl ControllerConfig {
    /// The design both arms share unless one has its own.
    pub fn shared_design(&self) -> ArmDesignConfig {
        ArmDesignConfig {
            alpha0_um_v: self.alpha0_um_v,
            alpha_e_um_v: self.alpha_e_um_v,
            dynamics: self.dynamics.clone(),
            ppf: self.ppf,
            hac: self.hac,
            rst: self.rst,
            feedforward: self.feedforward,
        }
    }

    /// Arm `i`'s design (0 left, 1 right), and where it is written: `Some("left")` for an
    /// arm's own section, `None` for the shared one.
    pub fn arm_design(&self, i: usize) -> (ArmDesignConfig, Option<&'static str>) {
        let (own, name) = if i == 0 {
            (&self.left, "left")
        } else {
            (&self.right, "right")
        };
        match own {
            Some(d) => (d.clone(), Some(name)),
            None => (self.shared_design(), None),
        }
    }
}

/// A reference trajectory and an approximate inverse of the plant beside the unchanged loops,
/// per mode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedforwardConfig {
    /// The hysteresis both modes' feedforwards compensate: `None`, or `Coleman(..)` (eq. 6 in
    /// piezo volts, with return-point memory).
    pub hysteresis: HysteresisCompensationConfig,
    pub hac_lac: FeedforwardModeConfig,
    pub rst: FeedforwardModeConfig,
}

impl FeedforwardConfig {
    /// Mode `m`'s section and its field's name (for the errors that name it), None for a mode
    /// without one: with `section_mut`, the one place that says which section is which mode's.
    pub fn section(&self, m: Mode) -> Option<(&'static str, &FeedforwardModeConfig)> {
        match m {
            Mode::HacLac => Some(("hac_lac", &self.hac_lac)),
            Mode::Rst => Some(("rst", &self.rst)),
            _ => None,
        }
    }

    pub fn section_mut(&mut self, m: Mode) -> Option<(&'static str, &mut FeedforwardModeConfig)> {
        match m {
            Mode::HacLac => Some(("hac_lac", &mut self.hac_lac)),
            Mode::Rst => Some(("rst", &mut self.rst)),
            _ => None,
        }
    }

    /// The sections as one table indexed by mode.
    pub fn per_mode(&self) -> ModeTable<Option<(&'static str, &FeedforwardModeConfig)>> {
        ModeTable::from_fn(|m| self.section(m))
    }
}

/// One mode's feedforward.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedforwardModeConfig {
    /// `Inverse` (the whole plant inverted behind a binomial trajectory) or `ReferenceModel`
    /// (the two-degree-of-freedom RST's: the plant's zeros kept in the trajectory).
    pub tracking: TrackingConfig,
    /// The trajectory's 5 % settling time.
    pub t5_ms: f64,
    /// The least damping ratio of the inverse's poles (the plant's zeros: its antiresonance).
    pub min_zero_damping: f64,
    /// The least damping ratio of the inverse's zeros (the plant's lightly damped modes).
    pub min_mode_damping: f64,
    /// Whether a motion command with the default shaping goes through the feedforward in this
    /// mode (a command's `shaping: on/off` overrides it).
    pub by_default: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum TrackingConfig {
    Inverse,
    ReferenceModel,
}

impl From<TrackingConfig> for microgrip_control::feedforward::Tracking {
    fn from(t: TrackingConfig) -> Self {
        match t {
            TrackingConfig::Inverse => Self::Inverse,
            TrackingConfig::ReferenceModel => Self::ReferenceModel,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum HysteresisCompensationConfig {
    None,
    Coleman {
        a_um_v: f64,
        b_um_v: f64,
        alpha_per_v: f64,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PpfConfig {
    pub gain: f64,
    pub wf_rad_s: f64,
    pub zeta: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HacConfig {
    pub gain_per_s: f64,
    pub lead_s: f64,
    pub lag_s: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RstConfig {
    pub tc_ms: f64,
    pub tf_ms: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IpcConfig {
    /// Gripper name: services live under `microgrip/<name>/`.
    pub name: String,
    /// Connections (`Gripper::connect`, each `gripctl` call) the daemon's services admit at
    /// once: state subscribers and listeners, command clients. A full house never blocks a
    /// stop: `gripctl stop` falls back to the `stop` event service, which holds no slot.
    #[serde(default = "default_max_clients")]
    pub max_clients: u32,
    /// Telemetry subscribers (recorders) admitted at once. Each one reserves its 256-batch
    /// buffer in the telemetry segment (2.9 MB, locked in RAM with the rest of the daemon).
    #[serde(default = "default_max_recorders")]
    pub max_recorders: u32,
    /// Where the iceoryx2 resources live: `Default` (iceoryx2's own, one user) or
    /// `Dir("/run/microgrip")` (a deployed gripper: only the directory's group may reach it;
    /// docs/deployment.md).
    #[serde(default)]
    pub domain: DomainConfig,
    /// How the IPC thread waits: `Events` (woken by each request, and every millisecond for
    /// state and telemetry) or `Poll(us)` (a fixed poll, the former behaviour, kept to compare).
    #[serde(default)]
    pub wake: WakeConfig,
    /// SCHED_FIFO priority of the IPC thread, below `loop.sched_fifo_priority` (the control
    /// thread always preempts it): woken by a client, it runs at once.
    #[serde(default = "default_ipc_priority")]
    pub sched_fifo_priority: u8,
}

/// The documented default of `ipc.sched_fifo_priority`.
pub const DEFAULT_IPC_PRIORITY: u8 = 70;

fn default_ipc_priority() -> u8 {
    DEFAULT_IPC_PRIORITY
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum WakeConfig {
    #[default]
    Events,
    Poll(u32),
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum DomainConfig {
    #[default]
    Default,
    Dir(String),
}

/// The documented default of `ipc.max_clients`.
pub const DEFAULT_MAX_CLIENTS: u32 = 128;
/// The documented default of `ipc.max_recorders`.
pub const DEFAULT_MAX_RECORDERS: u32 = 8;

fn default_max_clients() -> u32 {
    DEFAULT_MAX_CLIENTS
}

fn default_max_recorders() -> u32 {
    DEFAULT_MAX_RECORDERS
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Valid range of the sensor reading (V); outside it the sample is a fault.
    pub sensor_min_v: f64,
    pub sensor_max_v: f64,
    /// Consecutive bad or missing samples before the outputs are driven safe.
    pub stale_sample_limit: u32,
    /// Ramp time to 0 V on stop and on SIGTERM (at most 5 s: it must end inside the unit's
    /// stop timeout).
    pub stop_ramp_ms: f64,
    /// How far beyond its stroke (`gripper.*.min/max_deflection_um`) an arm may be measured
    /// before the `stroke-exceeded` fault parks the outputs.
    pub stroke_margin_um: f64,
    /// How long a command may stay at a voltage or slew limit before the `saturated` fault
    /// parks the outputs.
    pub saturation_limit_ms: f64,
}
