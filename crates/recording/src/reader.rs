//! Reading recordings back, complete or cut anywhere, JSON (before issue 11) or CDR.
//!
//! - [`visit_recording`]: every message of a file as raw bytes, in file order, with its
//!   channel; [`decode`] turns one into its typed sample (bit for bit from CDR).
//! - [`read_recording`]: a whole file into memory, each message as a JSON value (CDR messages
//!   are decoded and converted, so callers see one shape for both encodings; a non-finite
//!   `f64` becomes `null` as in the JSON recordings).
//! - [`read_recordings`]: several files of one recording (its split files, [`crate::split`])
//!   as one.
//!
//! Built on the mcap crate's sans-IO `LinearReader`, which reads records front to back and
//! never needs the summary or the footer. Chunks are taken whole (`emit_chunks`) and each is
//! decompressed and CRC-checked, with bounded lengths, before its records are taken
//! (`chunk_records`), so a half-written or damaged chunk gives nothing rather than a part: a file cut
//! anywhere yields every message of its complete chunks, with `truncated = true`. Reading stops
//! at the first record that is incomplete or damaged.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use polyknee_common::msg::{
    ControllerStatus, EncoderSample, Health, MotorCommand, MotorState, PlantState, ReferenceSample,
    RunControl,
};
use serde::de::DeserializeOwned;

use crate::RecorderError;
use crate::schema::{self, InputTiming, ReceiveAges, Recorded};

/// One channel of a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// MCAP topic (`polyknee/encoder`, `/timing/planner/polyknee/encoder`, `/events` …).
    pub topic: String,
    /// Schema name (`polyknee/msg/EncoderSample`, `polyknee.EncoderSample` before CDR,
    /// `foxglove.Log` …); empty without a schema.
    pub schema_name: String,
    /// Schema encoding (`ros2msg`; `jsonschema` in recordings before CDR and on `/events`).
    pub schema_encoding: String,
    /// Message encoding (`cdr`; `json` in recordings before CDR and on `/events`).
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
    /// The message as JSON ([`to_json`]; `Null` for a schema this build does not know).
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
    /// Where each truncated file stops being readable ([`Cut`]), in file order.
    pub cuts: Vec<Cut>,
}

/// Where a cut or damaged file stops being readable.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Cut {
    /// The file.
    pub path: PathBuf,
    /// Its size, bytes (where a power loss or a killed recorder cut it).
    pub file_bytes: u64,
    /// Bytes from its start up to the end of the last record read whole: everything before is
    /// recovered, everything after is lost.
    pub good_bytes: u64,
    /// Messages recovered from it.
    pub messages: u64,
}

impl std::fmt::Display for Cut {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: recording cut at byte {} (no footer: recorder killed, power lost or disk full), {} messages recovered from its first {} bytes",
            self.path.display(),
            self.file_bytes,
            self.messages,
            self.good_bytes
        )
    }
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

/// One message as stored, with its channel.
#[derive(Debug, Clone, Copy)]
pub struct RawMessage<'a> {
    /// The file it is in.
    pub path: &'a Path,
    /// Its channel (`message_count` not yet final).
    pub channel: &'a ChannelInfo,
    /// Log time: the sample's `header.stamp_ns`, CLOCK_MONOTONIC ns.
    pub log_time_ns: u64,
    /// The message's bytes, in the channel's message encoding.
    pub data: &'a [u8],
    /// The metadata records read so far, merged (the recorder writes the `polyknee` record
    /// before the first message of every file).
    pub metadata: &'a BTreeMap<String, String>,
}

impl RawMessage<'_> {
    fn bad(&self, detail: impl std::fmt::Display) -> RecorderError {
        RecorderError::BadMessage {
            path: self.path.to_path_buf(),
            topic: self.channel.topic.clone(),
            log_time_ns: self.log_time_ns,
            encoding: self.channel.message_encoding.clone(),
            detail: detail.to_string(),
        }
    }
}

/// The message as a `T`: from CDR bit for bit, from JSON as serde_json reads it (a `null`
/// written for a non-finite `f64` does not decode). An error for another encoding or bytes
/// that are not a `T`.
pub fn decode<T: DeserializeOwned>(m: &RawMessage<'_>) -> Result<T, RecorderError> {
    match m.channel.message_encoding.as_str() {
        schema::CDR => schema::decode_cdr(m.data).map_err(|e| m.bad(e)),
        schema::JSON => serde_json::from_slice(m.data).map_err(|e| m.bad(e)),
        other => Err(m.bad(format!("unknown message encoding `{other}`"))),
    }
}

