//! [`McapRecorder`]: typed samples in, a chunked MCAP file out.
//!
//! Messages are CDR ([`crate::schema`]). Chunks are built in memory (the mcap crate's
//! non-seeking mode) and each is written whole and flushed to the OS when it reaches
//! `chunk_kib` of uncompressed records (or when the caller flushes, which the recorder process
//! does for a chunk open longer than `recorder.chunk_s`), so a killed recorder leaves a file
//! whose complete chunks are readable ([`crate::reader`]) and loses at most the chunk being
//! built. Chunks are zstd-compressed at level [`ZSTD_LEVEL`] on this thread (no worker
//! threads).
//!
//! Without [`WriterOptions::index`] the file has no chunk and message indexes: a message
//! index costs 16 uncompressed bytes per message (48 KB/s at 6 topics × 500 Hz, more than
//! the compressed messages of some topics), and Foxglove, the mcap CLI and
//! [`crate::reader`] read such a file front to back (Foxglove loads it whole; the split files
//! keep it small). The summary (schemas, channels, statistics, metadata index) and the footer
//! are written either way.
//!
//! The recorder's own receive ages are aggregated per [`TIMING_INTERVAL_NS`] of log time
//! ([`ReceiveAges`]). No clock is read here: log times are the samples' `header.stamp_ns`.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use mcap::records::{MessageHeader, Metadata};
use mcap::write::NoSeek;
use polyknee_common::msg::{EventLog, Health, ServiceId};
use polyknee_common::timing::TOPIC_NAMES;
use serde::Serialize;

use crate::RecorderError;
use crate::schema::{self, InputTiming, LogEntry, ReceiveAges, Recorded};

/// zstd level of the chunks: level 9 compresses the sim profile's stream to about 0.92 of
/// level 3's size at about 40 MB/s on this machine (the stream is 0.36 MB/s).
pub const ZSTD_LEVEL: u32 = 9;
/// Interval of log time over which the recorder's receive ages are aggregated, ns.
pub const TIMING_INTERVAL_NS: u64 = 1_000_000_000;

/// How a file is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterOptions {
    /// A chunk closes at this many KiB of uncompressed records (at least 1).
    pub chunk_kib: u64,
    /// Write chunk and message indexes (Foxglove seeks in the file instead of loading it whole;
    /// 16 bytes more per message).
    pub index: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            chunk_kib: 4096,
            index: false,
        }
    }
}

/// What the `polyknee` metadata record says about the run.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileInfo {
    /// Profile name (`sim`, `hardware` …).
    pub profile: String,
    /// `lockstep` or `real-time`.
    pub mode: String,
    /// Control rate, Hz.
    pub rate_hz: u64,
    /// CLOCK_REALTIME − CLOCK_MONOTONIC at the start, ns: unix time = log time + this.
    pub monotonic_to_unix_ns: i128,
}

impl ProfileInfo {
    /// The metadata entries (`profile`, `mode`, `rate_hz`, `monotonic_to_unix_ns`, `log_time`).
    pub fn metadata(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("profile".to_string(), self.profile.clone()),
            ("mode".to_string(), self.mode.clone()),
            ("rate_hz".to_string(), self.rate_hz.to_string()),
            (
                "monotonic_to_unix_ns".to_string(),
                self.monotonic_to_unix_ns.to_string(),
            ),
            (
                "log_time".to_string(),
                "CLOCK_MONOTONIC ns (the sample's header.stamp_ns); unix ns = log_time + monotonic_to_unix_ns".to_string(),
            ),
        ])
    }
}

/// Messages written on one channel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelCount {
    /// MCAP topic.
    pub topic: String,
    /// Messages written.
    pub messages: u64,
}

struct Channel {
    id: u16,
    topic: String,
    messages: u64,
}

/// Uncompressed size of a message record besides its data: opcode, length, header, bytes.
const MESSAGE_RECORD_OVERHEAD: u64 = 1 + 8 + 2 + 4 + 8 + 8;

/// The file, counting the bytes handed to it (the count is shared with the recorder, which
/// cannot borrow the writer back from the mcap crate).
struct Counted {
    file: BufWriter<File>,
    bytes: Arc<AtomicU64>,
}

