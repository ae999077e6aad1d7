//! The bridge's decisions, free of I/O: what an inbound Zenoh sample does, the key names, the
//! forwarding pace and the bounded queue between the iceoryx2 side and the network.
//!
//! The one thing the network may do to the graph is stop it: a sample on
//! `polyknee/<domain>/operator/stop` (or on a key expression that includes it, such as
//! `polyknee/*/operator/stop`) asks for a disarm, whatever its payload; a payload that does not
//! parse still stops (a stop errs on the safe side) and is logged as such. Every other inbound
//! sample is dropped and counted. Nothing here can arm, change a gain or command a speed: the
//! only outcome besides "drop" is [`Inbound::Stop`].

use std::collections::VecDeque;
use std::time::Duration;

/// The Zenoh key expressions of one domain: `polyknee/<domain>/…`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

/// Suffix of the operator's stop key, after `polyknee/<domain>/`.
pub const STOP_SUFFIX: &str = "operator/stop";

impl Keys {
    /// The keys of iceoryx2 domain `domain` (its prefix, `polyknee` by default).
    pub fn new(domain: &str) -> Self {
        Self {
            prefix: format!("polyknee/{domain}"),
        }
    }

    /// `polyknee/<domain>`.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The key of a recorded topic: `polyknee/encoder` → `polyknee/<domain>/encoder`,
    /// `/events` → `polyknee/<domain>/events`.
    pub fn topic(&self, topic: &str) -> String {
        let rest = topic
            .strip_prefix("polyknee/")
            .unwrap_or(topic)
            .trim_start_matches('/');
        format!("{}/{rest}", self.prefix)
    }

    /// `polyknee/<domain>/operator/stop`.
    pub fn stop(&self) -> String {
        format!("{}/{STOP_SUFFIX}", self.prefix)
    }

    /// `polyknee/<domain>/**`: what the bridge listens to (everything but the stop is dropped).
    pub fn inbound(&self) -> String {
        format!("{}/**", self.prefix)
    }

    /// `polyknee/<domain>/reference`: the reference of a remote planner.
    pub fn reference(&self) -> String {
        format!("{}/reference", self.prefix)
    }

    /// `polyknee/<domain>/planner/encoder`: every encoder sample, for a remote planner.
    pub fn planner_encoder(&self) -> String {
        format!("{}/planner/encoder", self.prefix)
    }
}

/// Where an inbound sample came from, as far as the sample tells.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Source {
    /// The sample's attachment (the sender's own words, e.g. `therapist tablet`).
    pub attachment: Option<Vec<u8>>,
    /// The Zenoh id in the sample's timestamp (the sending session), if it was stamped.
    pub zenoh_id: Option<String>,
}

/// Longest part of a payload or attachment quoted in the log, characters.
const QUOTE_CHARS: usize = 80;

impl Source {
    /// One line for the log: `"therapist tablet" (zenoh id 1f2e…)`, or `unknown source …`.
    pub fn describe(&self) -> String {
        let who = self.attachment.as_deref().map(quote);
        match (who, &self.zenoh_id) {
            (Some(w), Some(z)) => format!("{w} (zenoh id {z})"),
            (Some(w), None) => format!("{w} (no zenoh id: unstamped sample)"),
            (None, Some(z)) => format!("zenoh id {z} (no attachment)"),
            (None, None) => "unknown source (no attachment, unstamped sample)".into(),
        }
    }
}

/// Bytes as a quoted, escaped, shortened string for a log line.
pub fn quote(bytes: &[u8]) -> String {
    let text = String::from_utf8_lossy(bytes);
    let mut s: String = text.chars().take(QUOTE_CHARS).collect();
    if text.chars().count() > QUOTE_CHARS {
        s.push('…');
    }
    format!("{s:?}")
}

/// What the payload of a stop said.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StopPayload {
    /// No payload.
    Empty,
    /// `{"by": "...", "reason": "..."}` (both optional) or a bare JSON string (the reason).
    Parsed {
        /// Who pressed it.
        by: Option<String>,
        /// Why.
        reason: Option<String>,
    },
    /// Not that format: it stops all the same.
    Unparseable {
        /// Payload length, bytes.
        bytes: usize,
        /// Its start, quoted.
        quoted: String,
    },
}

