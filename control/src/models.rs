//! The paper's plant and controllers as continuous-time models (design time).

use crate::error::{DesignError, require_finite, require_positive};
use crate::paper;
use crate::poly::Poly;
use crate::ss::StateSpace;
use crate::tf::Tf;
use core::fmt;
use core::str::FromStr;

/// Which D(s) to use (see `paper-conventions.md`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PlantVariant {
    /// Eq (4) modal form with Table I and k2 from N_c (the default).
    #[default]
    Modal,
    /// N_c(s) / M(s): eq (5) with the numerator corrected.
    NCorrected,
    /// Eq (5) exactly as printed (the misprint; antiresonance above mode 2).
    Eq5Printed,
}

impl PlantVariant {
    pub const NAMES: [&'static str; 3] = ["modal", "n-corrected", "eq5-printed"];

    pub fn name(self) -> &'static str {
        match self {
            PlantVariant::Modal => "modal",
            PlantVariant::NCorrected => "n-corrected",
            PlantVariant::Eq5Printed => "eq5-printed",
        }
    }
}

impl fmt::Display for PlantVariant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for PlantVariant {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "modal" => Ok(PlantVariant::Modal),
            "n-corrected" => Ok(PlantVariant::NCorrected),
            "eq5-printed" => Ok(PlantVariant::Eq5Printed),
            _ => Err(format!(
                "unknown plant variant {s:?} (expected one of {:?})",
                PlantVariant::NAMES
            )),
        }
    }
}

/// One lightly damped structural mode `k / (1 + 2 zeta s / wn + s^2 / wn^2)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModalTerm {
    pub gain: f64,
    pub wn_rad_s: f64,
    pub zeta: f64,
}

/// The two modal terms of eq (4) with Table I.
pub fn modal_terms() -> [ModalTerm; 2] {
    let k2 = paper::modal_k2();
    [
        ModalTerm {
            gain: 1.0 - k2,
            wn_rad_s: paper::MODE1_WN_RAD_S,
            zeta: paper::MODE1_ZETA,
        },
        ModalTerm {
            gain: k2,
            wn_rad_s: paper::MODE2_WN_RAD_S,
            zeta: paper::MODE2_ZETA,
        },
    ]
}

/// D(s), with D(0) = 1.
pub fn d_tf(v: PlantVariant) -> Tf {
    match v {
        PlantVariant::Modal => {
            let [m1, m2] = modal_terms();
            let t1 = Tf::second_order(m1.gain, m1.wn_rad_s, m1.zeta).expect("Table I");
            let t2 = Tf::second_order(m2.gain, m2.wn_rad_s, m2.zeta).expect("Table I");
            t1.parallel(&t2)
        }
        PlantVariant::NCorrected => Tf::new(
            Poly::new(paper::eq5_n_corrected().to_vec()),
            Poly::new(paper::EQ5_M.to_vec()),
        ),
        PlantVariant::Eq5Printed => Tf::new(
            Poly::new(paper::EQ5_N_PRINTED.to_vec()),
            Poly::new(paper::EQ5_M.to_vec()),
        ),
    }
}

/// D(s) as a well-scaled state space (modal blocks for the modal form).
pub fn d_ss(v: PlantVariant) -> StateSpace {
    match v {
        PlantVariant::Modal => {
            let [m1, m2] = modal_terms();
            StateSpace::second_order(m1.gain, m1.wn_rad_s, m1.zeta)
                .parallel(&StateSpace::second_order(m2.gain, m2.wn_rad_s, m2.zeta))
        }
        _ => StateSpace::from_tf(&d_tf(v)).expect("D(s) is proper"),
    }
}

/// F(s), eq (1): two identical Sallen-Key sections.
pub fn filter_tf() -> Tf {
    let (wn, zeta) = paper::filter_section();
    let s = Tf::second_order(1.0, wn, zeta).expect("Fig. 5 components");
    s.series(&s)
}

pub fn filter_ss() -> StateSpace {
    let (wn, zeta) = paper::filter_section();
    let s = StateSpace::second_order(1.0, wn, zeta);
    s.series(&s)
}

/// G(s) = alpha D(s) F(s) (eq 11) as a state space, input U (V), output y_m (um).
pub fn plant_ss(alpha_um_v: f64, v: PlantVariant) -> StateSpace {
    let mut d = d_ss(v);
    d.c *= alpha_um_v;
    d.d *= alpha_um_v;
    d.series(&filter_ss())
}

pub fn plant_tf(alpha_um_v: f64, v: PlantVariant) -> Tf {
    Tf::gain(alpha_um_v).series(&d_tf(v)).series(&filter_tf())
}

/// PPF parameters of eq (13).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PpfParams {
    pub gain: f64,
    pub wf_rad_s: f64,
    pub zeta: f64,
}

impl Default for PpfParams {
    fn default() -> Self {
        PpfParams {
            gain: paper::PPF_GAIN,
            wf_rad_s: paper::PPF_WF_RAD_S,
            zeta: paper::PPF_ZETA,
        }
    }
}

impl PpfParams {
    pub fn validate(&self) -> Result<(), DesignError> {
        require_positive("ppf.gain", self.gain)?;
        require_positive("ppf.wf_rad_s", self.wf_rad_s)?;
        require_positive("ppf.zeta", self.zeta)?;
        Ok(())
    }

