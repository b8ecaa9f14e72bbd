//! The design setup taken from a microgripd RON config (`microgrip-design --config FILE`).

use crate::design::DesignSetup;
use microgrip_config::{Config, ValidConfig};

pub fn from_valid(c: &ValidConfig) -> DesignSetup {
    let k = &c.config.controller;
    DesignSetup {
        variant: c.variant,
        coleman: c.coleman,
        alpha0_um_v: k.alpha0_um_v,
        alpha_e_um_v: k.alpha_e_um_v,
        ppf: c.ppf,
        hac: c.hac,
        rst_tc_s: k.rst.tc_ms * 1e-3,
        rst_tf_s: k.rst.tf_ms * 1e-3,
        rate_hz: c.config.loop_.rate_hz as f64,
    }
}

pub fn from_config_file(path: &str) -> Result<DesignSetup, String> {
    Config::from_file(path)
        .map(|c| from_valid(&c))
        .map_err(|e| e.to_string())
}