impl Write for Counted {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.bytes.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

/// Receive ages of one topic since the start of the open interval.
#[derive(Debug, Clone, Copy)]
struct AgeWindow {
    start_ns: u64,
    last_stamp_ns: u64,
    ages: ReceiveAges,
    sum_us: f64,
}

/// An MCAP file being written; see the module documentation.
pub struct McapRecorder {
    path: PathBuf,
    mcap: mcap::Writer<NoSeek<Counted>>,
    chunk_bytes: u64,
    open_chunk_bytes: u64,
    flushes: u64,
    channels: Vec<Channel>,
    by_topic: HashMap<String, usize>,
    buf: Vec<u8>,
    file_bytes: Arc<AtomicU64>,
    first_log_time_ns: Option<u64>,
    ages: HashMap<usize, AgeWindow>,
    last_tick: HashMap<usize, u64>,
}

impl McapRecorder {
    /// Creates `path` with every data channel, `/events` and the `polyknee` metadata record
    /// (`info` and `extra` entries), and flushes them, so that the file is a valid (truncated)
    /// MCAP from here on.
    pub fn create(
        path: &Path,
        options: &WriterOptions,
        info: &ProfileInfo,
        extra: &BTreeMap<String, String>,
    ) -> Result<Self, RecorderError> {
        let file = File::create(path).map_err(|source| RecorderError::Create {
            path: path.to_path_buf(),
            source,
        })?;
        let write = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(ZSTD_LEVEL)
            .compression_threads(0)
            .disable_seeking(true)
            .emit_message_indexes(options.index)
            .emit_chunk_indexes(options.index)
            // we close chunks ourselves, so that each one is flushed when it closes
            .chunk_size(None)
            .library(format!(
                "polyknee-recorder/{} ({})",
                env!("CARGO_PKG_VERSION"),
                mcap::LIBRARY_IDENTIFIER
            ));
        let file_bytes = Arc::new(AtomicU64::new(0));
        let w = Counted {
            file: BufWriter::with_capacity(256 * 1024, file),
            bytes: Arc::clone(&file_bytes),
        };
        let mcap = write
            .create(NoSeek::new(w))
            .map_err(|e| mcap_err(path, e))?;
        let mut rec = Self {
            path: path.to_path_buf(),
            mcap,
            chunk_bytes: options.chunk_kib.max(1) * 1024,
            open_chunk_bytes: 0,
            flushes: 0,
            channels: Vec::new(),
            by_topic: HashMap::new(),
            buf: Vec::with_capacity(1024),
            file_bytes,
            first_log_time_ns: None,
            ages: HashMap::new(),
            last_tick: HashMap::new(),
        };
        rec.add_recorded::<polyknee_common::msg::EncoderSample>()?;
        rec.add_recorded::<polyknee_common::msg::ReferenceSample>()?;
        rec.add_recorded::<polyknee_common::msg::MotorCommand>()?;
        rec.add_recorded::<polyknee_common::msg::MotorState>()?;
        rec.add_recorded::<polyknee_common::msg::PlantState>()?;
        rec.add_recorded::<polyknee_common::msg::ControllerStatus>()?;
        rec.add_recorded::<Health>()?;
        rec.add_recorded::<polyknee_common::msg::RunControl>()?;
        rec.events_channel()?;
        // metadata closes the chunk with the schemas and channels; then flush it to the OS
        let mut meta = info.metadata();
        meta.extend(extra.clone());
        rec.write_metadata(&meta)?;
        rec.flush()?;
        Ok(rec)
    }

    fn add_recorded<T: Recorded>(&mut self) -> Result<usize, RecorderError> {
        if let Some(&i) = self.by_topic.get(T::TOPIC) {
            return Ok(i);
        }
        let meta = BTreeMap::from([(
            schema::TYPE_NAME_KEY.to_string(),
            T::type_name().to_string(),
        )]);
        self.cdr_channel::<T>(T::TOPIC, &meta)
    }

    fn events_channel(&mut self) -> Result<usize, RecorderError> {
        let topic = schema::EVENTS_TOPIC;
        if let Some(&i) = self.by_topic.get(topic) {
            return Ok(i);
        }
        let data = schema::log_schema();
        self.channel_with(
            topic,
            (schema::LOG_SCHEMA_NAME, schema::JSONSCHEMA, &data),
            schema::JSON,
            &BTreeMap::new(),
        )
    }

