//! Validation: every check names the field and the problem, and the derived runtime
//! parameters are built here, once, so the daemon never sees an inconsistent config.

use crate::schema::*;
use core::fmt;
use microgrip_control::analysis::is_stable_continuous;
use microgrip_control::arm::{ArmControllerParams, Mode};
use microgrip_control::bezout::{RstDesign, design_rst};
use microgrip_control::models::{
    HacParams, PlantVariant, PpfParams, damped_plant_ss, hac_lac_closed_loop_ss, plant_tf,
};
use microgrip_control::runtime::OutputLimits;
use microgrip_plant_sim::arm::{ArmPlantParams, Converter};
use microgrip_plant_sim::coleman::{ColemanParams, ColemanReading};
use microgrip_plant_sim::gripper::{ContactObject, GripperPlantParams, MAX_CONTACT_LOOP_GAIN};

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

/// A configuration that passed every check, with its derived runtime parameters.
#[derive(Clone, Debug)]
pub struct ValidConfig {
    pub config: Config,
    pub origin: String,
    pub tick_s: f64,
    pub start_mode: Mode,
    pub variant: PlantVariant,
    pub coleman: ColemanReading,
    pub ppf: PpfParams,
    pub hac: HacParams,
    pub rst: RstDesign,
    pub arms: [ArmControllerParams; 2],
    pub plant: GripperPlantParams,
}

struct Checker<'a> {
    file: &'a str,
}

impl Checker<'_> {
    fn err(&self, field: &str, problem: impl Into<String>) -> ConfigError {
        ConfigError {
            file: self.file.to_string(),
            field: field.to_string(),
            problem: problem.into(),
        }
    }

    fn range(&self, field: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<f64, ConfigError> {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(v)
        } else {
            Err(self.err(field, format!("{v} {unit} is outside [{lo}, {hi}] {unit}")))
        }
    }

    fn positive(&self, field: &str, v: f64, unit: &str) -> Result<f64, ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, format!("{v} {unit} must be finite and > 0")))
        }
    }
}

fn arm_limits(
    c: &Checker,
    name: &str,
    a: &ArmConfig,
    dac_range_v: f64,
    tick_s: f64,
) -> Result<OutputLimits, ConfigError> {
    let f = |s: &str| format!("arms.{name}.{s}");
    c.positive(&f("sensor_v_per_um"), a.sensor_v_per_um, "V/um")?;
    c.range(&f("sensor_offset_v"), a.sensor_offset_v, -10.0, 10.0, "V")?;
    c.positive(&f("amplifier_gain"), a.amplifier_gain, "V/V")?;
    c.positive(&f("amplifier_max_v"), a.amplifier_max_v, "V")?;
    let reach = a.amplifier_max_v.min(a.amplifier_gain * dac_range_v);
    c.range(
        &f("max_v"),
        a.max_v,
        0.0,
        reach,
        "V (the amplifier's reach)",
    )?;
    c.range(
        &f("min_v"),
        a.min_v,
        -reach,
        0.0,
        "V (the amplifier's reach)",
    )?;
    if a.max_v <= a.min_v {
        return Err(c.err(&f("max_v"), "must be above min_v"));
    }
    c.positive(&f("slew_v_per_s"), a.slew_v_per_s, "V/s")?;
    c.range(
        &f("min_deflection_um"),
        a.min_deflection_um,
        -50.0,
        0.0,
        "um",
    )?;
    c.range(
        &f("max_deflection_um"),
        a.max_deflection_um,
        0.0,
        50.0,
        "um",
    )?;
    OutputLimits::new(a.min_v, a.max_v, a.slew_v_per_s, tick_s)
        .map_err(|e| c.err(&f("min_v"), e.to_string()))
}

