//! The simulated plant as a configuration file describes it: the `backend: Sim(..)` section of
//! microgripd's config, and the card file of `microgrip-card`. Validation names the field and
//! builds the plant's parameters.

use crate::arm::{ArmPlantParams, Converter, SensorParams};
use crate::coleman::{ColemanParams, ColemanReading};
use crate::gripper::{ContactObject, GripperPlantParams, MAX_CONTACT_LOOP_GAIN};
use microgrip_control::check::{Checker, FieldError};
use microgrip_control::models::{Dynamics, DynamicsConfig, ModalTerm};
use microgrip_control::paper;
use serde::{Deserialize, Serialize};

/// What the plant physically is, per arm, as the rig's description gives it (the gripper
/// section of a config): the sensor's scaling and the amplifier.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmPhysics {
    pub sensor_v_per_um: f64,
    pub sensor_offset_v: f64,
    pub amplifier_gain: f64,
    pub amplifier_max_v: f64,
}

/// The simulated truth: structural dynamics, hysteresis, perturbations and disturbances.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantModelConfig {
    /// D(s): `Paper("modal" | "n-corrected" | "eq5-printed")` or `Modal([..])`.
    pub dynamics: DynamicsConfig,
    /// Eq (6) reading: "default", "as-printed".
    pub coleman: String,
    /// Multiplies the static gain of the simulated truth (1 = nominal; 1.05 is a plant 5 %
    /// stiffer in gain than the controllers' model).
    pub gain_scale: f64,
    /// Multiplies every modal frequency of the simulated truth (1 = nominal).
    pub frequency_scale: f64,
    pub creep_gain: f64,
    pub sensor_noise_rms_um: f64,
    pub seed: u64,
    pub object: Option<ObjectConfig>,
    /// How one arm's truth departs from the shared one above (issue #17: fabrication spreads
    /// the two arms of one gripper apart): `None` (the default: as above) or `Some((..))`.
    #[serde(default)]
    pub left: Option<ArmTruthConfig>,
    #[serde(default)]
    pub right: Option<ArmTruthConfig>,
}

/// One arm's truth, as factors on top of the shared plant (1 = as shared). RON writes each
/// pair as a tuple: `mode_frequency_scales: (1.05, 0.95)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmTruthConfig {
    /// Multiplies this arm's static gain, its hysteresis loop with it (on top of
    /// `gain_scale`).
    pub gain_scale: f64,
    /// Multiply the frequencies of the first and the second mode (on top of
    /// `frequency_scale`; modal dynamics only).
    pub mode_frequency_scales: [f64; 2],
    /// Multiply the damping ratios of the first and the second mode (modal dynamics only).
    pub mode_damping_scales: [f64; 2],
    /// The sensor's true V/um against the calibration the gripper section gives (1 = as
    /// calibrated; 1.1 reads 10 % more deflection than there is; -1 a sensor wired reversed).
    pub sensor_scale: f64,
    /// A third structural mode beside eq (4)'s two, `Some((gain: .., wn_rad_s: .., zeta: ..))`
    /// in parallel with D(s) (its gain adds to the static gain): a plant the method's model
    /// cannot hold, which commissioning must find and refuse when it sits near the first mode.
    #[serde(default)]
    pub extra_mode: Option<ModalTerm>,
}

impl ArmTruthConfig {
    /// The shared truth, unchanged.
    pub const AS_SHARED: ArmTruthConfig = ArmTruthConfig {
        gain_scale: 1.0,
        mode_frequency_scales: [1.0, 1.0],
        mode_damping_scales: [1.0, 1.0],
        sensor_scale: 1.0,
        extra_mode: None,
    };

    fn validate(&self, c: &Checker, dynamics: &Dynamics) -> Result<(), FieldError> {
        c.range("gain_scale", self.gain_scale, 0.5, 2.0, "")?;
        for (i, k) in self.mode_frequency_scales.iter().enumerate() {
            c.range(&format!("mode_frequency_scales[{i}]"), *k, 0.5, 2.0, "")?;
        }
        for (i, k) in self.mode_damping_scales.iter().enumerate() {
            c.range(&format!("mode_damping_scales[{i}]"), *k, 0.1, 10.0, "")?;
        }
        // Negative: the sensor's wiring reversed (what commissioning must refuse).
        c.range(
            "sensor_scale",
            self.sensor_scale.abs(),
            0.5,
            2.0,
            "(its magnitude)",
        )?;
        if let Some(m) = self.extra_mode {
            c.range("extra_mode.gain", m.gain, 1e-3, 1.0, "")?;
            c.range("extra_mode.wn_rad_s", m.wn_rad_s, 100.0, 50_000.0, "rad/s")?;
            c.range("extra_mode.zeta", m.zeta, 1e-3, 1.0, "")?;
        }
        let per_mode =
            self.mode_frequency_scales != [1.0, 1.0] || self.mode_damping_scales != [1.0, 1.0];
        if per_mode && !matches!(dynamics, Dynamics::Modal(_)) {
            return Err(c.err(
                "mode_frequency_scales",
                "per-mode factors need modal dynamics (`dynamics: Modal([..])` or `Paper(\"modal\")`)",
            ));
        }
        Ok(())
    }

