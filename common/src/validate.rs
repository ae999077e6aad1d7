//! Validation helpers shared by every configuration section of a profile.
//!
//! Each section (`kinematics`, `hydraulics`, `motor`, `controller`, `planner`, ...) has a
//! `validate(&self, prefix)` method that returns the first [`ConfigError`] it finds. The error
//! names the full key (`controller.smc.lambda_per_s`), the value with its unit and what is
//! allowed, so that a user can fix a profile from the message alone.

use std::fmt;

/// A profile value that is out of range, not finite, or inconsistent with another value.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// Full dotted key, e.g. `hydraulics.bore_mm`.
    pub key: String,
    /// The offending value as written, with its unit, e.g. `-3 1/s`.
    pub value: String,
    /// What is allowed, e.g. `0.1..=200 1/s`.
    pub allowed: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "`{}`: {} is outside {}; pick a value in that range",
            self.key, self.value, self.allowed
        )
    }
}

impl std::error::Error for ConfigError {}

/// Joins a section prefix and a field name into a dotted key (`"motor" + "max_speed_rpm"`).
pub fn key(prefix: &str, field: &str) -> String {
    if prefix.is_empty() {
        field.to_string()
    } else {
        format!("{prefix}.{field}")
    }
}

/// Checks `min <= value <= max` and that `value` is finite; `unit` is printed after numbers
/// (use `""` for dimensionless values).
pub fn check_range(
    prefix: &str,
    field: &str,
    value: f64,
    min: f64,
    max: f64,
    unit: &str,
) -> Result<(), ConfigError> {
    if value.is_finite() && value >= min && value <= max {
        return Ok(());
    }
    let u = if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    };
    Err(ConfigError {
        key: key(prefix, field),
        value: format!("{value}{u}"),
        allowed: format!("{min}..={max}{u}"),
    })
}

/// Checks an integer range `min <= value <= max`.
pub fn check_range_u64(
    prefix: &str,
    field: &str,
    value: u64,
    min: u64,
    max: u64,
    unit: &str,
) -> Result<(), ConfigError> {
    if value >= min && value <= max {
        return Ok(());
    }
    let u = if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    };
    Err(ConfigError {
        key: key(prefix, field),
        value: format!("{value}{u}"),
        allowed: format!("{min}..={max}{u}"),
    })
}

/// An error for a relation between values (e.g. `min < max`); `allowed` states the rule.
pub fn relation_error(prefix: &str, field: &str, value: String, allowed: &str) -> ConfigError {
    ConfigError {
        key: key(prefix, field),
        value,
        allowed: allowed.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_error_names_key_value_and_range() {
        let e = check_range("controller.smc", "lambda_per_s", -3.0, 0.1, 200.0, "1/s").unwrap_err();
        assert_eq!(
            e.to_string(),
            "`controller.smc.lambda_per_s`: -3 1/s is outside 0.1..=200 1/s; pick a value in that range"
        );
        assert!(check_range("a", "b", f64::NAN, 0.0, 1.0, "").is_err());
        assert!(check_range("a", "b", 0.5, 0.0, 1.0, "").is_ok());
    }
}
