//! The bridge's cost, measured (not a pass/fail test: `#[ignore]`, run it on its own):
//!
//! ```text
//! cargo build --workspace --bins
//! cargo test -p polyknee-bridge --test bench -- --ignored --nocapture
//! ```
//!
//! Three real-time runs of the default profile in one invocation, each `BENCH_S` seconds
//! measured after a second of warm-up: (1) without the bridge; (2) with the bridge forwarding
//! to Foxglove and Zenoh at `bridge.rate_hz`, a WebSocket client subscribed to every channel
//! and a Zenoh peer (`polyknee-remote watch`) receiving everything; (3) `[services] planner =
//! "zenoh"` with `polyknee-remote planner` as the planner. For each: the control chain's
//! latency (encoder sample published → the controller's motor command of the same tick
//! published, CLOCK_MONOTONIC stamps of both, p50 / p99 / max), the deadline misses of the run,
//! and the CPU of each service process (utime + stime from `/proc/<pid>/stat` over the
//! measured window, % of one core).

mod common;

use std::collections::HashMap;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::*;
use polyknee_common::msg::ServiceId;
use polyknee_common::topics;
use polyknee_runtime::ipc::Domain;

/// Seconds measured per run.
const BENCH_S: f64 = 20.0;

/// utime + stime of `pid`, s.
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let Some((_, rest)) = stat.rsplit_once(')') else {
        return 0.0;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    // fields 14 and 15 of stat(5); `rest` starts at field 3
    let ticks: f64 = [11, 12]
        .iter()
        .filter_map(|i| f.get(*i).and_then(|v| v.parse::<f64>().ok()))
        .sum();
    // SAFETY: sysconf has no preconditions
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    ticks / hz
}

struct Figures {
    label: String,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
    pairs: usize,
    misses: String,
    cpu: Vec<(String, f64)>,
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(((v.len() as f64 - 1.0) * q).round() as usize)
        .copied()
        .unwrap_or(f64::NAN)
}