/// The JSON payload of a stop (every field optional).
#[derive(Debug, Clone, Default, serde::Deserialize, serde::Serialize, PartialEq, Eq)]
pub struct StopMessage {
    /// Who asked for the stop.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub by: Option<String>,
    /// Why.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

impl StopPayload {
    /// Reads a stop's payload; never fails (an unreadable payload is [`Self::Unparseable`]).
    pub fn parse(payload: &[u8]) -> Self {
        if payload.iter().all(u8::is_ascii_whitespace) {
            return StopPayload::Empty;
        }
        let unparseable = || StopPayload::Unparseable {
            bytes: payload.len(),
            quoted: quote(payload),
        };
        match serde_json::from_slice::<serde_json::Value>(payload) {
            Ok(serde_json::Value::String(reason)) => StopPayload::Parsed {
                by: None,
                reason: Some(reason),
            },
            Ok(v @ serde_json::Value::Object(_)) => {
                match serde_json::from_value::<StopMessage>(v) {
                    Ok(m) => StopPayload::Parsed {
                        by: m.by,
                        reason: m.reason,
                    },
                    Err(_) => unparseable(),
                }
            }
            _ => unparseable(),
        }
    }

    fn describe(&self) -> String {
        match self {
            StopPayload::Empty => "no payload".into(),
            StopPayload::Parsed { by, reason } => {
                let by = by.as_deref().map(|b| format!("by {b:?}"));
                let reason = reason.as_deref().map(|r| format!("reason {r:?}"));
                let parts: Vec<String> = by.into_iter().chain(reason).collect();
                if parts.is_empty() {
                    "an empty stop message".into()
                } else {
                    parts.join(", ")
                }
            }
            StopPayload::Unparseable { bytes, quoted } => {
                format!("a payload that does not parse ({bytes} bytes: {quoted}), stopping anyway")
            }
        }
    }
}

/// An operator's stop, decided from one inbound sample.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StopRequest {
    /// The key expression it arrived on.
    pub key: String,
    /// What its payload said.
    pub payload: StopPayload,
    /// Where it came from.
    pub source: Source,
    /// Stops so far, this one included.
    pub count: u64,
}

impl StopRequest {
    /// The event-log line: `operator stop over Zenoh on KEY from SOURCE: …`.
    pub fn log_line(&self) -> String {
        format!(
            "operator stop over Zenoh on `{}` from {}: {}; disarm requested, the motor holds",
            self.key,
            self.source.describe(),
            self.payload.describe()
        )
    }
}

/// What one inbound sample does.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Inbound {
    /// Disarm the graph.
    Stop(StopRequest),
    /// Nothing: dropped and counted.
    Dropped {
        /// The key expression it arrived on.
        key: String,
        /// Dropped samples so far, this one included.
        count: u64,
    },
}

/// The inbound decisions and their counters.
#[derive(Debug, Clone)]
pub struct InboundCore {
    stop_key: String,
    stops: u64,
    unparseable: u64,
    dropped: u64,
}

/// Counters of the inbound side.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InboundCounts {
    /// Stops received.
    pub stops: u64,
    /// Of them, with a payload that did not parse.
    pub unparseable_stops: u64,
    /// Samples on any other key, dropped.
    pub dropped: u64,
}

impl InboundCore {
    /// The decisions for the keys of `keys`.
    pub fn new(keys: &Keys) -> Self {
        Self {
            stop_key: keys.stop(),
            stops: 0,
            unparseable: 0,
            dropped: 0,
        }
    }

    /// Decides on one sample (put or delete alike) that arrived on `key`.
    pub fn on_sample(&mut self, key: &str, payload: &[u8], source: Source) -> Inbound {
        if !includes(key, &self.stop_key) {
            self.dropped += 1;
            return Inbound::Dropped {
                key: key.to_string(),
                count: self.dropped,
            };
        }
        self.stops += 1;
        let payload = StopPayload::parse(payload);
        if matches!(payload, StopPayload::Unparseable { .. }) {
            self.unparseable += 1;
        }
        Inbound::Stop(StopRequest {
            key: key.to_string(),
            payload,
            source,
            count: self.stops,
        })
    }

    /// The counters so far.
    pub fn counts(&self) -> InboundCounts {
        InboundCounts {
            stops: self.stops,
            unparseable_stops: self.unparseable,
            dropped: self.dropped,
        }
    }
}

/// Whether key expression `expr` (a sample's key, possibly with `*`, `**` or `$*` wildcards)
/// includes the concrete key `key`. Chunks are `/`-separated; `*` matches one chunk, `**` any
/// number, a chunk with `$*` is taken as matching any chunk (wider, so a stop is never missed).
pub fn includes(expr: &str, key: &str) -> bool {
    let e: Vec<&str> = expr.split('/').collect();
    let k: Vec<&str> = key.split('/').collect();
    matches_chunks(&e, &k)
}

