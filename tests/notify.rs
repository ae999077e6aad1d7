//! systemd notifications of `polyknee run` (issue 11): with `NOTIFY_SOCKET` pointing at a
//! datagram socket the test owns and `WATCHDOG_USEC` set, a real-time run sends `READY=1` once
//! every service is READY, then `WATCHDOG=1` at least twice per watchdog interval while the
//! graph is healthy, then `STOPPING=1`; a service killed with its restarts exhausted, or one
//! stuck in a long restart back-off, stops the pings (systemd would kill the unit).

use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use polyknee_common::msg::ServiceId;
use polyknee_tests::{TICKS_PER_S, TestRun, signal, wait_exit, wait_for_pid, wait_until};

/// Real-time runs of this file take turns: six processes each on a 2-core machine.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

const SIGKILL: i32 = 9;
const SIGTERM: i32 = 15;

/// `WATCHDOG_USEC` of these runs: 1 s.
const WATCHDOG: Duration = Duration::from_secs(1);

/// A notification as received: when, and its text.
type Received = Vec<(Instant, String)>;

/// The test's end of `NOTIFY_SOCKET`: a thread records every datagram with its arrival time.
struct NotifySocket {
    path: std::path::PathBuf,
    got: Arc<Mutex<Received>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl NotifySocket {
    fn bind(dir: &Path) -> Self {
        let path = dir.join("notify.sock");
        let sock = UnixDatagram::bind(&path).expect("bind the notify socket");
        sock.set_read_timeout(Some(Duration::from_millis(50)))
            .expect("read timeout");
        let got = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (g, s) = (got.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while !s.load(Ordering::Relaxed) {
                if let Ok(n) = sock.recv(&mut buf) {
                    let at = Instant::now();
                    let text = String::from_utf8_lossy(&buf[..n]).into_owned();
                    let mut g = g.lock().unwrap_or_else(|p| p.into_inner());
                    for line in text.lines().filter(|l| !l.is_empty()) {
                        g.push((at, line.to_string()));
                    }
                }
            }
        });
        Self {
            path,
            got,
            stop,
            thread: Some(thread),
        }
    }

