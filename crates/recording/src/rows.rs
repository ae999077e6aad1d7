//! A recording (MCAP files from polyknee-recorder, CDR or the JSON of older recordings) back
//! into one [`Row`] per control period, joined by tick exactly as the live recorder of
//! `polyknee run` joins them.
//!
//! A run directory's recording may be several files (`run.mcap`, `run-0001.mcap` …, and a
//! restarted recorder's `run.restart1.mcap` …): they are read in recording order
//! ([`crate::parts_of`]) and their rows concatenated. The files are streamed:
//! samples are decoded one at a time and joined into rows as they come, so memory holds the
//! rows, not the messages.

use std::path::{Path, PathBuf};

use crate::schema::Recorded;
use crate::{Cut, RawMessage, RecorderError, Recording};
use polyknee_common::msg::{
    ControllerStatus, EncoderSample, MotorState, PlantState, ReferenceSample,
};
use polyknee_common::profile::Profile;
use polyknee_common::topics;
use serde::de::DeserializeOwned;

use polyknee_runlog::Recorder;
use polyknee_runlog::Row;

/// Name of the (first file of the) recording inside a run directory.
pub const MCAP_NAME: &str = "run.mcap";
/// Name of the resolved profile inside a run directory.
pub const PROFILE_NAME: &str = "profile.resolved.toml";

/// Ticks the join waits behind the newest encoder tick before it makes their rows: the
/// recorder writes the samples of one tick within one drain of its topics, a few ticks apart.
const JOIN_MARGIN_TICKS: u64 = 1024;

/// Encoder ticks from here on are damage, not a run (2^52 periods are 142,000 years at
/// 1 kHz): beyond it the row times `tick × period` of consecutive ticks are no longer distinct
/// in `f64`. Such a sample is skipped and counted as undecodable.
const MAX_TICK: u64 = 1 << 52;

/// A recording turned back into rows.
#[derive(Debug, Clone)]
pub struct Replay {
    /// The (first) MCAP file read.
    pub mcap: PathBuf,
    /// Every file read, in order.
    pub files: Vec<PathBuf>,
    /// One row per control period.
    pub rows: Vec<Row>,
    /// The run's profile (from the run directory; the default profile with the recorded
    /// profile name and rate when the MCAP file stands alone).
    pub profile: Profile,
    /// A file was cut off (the recorder was killed, power lost, disk full): its rows up to its
    /// last complete chunk.
    pub truncated: bool,
    /// Where each cut file stops being readable, in file order.
    pub cuts: Vec<Cut>,
    /// Samples that did not decode (a recording of another message version), or encoder
    /// samples with a tick no run reaches (≥ 2^52: a damaged file), skipped.
    pub undecodable: usize,
}

/// A path that is neither a run directory with a recording nor an MCAP file.
#[derive(Debug, thiserror::Error)]
#[error(
    "`{}` is not a recording: give a run directory (runs/<timestamp>-…/ with {MCAP_NAME}) or an .mcap file written by `polyknee run`",
    mcap.display()
)]
pub struct NotARecording {
    /// The MCAP file looked for.
    pub mcap: PathBuf,
}

