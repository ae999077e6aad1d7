//! `polyknee-remote`: the other host's end of the Zenoh link — the operator's stop button, a
//! watcher of the forwarded topics, and a raw put (to check what the bridge refuses).
//!
//! It is a Zenoh peer of its own (it connects to the bridge's endpoint) and touches no iceoryx2
//! domain, so it runs on any host that reaches the bridge.

use std::time::{Duration, Instant};

use zenoh::Wait;

use crate::core::{Keys, StopMessage};

/// Arguments of `polyknee-remote`.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "polyknee-remote",
    version,
    about = "The operator's end of a polyknee bridge over Zenoh: stop, watch, put"
)]
pub struct RemoteArgs {
    /// Zenoh endpoint of the bridge (or of any peer of the same Zenoh network).
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on as well (a planner host the run's side connects to with
    /// `bridge.planner_connect`).
    #[arg(long)]
    pub listen: Vec<String>,
    /// The run's iceoryx2 domain (the `<domain>` of `polyknee/<domain>/…`).
    #[arg(long, default_value = "polyknee")]
    pub domain: String,
    /// A Zenoh configuration file (TLS certificates, user/password), loaded first.
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Give up connecting after this long, s.
    #[arg(long, default_value_t = 10.0)]
    pub timeout_s: f64,
    /// What to do.
    #[command(subcommand)]
    pub command: RemoteCommand,
}

/// The subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum RemoteCommand {
    /// Put on `polyknee/<domain>/operator/stop`: the graph disarms, the motor holds.
    Stop {
        /// Who stops (logged with the stop).
        #[arg(long)]
        by: Option<String>,
        /// Why (logged with the stop).
        #[arg(long)]
        reason: Option<String>,
        /// Send this payload as it is instead of the JSON message (a payload that does not
        /// parse stops all the same).
        #[arg(long)]
        raw: Option<String>,
    },
    /// Put `PAYLOAD` on `KEY` (anything but the stop key is dropped and counted by the bridge).
    Put {
        /// Key expression.
        key: String,
        /// Payload.
        payload: String,
    },
    /// Print every sample under `polyknee/<domain>/**` as a JSON line until `--for` is over.
    Watch {
        /// How long to watch, s.
        #[arg(long = "for", default_value_t = 5.0)]
        for_s: f64,
    },
    /// Be the planner of a run with `[services] planner = "zenoh"`: for each encoder sample on
    /// `polyknee/<domain>/planner/encoder`, put the reference of the profile's `[planner]`
    /// for its tick (plus `--lead-ticks`) on `polyknee/<domain>/reference`. Runs until killed
    /// or `--for` is over.
    Planner {
        /// Profile file (TOML) whose `[planner]` and `[run] rate_hz` are used; the built-in
        /// default profile when omitted.
        #[arg(long)]
        profile: Option<std::path::PathBuf>,
        /// Override a profile value: `--set planner.freq_hz=0.2` (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Answer tick k with the reference of tick k + this (the run's side takes up to 32).
        #[arg(long, default_value_t = 0)]
        lead_ticks: u64,
        /// Stop after this long, s (default: until killed).
        #[arg(long = "for")]
        for_s: Option<f64>,
    },
}

/// Why `polyknee-remote` failed.
#[derive(Debug, thiserror::Error)]
pub enum RemoteError {
    /// The configuration or the session.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The profile of `planner`.
    #[error("{0}")]
    Profile(String),
    /// No peer within the timeout.
    #[error(
        "no subscriber of `{key}` reached through {connect:?} within {timeout_s} s: is the bridge running with `bridge.zenoh = true` and listening there?"
    )]
    NoPeer {
        /// The key.
        key: String,
        /// Endpoints tried.
        connect: Vec<String>,
        /// The timeout, s.
        timeout_s: f64,
    },
}

fn zerr(e: impl std::fmt::Display) -> RemoteError {
    RemoteError::Zenoh(e.to_string())
}

/// The peer session of `args`.
pub fn open(args: &RemoteArgs) -> Result<zenoh::Session, RemoteError> {
    let mut c = match &args.config {
        Some(p) => zenoh::Config::from_file(p).map_err(zerr)?,
        None => zenoh::Config::default(),
    };
    let connect = serde_json::to_string(&args.connect).map_err(zerr)?;
    let listen = serde_json::to_string(&args.listen).map_err(zerr)?;
    for (k, v) in [
        ("mode", "\"peer\""),
        ("connect/endpoints", connect.as_str()),
        ("listen/endpoints", listen.as_str()),
        ("scouting/multicast/enabled", "false"),
        // a peer not up yet is tried again soon (Zenoh's default starts at 1 s)
        (
            "connect/retry",
            r#"{"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}"#,
        ),
    ] {
        c.insert_json5(k, v).map_err(zerr)?;
    }
    zenoh::open(c).wait().map_err(zerr)
}

/// Who is sending, for the attachment: `polyknee-remote on HOST (pid N)`.
fn whoami() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "unknown host".into());
    format!("polyknee-remote on {host} (pid {})", std::process::id())
}

/// Puts `payload` on `key` once a subscriber of it is reachable; returns CLOCK_MONOTONIC of
/// the put, ns.
pub fn put_when_matched(
    session: &zenoh::Session,
    args: &RemoteArgs,
    key: &str,
    payload: Vec<u8>,
) -> Result<u64, RemoteError> {
    let publisher = session
        .declare_publisher(key.to_string())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .priority(zenoh::qos::Priority::RealTime)
        .express(true)
        .wait()
        .map_err(zerr)?;
    let t0 = Instant::now();
    let limit = Duration::from_secs_f64(args.timeout_s.max(0.1));
    let listener = publisher.matching_listener().wait().map_err(zerr)?;
    while !publisher.matching_status().wait().map_err(zerr)?.matching() {
        let left = limit.saturating_sub(t0.elapsed());
        if left.is_zero() {
            return Err(RemoteError::NoPeer {
                key: key.to_string(),
                connect: args.connect.clone(),
                timeout_s: args.timeout_s,
            });
        }
        let _ = listener.recv_timeout(left.min(Duration::from_millis(100)));
    }
    let t = polyknee_runtime::clock::now_ns();
    publisher
        .put(payload)
        .attachment(whoami())
        .timestamp(session.new_timestamp())
        .wait()
        .map_err(zerr)?;
    Ok(t)
}