    /// K(s) = +g / (1 + 2 xi_f s / w_f + s^2 / w_f^2), fed back positively: u = v + K y.
    pub fn tf(&self) -> Tf {
        Tf::second_order(self.gain, self.wf_rad_s, self.zeta).expect("validated")
    }

    pub fn ss(&self) -> StateSpace {
        StateSpace::second_order(self.gain, self.wf_rad_s, self.zeta)
    }

    pub fn den_ascending(&self) -> [f64; 3] {
        [
            1.0,
            2.0 * self.zeta / self.wf_rad_s,
            1.0 / (self.wf_rad_s * self.wf_rad_s),
        ]
    }
}

/// HAC parameters of eq (16): H_L(s) = k (1/s) (1 + lead s) / (1 + lag s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HacParams {
    pub gain_per_s: f64,
    pub lead_s: f64,
    pub lag_s: f64,
}

impl Default for HacParams {
    fn default() -> Self {
        HacParams {
            gain_per_s: paper::HAC_GAIN_PER_S,
            lead_s: paper::HAC_LEAD_S,
            lag_s: paper::HAC_LAG_S,
        }
    }
}

impl HacParams {
    pub fn validate(&self) -> Result<(), DesignError> {
        require_positive("hac.gain_per_s", self.gain_per_s)?;
        require_finite("hac.lead_s", self.lead_s)?;
        require_positive("hac.lag_s", self.lag_s)?;
        if self.lead_s < 0.0 {
            return Err(DesignError::InvalidParameter {
                name: "hac.lead_s",
                value: self.lead_s,
                reason: "must be >= 0",
            });
        }
        Ok(())
    }

    pub fn tf(&self) -> Tf {
        Tf::new(
            Poly::new(vec![self.gain_per_s, self.gain_per_s * self.lead_s]),
            Poly::new(vec![0.0, 1.0, self.lag_s]),
        )
    }

    pub fn ss(&self) -> StateSpace {
        StateSpace::from_tf(&self.tf()).expect("proper")
    }
}

/// G_d = G / (1 - K G): the plant damped by the PPF (positive feedback), input v, output y_m.
pub fn damped_plant_ss(
    alpha_um_v: f64,
    v: PlantVariant,
    ppf: &PpfParams,
) -> Result<StateSpace, DesignError> {
    plant_ss(alpha_um_v, v).feedback(&ppf.ss(), 1.0)
}

/// The HAC/LAC tracking loop y/r = L / (1 + L), L = H_L G_d.
pub fn hac_lac_closed_loop_ss(
    alpha_um_v: f64,
    v: PlantVariant,
    ppf: &PpfParams,
    hac: &HacParams,
) -> Result<StateSpace, DesignError> {
    let open = hac.ss().series(&damped_plant_ss(alpha_um_v, v, ppf)?);
    open.feedback(&StateSpace::gain(1.0), -1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Complex;

    #[test]
    fn filter_section_matches_the_conventions_note() {
        let (wn, zeta) = paper::filter_section();
        assert!((wn - 6630.2).abs() < 0.05, "{wn}");
        assert!((zeta - 0.6856).abs() < 5e-5, "{zeta}");
        let att_db = -20.0
            * filter_tf()
                .freq(2.0 * core::f64::consts::PI * 10e3)
                .norm()
                .log10();
        assert!((att_db - 78.1).abs() < 0.05, "{att_db}");
    }

    #[test]
    fn modal_and_corrected_forms_agree_within_0_2_db() {
        let (a, b) = (d_tf(PlantVariant::Modal), d_tf(PlantVariant::NCorrected));
        for i in 0..400 {
            let w = 10.0 * 1000f64.powf(i as f64 / 399.0);
            let db = 20.0 * (a.freq(w).norm() / b.freq(w).norm()).log10();
            assert!(db.abs() < 0.2, "w={w}: {db} dB");
        }
        let k2 = paper::modal_k2();
        assert!((k2 - 0.8904).abs() < 5e-5, "{k2}");
    }

    #[test]
    fn antiresonances_of_the_variants() {
        // Corrected: between the modes at 1685 rad/s; printed: above mode 2 at 6661 rad/s.
        let zeros = |v| {
            d_tf(v)
                .zeros()
                .iter()
                .map(|z: &Complex| z.norm())
                .fold(0.0f64, f64::max)
        };
        assert!((zeros(PlantVariant::NCorrected) - 1685.0).abs() < 1.0);
        assert!((zeros(PlantVariant::Eq5Printed) - 6661.0).abs() < 1.0);
        let modal = zeros(PlantVariant::Modal);
        assert!(
            modal > paper::MODE1_WN_RAD_S && modal < paper::MODE2_WN_RAD_S,
            "{modal}"
        );
    }

    #[test]
    fn state_space_and_tf_forms_agree() {
        for v in [
            PlantVariant::Modal,
            PlantVariant::NCorrected,
            PlantVariant::Eq5Printed,
        ] {
            let (tf, ss) = (plant_tf(0.064, v), plant_ss(0.064, v));
            for w in [1.0, 300.0, 1597.0, 5900.0, 20000.0] {
                let (a, b) = (tf.freq(w), ss.eval(Complex::new(0.0, w), 0));
                assert!((a - b).norm() < 1e-8 * a.norm(), "{v} w={w}: {a} vs {b}");
            }
        }
    }
}