    /// The CDR channel of `topic` carrying `T`, added with its `ros2msg` schema on first use.
    fn cdr_channel<T: Serialize + Default>(
        &mut self,
        topic: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<usize, RecorderError> {
        if let Some(&i) = self.by_topic.get(topic) {
            return Ok(i);
        }
        let s = schema::ros2_schema::<T>();
        self.channel_with(
            topic,
            (&s.name, schema::ROS2MSG, s.text.as_bytes()),
            schema::CDR,
            metadata,
        )
    }

    /// Adds channel `topic` with its schema (name, encoding, data) and `metadata`.
    fn channel_with(
        &mut self,
        topic: &str,
        (schema_name, schema_encoding, data): (&str, &str, &[u8]),
        message_encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<usize, RecorderError> {
        let schema_id = self
            .mcap
            .add_schema(schema_name, schema_encoding, data)
            .map_err(|e| mcap_err(&self.path, e))?;
        let id = self
            .mcap
            .add_channel(schema_id, topic, message_encoding, metadata)
            .map_err(|e| mcap_err(&self.path, e))?;
        self.open_chunk_bytes += (data.len() + 2 * topic.len() + 64) as u64;
        self.channels.push(Channel {
            id,
            topic: topic.to_string(),
            messages: 0,
        });
        self.by_topic
            .insert(topic.to_string(), self.channels.len() - 1);
        Ok(self.channels.len() - 1)
    }

    /// Writes the bytes in `self.buf` on channel `index` at `log_time_ns` with `sequence`;
    /// closes and flushes the chunk when it is full.
    fn put_buf(
        &mut self,
        index: usize,
        log_time_ns: u64,
        sequence: u32,
    ) -> Result<(), RecorderError> {
        let ch = &mut self.channels[index];
        let header = MessageHeader {
            channel_id: ch.id,
            sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        ch.messages += 1;
        self.first_log_time_ns.get_or_insert(log_time_ns);
        self.mcap
            .write_to_known_channel(&header, &self.buf)
            .map_err(|e| mcap_err(&self.path, e))?;
        self.open_chunk_bytes += MESSAGE_RECORD_OVERHEAD + self.buf.len() as u64;
        if self.open_chunk_bytes >= self.chunk_bytes {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes `value` as CDR on channel `index`.
    fn put_cdr(
        &mut self,
        index: usize,
        log_time_ns: u64,
        sequence: u32,
        value: &impl Serialize,
    ) -> Result<(), RecorderError> {
        self.buf.clear();
        schema::encode_cdr(value, &mut self.buf).map_err(|e| write_err(&self.path, e))?;
        self.put_buf(index, log_time_ns, sequence)
    }

    /// Writes a sample on its topic's channel at its `header.stamp_ns` (MCAP sequence: the
    /// publisher's `header.seq`, truncated to 32 bits).
    pub fn write<T: Recorded>(&mut self, sample: &T) -> Result<(), RecorderError> {
        let i = self.add_recorded::<T>()?;
        let h = *sample.header();
        self.put_cdr(i, h.stamp_ns, h.seq as u32, sample)
    }

    /// Writes a heartbeat on `polyknee/health` and each of its used input slots on
    /// `/timing/<service>/<topic>` (the recorder's own slots are left out: its
    /// `/timing/recorder/<topic>` channels carry the ages of every sample instead).
    pub fn write_health(&mut self, h: &Health) -> Result<(), RecorderError> {
        self.write(h)?;
        let Some(service) = ServiceId::from_u32(h.service) else {
            return Ok(());
        };
        if service == ServiceId::Recorder {
            return Ok(());
        }
        for slot in &h.inputs {
            let Some(topic) = TOPIC_NAMES
                .get(slot.topic as usize)
                .filter(|t| !t.is_empty())
            else {
                continue;
            };
            let name = schema::timing_topic(service.name(), topic);
            let i = self.cdr_channel::<InputTiming>(&name, &BTreeMap::new())?;
            let seq = self.channels[i].messages as u32;
            self.put_cdr(i, h.header.stamp_ns, seq, &InputTiming::from(slot))?;
        }
        Ok(())
    }

    /// Writes a supervisor event on `/events` as a `foxglove.Log` entry (JSON).
    pub fn write_event(&mut self, e: &EventLog) -> Result<(), RecorderError> {
        let i = self.events_channel()?;
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &LogEntry::from(e))
            .map_err(|err| write_err(&self.path, err))?;
        let seq = self.channels[i].messages as u32;
        self.put_buf(i, e.header.stamp_ns, seq)
    }

    /// Takes the recorder's receive age of a sample of `topic` (`tick`, published at
    /// `stamp_ns`, taken at `received_ns`); once a sample is [`TIMING_INTERVAL_NS`] past the
    /// first of the open interval, writes the interval's [`ReceiveAges`] on
    /// `/timing/recorder/<topic>` at the log time of its last sample.
    pub fn note_receive_age(
        &mut self,
        topic: &str,
        tick: u64,
        stamp_ns: u64,
        received_ns: u64,
    ) -> Result<(), RecorderError> {
        let name = schema::timing_topic(ServiceId::Recorder.name(), topic);
        let i = self.cdr_channel::<ReceiveAges>(&name, &BTreeMap::new())?;
        if self
            .ages
            .get(&i)
            .is_some_and(|w| stamp_ns.saturating_sub(w.start_ns) >= TIMING_INTERVAL_NS)
        {
            self.write_ages(i)?;
        }
        let age_us = received_ns.saturating_sub(stamp_ns) as f64 / 1000.0;
        let missing = match self.last_tick.insert(i, tick) {
            Some(prev) if tick > prev + 1 => (tick - prev - 1).min(u64::from(u32::MAX)) as u32,
            _ => 0,
        };
        let w = self.ages.entry(i).or_insert(AgeWindow {
            start_ns: stamp_ns,
            last_stamp_ns: stamp_ns,
            ages: ReceiveAges {
                first_tick: tick,
                age_min_us: f64::INFINITY,
                age_max_us: f64::NEG_INFINITY,
                ..ReceiveAges::default()
            },
            sum_us: 0.0,
        });
        w.last_stamp_ns = w.last_stamp_ns.max(stamp_ns);
        w.ages.last_tick = tick;
        w.ages.samples += 1;
        w.ages.missing_ticks = w.ages.missing_ticks.saturating_add(missing);
        w.ages.age_min_us = w.ages.age_min_us.min(age_us);
        w.ages.age_max_us = w.ages.age_max_us.max(age_us);
        w.sum_us += age_us;
        Ok(())
    }

    /// Writes the open receive-age interval of channel `index` (if any) and closes it.
    fn write_ages(&mut self, index: usize) -> Result<(), RecorderError> {
        let Some(w) = self.ages.remove(&index) else {
            return Ok(());
        };
        let ages = ReceiveAges {
            age_mean_us: w.sum_us / f64::from(w.ages.samples.max(1)),
            ..w.ages
        };
        let seq = self.channels[index].messages as u32;
        self.put_cdr(index, w.last_stamp_ns, seq, &ages)
    }

    /// Writes every open receive-age interval (at the end of a file).
    fn write_all_ages(&mut self) -> Result<(), RecorderError> {
        let mut open: Vec<usize> = self.ages.keys().copied().collect();
        open.sort_unstable();
        for i in open {
            self.write_ages(i)?;
        }
        Ok(())
    }

    /// Writes a `polyknee` metadata record (closes the open chunk). A reader merges all of
    /// them, later entries winning.
    pub fn write_metadata(
        &mut self,
        entries: &BTreeMap<String, String>,
    ) -> Result<(), RecorderError> {
        let m = Metadata {
            name: schema::METADATA_NAME.to_string(),
            metadata: entries.clone(),
        };
        self.mcap
            .write_metadata(&m)
            .map_err(|e| mcap_err(&self.path, e))?;
        self.open_chunk_bytes = 0;
        Ok(())
    }

    /// Closes the open chunk (if any) and hands the buffered bytes to the OS.
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        self.mcap.flush().map_err(|e| mcap_err(&self.path, e))?;
        self.open_chunk_bytes = 0;
        self.flushes += 1;
        Ok(())
    }

    /// Chunks closed and flushed so far (by size or by [`Self::flush`]).
    pub fn flushes(&self) -> u64 {
        self.flushes
    }

    /// Uncompressed bytes in the open chunk (0: nothing would be lost by a kill now).
    pub fn open_chunk_bytes(&self) -> u64 {
        self.open_chunk_bytes
    }

    /// Bytes of the file handed to the OS so far (its size on disk after a flush).
    pub fn file_bytes(&self) -> u64 {
        self.file_bytes.load(Ordering::Relaxed)
    }

    /// Log time of the first message written, ns (`None` before it).
    pub fn first_log_time_ns(&self) -> Option<u64> {
        self.first_log_time_ns
    }

    /// Messages written per channel, in channel order.
    pub fn counts(&self) -> Vec<ChannelCount> {
        self.channels
            .iter()
            .map(|c| ChannelCount {
                topic: c.topic.clone(),
                messages: c.messages,
            })
            .collect()
    }

    /// Messages written on all channels.
    pub fn total_messages(&self) -> u64 {
        self.channels.iter().map(|c| c.messages).sum()
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes the open receive-age intervals, the last chunk, the summary (statistics,
    /// schemas, channels, metadata index; chunk indexes with [`WriterOptions::index`]) and the
    /// footer, and syncs the file to disk. Returns the messages per channel.
    pub fn finish(mut self) -> Result<Vec<ChannelCount>, RecorderError> {
        self.write_all_ages()?;
        self.mcap.finish().map_err(|e| mcap_err(&self.path, e))?;
        let counts = self.counts();
        let path = self.path.clone();
        let file = self
            .mcap
            .into_inner()
            .into_inner()
            .file
            .into_inner()
            .map_err(|e| write_err(&path, e.error()))?;
        file.sync_all().map_err(|e| write_err(&path, e))?;
        Ok(counts)
    }
}

/// A failed mcap call: its I/O error's own message (the mcap crate's says only "I/O error").
fn mcap_err(path: &Path, e: mcap::McapError) -> RecorderError {
    match e {
        mcap::McapError::Io(io) => write_err(path, io),
        other => write_err(path, other),
    }
}

fn write_err(path: &Path, e: impl std::fmt::Display) -> RecorderError {
    RecorderError::Write {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}
