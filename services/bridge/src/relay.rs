//! `polyknee-bridge --role planner`: the planner slot of a run with `[services] planner =
//! "zenoh"`. It is the planner service to the graph (READY, heartbeat, supervised as
//! `planner`, on the planner's real-time options) and to a planner on another host a Zenoh
//! peer: every encoder sample goes out on `polyknee/<domain>/planner/encoder`, and what comes
//! back on `polyknee/<domain>/reference` passes the [`ReferenceGate`] onto `polyknee/reference`.
//!
//! Wiring, per encoder sample of tick k: put it on Zenoh, then wait for the remote answer for a
//! tick ≥ k for at most [`REPLY_SHARE`] of a period (real time; a second in lockstep), publish
//! every answer the gate passes, and go back to waiting on the encoder. An answer that comes
//! later is taken at the next wake-up (the gate drops it if the controller has held by then).
//! Nothing here waits on the controller or decides a hold: a missing reference is the
//! controller's stale hold at its deadline, as with a local planner that stopped.

use std::time::{Duration, Instant};

use polyknee_common::msg::{EncoderSample, RunControl, ServiceId, service_state};
use polyknee_common::timing::InputClock;
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc;
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};
use zenoh::Wait;

use crate::core::Keys;
use crate::net::{ZenohSetup, zenoh_config};
use crate::planner::{GateCounts, ReferenceGate};

/// Share of a period the slot waits for the remote answer after putting an encoder sample
/// (real time): the rest of the period is the controller's.
pub const REPLY_SHARE: f64 = 0.75;
/// How long the slot waits for the remote answer in lockstep (the chain waits for it).
const LOCKSTEP_REPLY: Duration = Duration::from_secs(1);
/// Remote references queued in the Zenoh subscriber.
const REPLY_QUEUE: usize = 256;

fn zerr(what: &str, e: impl std::fmt::Display) -> ServiceError {
    ServiceError::Model(format!("planner (zenoh): {what}: {e}"))
}

/// The Zenoh side of the planner slot.
struct Remote {
    session: zenoh::Session,
    encoder: zenoh::pubsub::Publisher<'static>,
    references:
        zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
}

impl Remote {
    fn open(ctx: &ServiceContext, keys: &Keys) -> Result<Self, ServiceError> {
        let cfg = &ctx.profile.bridge;
        let setup = ZenohSetup {
            listen: cfg.planner_listen.clone(),
            connect: cfg.planner_connect.clone(),
            config_file: (!cfg.zenoh_config.trim().is_empty())
                .then(|| std::path::PathBuf::from(&cfg.zenoh_config)),
        };
        if setup.listen.is_empty() && setup.connect.is_empty() {
            return Err(ServiceError::Model(
                "planner (zenoh): no endpoint: set `bridge.planner_listen` or `bridge.planner_connect` (e.g. [\"tcp/127.0.0.1:7448\"])".into(),
            ));
        }
        let config = zenoh_config(&setup).map_err(|e| ServiceError::Model(e.to_string()))?;
        let session = zenoh::open(config).wait().map_err(|e| {
            zerr(
                &format!(
                    "Zenoh session (listen {:?}, connect {:?}; bridge.planner_listen / bridge.planner_connect)",
                    setup.listen, setup.connect
                ),
                e,
            )
        })?;
        let encoder = session
            .declare_publisher(keys.planner_encoder())
            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .priority(zenoh::qos::Priority::RealTime)
            .express(true)
            .wait()
            .map_err(|e| zerr("publisher", e))?;
        let references = session
            .declare_subscriber(keys.reference())
            .with(zenoh::handlers::FifoChannel::new(REPLY_QUEUE))
            .wait()
            .map_err(|e| zerr("subscriber", e))?;
        for choice in cfg.planner_non_loopback() {
            tracing::warn!(
                "planner (zenoh): {choice} is not a loopback address: reachable from other hosts, by the profile's explicit choice"
            );
        }
        tracing::info!(
            "planner (zenoh): peer {}, listen {:?}, connect {:?}: encoder samples on `{}`, references taken from `{}`",
            session.zid(),
            setup.listen,
            setup.connect,
            keys.planner_encoder(),
            keys.reference()
        );
        Ok(Self {
            session,
            encoder,
            references,
        })
    }

    /// Whether a remote planner subscribes to the encoder samples.
    fn matched(&self) -> bool {
        self.encoder
            .matching_status()
            .wait()
            .is_ok_and(|s| s.matching())
    }

