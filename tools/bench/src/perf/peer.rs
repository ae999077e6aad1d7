//! The bench's helper processes (`polyknee-bench-peer`): what each is told, what it reports,
//! and the handshake.
//!
//! The parent starts each peer with a [`PeerSpec`] as JSON in its only argument. The peer
//! applies its real-time options, opens its ports or sockets and prints `ready`; the parent
//! waits for every peer, then writes `start <CLOCK_MONOTONIC ns>` to each peer's stdin; the
//! peers run from that time on, write their raw samples to `<out>.<kind>` files (u64 ns, see
//! [`super::stats::write_samples`]) and print `result <PeerResult as JSON>`, or
//! `error <message>`.

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use polyknee_runtime::rt::{RtConfig, WaitStats};
use serde::{Deserialize, Serialize};

use super::{PerfError, file_err, json_err};

/// File name of the helper binary.
pub const PEER_BINARY: &str = "polyknee-bench-peer";

/// What a peer plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    /// Chain: the 1 kHz publisher of encoder samples (absolute clock).
    Encoder,
    /// Chain: encoder sample in → motor command out.
    Controller,
    /// Chain: receives the commands, records receive time − encoder publish stamp.
    Motor,
    /// One hop: sends, waits for the answer, records round trip / 2.
    Ping,
    /// One hop: answers.
    Pong,
}

/// How the samples travel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// Our topic helpers (`polyknee_runtime::ipc`, the real topic contracts).
    Ours,
    /// iceoryx2 used directly (loan, write, send; a bare listener), default QoS.
    Raw,
    /// A Unix-domain stream socket pair, the same payload bytes.
    Uds,
}

impl Transport {
    /// Short name for tables.
    pub fn name(self) -> &'static str {
        match self {
            Transport::Ours => "ours",
            Transport::Raw => "raw iceoryx2",
            Transport::Uds => "unix socket",
        }
    }
}

/// Everything a peer needs to know.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PeerSpec {
    /// Role.
    pub role: Role,
    /// Transport.
    pub transport: Transport,
    /// iceoryx2 domain (prefix) of this run.
    pub domain: String,
    /// Directory of the sockets and sample files.
    pub dir: PathBuf,
    /// Output file prefix (`<dir>/<name>`); the peer appends `.latency`, `.lateness`, `.period`.
    pub out: PathBuf,
    /// Period of the chain, ns (unused by ping/pong).
    pub period_ns: u64,
    /// Periods or round trips not recorded at the start.
    pub warmup: u64,
    /// Periods or round trips recorded.
    pub count: u64,
    /// Real-time options (affinity, FIFO, mlockall, the wait strategy of the chain).
    pub rt: RtConfig,
    /// One hop: spin on the input instead of blocking.
    pub spin: bool,
}

/// What a peer reports.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct PeerResult {
    /// Warnings of [`polyknee_runtime::rt::apply`].
    pub warnings: Vec<String>,
    /// Wall time of the measured loop, ns.
    pub wall_ns: u64,
    /// CPU time of the process over the loop (CLOCK_PROCESS_CPUTIME_ID), ns.
    pub cpu_ns: u64,
    /// The same from `/proc/self/stat` utime + stime, clock ticks.
    pub cpu_ticks: u64,
    /// Samples received / periods published.
    pub samples: u64,
    /// Encoder: periods lost because the clock overran a whole period.
    pub misses: u64,
    /// The wait's counters (controller, motor).
    pub wait: WaitStats,
    /// Resident memory at the end of the loop.
    pub memory: super::stats::Memory,
}

/// Finds `polyknee-bench-peer`: in `POLYKNEE_BIN_DIR`, next to the running executable, or one
/// level up (a test executable lives in `target/<profile>/deps/`).
pub fn peer_binary() -> Result<PathBuf, PerfError> {
    polyknee_runtime::service::find_binary(PEER_BINARY).ok_or_else(|| {
        PerfError::NotBuilt(format!(
            "bench: cannot find `{PEER_BINARY}` next to this executable or in POLYKNEE_BIN_DIR; build it with `cargo build --release --workspace --bins`"
        ))
    })
}

/// A running peer.
pub struct Peer {
    role: Role,
    child: Child,
    stdin: Option<ChildStdin>,
    lines: Receiver<String>,
    log: PathBuf,
}

impl Peer {
    /// Starts a peer for `spec`; its stderr goes to `<out>.log`.
    pub fn spawn(spec: &PeerSpec) -> Result<Self, PerfError> {
        let exe = peer_binary()?;
        let json = serde_json::to_string(spec).map_err(json_err("bench: spec"))?;
        let log = spec.out.with_extension("log");
        let err = std::fs::File::create(&log).map_err(file_err(&log))?;
        let mut child = Command::new(&exe)
            .arg(json)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(err))
            .spawn()
            .map_err(|source| PerfError::Io {
                what: format!("cannot start `{}`", exe.display()),
                source,
            })?;
        let stdin = child.stdin.take();
        let stdout = child.stdout.take().ok_or_else(|| PerfError::Peer {
            role: spec.role,
            what: "no stdout".into(),
        })?;
        let (tx, lines) = channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Ok(Self {
            role: spec.role,
            child,
            stdin,
            lines,
            log,
        })
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// A [`PerfError::Peer`] of this peer.
    fn err(&self, what: impl Into<String>) -> PerfError {
        PerfError::Peer {
            role: self.role,
            what: what.into(),
        }
    }

