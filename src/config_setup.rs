//! The design setup taken from a microgripd RON config (`microgrip-design --config FILE`).

use crate::design::DesignSetup;
use microgrip_config::{BackendSpec, Config, DynamicsConfig, Spec};
use microgrip_plant_sim::coleman::ColemanReading;

/// The design setup of a config: the controllers' design model and parameters (the simulated
/// plant's hysteresis reading when the backend is the simulation).
pub fn from_spec(c: &Spec) -> DesignSetup {
    let k = &c.config.controller;
    let coleman = match (&c.backend, &c.config.backend) {
        (BackendSpec::Sim(_), microgrip_config::BackendConfig::Sim(sim)) => {
            sim.plant.coleman.parse().unwrap_or_default()
        }
        _ => ColemanReading::default(),
    };
    DesignSetup {
        dynamics: c.controller.dynamics,
        dynamics_name: match &k.dynamics {
            DynamicsConfig::Paper(name) => name.clone(),
            DynamicsConfig::Modal(_) => "identified".into(),
        },
        coleman,
        alpha0_um_v: k.alpha0_um_v,
        alpha_e_um_v: k.alpha_e_um_v,
        ppf: c.controller.ppf,
        hac: c.controller.hac,
        rst_tc_s: k.rst.tc_ms * 1e-3,
        rst_tf_s: k.rst.tf_ms * 1e-3,
        rate_hz: c.loop_.rate_hz as f64,
        feedforward_t5_s: k.feedforward.map_or(2.5e-3, |f| f.t5_ms * 1e-3),
        feedforward_min_zero_damping: k.feedforward.map_or(0.03, |f| f.min_zero_damping),
    }
}

pub fn from_config_file(path: &str) -> Result<DesignSetup, String> {
    Config::from_file(path)
        .map(|c| from_spec(&c))
        .map_err(|e| e.to_string())
}
