//! [`McapRecorder`]: typed samples in, a chunked MCAP file out.
//!
//! Chunks are built in memory (the mcap crate's non-seeking mode) and each is written whole and
//! flushed to the OS when it reaches `chunk_kib` of uncompressed records, so a killed recorder
//! leaves a file whose complete chunks are readable ([`crate::reader`]) and loses at most the
//! chunk being built. Chunks are zstd-compressed on this thread (no worker threads).
//! No clock is read here: log times are the samples' `header.stamp_ns`.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use mcap::write::NoSeek;
use polyknee_common::msg::{EventLog, Health, ServiceId};
use polyknee_common::timing::TOPIC_NAMES;

use crate::RecorderError;
use crate::schema::{self, InputTiming, LogEntry, ReceiveAge, Recorded};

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

/// An MCAP file being written; see the module documentation.
pub struct McapRecorder {
    path: PathBuf,
    mcap: mcap::Writer<NoSeek<BufWriter<File>>>,
    chunk_bytes: u64,
    open_chunk_bytes: u64,
    flushes: u64,
    channels: Vec<Channel>,
    by_topic: HashMap<String, usize>,
    json: Vec<u8>,
}

impl McapRecorder {
    /// Creates `path` with every data channel, `/events` and the `polyknee` metadata record,
    /// and flushes them, so that the file is a valid (truncated) MCAP from here on. Chunks close
    /// at `chunk_kib` KiB of uncompressed records (at least 1 KiB).
    pub fn create(path: &Path, chunk_kib: u64, info: &ProfileInfo) -> Result<Self, RecorderError> {
        let file = File::create(path).map_err(|source| RecorderError::Create {
            path: path.to_path_buf(),
            source,
        })?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .disable_seeking(true)
            // we close chunks ourselves, so that each one is flushed when it closes
            .chunk_size(None)
            .library(format!(
                "polyknee-recorder/{} ({})",
                env!("CARGO_PKG_VERSION"),
                mcap::LIBRARY_IDENTIFIER
            ));
        let w = BufWriter::with_capacity(256 * 1024, file);
        let mcap = options
            .create(NoSeek::new(w))
            .map_err(|e| write_err(path, e))?;
        let mut rec = Self {
            path: path.to_path_buf(),
            mcap,
            chunk_bytes: chunk_kib.max(1) * 1024,
            open_chunk_bytes: 0,
            flushes: 0,
            channels: Vec::new(),
            by_topic: HashMap::new(),
            json: Vec::with_capacity(1024),
        };
        rec.add_recorded::<polyknee_common::msg::EncoderSample>()?;
        rec.add_recorded::<polyknee_common::msg::ReferenceSample>()?;
        rec.add_recorded::<polyknee_common::msg::MotorCommand>()?;
        rec.add_recorded::<polyknee_common::msg::MotorState>()?;
        rec.add_recorded::<polyknee_common::msg::PlantState>()?;
        rec.add_recorded::<polyknee_common::msg::ControllerStatus>()?;
        rec.add_recorded::<Health>()?;
        rec.add_recorded::<polyknee_common::msg::RunControl>()?;
        rec.channel(
            schema::EVENTS_TOPIC,
            schema::LOG_SCHEMA_NAME,
            schema::log_schema,
        )?;
        // metadata closes the chunk with the schemas and channels; then flush it to the OS
        rec.write_metadata(&info.metadata())?;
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
        self.channel_with(T::TOPIC, T::SCHEMA_NAME, schema::json_schema::<T>, &meta)
    }