fn cdr_json<T: DeserializeOwned + serde::Serialize>(
    m: &RawMessage<'_>,
) -> Result<serde_json::Value, RecorderError> {
    let v: T = decode(m)?;
    serde_json::to_value(v).map_err(|e| m.bad(e))
}

/// The message as a JSON value: JSON parsed, CDR of a known schema decoded and converted;
/// `Null` for a schema or encoding this build does not know.
pub fn to_json(m: &RawMessage<'_>) -> Result<serde_json::Value, RecorderError> {
    match m.channel.message_encoding.as_str() {
        schema::JSON => serde_json::from_slice(m.data).map_err(|e| m.bad(e)),
        schema::CDR => match m.channel.schema_name.as_str() {
            EncoderSample::ROS2_NAME => cdr_json::<EncoderSample>(m),
            ReferenceSample::ROS2_NAME => cdr_json::<ReferenceSample>(m),
            MotorCommand::ROS2_NAME => cdr_json::<MotorCommand>(m),
            MotorState::ROS2_NAME => cdr_json::<MotorState>(m),
            PlantState::ROS2_NAME => cdr_json::<PlantState>(m),
            ControllerStatus::ROS2_NAME => cdr_json::<ControllerStatus>(m),
            Health::ROS2_NAME => cdr_json::<Health>(m),
            RunControl::ROS2_NAME => cdr_json::<RunControl>(m),
            schema::INPUT_TIMING_SCHEMA_NAME => cdr_json::<InputTiming>(m),
            schema::RECEIVE_AGES_SCHEMA_NAME => cdr_json::<ReceiveAges>(m),
            _ => Ok(serde_json::Value::Null),
        },
        _ => Ok(serde_json::Value::Null),
    }
}

/// What a visit found besides the messages.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Outline {
    /// Channels in the order of their ids, with the messages visited on each.
    pub channels: Vec<ChannelInfo>,
    /// True when the file has no complete footer: cut (killed recorder) or damaged.
    pub truncated: bool,
    /// Entries of every metadata record, merged (a later record wins).
    pub metadata: BTreeMap<String, String>,
    /// Where the file stops being readable when it is truncated (`None`: complete).
    pub cut: Option<Cut>,
}

struct State<'f, F> {
    path: PathBuf,
    schemas: HashMap<u16, (String, String)>,
    channels: BTreeMap<u16, ChannelInfo>,
    metadata: BTreeMap<String, String>,
    saw_footer: bool,
    /// Messages visited.
    messages: u64,
    /// End of the last record read whole, bytes from the start of the file.
    good_bytes: u64,
    visit: &'f mut F,
}

