//! Typed errors of the design-time math. The runtime `step` paths never fail.

use core::fmt;

/// Why a design computation could not produce a result.
#[derive(Debug, Clone, PartialEq)]
pub enum DesignError {
    /// A parameter is outside the range where the construction is defined.
    InvalidParameter {
        name: &'static str,
        value: f64,
        reason: &'static str,
    },
    /// A transfer function is improper (numerator degree above denominator degree).
    Improper {
        num_degree: usize,
        den_degree: usize,
    },
    /// A linear system that must be solved is singular (or numerically so).
    Singular { what: &'static str },
    /// A realization would need more states than the fixed-size runtime form holds.
    TooManyStates { needed: usize, max: usize },
}

impl fmt::Display for DesignError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DesignError::InvalidParameter {
                name,
                value,
                reason,
            } => {
                write!(f, "invalid parameter {name} = {value}: {reason}")
            }
            DesignError::Improper {
                num_degree,
                den_degree,
            } => write!(
                f,
                "improper transfer function: numerator degree {num_degree} > denominator degree {den_degree}"
            ),
            DesignError::Singular { what } => write!(f, "singular system while computing {what}"),
            DesignError::TooManyStates { needed, max } => {
                write!(
                    f,
                    "realization needs {needed} states, the runtime form holds at most {max}"
                )
            }
        }
    }
}

impl std::error::Error for DesignError {}

impl From<microgrip_core::ParamError> for DesignError {
    fn from(e: microgrip_core::ParamError) -> Self {
        DesignError::InvalidParameter {
            name: e.name,
            value: e.value,
            reason: e.reason,
        }
    }
}

/// Checks that a parameter is finite and strictly positive (the core's check, as a
/// `DesignError`).
pub fn require_positive(name: &'static str, value: f64) -> Result<f64, DesignError> {
    Ok(microgrip_core::error::require_positive(name, value)?)
}

/// Checks that a parameter is finite.
pub fn require_finite(name: &'static str, value: f64) -> Result<f64, DesignError> {
    Ok(microgrip_core::error::require_finite(name, value)?)
}
