//! The paper's plant and controllers as continuous-time models (design time).

use crate::check::{Checker, FieldError};
use crate::error::{DesignError, require_finite, require_positive};
use crate::paper;
use crate::poly::Poly;
use crate::ss::StateSpace;
use crate::tf::Tf;
use core::fmt;
use core::str::FromStr;
use serde::{Deserialize, Serialize};

/// Which D(s) to use (see `docs/paper-conventions.md`).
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
                "unknown plant variant {} (expected one of {:?})",
                crate::check::quote(s),
                PlantVariant::NAMES
            )),
        }
    }
}

/// One lightly damped structural mode `k / (1 + 2 zeta s / wn + s^2 / wn^2)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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

/// The structural dynamics D(s) (D(0) = 1): the paper's, or one identified on a rig. Both the
/// simulated plant and the controllers' design model are one of these, so that the simulated
/// truth and the nominal model can differ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Dynamics {
    /// Eq (4): the sum of two modal terms (gains summing to 1).
    Modal([ModalTerm; 2]),
    /// N(s) / M(s), ascending coefficients (eq 5's form).
    Rational { num: [f64; 3], den: [f64; 5] },
}

impl Dynamics {
    /// One of the paper's readings of D(s).
    pub fn paper(v: PlantVariant) -> Dynamics {
        match v {
            PlantVariant::Modal => Dynamics::Modal(modal_terms()),
            PlantVariant::NCorrected => Dynamics::Rational {
                num: paper::eq5_n_corrected(),
                den: paper::EQ5_M,
            },
            PlantVariant::Eq5Printed => Dynamics::Rational {
                num: paper::EQ5_N_PRINTED,
                den: paper::EQ5_M,
            },
        }
    }

    /// Checks the parameters (finite, positive frequencies and damping, unit static gain).
    pub fn validate(&self) -> Result<(), DesignError> {
        match self {
            Dynamics::Modal(terms) => {
                for t in terms {
                    require_finite("dynamics.gain", t.gain)?;
                    require_positive("dynamics.wn_rad_s", t.wn_rad_s)?;
                    require_positive("dynamics.zeta", t.zeta)?;
                    if t.zeta >= 1.0 {
                        return Err(DesignError::InvalidParameter {
                            name: "dynamics.zeta",
                            value: t.zeta,
                            reason: "a structural mode is lightly damped: zeta must be < 1",
                        });
                    }
                }
                let sum: f64 = terms.iter().map(|t| t.gain).sum();
                if (sum - 1.0).abs() > 1e-3 {
                    return Err(DesignError::InvalidParameter {
                        name: "dynamics.gain",
                        value: sum,
                        reason: "the modal gains must sum to 1 (D(0) = 1, eq 2)",
                    });
                }
                Ok(())
            }
            Dynamics::Rational { num, den } => {
                for &c in num.iter().chain(den) {
                    require_finite("dynamics.coefficient", c)?;
                }
                if (num[0] - 1.0).abs() > 1e-9 || (den[0] - 1.0).abs() > 1e-9 {
                    return Err(DesignError::InvalidParameter {
                        name: "dynamics.coefficient",
                        value: num[0],
                        reason: "N(0) and M(0) must be 1 (D(0) = 1, eq 2)",
                    });
                }
                if den[4] <= 0.0 {
                    return Err(DesignError::InvalidParameter {
                        name: "dynamics.den",
                        value: den[4],
                        reason: "M(s) must be of degree 4 with a positive leading coefficient",
                    });
                }
                Ok(())
            }
        }
    }

    /// The same dynamics with every frequency multiplied by `k` (D(s) -> D(s / k)): a plant
    /// whose modes sit `k` times higher, for robustness studies.
    pub fn frequency_scaled(&self, k: f64) -> Dynamics {
        match *self {
            Dynamics::Modal(terms) => Dynamics::Modal(terms.map(|t| ModalTerm {
                wn_rad_s: t.wn_rad_s * k,
                ..t
            })),
            Dynamics::Rational { num, den } => {
                let mut num = num;
                let mut den = den;
                let mut p = 1.0;
                for i in 0..5 {
                    if i < 3 {
                        num[i] /= p;
                    }
                    den[i] /= p;
                    p *= k;
                }
                Dynamics::Rational { num, den }
            }
        }
    }

    pub fn tf(&self) -> Tf {
        match self {
            Dynamics::Modal([m1, m2]) => {
                let t1 = Tf::second_order(m1.gain, m1.wn_rad_s, m1.zeta).expect("validated");
                let t2 = Tf::second_order(m2.gain, m2.wn_rad_s, m2.zeta).expect("validated");
                t1.parallel(&t2)
            }
            Dynamics::Rational { num, den } => {
                Tf::new(Poly::new(num.to_vec()), Poly::new(den.to_vec()))
            }
        }
    }

    /// A well-scaled state space (modal blocks for the modal form).
    pub fn ss(&self) -> StateSpace {
        match self {
            Dynamics::Modal([m1, m2]) => StateSpace::second_order(m1.gain, m1.wn_rad_s, m1.zeta)
                .parallel(&StateSpace::second_order(m2.gain, m2.wn_rad_s, m2.zeta)),
            Dynamics::Rational { .. } => StateSpace::from_tf(&self.tf()).expect("D(s) is proper"),
        }
    }

