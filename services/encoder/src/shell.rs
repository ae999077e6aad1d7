//! Wiring: plant state (simulation) → backend → core → `polyknee/encoder`.

use std::time::Duration;

use polyknee_common::inject::FaultInjector;
use polyknee_common::msg::{PlantState, RunControl, ServiceId, service_state};
use polyknee_common::profile::EncoderBackend as Backend;
use polyknee_common::timing::InputClock;
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc;
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use crate::backend::{EncoderBackend, SimEncoder};

use crate::core::EncoderCore;

/// Runs the encoder service until STOP or a signal.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::Encoder, args)?;
    let mut core =
        EncoderCore::new(&ctx.profile).map_err(|e| ServiceError::Model(format!("encoder: {e}")))?;
    let mut backend = open_backend(&ctx.profile)?;
    let plant = ctx
        .domain
        .subscriber(&ctx.node, &topics::PLANT_STATE, topics::CONTROL_BUFFER)?;
    let mut publisher = ctx.domain.publisher(&ctx.node, &topics::ENCODER)?;
    let Some(start) = ctx.wait_for_start()? else {
        return Ok(());
    };
    tracing::info!("encoder: started ({})", mode_name(&start));
    if start.lockstep == 1 {
        lockstep(&mut ctx, &mut core, &mut backend, &plant, &mut publisher)
    } else {
        real_time(
            &mut ctx,
            &start,
            &mut core,
            &mut backend,
            &plant,
            &mut publisher,
        )
    }
}

/// The encoder backend of the profile: the model-level simulation, or the AMT203-V over the
/// virtual link to plant-sim or over spidev.
pub enum Source {
    /// Model level: quantises the plant's true angle.
    Sim(SimEncoder),
    /// The AMT203-V driver on some SPI link.
    Device(Box<dyn EncoderBackend>),
}

impl Source {
    fn set_truth(&mut self, encoder_deg: f64) {
        if let Source::Sim(s) = self {
            s.set_truth(encoder_deg);
        }
    }
    /// The simulated plant went silent: the model-level encoder has nothing to read (as a real
    /// encoder whose link is gone), so the controller sees "no reading" and holds.
    fn clear_truth(&mut self) {
        if let Source::Sim(s) = self {
            s.clear_truth();
        }
    }
    fn read_counts(&mut self) -> Result<u32, crate::backend::EncoderReadError> {
        match self {
            Source::Sim(s) => s.read_counts(),
            Source::Device(d) => d.read_counts(),
        }
    }
}

fn open_backend(p: &polyknee_common::profile::Profile) -> Result<Source, ServiceError> {
    use crate::amt203::{NoDelay, VirtualSpi};
    use crate::backend::Amt203Backend;
    use polyknee_common::profile::SpiLink;
    let e = &p.encoder;
    match p.services.encoder {
        Backend::Sim => Ok(Source::Sim(SimEncoder::new(
            e.counts_per_turn as u32,
            e.noise_counts,
            p.run.seed,
        ))),
        Backend::Amt203 => match e.link {
            SpiLink::Virtual => {
                let spi = VirtualSpi::from_config(&e.amt203)
                    .map_err(|err| ServiceError::Model(err.to_string()))?;
                let b = Amt203Backend::new(spi, NoDelay, &e.amt203);
                Ok(Source::Device(Box::new(b)))
            }
            SpiLink::Spidev => open_spidev(p),
        },
    }
}

#[cfg(feature = "spidev")]
fn open_spidev(p: &polyknee_common::profile::Profile) -> Result<Source, ServiceError> {
    use crate::amt203::StdDelay;
    use crate::backend::Amt203Backend;
    let e = &p.encoder;
    let spi = crate::amt203::open_spidev(&e.amt203)
        .map_err(|err| ServiceError::Model(err.to_string()))?;
    let b = Amt203Backend::new(spi, StdDelay, &e.amt203);
    Ok(Source::Device(Box::new(b)))
}

#[cfg(not(feature = "spidev"))]
fn open_spidev(_p: &polyknee_common::profile::Profile) -> Result<Source, ServiceError> {
    Err(ServiceError::Model(
        "encoder: this build has no spidev backend; rebuild polyknee-encoder with `--features spidev` (a default feature)".into(),
    ))
}

fn mode_name(r: &RunControl) -> &'static str {
    if r.lockstep == 1 {
        "lockstep"
    } else {
        "real time"
    }
}

/// The encoder's injected faults (`--inject encoder:freeze@3`, `encoder:spike@4`); none unless
/// asked.
fn injector(p: &polyknee_common::profile::Profile) -> FaultInjector {
    let f = FaultInjector::for_service(p, ServiceId::Encoder);
    for a in f.armed() {
        tracing::warn!("encoder: injected fault armed: {a}");
    }
    f
}

