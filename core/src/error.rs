//! The one error of the core: a coefficient or parameter out of the range where the runtime is
//! defined. Design (`microgrip-control`) turns it into its `DesignError`.

use core::fmt;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamError {
    pub name: &'static str,
    pub value: f64,
    pub reason: &'static str,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "invalid parameter {} = {}: {}",
            self.name, self.value, self.reason
        )
    }
}

impl core::error::Error for ParamError {}

/// Checks that a parameter is finite and strictly positive.
pub fn require_positive(name: &'static str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ParamError {
            name,
            value,
            reason: "must be finite and > 0",
        })
    }
}

/// Checks that a parameter is finite.
pub fn require_finite(name: &'static str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ParamError {
            name,
            value,
            reason: "must be finite",
        })
    }
}