    /// The modal gains of the modal form (empty for the rational form).
    pub fn modal_gains(&self) -> Vec<f64> {
        match self {
            Dynamics::Modal(terms) => terms.iter().map(|t| t.gain).collect(),
            Dynamics::Rational { .. } => Vec::new(),
        }
    }
}

/// D(s) as a configuration file writes it: one of the paper's readings by name
/// (`Paper("modal")`), or two identified modes (`Modal([(gain: .., wn_rad_s: .., zeta: ..), ..])`,
/// as `microgrip-design identify --out` writes them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum DynamicsConfig {
    Paper(String),
    /// Exactly two modes (eq 4's structure).
    Modal(Vec<ModalTerm>),
}

impl DynamicsConfig {
    /// The validated dynamics; errors name `c`'s field.
    pub fn build(&self, c: &Checker) -> Result<Dynamics, FieldError> {
        let d = match self {
            DynamicsConfig::Paper(name) => Dynamics::paper(
                name.parse::<PlantVariant>()
                    .map_err(|e| c.err("", format!("Paper(..): {e}")))?,
            ),
            DynamicsConfig::Modal(terms) => match terms.as_slice() {
                [a, b] => Dynamics::Modal([*a, *b]),
                _ => {
                    return Err(c.err(
                        "",
                        format!(
                            "Modal([..]) needs exactly two modes (eq 4), not {}",
                            terms.len()
                        ),
                    ));
                }
            },
        };
        d.validate().map_err(|e| c.err("", e.to_string()))?;
        Ok(d)
    }
}

impl From<PlantVariant> for Dynamics {
    fn from(v: PlantVariant) -> Self {
        Dynamics::paper(v)
    }
}

/// D(s) of a paper reading, with D(0) = 1.
pub fn d_tf(v: PlantVariant) -> Tf {
    Dynamics::paper(v).tf()
}

/// D(s) of a paper reading as a state space.
pub fn d_ss(v: PlantVariant) -> StateSpace {
    Dynamics::paper(v).ss()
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
pub fn plant_ss(alpha_um_v: f64, dynamics: &Dynamics) -> StateSpace {
    let mut d = dynamics.ss();
    d.c *= alpha_um_v;
    d.d *= alpha_um_v;
    d.series(&filter_ss())
}

pub fn plant_tf(alpha_um_v: f64, dynamics: &Dynamics) -> Tf {
    Tf::gain(alpha_um_v)
        .series(&dynamics.tf())
        .series(&filter_tf())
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
    dynamics: &Dynamics,
    ppf: &PpfParams,
) -> Result<StateSpace, DesignError> {
    plant_ss(alpha_um_v, dynamics).feedback(&ppf.ss(), 1.0)
}

/// The HAC/LAC tracking loop y/r = L / (1 + L), L = H_L G_d.
pub fn hac_lac_closed_loop_ss(
    alpha_um_v: f64,
    dynamics: &Dynamics,
    ppf: &PpfParams,
    hac: &HacParams,
) -> Result<StateSpace, DesignError> {
    let open = hac
        .ss()
        .series(&damped_plant_ss(alpha_um_v, dynamics, ppf)?);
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
            let d = Dynamics::paper(v);
            let (tf, ss) = (plant_tf(0.064, &d), plant_ss(0.064, &d));
            for w in [1.0, 300.0, 1597.0, 5900.0, 20000.0] {
                let (a, b) = (tf.freq(w), ss.eval(Complex::new(0.0, w), 0));
                assert!((a - b).norm() < 1e-8 * a.norm(), "{v} w={w}: {a} vs {b}");
            }
        }
    }
}

#[cfg(test)]
mod dynamics_tests {
    use super::*;

    #[test]
    fn frequency_scaling_moves_every_pole_and_zero_by_k() {
        for v in [PlantVariant::Modal, PlantVariant::NCorrected] {
            let d = Dynamics::paper(v);
            let s = d.frequency_scaled(1.05);
            let (a, b) = (d.tf(), s.tf());
            for w in [100.0, 1597.1, 3000.0, 5934.1] {
                let (x, y) = (a.freq(w), b.freq(1.05 * w));
                assert!((x - y).norm() < 1e-9 * x.norm(), "{v}: {w}");
            }
            assert!((b.dc_gain() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn validation_refuses_non_physical_dynamics() {
        assert!(Dynamics::paper(PlantVariant::Modal).validate().is_ok());
        let mut t = modal_terms();
        t[0].gain = 0.5;
        assert!(Dynamics::Modal(t).validate().is_err(), "gains sum to 1.39");
        let mut t = modal_terms();
        t[1].zeta = -0.01;
        assert!(Dynamics::Modal(t).validate().is_err());
        let mut t = modal_terms();
        t[1].wn_rad_s = f64::NAN;
        assert!(Dynamics::Modal(t).validate().is_err());
    }
}
