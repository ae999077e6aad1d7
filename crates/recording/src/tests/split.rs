//! A recording split into several files: each complete and readable alone, in order, their
//! messages together those of one file; the budget removes the oldest, never the open file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use polyknee_common::msg::EncoderSample;
use polyknee_common::profile::Profile;
use polyknee_common::topics;

use super::synthetic::{self, TICKS};
use crate::budget::{self, MARKER, RunLock};
use crate::schema::Recorded;
use crate::{SplitPolicy, WriterOptions, decode, parts_of, read_recording, visit_recording};

const SMALL_CHUNKS: WriterOptions = WriterOptions {
    chunk_kib: 16,
    index: false,
};

/// Encoder ticks over `files`, in order.
fn encoder_ticks(files: &[PathBuf]) -> Vec<u64> {
    let mut ticks = Vec::new();
    for f in files {
        visit_recording(f, |m| {
            if m.channel.topic == EncoderSample::TOPIC {
                ticks.push(decode::<EncoderSample>(&m)?.header.tick);
            }
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    }
    ticks
}

#[test]
fn split_files_stand_alone_and_together_are_the_whole_recording() {
    let d = tempfile::tempdir().unwrap();
    let whole = d.path().join("whole").join("run.mcap");
    std::fs::create_dir_all(whole.parent().unwrap()).unwrap();
    let (one, files) = synthetic::write_split(&whole, &SMALL_CHUNKS, synthetic::ONE_FILE).unwrap();
    assert_eq!(files, 1);
    let first = d.path().join("split").join("run.mcap");
    std::fs::create_dir_all(first.parent().unwrap()).unwrap();
    let policy = SplitPolicy {
        split_bytes: 40 * 1024,
        split_ns: 0,
        max_total_bytes: u64::MAX,
    };
    let (counts, files) = synthetic::write_split(&first, &SMALL_CHUNKS, policy).unwrap();
    assert!(files >= 4, "{files} files");
    let parts = parts_of(&first);
    assert_eq!(parts.len() as u32, files);
    assert_eq!(parts[0], first);
    assert_eq!(parts[1], first.with_file_name("run-0001.mcap"));
    // every data message once, in order; the receive ages are per file (an interval that a
    // split cuts is written in two), the rest equal
    assert_eq!(encoder_ticks(&parts), (0..TICKS).collect::<Vec<_>>());
    let not_ages = |m: &BTreeMap<String, u64>| -> BTreeMap<String, u64> {
        m.iter()
            .filter(|(t, _)| !t.starts_with("/timing/recorder/"))
            .map(|(t, n)| (t.clone(), *n))
            .collect()
    };
    assert_eq!(not_ages(&counts), not_ages(&one));
    for (k, p) in parts.iter().enumerate() {
        let bytes = std::fs::read(p).unwrap();
        let size = bytes.len() as u64;
        assert!(
            k + 1 == parts.len() || size < policy.split_bytes + 32 * 1024,
            "{}: {size} bytes",
            p.display()
        );
        // complete: summary and footer, every schema and channel, the metadata again
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(summary.channels.len(), one.len(), "{}", p.display());
        let rec = read_recording(p).unwrap();
        assert!(!rec.truncated, "{}", p.display());
        assert_eq!(rec.metadata["part"], k.to_string());
        assert_eq!(rec.metadata["profile"], "sim");
        assert!(rec.messages_on(topics::ENCODER.name).count() > 0);
    }
}

#[test]
fn a_time_split_starts_a_file_per_interval_of_log_time() {
    let d = tempfile::tempdir().unwrap();
    let first = d.path().join("run.mcap");
    // the synthetic run spans 4 s of log time: a file per second
    let policy = SplitPolicy {
        split_bytes: 0,
        split_ns: 1_000_000_000,
        max_total_bytes: u64::MAX,
    };
    let (_, files) = synthetic::write_split(&first, &SMALL_CHUNKS, policy).unwrap();
    assert_eq!(files, 4);
    let parts = parts_of(&first);
    assert_eq!(encoder_ticks(&parts), (0..TICKS).collect::<Vec<_>>());
    let first_ticks = encoder_ticks(&parts[1..2]);
    assert_eq!(first_ticks.first(), Some(&(TICKS / 4)));
}

fn fake_run(base: &Path, name: &str, bytes: usize) -> PathBuf {
    let d = base.join(name);
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join(MARKER), "x").unwrap();
    std::fs::write(d.join("run.mcap"), vec![0u8; bytes]).unwrap();
    d
}

#[test]
fn the_budget_removes_older_runs_then_the_oldest_files_and_keeps_the_newest() {
    let base = tempfile::tempdir().unwrap();
    let old = fake_run(base.path(), "20261201-000000-sim-lockstep", 300_000);
    let busy = fake_run(base.path(), "20261202-000000-sim-lockstep", 300_000);
    let _held = RunLock::take(&busy).expect("lock");
    assert!(budget::is_active(&busy) && !budget::is_active(&old));
    let mine = base.path().join("20261203-000000-sim-rt");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join(MARKER), "x").unwrap();
    let first = mine.join("run.mcap");
    let policy = SplitPolicy {
        split_bytes: 40 * 1024,
        split_ns: 0,
        // the busy run and about two split files: the old run must go, and more
        max_total_bytes: 300_000 + 100 * 1024,
    };
    let (_, files) = synthetic::write_split(&first, &SMALL_CHUNKS, policy).unwrap();
    assert!(files >= 4, "{files} files");
    assert!(!old.exists(), "the older run went first");
    assert!(busy.exists(), "a run being recorded is never removed");
    let left = parts_of(&first);
    assert!(!left.is_empty() && left.len() < files as usize, "{left:?}");
    let last = super::split_name(files - 1);
    assert_eq!(
        left.last()
            .and_then(|p| p.file_name())
            .map(|n| n.to_string_lossy().into_owned()),
        Some(last),
        "the newest file is kept"
    );
    assert!(!first.exists(), "the oldest file went");
    let used = budget::dir_bytes(&busy) + budget::dir_bytes(&mine);
    assert!(
        used <= policy.max_total_bytes + policy.split_bytes + 32 * 1024,
        "{used} bytes"
    );
    // what is left still reads, the newest ticks last
    let ticks = encoder_ticks(&left);
    assert_eq!(ticks.last(), Some(&(TICKS - 1)));
    assert!(ticks.windows(2).all(|w| w[1] == w[0] + 1));
}

#[test]
fn the_split_keys_are_checked_with_the_fix_in_the_message() {
    let load = |set: &str| Profile::load(None, &[set.to_string()]).map(|p| p.recorder);
    let r = load("recorder.split_mib=64").unwrap();
    assert_eq!((r.split_mib, r.split_ns()), (64, 0));
    assert_eq!(
        load("recorder.split_s=600").unwrap().split_ns(),
        600_000_000_000
    );
    for (set, says) in [
        ("recorder.split_mib=4096", "max_total_mib"),
        ("recorder.split_s=0.5", "0 (no split by time)"),
        ("recorder.split_s=-1", "split_s"),
        ("recorder.chunk_s=0", "chunk_s"),
    ] {
        let e = load(set).unwrap_err().to_string();
        assert!(e.contains(says), "{set}: {e}");
    }
}
