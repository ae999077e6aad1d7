//! Helpers for the multi-process tests: find the binaries, give every test its own iceoryx2
//! domain and work directory, wait on conditions (a file, a heartbeat, a child's exit) instead
//! of sleeping, and check that nothing is left behind.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use polyknee_common::msg::{Health, ServiceId, service_state};
use polyknee_common::topics;
use polyknee_runtime::ipc::{Domain, Sub};

/// Directory holding `polyknee` and the `polyknee-*` service binaries (target/<profile>/).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target dir")
        .to_path_buf();
    for b in [
        "polyknee",
        "polyknee-encoder",
        "polyknee-motor",
        "polyknee-controller",
        "polyknee-planner",
        "polyknee-plant-sim",
    ] {
        assert!(
            dir.join(b).is_file(),
            "`{}` is missing: build the binaries first with `cargo build --workspace --bins` (the README's test command does)",
            dir.join(b).display()
        );
    }
    dir
}

/// A private domain and work directory for one test; checks and removes leftovers on drop.
pub struct TestRun {
    /// iceoryx2 prefix.
    pub domain: String,
    /// Work directory (logs, outputs).
    pub dir: PathBuf,
}

impl TestRun {
    /// A fresh domain named after `tag`.
    pub fn new(tag: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let domain = format!("t{}_{}_{}", std::process::id(), n, tag);
        let dir = std::env::temp_dir().join(format!("polyknee-test-{domain}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create test dir");
        Self { domain, dir }
    }

    /// A `polyknee` command in this test's domain and directory.
    pub fn polyknee(&self) -> Command {
        let mut c = Command::new(bin_dir().join("polyknee"));
        c.env("POLYKNEE_DOMAIN", &self.domain)
            .env("POLYKNEE_RUNS_DIR", self.dir.join("runs"))
            .env("RUST_LOG", "warn")
            .current_dir(env!("CARGO_MANIFEST_DIR").to_string() + "/..");
        c
    }

    /// Starts `polyknee run --quiet --work-dir WORK ARGS…` in the background (real time unless
    /// ARGS say otherwise); stdout discarded, stderr piped for the assertion messages.
    pub fn spawn_run(&self, work: &Path, args: &[&str]) -> std::process::Child {
        self.polyknee()
            .args(["run", "--quiet"])
            .arg("--work-dir")
            .arg(work)
            .args(args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("polyknee run")
    }

    /// A service binary in this test's domain.
    pub fn service(&self, name: &str) -> Command {
        let mut c = Command::new(bin_dir().join(format!("polyknee-{name}")));
        c.env("POLYKNEE_DOMAIN", &self.domain);
        c
    }

    /// Runs `polyknee run --lockstep` with `args`; returns output and the parsed summary.
    pub fn run(&self, args: &[&str]) -> (Output, Option<serde_json::Value>) {
        let summary = self.dir.join(format!("summary-{}.json", uniq()));
        let out = self
            .polyknee()
            .arg("run")
            .arg("--quiet")
            .arg("--work-dir")
            .arg(self.dir.join(format!("work-{}", uniq())))
            .arg("--summary")
            .arg(&summary)
            .args(args)
            .output()
            .expect("start polyknee");
        let json = std::fs::read_to_string(&summary)
            .ok()
            .and_then(|s| serde_json::from_str(&s).ok());
        (out, json)
    }

    /// A subscriber to this run's heartbeats (a node `polyknee-test-watch` in its domain).
    pub fn health_watch(&self) -> HealthWatch {
        let domain = Domain::new(&self.domain).expect("domain");
        let node = domain.node("polyknee-test-watch").expect("test node");
        let health = domain
            .subscriber(&node, &topics::HEALTH, 64)
            .expect("subscribe to polyknee/health");
        HealthWatch {
            health,
            seen: Heartbeats::default(),
            _node: Box::new(node),
        }
    }

    /// Files of this domain left in /dev/shm or its iceoryx2 root.
    pub fn leftovers(&self) -> Vec<PathBuf> {
        Domain::new(&self.domain).expect("domain").files()
    }
}

fn uniq() -> u32 {
    static N: AtomicU32 = AtomicU32::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}

impl Drop for TestRun {
    fn drop(&mut self) {
        if let Ok(d) = Domain::new(&self.domain) {
            d.remove_files();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// `stdout + stderr` of a finished command, for assertion messages.
pub fn text(out: &Output) -> String {
    format!(
        "status {}\n--- stdout\n{}\n--- stderr\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// The pid of `service` of a run whose work directory is `work` (its `<service>.pid` file),
/// waiting up to 20 s for the graph to start it.
pub fn wait_for_pid(work: &Path, service: &str) -> u32 {
    let pid_file = work.join(format!("{service}.pid"));
    wait_until(
        &format!("the pid file {}", pid_file.display()),
        Duration::from_secs(20),
        || match std::fs::read_to_string(&pid_file) {
            Ok(s) => s.trim().parse().map_err(|_| format!("contents {s:?}")),
            Err(e) => Err(e.to_string()),
        },
    )
}

/// How long [`wait_until`] sleeps between two checks.
pub const POLL: Duration = Duration::from_millis(10);

/// Control periods per second of the profiles these tests run (`run.rate_hz = 500`): the
/// `tick` of a real-time run's heartbeats is its time since START in these periods.
pub const TICKS_PER_S: u64 = 500;

/// A wait that ran out of time: what was awaited and what was seen last.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Timeout {
    /// What the test waited for.
    pub what: String,
    /// How long it waited.
    pub waited: Duration,
    /// The last state seen instead.
    pub last_seen: String,
}

impl std::fmt::Display for Timeout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "timed out after {:?} waiting for {}; last seen: {}",
            self.waited, self.what, self.last_seen
        )
    }
}

impl std::error::Error for Timeout {}

/// Calls `check` every `every` until it returns `Ok(value)` (the condition holds) or `timeout`
/// has passed since the first call; `check` returns `Err(what it saw instead)`, which the
/// [`Timeout`] reports. `check` runs at least once.
pub fn try_wait_until<T>(
    what: &str,
    timeout: Duration,
    every: Duration,
    mut check: impl FnMut() -> Result<T, String>,
) -> Result<T, Timeout> {
    let t0 = Instant::now();
    loop {
        match check() {
            Ok(v) => return Ok(v),
            Err(seen) if t0.elapsed() >= timeout => {
                return Err(Timeout {
                    what: what.to_string(),
                    waited: t0.elapsed(),
                    last_seen: seen,
                });
            }
            Err(_) => std::thread::sleep(every),
        }
    }
}

/// [`try_wait_until`] every [`POLL`]; panics with the [`Timeout`] (what was awaited, what was
/// seen last) when `timeout` passes first.
pub fn wait_until<T>(what: &str, timeout: Duration, check: impl FnMut() -> Result<T, String>) -> T {
    try_wait_until(what, timeout, POLL, check).unwrap_or_else(|e| panic!("{e}"))
}

/// Waits up to `timeout` for `child` to exit; when it does not, kills it (so that no process
/// outlives the test) and returns the [`Timeout`].
pub fn wait_exit(child: &mut Child, what: &str, timeout: Duration) -> Result<ExitStatus, Timeout> {
    let waited = try_wait_until(&format!("{what} to exit"), timeout, POLL, || {
        match child.try_wait() {
            Ok(Some(status)) => Ok(status),
            Ok(None) => Err("still running".into()),
            Err(e) => Err(format!("wait failed: {e}")),
        }
    });
    if waited.is_err() {
        let _ = child.kill();
        let _ = child.wait();
    }
    waited
}

/// The newest heartbeat (`polyknee/health`) of each service, as a test saw them.
#[derive(Debug, Default, Clone)]
pub struct Heartbeats(Vec<Health>);

impl Heartbeats {
    /// The newest heartbeat of `id`, if one arrived.
    pub fn get(&self, id: ServiceId) -> Option<&Health> {
        self.0.iter().find(|h| h.service == id as u32)
    }

    /// Whether `id`'s newest heartbeat says RUNNING at `tick` or later.
    pub fn running_at(&self, id: ServiceId, tick: u64) -> bool {
        self.get(id)
            .is_some_and(|h| h.state == service_state::RUNNING && h.header.tick >= tick)
    }

    fn update(&mut self, h: Health) {
        match self.0.iter_mut().find(|o| o.service == h.service) {
            Some(o) => *o = h,
            None => self.0.push(h),
        }
    }
}

impl std::fmt::Display for Heartbeats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.is_empty() {
            return write!(f, "no heartbeat");
        }
        for (i, h) in self.0.iter().enumerate() {
            let name = ServiceId::from_u32(h.service).map_or("?", ServiceId::name);
            let state = match h.state {
                service_state::STARTING => "starting",
                service_state::READY => "ready",
                service_state::RUNNING => "running",
                service_state::DONE => "done",
                service_state::STOPPING => "stopping",
                _ => "state ?",
            };
            let sep = if i == 0 { "" } else { ", " };
            write!(
                f,
                "{sep}{name} {state} at tick {} ({} deadline misses)",
                h.header.tick, h.deadline_misses
            )?;
        }
        Ok(())
    }
}

/// A subscriber to a test run's heartbeats, to wait on the services' states. Drop it once the
/// wait is over: a node of the test in the run's domain would outlive the run's clean-up.
pub struct HealthWatch {
    health: Sub<Health>,
    seen: Heartbeats,
    // dropped after the subscriber: the iceoryx2 node the subscriber belongs to
    _node: Box<dyn std::any::Any>,
}

impl HealthWatch {
    /// Takes the heartbeats that arrived since the last call.
    pub fn update(&mut self) -> &Heartbeats {
        let seen = &mut self.seen;
        if let Err(e) = self.health.drain(|h| seen.update(h)) {
            panic!("polyknee/health: {e}");
        }
        &self.seen
    }

