//! Wiring: every topic of the domain → [`SplitRecorder`] → `--out PATH.mcap` (then
//! `PATH-0001.mcap` … when the recording splits).
//!
//! Records from the moment its ports are open (also while waiting for START), then waits on
//! all topics at once. Each pass drains motor state → motor command → controller status →
//! reference → encoder → plant state (the last link of a lockstep tick first, so every sample
//! of an acknowledged tick is already queued), then health, events and run control. Its
//! heartbeat's `header.tick` is the highest motor-state tick written: in lockstep the
//! supervisor holds the plant to it, so no sample is lost. In real time it drains at most every
//! 5 ms (queues hold 2048 samples, 4 s at 500 Hz): waking for every notification cost twice the
//! CPU, and the recorder's receive ages (`/timing/recorder/<topic>`) include that wait. Leaves
//! on STOP or SIGINT/SIGTERM after a final drain, and finishes the file; a chunk left open for
//! `recorder.chunk_s` is flushed, so a kill loses at most `chunk_s` or one chunk
//! (`recorder.chunk_kib` uncompressed), whichever is less.
//!
//! A write that fails (a full disk, a file system gone read-only) ends the recording, not the
//! recorder ([`Sink`]): the error is logged once, the file is left as the disk took it (its
//! complete chunks readable), and the recorder goes on draining and acknowledging ticks, so
//! the control loop and lockstep flow control never wait on a disk. Its heartbeat's `faults`
//! counts the messages not recorded, which tells the supervisor; at the end it exits with the
//! write error.

use std::path::{Path, PathBuf};
use std::time::Duration;

use iceoryx2::prelude::ZeroCopySend;
use polyknee_common::msg::{
    ControllerStatus, EncoderSample, EventLog, Health, MotorCommand, MotorState, PlantState,
    ReferenceSample, RunControl, ServiceId, service_state,
};
use polyknee_common::profile::Profile;
use polyknee_common::timing::InputClock;
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc::{self, Sub};
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use crate::pace::Pace;
use crate::schema::Recorded;
use crate::{ProfileInfo, RecorderError, SplitPolicy, SplitRecorder, WriterOptions};

/// Arguments of `polyknee-recorder`.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "polyknee-recorder",
    version,
    about = "Records every topic of a run into an MCAP file (Foxglove, PlotJuggler)"
)]
pub struct RecorderArgs {
    /// Profile and overrides, as every service.
    #[command(flatten)]
    pub service: ServiceArgs,
    /// The MCAP file to write (created or replaced).
    #[arg(long, value_name = "PATH.mcap")]
    pub out: PathBuf,
}

fn model(e: RecorderError) -> ServiceError {
    ServiceError::Model(e.to_string())
}

/// The run facts for the metadata record, with the clock offset measured now.
pub fn profile_info(profile: &Profile, lockstep: bool) -> ProfileInfo {
    let mono = now_ns();
    let unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    ProfileInfo {
        profile: profile.name.clone(),
        mode: if lockstep { "lockstep" } else { "real-time" }.into(),
        rate_hz: profile.run.rate_hz,
        monotonic_to_unix_ns: unix as i128 - i128::from(mono),
    }
}

/// The recorder's subscribers, one per topic.
struct Taps {
    motor_state: Sub<MotorState>,
    motor_command: Sub<MotorCommand>,
    status: Sub<ControllerStatus>,
    reference: Sub<ReferenceSample>,
    encoder: Sub<EncoderSample>,
    plant: Sub<PlantState>,
    health: Sub<Health>,
    events: Sub<EventLog>,
    run: Sub<RunControl>,
}

/// The recording while it can be written; see the module documentation.
struct Sink {
    rec: Option<SplitRecorder>,
    /// The first write error, once a write failed.
    failed: Option<RecorderError>,
    /// Messages handed to the recording (until the failure).
    written: u64,
    /// Messages not recorded: the one whose write failed and every one since.
    lost: u64,
    /// The first file (`--out`).
    out: PathBuf,
}

impl Sink {
    /// Writes with `f` while the recording works; counts a lost message after a failure.
    fn put(&mut self, f: impl FnOnce(&mut SplitRecorder) -> Result<(), RecorderError>) {
        let Some(rec) = self.rec.as_mut() else {
            self.lost += 1;
            return;
        };
        match f(rec) {
            Ok(()) => self.written = rec.total_messages(),
            Err(e) => self.fail(e),
        }
    }

    /// Ends the recording after the write error `e`: logged once, nothing written after it.
    fn fail(&mut self, e: RecorderError) {
        let Some(rec) = self.rec.take() else {
            return;
        };
        self.lost += 1;
        tracing::error!(
            "{e}; recording stopped after {} messages, the run goes on without it: {} file(s) from {} to {} keep what reached the disk (`polyknee plot` and `polyknee replay` read them up to the failure)",
            self.written,
            rec.part() + 1,
            self.out.display(),
            rec.path().display()
        );
        // no summary or footer after a failed write (dropping would try to write them): the
        // file ends where the disk stopped taking bytes, and the reader stops there
        std::mem::forget(rec);
        self.failed = Some(e);
    }

