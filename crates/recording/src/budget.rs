//! Disk budget: run directories and the split files of a recording, oldest removed first until
//! the rest fit in `recorder.max_total_mib`.
//!
//! A run directory is one with a [`MARKER`] file (only those are ever removed). The recorder
//! holds an advisory lock (`flock`) on its run directory's marker while it records
//! ([`RunLock`]), so a run that is being recorded is never removed by another run's pruning;
//! the lock goes with the process, however it ends.

use std::fs::File;
use std::path::{Path, PathBuf};

/// Marker file that makes a directory a run directory (only those are ever pruned).
pub const MARKER: &str = "polyknee-run";

/// The lock a recorder holds on its run directory while it records.
#[derive(Debug)]
pub struct RunLock(#[allow(dead_code)] File);

impl RunLock {
    /// Locks the run directory `dir` (its [`MARKER`]); `None` when `dir` is no run directory
    /// or the lock cannot be taken (another recorder of the same run still holds it).
    pub fn take(dir: &Path) -> Option<Self> {
        let f = File::open(dir.join(MARKER)).ok()?;
        f.try_lock().ok()?;
        Some(Self(f))
    }
}

/// Whether a recorder is recording into run directory `dir` now (it holds the lock).
pub fn is_active(dir: &Path) -> bool {
    match File::open(dir.join(MARKER)) {
        Ok(f) => matches!(f.try_lock(), Err(std::fs::TryLockError::WouldBlock)),
        Err(_) => false,
    }
}

/// Bytes of the files under `dir` (recursively; unreadable entries count 0).
pub fn dir_bytes(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .filter_map(Result::ok)
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => dir_bytes(&e.path()),
            Ok(_) => e.metadata().map_or(0, |m| m.len()),
            Err(_) => 0,
        })
        .sum()
}

/// The run directories under `base` (with a [`MARKER`]), oldest first (by name: the names
/// start with the UTC time).
pub fn run_dirs(base: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut runs: Vec<PathBuf> = std::fs::read_dir(base)?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.join(MARKER).is_file())
        .collect();
    runs.sort();
    Ok(runs)
}

/// What [`enforce`] removed, and what it could not.
#[derive(Debug, Default)]
pub struct Pruned {
    /// Run directories and split files removed, in the order removed.
    pub removed: Vec<PathBuf>,
    /// Removals that failed: the path and the OS error.
    pub failed: Vec<(PathBuf, std::io::Error)>,
}

/// Keeps the recording that starts at `first` (its run directory's other runs included, when
/// it is in one) within `max_bytes`: while the run directories under the base (or, outside a
/// run directory, the recording's own files) use more, removes the oldest thing first: run
/// directories older than this one that nobody records into, then this recording's oldest
/// split files. `keep` (the file being written) is never removed.
pub fn enforce(first: &Path, keep: &Path, max_bytes: u64) -> Pruned {
    let mut out = Pruned::default();
    let dir = first.parent().unwrap_or(Path::new("."));
    let base = dir.parent().filter(|_| dir.join(MARKER).is_file());
    let (mut total, older) = match base {
        Some(base) => {
            let runs = run_dirs(base).unwrap_or_default();
            let total: u64 = runs.iter().map(|r| dir_bytes(r)).sum();
            let own = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
            let older: Vec<PathBuf> = runs
                .into_iter()
                .filter(|r| r.canonicalize().is_ok_and(|c| c != own))
                .filter(|r| r.file_name() < dir.file_name() && !is_active(r))
                .collect();
            (total, older)
        }
        None => (
            crate::split::parts_of(first)
                .iter()
                .map(|p| std::fs::metadata(p).map_or(0, |m| m.len()))
                .sum(),
            Vec::new(),
        ),
    };
    for run in older {
        if total <= max_bytes {
            return out;
        }
        let size = dir_bytes(&run);
        match std::fs::remove_dir_all(&run) {
            Ok(()) => {
                total = total.saturating_sub(size);
                out.removed.push(run);
            }
            Err(e) => out.failed.push((run, e)),
        }
    }
    for part in crate::split::parts_of(first) {
        if total <= max_bytes {
            break;
        }
        if part == keep {
            continue;
        }
        let size = std::fs::metadata(&part).map_or(0, |m| m.len());
        match std::fs::remove_file(&part) {
            Ok(()) => {
                total = total.saturating_sub(size);
                out.removed.push(part);
            }
            Err(e) => out.failed.push((part, e)),
        }
    }
    out
}
