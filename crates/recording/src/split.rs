//! [`SplitRecorder`]: one recording as a sequence of complete MCAP files, split by size or by
//! log time, the oldest removed beyond the disk budget.
//!
//! # Names and order
//!
//! The first file is the path given (`run.mcap`, as before splitting existed: a short run is
//! one file of that name); part `k ≥ 1` is `run-0001.mcap`, `run-0002.mcap` … beside it (four
//! digits, more past 9999). A restarted recorder of the same run writes `run.restart1.mcap`,
//! then `run.restart1-0001.mcap` … . Recording order is by instance (none, `restart1`,
//! `restart2` …), then by part: [`parts_of`]. Name order is not used: `run-0001.mcap`
//! sorts before `run.mcap`.
//!
//! # Each file stands alone
//!
//! Every file starts with every schema and channel and the `polyknee` metadata record (with
//! `part`, its index, and every entry written so far, e.g. `start_ns`), and ends with its
//! summary and footer, so Foxglove, the mcap CLI and [`crate::reader`] open any one of them.
//! A file closes at the first chunk boundary at or past `split_bytes`, or before the first
//! message `split_ns` of log time after its first one.
//!
//! # Budget
//!
//! After each split, [`crate::budget::enforce`] removes the oldest run directories and then
//! this recording's oldest files until everything fits in `max_total_bytes`; the file being
//! written is never removed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use polyknee_common::msg::{EventLog, Health};

use crate::RecorderError;
use crate::budget::{self, RunLock};
use crate::schema::Recorded;
use crate::writer::{ChannelCount, McapRecorder, ProfileInfo, WriterOptions};

/// Metadata key of a file's part index (0 for the first file of a recorder instance).
pub const PART_KEY: &str = "part";

/// When a recording splits and how much disk it may use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SplitPolicy {
    /// Split at the first chunk boundary at or past this many bytes of file (0: never).
    pub split_bytes: u64,
    /// Split before the first message this much log time after the file's first, ns (0:
    /// never).
    pub split_ns: u64,
    /// Disk budget of all run directories (or of the recording's files outside one), bytes.
    pub max_total_bytes: u64,
}

/// The file of part `k` of the recording whose first file is `first`: `first` itself for 0,
/// else `<stem>-<k:04>.mcap` beside it.
pub fn part_path(first: &Path, k: u32) -> PathBuf {
    if k == 0 {
        return first.to_path_buf();
    }
    let stem = first
        .file_stem()
        .map_or_else(|| "run".into(), |s| s.to_string_lossy().into_owned());
    first.with_file_name(format!("{stem}-{k:04}.mcap"))
}

/// Instance and part of `name` if it is a file of the recording with stem `stem`:
/// `<stem>[.restart<N>][-<k>].mcap`.
fn order_of(stem: &str, name: &str) -> Option<(u32, u32)> {
    let base = name.strip_suffix(".mcap")?;
    let (base, part) = match base.rsplit_once('-') {
        Some((b, k)) if !k.is_empty() && k.bytes().all(|c| c.is_ascii_digit()) => {
            (b, k.parse().ok()?)
        }
        _ => (base, 0),
    };
    let rest = base.strip_prefix(stem)?;
    if rest.is_empty() {
        return Some((0, part));
    }
    let n = rest.strip_prefix(".restart")?;
    if n.is_empty() || !n.bytes().all(|c| c.is_ascii_digit()) {
        return None;
    }
    Some((n.parse().ok()?, part))
}

/// The files of the recording whose first file is `first` (`dir/run.mcap`, or a restarted
/// recorder's `dir/run.restart1.mcap`: the same run) that exist, every instance's, in
/// recording order (see the module documentation); the first file itself may be gone
/// (removed by the budget).
pub fn parts_of(first: &Path) -> Vec<PathBuf> {
    let dir = match first.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut stem = first
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    if let Some((run, n)) = stem.rsplit_once(".restart")
        && !n.is_empty()
        && n.bytes().all(|c| c.is_ascii_digit())
    {
        stem = run.to_string();
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut found: Vec<((u32, u32), PathBuf)> = entries
        .filter_map(Result::ok)
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            order_of(&stem, &name).map(|o| (o, e.path()))
        })
        .collect();
    found.sort();
    found.into_iter().map(|(_, p)| p).collect()
}

/// A recording being written as split files; the write methods are [`McapRecorder`]'s.
pub struct SplitRecorder {
    first: PathBuf,
    part: u32,
    options: WriterOptions,
    info: ProfileInfo,
    meta: BTreeMap<String, String>,
    policy: SplitPolicy,
    current: McapRecorder,
    flushes_before: u64,
    messages_before: u64,
    pruned: budget::Pruned,
    _lock: Option<RunLock>,
}

impl SplitRecorder {
    /// Creates the first file `first` (see [`McapRecorder::create`]) and locks its run
    /// directory while recording.
    pub fn create(
        first: &Path,
        options: &WriterOptions,
        info: &ProfileInfo,
        policy: SplitPolicy,
    ) -> Result<Self, RecorderError> {
        let lock = first.parent().and_then(RunLock::take);
        let meta = BTreeMap::from([(PART_KEY.to_string(), "0".to_string())]);
        let current = McapRecorder::create(first, options, info, &meta)?;
        Ok(Self {
            first: first.to_path_buf(),
            part: 0,
            options: *options,
            info: info.clone(),
            meta,
            policy,
            current,
            flushes_before: 0,
            messages_before: 0,
            pruned: budget::Pruned::default(),
            _lock: lock,
        })
    }