/// Runs one subcommand; prints what it did on stdout.
pub fn run(args: &RemoteArgs) -> Result<(), RemoteError> {
    let session = open(args)?;
    let keys = Keys::new(&args.domain);
    match &args.command {
        RemoteCommand::Stop { by, reason, raw } => {
            let payload = match raw {
                Some(r) => r.clone().into_bytes(),
                None => serde_json::to_vec(&StopMessage {
                    by: by.clone(),
                    reason: reason.clone(),
                })
                .map_err(zerr)?,
            };
            let t = put_when_matched(&session, args, &keys.stop(), payload)?;
            println!("stop put on {} at monotonic_ns={t}", keys.stop());
        }
        RemoteCommand::Put { key, payload } => {
            let t = put_when_matched(&session, args, key, payload.clone().into_bytes())?;
            println!("put on {key} at monotonic_ns={t}");
        }
        RemoteCommand::Watch { for_s } => watch(&session, &keys, *for_s)?,
        RemoteCommand::Planner {
            profile,
            set,
            lead_ticks,
            for_s,
        } => {
            let profile = polyknee_common::profile::Profile::load(profile.as_deref(), set)
                .map_err(|e| RemoteError::Profile(e.to_string()))?;
            planner(&session, &keys, &profile, *lead_ticks, *for_s)?;
        }
    }
    session.close().wait().map_err(zerr)
}

/// Prints `{"key":…,"recv_ns":…,"payload":…}` per sample for `for_s` seconds; a line
/// `{"ready":true}` once subscribed and connected to a peer.
fn watch(session: &zenoh::Session, keys: &Keys, for_s: f64) -> Result<(), RemoteError> {
    let sub = session
        .declare_subscriber(keys.inbound())
        .wait()
        .map_err(zerr)?;
    let t0 = Instant::now();
    while session.info().peers_zid().wait().next().is_none() {
        if t0.elapsed() > Duration::from_secs(10) {
            return Err(zerr("no peer connected within 10 s"));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    println!("{{\"ready\":true}}");
    let end = Instant::now() + Duration::from_secs_f64(for_s.max(0.0));
    loop {
        let left = end.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break;
        }
        let Ok(Some(s)) = sub.recv_timeout(left) else {
            continue;
        };
        let recv_ns = polyknee_runtime::clock::now_ns();
        let payload: serde_json::Value = serde_json::from_slice(&s.payload().to_bytes())
            .unwrap_or_else(|_| serde_json::Value::String("<not JSON>".into()));
        let line = serde_json::json!({
            "key": s.key_expr().as_str(),
            "recv_ns": recv_ns,
            "payload": payload,
        });
        println!("{line}");
    }
    Ok(())
}

/// The remote planner: answers every encoder sample with the reference of its tick.
fn planner(
    session: &zenoh::Session,
    keys: &Keys,
    profile: &polyknee_common::profile::Profile,
    lead_ticks: u64,
    for_s: Option<f64>,
) -> Result<(), RemoteError> {
    use polyknee_common::msg::{EncoderSample, Header, ReferenceSample};
    let trajectory = polyknee_common::trajectory::Trajectory::new(&profile.planner)
        .map_err(|e| RemoteError::Profile(e.to_string()))?;
    let period_s = profile.run.period_s();
    let publisher = session
        .declare_publisher(keys.reference())
        .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .priority(zenoh::qos::Priority::RealTime)
        .express(true)
        .wait()
        .map_err(zerr)?;
    let encoder = session
        .declare_subscriber(keys.planner_encoder())
        .with(zenoh::handlers::FifoChannel::new(256))
        .wait()
        .map_err(zerr)?;
    println!(
        "{}",
        serde_json::json!({
            "planner": format!("{:?}", profile.planner.kind).to_lowercase(),
            "from": keys.planner_encoder(),
            "to": keys.reference(),
            "lead_ticks": lead_ticks,
        })
    );
    let end = for_s.map(|s| Instant::now() + Duration::from_secs_f64(s.max(0.0)));
    let mut last: Option<u64> = None;
    let mut answered = 0u64;
    loop {
        let left = end.map_or(Duration::from_millis(500), |e| {
            e.saturating_duration_since(Instant::now())
        });
        if end.is_some() && left.is_zero() {
            break;
        }
        let Some(s) = encoder.recv_timeout(left).map_err(zerr)? else {
            continue;
        };
        let Ok(enc) = serde_json::from_slice::<EncoderSample>(&s.payload().to_bytes()) else {
            continue;
        };
        let tick = enc.header.tick + lead_ticks;
        if last.is_some_and(|t| tick <= t) {
            continue;
        }
        last = Some(tick);
        let t_s = tick as f64 * period_s;
        let header = Header {
            tick,
            ..Header::default()
        };
        let r = ReferenceSample::new(header, t_s, &trajectory.sample(t_s));
        publisher
            .put(serde_json::to_vec(&r).map_err(zerr)?)
            .wait()
            .map_err(zerr)?;
        answered += 1;
    }
    println!("{}", serde_json::json!({ "answered": answered }));
    Ok(())
}
