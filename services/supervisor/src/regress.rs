//! `polyknee replay SERVICE RUN_DIR`: replay regression. One service's core is fed the inputs
//! recorded in a run directory's MCAP, tick by tick, through the entry points its shell uses
//! (and with the same fault injector), and every output is compared with the recorded one
//! field by field — `f64` bit for bit, the header's wall-clock `stamp_ns` left out, its `tick`
//! and `seq` compared. A recording made by the same build replays with no difference; a
//! changed core, or a changed profile value (`--set controller.smc.lambda_per_s=31`), shows up
//! at the tick it starts at.
//!
//! - [`tape::RecordedRun`]: the recording and the run's resolved profile, channels decoded
//!   after a check of their message version (`type_name` channel metadata).
//! - `services`: the five replay loops (controller, planner, motor, model-level encoder,
//!   plant-sim).
//! - [`compare::Comparer`]: tick-by-tick, field-by-field comparison.
//!
//! Replay reproduces lockstep recordings: in real time the shells' timing (deadline holds, the
//! motor's measured period) decides outputs that the recording does not determine.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use serde::Serialize;

pub mod compare;
pub mod decode;
mod services;
pub mod tape;

pub use compare::{Difference, FieldDiff};
pub use tape::RecordedRun;

/// A service whose core a replay runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Service {
    /// Encoder + reference (+ the motor's state of the tick before) → motor command + status.
    Controller,
    /// Tick → reference.
    Planner,
    /// Motor command (+ knee angle, armed) → motor state (model-level motor).
    Motor,
    /// Plant state → encoder sample (model-level encoder).
    Encoder,
    /// Motor state k → plant state k+1 (the EHA and leg; model-level motor, no simulated drive).
    PlantSim,
}

impl Service {
    /// All of them, in chain order.
    pub const ALL: [Service; 5] = [
        Service::Encoder,
        Service::Planner,
        Service::Controller,
        Service::Motor,
        Service::PlantSim,
    ];

    /// The service's name (`controller` …).
    pub fn name(self) -> &'static str {
        match self {
            Service::Controller => "controller",
            Service::Planner => "planner",
            Service::Motor => "motor",
            Service::Encoder => "encoder",
            Service::PlantSim => "plant-sim",
        }
    }
}

impl std::fmt::Display for Service {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Service {
    type Err = ReplayError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Service::ALL
            .into_iter()
            .find(|v| v.name() == s)
            .ok_or_else(|| ReplayError::UnknownService(s.into()))
    }
}

/// Why a replay could not run (the command's exit status 2).
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Not one of the four services.
    #[error("unknown service `{0}`: replay one of controller, planner, motor, encoder, plant-sim")]
    UnknownService(String),
    /// The path is neither a run directory nor an MCAP file.
    #[error(transparent)]
    NotARecording(#[from] crate::replay::NotARecording),
    /// The MCAP file cannot be read.
    #[error(transparent)]
    Read(#[from] polyknee_recorder::RecorderError),
    /// No resolved profile beside the recording.
    #[error("{}: no {} beside the recording: replay needs the run's resolved profile (a run directory written by `polyknee run`)", dir.display(), crate::replay::PROFILE_NAME)]
    NoProfile {
        /// The directory searched.
        dir: PathBuf,
    },
    /// The resolved profile or a `--set` override is invalid.
    #[error("{0}")]
    Profile(String),
    /// A channel the replay needs is not in the recording.
    #[error("{}: no channel `{topic}`: not a recording of a polyknee run, or cut off before it began", mcap.display())]
    MissingChannel {
        /// The recording.
        mcap: PathBuf,
        /// The topic.
        topic: String,
    },
    /// A channel carries another version of its message than this build.
    #[error("{}: `{topic}` was recorded as {recorded}, this build has {current}: a recording of an older message version; replay it with the build that made it, or record the run again with this one", mcap.display())]
    OldVersion {
        /// The recording.
        mcap: PathBuf,
        /// The topic.
        topic: String,
        /// The recorded type (or schema) name.
        recorded: String,
        /// This build's type name.
        current: String,
    },
    /// A message does not decode as this build's message.
    #[error("{}: message {index} on `{topic}` does not decode as {type_name}: {detail}; {hint}", mcap.display())]
    Undecodable {
        /// The recording.
        mcap: PathBuf,
        /// The topic.
        topic: String,
        /// Index of the message on its topic.
        index: usize,
        /// This build's type name.
        type_name: String,
        /// serde's message.
        detail: String,
        /// What to do.
        hint: &'static str,
    },
    /// A message's tick is past any a run reaches (its time in ns would not fit a `u64`).
    #[error("{}: message {index} on `{topic}` has tick {tick}, past the last tick a run can reach ({max_tick} at the run's period): the recording is damaged; record the run again", mcap.display())]
    ImplausibleTick {
        /// The recording.
        mcap: PathBuf,
        /// The topic.
        topic: String,
        /// Index of the message on its topic.
        index: usize,
        /// Its tick.
        tick: u64,
        /// The last tick whose time fits a `u64` of ns.
        max_tick: u64,
    },
    /// A real-time recording.
    #[error("{}: a {mode} recording: replay reproduces lockstep recordings only (in real time the services' timing decides holds and periods the recording does not determine); record with `polyknee run --lockstep`", mcap.display())]
    NotLockstep {
        /// The recording.
        mcap: PathBuf,
        /// Its mode (`real-time`, or empty when unknown).
        mode: String,
    },
    /// The run used a hardware or wire-level backend for the service.
    #[error(
        "the run's {service} backend is `{backend}`: replay runs the model-level {service} only (services.{service} = \"sim\")"
    )]
    Backend {
        /// The service.
        service: Service,
        /// The backend the run used.
        backend: String,
    },
    /// The recording has no tick of the service's inputs.
    #[error("{}: no tick to replay for the {service}: the run stopped before its first tick (see its events.log and the services' logs)", mcap.display())]
    Empty {
        /// The recording.
        mcap: PathBuf,
        /// The service.
        service: Service,
    },
    /// The core cannot be built from the profile.
    #[error("cannot build the {service} core from the run's profile: {detail}")]
    Core {
        /// The service.
        service: Service,
        /// Why.
        detail: String,
    },
}

