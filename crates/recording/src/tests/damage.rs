//! A recording with damaged bytes inside a compressed chunk (a bit flipped on the disk or in
//! transit): the reader reports it cut before that chunk and never aborts the process on a wild
//! length the damaged stream decodes to (fuzzing finding 5, docs/RELIABILITY.md).

use std::collections::BTreeMap;

use super::TempFile;
use super::synthetic;
use crate::read_recording;

/// Messages per channel in the chunks that end at or before `end` (from the summary's chunk
/// index of the undamaged file).
fn messages_before(full: &[u8], end: u64) -> BTreeMap<String, u64> {
    let summary = mcap::Summary::read(full).unwrap().unwrap();
    let mut out = BTreeMap::new();
    for idx in &summary.chunk_indexes {
        if idx.chunk_start_offset + idx.chunk_length <= end {
            for m in summary.stream_chunk(full, idx).unwrap() {
                *out.entry(m.unwrap().channel.topic.clone()).or_default() += 1;
            }
        }
    }
    out
}

#[test]
fn a_flipped_bit_in_a_compressed_chunk_ends_the_recording_before_that_chunk() {
    let f = TempFile::new("flip-full.mcap");
    synthetic::write(&f.0, 16);
    let full = std::fs::read(&f.0).unwrap();
    let summary = mcap::Summary::read(&full).unwrap().unwrap();
    // the first chunk after one holding messages (the first may hold only channels)
    let (idx, before) = summary
        .chunk_indexes
        .iter()
        .map(|idx| (idx, messages_before(&full, idx.chunk_start_offset)))
        .find(|(_, before)| !before.is_empty())
        .expect("a chunk after messages");
    assert_eq!(idx.compression, "zstd");
    let start = idx.chunk_start_offset;
    // the compressed bytes are the chunk record's last `compressed_size` bytes
    let data_end = start + idx.chunk_length;
    let data_start = data_end - idx.compressed_size;
    let whole = read_recording(&f.0).unwrap();
    let damaged = TempFile::new("flip-damaged.mcap");
    let mut flips = 0;
    // every 7th bit across the compressed bytes: a few hundred single-bit flips
    let bits = (data_end - data_start) * 8;
    for bit in (0..bits).step_by(7) {
        let mut bytes = full.clone();
        bytes[(data_start + bit / 8) as usize] ^= 1 << (bit % 8);
        std::fs::write(&damaged.0, &bytes).unwrap();
        let rec = read_recording(&damaged.0)
            .unwrap_or_else(|e| panic!("bit {bit} of the chunk at byte {start}: {e}"));
        let got: BTreeMap<String, u64> = rec
            .channels
            .iter()
            .filter(|c| c.message_count > 0)
            .map(|c| (c.topic.clone(), c.message_count))
            .collect();
        if !rec.truncated {
            // a flip the decoder does not see (a zstd frame-header bit): the same content,
            // the chunk's CRC holds
            assert_eq!(rec.messages, whole.messages, "bit {bit}: read as undamaged");
            continue;
        }
        assert_eq!(got, before, "bit {bit}: a damaged chunk gave messages");
        let cut = rec.cuts.first().expect("a cut");
        assert_eq!(
            cut.good_bytes, start,
            "bit {bit}: good up to the damaged chunk"
        );
        flips += 1;
    }
    eprintln!("{flips} of {} flips reported as damage", bits.div_ceil(7));
    assert!(flips > 100, "{flips} flips reported as damage");
}

#[test]
fn the_fuzzing_finding_5_inputs_read_as_damaged_files() {
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/corpus/mcap_replay");
    for name in ["finding-5-chunk-record-length", "finding-5b-one-bit-flip"] {
        let rec = read_recording(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(rec.truncated, "{name}");
        assert!(rec.messages.is_empty(), "{name}: its one chunk is damaged");
    }
}