fn matches_chunks(e: &[&str], k: &[&str]) -> bool {
    match (e.first(), k.first()) {
        (None, None) => true,
        (Some(&"**"), _) => {
            matches_chunks(&e[1..], k) || (!k.is_empty() && matches_chunks(e, &k[1..]))
        }
        (Some(c), Some(kc)) => {
            let one = *c == "*" || c.contains("$*") || c == kc;
            one && matches_chunks(&e[1..], &k[1..])
        }
        _ => false,
    }
}

/// When the next forwarding pass is due: one per `1/rate_hz`, without bursts after a late
/// pass (a late pass moves the schedule instead of catching up).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pace {
    period_ns: u64,
    next_ns: u64,
}

impl Pace {
    /// One pass every `1/rate_hz` s, the first at once.
    pub fn new(rate_hz: f64) -> Self {
        Self {
            period_ns: (1e9 / rate_hz.max(1e-3)) as u64,
            next_ns: 0,
        }
    }

    /// The pass period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// True if a pass is due at `now_ns` (and books the next one).
    pub fn due(&mut self, now_ns: u64) -> bool {
        if now_ns < self.next_ns {
            return false;
        }
        let next = self.next_ns.saturating_add(self.period_ns);
        self.next_ns = if next > now_ns {
            next
        } else {
            now_ns + self.period_ns
        };
        true
    }

    /// How long until the next pass, from `now_ns`.
    pub fn wait(&self, now_ns: u64) -> Duration {
        Duration::from_nanos(self.next_ns.saturating_sub(now_ns))
    }
}

/// A bounded queue that drops its oldest entry when full, and counts what it dropped: the
/// iceoryx2 side pushes and never waits for the network side.
#[derive(Debug, Clone)]
pub struct DropOldest<T> {
    buf: VecDeque<T>,
    cap: usize,
    dropped: u64,
}

impl<T> DropOldest<T> {
    /// A queue of at most `cap` (≥ 1) entries.
    pub fn new(cap: usize) -> Self {
        let cap = cap.max(1);
        Self {
            buf: VecDeque::with_capacity(cap),
            cap,
            dropped: 0,
        }
    }

    /// Adds `v`; when full the oldest entry goes first (counted). True if one was dropped.
    pub fn push(&mut self, v: T) -> bool {
        let full = self.buf.len() >= self.cap;
        if full {
            self.buf.pop_front();
            self.dropped += 1;
        }
        self.buf.push_back(v);
        full
    }

    /// Moves every entry, oldest first, into `out`.
    pub fn take_all(&mut self, out: &mut Vec<T>) {
        out.extend(self.buf.drain(..));
    }

    /// Entries waiting.
    pub fn len(&self) -> usize {
        self.buf.len()
    }