    /// Waits up to `limit` for a remote planner, heartbeating STARTING; false if none came.
    fn wait_for_planner(&self, ctx: &mut ServiceContext, limit: Duration) -> bool {
        let t0 = Instant::now();
        let listener = self.encoder.matching_listener().wait().ok();
        loop {
            if self.matched() {
                return true;
            }
            if t0.elapsed() >= limit || polyknee_runtime::signals::stop_requested() {
                return false;
            }
            ctx.heartbeat(0, service_state::STARTING);
            let step = Duration::from_millis(50);
            match &listener {
                Some(l) => {
                    let _ = l.recv_timeout(step);
                }
                None => std::thread::sleep(step),
            }
        }
    }
}

/// Runs the planner slot until STOP or a signal.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::Planner, args)?;
    let keys = Keys::new(&ctx.domain.prefix);
    let period = Duration::from_nanos(ctx.profile.run.period_ns());
    let mut gate = ReferenceGate::new(
        ctx.profile.run.period_s(),
        ctx.profile.bridge.planner_max_deg_s,
    );
    let encoder = ctx
        .domain
        .subscriber(&ctx.node, &topics::ENCODER, topics::CONTROL_BUFFER)?;
    let mut publisher = ctx.domain.publisher(&ctx.node, &topics::REFERENCE)?;
    let remote = Remote::open(&ctx, &keys)?;
    await_planner(&remote, &mut ctx, &keys);
    let Some(start) = ctx.wait_for_start()? else {
        return Ok(());
    };
    let mut relay = Relay {
        gate: &mut gate,
        publisher: &mut publisher,
        last_put: None,
        notes: 0,
    };
    relay_until_stop(&mut ctx, &encoder, &remote, &mut relay, (&start, period))?;
    finish(&mut ctx, &gate, remote);
    Ok(())
}

/// Waits for a remote planner for `bridge.planner_wait_s` and says whether one subscribed (the
/// slot gets ready either way).
fn await_planner(remote: &Remote, ctx: &mut ServiceContext, keys: &Keys) {
    let wait = Duration::from_secs_f64(ctx.profile.bridge.planner_wait_s);
    if remote.wait_for_planner(ctx, wait) {
        tracing::info!("planner (zenoh): a remote planner subscribes");
    } else {
        tracing::warn!(
            "planner (zenoh): no remote planner subscribed to `{}` within {wait:?} (bridge.planner_wait_s): ready anyway; the controller holds until references come",
            keys.planner_encoder()
        );
    }
}

/// How long the running slot waits, by the run's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Waits {
    /// For the remote answer after putting an encoder sample.
    reply: Duration,
    /// For an encoder sample or a run control before looking at the answers again.
    idle: Duration,
}

impl Waits {
    /// The waits of a run with control period `period`: in lockstep the chain waits for the
    /// answer ([`LOCKSTEP_REPLY`]), in real time [`REPLY_SHARE`] of the period.
    fn of(lockstep: bool, period: Duration) -> Self {
        if lockstep {
            Self {
                reply: LOCKSTEP_REPLY,
                // nothing else wakes the slot for an answer that missed the reply window
                idle: Duration::from_millis(10),
            }
        } else {
            Self {
                reply: period.mul_f64(REPLY_SHARE),
                idle: Duration::from_millis(100),
            }
        }
    }
}

/// The encoder's input clock from START: started at once in lockstep, armed in real time for
/// a first sample one `period` after the start (or now, if that is later).
fn encoder_clock(start: &RunControl, period: Duration, lockstep: bool) -> InputClock {
    let mut clock = InputClock::new(&topics::ENCODER, period);
    let start_fig_ns = polyknee_common::timing::start_of(start);
    if lockstep {
        clock.start(start_fig_ns);
    } else {
        clock.arm(
            start_fig_ns,
            now_ns().max(start.start_ns + period.as_nanos() as u64),
        );
    }
    clock
}

/// The running slot from `start` (control period `period`): encoder samples out, answers in,
/// counters and heartbeat each wake-up, until STOP or a signal.
fn relay_until_stop(
    ctx: &mut ServiceContext,
    encoder: &ipc::Sub<EncoderSample>,
    remote: &Remote,
    relay: &mut Relay,
    (start, period): (&RunControl, Duration),
) -> Result<(), ServiceError> {
    let run = ctx.run_control();
    let ws = ipc::waitset()?;
    let _guards = ipc::attach_all(&ws, &[encoder.listener(), run.listener()])?;
    let lockstep = start.lockstep == 1;
    let waits = Waits::of(lockstep, period);
    let mut enc_clock = encoder_clock(start, period, lockstep);
    let mut samples = Vec::new();
    loop {
        encoder.consume_events();
        run.consume_events();
        encoder.drain_timed(&mut enc_clock, |s| samples.push(s))?;
        if let Some(tick) = relay.put_new(remote, samples.drain(..)) {
            relay.await_answer(remote, tick, Instant::now() + waits.reply)?;
        }
        relay.take_waiting(remote)?;
        if !lockstep {
            enc_clock.check(now_ns());
        }
        ctx.counters.inputs[0] = enc_clock.health();
        ctx.counters.deadline_misses = polyknee_common::timing::misses_of(&ctx.counters.inputs);
        count_gate(ctx, &relay.gate.counts());
        ctx.heartbeat(relay.last_put.unwrap_or(0), service_state::RUNNING);
        if ctx.should_stop() || !ipc::wait(&ws, waits.idle)? {
            return Ok(());
        }
    }
}

