//! One simulated arm: DAC -> amplifier x50 (saturating) -> Coleman H_i(U) -> D(s)
//! (+ contact force s_p D F_m, + creep) -> F(s) -> laser sensor -> ADC.

use crate::coleman::{ColemanParams, ColemanReading};
use crate::hysteresis::Hysteresis;
use crate::lti::DiscreteLti;
use crate::noise::SplitMix64;
use microgrip_control::models::{Dynamics, ModalTerm, PlantVariant, filter_ss};
use microgrip_control::paper;
use microgrip_control::ss::StateSpace;

pub use microgrip_comedi_abi::round_half_even;

/// A symmetric converter of `bits` over `+-range_v` (bipolar, mid-tread). `bits == 0` is an
/// ideal converter that only clips to the range: the plant behind an emulated card, whose
/// converters are the card's own.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Converter {
    pub bits: u32,
    pub range_v: f64,
}

impl Converter {
    pub fn lsb_v(&self) -> f64 {
        2.0 * self.range_v / (1u64 << self.bits) as f64
    }

    /// The voltage the converter represents for `v`: clipped to the range, rounded to a code.
    #[inline(always)]
    pub fn quantize(&self, v: f64) -> f64 {
        if self.bits == 0 {
            return v.clamp(-self.range_v, self.range_v);
        }
        let lsb = self.lsb_v();
        let max_code = ((1u64 << (self.bits - 1)) - 1) as f64;
        let code = round_half_even(v / lsb).clamp(-max_code - 1.0, max_code);
        code * lsb
    }
}

/// The laser displacement sensor (Keyence in the paper).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorParams {
    /// Resolution (section III.A: 0.01 um).
    pub resolution_um: f64,
    /// RMS of the additive noise (0 disables it).
    pub noise_rms_um: f64,
    /// Analog output scaling (V per um) and offset (V): output = offset + v_per_um * y.
    pub v_per_um: f64,
    pub offset_v: f64,
    pub seed: u64,
}

/// Everything that defines one simulated arm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmPlantParams {
    pub tick_s: f64,
    /// D(s) of the simulated truth.
    pub dynamics: Dynamics,
    pub coleman: ColemanParams,
    /// Multiplies the hysteresis output: a plant whose static gain is off the nominal one
    /// (1 = the model as identified).
    pub gain_scale: f64,
    /// A structural mode beside D(s)'s, in parallel with it (None: D alone).
    pub extra_mode: Option<ModalTerm>,
    /// Amplifier ratio (x50) and its output saturation (piezo volts).
    pub amplifier_gain: f64,
    pub amplifier_max_v: f64,
    pub dac: Converter,
    pub adc: Converter,
    pub sensor: SensorParams,
    /// Compliance s_p of eq (2) (um/N).
    pub compliance_um_per_n: f64,
    /// Creep: fraction of the hysteresis output that drifts in with `creep_tau_s` (an
    /// assumption: the paper shows creep in Fig. 6 but gives no gain).
    pub creep_gain: f64,
    pub creep_tau_s: f64,
}

impl ArmPlantParams {
    /// The paper's arm at 20 kHz with the default readings.
    pub fn paper_default() -> Self {
        ArmPlantParams {
            tick_s: 1.0 / paper::SAMPLE_RATE_HZ,
            dynamics: Dynamics::paper(PlantVariant::Modal),
            coleman: ColemanParams::paper(ColemanReading::AmplifierInputVolts),
            gain_scale: 1.0,
            extra_mode: None,
            amplifier_gain: paper::AMPLIFIER_GAIN,
            amplifier_max_v: paper::PIEZO_VOLTAGE_MAX_V,
            dac: Converter {
                bits: 16,
                range_v: 10.0,
            },
            adc: Converter {
                bits: 16,
                range_v: 10.0,
            },
            sensor: SensorParams {
                resolution_um: paper::SENSOR_RESOLUTION_UM,
                noise_rms_um: 0.0,
                v_per_um: 0.5,
                offset_v: 0.0,
                seed: 1,
            },
            compliance_um_per_n: paper::compliance_um_per_n(),
            creep_gain: 0.05,
            creep_tau_s: paper::CREEP_TIME_CONSTANT_S,
        }
    }
}

