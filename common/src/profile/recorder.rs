//! `[recorder]`: where and how a run is recorded.

use super::*;

/// `[recorder]`: where and how `polyknee run` records (polyknee-recorder, MCAP).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderConfig {
    /// Record the run (`--no-record` turns it off).
    pub enabled: bool,
    /// Directory of the run directories `<dir>/<timestamp>/`, relative to the working
    /// directory.
    pub dir: String,
    /// Bounded disk use, MiB: before a run, and whenever a recording splits, the oldest run
    /// directories under `dir` and then the recording's oldest split files are removed until
    /// everything uses at most this much.
    pub max_total_mib: u64,
    /// Uncompressed chunk size of the MCAP files, KiB: a killed recorder loses at most the
    /// chunk being written (at most `chunk_s` of data).
    pub chunk_kib: u64,
    /// A chunk open this long is closed and flushed, s: a killed recorder loses at most this
    /// much of the run.
    pub chunk_s: f64,
    /// A recording file closes at the first chunk past this size, MiB, and the next one
    /// starts (`run-0001.mcap` …); 0: no split by size.
    pub split_mib: u64,
    /// A recording file closes before the first message this long after its first one, s
    /// (log time); 0: no split by time.
    pub split_s: f64,
    /// Write chunk and message indexes (Foxglove seeks in a file instead of loading it whole,
    /// at 16 bytes more per message: about +48 KB/s at 500 Hz).
    pub index: bool,
    /// Write a PNG plot (`polyknee plot`) at the end of the run.
    pub plot: bool,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            dir: "runs".into(),
            max_total_mib: 2048,
            chunk_kib: 4096,
            chunk_s: 10.0,
            split_mib: 32,
            split_s: 0.0,
            index: false,
            plot: true,
        }
    }
}

impl RecorderConfig {
    pub(super) fn validate(&self, p: &str) -> Result<(), ConfigError> {
        if self.dir.trim().is_empty() {
            return Err(crate::validate::relation_error(
                p,
                "dir",
                format!("{:?}", self.dir),
                "a directory such as \"runs\"",
            ));
        }
        check_range_u64(p, "max_total_mib", self.max_total_mib, 1, 1 << 30, "MiB")?;
        check_range_u64(p, "chunk_kib", self.chunk_kib, 4, 65_536, "KiB")?;
        check_range(p, "chunk_s", self.chunk_s, 0.1, 3600.0, "s")?;
        check_range_u64(p, "split_mib", self.split_mib, 0, 1 << 20, "MiB")?;
        if self.split_mib > self.max_total_mib {
            return Err(crate::validate::relation_error(
                p,
                "split_mib",
                self.split_mib.to_string(),
                &format!(
                    "at most recorder.max_total_mib ({}): one file must fit the budget",
                    self.max_total_mib
                ),
            ));
        }
        if self.split_s != 0.0 && !(1.0..=31_536_000.0).contains(&self.split_s) {
            return Err(crate::validate::relation_error(
                p,
                "split_s",
                format!("{} s", self.split_s),
                "0 (no split by time) or 1..=31536000 s",
            ));
        }
        Ok(())
    }

    /// [`Self::split_s`] in ns (0: no split by time).
    pub fn split_ns(&self) -> u64 {
        (self.split_s * 1e9) as u64
    }
}
