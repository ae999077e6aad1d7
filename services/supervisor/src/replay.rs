//! A recording (MCAP from polyknee-recorder) back into one [`Row`] per control period, joined by
//! tick exactly as the live recorder of `polyknee run` joins them.

use std::path::{Path, PathBuf};

use polyknee_common::msg::{
    ControllerStatus, EncoderSample, MotorState, PlantState, ReferenceSample,
};
use polyknee_common::profile::Profile;
use polyknee_common::topics;
use serde::de::DeserializeOwned;

use crate::record::Row;
use crate::run::Recorder;

/// Name of the recording inside a run directory.
pub const MCAP_NAME: &str = "run.mcap";
/// Name of the resolved profile inside a run directory.
pub const PROFILE_NAME: &str = "profile.resolved.toml";

/// A recording turned back into rows.
#[derive(Debug, Clone)]
pub struct Replay {
    /// The MCAP file read.
    pub mcap: PathBuf,
    /// One row per control period.
    pub rows: Vec<Row>,
    /// The run's profile (from the run directory; the default profile with the recorded
    /// profile name and rate when the MCAP file stands alone).
    pub profile: Profile,
    /// The file was cut off (the recorder was killed): rows up to the last complete chunk.
    pub truncated: bool,
    /// Samples that did not decode (a recording of another message version), skipped.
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
    Read(#[from] polyknee_recorder::RecorderError),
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

/// The MCAP file and profile of `input`: a run directory (with `run.mcap`) or an MCAP file.
pub fn locate(input: &Path) -> Result<(PathBuf, Option<PathBuf>), NotARecording> {
    let (mcap, dir) = if input.is_dir() {
        (input.join(MCAP_NAME), input.to_path_buf())
    } else {
        let dir = input.parent().map_or_else(PathBuf::new, Path::to_path_buf);
        (input.to_path_buf(), dir)
    };
    if !mcap.is_file() {
        return Err(NotARecording { mcap });
    }
    let profile = dir.join(PROFILE_NAME);
    Ok((mcap, profile.is_file().then_some(profile)))
}

fn decode<T: DeserializeOwned>(v: &serde_json::Value, bad: &mut usize) -> Option<T> {
    match serde_json::from_value(v.clone()) {
        Ok(t) => Some(t),
        Err(_) => {
            *bad += 1;
            None
        }
    }
}

/// Reads the recording at `input` (run directory or MCAP file) into rows.
pub fn load(input: &Path) -> Result<Replay, LoadError> {
    let (mcap, profile_path) = locate(input)?;
    let rec = polyknee_recorder::reader::read_recording(&mcap)?;
    let mut profile = match &profile_path {
        Some(p) => Profile::load(Some(p), &[])?,
        None => Profile::default(),
    };
    if profile_path.is_none() {
        if let Some(name) = rec.metadata.get("profile") {
            profile.name = name.clone();
        }
        if let Some(rate) = rec.metadata.get("rate_hz").and_then(|r| r.parse().ok()) {
            profile.run.rate_hz = rate;
        }
    }
    if rec.channel(topics::ENCODER.name).is_none() {
        return Err(LoadError::NoEncoder { mcap });
    }
    let mut join = Recorder::new(profile.run.period_s());
    let mut bad = 0usize;
    let mut last_tick = 0u64;
    for m in &rec.messages {
        let d = &m.data;
        match m.topic.as_str() {
            t if t == topics::ENCODER.name => {
                if let Some(s) = decode::<EncoderSample>(d, &mut bad) {
                    last_tick = last_tick.max(s.header.tick);
                    join.enc.insert(s.header.tick, s);
                }
            }
            t if t == topics::REFERENCE.name => {
                if let Some(s) = decode::<ReferenceSample>(d, &mut bad) {
                    join.reference.insert(s.header.tick, s);
                }
            }
            t if t == topics::CONTROLLER_STATUS.name => {
                if let Some(s) = decode::<ControllerStatus>(d, &mut bad) {
                    join.status.insert(s.header.tick, s);
                }
            }
            t if t == topics::MOTOR_STATE.name => {
                if let Some(s) = decode::<MotorState>(d, &mut bad) {
                    join.motor.insert(s.header.tick, s);
                }
            }
            t if t == topics::PLANT_STATE.name => {
                if let Some(s) = decode::<PlantState>(d, &mut bad) {
                    join.plant.insert(s.header.tick, s);
                }
            }
            _ => {}
        }
    }
    join.finalize(last_tick);
    Ok(Replay {
        mcap,
        rows: std::mem::take(&mut join.rows),
        profile,
        truncated: rec.truncated,
        undecodable: bad,
    })
}
