//! `ProfileError`: what is wrong with a profile, naming the file, the key and the fix.

use super::load::located;
use super::*;

/// Why a profile could not be used; the message names the source, key, value and fix.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ProfileError {
    /// The file could not be read.
    #[error("cannot read profile `{path}`: {reason}; pass an existing file to --profile")]
    Read {
        /// Path given.
        path: String,
        /// OS error.
        reason: String,
    },
    /// The file is not valid TOML.
    #[error("{source_name}: not valid TOML: {reason}")]
    Syntax {
        /// File name or `--set`.
        source_name: String,
        /// Parser message.
        reason: String,
    },
    /// A key that no section has.
    #[error("{source_name}: unknown key `{key}`; allowed here: {allowed}")]
    UnknownKey {
        /// File name and line, or the `--set KEY=VALUE` argument.
        source_name: String,
        /// Full dotted key.
        key: String,
        /// Keys allowed at that level.
        allowed: String,
    },
    /// A value of the wrong type.
    #[error("{source_name}: `{key}` = {value} has the wrong type; expected {expected}")]
    WrongType {
        /// File name and line, or the `--set KEY=VALUE` argument.
        source_name: String,
        /// Full dotted key.
        key: String,
        /// Value given.
        value: String,
        /// Expected type (and example).
        expected: String,
    },
    /// A value of the right type that its key does not take: a name an enum key does not know
    /// (`controller.kind = "fuzzy"`) or an integer its field cannot hold.
    #[error("{source_name}: `{key}` = {value} is not allowed; expected {allowed}")]
    BadValue {
        /// File name and line (`x.toml:12`), or the `--set KEY=VALUE` argument.
        source_name: String,
        /// Full dotted key.
        key: String,
        /// Value given (as TOML).
        value: String,
        /// What the key takes, e.g. `one of "smc", "pid", "open-loop"`.
        allowed: String,
    },
    /// A malformed `--set` argument.
    #[error("--set `{0}`: expected KEY=VALUE, e.g. --set controller.kind=pid")]
    BadOverride(String),
    /// A value out of its range.
    #[error("{source_name}: {error}")]
    Invalid {
        /// File name and line (`x.toml:12`, when the file writes the key), or the
        /// `--set KEY=VALUE` argument that brought the value in.
        source_name: String,
        /// The range error.
        error: ConfigError,
    },
    /// Anything serde reported that the checks above did not catch.
    #[error("{source_name}: {reason}")]
    Other {
        /// File name.
        source_name: String,
        /// Message.
        reason: String,
    },
}

impl ProfileError {
    /// Adds the line of the key to a file's key error (`x.toml` → `x.toml:12`).
    pub(super) fn at_line(self, text: &str) -> Self {
        match self {
            ProfileError::UnknownKey {
                source_name,
                key,
                allowed,
            } => ProfileError::UnknownKey {
                source_name: located(&source_name, text, &key),
                key,
                allowed,
            },
            ProfileError::WrongType {
                source_name,
                key,
                value,
                expected,
            } => ProfileError::WrongType {
                source_name: located(&source_name, text, &key),
                key,
                value,
                expected,
            },
            other => other,
        }
    }
}