    /// The channel of `topic`, added with its schema on first use.
    fn channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_data: impl FnOnce() -> Vec<u8>,
    ) -> Result<usize, RecorderError> {
        self.channel_with(topic, schema_name, schema_data, &BTreeMap::new())
    }

    /// [`Self::channel`] with the channel's `metadata` (used when it is added).
    fn channel_with(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_data: impl FnOnce() -> Vec<u8>,
        metadata: &BTreeMap<String, String>,
    ) -> Result<usize, RecorderError> {
        if let Some(&i) = self.by_topic.get(topic) {
            return Ok(i);
        }
        let data = schema_data();
        let schema_id = self
            .mcap
            .add_schema(schema_name, schema::SCHEMA_ENCODING, &data)
            .map_err(|e| write_err(&self.path, e))?;
        let id = self
            .mcap
            .add_channel(schema_id, topic, schema::MESSAGE_ENCODING, metadata)
            .map_err(|e| write_err(&self.path, e))?;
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

    /// Writes `value` as JSON on channel `index` at `log_time_ns`; closes and flushes the chunk
    /// when it is full.
    fn put(
        &mut self,
        index: usize,
        log_time_ns: u64,
        value: &impl serde::Serialize,
    ) -> Result<(), RecorderError> {
        self.json.clear();
        serde_json::to_writer(&mut self.json, value).map_err(|e| write_err(&self.path, e))?;
        let ch = &mut self.channels[index];
        let header = MessageHeader {
            channel_id: ch.id,
            sequence: ch.messages as u32,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        ch.messages += 1;
        self.mcap
            .write_to_known_channel(&header, &self.json)
            .map_err(|e| write_err(&self.path, e))?;
        self.open_chunk_bytes += MESSAGE_RECORD_OVERHEAD + self.json.len() as u64;
        if self.open_chunk_bytes >= self.chunk_bytes {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes a sample on its topic's channel at its `header.stamp_ns`.
    pub fn write<T: Recorded>(&mut self, sample: &T) -> Result<(), RecorderError> {
        let i = self.add_recorded::<T>()?;
        self.put(i, sample.header().stamp_ns, sample)
    }

    /// Writes a heartbeat on `polyknee/health` and each of its used input slots on
    /// `/timing/<service>/<topic>` (the recorder's own slots are left out: its
    /// `/timing/recorder/<topic>` channels carry the age of every sample instead).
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
            let i = self.channel(
                &name,
                schema::INPUT_TIMING_SCHEMA_NAME,
                schema::json_schema::<InputTiming>,
            )?;
            self.put(i, h.header.stamp_ns, &InputTiming::from(slot))?;
        }
        Ok(())
    }

    /// Writes a supervisor event on `/events` as a `foxglove.Log` entry.
    pub fn write_event(&mut self, e: &EventLog) -> Result<(), RecorderError> {
        let i = self.channel(
            schema::EVENTS_TOPIC,
            schema::LOG_SCHEMA_NAME,
            schema::log_schema,
        )?;
        self.put(i, e.header.stamp_ns, &LogEntry::from(e))
    }

    /// Writes the recorder's receive age of a sample of `topic` (published at `stamp_ns`,
    /// taken at `received_ns`) on `/timing/recorder/<topic>`, at the sample's log time.
    pub fn write_receive_age(
        &mut self,
        topic: &str,
        tick: u64,
        stamp_ns: u64,
        received_ns: u64,
    ) -> Result<(), RecorderError> {
        let name = schema::timing_topic(ServiceId::Recorder.name(), topic);
        let i = self.channel(
            &name,
            schema::RECEIVE_AGE_SCHEMA_NAME,
            schema::json_schema::<ReceiveAge>,
        )?;
        let age = ReceiveAge {
            tick,
            age_us: received_ns.saturating_sub(stamp_ns) as f64 / 1000.0,
        };
        self.put(i, stamp_ns, &age)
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
            .map_err(|e| write_err(&self.path, e))?;
        self.open_chunk_bytes = 0;
        Ok(())
    }

    /// Closes the open chunk (if any) and hands the buffered bytes to the OS.
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        self.mcap.flush().map_err(|e| write_err(&self.path, e))?;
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

    /// Writes the last chunk, the summary (indexes, statistics) and the footer, and syncs the
    /// file to disk. Returns the messages per channel.
    pub fn finish(mut self) -> Result<Vec<ChannelCount>, RecorderError> {
        self.mcap.finish().map_err(|e| write_err(&self.path, e))?;
        let counts = self.counts();
        let path = self.path.clone();
        let file = self
            .mcap
            .into_inner()
            .into_inner()
            .into_inner()
            .map_err(|e| write_err(&path, e.error()))?;
        file.sync_all().map_err(|e| write_err(&path, e))?;
        Ok(counts)
    }
}

fn write_err(path: &Path, e: impl std::fmt::Display) -> RecorderError {
    RecorderError::Write {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}
