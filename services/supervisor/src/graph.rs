//! The service processes of one run: spawn in order, watch, stop (no orphans).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use polyknee_common::msg::ServiceId;
use polyknee_runtime::ipc::DOMAIN_ENV;
use polyknee_runtime::signals::{self, Signal};

/// One running service process.
pub struct ServiceProcess {
    /// Which service.
    pub id: ServiceId,
    /// The child process.
    pub child: Child,
    /// Where its log goes.
    pub log: PathBuf,
}

/// Why a service process could not be started.
#[derive(Debug, thiserror::Error)]
pub enum SpawnError {
    /// The service's executable is in none of the places searched.
    #[error(
        "cannot find `{name}`; build every service with `cargo build --workspace --bins` (the supervisor looks in POLYKNEE_BIN_DIR, next to its own executable and one level up)"
    )]
    NotFound {
        /// The executable's name (`polyknee-<service>`).
        name: String,
    },
    /// The service's log file cannot be created.
    #[error("cannot create log `{}`: {source}", path.display())]
    Log {
        /// The log file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The executable was found but did not start.
    #[error("cannot start `{}`: {source}", exe.display())]
    Start {
        /// The executable.
        exe: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Finds `polyknee-<name>` next to the running `polyknee` executable (or in `POLYKNEE_BIN_DIR`).
pub fn service_binary(id: ServiceId) -> Result<PathBuf, SpawnError> {
    let name = format!("polyknee-{}", id.name());
    find_binary(&name).ok_or(SpawnError::NotFound { name })
}

/// The one search for polyknee's executables (`POLYKNEE_BIN_DIR`, next to the running
/// executable, one level up), in `polyknee-common` so the bench tools use it too.
pub use polyknee_runtime::service::find_binary;

/// Starts service `id` on `profile` in `domain`; its stderr goes to `<log_dir>/<name>.log`.
pub fn spawn(
    id: ServiceId,
    profile: &Path,
    domain: &str,
    log_dir: &Path,
) -> Result<ServiceProcess, SpawnError> {
    spawn_with(id, profile, domain, log_dir, &[], &[])
}

/// [`spawn`] with extra arguments and environment variables.
pub fn spawn_with(
    id: ServiceId,
    profile: &Path,
    domain: &str,
    log_dir: &Path,
    args: &[String],
    env: &[(&str, String)],
) -> Result<ServiceProcess, SpawnError> {
    let name = format!("polyknee-{}", id.name());
    spawn_binary(id, &name, profile, domain, log_dir, args, env)
}

/// [`spawn_with`] running the executable `binary` in service `id`'s slot (its log and pid
/// file are `id`'s): the planner slot of `[services] planner = "zenoh"` is
/// `polyknee-bridge --role planner`.
pub fn spawn_binary(
    id: ServiceId,
    binary: &str,
    profile: &Path,
    domain: &str,
    log_dir: &Path,
    args: &[String],
    env: &[(&str, String)],
) -> Result<ServiceProcess, SpawnError> {
    let exe = find_binary(binary).ok_or_else(|| SpawnError::NotFound {
        name: binary.to_string(),
    })?;
    let log = log_dir.join(format!("{}.log", id.name()));
    // appended: a restarted service's log follows its predecessor's
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log)
        .map_err(|source| SpawnError::Log {
            path: log.clone(),
            source,
        })?;
    let child = Command::new(&exe)
        .arg("--profile")
        .arg(profile)
        .args(args)
        .envs(env.iter().map(|(k, v)| (*k, v.as_str())))
        .env(DOMAIN_ENV, domain)
        // the service stops (SIGTERM, its normal stop) if this process dies
        .env(
            polyknee_runtime::signals::SUPERVISOR_PID_ENV,
            std::process::id().to_string(),
        )
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::from(file))
        .spawn()
        .map_err(|source| SpawnError::Start {
            exe: exe.clone(),
            source,
        })?;
    // the pid, for tools and fault-injection tests (kill -9 a service of a running graph)
    let _ = std::fs::write(
        log_dir.join(format!("{}.pid", id.name())),
        child.id().to_string(),
    );
    Ok(ServiceProcess { id, child, log })
}

impl ServiceProcess {
    /// `Some(description)` if the process has exited.
    pub fn exited(&mut self) -> Option<String> {
        self.exit_status().map(|(d, _)| d)
    }

    /// `Some((description, success))` if the process has exited.
    pub fn exit_status(&mut self) -> Option<(String, bool)> {
        match self.child.try_wait() {
            Ok(Some(status)) => Some((status.to_string(), status.success())),
            Ok(None) => None,
            Err(e) => Some((format!("unknown ({e})"), false)),
        }
    }

    /// The last lines of its log (for error messages).
    pub fn log_tail(&self, lines: usize) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let all: Vec<&str> = text.lines().collect();
        all[all.len().saturating_sub(lines)..].join("\n")
    }

    /// SIGTERM: the service stops as on Ctrl-C (a hold first).
    pub fn terminate(&self) {
        self.signal(Signal::Term);
    }

    /// SIGKILL, then reap the process.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    fn signal(&self, sig: Signal) {
        // our own child's pid; an error only says it already exited
        let _ = signals::send(self.child.id(), sig);
    }
}

/// Stops every process: waits up to `grace` for them to leave on their own (after STOP),
/// then SIGTERM, then SIGKILL. Returns a line per process that needed force.
pub fn stop_all(procs: &mut [ServiceProcess], grace: Duration) -> Vec<String> {
    let mut notes = Vec::new();
    // woken by each exit (pidfds), never by a clock
    let wait_all = |procs: &mut [ServiceProcess], d: Duration| {
        let end = Instant::now() + d;
        loop {
            let running: Vec<u32> = procs
                .iter_mut()
                .filter_map(|p| p.exited().is_none().then(|| p.child.id()))
                .collect();
            let now = Instant::now();
            if running.is_empty() {
                return true;
            }
            if now >= end {
                return false;
            }
            if let Err(e) = polyknee_runtime::process::wait_any_exit(&running, end - now) {
                tracing::warn!("{e}");
                return false;
            }
        }
    };
    if wait_all(procs, grace) {
        return notes;
    }
    for p in procs.iter_mut() {
        if p.exited().is_none() {
            notes.push(format!(
                "{}: did not stop in {grace:?}, sent SIGTERM",
                p.id.name()
            ));
            p.terminate();
        }
    }
    if wait_all(procs, Duration::from_secs(2)) {
        return notes;
    }
    for p in procs.iter_mut() {
        if p.exited().is_none() {
            notes.push(format!("{}: killed", p.id.name()));
            p.kill();
        }
    }
    notes
}