impl<'f, F: FnMut(RawMessage<'_>) -> Result<(), RecorderError>> State<'f, F> {
    /// The state at the start of the file at `path`, `good_bytes` (its magic) read.
    fn new(path: &Path, good_bytes: u64, visit: &'f mut F) -> Self {
        State {
            path: path.to_path_buf(),
            schemas: HashMap::new(),
            channels: BTreeMap::new(),
            metadata: BTreeMap::new(),
            saw_footer: false,
            messages: 0,
            good_bytes,
            visit,
        }
    }

    /// Reads the records after the magic from `file` (`file_bytes` long) to its end or to the
    /// first record that is incomplete or damaged; true if it stopped at such a record.
    fn read_records(&mut self, file: &mut File, file_bytes: u64) -> Result<bool, RecorderError> {
        let mut reader = LinearReader::new_with_options(file_options(file_bytes));
        while let Some(event) = reader.next_event() {
            let damage = match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = file
                        .read(reader.insert(need))
                        .map_err(open_err(&self.path))?;
                    reader.notify_read(n);
                    None
                }
                Ok(LinearReadEvent::Record { data, opcode }) => self.take_record(opcode, data)?,
                Err(e) => Some(e.to_string()),
            };
            if let Some(why) = damage {
                tracing::debug!("{}: stopped reading: {why}", self.path.display());
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Takes the record of `opcode` with body `data` and counts its bytes as good; a chunk all
    /// or nothing (one that fails half way gives no message). What is damaged, if the rest of
    /// the file is unusable; an error if the file is not usable at all.
    fn take_record(&mut self, opcode: u8, data: &[u8]) -> Result<Option<String>, RecorderError> {
        let outcome = if opcode == mcap::records::op::CHUNK {
            chunk_records(data)
                .map_err(Stop::Damaged)
                .and_then(|records| records.into_iter().try_for_each(|r| self.apply(r)))
        } else {
            mcap::parse_record(opcode, data)
                .map_err(|e| Stop::Damaged(e.to_string()))
                .and_then(|r| self.apply(r))
        };
        match outcome {
            Ok(()) => {
                self.good_bytes += record_bytes(data.len());
                Ok(None)
            }
            Err(Stop::Fatal(e)) => Err(e),
            Err(Stop::Damaged(why)) => Ok(Some(why)),
        }
    }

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
                let Some(ch) = self.channels.get_mut(&header.channel_id) else {
                    return Err(Stop::Damaged(format!(
                        "message on unknown channel {}",
                        header.channel_id
                    )));
                };
                ch.message_count += 1;
                self.messages += 1;
                let m = RawMessage {
                    path: &self.path,
                    channel: ch,
                    log_time_ns: header.log_time,
                    data: &data,
                    metadata: &self.metadata,
                };
                (self.visit)(m).map_err(Stop::Fatal)?;
            }
            Record::Chunk { .. } => {
                // chunks are read from their raw bytes by `chunk_records`; one in a chunk is
                // damage
                return Err(Stop::Damaged("a chunk inside a chunk".to_string()));
            }
            Record::Metadata(m) => self.metadata.extend(m.metadata),
            Record::Footer(_) => self.saw_footer = true,
            _ => {}
        }
        Ok(())
    }

    fn finish(self, truncated: bool, file_bytes: u64) -> Outline {
        let truncated = truncated || !self.saw_footer;
        Outline {
            cut: truncated.then(|| Cut {
                path: self.path.clone(),
                file_bytes,
                good_bytes: self.good_bytes,
                messages: self.messages,
            }),
            channels: self.channels.into_values().collect(),
            truncated,
            metadata: self.metadata,
        }
    }
}

/// Why reading stopped early.
enum Stop {
    /// The rest of the file is unusable (cut or damaged): keep what was read.
    Damaged(String),
    /// The file cannot be used at all.
    Fatal(RecorderError),
}

/// The largest chunk a recording may hold, uncompressed, bytes: the recorder closes a chunk at
/// `recorder.chunk_kib` (at most 65,536 KiB), plus a margin for the record that crosses it.
pub const MAX_CHUNK_BYTES: usize = 65 * 1024 * 1024;

/// The records of one chunk (`body`: the chunk record after its opcode and length), checked
/// before any is taken: its uncompressed size and every record length at most
/// [`MAX_CHUNK_BYTES`], the whole chunk decompressed and its CRC compared (when the writer
/// stored one) before the first record is yielded. A damaged chunk is an error, never an
/// allocation of a wild length (mcap's `ChunkReader` sets no length limit and checks the CRC
/// only after the records: fuzzing finding 5, docs/RELIABILITY.md).
fn chunk_records(body: &[u8]) -> Result<Vec<Record<'static>>, String> {
    let options = LinearReaderOptions::default()
        .with_skip_start_magic(true)
        .with_skip_end_magic(true)
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(MAX_CHUNK_BYTES);
    let mut reader = LinearReader::new_with_options(options);
    let head = [
        &[mcap::records::op::CHUNK][..],
        &(body.len() as u64).to_le_bytes(),
    ]
    .concat();
    let mut src = head.as_slice().chain(body);
    let mut records = Vec::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| e.to_string())? {
            LinearReadEvent::ReadRequest(need) => {
                let n = src.read(reader.insert(need)).map_err(|e| e.to_string())?;
                reader.notify_read(n);
            }
            LinearReadEvent::Record { data, opcode } => {
                let r = mcap::parse_record(opcode, data).map_err(|e| e.to_string())?;
                records.push(r.into_owned());
            }
        }
    }
    Ok(records)
}

