//! Bridge target: the inbound network samples of `polyknee-bridge` ([`bridge_inbound`]):
//! samples on any key into `InboundCore` (the operator's stop) and remote planner answers
//! into `ReferenceGate`, between encoder samples of the run.

use polyknee_bridge_core::inbound::{InboundCore, Keys, Source};
use polyknee_bridge_core::reference_gate::ReferenceGate;
use polyknee_common::msg::{EncoderSample, Header};

use crate::input::Input;

/// Target `bridge_inbound`.
///
/// Invariants: a sample on the stop key always stops (a stop is never missed) and one on a
/// key that does not include it never does; the counters add up; a forwarded reference has
/// finite fields, a tick above every forwarded before and within the late/ahead window of
/// the newest encoder tick, and its knee angle moved at most `max_deg_s` per period.
pub fn bridge_inbound(data: &[u8]) {
    const PERIOD_S: f64 = 0.002;
    const MAX_DEG_S: f64 = 400.0;
    let keys = Keys::new("fuzz");
    let stop = keys.stop();
    let mut core = InboundCore::new(&keys);
    let mut gate = ReferenceGate::new(PERIOD_S, MAX_DEG_S);
    let mut inp = Input::new(data);
    let mut samples = 0u64;
    let mut last: Option<(u64, f64)> = None;
    let mut newest: Option<u64> = None;
    let mut measured: Option<f64> = None;
    while !inp.is_empty() {
        let op = inp.u8();
        let len = usize::from(inp.u8());
        let bytes = inp.bytes(len);
        match op % 4 {
            0 | 1 => {
                // the key: the stop key, or the fuzzer's (lossy UTF-8, as a key is text)
                let key = if op.is_multiple_of(4) {
                    stop.clone()
                } else {
                    let n = usize::from(inp.u8() % 64);
                    String::from_utf8_lossy(inp.bytes(n)).into_owned()
                };
                let is_stop = polyknee_bridge_core::inbound::includes(&key, &stop);
                samples += 1;
                let source = Source {
                    attachment: (op & 0x80 != 0).then(|| bytes.to_vec()),
                    zenoh_id: None,
                };
                let out = core.on_sample(&key, bytes, source);
                let stopped = matches!(out, polyknee_bridge_core::inbound::Inbound::Stop(_));
                assert_eq!(
                    stopped, is_stop,
                    "invariant `stop iff the key includes the stop key`: {key:?}"
                );
                let c = core.counts();
                assert_eq!(c.stops + c.dropped, samples, "invariant `counters add up`");
            }
            2 => {
                let tick = u64::from(inp.u32());
                let knee = f64::from(inp.u16() as i16) * 0.01;
                let s = EncoderSample {
                    header: Header {
                        tick,
                        ..Header::default()
                    },
                    knee_deg: knee,
                    ..EncoderSample::default()
                };
                gate.on_encoder(&s);
                if newest.is_none_or(|t| tick > t) {
                    newest = Some(tick);
                    measured = Some(knee);
                }
            }
            _ => {
                if let Ok(r) = gate.on_reference(bytes) {
                    let fields = [
                        r.t_s,
                        r.knee_deg,
                        r.knee_deg_s,
                        r.knee_deg_s2,
                        r.knee_deg_s3,
                        r.rod_mm,
                        r.rod_mm_s,
                        r.rod_mm_s2,
                        r.rod_mm_s3,
                    ];
                    assert!(
                        fields.iter().all(|v| v.is_finite()),
                        "invariant `a forwarded reference is finite`: {r:?}"
                    );
                    let tick = r.header.tick;
                    if let Some((t0, k0)) = last.or(newest.zip(measured)) {
                        if last.is_some() {
                            assert!(tick > t0, "invariant `forwarded ticks increase`");
                        }
                        let step = MAX_DEG_S * PERIOD_S * (tick.saturating_sub(t0).max(1) as f64);
                        assert!(
                            (r.knee_deg - k0).abs() <= step * (1.0 + 1e-9) + 1e-9,
                            "invariant `the knee angle is slewed`: {k0} → {} in {} ticks",
                            r.knee_deg,
                            tick.saturating_sub(t0)
                        );
                    }
                    if let Some(n) = newest {
                        assert!(
                            tick + 3 >= n && tick <= n.saturating_add(64),
                            "invariant `forwarded within the late/ahead window`: tick {tick}, newest {n}"
                        );
                    }
                    last = Some((tick, r.knee_deg));
                }
            }
        }
    }
}
