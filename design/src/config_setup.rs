//! The design setup taken from a microgripd RON config (`microgrip-design --config FILE`).

use crate::design::{DesignSetup, FeedforwardDesign};
use microgrip_config::{BackendSpec, Config, DynamicsConfig, FeedforwardModeConfig, Spec};
use microgrip_plant_sim::coleman::ColemanReading;

/// The design setup of one arm of a config (0 left, 1 right): that arm's design model and
/// parameters, its own section or the shared one (the simulated plant's hysteresis reading
/// when the backend is the simulation).
pub fn from_spec(c: &Spec, arm: usize) -> DesignSetup {
    let (k, _) = c.config.controller.arm_design(arm);
    let d = &c.controller.designs[arm];
    let coleman = match (&c.backend, &c.config.backend) {
        (BackendSpec::Sim(_), microgrip_config::BackendConfig::Sim(sim)) => {
            sim.plant.coleman.parse().unwrap_or_default()
        }
        _ => ColemanReading::default(),
    };
    let defaults = DesignSetup::default();
    let design = |m: &FeedforwardModeConfig| FeedforwardDesign {
        tracking: m.tracking.into(),
        t5_s: m.t5_ms * 1e-3,
        min_zero_damping: m.min_zero_damping,
        min_mode_damping: m.min_mode_damping,
    };
    DesignSetup {
        dynamics: d.dynamics,
        dynamics_name: match &k.dynamics {
            DynamicsConfig::Paper(name) => name.clone(),
            DynamicsConfig::Modal(_) => "identified".into(),
        },
        coleman,
        alpha0_um_v: k.alpha0_um_v,
        alpha_e_um_v: k.alpha_e_um_v,
        ppf: d.ppf,
        hac: d.hac,
        rst_tc_s: k.rst.tc_ms * 1e-3,
        rst_tf_s: k.rst.tf_ms * 1e-3,
        rate_hz: c.loop_.rate_hz as f64,
        feedforwards: match k.feedforward {
            None => defaults.feedforwards,
            Some(f) => f.per_mode().map(|_, m| m.map(|(_, m)| design(m))),
        },
        rst_reference_model: defaults.rst_reference_model,
    }
}

pub fn from_config_file(path: &str, arm: usize) -> Result<DesignSetup, String> {
    Config::from_file(path)
        .map(|c| from_spec(&c, arm))
        .map_err(|e| e.to_string())
}
