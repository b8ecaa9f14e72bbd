//! Parameter checks with the parameter's path in the message (`controller.ppf.gain`), for the
//! configuration layers above. Each check returns the value, so a validated parameter is built
//! in one expression; a bad value is quoted with a bounded length.

use core::fmt;

/// A parameter that failed its check: its dotted path and what is wrong.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldError {
    pub field: String,
    pub problem: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "field `{}`: {}", self.field, self.problem)
    }
}

impl std::error::Error for FieldError {}

/// Checks the fields under one prefix (`""` at the top).
#[derive(Clone, Debug)]
pub struct Checker {
    pub prefix: String,
}

impl Checker {
    pub fn new(prefix: impl Into<String>) -> Self {
        Checker {
            prefix: prefix.into(),
        }
    }

    /// The checker of a sub-section.
    pub fn sub(&self, name: &str) -> Checker {
        Checker::new(self.path(name))
    }

    /// The full path of `name` under this prefix.
    pub fn path(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.to_string()
        } else if name.is_empty() {
            self.prefix.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        }
    }

    pub fn err(&self, name: &str, problem: impl Into<String>) -> FieldError {
        FieldError {
            field: self.path(name),
            problem: problem.into(),
        }
    }

    /// `v` within `[lo, hi]` (and finite).
    pub fn range(
        &self,
        name: &str,
        v: f64,
        lo: f64,
        hi: f64,
        unit: &str,
    ) -> Result<f64, FieldError> {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(v)
        } else {
            Err(self.err(
                name,
                format!(
                    "{} is outside [{}, {}]{}",
                    num(v, unit),
                    lo,
                    hi,
                    unit_suffix(unit)
                ),
            ))
        }
    }

    /// An integer within `[lo, hi]`.
    pub fn int_range<T>(&self, name: &str, v: T, lo: T, hi: T, unit: &str) -> Result<T, FieldError>
    where
        T: PartialOrd + fmt::Display + Copy,
    {
        if v >= lo && v <= hi {
            Ok(v)
        } else {
            Err(self.err(
                name,
                format!(
                    "{v}{} is outside [{lo}, {hi}]{}",
                    unit_suffix(unit),
                    unit_suffix(unit)
                ),
            ))
        }
    }
}

fn unit_suffix(unit: &str) -> String {
    if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    }
}

fn num(v: f64, unit: &str) -> String {
    format!("{}{}", short(v), unit_suffix(unit))
}

/// A number as a message writes it: 1e300 as `1e300`, not as 301 digits.
pub fn short(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-6..1e9).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// A value quoted for an error message, cut to a bounded length.
pub fn quote(v: &str) -> String {
    microgrip_wire::services::quote_prefix(v, 40)
}
