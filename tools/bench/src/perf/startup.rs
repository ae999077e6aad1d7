//! `polyknee bench startup`: the time from spawning `polyknee run` to the first motor command
//! applied (the first `polyknee/motor/state` with drive state RUNNING, seen by a subscriber in
//! the run's domain), and the resident memory of each service of the running graph (VmRSS and
//! VmHWM from `/proc/<pid>/status`, pids from the run's work directory).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use polyknee_common::msg::{ServiceId, drive_state};
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc::Domain;
use serde::Serialize;

use super::group::Scratch;
use super::stats::{Memory, memory};
use super::{PerfError, file_err};
use crate::ProfileArgs;
use crate::frame::read_pid_file;

/// `polyknee bench startup` options.
#[derive(Debug, Clone, clap::Args)]
#[command(mut_arg("set", |a| a.help("Override a profile value (repeatable), passed on to `polyknee run`")))]
pub struct StartupArgs {
    /// Runs (each a fresh `polyknee run`).
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Length of each run, s.
    #[arg(long, default_value_t = 3.0)]
    pub duration: f64,
    /// `--profile` and `--set`, passed on to `polyknee run`.
    #[command(flatten)]
    pub profile: ProfileArgs,
    /// Run without the recorder.
    #[arg(long)]
    pub no_record: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// One run.
#[derive(Debug, Clone, Serialize)]
pub struct StartupRun {
    /// Spawn → first MotorState with drive state RUNNING, ms (`None`: not seen).
    pub first_command_ms: Option<f64>,
    /// Spawn → first sample on `polyknee/motor/command`, ms.
    pub first_command_sample_ms: Option<f64>,
    /// Memory of each process near the end of the run (`polyknee` is the supervisor).
    pub memory: BTreeMap<String, Memory>,
}

/// The report of `polyknee bench startup`.
#[derive(Debug, Clone, Serialize)]
pub struct StartupReport {
    /// Every run.
    pub runs: Vec<StartupRun>,
    /// Median of `first_command_ms`, ms.
    pub first_command_p50_ms: f64,
    /// Largest `first_command_ms`, ms.
    pub first_command_max_ms: f64,
    /// Per process: the largest VmRSS seen over the runs, KiB.
    pub rss_max_kib: BTreeMap<String, u64>,
    /// Per process: the largest VmHWM over the runs, KiB.
    pub hwm_max_kib: BTreeMap<String, u64>,
}

/// Finds `polyknee`: in `POLYKNEE_BIN_DIR`, next to the running executable, or one level up.
fn polyknee_binary() -> Result<PathBuf, PerfError> {
    polyknee_runtime::service::find_binary("polyknee").ok_or_else(|| {
        PerfError::NotBuilt("bench startup: cannot find `polyknee`; build it and the services with `cargo build --release --workspace --bins` (looked next to this executable and in POLYKNEE_BIN_DIR)".into())
    })
}

/// One `polyknee run`, observed.
pub fn startup_once(a: &StartupArgs) -> Result<StartupRun, PerfError> {
    let exe = polyknee_binary()?;
    let scratch = Scratch::new("st")?;
    let work = scratch.dir.join("work");
    let mut cmd = Command::new(&exe);
    cmd.arg("run")
        .arg("--quiet")
        .arg("--duration")
        .arg(a.duration.to_string())
        .arg("--domain")
        .arg(&scratch.domain)
        .arg("--work-dir")
        .arg(&work)
        .env(polyknee_runtime::ipc::DOMAIN_ENV, &scratch.domain)
        .env("RUST_LOG", "warn");
    if a.no_record {
        cmd.arg("--no-record");
    } else {
        cmd.arg("--runs-dir").arg(scratch.dir.join("runs"));
    }
    if let Some(p) = &a.profile.profile {
        cmd.arg("--profile").arg(p);
    }
    for s in &a.profile.set {
        cmd.arg("--set").arg(s);
    }
    let log = scratch.dir.join("run.log");
    let err = std::fs::File::create(&log).map_err(file_err(&log))?;
    let t_spawn = now_ns();
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::from(err))
        .spawn()
        .map_err(|source| PerfError::Io {
            what: format!("cannot start `{}`", exe.display()),
            source,
        })?;
    let deadline = Instant::now() + Duration::from_secs_f64(a.duration.max(0.0) + 30.0);
    let run = observe(&mut child, &work, &scratch.domain, t_spawn, deadline)?;
    let status = loop {
        if let Some(s) = child.try_wait().ok().flatten() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            return Err(PerfError::Protocol(format!(
                "bench startup: `polyknee run` did not finish in time; its log: {}",
                log.display()
            )));
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    if !status.success() {
        let tail = std::fs::read_to_string(&log).unwrap_or_default();
        return Err(PerfError::Protocol(format!(
            "bench startup: `polyknee run` failed ({status}): {}",
            tail.lines().rev().take(5).collect::<Vec<_>>().join(" | ")
        )));
    }
    Ok(run)
}

/// Watches the run of `child` (its services' pid files in `work`, the graph in `domain`) until
/// it exits or `deadline`: the first RUNNING motor state and the first motor command, ms after
/// `t_spawn` (ns), and each process's memory every 100 ms.
fn observe(
    child: &mut Child,
    work: &Path,
    domain: &str,
    t_spawn: u64,
    deadline: Instant,
) -> Result<StartupRun, PerfError> {
    let ms = |stamp: u64| stamp.saturating_sub(t_spawn) as f64 / 1e6;
    let mut run = StartupRun {
        first_command_ms: None,
        first_command_sample_ms: None,
        memory: BTreeMap::new(),
    };
    // join the domain only once the graph is spawned (`polyknee run` refuses a busy domain)
    while read_pid_file(work, ServiceId::Motor.name()).is_none() {
        if child.try_wait().ok().flatten().is_some() || Instant::now() > deadline {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    {
        let ipc = |e: polyknee_runtime::ipc::IpcError| PerfError::Ipc(e.to_string());
        let domain = Domain::new(domain).map_err(ipc)?;
        let node = domain.node("bench-startup").map_err(ipc)?;
        let state = domain
            .subscriber(&node, &topics::MOTOR_STATE, 64)
            .map_err(ipc)?;
        let cmds = domain
            .subscriber(&node, &topics::MOTOR_COMMAND, 64)
            .map_err(ipc)?;
        let mut last_mem = Instant::now();
        while child.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
            let _ = state.drain(|m| {
                if run.first_command_ms.is_none() && m.drive_state == drive_state::RUNNING {
                    run.first_command_ms = Some(ms(m.header.stamp_ns));
                }
            });
            let _ = cmds.drain(|c| {
                if run.first_command_sample_ms.is_none() {
                    run.first_command_sample_ms = Some(ms(c.header.stamp_ns));
                }
            });
            if last_mem.elapsed() > Duration::from_millis(100) {
                last_mem = Instant::now();
                let mut pids = vec![("polyknee".to_string(), Some(child.id()))];
                for id in ServiceId::ALL {
                    pids.push((id.name().to_string(), read_pid_file(work, id.name())));
                }
                for (name, pid) in pids {
                    if let Some(m) = pid.and_then(|p| memory(p).ok()) {
                        run.memory.insert(name, m);
                    }
                }
            }
            std::thread::sleep(Duration::from_micros(500));
        }
    }
    Ok(run)
}

/// Runs the startup benchmark `a.runs` times.
pub fn run_startup(a: &StartupArgs) -> Result<StartupReport, PerfError> {
    let mut runs = Vec::new();
    for _ in 0..a.runs.max(1) {
        runs.push(startup_once(a)?);
    }
    let mut firsts: Vec<f64> = runs.iter().filter_map(|r| r.first_command_ms).collect();
    firsts.sort_by(f64::total_cmp);
    let (mut rss, mut hwm) = (BTreeMap::new(), BTreeMap::new());
    for r in &runs {
        for (k, m) in &r.memory {
            let e = rss.entry(k.clone()).or_insert(0);
            *e = m.rss_kib.max(*e);
            let e = hwm.entry(k.clone()).or_insert(0);
            *e = m.hwm_kib.max(*e);
        }
    }
    Ok(StartupReport {
        first_command_p50_ms: firsts
            .get(firsts.len().saturating_sub(1) / 2)
            .copied()
            .unwrap_or(f64::NAN),
        first_command_max_ms: firsts.last().copied().unwrap_or(f64::NAN),
        runs,
        rss_max_kib: rss,
        hwm_max_kib: hwm,
    })
}

/// The report as text.
pub fn startup_text(r: &StartupReport) -> String {
    let ok = |b: bool| if b { "met" } else { "NOT met" };
    let mut s = String::from(
        "| process | VmRSS max (KiB) | VmHWM max (KiB) | last run: anon / file / shmem (KiB) | ≤ 10 MiB |\n|---|---|---|---|---|\n",
    );
    for (k, v) in &r.rss_max_kib {
        let h = r.hwm_max_kib.get(k).copied().unwrap_or(0);
        let parts = r
            .runs
            .last()
            .and_then(|x| x.memory.get(k))
            .map_or("-".into(), |m| {
                format!("{} / {} / {}", m.anon_kib, m.file_kib, m.shmem_kib)
            });
        s += &format!(
            "| {k} | {v} | {h} | {parts} | {} |\n",
            ok(h.max(*v) <= 10 * 1024)
        );
    }
    let list: Vec<String> = r
        .runs
        .iter()
        .map(|x| {
            x.first_command_ms
                .map_or("not seen".into(), |v| format!("{v:.0}"))
        })
        .collect();
    s += &format!(
        "\nspawn of `polyknee run` → first motor state RUNNING: p50 {:.0} ms, max {:.0} ms (runs: {} ms); target ≤ 300 ms: {}\n",
        r.first_command_p50_ms,
        r.first_command_max_ms,
        list.join(", "),
        ok(r.first_command_max_ms <= 300.0)
    );
    s
}
