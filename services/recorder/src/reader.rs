//! [`read_recording`]: a whole recording into memory, complete or cut anywhere.
//!
//! Built on the mcap crate's sans-IO `LinearReader`, which reads records front to back and
//! never needs the summary or the footer. Chunks are taken whole (`emit_chunks`) and decoded
//! with `ChunkReader`, so a half-written chunk gives nothing rather than a part: a file cut
//! anywhere yields every message of its complete chunks, with `truncated = true`. Reading stops
//! at the first record that is incomplete or damaged.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::RecorderError;

/// One channel of a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// MCAP topic (`polyknee/encoder`, `/timing/planner/polyknee/encoder`, `/events` …).
    pub topic: String,
    /// Schema name (`polyknee.EncoderSample`, `foxglove.Log` …); empty without a schema.
    pub schema_name: String,
    /// Schema encoding (`jsonschema`).
    pub schema_encoding: String,
    /// Message encoding (`json`).
    pub message_encoding: String,
    /// Messages read on this channel.
    pub message_count: u64,
    /// The channel's metadata: on data channels [`crate::schema::TYPE_NAME_KEY`], the
    /// message's versioned type name (absent in recordings made before it was recorded).
    pub metadata: BTreeMap<String, String>,
}

impl ChannelInfo {
    /// The versioned type name of the channel's messages (`polyknee::EncoderSample/v1`), if
    /// the recording has it.
    pub fn type_name(&self) -> Option<&str> {
        self.metadata
            .get(crate::schema::TYPE_NAME_KEY)
            .map(String::as_str)
    }
}

/// One message of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// MCAP topic of its channel.
    pub topic: String,
    /// Log time: the sample's `header.stamp_ns`, CLOCK_MONOTONIC ns.
    pub log_time_ns: u64,
    /// The message (`Null` for a channel whose encoding is not `json`).
    pub data: serde_json::Value,
}

/// A recording as read back.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Recording {
    /// Channels in the order of their ids.
    pub channels: Vec<ChannelInfo>,
    /// Messages in file order (per channel: in the order written).
    pub messages: Vec<Message>,
    /// True when the file has no complete footer: cut (killed recorder) or damaged.
    pub truncated: bool,
    /// Entries of every metadata record, merged (a later record wins): `profile`, `mode`,
    /// `rate_hz`, `monotonic_to_unix_ns` … (see [`crate::writer::ProfileInfo`]).
    pub metadata: BTreeMap<String, String>,
}

impl Recording {
    /// The channel of `topic`.
    pub fn channel(&self, topic: &str) -> Option<&ChannelInfo> {
        self.channels.iter().find(|c| c.topic == topic)
    }

    /// The messages of `topic`, in order.
    pub fn messages_on<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a Message> + 'a {
        self.messages.iter().filter(move |m| m.topic == topic)
    }
}

struct State {
    path: PathBuf,
    schemas: HashMap<u16, (String, String)>,
    channels: BTreeMap<u16, ChannelInfo>,
    rec: Recording,
    saw_footer: bool,
}

impl State {
    /// Takes one record outside a chunk (a chunk's records one by one).
    fn apply(&mut self, record: Record<'_>) -> Result<(), Stop> {
        match record {
            Record::Schema { header, .. } => {
                self.schemas
                    .entry(header.id)
                    .or_insert((header.name, header.encoding));
            }
            Record::Channel(c) => {
                let (schema_name, schema_encoding) =
                    self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                self.channels.entry(c.id).or_insert(ChannelInfo {
                    topic: c.topic,
                    schema_name,
                    schema_encoding,
                    message_encoding: c.message_encoding,
                    message_count: 0,
                    metadata: c.metadata,
                });
            }
            Record::Message { header, data } => {
                let Some(ch) = self.channels.get(&header.channel_id) else {
                    return Err(Stop::Damaged(format!(
                        "message on unknown channel {}",
                        header.channel_id
                    )));
                };
                let value = if ch.message_encoding == crate::schema::MESSAGE_ENCODING {
                    serde_json::from_slice(&data).map_err(|e| {
                        Stop::Fatal(RecorderError::BadMessage {
                            path: self.path.clone(),
                            topic: ch.topic.clone(),
                            log_time_ns: header.log_time,
                            detail: e.to_string(),
                        })
                    })?
                } else {
                    serde_json::Value::Null
                };
                self.rec.messages.push(Message {
                    topic: ch.topic.clone(),
                    log_time_ns: header.log_time,
                    data: value,
                });
            }
            Record::Chunk { header, data } => {
                // all or nothing: a chunk that fails half way adds no message
                let before = self.rec.messages.len();
                let result = mcap::read::ChunkReader::new(header, &data)
                    .map_err(|e| Stop::Damaged(e.to_string()))
                    .and_then(|records| {
                        for r in records {
                            self.apply(r.map_err(|e| Stop::Damaged(e.to_string()))?)?;
                        }
                        Ok(())
                    });
                if result.is_err() {
                    self.rec.messages.truncate(before);
                }
                result?;
            }
            Record::Metadata(m) => self.rec.metadata.extend(m.metadata),
            Record::Footer(_) => self.saw_footer = true,
            _ => {}
        }
        Ok(())
    }

