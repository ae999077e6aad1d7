//! What every service shell shares: arguments, profile, domain, health and the start protocol.
//!
//! Start protocol: a service opens its ports, then publishes `READY` on `polyknee/health`
//! until the supervisor publishes `START` on `polyknee/run/control` (with history, so a
//! restarted service joins a running graph at once). While running it sends a heartbeat at
//! most every 100 ms; on `STOP` or SIGINT/SIGTERM it leaves its loop.

use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::prelude::*;

use crate::clock::now_ns;
use crate::ipc::{Domain, IpcError, Pub, Sub};
use polyknee_common::msg::{Header, Health, RunControl, ServiceId, run_command, service_state};
use polyknee_common::profile::{Profile, ProfileError};
use polyknee_common::topics;

/// Command-line arguments every service binary takes.
#[derive(Debug, Clone, clap::Args)]
pub struct ServiceArgs {
    /// Profile file (TOML); the built-in default profile when omitted.
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Override a profile value: `--set controller.kind=pid` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// Why a service could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// Bad profile.
    #[error(transparent)]
    Profile(#[from] ProfileError),
    /// IPC failure.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A model could not be built from the profile.
    #[error("{0}")]
    Model(String),
}

/// Counters every service reports in its heartbeat.
#[derive(Debug, Default, Clone, Copy)]
pub struct Counters {
    /// Input deadline misses.
    pub deadline_misses: u64,
    /// Samples published.
    pub published: u64,
    /// Rejected or faulty inputs.
    pub faults: u64,
    /// Timing of up to two subscribed topics (see [`polyknee_common::timing`]).
    pub inputs: [polyknee_common::timing::InputHealth; 2],
    /// The `service_state` of the last heartbeat's pass (the runner announces DONE at once).
    pub last_state: u32,
}

/// Profile, domain, node and the health/run-control ports of one service process.
pub struct ServiceContext {
    /// Validated profile.
    pub profile: Profile,
    /// iceoryx2 domain.
    pub domain: Domain,
    /// This process's node.
    pub node: Node<ipc::Service>,
    /// Which service this is.
    pub id: ServiceId,
    /// Counters for the heartbeat.
    pub counters: Counters,
    health: Pub<Health>,
    run: std::rc::Rc<Sub<RunControl>>,
    last_run: Option<RunControl>,
    last_health_ns: u64,
}

impl ServiceContext {
    /// Loads the profile, joins the domain and opens health and run control.
    pub fn open(id: ServiceId, args: &ServiceArgs) -> Result<Self, ServiceError> {
        crate::signals::install();
        match crate::signals::stop_with_supervisor() {
            Ok(crate::signals::SupervisorWatch::AlreadyGone) => {
                tracing::warn!(
                    "the supervisor that started {} is gone: stopping",
                    id.name()
                )
            }
            Ok(_) => {}
            Err(e) => tracing::warn!("{e}; this service will not stop with its supervisor"),
        }
        crate::ipc::init_iceoryx_logging();
        let profile = Profile::load(args.profile.as_deref(), &args.set)?;
        // real-time options first (affinity, SCHED_FIFO, mlockall): without the privilege a
        // warning, and the service runs on with the normal settings
        for w in crate::rt::apply(profile.rt.for_service(id), id.name()) {
            tracing::warn!("{w}");
        }
        let domain = Domain::from_env_or(&profile.run.domain)?;
        let node = domain.node(&format!("polyknee-{}", id.name()))?;
        let health = domain.publisher(&node, &topics::HEALTH)?;
        let run = std::rc::Rc::new(domain.subscriber(&node, &topics::RUN_CONTROL, 4)?);
        Ok(Self {
            profile,
            domain,
            node,
            id,
            counters: Counters::default(),
            health,
            run,
            last_run: None,
            last_health_ns: 0,
        })
    }

    /// Publishes a heartbeat now.
    pub fn send_health(&mut self, tick: u64, state: u32) {
        let h = Health {
            header: Header {
                tick,
                ..Header::default()
            },
            service: self.id as u32,
            state,
            pid: std::process::id(),
            reserved: 0,
            deadline_misses: self.counters.deadline_misses,
            published: self.counters.published,
            faults: self.counters.faults,
            inputs: self.counters.inputs,
        };
        if let Err(e) = self.health.publish(h) {
            tracing::warn!("{}: heartbeat not sent: {e}", self.id.name());
        }
        self.last_health_ns = now_ns();
    }

    /// Publishes a heartbeat if the last one is older than 100 ms.
    pub fn heartbeat(&mut self, tick: u64, state: u32) {
        self.heartbeat_every(tick, state, 100_000_000);
    }

    fn heartbeat_every(&mut self, tick: u64, state: u32, every_ns: u64) {
        if self.last_health_ns == 0 || now_ns().saturating_sub(self.last_health_ns) >= every_ns {
            self.send_health(tick, state);
        }
    }

    /// The newest run-control message (drains the queue).
    pub fn poll_run(&mut self) -> Option<RunControl> {
        match self.run.latest() {
            Ok(Some(r)) => self.last_run = Some(r),
            Ok(None) => {}
            Err(e) => tracing::warn!("{}: run control: {e}", self.id.name()),
        }
        self.last_run
    }

    /// True when the supervisor said STOP or a signal arrived.
    pub fn should_stop(&mut self) -> bool {
        crate::signals::stop_requested()
            || self
                .poll_run()
                .is_some_and(|r| r.command == run_command::STOP)
    }

    /// The run-control subscriber (to attach its listener to a WaitSet).
    pub fn run_control(&self) -> std::rc::Rc<Sub<RunControl>> {
        self.run.clone()
    }

