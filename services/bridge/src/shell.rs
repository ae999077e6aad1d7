//! Wiring: the forwarded topics → the [`Shared`] queue → the network side; the operator's stop
//! from the network → a disarm on `polyknee/arm`.
//!
//! The iceoryx2 side wakes once per `1/bridge.rate_hz` and takes the newest sample of each data
//! topic (its subscribers keep two; older ones are overwritten, never waited for), every
//! heartbeat and every event-log line, and pushes them into the bounded queue. Between two
//! passes it waits on the channel of stops, so a stop is acted on at once. It publishes nothing
//! but its heartbeat, a disarm request and a line on the event log: never a control topic.

use std::sync::{Arc, mpsc};
use std::time::Duration;

use polyknee_common::msg::{
    ArmRequest, ControllerStatus, EncoderSample, EventLog, Health, MotorCommand, MotorState,
    PlantState, ReferenceSample, ServiceId, event_level, service_state,
};
use polyknee_common::profile::BridgeConfig;
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc::{Pub, Sub};
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use crate::core::{Keys, Pace, StopRequest};
use crate::net::{Net, NetConfig, Shared, ZenohSetup};
use crate::sample::Sample;

/// Queue of each data-topic subscriber: the newest sample is all the bridge takes.
const DATA_BUFFER: usize = 2;
/// Longest wait between two looks at run control and the heartbeat.
const MAX_WAIT: Duration = Duration::from_millis(100);
/// How long the network side has to send what is left and close.
const CLOSE_GRACE: Duration = Duration::from_secs(2);

/// The bridge's subscribers: only the topics it forwards.
struct Taps {
    encoder: Sub<EncoderSample>,
    reference: Sub<ReferenceSample>,
    command: Sub<MotorCommand>,
    motor: Sub<MotorState>,
    plant: Sub<PlantState>,
    status: Sub<ControllerStatus>,
    health: Sub<Health>,
    events: Sub<EventLog>,
}

impl Taps {
    fn open(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let (d, n) = (&ctx.domain, &ctx.node);
        Ok(Self {
            encoder: d.subscriber(n, &topics::ENCODER, DATA_BUFFER)?,
            reference: d.subscriber(n, &topics::REFERENCE, DATA_BUFFER)?,
            command: d.subscriber(n, &topics::MOTOR_COMMAND, DATA_BUFFER)?,
            motor: d.subscriber(n, &topics::MOTOR_STATE, DATA_BUFFER)?,
            plant: d.subscriber(n, &topics::PLANT_STATE, DATA_BUFFER)?,
            status: d.subscriber(n, &topics::CONTROLLER_STATUS, DATA_BUFFER)?,
            health: d.subscriber(n, &topics::HEALTH, 64)?,
            events: d.subscriber(n, &topics::EVENTS, topics::EVENTS.max_buffer)?,
        })
    }

    /// One pass: the newest sample of each data topic, every heartbeat and event; returns the
    /// newest encoder tick.
    fn forward(&self, shared: &Shared) -> Result<Option<u64>, ServiceError> {
        let tick = self.encoder.latest()?.map(|s| {
            shared.push(Sample::Encoder(s));
            s.header.tick
        });
        if let Some(s) = self.reference.latest()? {
            shared.push(Sample::Reference(s));
        }
        if let Some(s) = self.command.latest()? {
            shared.push(Sample::MotorCommand(s));
        }
        if let Some(s) = self.motor.latest()? {
            shared.push(Sample::MotorState(s));
        }
        if let Some(s) = self.plant.latest()? {
            shared.push(Sample::PlantState(s));
        }
        if let Some(s) = self.status.latest()? {
            shared.push(Sample::ControllerStatus(s));
        }
        self.health.drain(|h| shared.push(Sample::Health(h)))?;
        self.events.drain(|e| shared.push(Sample::Event(e)))?;
        Ok(tick)
    }
}

/// What a stop from the network does here: a disarm request (the only thing this can send on
/// `polyknee/arm`) and a line on the event log.
struct Stopper {
    arm: Pub<ArmRequest>,
    events: Option<Pub<EventLog>>,
    sent: u64,
}

impl Stopper {
    fn open(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let events = match ctx.domain.publisher(&ctx.node, &topics::EVENTS) {
            Ok(p) => Some(p),
            Err(e) => {
                tracing::warn!("bridge: stops will not be on the event-log topic: {e}");
                None
            }
        };
        Ok(Self {
            arm: ctx.domain.publisher(&ctx.node, &topics::ARM)?,
            events,
            sent: 0,
        })
    }

    fn stop(&mut self, req: &StopRequest) {
        let line = req.log_line();
        tracing::warn!("bridge: {line}");
        let disarm = ArmRequest {
            arm: 0,
            ..ArmRequest::default()
        };
        match self.arm.publish(disarm) {
            Ok(()) => self.sent += 1,
            Err(e) => tracing::error!("bridge: the disarm request was not sent: {e}"),
        }
        if let Some(p) = &mut self.events
            && let Err(e) = p.publish(EventLog::new(event_level::WARNING, &line))
        {
            tracing::warn!("bridge: the stop is not on the event log: {e}");
        }
    }

    /// Acts on every stop waiting; `Err` once the network side is gone.
    fn serve(&mut self, stops: &mpsc::Receiver<StopRequest>) -> Result<(), ServiceError> {
        loop {
            match stops.try_recv() {
                Ok(req) => self.stop(&req),
                Err(mpsc::TryRecvError::Empty) => return Ok(()),
                Err(mpsc::TryRecvError::Disconnected) => return Err(net_gone()),
            }
        }
    }
}

fn net_gone() -> ServiceError {
    ServiceError::Model("bridge: the network side ended".into())
}