    /// Finishes the open file and starts the next part; then keeps the budget.
    fn split(&mut self) -> Result<(), RecorderError> {
        self.part += 1;
        self.meta
            .insert(PART_KEY.to_string(), self.part.to_string());
        let next = McapRecorder::create(
            &part_path(&self.first, self.part),
            &self.options,
            &self.info,
            &self.meta,
        )?;
        let done = std::mem::replace(&mut self.current, next);
        self.flushes_before += done.flushes();
        let counts = done.finish()?;
        self.messages_before += counts.iter().map(|c| c.messages).sum::<u64>();
        let p = budget::enforce(
            &self.first,
            self.current.path(),
            self.policy.max_total_bytes,
        );
        self.pruned.removed.extend(p.removed);
        self.pruned.failed.extend(p.failed);
        Ok(())
    }

    /// Splits before a message at `log_time_ns` when the open file spans `split_ns`.
    fn split_for_time(&mut self, log_time_ns: u64) -> Result<(), RecorderError> {
        let due = self.policy.split_ns > 0
            && self
                .current
                .first_log_time_ns()
                .is_some_and(|t0| log_time_ns.saturating_sub(t0) >= self.policy.split_ns);
        if due { self.split() } else { Ok(()) }
    }

    /// Splits after a write when the open file reached `split_bytes`.
    fn split_for_size(&mut self) -> Result<(), RecorderError> {
        if self.policy.split_bytes > 0 && self.current.file_bytes() >= self.policy.split_bytes {
            self.split()
        } else {
            Ok(())
        }
    }

    /// [`McapRecorder::write`].
    pub fn write<T: Recorded>(&mut self, sample: &T) -> Result<(), RecorderError> {
        self.split_for_time(sample.header().stamp_ns)?;
        self.current.write(sample)?;
        self.split_for_size()
    }

    /// [`McapRecorder::write_health`].
    pub fn write_health(&mut self, h: &Health) -> Result<(), RecorderError> {
        self.split_for_time(h.header.stamp_ns)?;
        self.current.write_health(h)?;
        self.split_for_size()
    }

    /// [`McapRecorder::write_event`].
    pub fn write_event(&mut self, e: &EventLog) -> Result<(), RecorderError> {
        self.split_for_time(e.header.stamp_ns)?;
        self.current.write_event(e)?;
        self.split_for_size()
    }

    /// [`McapRecorder::note_receive_age`].
    pub fn note_receive_age(
        &mut self,
        topic: &str,
        tick: u64,
        stamp_ns: u64,
        received_ns: u64,
    ) -> Result<(), RecorderError> {
        self.current
            .note_receive_age(topic, tick, stamp_ns, received_ns)?;
        self.split_for_size()
    }

    /// [`McapRecorder::write_metadata`]; the entries are also written into every later part.
    pub fn write_metadata(
        &mut self,
        entries: &BTreeMap<String, String>,
    ) -> Result<(), RecorderError> {
        self.meta.extend(entries.clone());
        self.meta
            .insert(PART_KEY.to_string(), self.part.to_string());
        self.current.write_metadata(entries)
    }

    /// [`McapRecorder::flush`].
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        self.current.flush()?;
        self.split_for_size()
    }

    /// Chunks closed and flushed so far, over all parts.
    pub fn flushes(&self) -> u64 {
        self.flushes_before + self.current.flushes()
    }

    /// [`McapRecorder::open_chunk_bytes`].
    pub fn open_chunk_bytes(&self) -> u64 {
        self.current.open_chunk_bytes()
    }

    /// Messages written so far, over all parts.
    pub fn total_messages(&self) -> u64 {
        self.messages_before + self.current.total_messages()
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        self.current.path()
    }

    /// Index of the file being written (0: the first).
    pub fn part(&self) -> u32 {
        self.part
    }

    /// What the budget removed (and failed to remove) since the last call.
    pub fn take_pruned(&mut self) -> budget::Pruned {
        std::mem::take(&mut self.pruned)
    }

    /// Finishes the open file; returns the messages written over all parts.
    pub fn finish(self) -> Result<u64, RecorderError> {
        let counts: Vec<ChannelCount> = self.current.finish()?;
        Ok(self.messages_before + counts.iter().map(|c| c.messages).sum::<u64>())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_are_ordered_by_instance_then_part_and_strangers_are_left_out() {
        let d = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let names = [
            "run-0002.mcap",
            "run.restart1.mcap",
            "run.mcap",
            "run-0001.mcap",
            "run.restart1-0001.mcap",
            "run.restart2.mcap",
            "run-10000.mcap",
            "cut.mcap",
            "run.restartx.mcap",
            "run-.mcap",
            "run.mcap.txt",
            "runner.mcap",
        ];
        for n in names {
            std::fs::write(d.path().join(n), b"x").unwrap_or_else(|e| panic!("{e}"));
        }
        let first = d.path().join("run.mcap");
        let got: Vec<String> = parts_of(&first)
            .iter()
            .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect();
        assert_eq!(
            got,
            [
                "run.mcap",
                "run-0001.mcap",
                "run-0002.mcap",
                "run-10000.mcap",
                "run.restart1.mcap",
                "run.restart1-0001.mcap",
                "run.restart2.mcap"
            ]
        );
        assert_eq!(part_path(&first, 0), first);
        assert_eq!(part_path(&first, 3), d.path().join("run-0003.mcap"));
        let restart = d.path().join("run.restart1.mcap");
        assert_eq!(parts_of(&restart).len(), got.len(), "the same run");
        assert_eq!(
            part_path(&restart, 1),
            d.path().join("run.restart1-0001.mcap")
        );
    }
}
