//! Unit tests of the writer and the reader on synthetic recordings (no processes, no IPC).

mod damage;
mod roundtrip;
mod split;
mod synthetic;
mod truncation;

use std::path::PathBuf;

/// A file in the temp dir, unique to this process and `name`, removed on drop.
pub(crate) struct TempFile(pub PathBuf);

impl TempFile {
    pub(crate) fn new(name: &str) -> Self {
        let p = std::env::temp_dir().join(format!(
            "polyknee-recorder-test-{}-{name}",
            std::process::id()
        ));
        let _ = std::fs::remove_file(&p);
        Self(p)
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// The file name of part `k` of `run.mcap`.
pub(crate) fn split_name(k: u32) -> String {
    crate::split::part_path(std::path::Path::new("run.mcap"), k)
        .to_string_lossy()
        .into_owned()
}