    /// Announces READY until START arrives; `None` when asked to stop first. Logs, once a
    /// second, what it is waiting for.
    pub fn wait_for_start(&mut self) -> Result<Option<RunControl>, ServiceError> {
        self.wait_for_start_with(Duration::from_millis(10), || Ok(()))
    }

    /// As [`Self::wait_for_start`], calling `pump` at least every `every` while waiting (a
    /// device link that must be served, a drive that needs its hold cycles and heartbeat).
    pub fn wait_for_start_with(
        &mut self,
        every: Duration,
        mut pump: impl FnMut() -> Result<(), ServiceError>,
    ) -> Result<Option<RunControl>, ServiceError> {
        let t0 = now_ns();
        let mut last_note = t0;
        loop {
            self.heartbeat_every(0, service_state::READY, 50_000_000);
            if let Some(r) = self.poll_run() {
                match r.command {
                    run_command::START => return Ok(Some(r)),
                    run_command::STOP => return Ok(None),
                    _ => {}
                }
            }
            if now_ns() - last_note > 1_000_000_000 {
                last_note = now_ns();
                tracing::info!(
                    "{}: ready, waiting for the start command on `{}` in domain `{}` (is `polyknee run` running?)",
                    self.id.name(),
                    topics::RUN_CONTROL.name,
                    self.domain.prefix
                );
            }
            if crate::signals::stop_requested() {
                return Ok(None);
            }
            pump()?;
            if every < Duration::from_millis(10) {
                // a drive's hold cycle is due every period: sleep in small steps
                std::thread::sleep(every / 4);
            } else {
                self.run.wait_timeout(Duration::from_millis(10));
            }
        }
    }
}

/// Sets up `tracing` for a service binary: `RUST_LOG` or `info`, iceoryx2's own log at warn;
/// to stderr, with colour codes only where [`log_colours`] says so (a log file or the journal
/// gets plain text).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,iceoryx2_bb_loggers=warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(log_colours())
        .with_target(false)
        // a log line that cannot be written is dropped: the log is a file in the run
        // directory, and on a full disk tracing-subscriber's report of the failed write
        // (`eprintln!` to the same full file) would panic the service, e.g. a motor service
        // in its stop sequence before the drive holds
        .log_internal_errors(false)
        .try_init();
}

/// Whether this process's log (stderr) gets ANSI colour codes: only when stderr is a terminal
/// and `NO_COLOR` is unset or empty (<https://no-color.org>).
pub fn log_colours() -> bool {
    use std::io::IsTerminal;
    colours(
        std::io::stderr().is_terminal(),
        std::env::var_os("NO_COLOR").as_deref(),
    )
}

fn colours(terminal: bool, no_color: Option<&std::ffi::OsStr>) -> bool {
    terminal && no_color.is_none_or(|v| v.is_empty())
}

#[derive(clap::Parser)]
struct ServiceCli {
    #[command(flatten)]
    args: ServiceArgs,
}

/// The whole `main` of a service binary: parse arguments, set up logging, run, map the
/// result to an exit code (errors are logged with the service's name).
pub fn service_main(
    name: &'static str,
    about: &'static str,
    run: impl FnOnce(&ServiceArgs) -> Result<(), ServiceError>,
) -> std::process::ExitCode {
    use clap::{CommandFactory, FromArgMatches};
    init_tracing();
    let cmd = ServiceCli::command()
        .name(String::leak(format!("polyknee-{name}")) as &str)
        .about(about)
        .version(env!("CARGO_PKG_VERSION"));
    let parsed = match ServiceCli::from_arg_matches(&cmd.get_matches()) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    exit_code(name, run(&parsed.args))
}

/// A service's result as its exit code: errors logged and printed with the service's name, a
/// stop by a signal (not by the supervisor's STOP) logged.
pub fn exit_code(name: &str, result: Result<(), impl std::fmt::Display>) -> std::process::ExitCode {
    match result {
        Ok(()) => {
            if let Some(sig) = crate::signals::stop_signal() {
                tracing::warn!("polyknee-{name}: stopped by {sig}");
            }
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("{name}: {e}");
            // not `eprintln!`, which panics when stderr (the log file) is on a full disk
            use std::io::Write as _;
            let _ = writeln!(std::io::stderr(), "polyknee-{name}: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Environment variable naming the directory of polyknee's executables (services, bench peer).
pub const BIN_DIR_ENV: &str = "POLYKNEE_BIN_DIR";

/// Finds the executable `name` in [`BIN_DIR_ENV`], next to the running executable, or one
/// level up (a test executable lives in `target/<profile>/deps/`): the one search for
/// polyknee's executables (the supervisor's services, the bench's peer, `polyknee` itself).
pub fn find_binary(name: &str) -> Option<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(d) = std::env::var_os(BIN_DIR_ENV) {
        dirs.push(PathBuf::from(d));
    }
    if let Some(d) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(std::path::Path::to_path_buf))
    {
        let up = d.parent().map(std::path::Path::to_path_buf);
        dirs.push(d);
        dirs.extend(up);
    }
    dirs.iter().map(|d| d.join(name)).find(|p| p.is_file())
}

#[cfg(test)]
mod tests {
    use std::ffi::OsStr;

    #[test]
    fn colour_codes_only_on_a_terminal_without_no_color() {
        assert!(super::colours(true, None));
        assert!(super::colours(true, Some(OsStr::new(""))));
        assert!(!super::colours(true, Some(OsStr::new("1"))));
        assert!(!super::colours(false, None));
        assert!(!super::colours(false, Some(OsStr::new(""))));
    }
}