    /// Waits up to `timeout` until `cond` holds for the newest heartbeats; panics naming `what`
    /// and the heartbeats seen last.
    pub fn wait(
        &mut self,
        what: &str,
        timeout: Duration,
        mut cond: impl FnMut(&Heartbeats) -> bool,
    ) -> Heartbeats {
        self.try_wait(what, timeout, &mut cond)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    /// [`HealthWatch::wait`] that returns the [`Timeout`] instead of panicking (for a test
    /// that must undo something first, e.g. SIGCONT a stopped process).
    pub fn try_wait(
        &mut self,
        what: &str,
        timeout: Duration,
        mut cond: impl FnMut(&Heartbeats) -> bool,
    ) -> Result<Heartbeats, Timeout> {
        try_wait_until(what, timeout, POLL, || {
            let seen = self.update();
            if cond(seen) {
                Ok(seen.clone())
            } else {
                Err(seen.to_string())
            }
        })
    }

    /// Waits until every one of `services` reports RUNNING and `clock` (the encoder in a
    /// real-time run: its tick is the run's time) has reached `tick`.
    pub fn wait_running(
        &mut self,
        services: &[ServiceId],
        clock: ServiceId,
        tick: u64,
        timeout: Duration,
    ) -> Heartbeats {
        let names: Vec<&str> = services.iter().map(|s| s.name()).collect();
        let what = format!(
            "{} running and {} at tick {tick} ({:.1} s into the run)",
            names.join(", "),
            clock.name(),
            tick as f64 / TICKS_PER_S as f64
        );
        self.wait(&what, timeout, |hb| {
            hb.running_at(clock, tick) && services.iter().all(|s| hb.running_at(*s, 0))
        })
    }
}

/// Sends `sig` (2, 9, 15, 18, 19) to `pid` (a process this test started) through the workspace's
/// one kill(2) wrapper; a process already gone is no error, an unknown signal number panics.
pub fn signal(pid: u32, sig: i32) {
    let sig = polyknee_runtime::signals::Signal::try_from(sig)
        .unwrap_or_else(|e| panic!("signal({pid}, {sig}): {e}"));
    match polyknee_runtime::signals::send(pid, sig) {
        Ok(()) | Err(polyknee_runtime::signals::SignalError::Gone(_)) => {}
        Err(e) => panic!("{e}"),
    }
}

/// The rows of a `--csv` file as numbers (header skipped; unparsable fields are NaN).
pub fn read_csv(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .expect("csv")
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect()
}

/// Free UDP ports on 127.0.0.1 so parallel tests never share a port: bound, then released,
/// and never handed out twice by this process (another process may still take one between
/// the release and the service's bind; the services then fail with the address in the error).
pub fn free_ports<const N: usize>() -> [u16; N] {
    static HANDED_OUT: std::sync::Mutex<Vec<u16>> = std::sync::Mutex::new(Vec::new());
    let mut handed = HANDED_OUT.lock().unwrap_or_else(|p| p.into_inner());
    let mut socks = Vec::new();
    let mut out = [0u16; N];
    let mut n = 0;
    while n < N {
        let s = std::net::UdpSocket::bind("127.0.0.1:0").expect("bind");
        let port = s.local_addr().expect("addr").port();
        socks.push(s); // held until all N are chosen, so the OS gives N different ports
        if !handed.contains(&port) {
            handed.push(port);
            out[n] = port;
            n += 1;
        }
    }
    out
}

/// `--set` values giving a sim-wire run links of its own: the cannelloni pair of motor and
/// simulated drive and the AMT203-V's virtual SPI link, on free ports.
pub fn wire_sets() -> Vec<String> {
    let [motor, drive, spi] = free_ports::<3>();
    vec![
        format!("can.cannelloni.bind_addr=127.0.0.1:{motor}"),
        format!("can.cannelloni.peer_addr=127.0.0.1:{drive}"),
        format!("encoder.amt203.virtual_addr=127.0.0.1:{spi}"),
    ]
}
