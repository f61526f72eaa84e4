//! The crate's one distinction between errors: bad input (a file, a config value, a frame, a
//! command-line value), which the CLI prints as one line and exits with code 2, and internal
//! failures (code 1). A leaf module: it imports nothing of the crate.

/// Errors that come from bad input (a file, a config value, a frame): the CLI prints them as
/// one line and exits with code 2, unlike internal failures (code 1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct InputError(pub String);

/// Shorthand for returning an [`InputError`] wrapped in `anyhow`.
pub fn input_error(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(InputError(msg.into()))
}