    fn finish(mut self, truncated: bool) -> Recording {
        let mut counts: HashMap<&str, u64> = HashMap::new();
        for m in &self.rec.messages {
            *counts.entry(m.topic.as_str()).or_default() += 1;
        }
        let mut channels: Vec<ChannelInfo> = self.channels.into_values().collect();
        for c in &mut channels {
            c.message_count = counts.get(c.topic.as_str()).copied().unwrap_or(0);
        }
        self.rec.channels = channels;
        self.rec.truncated = truncated || !self.saw_footer;
        self.rec
    }
}

/// Why reading stopped early.
enum Stop {
    /// The rest of the file is unusable (cut or damaged): keep what was read.
    Damaged(String),
    /// The file cannot be used at all.
    Fatal(RecorderError),
}

/// Reads the recording at `path`: every message of every complete chunk. A cut or damaged
/// file gives what precedes the damage with `truncated = true`; an empty file or one that is
/// not MCAP gives an error naming the file.
pub fn read_recording(path: impl AsRef<Path>) -> Result<Recording, RecorderError> {
    let path = path.as_ref();
    let open_err = |source| RecorderError::Open {
        path: path.to_path_buf(),
        source,
    };
    let mut file = File::open(path).map_err(open_err)?;
    let len = file.metadata().map_err(open_err)?.len();
    let mut magic = Vec::with_capacity(mcap::MAGIC.len());
    (&mut file)
        .take(mcap::MAGIC.len() as u64)
        .read_to_end(&mut magic)
        .map_err(open_err)?;
    if magic.is_empty() {
        return Err(RecorderError::Empty {
            path: path.to_path_buf(),
        });
    }
    if !mcap::MAGIC.starts_with(&magic) {
        return Err(RecorderError::NotMcap {
            path: path.to_path_buf(),
        });
    }
    let mut state = State {
        path: path.to_path_buf(),
        schemas: HashMap::new(),
        channels: BTreeMap::new(),
        rec: Recording::default(),
        saw_footer: false,
    };
    if magic.len() < mcap::MAGIC.len() {
        return Ok(state.finish(true));
    }
    let options = LinearReaderOptions::default()
        .with_skip_start_magic(true)
        .with_emit_chunks(true)
        // no record is longer than the file: a wild length is damage, not an allocation
        .with_record_length_limit(usize::try_from(len).unwrap_or(usize::MAX).max(64));
    let mut reader = LinearReader::new_with_options(options);
    let mut truncated = false;
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let n = file.read(reader.insert(need)).map_err(open_err)?;
                reader.notify_read(n);
            }
            Ok(LinearReadEvent::Record { data, opcode }) => {
                let outcome = mcap::parse_record(opcode, data)
                    .map_err(|e| Stop::Damaged(e.to_string()))
                    .and_then(|r| state.apply(r));
                match outcome {
                    Ok(()) => {}
                    Err(Stop::Fatal(e)) => return Err(e),
                    Err(Stop::Damaged(why)) => {
                        tracing::debug!("{}: stopped reading: {why}", path.display());
                        truncated = true;
                        break;
                    }
                }
            }
            Err(e) => {
                tracing::debug!("{}: stopped reading: {e}", path.display());
                truncated = true;
                break;
            }
        }
    }
    Ok(state.finish(truncated))
}
