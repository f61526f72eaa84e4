//! Validation of configuration values: the [`Invalid`] error every section returns and the
//! range check they share. A leaf module (it imports nothing of the crate), so that each
//! section type can live with the code that uses it while [`crate::daemon::config`] only
//! assembles them: no module imports config back.
//!
//! One message format for every key: `key `section.key`: reason`, the section prefix added
//! by [`Invalid::within`] as the error travels up.

/// A value that parses but is not allowed: `key` is the path below the section, `reason` says
/// what range or form is expected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Invalid {
    pub key: String,
    pub reason: String,
}

impl Invalid {
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Invalid {
        Invalid {
            key: key.into(),
            reason: reason.into(),
        }
    }

    /// The same error one level up: `section.key`.
    pub fn within(self, section: &str) -> Invalid {
        Invalid::new(format!("{section}.{}", self.key), self.reason)
    }
}

impl std::fmt::Display for Invalid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "key `{}`: {}", self.key, self.reason)
    }
}

/// Checks `low <= value <= high`, naming the key otherwise. A value that compares with
/// nothing (NaN) is refused too: every comparison with it is false, so a check written as
/// "below `low` or above `high`" would let it through.
///
/// ```
/// use honeycombd::validate::check_range;
/// assert!(check_range("rho", 1.0, 0.1, 10.0).is_ok());
/// let nan = check_range("rho", f64::NAN, 0.1, 10.0).unwrap_err();
/// assert_eq!(nan.to_string(), "key `rho`: NaN is not a number; allowed: 0.1..=10");
/// assert!(check_range("rho", f64::INFINITY, 0.1, 10.0).is_err());
/// ```
pub fn check_range<T: PartialOrd + std::fmt::Display>(
    key: &str,
    value: T,
    low: T,
    high: T,
) -> Result<(), Invalid> {
    if value.partial_cmp(&value).is_none() {
        return Err(Invalid::new(
            key,
            format!("{value} is not a number; allowed: {low}..={high}"),
        ));
    }
    if value >= low && value <= high {
        Ok(())
    } else {
        Err(Invalid::new(
            key,
            format!("{value} is out of range {low}..={high}"),
        ))
    }
}