    /// Nothing waiting.
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    /// Entries dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn core() -> InboundCore {
        InboundCore::new(&Keys::new("lab1"))
    }

    #[test]
    fn keys_follow_the_recording_topics() {
        let k = Keys::new("polyknee");
        assert_eq!(k.topic("polyknee/encoder"), "polyknee/polyknee/encoder");
        assert_eq!(
            k.topic("polyknee/motor/state"),
            "polyknee/polyknee/motor/state"
        );
        assert_eq!(k.topic("/events"), "polyknee/polyknee/events");
        assert_eq!(k.stop(), "polyknee/polyknee/operator/stop");
        assert_eq!(k.inbound(), "polyknee/polyknee/**");
        assert_eq!(k.reference(), "polyknee/polyknee/reference");
        assert_eq!(k.planner_encoder(), "polyknee/polyknee/planner/encoder");
    }

    #[test]
    fn any_sample_on_the_stop_key_stops_and_names_its_source() {
        let mut c = core();
        let src = Source {
            attachment: Some(b"therapist tablet".to_vec()),
            zenoh_id: Some("1f2e".into()),
        };
        let Inbound::Stop(s) = c.on_sample(
            "polyknee/lab1/operator/stop",
            br#"{"by":"Dana","reason":"wearer asked"}"#,
            src,
        ) else {
            panic!("not a stop")
        };
        assert_eq!(
            s.payload,
            StopPayload::Parsed {
                by: Some("Dana".into()),
                reason: Some("wearer asked".into())
            }
        );
        let line = s.log_line();
        assert!(
            line.contains("\"therapist tablet\" (zenoh id 1f2e)"),
            "{line}"
        );
        assert!(
            line.contains("by \"Dana\", reason \"wearer asked\""),
            "{line}"
        );
        assert!(line.contains("disarm requested"), "{line}");
        // an empty payload and a bare string stop too
        assert!(matches!(
            c.on_sample("polyknee/lab1/operator/stop", b"", Source::default()),
            Inbound::Stop(StopRequest {
                payload: StopPayload::Empty,
                count: 2,
                ..
            })
        ));
        let Inbound::Stop(s) = c.on_sample(
            "polyknee/lab1/operator/stop",
            b"\"fall\"",
            Source::default(),
        ) else {
            panic!("not a stop")
        };
        assert!(s.log_line().contains("unknown source"), "{}", s.log_line());
        assert_eq!(c.counts().stops, 3);
    }

    #[test]
    fn a_stop_that_does_not_parse_still_stops_and_says_so() {
        let mut c = core();
        for payload in [&b"STOP!"[..], b"{\"by\": 3}", b"[1,2]", b"\xff\xfe"] {
            let Inbound::Stop(s) =
                c.on_sample("polyknee/lab1/operator/stop", payload, Source::default())
            else {
                panic!("{payload:?} did not stop")
            };
            assert!(
                matches!(s.payload, StopPayload::Unparseable { .. }),
                "{payload:?}"
            );
            assert!(s.log_line().contains("does not parse"), "{}", s.log_line());
        }
        assert_eq!(
            c.counts(),
            InboundCounts {
                stops: 4,
                unparseable_stops: 4,
                dropped: 0
            }
        );
    }

    #[test]
    fn nothing_else_from_the_network_does_anything_but_count() {
        let mut c = core();
        for key in [
            "polyknee/lab1/operator/arm",
            "polyknee/lab1/controller/gains",
            "polyknee/lab1/motor/command",
            "polyknee/lab1/reference",
            "polyknee/lab1/operator/stop/now",
            "polyknee/lab1/operator",
            "polyknee/lab2/operator/stop",
        ] {
            let out = c.on_sample(key, br#"{"arm":1,"speed_rpm":3000}"#, Source::default());
            assert!(matches!(out, Inbound::Dropped { .. }), "{key}: {out:?}");
        }
        assert_eq!(
            c.counts(),
            InboundCounts {
                stops: 0,
                unparseable_stops: 0,
                dropped: 7
            }
        );
    }

    #[test]
    fn wildcard_expressions_that_include_the_stop_key_stop() {
        let mut c = core();
        for key in [
            "polyknee/*/operator/stop",
            "polyknee/**",
            "**",
            "polyknee/lab1/operator/*",
            "polyknee/lab$*/operator/stop",
        ] {
            assert!(
                matches!(c.on_sample(key, b"", Source::default()), Inbound::Stop(_)),
                "{key}"
            );
        }
        for key in ["polyknee/*/operator/arm", "polyknee/*", "*/operator/stop"] {
            assert!(
                matches!(
                    c.on_sample(key, b"", Source::default()),
                    Inbound::Dropped { .. }
                ),
                "{key}"
            );
        }
    }

    #[test]
    fn the_pace_forwards_at_the_rate_without_bursts() {
        let mut p = Pace::new(50.0);
        assert_eq!(p.period_ns(), 20_000_000);
        assert!(p.due(1_000));
        assert!(!p.due(10_000_000));
        assert_eq!(p.wait(10_000_000), Duration::from_millis(10));
        assert!(p.due(20_001_000));
        // a pass 100 ms late: one pass, then the schedule moves on from it
        assert!(p.due(140_000_000));
        assert!(!p.due(150_000_000));
        assert!(p.due(160_000_000));
        let passes = (0..1000u64)
            .filter(|i| p.due(200_000_000 + i * 1_000_000))
            .count();
        assert_eq!(passes, 50, "1 s at 50 Hz");
    }

    #[test]
    fn the_queue_drops_the_oldest_and_counts() {
        let mut q = DropOldest::new(3);
        for i in 0..5 {
            q.push(i);
        }
        assert_eq!((q.len(), q.dropped()), (3, 2));
        let mut out = Vec::new();
        q.take_all(&mut out);
        assert_eq!(out, [2, 3, 4]);
        assert!(q.is_empty());
    }

    #[test]
    fn quotes_are_short_and_escaped() {
        let long = vec![b'a'; 200];
        let q = quote(&long);
        assert!(q.chars().count() < 90 && q.ends_with("…\""), "{q}");
        assert_eq!(quote(b"a\nb"), "\"a\\nb\"");
    }
}