/// Lowers this process's priority to `nice` (threads started later inherit it).
fn lower_priority(nice: u64) {
    // SAFETY: setpriority has no memory-safety preconditions; `0` is this thread (Linux)
    let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice as libc::c_int) };
    if rc != 0 {
        tracing::warn!(
            "bridge: cannot set nice {nice}: {}",
            std::io::Error::last_os_error()
        );
    }
}

/// The network side's configuration from `[bridge]`.
pub fn net_config(cfg: &BridgeConfig, domain: &str) -> NetConfig {
    let mono = now_ns();
    let unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    NetConfig {
        foxglove: cfg.foxglove.then(|| cfg.foxglove_addr.clone()),
        zenoh: cfg.zenoh.then(|| ZenohSetup {
            listen: cfg.zenoh_listen.clone(),
            connect: cfg.zenoh_connect.clone(),
            config_file: (!cfg.zenoh_config.trim().is_empty())
                .then(|| std::path::PathBuf::from(&cfg.zenoh_config)),
        }),
        keys: Keys::new(domain),
        unix_offset_ns: unix as i128 - i128::from(mono),
    }
}

fn announce(cfg: &BridgeConfig, keys: &Keys, net: &Net) {
    for choice in cfg.non_loopback() {
        tracing::warn!(
            "bridge: {choice} is not a loopback address: reachable from other hosts, by the profile's explicit choice"
        );
    }
    if let Some(port) = net.ready.foxglove_port {
        let host = cfg.foxglove_addr.rsplit_once(':').map_or("", |(h, _)| h);
        tracing::info!(
            "bridge: Foxglove live view on ws://{host}:{port} (subprotocol foxglove.sdk.v1 or foxglove.websocket.v1), {} Hz per topic",
            cfg.rate_hz
        );
    }
    if let Some(zid) = &net.ready.zenoh_id {
        tracing::info!(
            "bridge: Zenoh peer {zid}, listen {:?}, connect {:?}: publishing `{}/…` at {} Hz per topic; the stop key is `{}`",
            cfg.zenoh_listen,
            cfg.zenoh_connect,
            keys.prefix(),
            cfg.rate_hz,
            keys.stop()
        );
    }
}

/// Runs the bridge until STOP or a signal.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::Bridge, args)?;
    let cfg = ctx.profile.bridge.clone();
    lower_priority(cfg.nice);
    let keys = Keys::new(&ctx.domain.prefix);
    let taps = Taps::open(&ctx)?;
    let mut stopper = Stopper::open(&ctx)?;
    let shared = Arc::new(Shared::new(cfg.queue as usize, &keys));
    let (stop_tx, stops) = mpsc::channel();
    let net = Net::start(
        net_config(&cfg, &ctx.domain.prefix),
        shared.clone(),
        stop_tx,
    )
    .map_err(|e| ServiceError::Model(e.to_string()))?;
    announce(&cfg, &keys, &net);
    let mut tick = 0;
    let start = ctx.wait_for_start_with(Duration::from_millis(10), || {
        stopper.serve(&stops)?;
        tick = taps.forward(&shared)?.unwrap_or(tick);
        Ok(())
    })?;
    let result = match start {
        Some(_) => forward(&mut ctx, &taps, &mut stopper, &stops, &shared, &mut tick),
        None => Ok(()),
    };
    // a stop that came during the last wait is still acted on
    let _ = stopper.serve(&stops);
    report(&mut ctx, &shared, &stopper, tick);
    ctx.send_health(tick, service_state::STOPPING);
    net.stop(CLOSE_GRACE);
    result
}

/// The running loop: a pass per `1/rate_hz`, stops at once, until STOP or a signal.
fn forward(
    ctx: &mut ServiceContext,
    taps: &Taps,
    stopper: &mut Stopper,
    stops: &mpsc::Receiver<StopRequest>,
    shared: &Shared,
    tick: &mut u64,
) -> Result<(), ServiceError> {
    let mut pace = Pace::new(ctx.profile.bridge.rate_hz);
    let mut last_report_ns = now_ns();
    loop {
        let now = now_ns();
        if pace.due(now) {
            *tick = taps.forward(shared)?.unwrap_or(*tick);
        }
        report_counters(ctx, shared);
        ctx.heartbeat(*tick, service_state::RUNNING);
        if now.saturating_sub(last_report_ns) > 10_000_000_000 {
            last_report_ns = now;
            report(ctx, shared, stopper, *tick);
        }
        if ctx.should_stop() {
            return Ok(());
        }
        match stops.recv_timeout(pace.wait(now_ns()).min(MAX_WAIT)) {
            Ok(req) => {
                stopper.stop(&req);
                stopper.serve(stops)?;
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => return Err(net_gone()),
        }
    }
}

/// The heartbeat's counters: `published` = samples handed to the network, `faults` = inbound
/// samples dropped (any key but the stop). No input timing: the bridge's inputs are never late
/// for anyone, and it adds no deadline misses to the run.
fn report_counters(ctx: &mut ServiceContext, shared: &Shared) {
    ctx.counters.published = shared.forwarded();
    ctx.counters.faults = shared.inbound().dropped;
}

fn report(ctx: &mut ServiceContext, shared: &Shared, stopper: &Stopper, tick: u64) {
    report_counters(ctx, shared);
    let i = shared.inbound();
    tracing::info!(
        "bridge: tick {tick}: forwarded {} samples, queue dropped {}; inbound: {} stops ({} unparseable, {} disarm requests sent), {} samples on other keys dropped",
        shared.forwarded(),
        shared.queue_dropped(),
        i.stops,
        i.unparseable_stops,
        stopper.sent,
        i.dropped
    );
}
