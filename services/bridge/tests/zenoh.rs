//! The Zenoh side of the bridge, seen from other processes: `polyknee-remote` (a Zenoh peer of
//! its own, no iceoryx2) receives the encoder and motor topics at `bridge.rate_hz` over
//! `tcp/127.0.0.1:<port>`; samples on other inbound keys only count; a put on the stop key
//! holds the motor (time measured on CLOCK_MONOTONIC, shared by the processes of one machine)
//! and is on the event log. Then `[services] planner = "zenoh"`: a remote planner process
//! tracks the paper's sine like the local planner, and its death makes the controller hold.

mod common;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::Duration;

use common::*;
use polyknee_common::msg::{EventLog, MotorState, ServiceId, drive_state};
use polyknee_common::topics;
use polyknee_runtime::ipc::{Domain, Sub};

/// Real-time runs of this file take turns: eight processes each on a 2-core machine.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// A test node in the run's domain with subscribers to the motor's state and the event log.
struct Taps {
    motor: Sub<MotorState>,
    events: Sub<EventLog>,
    _node: Box<dyn std::any::Any>,
}

impl Taps {
    fn open(domain: &str) -> Self {
        let d = Domain::new(domain).expect("domain");
        let node = d.node("polyknee-test-zenoh").expect("test node");
        Self {
            motor: d
                .subscriber(&node, &topics::MOTOR_STATE, 2048)
                .expect("subscribe to the motor state"),
            events: d
                .subscriber(&node, &topics::EVENTS, topics::EVENTS.max_buffer)
                .expect("subscribe to the event log"),
            _node: Box::new(node),
        }
    }

    /// Waits for the first motor state at or after `from_ns` that `f` accepts; its stamp.
    fn motor_until(&self, what: &str, from_ns: u64, f: impl Fn(&MotorState) -> bool) -> u64 {
        let mut last = String::from("no motor state");
        wait_until(what, Duration::from_secs(10), || {
            let mut hit = None;
            self.motor
                .drain(|s| {
                    last = format!("tick {} drive_state {}", s.header.tick, s.drive_state);
                    if hit.is_none() && s.header.stamp_ns >= from_ns && f(&s) {
                        hit = Some(s.header.stamp_ns);
                    }
                })
                .expect("motor state");
            hit.ok_or_else(|| last.clone())
        })
    }

    /// Waits for an event-log line containing every one of `words`.
    fn event_with(&self, words: &[&str]) -> String {
        let mut seen = Vec::new();
        wait_until(
            &format!("an event-log line with {words:?}"),
            Duration::from_secs(10),
            || {
                self.events.drain(|e| seen.push(e.text())).expect("events");
                seen.iter()
                    .find(|l| words.iter().all(|w| l.contains(w)))
                    .cloned()
                    .ok_or_else(|| format!("{seen:?}"))
            },
        )
    }
}

