//! A recording cut anywhere: no panic, `truncated`, exactly the messages of complete chunks.

use std::collections::BTreeMap;

use super::TempFile;
use super::synthetic;
use crate::{RecorderError, read_recording};

/// Messages per channel in the chunks that end at or before `cut` (from the summary's chunk
/// index, read with the mcap crate on the full file).
fn expected(full: &[u8], cut: u64) -> BTreeMap<String, u64> {
    let summary = mcap::Summary::read(full).unwrap().unwrap();
    let mut out = BTreeMap::new();
    for idx in &summary.chunk_indexes {
        if idx.chunk_start_offset + idx.chunk_length <= cut {
            for m in summary.stream_chunk(full, idx).unwrap() {
                *out.entry(m.unwrap().channel.topic.clone()).or_default() += 1;
            }
        }
    }
    out
}

#[test]
fn a_cut_file_gives_the_messages_of_its_complete_chunks() {
    let f = TempFile::new("full.mcap");
    synthetic::write(&f.0, 16);
    let full = std::fs::read(&f.0).unwrap();
    let len = full.len() as u64;
    let mut cuts: Vec<u64> = (1..16).map(|k| len * k / 16).collect();
    cuts.extend([9, 40, 200, len - 1]);
    cuts.sort_unstable();
    let cut_file = TempFile::new("cut.mcap");
    let mut prev: BTreeMap<String, u64> = BTreeMap::new();
    for cut in cuts {
        std::fs::write(&cut_file.0, &full[..cut as usize]).unwrap();
        let rec = read_recording(&cut_file.0).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        assert!(rec.truncated, "cut at {cut} of {len}");
        eprintln!("cut {cut:>8} of {len}: {} messages", rec.messages.len());
        let got: BTreeMap<String, u64> = rec
            .channels
            .iter()
            .filter(|c| c.message_count > 0)
            .map(|c| (c.topic.clone(), c.message_count))
            .collect();
        assert_eq!(got, expected(&full, cut), "cut at {cut} of {len}");
        for (topic, n) in &prev {
            assert!(
                got.get(topic).copied().unwrap_or(0) >= *n,
                "{topic} shrank at cut {cut}"
            );
        }
        if cut > 200 {
            assert_eq!(
                rec.metadata["profile"], "sim",
                "the metadata is in the first bytes"
            );
            assert!(rec.channel("polyknee/encoder").is_some());
        }
        prev = got;
    }
    let all: u64 = prev.values().sum();
    assert_eq!(
        all,
        read_recording(&f.0).unwrap().messages.len() as u64,
        "1 byte short: every chunk"
    );
}

#[test]
fn a_stub_of_the_magic_is_an_empty_truncated_recording() {
    let f = TempFile::new("stub.mcap");
    std::fs::write(&f.0, &mcap::MAGIC[..5]).unwrap();
    let rec = read_recording(&f.0).unwrap();
    assert!(rec.truncated && rec.messages.is_empty() && rec.channels.is_empty());
}

#[test]
fn not_mcap_empty_and_missing_files_are_errors_naming_the_file() {
    let f = TempFile::new("notes.txt");
    std::fs::write(&f.0, "t_s,knee_deg\n0.0,10.0\n").unwrap();
    let e = read_recording(&f.0).unwrap_err();
    assert!(matches!(e, RecorderError::NotMcap { .. }), "{e}");
    assert!(e.to_string().contains(&*f.0.to_string_lossy()), "{e}");
    assert!(e.to_string().contains("not an MCAP file"), "{e}");

    std::fs::write(&f.0, "").unwrap();
    let e = read_recording(&f.0).unwrap_err();
    assert!(
        matches!(e, RecorderError::Empty { .. }) && e.to_string().contains(&*f.0.to_string_lossy()),
        "{e}"
    );

    let missing = std::env::temp_dir().join("polyknee-recorder-test-no-such-file.mcap");
    let e = read_recording(&missing).unwrap_err();
    assert!(
        matches!(e, RecorderError::Open { .. }) && e.to_string().contains("no-such-file"),
        "{e}"
    );
}