/// Why a recording cannot be read back into rows.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The path is neither a run directory nor an MCAP file.
    #[error(transparent)]
    NotARecording(#[from] NotARecording),
    /// The MCAP file cannot be read.
    #[error("cannot read recording: {0}")]
    Read(#[from] RecorderError),
    /// The run directory's resolved profile is invalid.
    #[error(transparent)]
    Profile(#[from] polyknee_common::profile::ProfileError),
    /// The recording has no encoder channel.
    #[error("`{}` has no channel {}: not a polyknee run recording", mcap.display(), topics::ENCODER.name)]
    NoEncoder {
        /// The recording.
        mcap: PathBuf,
    },
}

/// The files of the recording `input` (a run directory: its `run.mcap` and split files in
/// order; an MCAP file: that file) and the run's resolved profile, if there is one beside.
pub fn recording_files(input: &Path) -> Result<(Vec<PathBuf>, Option<PathBuf>), NotARecording> {
    let (files, dir) = if input.is_dir() {
        let first = input.join(MCAP_NAME);
        let files = crate::parts_of(&first);
        if files.is_empty() {
            return Err(NotARecording { mcap: first });
        }
        (files, input.to_path_buf())
    } else {
        if !input.is_file() {
            return Err(NotARecording {
                mcap: input.to_path_buf(),
            });
        }
        let dir = input.parent().map_or_else(PathBuf::new, Path::to_path_buf);
        (vec![input.to_path_buf()], dir)
    };
    let profile = dir.join(PROFILE_NAME);
    Ok((files, profile.is_file().then_some(profile)))
}

/// The first MCAP file and the profile of `input`: a run directory or an MCAP file.
pub fn locate(input: &Path) -> Result<(PathBuf, Option<PathBuf>), NotARecording> {
    let (files, profile) = recording_files(input)?;
    // recording_files never gives an empty list
    let first = files.into_iter().next().unwrap_or_default();
    Ok((first, profile))
}

/// Every file of the recording `input` in memory, as one ([`crate::read_recordings`]),
/// with the first file's path and the profile beside it.
pub fn read_all(input: &Path) -> Result<(Recording, PathBuf, Option<PathBuf>), LoadError> {
    let (files, profile) = recording_files(input)?;
    let rec = crate::read_recordings(&files)?;
    let first = files.into_iter().next().unwrap_or_default();
    Ok((rec, first, profile))
}

/// The join of the samples read so far.
struct Join {
    join: Option<Recorder>,
    profile: Profile,
    from_metadata: bool,
    last_tick: u64,
    /// Rows are made up to this tick.
    joined_to: u64,
    bad: usize,
    saw_encoder: bool,
}

fn take<T: Recorded + DeserializeOwned>(m: &RawMessage<'_>, bad: &mut usize) -> Option<T> {
    match crate::decode::<T>(m) {
        Ok(t) => Some(t),
        Err(_) => {
            *bad += 1;
            None
        }
    }
}

impl Join {
    /// Takes one message; makes the rows of the ticks well behind the newest.
    fn message(&mut self, m: &RawMessage<'_>) {
        let topic = m.channel.topic.as_str();
        if topic == topics::ENCODER.name {
            self.saw_encoder = true;
        }
        let join = self.join.get_or_insert_with(|| {
            if self.from_metadata {
                if let Some(name) = m.metadata.get("profile") {
                    self.profile.name = name.clone();
                }
                if let Some(rate) = m.metadata.get("rate_hz").and_then(|r| r.parse().ok()) {
                    self.profile.run.rate_hz = rate;
                }
            }
            Recorder::new(self.profile.run.period_s())
        });
        let bad = &mut self.bad;
        match topic {
            t if t == EncoderSample::TOPIC => {
                if let Some(s) = take::<EncoderSample>(m, bad) {
                    let tick = s.header.tick;
                    if tick >= MAX_TICK {
                        *bad += 1;
                        return;
                    }
                    join.enc.insert(tick, s);
                    if tick >= self.joined_to.saturating_add(2 * JOIN_MARGIN_TICKS) {
                        self.joined_to = tick - JOIN_MARGIN_TICKS;
                        join.finalize(self.joined_to);
                    }
                    self.last_tick = self.last_tick.max(tick);
                }
            }
            t if t == ReferenceSample::TOPIC => {
                if let Some(s) = take::<ReferenceSample>(m, bad) {
                    join.reference.insert(s.header.tick, s);
                }
            }
            t if t == ControllerStatus::TOPIC => {
                if let Some(s) = take::<ControllerStatus>(m, bad) {
                    join.status.insert(s.header.tick, s);
                }
            }
            t if t == MotorState::TOPIC => {
                if let Some(s) = take::<MotorState>(m, bad) {
                    join.motor.insert(s.header.tick, s);
                }
            }
            t if t == PlantState::TOPIC => {
                if let Some(s) = take::<PlantState>(m, bad) {
                    join.plant.insert(s.header.tick, s);
                }
            }
            _ => {}
        }
    }
}

/// Reads the recording at `input` (run directory or MCAP file) into rows.
pub fn load(input: &Path) -> Result<Replay, LoadError> {
    let (files, profile_path) = recording_files(input)?;
    let profile = match &profile_path {
        Some(p) => Profile::load(Some(p), &[])?,
        None => Profile::default(),
    };
    let mut j = Join {
        join: None,
        profile,
        from_metadata: profile_path.is_none(),
        last_tick: 0,
        joined_to: 0,
        bad: 0,
        saw_encoder: false,
    };
    let mut truncated = false;
    let mut cuts = Vec::new();
    let mut has_encoder_channel = false;
    for f in &files {
        let outline = crate::visit_recording(f, |m| {
            j.message(&m);
            Ok(())
        })?;
        truncated |= outline.truncated;
        cuts.extend(outline.cut);
        has_encoder_channel |= outline
            .channels
            .iter()
            .any(|c| c.topic == topics::ENCODER.name);
    }
    let mcap = files.first().cloned().unwrap_or_default();
    if !has_encoder_channel && !j.saw_encoder {
        return Err(LoadError::NoEncoder { mcap });
    }
    let rows = match j.join.as_mut() {
        Some(join) => {
            join.finalize(j.last_tick);
            std::mem::take(&mut join.rows)
        }
        None => Vec::new(),
    };
    Ok(Replay {
        mcap,
        files,
        rows,
        profile: j.profile,
        truncated,
        cuts,
        undecodable: j.bad,
    })
}
