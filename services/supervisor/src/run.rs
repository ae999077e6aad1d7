//! `polyknee run`: start the graph in order, record every tick, stop cleanly, report.
//!
//! The decisions (ordered start, arming, restarts, lockstep flow control, the stop sequence)
//! are [`crate::supervise::SupervisorCore`]'s; [`shell`] spawns the processes, reads the clock
//! and moves the samples. The joined rows go to the streaming summary and the `--csv` file as
//! they come ([`sink`]); they are kept in memory only when [`RunOptions::keep_rows`] asks, so a
//! run until stopped (`run.duration_s = "forever"`) runs in constant memory.

mod operator;
mod shell;
mod sink;

use std::path::{Path, PathBuf};
use std::time::Duration;

use polyknee_common::msg::ServiceId;
use polyknee_common::profile::Profile;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc::{self, Domain};

use crate::graph::{self, ServiceProcess, SpawnError};
use crate::record::{Row, Summary};
use crate::supervise::{Config, Failure, SupervisorCore};

/// What `polyknee run` was asked to do.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Validated profile (with `--duration`, `--lockstep` and `--set` applied).
    pub profile: Profile,
    /// Where the services' logs and the resolved profile go.
    pub work_dir: PathBuf,
    /// Print a progress line to stderr (only drawn when stderr is a terminal).
    pub progress: bool,
    /// Record the run with polyknee-recorder into this MCAP file (`None`: no recorder).
    pub record: Option<PathBuf>,
    /// Write the rows to this CSV file as they are joined (`--csv`).
    pub csv: Option<PathBuf>,
    /// Keep every row in [`RunOutcome::rows`] (tests, the sweep's cross-check); memory then
    /// grows with the run's length. `polyknee run` does not.
    pub keep_rows: bool,
}

/// What became of the `--csv` file of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvReport {
    /// The file.
    pub path: PathBuf,
    /// Rows written.
    pub rows: usize,
    /// The first write error (no rows were written after it).
    pub error: Option<String>,
}

/// What a finished run produced.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// One row per control period, if [`RunOptions::keep_rows`] (else empty).
    pub rows: Vec<Row>,
    /// The `--csv` file, if one was asked for.
    pub csv: Option<CsvReport>,
    /// The summary.
    pub summary: Summary,
    /// Supervisor event log (start, ready, stop, forced stops).
    pub events: Vec<String>,
}