    /// `dynamics` with this arm's modes.
    fn apply(&self, dynamics: Dynamics) -> Dynamics {
        match dynamics {
            Dynamics::Modal(terms) => {
                let mut out = terms;
                for (i, t) in out.iter_mut().enumerate() {
                    t.wn_rad_s *= self.mode_frequency_scales[i];
                    t.zeta *= self.mode_damping_scales[i];
                }
                Dynamics::Modal(out)
            }
            rational => rational,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectConfig {
    pub width_um: f64,
    pub stiffness_n_per_um: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConverterConfig {
    pub bits: u32,
    pub range_v: f64,
}

/// microgripd's `backend: Sim(..)`: the plant and the simulated card's converters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    pub plant: PlantModelConfig,
    pub dac: ConverterConfig,
    pub adc: ConverterConfig,
}

fn converter(c: &Checker, name: &str, v: &ConverterConfig) -> Result<Converter, FieldError> {
    let c = c.sub(name);
    c.int_range("bits", v.bits, 8, 24, "bits")?;
    c.range("range_v", v.range_v, 0.1, 100.0, "V")?;
    Ok(Converter {
        bits: v.bits,
        range_v: v.range_v,
    })
}

impl PlantModelConfig {
    /// The plant of both arms. `c` is the section's checker; the converters are the card's.
    pub fn validate(
        &self,
        c: &Checker,
        arms: [ArmPhysics; 2],
        rest_gap_um: f64,
        tick_s: f64,
        dac: Converter,
        adc: Converter,
    ) -> Result<GripperPlantParams, FieldError> {
        let dynamics = self.dynamics.build(&c.sub("dynamics"))?;
        let coleman: ColemanReading = self.coleman.parse().map_err(|e| c.err("coleman", e))?;
        // A plant more than a factor of two off its model is not a perturbation.
        c.range("gain_scale", self.gain_scale, 0.5, 2.0, "")?;
        c.range("frequency_scale", self.frequency_scale, 0.5, 2.0, "")?;
        c.range("creep_gain", self.creep_gain, 0.0, 0.5, "")?;
        c.range(
            "sensor_noise_rms_um",
            self.sensor_noise_rms_um,
            0.0,
            1.0,
            "um",
        )?;
        let object = match self.object {
            None => None,
            Some(o) => {
                c.range("object.width_um", o.width_um, 1e-3, 1e4, "um")?;
                c.range(
                    "object.stiffness_n_per_um",
                    o.stiffness_n_per_um,
                    0.0,
                    1e3,
                    "N/um",
                )?;
                let gain = 2.0 * o.stiffness_n_per_um * paper::compliance_um_per_n();
                if gain > MAX_CONTACT_LOOP_GAIN {
                    return Err(c.err(
                        "object.stiffness_n_per_um",
                        format!(
                            "{} N/um is too stiff for the simulated contact (2 k s_p = {gain:.3} > {MAX_CONTACT_LOOP_GAIN})",
                            o.stiffness_n_per_um
                        ),
                    ));
                }
                Some(ContactObject {
                    width_um: o.width_um,
                    stiffness_n_per_um: o.stiffness_n_per_um,
                })
            }
        };
        let truths = [
            self.left.unwrap_or(ArmTruthConfig::AS_SHARED),
            self.right.unwrap_or(ArmTruthConfig::AS_SHARED),
        ];
        for (name, t) in ["left", "right"].iter().zip(&truths) {
            t.validate(&c.sub(name), &dynamics)?;
            let d = t.apply(dynamics.frequency_scaled(self.frequency_scale));
            d.validate()
                .map_err(|e| c.err(name, format!("this arm's modes are not a plant: {e}")))?;
        }
        let arm = |a: &ArmPhysics, seed: u64, t: &ArmTruthConfig| ArmPlantParams {
            tick_s,
            dynamics: t.apply(dynamics.frequency_scaled(self.frequency_scale)),
            coleman: ColemanParams::paper(coleman),
            gain_scale: self.gain_scale * t.gain_scale,
            extra_mode: t.extra_mode,
            amplifier_gain: a.amplifier_gain,
            amplifier_max_v: a.amplifier_max_v,
            dac,
            adc,
            sensor: SensorParams {
                resolution_um: paper::SENSOR_RESOLUTION_UM,
                noise_rms_um: self.sensor_noise_rms_um,
                v_per_um: a.sensor_v_per_um * t.sensor_scale,
                offset_v: a.sensor_offset_v,
                seed,
            },
            compliance_um_per_n: paper::compliance_um_per_n(),
            creep_gain: self.creep_gain,
            creep_tau_s: paper::CREEP_TIME_CONSTANT_S,
        };
        Ok(GripperPlantParams {
            arms: [
                arm(&arms[0], self.seed, &truths[0]),
                arm(&arms[1], self.seed.wrapping_add(1), &truths[1]),
            ],
            rest_gap_um,
            object,
        })
    }
}

impl SimConfig {
    /// The simulated plant behind simulated converters, at the loop's tick.
    pub fn validate(
        &self,
        c: &Checker,
        arms: [ArmPhysics; 2],
        rest_gap_um: f64,
        tick_s: f64,
    ) -> Result<GripperPlantParams, FieldError> {
        let dac = converter(c, "dac", &self.dac)?;
        let adc = converter(c, "adc", &self.adc)?;
        self.plant
            .validate(&c.sub("plant"), arms, rest_gap_um, tick_s, dac, adc)
    }
}

/// One arm of the emulated card: its channels and the physics behind them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardArmConfig {
    /// Analog-input channel (subdevice 0) that carries this arm's sensor.
    pub ai_channel: u32,
    /// Analog-output channel (subdevice 1) that drives this arm's amplifier.
    pub ao_channel: u32,
    pub sensor_v_per_um: f64,
    pub sensor_offset_v: f64,
    pub amplifier_gain: f64,
    pub amplifier_max_v: f64,
}

/// `microgrip-card`'s configuration: the device it emulates and the plant behind it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardConfig {
    /// The device path the interposer answers for (e.g. `/dev/comedi0`).
    pub device: String,
    /// The card's own conversion clock (Hz), independent of the host's loop.
    pub rate_hz: u32,
    pub rest_gap_um: f64,
    pub left: CardArmConfig,
    pub right: CardArmConfig,
    pub plant: PlantModelConfig,
}

/// A validated card configuration.
#[derive(Clone, Debug)]
pub struct CardSpec {
    pub device: String,
    pub rate_hz: u32,
    pub ai_channels: [u32; 2],
    pub ao_channels: [u32; 2],
    pub plant: GripperPlantParams,
}

impl CardConfig {
    pub fn validate(&self) -> Result<CardSpec, FieldError> {
        let c = Checker::new("");
        if !self.device.starts_with('/') || self.device.len() > 200 {
            return Err(c.err("device", "must be an absolute path of at most 200 bytes"));
        }
        c.int_range("rate_hz", self.rate_hz, 1_000, 200_000, "Hz")?;
        c.range("rest_gap_um", self.rest_gap_um, 1.0, 1e4, "um")?;
        let mut physics = [None, None];
        for (i, (name, a)) in [("left", &self.left), ("right", &self.right)]
            .iter()
            .enumerate()
        {
            let c = Checker::new(*name);
            c.int_range(
                "ai_channel",
                a.ai_channel,
                0,
                crate::card::AI_CHANNELS - 1,
                "",
            )?;
            c.int_range(
                "ao_channel",
                a.ao_channel,
                0,
                crate::card::AO_CHANNELS - 1,
                "",
            )?;
            c.range("sensor_v_per_um", a.sensor_v_per_um, 1e-3, 100.0, "V/um")?;
            c.range("sensor_offset_v", a.sensor_offset_v, -10.0, 10.0, "V")?;
            c.range("amplifier_gain", a.amplifier_gain, 0.1, 1000.0, "V/V")?;
            c.range("amplifier_max_v", a.amplifier_max_v, 1.0, 1000.0, "V")?;
            physics[i] = Some(ArmPhysics {
                sensor_v_per_um: a.sensor_v_per_um,
                sensor_offset_v: a.sensor_offset_v,
                amplifier_gain: a.amplifier_gain,
                amplifier_max_v: a.amplifier_max_v,
            });
        }
        if self.left.ai_channel == self.right.ai_channel {
            return Err(c.err("right.ai_channel", "both arms read the same channel"));
        }
        if self.left.ao_channel == self.right.ao_channel {
            return Err(c.err("right.ao_channel", "both arms drive the same channel"));
        }
        // The card's own converters are the emulated board's; the plant's are ideal.
        let ideal = Converter {
            bits: 0,
            range_v: crate::card::ANALOG_MAX_V,
        };
        let plant = self.plant.validate(
            &c.sub("plant"),
            [physics[0].expect("set"), physics[1].expect("set")],
            self.rest_gap_um,
            1.0 / (self.rate_hz as f64 * crate::card::SUBSTEPS as f64),
            ideal,
            ideal,
        )?;
        Ok(CardSpec {
            device: self.device.clone(),
            rate_hz: self.rate_hz,
            ai_channels: [self.left.ai_channel, self.right.ai_channel],
            ao_channels: [self.left.ao_channel, self.right.ao_channel],
            plant,
        })
    }
}