/// Runs `polyknee-remote ARGS…` to its end; its stdout.
fn remote_out(port: u16, domain: &str, args: &[&str]) -> String {
    let out = remote(port, domain)
        .args(args)
        .output()
        .expect("polyknee-remote");
    assert!(
        out.status.success(),
        "polyknee-remote {args:?}: {}",
        text(&out)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The bridge's heartbeat counter of inbound samples dropped, once it reaches `n`.
fn wait_dropped(t: &TestRun, n: u64) {
    let mut watch = t.health_watch();
    watch.wait(
        &format!("the bridge's count of dropped inbound samples at {n}"),
        Duration::from_secs(10),
        |hb| hb.get(ServiceId::Bridge).is_some_and(|h| h.faults >= n),
    );
}

/// Stops the run as Ctrl-C does and waits for its end (the summary and CSV are written).
fn finish(mut run: Child, work: &Path, what: &str) -> std::process::Output {
    signal(run.id(), 2);
    let ended = wait_exit(&mut run, what, Duration::from_secs(30));
    let out = run.wait_with_output().expect("output");
    assert!(
        ended.is_ok(),
        "{what} did not end after SIGINT: {}\nbridge log:\n{}\nplanner log:\n{}",
        String::from_utf8_lossy(&out.stderr),
        read(&work.join("bridge.log")),
        read(&work.join("planner.log"))
    );
    out
}

#[test]
fn a_remote_peer_sees_the_topics_at_the_rate_and_its_stop_holds_the_motor() {
    let _one = serial();
    let t = TestRun::new("zen");
    let port = free_port();
    let work = t.dir.join("work");
    let listen = format!("bridge.zenoh_listen=[\"tcp/127.0.0.1:{port}\"]");
    let run = t.spawn_run(
        &work,
        &[
            "--duration",
            "60",
            "--no-record",
            "--set",
            "bridge.zenoh=true",
            "--set",
            &listen,
            "--set",
            "bridge.rate_hz=50",
        ],
    );
    // the run refuses a domain with live nodes: watch only once it has started
    wait_for_pid(&work, "bridge");
    let mut watch = t.health_watch();
    let mut graph = ServiceId::ALL.to_vec();
    graph.retain(|s| *s != ServiceId::Recorder);
    graph.push(ServiceId::Bridge);
    watch.wait_running(
        &graph,
        ServiceId::Encoder,
        TICKS_PER_S,
        Duration::from_secs(60),
    );
    let taps = Taps::open(&t.domain);

    // 1. a separate process gets the encoder and motor topics at the configured rate
    let watch_s = 3.0;
    let mut child = remote(port, &t.domain)
        .args(["watch", "--for", &watch_s.to_string()])
        .stdout(Stdio::piped())
        .spawn()
        .expect("polyknee-remote watch");
    let lines: Vec<String> = BufReader::new(child.stdout.take().expect("stdout"))
        .lines()
        .map_while(Result::ok)
        .collect();
    assert!(child.wait().expect("watch").success(), "{lines:?}");
    assert_eq!(lines.first().map(String::as_str), Some("{\"ready\":true}"));
    let mut per_key: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    for l in &lines[1..] {
        let v: serde_json::Value = serde_json::from_str(l).expect("JSON line");
        let key = v["key"].as_str().unwrap_or("").to_string();
        if let Some(tick) = v["payload"]["header"]["tick"].as_u64() {
            per_key.entry(key).or_default().push(tick);
        }
    }
    let prefix = format!("polyknee/{}", t.domain);
    let mut rates = Vec::new();
    for topic in ["encoder", "motor/state", "motor/command"] {
        let key = format!("{prefix}/{topic}");
        let ticks = per_key.get(&key).cloned().unwrap_or_default();
        let rate = ticks.len() as f64 / watch_s;
        assert!(
            (40.0..=55.0).contains(&rate),
            "{key}: {} samples in {watch_s} s = {rate:.1} Hz, configured 50 Hz; keys {:?}",
            ticks.len(),
            per_key.keys()
        );
        assert!(
            ticks.windows(2).all(|w| w[0] < w[1]),
            "{key}: ticks in order"
        );
        rates.push(format!("{topic} {rate:.1} Hz"));
    }

    // 2. samples on other inbound keys change nothing but a counter
    remote_out(
        port,
        &t.domain,
        &["put", &format!("{prefix}/operator/arm"), "{\"arm\":1}"],
    );
    remote_out(
        port,
        &t.domain,
        &[
            "put",
            &format!("{prefix}/motor/command"),
            "{\"speed_rpm\":3000,\"mode\":1}",
        ],
    );
    wait_dropped(&t, 2);
    let after_ns = polyknee_runtime::clock::now_ns();
    taps.motor_until(
        "the motor still running after the refused samples",
        after_ns,
        |s| s.drive_state == drive_state::RUNNING,
    );
    let hb = watch.update().clone();
    assert!(
        graph.iter().all(|s| hb.running_at(*s, 0)),
        "every service still runs: {hb}"
    );

    // 3. a stop holds the motor within 50 ms and is on the event log with its source
    let out = remote_out(
        port,
        &t.domain,
        &[
            "stop",
            "--by",
            "zenoh test",
            "--reason",
            "checking the stop",
        ],
    );
    let put_ns: u64 = out
        .rsplit_once("monotonic_ns=")
        .and_then(|(_, n)| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("no put time in {out:?}"));
    let held_ns = taps.motor_until("the motor holding after the stop", put_ns, |s| {
        s.drive_state == drive_state::HOLDING
    });
    let ms = (held_ns - put_ns) as f64 * 1e-6;
    let line = taps.event_with(&[
        "operator stop over Zenoh",
        "\"zenoh test\"",
        "polyknee-remote",
    ]);
    // a stop whose payload does not parse stops all the same, and says so
    remote_out(port, &t.domain, &["stop", "--raw", "STOP!"]);
    let raw = taps.event_with(&["does not parse", "stopping anyway"]);
    let o = finish(run, &work, "polyknee run after the stop");
    let log = read(&work.join("bridge.log"));
    assert!(log.contains("operator stop over Zenoh"), "{log}");
    assert!(log.contains("dropped"), "{log}");
    assert!(
        ms < 50.0,
        "stop → motor holding in {ms:.2} ms (limit 50 ms)"
    );
    println!(
        "zenoh: {}; stop put → motor HOLDING in {ms:.2} ms\n  event: {line}\n  event: {raw}\n  run stderr: {}",
        rates.join(", "),
        String::from_utf8_lossy(&o.stderr)
            .lines()
            .filter(|l| l.contains("arm"))
            .collect::<Vec<_>>()
            .join(" | ")
    );
}

/// The largest |error| of the CSV's rows with `from_s ≤ t < to_s`, deg.
fn max_error(csv: &Path, from_s: f64, to_s: f64) -> (f64, usize) {
    let rows = read_csv(csv);
    let inside: Vec<f64> = rows
        .iter()
        .filter(|r| r[0] >= from_s && r[0] < to_s)
        .map(|r| r[4].abs())
        .collect();
    let max = inside.iter().copied().fold(0.0, f64::max);
    (max, inside.len())
}

/// Starts a run of `t` with `[services] planner = "zenoh"` and `args`, and the remote planner
/// (`polyknee-remote planner`, another process) once the planner slot listens.
fn remote_planner_run(t: &TestRun, work: &Path, args: &[&str]) -> (Child, Child) {
    let port = free_port();
    let listen = format!("bridge.planner_listen=[\"tcp/127.0.0.1:{port}\"]");
    let mut all = vec![
        "--no-record",
        "--set",
        "services.planner=\"zenoh\"",
        "--set",
        &listen,
    ];
    all.extend_from_slice(args);
    let run = t.spawn_run(work, &all);
    wait_listening(
        port,
        "the planner slot's Zenoh endpoint",
        Duration::from_secs(60),
    );
    let planner = remote(port, &t.domain)
        .arg("planner")
        .stdout(Stdio::null())
        .spawn()
        .expect("polyknee-remote planner");
    (run, planner)
}

#[test]
fn a_remote_planner_tracks_the_sine_like_the_local_one_and_its_death_holds() {
    let _one = serial();
    // 1. lockstep (deterministic): the local planner, then the remote one, 20 s of the sine
    let (from_s, to_s) = (1.0, 20.0);
    let t = TestRun::new("plan_local");
    let local_csv = t.dir.join("local.csv");
    let csv_arg = local_csv.display().to_string();
    let (out, _) = t.run(&[
        "--lockstep",
        "--duration",
        "20",
        "--no-record",
        "--csv",
        &csv_arg,
    ]);
    assert!(out.status.success(), "local lockstep run: {}", text(&out));
    let (local, n_local) = max_error(&local_csv, from_s, to_s);
    drop(t);
    let t = TestRun::new("plan_zen_ls");
    let work = t.dir.join("work");
    let zen_csv = t.dir.join("zenoh.csv");
    let csv_arg = zen_csv.display().to_string();
    let (mut run, mut planner) = remote_planner_run(
        &t,
        &work,
        &["--lockstep", "--duration", "20", "--csv", &csv_arg],
    );
    let status = wait_exit(
        &mut run,
        "the remote-planner lockstep run",
        Duration::from_secs(120),
    );
    let _ = planner.kill();
    let _ = planner.wait();
    let out = run.wait_with_output().expect("output");
    assert!(
        status.is_ok_and(|s| s.success()),
        "remote-planner lockstep run: {}\nplanner log:\n{}",
        String::from_utf8_lossy(&out.stderr),
        read(&work.join("planner.log"))
    );
    let (remote_max, n_remote) = max_error(&zen_csv, from_s, to_s);
    assert!(
        n_remote > 9000 && n_local > 9000,
        "{n_remote} / {n_local} rows"
    );
    assert!(
        (remote_max - local).abs() <= 0.05,
        "lockstep: remote planner max error {remote_max:.4} deg vs local {local:.4} deg: more than 0.05 deg apart"
    );
    // (in lockstep the chain waits for every reference: the run ends only if all came)
    drop(t);

    // 2. real time: tracking on remote references, then kill -9 of the remote planner → hold
    let t = TestRun::new("plan_zen_rt");
    let work = t.dir.join("work");
    let rt_csv = t.dir.join("rt.csv");
    let csv_arg = rt_csv.display().to_string();
    let (run, mut planner) =
        remote_planner_run(&t, &work, &["--duration", "30", "--csv", &csv_arg]);
    let mut watch = t.health_watch();
    let graph: Vec<ServiceId> = ServiceId::ALL
        .into_iter()
        .filter(|s| *s != ServiceId::Recorder)
        .collect();
    watch.wait_running(
        &graph,
        ServiceId::Encoder,
        10 * TICKS_PER_S,
        Duration::from_secs(90),
    );
    let taps = Taps::open(&t.domain);
    taps.motor_until("the motor running on remote references", 0, |s| {
        s.drive_state == drive_state::RUNNING
    });
    let kill_ns = polyknee_runtime::clock::now_ns();
    signal(planner.id(), 9);
    let _ = planner.wait();
    let held_ns = taps.motor_until("the motor holding after the planner died", kill_ns, |s| {
        s.drive_state == drive_state::HOLDING
    });
    let hold_ms = (held_ns - kill_ns) as f64 * 1e-6;
    let hb = watch.wait(
        "the planner slot still running",
        Duration::from_secs(5),
        |hb| hb.running_at(ServiceId::Planner, 0),
    );
    let forwarded = hb.get(ServiceId::Planner).map_or(0, |h| h.published);
    finish(run, &work, "the real-time remote-planner run");
    let (rt_max, n_rt) = max_error(&rt_csv, 1.0, 9.0);
    println!(
        "remote planner: lockstep max |error| over {from_s}–{to_s} s {remote_max:.4} deg ({n_remote} rows) vs local {local:.4} deg ({n_local} rows), diff {:.4} deg; real time max |error| over 1–9 s {rt_max:.4} deg ({n_rt} rows), {forwarded} references forwarded; planner killed → motor HOLDING in {hold_ms:.1} ms",
        (remote_max - local).abs()
    );
    assert!(n_rt > 3000, "{n_rt} real-time rows");
    assert!(
        hold_ms < 100.0,
        "hold {hold_ms:.1} ms after the planner died"
    );
}