/// The result of one replay.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Report {
    /// The service replayed.
    pub service: Service,
    /// Ticks compared.
    pub ticks: u64,
    /// Ticks at which some output differed.
    pub differing: u64,
    /// The first of them.
    pub first_differing_tick: Option<u64>,
    /// What differed there (per output topic, the differing fields).
    #[serde(skip)]
    pub first: Vec<Difference>,
}

/// Replays `service` over `run` (no I/O).
pub fn replay(service: Service, run: &RecordedRun) -> Result<Report, ReplayError> {
    if run.mode != "lockstep" {
        return Err(ReplayError::NotLockstep {
            mcap: run.mcap.clone(),
            mode: run.mode.clone(),
        });
    }
    let mut cmp = compare::Comparer::default();
    match service {
        Service::Controller => services::controller(run, &mut cmp)?,
        Service::Planner => services::planner(run, &mut cmp)?,
        Service::Motor => services::motor(run, &mut cmp)?,
        Service::Encoder => services::encoder(run, &mut cmp)?,
        Service::PlantSim => services::plant_sim(run, &mut cmp)?,
    }
    if cmp.ticks() == 0 {
        return Err(ReplayError::Empty {
            mcap: run.mcap.clone(),
            service,
        });
    }
    let first = cmp.first().map(<[Difference]>::to_vec).unwrap_or_default();
    Ok(Report {
        service,
        ticks: cmp.ticks(),
        differing: cmp.differing(),
        first_differing_tick: first.first().map(|d| d.tick),
        first,
    })
}

/// Reads the run at `input` with `sets` applied to its profile and replays `service`.
pub fn replay_dir(service: Service, input: &Path, sets: &[String]) -> Result<Report, ReplayError> {
    replay(service, &RecordedRun::load(input, sets)?)
}

/// Arguments of `polyknee replay`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The service whose core to replay.
    #[arg(value_enum)]
    pub service: Service,
    /// A run directory (`runs/<timestamp>-…/` with run.mcap and profile.resolved.toml).
    pub run_dir: PathBuf,
    /// Override a value of the run's profile, e.g. `--set controller.smc.lambda_per_s=31`
    /// (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Print `{"service", "ticks", "differing", "first_differing_tick"}` as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Fields of the first difference printed, at most.
const MAX_FIELDS: usize = 12;

/// The human-readable report.
pub fn report_text(r: &Report, run: &Path, period_s: f64) -> String {
    let mut s = format!(
        "replay {} of {}\n  ticks compared    {}\n  ticks differing   {}\n",
        r.service,
        run.display(),
        r.ticks,
        r.differing
    );
    if let Some(tick) = r.first_differing_tick {
        s += &format!(
            "  first differing   tick {tick} (t = {:.3} s)\n",
            tick as f64 * period_s
        );
        for d in &r.first {
            s += &format!("    {}:\n", d.topic);
            for f in d.fields.iter().take(MAX_FIELDS) {
                s += &format!(
                    "      {:<16} recorded {:<24} replayed {}\n",
                    f.field, f.recorded, f.replayed
                );
            }
            if d.fields.len() > MAX_FIELDS {
                s += &format!("      … {} more fields\n", d.fields.len() - MAX_FIELDS);
            }
        }
    }
    s
}

/// `polyknee replay`: prints the report; exit 0 when nothing differs, 1 when something does,
/// 2 on bad input.
pub fn replay_main(args: &ReplayArgs) -> ExitCode {
    let run = match RecordedRun::load(&args.run_dir, &args.set) {
        Ok(run) => run,
        Err(e) => return bad_input(&e),
    };
    if run.truncated {
        for cut in run.cuts() {
            eprintln!("polyknee: {cut}: replaying up to there");
        }
    }
    // the cores' own warnings (a rejected command, a frozen encoder) were the run's log; the
    // replay reports differences only
    let quiet = tracing::subscriber::NoSubscriber::default();
    let report = match tracing::subscriber::with_default(quiet, || replay(args.service, &run)) {
        Ok(r) => r,
        Err(e) => return bad_input(&e),
    };
    if args.json {
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
    } else {
        print!(
            "{}",
            report_text(&report, &args.run_dir, run.profile.run.period_s())
        );
    }
    if report.differing == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

fn bad_input(e: &ReplayError) -> ExitCode {
    eprintln!("polyknee: {e}");
    ExitCode::from(2)
}