    /// Chunks flushed so far (0 once failed).
    fn flushes(&self) -> u64 {
        self.rec.as_ref().map_or(0, SplitRecorder::flushes)
    }

    /// Uncompressed bytes of the open chunk (0 once failed).
    fn open_chunk_bytes(&self) -> u64 {
        self.rec.as_ref().map_or(0, SplitRecorder::open_chunk_bytes)
    }

    /// Closes the open chunk.
    fn flush(&mut self) {
        self.put(SplitRecorder::flush);
    }
}

/// What the drains have seen.
struct Progress {
    /// Highest motor-state tick written.
    motor_tick: u64,
    motor_clock: InputClock,
    encoder_clock: InputClock,
    health: Vec<Health>,
}

impl Taps {
    fn open(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let (d, n, buf) = (&ctx.domain, &ctx.node, topics::RECORDER_BUFFER);
        Ok(Self {
            motor_state: d.subscriber(n, &topics::MOTOR_STATE, buf)?,
            motor_command: d.subscriber(n, &topics::MOTOR_COMMAND, buf)?,
            status: d.subscriber(n, &topics::CONTROLLER_STATUS, buf)?,
            reference: d.subscriber(n, &topics::REFERENCE, buf)?,
            encoder: d.subscriber(n, &topics::ENCODER, buf)?,
            plant: d.subscriber(n, &topics::PLANT_STATE, buf)?,
            health: d.subscriber(n, &topics::HEALTH, 256)?,
            events: d.subscriber(n, &topics::EVENTS, topics::EVENTS.max_buffer)?,
            run: d.subscriber(n, &topics::RUN_CONTROL, 16)?,
        })
    }

    fn consume_events(&self) {
        self.motor_state.consume_events();
        self.motor_command.consume_events();
        self.status.consume_events();
        self.reference.consume_events();
        self.encoder.consume_events();
        self.plant.consume_events();
        self.health.consume_events();
        self.events.consume_events();
        self.run.consume_events();
    }

    /// Writes everything queued, in the order of the module documentation.
    fn drain(&self, rec: &mut Sink, p: &mut Progress) -> Result<(), ServiceError> {
        let mut motor_tick = p.motor_tick;
        let clock = &mut p.motor_clock;
        data(&self.motor_state, rec, |s, now| {
            motor_tick = motor_tick.max(s.header.tick);
            clock.on_sample(s.header.stamp_ns, now);
        })?;
        p.motor_tick = motor_tick;
        data(&self.motor_command, rec, |_, _| {})?;
        data(&self.status, rec, |_, _| {})?;
        data(&self.reference, rec, |_, _| {})?;
        let clock = &mut p.encoder_clock;
        data(&self.encoder, rec, |s, now| {
            clock.on_sample(s.header.stamp_ns, now);
        })?;
        data(&self.plant, rec, |_, _| {})?;
        // heartbeats of several publishers: write them in stamp order
        p.health.clear();
        self.health.drain(|h| p.health.push(h))?;
        p.health.sort_by_key(|h| h.header.stamp_ns);
        for h in &p.health {
            rec.put(|w| w.write_health(h));
        }
        self.events.drain(|e| rec.put(|w| w.write_event(&e)))?;
        self.run.drain(|r| rec.put(|w| w.write(&r)))?;
        Ok(())
    }
}

/// Drains one data topic: each sample and its receive age; `seen(sample, receive_ns)` after.
fn data<T>(sub: &Sub<T>, rec: &mut Sink, mut seen: impl FnMut(&T, u64)) -> Result<(), ServiceError>
where
    T: Recorded + std::fmt::Debug + ZeroCopySend + Copy + 'static,
{
    sub.drain(|s| {
        let now = now_ns();
        let h = *s.header();
        rec.put(|w| {
            w.write(&s)
                .and_then(|_| w.note_receive_age(T::TOPIC, h.tick, h.stamp_ns, now))
        });
        seen(&s, now);
    })?;
    Ok(())
}

/// The recording at `out` as the profile's `[recorder]` section says.
fn create(out: &Path, p: &Profile, info: &ProfileInfo) -> Result<SplitRecorder, ServiceError> {
    let r = &p.recorder;
    let options = WriterOptions {
        chunk_kib: r.chunk_kib,
        index: r.index,
    };
    let policy = SplitPolicy {
        split_bytes: r.split_mib.saturating_mul(1 << 20),
        split_ns: r.split_ns(),
        max_total_bytes: r.max_total_mib.saturating_mul(1 << 20),
    };
    SplitRecorder::create(out, &options, info, policy).map_err(model)
}