/// Why `polyknee run` failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A port, node or the domain of the supervisor.
    #[error(transparent)]
    Ipc(#[from] ipc::IpcError),
    /// Another graph runs in the domain.
    #[error(
        "domain `{domain}` is in use by running processes ({alive}); stop them, or run in another domain with --domain NAME or {}",
        ipc::DOMAIN_ENV
    )]
    DomainInUse {
        /// The domain's prefix.
        domain: String,
        /// The live nodes, comma-separated.
        alive: String,
    },
    /// The work directory cannot be created.
    #[error(
        "cannot create `{}`: {source}; pass a writable --work-dir (or, for a recorded run, set recorder.dir / --runs-dir to a writable place)",
        path.display()
    )]
    WorkDir {
        /// The directory.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The `--csv` file cannot be created.
    #[error("cannot write `{}`: {source}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The resolved profile cannot be written (nothing was started: the services read it).
    #[error(
        "cannot write `{}`: {source}; nothing was started (the services read this copy): free space on its file system or pass a writable --work-dir",
        path.display()
    )]
    WriteProfile {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A service process did not start.
    #[error(transparent)]
    Spawn(#[from] SpawnError),
    /// The supervisor's core ended the run in an error; `context` points at the work directory
    /// or at the end of the failed service's log (empty when there is nothing to show).
    #[error("{failure}{context}")]
    Failed {
        /// Why the core failed the run.
        failure: Failure,
        /// Where to look.
        context: String,
    },
}

/// Runs the graph of `opts.profile`; returns the summary (and the rows, if kept). Nothing is
/// left running and the domain's shared memory is removed, also on error, on Ctrl-C, SIGTERM
/// and `polyknee stop`.
pub fn run(opts: &RunOptions) -> Result<RunOutcome, RunError> {
    let profile = &opts.profile;
    polyknee_runtime::signals::install();
    ipc::init_iceoryx_logging();
    let domain = Domain::from_env_or(&profile.run.domain)?;
    let cleaned = domain.cleanup_dead_nodes();
    let mut events = Vec::new();
    if !cleaned.is_empty() {
        events.push(format!(
            "cleaned stale resources of dead nodes: {}",
            cleaned.join(", ")
        ));
    }
    if let Some(alive) = alive_nodes(&domain) {
        return Err(RunError::DomainInUse {
            domain: domain.prefix.clone(),
            alive,
        });
    }
    std::fs::create_dir_all(&opts.work_dir).map_err(|source| RunError::WorkDir {
        path: opts.work_dir.clone(),
        source,
    })?;
    let resolved = opts.work_dir.join("profile.resolved.toml");
    profile
        .write(&resolved)
        .map_err(|source| RunError::WriteProfile {
            path: resolved.clone(),
            source,
        })?;

    // the recording's directory keeps the profile too (replay and identify read it there),
    // also when the services' work directory is another one (`--work-dir`)
    if let Some(dir) = opts.record.as_deref().and_then(Path::parent)
        && dir != opts.work_dir.as_path()
    {
        let beside = dir.join("profile.resolved.toml");
        profile
            .write(&beside)
            .map_err(|source| RunError::WriteProfile {
                path: beside.clone(),
                source,
            })?;
    }
    let mut procs: Vec<ServiceProcess> = Vec::new();
    let result = run_inner(opts, &domain, &resolved, &mut procs, &mut events);
    // stop everything, whatever happened
    let grace = if result.is_ok() {
        Duration::from_secs(3)
    } else {
        Duration::ZERO
    };
    let notes = graph::stop_all(&mut procs, grace);
    events.extend(notes);
    let cleaned = domain.cleanup_dead_nodes();
    if !cleaned.is_empty() {
        events.push(format!("cleaned after stop: {}", cleaned.join(", ")));
    }
    let outcome = result;
    // the supervisor's own ports are dropped inside run_inner; remove what is left
    let removed = domain.remove_files();
    if removed > 0 {
        events.push(format!(
            "removed {removed} shared-memory files of domain `{}`",
            domain.prefix
        ));
    }
    outcome.map(|(rows, summary, csv)| RunOutcome {
        rows,
        csv,
        summary,
        events,
    })
}

/// Names of the live nodes of `domain`, if any.
pub fn alive_nodes(domain: &Domain) -> Option<String> {
    let names: Vec<String> = domain.live_nodes().into_iter().map(|(_, n)| n).collect();
    if names.is_empty() {
        None
    } else {
        Some(names.join(", "))
    }
}

fn graph_of(opts: &RunOptions) -> Vec<ServiceId> {
    ServiceId::ALL
        .into_iter()
        .chain(ServiceId::OPTIONAL)
        .filter(|s| *s != ServiceId::PlantSim || opts.profile.services.plant_sim)
        .filter(|s| *s != ServiceId::Recorder || opts.record.is_some())
        .filter(|s| *s != ServiceId::Bridge || opts.profile.bridge.enabled())
        .collect()
}

/// Starts `id`: the recorder gets its output file (a restarted one a file of its own, so the
/// first recording is kept), a restarted plant-sim the leg's last rod length.
fn spawn(
    id: ServiceId,
    opts: &RunOptions,
    resolved: &std::path::Path,
    domain: &Domain,
    restart: usize,
    env: &[(&str, String)],
) -> Result<ServiceProcess, SpawnError> {
    let mut args = Vec::new();
    if let (ServiceId::Recorder, Some(path)) = (id, &opts.record) {
        let out = if restart == 0 {
            path.clone()
        } else {
            path.with_extension(format!("restart{restart}.mcap"))
        };
        args = vec!["--out".to_string(), out.display().to_string()];
    }
    if id == ServiceId::Planner
        && opts.profile.services.planner == polyknee_common::profile::PlannerBackend::Zenoh
    {
        // a planner on another host: the bridge binary's planner role (Zenoh stays there)
        args = vec!["--role".into(), "planner".into()];
        let (bin, dir) = ("polyknee-bridge", &opts.work_dir);
        return graph::spawn_binary(id, bin, resolved, &domain.prefix, dir, &args, env);
    }
    graph::spawn_with(id, resolved, &domain.prefix, &opts.work_dir, &args, env)
}

/// Supervises the graph until the stop sequence is over: the shell does what the core says.
fn run_inner(
    opts: &RunOptions,
    domain: &Domain,
    resolved: &std::path::Path,
    procs: &mut Vec<ServiceProcess>,
    events: &mut Vec<String>,
) -> Result<(Vec<Row>, Summary, Option<CsvReport>), RunError> {
    let mut shell = shell::Shell::open(opts, domain, resolved)?;
    let cfg = Config::new(&opts.profile, graph_of(opts), &domain.prefix);
    let mut core = SupervisorCore::new(cfg);
    // systemd (Type=notify): READY=1, WATCHDOG=1 while healthy, STOPPING=1 (crate::notify)
    let mut notify = crate::notify::Notifier::from_env();
    core.start(now_ns());
    let supervised = (|| {
        while !shell.act(&mut core, procs, events)? {
            notify.update(&core, now_ns());
            shell.pass(&mut core, procs)?;
        }
        Ok::<(), RunError>(())
    })();
    notify.stopping();
    supervised?;
    Ok(shell.summary(&mut core, events))
}
