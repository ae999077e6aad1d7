//! Bridge target: the inbound network samples of `polyknee-bridge` ([`bridge_inbound`]):
//! samples on any key into `InboundCore` (the operator's stop) and remote planner answers
//! into `ReferenceGate`, between encoder samples of the run.

use polyknee_bridge_core::inbound::{InboundCore, Keys, Source};
use polyknee_bridge_core::reference_gate::ReferenceGate;
use polyknee_common::msg::{EncoderSample, Header, ReferenceSample};

use crate::input::Input;

/// Control period of the fuzzed run, s.
const PERIOD_S: f64 = 0.002;
/// The gate's slew limit, deg/s.
const MAX_DEG_S: f64 = 400.0;

/// Target `bridge_inbound`.
///
/// Invariants: a sample on the stop key always stops (a stop is never missed) and one on a
/// key that does not include it never does; the counters add up; a forwarded reference has
/// finite fields, a tick above every forwarded before and within the late/ahead window of
/// the newest encoder tick, and its knee angle moved at most `max_deg_s` per period.
pub fn bridge_inbound(data: &[u8]) {
    let keys = Keys::new("fuzz");
    let mut run = InboundRun::new(&keys);
    let mut inp = Input::new(data);
    while !inp.is_empty() {
        let op = inp.u8();
        let len = usize::from(inp.u8());
        let bytes = inp.bytes(len);
        match op % 4 {
            0 | 1 => {
                let key = sample_key(op, &run.stop, &mut inp);
                run.on_sample(&key, op, bytes);
            }
            2 => {
                let tick = u64::from(inp.u32());
                let knee_deg = f64::from(inp.u16() as i16) * 0.01;
                run.on_encoder(tick, knee_deg);
            }
            _ => run.on_reference(bytes),
        }
    }
}

/// The key of a sample: the stop key when `op` is a multiple of 4, else the fuzzer's (up to
/// 63 bytes, lossy UTF-8, as a key is text).
fn sample_key(op: u8, stop: &str, inp: &mut Input) -> String {
    if op.is_multiple_of(4) {
        stop.to_string()
    } else {
        let n = usize::from(inp.u8() % 64);
        String::from_utf8_lossy(inp.bytes(n)).into_owned()
    }
}

/// Every field of `r` the gate must keep finite.
fn reference_fields(r: &ReferenceSample) -> [f64; 9] {
    [
        r.t_s,
        r.knee_deg,
        r.knee_deg_s,
        r.knee_deg_s2,
        r.knee_deg_s3,
        r.rod_mm,
        r.rod_mm_s,
        r.rod_mm_s2,
        r.rod_mm_s3,
    ]
}

/// Whether a knee angle going from `from_deg` to `to_deg` in `ticks` periods (at least one)
/// stays within the slew limit (with a rounding margin).
fn slewed(from_deg: f64, to_deg: f64, ticks: u64) -> bool {
    let step_deg = MAX_DEG_S * PERIOD_S * (ticks.max(1) as f64);
    (to_deg - from_deg).abs() <= step_deg * (1.0 + 1e-9) + 1e-9
}

/// Whether a reference for `tick` is within the late/ahead window of the `newest` encoder tick.
fn in_window(tick: u64, newest: u64) -> bool {
    tick + 3 >= newest && tick <= newest.saturating_add(64)
}

/// The inbound side of the bridge under fuzzing and what its invariants are checked against.
struct InboundRun {
    /// The stop key.
    stop: String,
    core: InboundCore,
    gate: ReferenceGate,
    /// Samples given to `core`.
    samples: u64,
    /// The last reference forwarded: its tick and knee angle, deg.
    last: Option<(u64, f64)>,
    /// The newest encoder sample: its tick and knee angle, deg.
    newest: Option<(u64, f64)>,
}

impl InboundRun {
    fn new(keys: &Keys) -> Self {
        Self {
            stop: keys.stop(),
            core: InboundCore::new(keys),
            gate: ReferenceGate::new(PERIOD_S, MAX_DEG_S),
            samples: 0,
            last: None,
            newest: None,
        }
    }

    /// A sample on `key` (with an attachment when `op`'s top bit is set) into the core.
    fn on_sample(&mut self, key: &str, op: u8, bytes: &[u8]) {
        let is_stop = polyknee_bridge_core::inbound::includes(key, &self.stop);
        self.samples += 1;
        let source = Source {
            attachment: (op & 0x80 != 0).then(|| bytes.to_vec()),
            zenoh_id: None,
        };
        let out = self.core.on_sample(key, bytes, source);
        let stopped = matches!(out, polyknee_bridge_core::inbound::Inbound::Stop(_));
        assert_eq!(
            stopped, is_stop,
            "invariant `stop iff the key includes the stop key`: {key:?}"
        );
        let c = self.core.counts();
        assert_eq!(
            c.stops + c.dropped,
            self.samples,
            "invariant `counters add up`"
        );
    }

    /// An encoder sample of `tick` at `knee_deg` into the gate.
    fn on_encoder(&mut self, tick: u64, knee_deg: f64) {
        let s = EncoderSample {
            header: Header {
                tick,
                ..Header::default()
            },
            knee_deg,
            ..EncoderSample::default()
        };
        self.gate.on_encoder(&s);
        if self.newest.is_none_or(|(t, _)| tick > t) {
            self.newest = Some((tick, knee_deg));
        }
    }

    /// A remote answer into the gate; what it forwards is checked.
    fn on_reference(&mut self, bytes: &[u8]) {
        let Ok(r) = self.gate.on_reference(bytes) else {
            return;
        };
        assert!(
            reference_fields(&r).iter().all(|v| v.is_finite()),
            "invariant `a forwarded reference is finite`: {r:?}"
        );
        let tick = r.header.tick;
        if let Some((t0, k0)) = self.last.or(self.newest) {
            if self.last.is_some() {
                assert!(tick > t0, "invariant `forwarded ticks increase`");
            }
            assert!(
                slewed(k0, r.knee_deg, tick.saturating_sub(t0)),
                "invariant `the knee angle is slewed`: {k0} → {} in {} ticks",
                r.knee_deg,
                tick.saturating_sub(t0)
            );
        }
        if let Some((n, _)) = self.newest {
            assert!(
                in_window(tick, n),
                "invariant `forwarded within the late/ahead window`: tick {tick}, newest {n}"
            );
        }
        self.last = Some((tick, r.knee_deg));
    }
}