/// What the sensor chain shows at one sampling instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmReading {
    /// ADC reading (V), what a DAQ card returns.
    pub adc_v: f64,
    /// The same in um through the sensor scaling (before ADC quantization).
    pub measured_um: f64,
    /// True tip deflection (um, inward positive), unfiltered and noise-free.
    pub true_um: f64,
}

#[derive(Clone, Debug)]
pub struct ArmPlant {
    p: ArmPlantParams,
    coleman: Hysteresis,
    creep_um: f64,
    creep_decay: f64,
    lti: DiscreteLti<8>,
    /// The extra mode then F(s): 2 + 4 states.
    extra: Option<DiscreteLti<6>>,
    rng: SplitMix64,
    piezo_v: f64,
}

impl ArmPlant {
    pub fn new(p: ArmPlantParams) -> Self {
        // D then F, one 8-state system, exact ZOH at the tick: the hysteresis output is
        // piecewise constant between DAC updates, so the discretization is exact.
        let d = p.dynamics.ss();
        let sys = d.series(&filter_ss());
        let sysd = sys.c2d_zoh(p.tick_s);
        let mut c_true = vec![0.0; 8];
        for (j, v) in c_true.iter_mut().enumerate().take(d.order()) {
            *v = d.c[(0, j)];
        }
        let c_meas: Vec<f64> = (0..8).map(|j| sys.c[(0, j)]).collect();
        let extra = p.extra_mode.map(|m| {
            let mode = StateSpace::second_order(m.gain, m.wn_rad_s, m.zeta);
            let sys = mode.series(&filter_ss());
            let c_true: Vec<f64> = (0..6)
                .map(|j| if j < 2 { mode.c[(0, j)] } else { 0.0 })
                .collect();
            let c_meas: Vec<f64> = (0..6).map(|j| sys.c[(0, j)]).collect();
            DiscreteLti::from_discrete(&sys.c2d_zoh(p.tick_s), &c_true, &c_meas, 2)
        });
        ArmPlant {
            extra,
            coleman: Hysteresis::new(p.coleman.into()),
            creep_um: 0.0,
            creep_decay: (-p.tick_s / p.creep_tau_s).exp(),
            lti: DiscreteLti::from_discrete(&sysd, &c_true, &c_meas, d.order()),
            rng: SplitMix64::new(p.sensor.seed),
            piezo_v: 0.0,
            p,
        }
    }

    pub fn params(&self) -> &ArmPlantParams {
        &self.p
    }

    pub fn true_deflection_um(&self) -> f64 {
        self.lti.true_output() + self.extra.as_ref().map_or(0.0, |e| e.true_output())
    }

    pub fn piezo_v(&self) -> f64 {
        self.piezo_v
    }

    pub fn hysteresis_um(&self) -> f64 {
        self.coleman.output_um()
    }

    /// The piezo's hysteresis model, its memory of reversals included.
    pub fn hysteresis(&self) -> &Hysteresis {
        &self.coleman
    }

    /// Samples the sensor chain now (draws the noise of this instant).
    #[inline]
    pub fn read(&mut self) -> ArmReading {
        let s = &self.p.sensor;
        let mut y =
            self.lti.measured_output() + self.extra.as_ref().map_or(0.0, |e| e.measured_output());
        if s.noise_rms_um > 0.0 {
            y += s.noise_rms_um * self.rng.gaussian();
        }
        let y = round_half_even(y / s.resolution_um) * s.resolution_um;
        ArmReading {
            adc_v: self.p.adc.quantize(s.offset_v + y * s.v_per_um),
            measured_um: y,
            true_um: self.true_deflection_um(),
        }
    }