/// The gate's counts as the service's published and fault counters.
fn count_gate(ctx: &mut ServiceContext, c: &GateCounts) {
    ctx.counters.published = c.forwarded;
    ctx.counters.faults = c.dropped();
}

/// After the run: the gate's counts logged and reported with STOPPING, the Zenoh session
/// closed.
fn finish(ctx: &mut ServiceContext, gate: &ReferenceGate, remote: Remote) {
    let c = gate.counts();
    log_counts(&c);
    count_gate(ctx, &c);
    ctx.send_health(gate.newest_tick().unwrap_or(0), service_state::STOPPING);
    if let Err(e) = remote.session.close().wait() {
        tracing::warn!("planner (zenoh): closing the Zenoh session: {e}");
    }
}

fn log_counts(c: &GateCounts) {
    tracing::info!(
        "planner (zenoh): {} references forwarded ({} slewed); dropped: {} malformed, {} late, {} ahead, {} repeated",
        c.forwarded,
        c.slewed,
        c.malformed,
        c.late,
        c.ahead,
        c.repeated
    );
}

/// The gate and the reference publisher of the running slot.
struct Relay<'a> {
    gate: &'a mut ReferenceGate,
    publisher: &'a mut ipc::Pub<polyknee_common::msg::ReferenceSample>,
    last_put: Option<u64>,
    notes: u64,
}

impl Relay<'_> {
    /// A warning, the first few and then every 1000th (a flood does not flood the log).
    fn note(&mut self, line: &str) {
        self.notes += 1;
        if self.notes <= 10 || self.notes.is_multiple_of(1000) {
            tracing::warn!("planner (zenoh): {line} ({} notes so far)", self.notes);
        }
    }

    /// Puts every sample of `samples` newer than the last one put on Zenoh, after the gate
    /// took it; the tick of the newest put, if any.
    fn put_new(
        &mut self,
        remote: &Remote,
        samples: impl Iterator<Item = EncoderSample>,
    ) -> Option<u64> {
        let mut put = None;
        for s in samples {
            if self.last_put.is_some_and(|t| s.header.tick <= t) {
                continue;
            }
            self.gate.on_encoder(&s);
            self.last_put = Some(s.header.tick);
            put = Some(s.header.tick);
            if let Err(e) = remote
                .encoder
                .put(serde_json::to_vec(&s).unwrap_or_default())
                .wait()
            {
                self.note(&format!("encoder sample not put on Zenoh: {e}"));
            }
        }
        put
    }

    /// One remote answer through the gate; its tick if it was published.
    fn handle(&mut self, s: &zenoh::sample::Sample) -> Result<Option<u64>, ServiceError> {
        match self.gate.on_reference(&s.payload().to_bytes()) {
            Ok(r) => {
                let tick = r.header.tick;
                self.publisher.publish(r)?;
                Ok(Some(tick))
            }
            Err(why) => {
                self.note(&format!(
                    "reference on `{}` dropped: {why}",
                    s.key_expr().as_str()
                ));
                Ok(None)
            }
        }
    }

    /// Publishes answers until one for a tick ≥ `tick` or `until`.
    fn await_answer(
        &mut self,
        remote: &Remote,
        tick: u64,
        until: Instant,
    ) -> Result<(), ServiceError> {
        loop {
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(());
            }
            match remote.references.recv_timeout(left) {
                Ok(Some(s)) => {
                    if self.handle(&s)?.is_some_and(|t| t >= tick) {
                        return Ok(());
                    }
                }
                Ok(None) => return Ok(()),
                Err(e) => return Err(zerr("reference subscriber", e)),
            }
        }
    }

    /// Publishes every answer waiting.
    fn take_waiting(&mut self, remote: &Remote) -> Result<(), ServiceError> {
        while let Ok(Some(s)) = remote.references.try_recv() {
            self.handle(&s)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reply_window_is_a_share_of_the_period_in_real_time_and_a_second_in_lockstep() {
        let period = Duration::from_millis(2);
        assert_eq!(
            Waits::of(false, period),
            Waits {
                reply: Duration::from_micros(1500),
                idle: Duration::from_millis(100),
            }
        );
        assert_eq!(
            Waits::of(true, period),
            Waits {
                reply: LOCKSTEP_REPLY,
                idle: Duration::from_millis(10),
            }
        );
    }
}