    fn next_line(&mut self, until: Instant) -> Result<String, PerfError> {
        let left = until.saturating_duration_since(Instant::now());
        match self.lines.recv_timeout(left) {
            Ok(l) => match l.strip_prefix("error ") {
                Some(e) => Err(self.err(e)),
                None => Ok(l),
            },
            Err(_) => {
                let tail = std::fs::read_to_string(&self.log).unwrap_or_default();
                let status = self.child.try_wait().ok().flatten();
                Err(PerfError::Silent {
                    role: self.role,
                    status: status.map_or("still running".to_string(), |s| s.to_string()),
                    log: self.log.clone(),
                    tail: tail.lines().rev().take(5).collect::<Vec<_>>().join(" | "),
                })
            }
        }
    }

    fn expect_ready(&mut self, until: Instant) -> Result<(), PerfError> {
        let l = self.next_line(until)?;
        if l == "ready" {
            Ok(())
        } else {
            Err(self.err(format!("expected `ready`, got `{l}`")))
        }
    }

    fn start(&mut self, start_ns: u64) -> Result<(), PerfError> {
        let role = self.role;
        let s = self.stdin.as_mut().ok_or(PerfError::Peer {
            role,
            what: "stdin closed".into(),
        })?;
        writeln!(s, "start {start_ns}").map_err(|e| PerfError::Peer {
            role,
            what: e.to_string(),
        })
    }

    fn result(&mut self, until: Instant) -> Result<PeerResult, PerfError> {
        let l = self.next_line(until)?;
        let json = l
            .strip_prefix("result ")
            .ok_or_else(|| self.err(format!("expected a result, got `{l}`")))?;
        serde_json::from_str(json).map_err(|e| self.err(format!("result: {e}")))
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        self.stdin.take();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(2) {
            if self.child.try_wait().ok().flatten().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        // our own child that did not finish: end it
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs one group of peers: spawn all, wait until every one is ready, start them together
/// 20 ms later, collect their results (in `specs` order). `run_for` bounds the run.
pub fn run_group(specs: &[PeerSpec], run_for: Duration) -> Result<Vec<PeerResult>, PerfError> {
    let mut peers = Vec::new();
    for s in specs {
        peers.push(Peer::spawn(s)?);
    }
    let until = Instant::now() + Duration::from_secs(20);
    for p in &mut peers {
        p.expect_ready(until)?;
    }
    let start_ns = polyknee_runtime::clock::now_ns() + 20_000_000;
    for p in &mut peers {
        p.start(start_ns)?;
    }
    let until = Instant::now() + run_for + Duration::from_secs(30);
    let mut out = Vec::new();
    for p in &mut peers {
        out.push(p.result(until)?);
    }
    Ok(out)
}

#[derive(clap::Parser)]
#[command(name = "polyknee-bench-peer bench")]
struct BenchCli {
    #[command(subcommand)]
    cmd: super::PerfCmd,
}

/// The child side: reads the spec from the argument, runs the role, prints the result.
/// `polyknee-bench-peer bench <hop|chain|jitter|startup> …` runs a bench itself (the same as
/// `polyknee bench …`).
pub fn peer_main() -> std::process::ExitCode {
    if std::env::args().nth(1).as_deref() == Some("bench") {
        use clap::Parser;
        let cli = BenchCli::parse_from(std::env::args().skip(1));
        return match super::run(&cli.cmd) {
            Ok(()) => std::process::ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("polyknee bench: {e}");
                std::process::ExitCode::from(2)
            }
        };
    }
    polyknee_runtime::signals::install();
    polyknee_runtime::ipc::init_iceoryx_logging();
    let spec: Result<PeerSpec, PerfError> = std::env::args()
        .nth(1)
        .ok_or_else(|| {
            PerfError::Args(
                "usage: polyknee-bench-peer '<spec as JSON>' (started by `polyknee bench`)".into(),
            )
        })
        .and_then(|a| serde_json::from_str(&a).map_err(json_err("bad spec")));
    let outcome = spec.and_then(|s| super::roles::run(&s));
    match outcome {
        Ok(r) => {
            println!("result {}", serde_json::to_string(&r).unwrap_or_default());
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            println!("error {e}");
            eprintln!("polyknee-bench-peer: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// The child side of the handshake: `ready`, then the start time from stdin.
pub(crate) fn handshake() -> Result<u64, PerfError> {
    let io = |what: &str| {
        let what = what.to_string();
        move |source| PerfError::Io { what, source }
    };
    println!("ready");
    std::io::stdout().flush().map_err(io("stdout"))?;
    let mut line = String::new();
    std::io::stdin().read_line(&mut line).map_err(io("stdin"))?;
    line.trim()
        .strip_prefix("start ")
        .and_then(|t| t.parse().ok())
        .ok_or_else(|| {
            PerfError::Protocol(format!(
                "expected `start <ns>` on stdin, got `{}`",
                line.trim()
            ))
        })
}
