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

/// Checks `low <= value <= high`, naming the key otherwise.
pub fn check_range<T: PartialOrd + std::fmt::Display>(
    key: &str,
    value: T,
    low: T,
    high: T,
) -> Result<(), Invalid> {
    if value < low || value > high {
        Err(Invalid::new(
            key,
            format!("{value} is out of range {low}..={high}"),
        ))
    } else {
        Ok(())
    }
}