/// Calls `visit` with every message of every complete chunk of the recording at `path`, in
/// file order. A cut or damaged file gives what precedes the damage with `truncated = true`;
/// an empty file or one that is not MCAP gives an error naming the file; an error of `visit`
/// stops the visit and is returned.
pub fn visit_recording(
    path: impl AsRef<Path>,
    mut visit: impl FnMut(RawMessage<'_>) -> Result<(), RecorderError>,
) -> Result<Outline, RecorderError> {
    let path = path.as_ref();
    let (mut file, file_bytes, magic_bytes) = open_mcap(path)?;
    let mut state = State::new(path, magic_bytes as u64, &mut visit);
    if magic_bytes < mcap::MAGIC.len() {
        return Ok(state.finish(true, file_bytes));
    }
    let truncated = state.read_records(&mut file, file_bytes)?;
    Ok(state.finish(truncated, file_bytes))
}

/// An I/O error on the recording at `path`.
fn open_err(path: &Path) -> impl Fn(std::io::Error) -> RecorderError + '_ {
    move |source| RecorderError::Open {
        path: path.to_path_buf(),
        source,
    }
}

/// Opens the recording at `path` and reads its magic: the file just after it, the file's size
/// in bytes and how many bytes of the magic it has (fewer than the whole magic when it was cut
/// inside it). An error when it cannot be read, is empty or does not start as MCAP does.
fn open_mcap(path: &Path) -> Result<(File, u64, usize), RecorderError> {
    let mut file = File::open(path).map_err(open_err(path))?;
    let file_bytes = file.metadata().map_err(open_err(path))?.len();
    let mut magic = Vec::with_capacity(mcap::MAGIC.len());
    (&mut file)
        .take(mcap::MAGIC.len() as u64)
        .read_to_end(&mut magic)
        .map_err(open_err(path))?;
    check_magic(path, &magic)?;
    Ok((file, file_bytes, magic.len()))
}

/// Whether `magic`, the first bytes of the file at `path` (at most as many as the MCAP magic
/// has), can begin a recording: an error for an empty file and for one that is not MCAP.
fn check_magic(path: &Path, magic: &[u8]) -> Result<(), RecorderError> {
    if magic.is_empty() {
        return Err(RecorderError::Empty {
            path: path.to_path_buf(),
        });
    }
    if !mcap::MAGIC.starts_with(magic) {
        return Err(RecorderError::NotMcap {
            path: path.to_path_buf(),
        });
    }
    Ok(())
}

/// Reader options for the records after the magic of a file of `file_bytes` bytes: chunks
/// taken whole, and no record longer than the file (a wild length is damage, not an
/// allocation).
fn file_options(file_bytes: u64) -> LinearReaderOptions {
    LinearReaderOptions::default()
        .with_skip_start_magic(true)
        .with_emit_chunks(true)
        .with_record_length_limit(usize::try_from(file_bytes).unwrap_or(usize::MAX).max(64))
}

/// Bytes a record with a body of `body_bytes` takes in the file: opcode (1 byte), length
/// (8 bytes), body.
fn record_bytes(body_bytes: usize) -> u64 {
    9 + body_bytes as u64
}

/// Reads the recording at `path` into memory: every message of every complete chunk, as
/// JSON values ([`to_json`]). A cut or damaged file gives what precedes the damage with
/// `truncated = true`; an empty file or one that is not MCAP gives an error naming the file.
pub fn read_recording(path: impl AsRef<Path>) -> Result<Recording, RecorderError> {
    let mut messages = Vec::new();
    let outline = visit_recording(path, |m| {
        messages.push(Message {
            topic: m.channel.topic.clone(),
            log_time_ns: m.log_time_ns,
            data: to_json(&m)?,
        });
        Ok(())
    })?;
    Ok(Recording {
        channels: outline.channels,
        messages,
        truncated: outline.truncated,
        metadata: outline.metadata,
        cuts: outline.cut.into_iter().collect(),
    })
}

/// Reads the files of one recording (its split files, in order) as one: channels by topic
/// (the first file's description, the counts summed), messages concatenated, metadata
/// merged (a later file wins), truncated when any file is.
pub fn read_recordings(paths: &[PathBuf]) -> Result<Recording, RecorderError> {
    let mut all = Recording::default();
    for p in paths {
        let r = read_recording(p)?;
        for c in r.channels {
            match all.channels.iter_mut().find(|a| a.topic == c.topic) {
                Some(a) => a.message_count += c.message_count,
                None => all.channels.push(c),
            }
        }
        all.messages.extend(r.messages);
        all.metadata.extend(r.metadata);
        all.truncated |= r.truncated;
        all.cuts.extend(r.cuts);
    }
    Ok(all)
}