    /// A DAQ card's exchange at a sampling instant: samples the sensor chain here, then applies
    /// `dac_v` until the next instant (the card converts its inputs at the clock edge and its
    /// outputs change after them). A command computed from this tick's sample is written at
    /// the next exchange and shows in the sample after that: the loop's delay is the tick's
    /// exchange plus the hold's half tick (`microgrip_control::loops::runtime_delay_s(.., 1)`),
    /// which the loops' validation and the feedforward's reference delay assume.
    #[inline]
    pub fn exchange(&mut self, dac_v: f64, force_n: f64) -> ArmReading {
        let r = self.read();
        self.write(dac_v, force_n);
        r
    }

    /// Applies DAC voltage `dac_v` for one tick with contact force `force_n` (pushing the
    /// arm outward), and advances the plant to the next sampling instant.
    #[inline]
    pub fn write(&mut self, dac_v: f64, force_n: f64) {
        let u = (self.p.dac.quantize(dac_v) * self.p.amplifier_gain)
            .clamp(-self.p.amplifier_max_v, self.p.amplifier_max_v);
        self.piezo_v = u;
        let h = self.coleman.step(u) * self.p.gain_scale;
        // Creep drifts in with a 180 s time constant; D(s) is 1 at those frequencies, so
        // adding it at D's input equals adding it at the tip.
        self.creep_um =
            self.creep_decay * self.creep_um + (1.0 - self.creep_decay) * self.p.creep_gain * h;
        let input_um = h + self.creep_um - self.p.compliance_um_per_n * force_n;
        self.lti.step(input_um);
        if let Some(e) = self.extra.as_mut() {
            e.step(input_um);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converter_quantizes_and_clips() {
        let c = Converter {
            bits: 16,
            range_v: 10.0,
        };
        assert!((c.lsb_v() - 20.0 / 65536.0).abs() < 1e-15);
        assert_eq!(c.quantize(100.0), 32767.0 * c.lsb_v());
        assert_eq!(c.quantize(-100.0), -10.0);
        assert!((c.quantize(1.0) - 1.0).abs() <= c.lsb_v() / 2.0);
    }

    #[test]
    fn static_gain_in_the_linear_region_is_near_b() {
        // From the demagnetized rest, a small step's gain lies within the paper's static-gain
        // range alpha0 +- alphaE (eq 14: 0.0518 to 0.0762 um/V).
        let mut arm = ArmPlant::new(ArmPlantParams {
            creep_gain: 0.0,
            ..ArmPlantParams::paper_default()
        });
        let rest = arm.read().true_um;
        for _ in 0..20_000 {
            arm.write(0.1, 0.0); // 5 V piezo
        }
        let r = arm.read();
        assert!((arm.piezo_v() - 5.0).abs() < 0.01, "{}", arm.piezo_v());
        let gain = (r.true_um - rest) / arm.piezo_v();
        let (lo, hi) = (
            paper::ALPHA0_UM_V - paper::ALPHA_E_UM_V,
            paper::ALPHA0_UM_V + paper::ALPHA_E_UM_V,
        );
        assert!(gain > lo && gain < hi, "{gain}");
        assert!((r.measured_um - r.true_um).abs() < 0.011);
    }

    #[test]
    fn amplifier_saturates_at_100_v() {
        let mut arm = ArmPlant::new(ArmPlantParams::paper_default());
        arm.write(5.0, 0.0);
        assert_eq!(arm.piezo_v(), 100.0);
        arm.write(-9.0, 0.0);
        assert_eq!(arm.piezo_v(), -100.0);
    }

    #[test]
    fn force_pushes_the_tip_outward_by_the_compliance() {
        let mut arm = ArmPlant::new(ArmPlantParams {
            creep_gain: 0.0,
            ..ArmPlantParams::paper_default()
        });
        for _ in 0..20_000 {
            arm.write(0.0, 0.1);
        }
        // The tip gives way by s_p F from where the hysteresis holds it.
        let want = arm.hysteresis_um() - 0.1 * paper::compliance_um_per_n();
        assert!(
            (arm.true_deflection_um() - want).abs() < 1e-6,
            "{} vs {want}",
            arm.true_deflection_um()
        );
    }
}
