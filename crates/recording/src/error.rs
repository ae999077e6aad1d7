//! The one error type of the recorder library; every message names the file and the fix.

use std::path::{Path, PathBuf};

/// The directory of `path` (`.` for a bare file name).
fn dir_of(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// The output file could not be created (missing directory, no permission, read-only or
    /// full file system).
    #[error(
        "recorder: cannot create {}: {source}; check that the directory exists, is writable and has free space, or record elsewhere (recorder.dir, --runs-dir) or not at all (--no-record, recorder.enabled = false)",
        path.display()
    )]
    Create {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// Writing to the recording failed (disk full, file system gone or read-only).
    #[error(
        "recorder: {}: write failed: {detail}; free space on the file system of `{}`, or record elsewhere (recorder.dir, --runs-dir) or not at all (--no-record, recorder.enabled = false)",
        path.display(),
        dir_of(path).display()
    )]
    Write {
        /// The file.
        path: PathBuf,
        /// The mcap crate's or the OS's message.
        detail: String,
    },
    /// The recording could not be opened or read.
    #[error("{}: cannot read: {source}; check the path (recordings are in `<recorder.dir>/<run>/`)", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The file is empty: the recorder died before it wrote anything.
    #[error("{}: empty file, not an MCAP recording; the recorder stopped before writing, record the run again", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The file does not start with the MCAP magic.
    #[error("{}: not an MCAP file (no MCAP magic at the start); pass a recording written by polyknee-recorder (`run.mcap`)", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// A message of a complete chunk does not decode.
    #[error("{}: message on `{topic}` at log time {log_time_ns} ns is not valid {encoding}: {detail}; the file was not written by polyknee-recorder or is damaged", path.display())]
    BadMessage {
        /// The file.
        path: PathBuf,
        /// The message's topic.
        topic: String,
        /// The message's log time, ns.
        log_time_ns: u64,
        /// The channel's message encoding (`cdr`, `json`).
        encoding: String,
        /// The decoder's message.
        detail: String,
    },
}
