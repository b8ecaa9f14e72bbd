//! The schema before the gripper/backend split (kept only to recognize such a file and say
//! what moved where).

#![allow(dead_code)]

use serde::Deserialize;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegacyConfig {
    #[serde(rename = "loop")]
    pub loop_: LoopConfig,
    pub backend: BackendConfig,
    pub arms: ArmsConfig,
    pub controller: ControllerConfig,
    pub ipc: IpcConfig,
    pub safety: SafetyConfig,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopConfig {
    pub rate_hz: u32,
    pub cpu: u32,
    pub sched_fifo_priority: u8,
    pub spin_margin_us: f64,
    pub max_consecutive_overruns: u32,
    pub require_realtime: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub enum BackendConfig {
    /// The in-process simulated plant.
    Sim(SimConfig),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// D(s) variant: "modal", "n-corrected", "eq5-printed".
    pub plant: String,
    /// Eq (6) reading: "default", "as-printed".
    pub coleman: String,
    pub rest_gap_um: f64,
    pub creep_gain: f64,
    pub sensor_noise_rms_um: f64,
    pub seed: u64,
    pub object: Option<ObjectConfig>,
    pub dac_bits: u32,
    pub dac_range_v: f64,
    pub adc_bits: u32,
    pub adc_range_v: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectConfig {
    pub width_um: f64,
    pub stiffness_n_per_um: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmsConfig {
    pub left: ArmConfig,
    pub right: ArmConfig,
}

#[derive(Deserialize)]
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

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// "off", "open-loop", "ppf", "hac-lac", "rst".
    pub start_mode: String,
    pub alpha0_um_v: f64,
    pub alpha_e_um_v: f64,
    pub ppf: PpfConfig,
    pub hac: HacConfig,
    pub rst: RstConfig,
    pub max_speed_um_s: f64,
    pub bumpless_fade_ms: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PpfConfig {
    pub gain: f64,
    pub wf_rad_s: f64,
    pub zeta: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HacConfig {
    pub gain_per_s: f64,
    pub lead_s: f64,
    pub lag_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RstConfig {
    pub tc_ms: f64,
    pub tf_ms: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IpcConfig {
    /// Gripper name: services live under `microgrip/<name>/`.
    pub name: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Valid range of the sensor reading (V); outside it the sample is a fault.
    pub sensor_min_v: f64,
    pub sensor_max_v: f64,
    /// Consecutive bad or missing samples before the outputs are driven safe.
    pub stale_sample_limit: u32,
    /// Ramp time to 0 V on stop and on SIGTERM.
    pub stop_ramp_ms: f64,
}
