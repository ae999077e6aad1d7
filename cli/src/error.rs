//! The command's errors: each names the thing and the fix; `main` prints it and exits 2.

use std::path::PathBuf;

/// An error of a `polyknee` command.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// The profile (a file, `--set`, `--inject`) is not valid.
    #[error(transparent)]
    Profile(#[from] polyknee_common::profile::ProfileError),
    /// The run of a process graph failed.
    #[error(transparent)]
    Run(#[from] polyknee_supervisor::run::RunError),
    /// The domain or a port of it.
    #[error(transparent)]
    Ipc(#[from] polyknee_runtime::ipc::IpcError),
    /// An output file cannot be written.
    #[error("cannot write `{}`: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A command-line value or combination that cannot work (the message says what to give).
    #[error("{0}")]
    Usage(String),
    /// The supervisor refused an operator command (exit 1).
    #[error("{0}")]
    Refused(String),
    /// A tool's or a library's own error (its message names the thing and the fix).
    #[error("{0}")]
    Tool(Box<dyn std::error::Error + Send + Sync>),
}

impl CliError {
    /// A tool's error, kept as it is.
    pub fn tool(e: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> Self {
        Self::Tool(e.into())
    }

    /// A write of `path` that failed.
    pub fn write(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| Self::Write {
            path: path.to_path_buf(),
            source,
        }
    }
}

impl From<String> for CliError {
    fn from(s: String) -> Self {
        Self::Usage(s)
    }
}

impl From<&str> for CliError {
    fn from(s: &str) -> Self {
        Self::Usage(s.to_string())
    }
}

impl From<serde_json::Error> for CliError {
    fn from(e: serde_json::Error) -> Self {
        Self::tool(e)
    }
}