/// Measures the running graph of `t` for `BENCH_S` seconds.
/// `extra`: processes outside the graph whose CPU is measured too (name, pid).
fn measure(
    t: &TestRun,
    work: &Path,
    label: &str,
    services: &[&str],
    extra: &[(String, u32)],
) -> Figures {
    let d = Domain::new(&t.domain).expect("domain");
    let node = d.node("polyknee-bench-bridge").expect("node");
    let enc = d
        .subscriber(&node, &topics::ENCODER, 2048)
        .expect("encoder");
    let cmd = d
        .subscriber(&node, &topics::MOTOR_COMMAND, 2048)
        .expect("command");
    let mut pids: Vec<(String, u32)> = services
        .iter()
        .map(|s| (s.to_string(), wait_for_pid(work, s)))
        .collect();
    pids.extend(extra.iter().cloned());
    let cpu0: Vec<f64> = pids.iter().map(|(_, p)| cpu_s(*p)).collect();
    let t0 = Instant::now();
    let mut enc_at: HashMap<u64, u64> = HashMap::new();
    let mut lat = Vec::new();
    while t0.elapsed().as_secs_f64() < BENCH_S {
        enc.wait_timeout(Duration::from_millis(100));
        enc.drain(|s| {
            enc_at.insert(s.header.tick, s.header.stamp_ns);
        })
        .expect("encoder");
        cmd.drain(|c| {
            if let Some(e) = enc_at.remove(&c.header.tick) {
                lat.push(c.header.stamp_ns.saturating_sub(e) as f64 * 1e-3);
            }
        })
        .expect("command");
        if enc_at.len() > 4096 {
            enc_at.clear();
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    let cpu = pids
        .iter()
        .zip(cpu0)
        .map(|((n, p), c0)| (n.clone(), 100.0 * (cpu_s(*p) - c0) / wall))
        .collect();
    let hb = t.health_watch().update().clone();
    let misses = services
        .iter()
        .filter_map(|s| {
            let id = ServiceId::ALL
                .into_iter()
                .chain(ServiceId::OPTIONAL)
                .find(|i| i.name() == *s)?;
            hb.get(id).map(|h| format!("{s} {}", h.deadline_misses))
        })
        .collect::<Vec<_>>()
        .join(", ");
    let n = lat.len();
    Figures {
        label: label.to_string(),
        p50_us: pct(&mut lat, 0.5),
        p99_us: pct(&mut lat, 0.99),
        max_us: pct(&mut lat, 1.0),
        pairs: n,
        misses,
        cpu,
    }
}

/// The WebSocket client of tests/foxglove.rs in short: subscribes to every advertised
/// channel and reads until the socket closes.
fn foxglove_viewer(port: u16) -> std::thread::JoinHandle<u64> {
    use tokio_tungstenite::tungstenite::{self, Message, client::IntoClientRequest};
    std::thread::spawn(move || {
        let mut req = format!("ws://127.0.0.1:{port}/")
            .into_client_request()
            .expect("request");
        req.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            "foxglove.websocket.v1".parse().expect("header"),
        );
        let stream = std::net::TcpStream::connect(("127.0.0.1", port)).expect("connect");
        let _ = stream.set_read_timeout(Some(Duration::from_secs(5)));
        let (mut ws, _) = tungstenite::client(req, stream).expect("handshake");
        let mut frames = 0u64;
        let mut next_id = 1;
        while let Ok(m) = ws.read() {
            match m {
                Message::Text(t) => {
                    let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap_or_default();
                    if v["op"] == "advertise" {
                        let subs: Vec<serde_json::Value> = v["channels"]
                            .as_array()
                            .into_iter()
                            .flatten()
                            .map(|c| {
                                next_id += 1;
                                serde_json::json!({"id": next_id, "channelId": c["id"]})
                            })
                            .collect();
                        let msg = serde_json::json!({"op": "subscribe", "subscriptions": subs});
                        let _ = ws.send(Message::Text(msg.to_string().into()));
                    }
                }
                Message::Binary(_) => frames += 1,
                Message::Close(_) => break,
                _ => {}
            }
        }
        frames
    })
}

fn print(f: &Figures) {
    let cpu: Vec<String> = f.cpu.iter().map(|(n, c)| format!("{n} {c:.2}")).collect();
    let total: f64 = f.cpu.iter().map(|(_, c)| c).sum();
    println!(
        "| {} | {:.1} / {:.1} / {:.1} | {} | {} | {} (total {total:.1}) |",
        f.label,
        f.p50_us,
        f.p99_us,
        f.max_us,
        f.pairs,
        f.misses,
        cpu.join(", ")
    );
}

const GRAPH: [&str; 5] = ["plant-sim", "motor", "encoder", "planner", "controller"];

#[test]
#[ignore = "a bench: run with --ignored --nocapture"]
fn bridge_cost_and_chain_latency_with_and_without_it() {
    let mut out = Vec::new();
    let warm = (TICKS_PER_S as f64 * 1.0) as u64;
    let secs = (BENCH_S + 15.0).to_string();
    let graph: Vec<ServiceId> = ServiceId::ALL
        .into_iter()
        .filter(|s| *s != ServiceId::Recorder)
        .collect();
    {
        let t = TestRun::new("bench_plain");
        let work = t.dir.join("work");
        let run = t.spawn_run(&work, &["--duration", &secs, "--no-record"]);
        // the run refuses a domain with live nodes: watch only once it has started
        wait_for_pid(&work, "controller");
        t.health_watch()
            .wait_running(&graph, ServiceId::Encoder, warm, Duration::from_secs(60));
        out.push(measure(&t, &work, "without the bridge", &GRAPH, &[]));
        stop(run);
    }
    {
        let t = TestRun::new("bench_bridge");
        let work = t.dir.join("work");
        let (fox, zen) = (free_port(), free_port());
        let fa = format!("bridge.foxglove_addr=\"127.0.0.1:{fox}\"");
        let zl = format!("bridge.zenoh_listen=[\"tcp/127.0.0.1:{zen}\"]");
        let run = t.spawn_run(
            &work,
            &[
                "--duration",
                &secs,
                "--no-record",
                "--set",
                "bridge.foxglove=true",
                "--set",
                &fa,
                "--set",
                "bridge.zenoh=true",
                "--set",
                &zl,
            ],
        );
        wait_for_pid(&work, "bridge");
        let mut all = graph.clone();
        all.push(ServiceId::Bridge);
        t.health_watch()
            .wait_running(&all, ServiceId::Encoder, warm, Duration::from_secs(60));
        let viewer = foxglove_viewer(fox);
        let mut watcher = remote(zen, &t.domain)
            .args(["watch", "--for", &(BENCH_S + 5.0).to_string()])
            .stdout(Stdio::null())
            .spawn()
            .expect("polyknee-remote watch");
        let mut names = GRAPH.to_vec();
        names.push("bridge");
        let peer = [("zenoh peer".to_string(), watcher.id())];
        out.push(measure(
            &t,
            &work,
            "with the bridge (Foxglove viewer on 8 channels + Zenoh peer, 50 Hz)",
            &names,
            &peer,
        ));
        let _ = watcher.wait();
        stop(run);
        let frames = viewer.join().unwrap_or(0);
        println!("viewer received {frames} message frames");
    }
    {
        let t = TestRun::new("bench_planner");
        let work = t.dir.join("work");
        let port = free_port();
        let pl = format!("bridge.planner_listen=[\"tcp/127.0.0.1:{port}\"]");
        let run = t.spawn_run(
            &work,
            &[
                "--duration",
                &secs,
                "--no-record",
                "--set",
                "services.planner=\"zenoh\"",
                "--set",
                &pl,
            ],
        );
        wait_listening(port, "the planner slot", Duration::from_secs(60));
        let mut planner = remote(port, &t.domain)
            .arg("planner")
            .stdout(Stdio::null())
            .spawn()
            .expect("polyknee-remote planner");
        t.health_watch()
            .wait_running(&graph, ServiceId::Encoder, warm, Duration::from_secs(60));
        let remote_planner = [("remote planner".to_string(), planner.id())];
        out.push(measure(
            &t,
            &work,
            "planner = \"zenoh\" (polyknee-remote planner, loopback)",
            &GRAPH,
            &remote_planner,
        ));
        let _ = planner.kill();
        let _ = planner.wait();
        stop(run);
    }
    println!(
        "\n| run | chain p50 / p99 / max (µs) | pairs | deadline misses | CPU, % of one core |"
    );
    println!("|---|---|---|---|---|");
    for f in &out {
        print(f);
    }
}

fn stop(mut run: std::process::Child) {
    signal(run.id(), 2);
    let _ = wait_exit(&mut run, "polyknee run", Duration::from_secs(30));
}