    fn received(&self) -> Received {
        self.got.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Waits up to `timeout` for a notification `msg`; returns when it arrived.
    fn wait_for(&self, msg: &str, timeout: Duration) -> Instant {
        wait_until(&format!("`{msg}` on NOTIFY_SOCKET"), timeout, || {
            let got = self.received();
            got.iter()
                .find(|(_, m)| m == msg)
                .map(|(t, _)| *t)
                .ok_or_else(|| format!("{:?}", got.iter().map(|g| &g.1).collect::<Vec<_>>()))
        })
    }
}

impl Drop for NotifySocket {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

/// `polyknee run --quiet --no-record ARGS…` with NOTIFY_SOCKET and WATCHDOG_USEC set.
fn spawn_notified(t: &TestRun, sock: &NotifySocket, args: &[&str]) -> std::process::Child {
    t.polyknee()
        .args(["run", "--quiet", "--no-record", "--work-dir"])
        .arg(t.dir.join("work"))
        .args(args)
        .env("NOTIFY_SOCKET", &sock.path)
        .env("WATCHDOG_USEC", WATCHDOG.as_micros().to_string())
        .env_remove("WATCHDOG_PID")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("polyknee run")
}

fn messages(got: &Received) -> Vec<&str> {
    got.iter().map(|(_, m)| m.as_str()).collect()
}

fn pings_between(got: &Received, from: Instant, to: Instant) -> usize {
    got.iter()
        .filter(|(t, m)| m == "WATCHDOG=1" && *t >= from && *t <= to)
        .count()
}

#[test]
fn a_run_sends_ready_then_watchdog_at_least_twice_per_interval_then_stopping() {
    let _one_at_a_time = serial();
    let t = TestRun::new("notify");
    let sock = NotifySocket::bind(&t.dir);
    let mut run = spawn_notified(&t, &sock, &["--duration", "5"]);
    let status = wait_exit(
        &mut run,
        "polyknee run --duration 5",
        Duration::from_secs(90),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let err = run
        .stderr
        .take()
        .map(|mut e| {
            let mut s = String::new();
            let _ = std::io::Read::read_to_string(&mut e, &mut s);
            s
        })
        .unwrap_or_default();
    assert!(status.success(), "{status}\n{err}");
    let stopping = sock.wait_for("STOPPING=1", Duration::from_secs(5));
    let got = sock.received();
    let msgs = messages(&got);
    let ready = got
        .iter()
        .find(|(_, m)| m == "READY=1")
        .map(|(t, _)| *t)
        .unwrap_or_else(|| panic!("no READY=1: {msgs:?}"));
    assert_eq!(
        msgs.iter().filter(|m| **m == "READY=1").count(),
        1,
        "{msgs:?}"
    );
    assert_eq!(
        msgs.iter().filter(|m| **m == "STOPPING=1").count(),
        1,
        "{msgs:?}"
    );
    let order: Vec<&str> = msgs
        .iter()
        .copied()
        .filter(|m| matches!(*m, "READY=1" | "STOPPING=1"))
        .collect();
    assert_eq!(order, ["READY=1", "STOPPING=1"]);
    assert!(
        !got.iter()
            .any(|(t, m)| m == "WATCHDOG=1" && (*t < ready || *t > stopping)),
        "pings only between READY and STOPPING: {msgs:?}"
    );
    // at least twice per WATCHDOG_USEC over the run (the supervisor pings every quarter)
    let span = stopping.duration_since(ready);
    let pings = pings_between(&got, ready, stopping);
    let whole = (span.as_secs_f64() / WATCHDOG.as_secs_f64()).floor() as usize;
    eprintln!(
        "READY → STOPPING {:.2} s: {pings} WATCHDOG=1 (WATCHDOG_USEC 1 s; at least {} asked)",
        span.as_secs_f64(),
        2 * whole
    );
    assert!(whole >= 4, "a 5 s run: {span:?}");
    assert!(pings >= 2 * whole, "{pings} pings in {span:?}: {msgs:?}");
    // the longest gap, for the log (the count above is the check)
    let mut times: Vec<Instant> = got
        .iter()
        .filter(|(t, m)| m == "WATCHDOG=1" && *t <= stopping)
        .map(|(t, _)| *t)
        .collect();
    times.insert(0, ready);
    let gap = times
        .windows(2)
        .map(|w| w[1].duration_since(w[0]))
        .max()
        .unwrap_or_default();
    eprintln!(
        "longest gap between pings: {:.0} ms",
        gap.as_secs_f64() * 1e3
    );
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}

/// Starts a notified 10 s run with `sets`, waits for READY and a first ping of a healthy
/// graph 1 s into the run, kills the planner; returns the run, the socket and the kill time.
fn kill_planner(t: &TestRun, sets: &[&str]) -> (std::process::Child, NotifySocket, Instant) {
    let sock = NotifySocket::bind(&t.dir);
    let mut args = vec!["--duration", "10"];
    for s in sets {
        args.extend(["--set", s]);
    }
    let run = spawn_notified(t, &sock, &args);
    let work = t.dir.join("work");
    let pid = wait_for_pid(&work, "planner");
    let ready = sock.wait_for("READY=1", Duration::from_secs(30));
    let mut watch = t.health_watch();
    watch.wait_running(
        &[
            ServiceId::PlantSim,
            ServiceId::Motor,
            ServiceId::Encoder,
            ServiceId::Planner,
            ServiceId::Controller,
        ],
        ServiceId::Encoder,
        TICKS_PER_S,
        Duration::from_secs(30),
    );
    drop(watch);
    wait_until(
        "two pings of the healthy graph",
        Duration::from_secs(10),
        || {
            let n = pings_between(&sock.received(), ready, Instant::now());
            if n >= 2 {
                Ok(())
            } else {
                Err(format!("{n} pings"))
            }
        },
    );
    let killed = Instant::now();
    signal(pid, SIGKILL);
    (run, sock, killed)
}

/// Pings later than this after the kill would mean the death went unnoticed (the supervisor
/// sees a child's exit within a pass of 2 ms; generous for a loaded machine).
const NOTICED: Duration = Duration::from_millis(500);

#[test]
fn a_service_killed_with_its_restarts_exhausted_stops_the_watchdog() {
    let _one_at_a_time = serial();
    let t = TestRun::new("notify_gaveup");
    let (mut run, sock, killed) = kill_planner(&t, &["supervisor.max_restarts=0"]);
    let status = wait_exit(&mut run, "the run that gave up", Duration::from_secs(30))
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(!status.success(), "the run gives up: {status}");
    let stopping = sock.wait_for("STOPPING=1", Duration::from_secs(5));
    let got = sock.received();
    let late = pings_between(&got, killed + NOTICED, Instant::now());
    eprintln!(
        "planner killed, restarts exhausted: {late} pings after it, STOPPING=1 {:.0} ms after the kill, exit {status}",
        stopping.duration_since(killed).as_secs_f64() * 1e3
    );
    assert_eq!(late, 0, "{:?}", messages(&got));
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}

#[test]
fn a_service_stuck_in_its_restart_back_off_stops_the_watchdog_while_the_supervisor_runs() {
    let _one_at_a_time = serial();
    let t = TestRun::new("notify_backoff");
    let (mut run, sock, killed) = kill_planner(&t, &["supervisor.backoff_ms=30000"]);
    // the run goes on (its clock, the encoder, ticks on) without a ping for 3 watchdog
    // intervals: systemd would have killed it
    let mut watch = t.health_watch();
    let now_tick = watch
        .wait("an encoder heartbeat", Duration::from_secs(5), |hb| {
            hb.get(ServiceId::Encoder).is_some()
        })
        .get(ServiceId::Encoder)
        .map_or(0, |h| h.header.tick);
    let intervals = 3;
    let until = now_tick + intervals * TICKS_PER_S * WATCHDOG.as_secs();
    watch.wait(
        "the encoder 3 s further on",
        Duration::from_secs(30),
        |hb| {
            hb.get(ServiceId::Encoder)
                .is_some_and(|h| h.header.tick >= until)
        },
    );
    drop(watch);
    assert!(
        run.try_wait().expect("try_wait").is_none(),
        "the supervisor still runs (the planner waits for its restart)"
    );
    let got = sock.received();
    let late = pings_between(&got, killed + NOTICED, Instant::now());
    assert_eq!(late, 0, "{:?}", messages(&got));
    signal(run.id(), SIGTERM);
    let status = wait_exit(
        &mut run,
        "polyknee run after SIGTERM",
        Duration::from_secs(30),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    sock.wait_for("STOPPING=1", Duration::from_secs(5));
    eprintln!(
        "planner killed, restart 30 s away: no ping for {intervals} s of the run, then SIGTERM: {status}"
    );
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}
