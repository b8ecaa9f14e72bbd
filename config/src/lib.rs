//! The typed, validated configuration of microgripd. `config/sim.ron` (beside this crate) is
//! the default and is embedded: `Config::embedded_default()`. `config/hil.ron` drives the
//! emulated card, `config/rig.ron` a real card.
//!
//! Loading never panics: a malformed or inconsistent file gives a [`ConfigError`] naming the
//! file, the field and the problem. The result is a [`Spec`], the daemon's only source of
//! configuration. [`command::validate`] checks a wire command against it.

pub mod command;
mod legacy;
mod schema;
mod validate;

pub use schema::*;
pub use validate::*;

/// The default configuration file, embedded at build time.
pub const EMBEDDED_SIM_RON: &str = include_str!("../sim.ron");

/// Bytes of a config file read at most (a config is a few kB; a bigger file is a mistake).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

impl Config {
    /// Parses RON text; `origin` names the file in errors.
    pub fn from_ron(text: &str, origin: &str) -> Result<Spec, ConfigError> {
        Config::parse(text, origin)?.validate(origin)
    }

    /// Parses without validating.
    pub fn parse(text: &str, origin: &str) -> Result<Config, ConfigError> {
        ron::from_str::<Config>(text).map_err(|e| {
            if ron::from_str::<legacy::LegacyConfig>(text).is_ok() {
                return ConfigError {
                    file: origin.to_string(),
                    field: String::new(),
                    problem: LEGACY_MOVES.to_string(),
                };
            }
            ConfigError {
                file: origin.to_string(),
                field: field_on_line(text, e.span.start.line),
                problem: format!(
                    "line {}, column {}: {}",
                    e.span.start.line,
                    e.span.start.col,
                    bounded(&e.code.to_string(), 300)
                ),
            }
        })
    }

    pub fn from_file(path: &str) -> Result<Spec, ConfigError> {
        Config::from_ron(&read_config_file(path)?, path)
    }

    /// A config to commission from (`microgrip-design commission`, issue #17): validated like
    /// any, except that its controllers are not checked against the simulated plant's truth,
    /// which commissioning identifies and designs them for (a gripper off the paper's by tens
    /// of percent is exactly what the shared design need not hold). The commissioned config
    /// is validated in full.
    pub fn from_file_for_commissioning(path: &str) -> Result<Spec, ConfigError> {
        Config::parse(&read_config_file(path)?, path)?.validate_with(path, TruthChecks::Skip)
    }

    pub fn embedded_default() -> Spec {
        Config::from_ron(EMBEDDED_SIM_RON, "<embedded config/sim.ron>")
            .expect("the embedded config is valid (tested)")
    }
}

/// Reads a config file: a regular file of at most [`MAX_CONFIG_BYTES`]
/// (`microgrip_wire::file::read_regular`).
pub fn read_config_file(path: &str) -> Result<String, ConfigError> {
    microgrip_wire::file::read_regular(path, MAX_CONFIG_BYTES).map_err(|problem| ConfigError {
        file: path.to_string(),
        field: String::new(),
        problem,
    })
}

/// What the gripper/backend split moved, for a file in the old layout.
const LEGACY_MOVES: &str = "this file uses the layout from before the gripper/backend split; \
move `arms.left` and `arms.right` to `gripper.left` and `gripper.right`, \
`backend.Sim.rest_gap_um` to `gripper.rest_gap_um`, \
`backend.Sim.{plant, coleman, creep_gain, sensor_noise_rms_um, seed, object}` into \
`backend.Sim.plant: (..)` (with `plant: \"modal\"` becoming `dynamics: Paper(\"modal\")`, \
plus `gain_scale: 1.0` and `frequency_scale: 1.0`), \
`backend.Sim.dac_bits`/`dac_range_v` to `backend.Sim.dac: (bits, range_v)` (the same for adc), \
and add `controller.dynamics: Paper(\"modal\")` (the design model); config/sim.ron shows the layout";

fn bounded(s: &str, max: usize) -> String {
    if s.chars().count() <= max {
        s.to_string()
    } else {
        format!("{}...", s.chars().take(max).collect::<String>())
    }
}

/// The field named on a 1-based line (`name: value`), so that a type error names its field
/// even when the RON error itself does not.
fn field_on_line(text: &str, line: usize) -> String {
    let l = text
        .lines()
        .nth(line.saturating_sub(1))
        .unwrap_or("")
        .trim_start();
    match l.split_once(':') {
        Some((name, _))
            if !name.is_empty()
                && name.len() <= 64
                && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') =>
        {
            name.to_string()
        }
        _ => String::new(),
    }
}
