//! The Foxglove live view, seen by a WebSocket client written from the protocol's specification
//! (tungstenite, not the Foxglove SDK): it asks for subprotocol `foxglove.websocket.v1`, gets
//! `serverInfo` and the advertised channels with their JSON Schemas, subscribes to the encoder
//! and receives samples whose knee angle is the run's CSV row of the same tick.

mod common;

use std::collections::HashMap;
use std::net::TcpStream;
use std::time::{Duration, Instant};

use common::*;
use tokio_tungstenite::tungstenite::{self, Message, client::IntoClientRequest};

type Socket = tungstenite::WebSocket<TcpStream>;

const SUBPROTOCOL: &str = "foxglove.websocket.v1";

fn connect(port: u16) -> Socket {
    let mut req = format!("ws://127.0.0.1:{port}/")
        .into_client_request()
        .expect("request");
    req.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        SUBPROTOCOL.parse().expect("header value"),
    );
    let stream = TcpStream::connect(("127.0.0.1", port)).expect("connect");
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .expect("read timeout");
    let (ws, res) = tungstenite::client(req, stream).expect("WebSocket handshake");
    let proto = res
        .headers()
        .get("sec-websocket-protocol")
        .and_then(|v| v.to_str().ok());
    assert_eq!(proto, Some(SUBPROTOCOL), "negotiated subprotocol");
    ws
}

/// The next text message, as JSON.
fn next_json(ws: &mut Socket) -> serde_json::Value {
    loop {
        match ws.read().expect("read a message") {
            Message::Text(t) => return serde_json::from_str(t.as_str()).expect("JSON text"),
            Message::Binary(_) | Message::Ping(_) | Message::Pong(_) | Message::Frame(_) => {}
            Message::Close(c) => panic!("server closed: {c:?}"),
        }
    }
}

/// `op` `advertise` messages until at least `min` channels were advertised: id → channel.
fn advertised(ws: &mut Socket, min: usize) -> HashMap<String, serde_json::Value> {
    let mut channels = HashMap::new();
    while channels.len() < min {
        let m = next_json(ws);
        if m["op"] == "advertise" {
            for c in m["channels"].as_array().expect("channels") {
                channels.insert(c["topic"].as_str().unwrap_or("").to_string(), c.clone());
            }
        }
    }
    channels
}

/// `n` message-data frames of subscription `sub`: (log time, JSON).
fn samples(ws: &mut Socket, sub: u32, n: usize) -> Vec<(u64, serde_json::Value)> {
    let mut out = Vec::new();
    while out.len() < n {
        if let Message::Binary(b) = ws.read().expect("read a message") {
            // opcode 1 = message data: u32 subscription id, u64 log time, payload
            if b.len() > 13 && b[0] == 1 {
                let id = u32::from_le_bytes(b[1..5].try_into().expect("4 bytes"));
                let t = u64::from_le_bytes(b[5..13].try_into().expect("8 bytes"));
                if id == sub {
                    out.push((t, serde_json::from_slice(&b[13..]).expect("JSON payload")));
                }
            }
        }
    }
    out
}

#[test]
fn a_websocket_client_gets_the_recordings_channels_and_the_runs_knee_angle() {
    let t = TestRun::new("fox");
    let port = free_port();
    let csv = t.dir.join("run.csv");
    let work = t.dir.join("work");
    let addr = format!("bridge.foxglove_addr=\"127.0.0.1:{port}\"");
    let csv_arg = csv.display().to_string();
    let mut run = t.spawn_run(
        &work,
        &[
            "--duration",
            "8",
            "--no-record",
            "--csv",
            &csv_arg,
            "--set",
            "bridge.foxglove=true",
            "--set",
            &addr,
        ],
    );
    wait_listening(
        port,
        "the bridge's Foxglove server",
        Duration::from_secs(60),
    );
    let mut ws = connect(port);
    let info = next_json(&mut ws);
    assert_eq!(info["op"], "serverInfo", "first message: {info}");
    let channels = advertised(&mut ws, 8);
    for topic in [
        "polyknee/encoder",
        "polyknee/reference",
        "polyknee/motor/command",
        "polyknee/motor/state",
        "polyknee/controller/status",
        "polyknee/plant/state",
        "polyknee/health",
        "/events",
    ] {
        let c = channels
            .get(topic)
            .unwrap_or_else(|| panic!("{topic} not advertised: {:?}", channels.keys()));
        assert_eq!(c["encoding"], "json", "{topic}");
        assert_eq!(c["schemaEncoding"], "jsonschema", "{topic}");
        let schema: serde_json::Value =
            serde_json::from_str(c["schema"].as_str().unwrap_or("")).expect("schema JSON");
        assert_eq!(schema["type"], "object", "{topic}: {schema}");
    }
    let enc = &channels["polyknee/encoder"];
    assert_eq!(enc["schemaName"], "polyknee.EncoderSample");
    let sub = serde_json::json!({
        "op": "subscribe",
        "subscriptions": [{ "id": 7, "channelId": enc["id"] }]
    });
    ws.send(Message::Text(sub.to_string().into()))
        .expect("subscribe");
    let t0 = Instant::now();
    let got = samples(&mut ws, 7, 25);
    let rate = 24.0 / t0.elapsed().as_secs_f64();
    let _ = ws.close(None);
    let status = wait_exit(&mut run, "polyknee run", Duration::from_secs(60)).expect("run ends");
    let out = run.wait_with_output().expect("output");
    assert!(
        status.success(),
        "{status}: {}\nbridge log:\n{}",
        String::from_utf8_lossy(&out.stderr),
        read(&work.join("bridge.log"))
    );
    // the CSV's rows by tick (t_s = tick / 500 Hz)
    let rows = read_csv(&csv);
    let by_tick: HashMap<u64, f64> = rows
        .iter()
        .map(|r| ((r[0] * TICKS_PER_S as f64).round() as u64, r[2]))
        .collect();
    let mut matched = 0;
    for (_, s) in &got {
        let tick = s["header"]["tick"].as_u64().expect("tick");
        let knee = s["knee_deg"].as_f64().expect("knee_deg");
        if let Some(row) = by_tick.get(&tick) {
            assert!(
                (row - knee).abs() <= 0.6e-5,
                "tick {tick}: live {knee} deg, CSV {row} deg"
            );
            matched += 1;
        }
    }
    assert!(
        matched >= 20,
        "{matched} of {} live samples found in the CSV ({} rows)",
        got.len(),
        rows.len()
    );
    println!(
        "foxglove: {} channels, {} encoder samples at {rate:.1} Hz (rate_hz 50), {matched} matched the CSV",
        channels.len(),
        got.len()
    );
}