/// Logs what the budget removed since the last call.
fn log_pruned(rec: &mut SplitRecorder, max_total_mib: u64) {
    let pruned = rec.take_pruned();
    for p in pruned.removed {
        tracing::info!(
            "recorder: removed {} (recorder.max_total_mib = {max_total_mib})",
            p.display()
        );
    }
    for (p, e) in pruned.failed {
        tracing::warn!("recorder: cannot remove {}: {e}", p.display());
    }
}

/// Runs the recorder until STOP or a signal; the file is finished on every way out but a
/// write error, which ends the recording (not the run) and is returned at the end.
pub fn run(args: &RecorderArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::Recorder, &args.service)?;
    let taps = Taps::open(&ctx)?;
    let info = profile_info(&ctx.profile, ctx.profile.run.lockstep);
    let mut rec = Sink {
        rec: Some(create(&args.out, &ctx.profile, &info)?),
        failed: None,
        written: 0,
        lost: 0,
        out: args.out.clone(),
    };
    tracing::info!(
        "recorder: recording domain `{}` into {}",
        ctx.domain.prefix,
        args.out.display()
    );
    let period = Duration::from_nanos(ctx.profile.run.period_ns());
    let mut p = Progress {
        motor_tick: 0,
        motor_clock: InputClock::new(&topics::MOTOR_STATE, period),
        encoder_clock: InputClock::new(&topics::ENCODER, period),
        health: Vec::new(),
    };
    let start =
        ctx.wait_for_start_with(Duration::from_millis(10), || taps.drain(&mut rec, &mut p))?;
    if let Some(start) = start {
        let mut m = profile_info(&ctx.profile, start.lockstep == 1).metadata();
        m.insert("start_ns".into(), start.start_ns.to_string());
        m.insert("end_tick".into(), start.end_tick.to_string());
        rec.put(|w| w.write_metadata(&m));
        record(&mut ctx, &taps, &mut rec, &mut p, start.lockstep == 1)?;
    }
    taps.drain(&mut rec, &mut p)?;
    (ctx.counters.published, ctx.counters.faults) = (rec.written, rec.lost);
    ctx.send_health(p.motor_tick, service_state::STOPPING);
    let Some(mut split) = rec.rec.take() else {
        let lost = rec.lost;
        return Err(rec.failed.map_or_else(
            || ServiceError::Model("recorder: the recording failed".into()),
            |e| ServiceError::Model(format!("{e} ({lost} messages not recorded)")),
        ));
    };
    let (files, last) = (split.part() + 1, split.path().to_path_buf());
    log_pruned(&mut split, ctx.profile.recorder.max_total_mib);
    let total = split.finish().map_err(model)?;
    tracing::info!(
        "recorder: {total} messages in {files} file(s) from {} to {}",
        args.out.display(),
        last.display()
    );
    Ok(())
}

/// The running loop: wait on every topic, drain, acknowledge, until STOP or a signal.
fn record(
    ctx: &mut ServiceContext,
    taps: &Taps,
    rec: &mut Sink,
    p: &mut Progress,
    lockstep: bool,
) -> Result<(), ServiceError> {
    let ws = ipc::waitset()?;
    let ctl = ctx.run_control();
    let listeners = [
        taps.motor_state.listener(),
        taps.motor_command.listener(),
        taps.status.listener(),
        taps.reference.listener(),
        taps.encoder.listener(),
        taps.plant.listener(),
        taps.health.listener(),
        taps.events.listener(),
        taps.run.listener(),
        ctl.listener(),
    ];
    let _guards = ipc::attach_all(&ws, &listeners)?;
    let max_chunk_age_ns = (ctx.profile.recorder.chunk_s * 1e9) as u64;
    let max_total_mib = ctx.profile.recorder.max_total_mib;
    let mut pace = Pace::new(lockstep, max_chunk_age_ns, rec.flushes(), now_ns());
    loop {
        taps.consume_events();
        ctl.consume_events();
        taps.drain(rec, p)?;
        (ctx.counters.published, ctx.counters.faults) = (rec.written, rec.lost);
        ctx.counters.inputs = [p.motor_clock.health(), p.encoder_clock.health()];
        let now = now_ns();
        let a = pace.pass(now, p.motor_tick, rec.flushes(), rec.open_chunk_bytes());
        if let Some(tick) = a.ack_tick {
            ctx.send_health(tick, service_state::RUNNING);
        }
        ctx.heartbeat(p.motor_tick, service_state::RUNNING);
        if a.check_pruned
            && let Some(split) = rec.rec.as_mut()
        {
            log_pruned(split, max_total_mib);
        }
        if a.flush {
            rec.flush();
        }
        if ctx.should_stop() {
            return Ok(());
        }
        // real time: a few periods' samples per wake-up, not one wake-up per sample
        let coalesce_ns = pace.coalesce_ns(now, now_ns());
        if coalesce_ns > 0 {
            std::thread::sleep(Duration::from_nanos(coalesce_ns));
        }
        if !ipc::wait(&ws, Duration::from_millis(100))? {
            return Ok(());
        }
    }
}
