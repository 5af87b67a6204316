//! Range checks on configuration values that types cannot express, reported as one typed error.

use std::fmt::Display;

/// A configuration value outside its allowed range: `"{key} must be {requirement}, got {got}"`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{key} must be {requirement}, got {got}")]
pub struct OutOfRange {
    /// The key as written in a config file, e.g. `pucl.negative_fraction`.
    pub key: &'static str,
    /// What the value must be, e.g. `in (0, 1]`.
    pub requirement: &'static str,
    /// The offending value.
    pub got: String,
}

/// `Ok` when `ok`, else the [`OutOfRange`] error for `key`.
pub fn require(
    ok: bool,
    key: &'static str,
    requirement: &'static str,
    got: impl Display,
) -> Result<(), OutOfRange> {
    if ok {
        Ok(())
    } else {
        Err(OutOfRange {
            key,
            requirement,
            got: got.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_the_key_the_requirement_and_the_value() {
        assert_eq!(require(true, "a.b", "positive", -1), Ok(()));
        let e = require(false, "a.b", "positive", -1).unwrap_err();
        assert_eq!(e.to_string(), "a.b must be positive, got -1");
    }
}
