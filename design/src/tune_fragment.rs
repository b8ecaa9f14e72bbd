//! One arm's design section of a config (`left: Some((..))` / `right: Some((..))` in
//! `controller: (..)`), as `microgrip-design tune --out` writes it from the automatic design.

use microgrip_config::{
    ArmDesignConfig, DynamicsConfig, FeedforwardConfig, HacConfig, PpfConfig, RstConfig,
};
use microgrip_control::autotune::{ArmModel, ArmTuning};
use microgrip_control::models::{Dynamics, PlantVariant};

/// The arm's design: its model with the automatic PPF, HAC and RST horizons, and the given
/// feedforward. `dynamics_name` is the model's name (one of the paper's readings is written
/// by name when the model is it).
pub fn arm_design(
    m: &ArmModel,
    dynamics_name: &str,
    t: &ArmTuning,
    feedforward: Option<FeedforwardConfig>,
) -> Result<ArmDesignConfig, String> {
    // The paper's readings by name when the model is one of them; identified modes as they are.
    let dynamics = match dynamics_name.parse::<PlantVariant>() {
        Ok(v) if Dynamics::paper(v) == m.dynamics => DynamicsConfig::Paper(v.name().into()),
        _ => match m.dynamics {
            Dynamics::Modal(terms) => DynamicsConfig::Modal(terms.to_vec()),
            Dynamics::Rational { .. } => {
                return Err(
                    "the model's D(s) is neither modal nor one of the paper's readings: no config can name it"
                        .into(),
                );
            }
        },
    };
    Ok(ArmDesignConfig {
        alpha0_um_v: m.alpha0_um_v,
        alpha_e_um_v: m.alpha_e_um_v,
        dynamics,
        ppf: PpfConfig {
            gain: t.ppf.params.gain,
            wf_rad_s: t.ppf.params.wf_rad_s,
            zeta: t.ppf.params.zeta,
        },
        hac: HacConfig {
            gain_per_s: t.hac.params.gain_per_s,
            lead_s: t.hac.params.lead_s,
            lag_s: t.hac.params.lag_s,
        },
        rst: RstConfig {
            tc_ms: t.rst.tc_s * 1e3,
            tf_ms: t.rst.tf_s * 1e3,
        },
        feedforward,
    })
}

/// `arm: Some((..)),` for the `controller: (..)` section, with a comment of where it came
/// from.
pub fn arm_section(arm: &str, d: &ArmDesignConfig) -> Result<String, String> {
    let body = ron::ser::to_string_pretty(&Some(d), ron::ser::PrettyConfig::default())
        .map_err(|e| e.to_string())?;
    Ok(format!(
        "// The {arm} arm's design by `microgrip-design tune` (issue #17): paste into the\n// `controller: (..)` section of the config.\n{arm}: {body},\n"
    ))
}
