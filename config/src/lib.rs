//! The typed, validated configuration of microgripd. `config/sim.ron` (beside this crate) is
//! the default and is embedded: `Config::embedded_default()`.
//!
//! Loading never panics: a malformed or inconsistent file gives a [`ConfigError`] naming the
//! file, the field and the problem.

mod schema;
mod validate;

pub use schema::*;
pub use validate::{ConfigError, ValidConfig};

/// The default configuration file, embedded at build time.
pub const EMBEDDED_SIM_RON: &str = include_str!("../sim.ron");

impl Config {
    /// Parses RON text; `origin` names the file in errors.
    pub fn from_ron(text: &str, origin: &str) -> Result<ValidConfig, ConfigError> {
        let cfg: Config = ron::from_str(text).map_err(|e| ConfigError {
            file: origin.to_string(),
            field: field_on_line(text, e.span.start.line),
            problem: format!(
                "line {}, column {}: {}",
                e.span.start.line, e.span.start.col, e.code
            ),
        })?;
        cfg.validate(origin)
    }

    pub fn from_file(path: &str) -> Result<ValidConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: path.to_string(),
            field: String::new(),
            problem: format!("cannot read: {e}"),
        })?;
        Config::from_ron(&text, path)
    }

    pub fn embedded_default() -> ValidConfig {
        Config::from_ron(EMBEDDED_SIM_RON, "<embedded config/sim.ron>")
            .expect("the embedded config is valid (tested)")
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
            if !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') =>
        {
            name.to_string()
        }
        _ => String::new(),
    }
}