impl Config {
    pub fn validate(self, file: &str) -> Result<ValidConfig, ConfigError> {
        let c = Checker { file };
        let l = &self.loop_;
        if !(1_000..=100_000).contains(&l.rate_hz) {
            return Err(c.err(
                "loop.rate_hz",
                format!("{} Hz is outside [1000, 100000] Hz", l.rate_hz),
            ));
        }
        let tick_s = 1.0 / l.rate_hz as f64;
        if !(1..=99).contains(&l.sched_fifo_priority) {
            return Err(c.err(
                "loop.sched_fifo_priority",
                format!("{} is outside [1, 99]", l.sched_fifo_priority),
            ));
        }
        c.range(
            "loop.spin_margin_us",
            l.spin_margin_us,
            0.0,
            tick_s * 1e6,
            "us (0 to one period)",
        )?;

        let BackendConfig::Sim(sim) = &self.backend;
        let variant: PlantVariant = sim
            .plant
            .parse()
            .map_err(|e: String| c.err("backend.Sim.plant", e))?;
        let coleman: ColemanReading = sim
            .coleman
            .parse()
            .map_err(|e: String| c.err("backend.Sim.coleman", e))?;
        c.positive("backend.Sim.rest_gap_um", sim.rest_gap_um, "um")?;
        c.range("backend.Sim.creep_gain", sim.creep_gain, 0.0, 0.5, "")?;
        c.range(
            "backend.Sim.sensor_noise_rms_um",
            sim.sensor_noise_rms_um,
            0.0,
            1.0,
            "um",
        )?;
        for (field, bits) in [
            ("backend.Sim.dac_bits", sim.dac_bits),
            ("backend.Sim.adc_bits", sim.adc_bits),
        ] {
            if !(8..=24).contains(&bits) {
                return Err(c.err(field, format!("{bits} bits is outside [8, 24]")));
            }
        }
        c.positive("backend.Sim.dac_range_v", sim.dac_range_v, "V")?;
        c.positive("backend.Sim.adc_range_v", sim.adc_range_v, "V")?;

        let k = &self.controller;
        let start_mode: Mode = k
            .start_mode
            .parse()
            .map_err(|e: String| c.err("controller.start_mode", e))?;
        c.positive("controller.alpha0_um_v", k.alpha0_um_v, "um/V")?;
        c.range(
            "controller.alpha_e_um_v",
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
        ppf.validate()
            .map_err(|e| c.err("controller.ppf", e.to_string()))?;
        let hac = HacParams {
            gain_per_s: k.hac.gain_per_s,
            lead_s: k.hac.lead_s,
            lag_s: k.hac.lag_s,
        };
        hac.validate()
            .map_err(|e| c.err("controller.hac", e.to_string()))?;
        c.positive("controller.rst.tc_ms", k.rst.tc_ms, "ms")?;
        c.positive("controller.rst.tf_ms", k.rst.tf_ms, "ms")?;
        c.positive("controller.max_speed_um_s", k.max_speed_um_s, "um/s")?;
        c.positive("controller.bumpless_fade_ms", k.bumpless_fade_ms, "ms")?;

        // The loops must be stable over the whole static-gain range (eq 14).
        let alphas = [
            k.alpha0_um_v - k.alpha_e_um_v,
            k.alpha0_um_v,
            k.alpha0_um_v + k.alpha_e_um_v,
        ];
        for a in alphas {
            if ppf.gain * a >= 1.0 {
                return Err(c.err("controller.ppf.gain", format!("g * alpha = {:.3} >= 1 at alpha = {a} um/V: the positive feedback is statically unstable", ppf.gain * a)));
            }
            let stable = damped_plant_ss(a, variant, &ppf)
                .map(|s| is_stable_continuous(&s.poles()))
                .unwrap_or(false);
            if !stable {
                return Err(c.err(
                    "controller.ppf",
                    format!(
                        "the PPF loop is unstable at alpha = {a} um/V (within alpha0 +- alphaE)"
                    ),
                ));
            }
            let stable = hac_lac_closed_loop_ss(a, variant, &ppf, &hac)
                .map(|s| is_stable_continuous(&s.poles()))
                .unwrap_or(false);
            if !stable {
                return Err(c.err(
                    "controller.hac",
                    format!(
                        "the HAC/LAC loop is unstable at alpha = {a} um/V (within alpha0 +- alphaE)"
                    ),
                ));
            }
        }
        let g = plant_tf(k.alpha0_um_v, variant);
        let rst = design_rst(
            &g.den,
            &g.num,
            k.rst.tc_ms * 1e-3,
            k.rst.tf_ms * 1e-3,
            5000.0,
        )
        .map_err(|e| c.err("controller.rst", e.to_string()))?;

        let limits = [
            arm_limits(&c, "left", &self.arms.left, sim.dac_range_v, tick_s)?,
            arm_limits(&c, "right", &self.arms.right, sim.dac_range_v, tick_s)?,
        ];
        let s = &self.safety;
        c.range(
            "safety.sensor_min_v",
            s.sensor_min_v,
            -sim.adc_range_v,
            sim.adc_range_v,
            "V (the ADC range)",
        )?;
        c.range(
            "safety.sensor_max_v",
            s.sensor_max_v,
            s.sensor_min_v,
            sim.adc_range_v,
            "V (above sensor_min_v, within the ADC range)",
        )?;
        if s.stale_sample_limit == 0 {
            return Err(c.err("safety.stale_sample_limit", "must be >= 1"));
        }
        c.positive("safety.stop_ramp_ms", s.stop_ramp_ms, "ms")?;

        let name = &self.ipc.name;
        if name.is_empty()
            || name.len() > 64
            || !name
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_')
        {
            return Err(c.err(
                "ipc.name",
                format!("{name:?} must be 1-64 characters of [A-Za-z0-9_-]"),
            ));
        }

        let arm_params = |lim: OutputLimits| ArmControllerParams {
            tick_s,
            alpha0_um_v: k.alpha0_um_v,
            ppf,
            hac,
            rst: rst.clone(),
            limits: lim,
            bumpless_fade_s: k.bumpless_fade_ms * 1e-3,
        };
        let arm_plant = |a: &ArmConfig, seed: u64| {
            let mut p = ArmPlantParams::paper_default();
            p.tick_s = tick_s;
            p.variant = variant;
            p.coleman = ColemanParams::paper(coleman);
            p.amplifier_gain = a.amplifier_gain;
            p.amplifier_max_v = a.amplifier_max_v;
            p.dac = Converter {
                bits: sim.dac_bits,
                range_v: sim.dac_range_v,
            };
            p.adc = Converter {
                bits: sim.adc_bits,
                range_v: sim.adc_range_v,
            };
            p.sensor.noise_rms_um = sim.sensor_noise_rms_um;
            p.sensor.v_per_um = a.sensor_v_per_um;
            p.sensor.seed = seed;
            p.creep_gain = sim.creep_gain;
            p
        };
        let object = match sim.object {
            None => None,
            Some(o) => {
                c.positive("backend.Sim.object.width_um", o.width_um, "um")?;
                c.positive(
                    "backend.Sim.object.stiffness_n_per_um",
                    o.stiffness_n_per_um,
                    "N/um",
                )?;
                let gain =
                    2.0 * o.stiffness_n_per_um * microgrip_control::paper::compliance_um_per_n();
                if gain > MAX_CONTACT_LOOP_GAIN {
                    return Err(c.err(
                        "backend.Sim.object.stiffness_n_per_um",
                        format!("{} N/um is too stiff for the simulated contact (2 k s_p = {gain:.3} > {MAX_CONTACT_LOOP_GAIN})", o.stiffness_n_per_um),
                    ));
                }
                Some(ContactObject {
                    width_um: o.width_um,
                    stiffness_n_per_um: o.stiffness_n_per_um,
                })
            }
        };
        let plant = GripperPlantParams {
            arms: [
                arm_plant(&self.arms.left, sim.seed),
                arm_plant(&self.arms.right, sim.seed.wrapping_add(1)),
            ],
            rest_gap_um: sim.rest_gap_um,
            object,
        };
        Ok(ValidConfig {
            tick_s,
            start_mode,
            variant,
            coleman,
            ppf,
            hac,
            arms: [arm_params(limits[0]), arm_params(limits[1])],
            rst,
            plant,
            origin: file.to_string(),
            config: self,
        })
    }
}