fn sample(
    tick: u64,
    core: &mut EncoderCore,
    backend: &mut Source,
    faults: &mut FaultInjector,
    ctx: &mut ServiceContext,
) -> polyknee_common::msg::EncoderSample {
    let counts = match backend.read_counts() {
        Ok(c) => {
            let (c, event) = faults.counts(tick, c);
            if let Some(e) = event {
                tracing::warn!("encoder: injected fault: {e}");
            }
            Some(c)
        }
        Err(e) => {
            ctx.counters.faults += 1;
            tracing::debug!("encoder: {e}");
            None
        }
    };
    let before = core.implausible;
    let s = core.convert(tick, counts);
    if core.implausible > before {
        ctx.counters.faults += 1;
        tracing::warn!(
            "encoder: implausible reading {} counts at tick {tick}: rejected",
            s.counts
        );
    }
    s
}

/// Timing of the simulated plant's state (the encoder's truth in simulation profiles).
fn plant_clock(ctx: &ServiceContext) -> InputClock {
    InputClock::new(
        &topics::PLANT_STATE,
        Duration::from_nanos(ctx.profile.run.period_ns()),
    )
}

fn lockstep(
    ctx: &mut ServiceContext,
    core: &mut EncoderCore,
    backend: &mut Source,
    plant: &ipc::Sub<PlantState>,
    publisher: &mut ipc::Pub<polyknee_common::msg::EncoderSample>,
) -> Result<(), ServiceError> {
    let run = ctx.run_control();
    let mut faults = injector(&ctx.profile);
    let ws = ipc::waitset()?;
    let _guards = ipc::attach_all(&ws, &[plant.listener(), run.listener()])?;
    let mut last_tick = None;
    let mut pending = Vec::new();
    let mut plant_clock = plant_clock(ctx);
    let spin = ctx.profile.run.lockstep_spin();
    loop {
        plant.drain_timed(&mut plant_clock, |s| pending.push(s))?;
        for s in pending.drain(..) {
            if last_tick.is_some_and(|t| s.header.tick <= t) {
                continue;
            }
            last_tick = Some(s.header.tick);
            backend.set_truth(s.encoder_deg);
            let out = sample(s.header.tick, core, backend, &mut faults, ctx);
            publisher.publish(out)?;
            ctx.counters.published += 1;
        }
        ctx.counters.inputs[0] = plant_clock.health();
        ctx.heartbeat(last_tick.unwrap_or(0), service_state::RUNNING);
        if ctx.should_stop()
            || !ipc::handoff(&ws, &[plant, &run], spin, Duration::from_millis(100))?
        {
            break;
        }
    }
    ctx.send_health(last_tick.unwrap_or(0), service_state::STOPPING);
    Ok(())
}

fn real_time(
    ctx: &mut ServiceContext,
    start: &RunControl,
    core: &mut EncoderCore,
    backend: &mut Source,
    plant: &ipc::Sub<PlantState>,
    publisher: &mut ipc::Pub<polyknee_common::msg::EncoderSample>,
) -> Result<(), ServiceError> {
    let mut faults = injector(&ctx.profile);
    let period = ctx.profile.run.period_ns();
    let mut tick = now_ns().saturating_sub(start.start_ns) / period;
    let mut plant_clock = plant_clock(ctx);
    // with plant-sim in the graph its state is due from a period after the start
    if ctx.profile.services.plant_sim {
        plant_clock.arm(
            polyknee_common::timing::start_of(start),
            now_ns().max(start.start_ns + period),
        );
    }
    let mut overruns = 0u64;
    let mut truth = None;
    let wait = ctx
        .profile
        .rt
        .for_service(polyknee_common::msg::ServiceId::Encoder)
        .strategy();
    loop {
        tick += 1;
        let due = start.start_ns + tick * period;
        // the clock of the graph: an absolute sleep, or sleep-then-spin (rt.encoder.wait)
        polyknee_runtime::rt::sleep_until(wait, due);
        let now = now_ns();
        if now > due + period {
            // overran a whole period: skip the missed samples and realign (the readers count
            // the deadlines that pass without a sample; the overruns are logged)
            let late = (now - due) / period;
            overruns += late;
            if overruns.is_power_of_two() || late > 1 {
                tracing::warn!(
                    "encoder: clock overran {late} period(s) at tick {tick} ({overruns} so far)"
                );
            }
            tick += late;
        }
        plant.drain_timed(&mut plant_clock, |s| truth = Some(s.encoder_deg))?;
        if let Some(deg) = truth.take() {
            backend.set_truth(deg);
        } else if !plant_clock.fresh(now_ns()) {
            backend.clear_truth();
        }
        plant_clock.check(now_ns());
        ctx.counters.inputs[0] = plant_clock.health();
        ctx.counters.deadline_misses = polyknee_common::timing::misses_of(&ctx.counters.inputs);
        let out = sample(tick, core, backend, &mut faults, ctx);
        publisher.publish(out)?;
        ctx.counters.published += 1;
        ctx.heartbeat(tick, service_state::RUNNING);
        if ctx.should_stop() {
            break;
        }
    }
    ctx.send_health(tick, service_state::STOPPING);
    Ok(())
}
