//! `polyknee run`: start the graph in order, record every tick, stop cleanly, report.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use polyknee_common::clock::now_ns;
use polyknee_common::ipc::{self, Domain, Sub};
use polyknee_common::msg::{
    ControllerStatus, EncoderSample, EventLog, Header, Health, MotorState, PlantState,
    ReferenceSample, RunControl, ServiceId, drive_state, event_level, run_command, service_state,
};
use polyknee_common::profile::{Arming, Profile, RestartPolicy};
use polyknee_common::topics;

use crate::graph::{self, ServiceProcess};
use crate::record::{Row, RunFacts, Summary};

/// What `polyknee run` was asked to do.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Validated profile (with `--duration`, `--lockstep` and `--set` applied).
    pub profile: Profile,
    /// Where the services' logs and the resolved profile go.
    pub work_dir: PathBuf,
    /// Print progress to stderr.
    pub progress: bool,
    /// Record the run with polyknee-recorder into this MCAP file (`None`: no recorder).
    pub record: Option<PathBuf>,
}

/// What a finished run produced.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// One row per control period.
    pub rows: Vec<Row>,
    /// The summary.
    pub summary: Summary,
    /// Supervisor event log (start, ready, stop, forced stops).
    pub events: Vec<String>,
}

/// Joins the samples of each tick into a [`Row`] (the supervisor's live recorder; also used to
/// turn an MCAP recording back into rows).
pub(crate) struct Recorder {
    pub(crate) enc: BTreeMap<u64, EncoderSample>,
    pub(crate) reference: BTreeMap<u64, ReferenceSample>,
    pub(crate) status: BTreeMap<u64, ControllerStatus>,
    pub(crate) motor: BTreeMap<u64, MotorState>,
    pub(crate) plant: BTreeMap<u64, PlantState>,
    pub(crate) rows: Vec<Row>,
    pub(crate) next_tick: u64,
    pub(crate) period_s: f64,
}

fn latest_le<T: Copy>(m: &BTreeMap<u64, T>, k: u64) -> Option<T> {
    m.range(..=k).next_back().map(|(_, v)| *v)
}

impl Recorder {
    /// An empty recorder for a control period of `period_s`.
    pub(crate) fn new(period_s: f64) -> Self {
        Self {
            enc: BTreeMap::new(),
            reference: BTreeMap::new(),
            status: BTreeMap::new(),
            motor: BTreeMap::new(),
            plant: BTreeMap::new(),
            rows: Vec::new(),
            next_tick: 0,
            period_s,
        }
    }

    /// Turns every tick up to `upto` into a row (ticks without encoder, reference or status
    /// sample are skipped: nothing was controlled there).
    pub(crate) fn finalize(&mut self, upto: u64) {
        while self.next_tick <= upto {
            let k = self.next_tick;
            if let (Some(e), Some(r), Some(s)) = (
                self.enc.get(&k),
                self.reference.get(&k),
                self.status.get(&k),
            ) {
                let m = latest_le(&self.motor, k);
                let p = latest_le(&self.plant, k);
                self.rows.push(Row::from_samples(
                    k as f64 * self.period_s,
                    e,
                    r,
                    s,
                    m.as_ref(),
                    p.as_ref(),
                ));
            }
            self.next_tick += 1;
        }
        let keep = upto.saturating_sub(64);
        self.enc = self.enc.split_off(&keep);
        self.reference = self.reference.split_off(&keep);
        self.status = self.status.split_off(&keep);
        self.motor = self.motor.split_off(&keep);
        self.plant = self.plant.split_off(&keep);
    }
}

struct Taps {
    enc: Sub<EncoderSample>,
    reference: Sub<ReferenceSample>,
    status: Sub<ControllerStatus>,
    motor: Sub<MotorState>,
    plant: Sub<PlantState>,
    health: Sub<Health>,
}

impl Taps {
    fn drain(&self, rec: &mut Recorder, health: &mut HashMap<u32, Health>) -> Result<(), String> {
        let e = |e: ipc::IpcError| e.to_string();
        // order matters for lockstep: the chain publishes plant k → encoder k → reference k →
        // status k → motor k (→ plant k+1). Draining from the last stage back to the first means
        // that once motor k has been taken, every earlier stage's tick k was already published
        // and is taken by the drains that follow (the reverse order races: the whole chain can
        // complete a tick between draining the plant and draining the motor)
        self.motor
            .drain(|s| {
                rec.motor.insert(s.header.tick, s);
            })
            .map_err(e)?;
        self.status
            .drain(|s| {
                rec.status.insert(s.header.tick, s);
            })
            .map_err(e)?;
        self.reference
            .drain(|s| {
                rec.reference.insert(s.header.tick, s);
            })
            .map_err(e)?;
        self.enc
            .drain(|s| {
                rec.enc.insert(s.header.tick, s);
            })
            .map_err(e)?;
        self.plant
            .drain(|s| {
                rec.plant.insert(s.header.tick, s);
            })
            .map_err(e)?;
        self.health
            .drain(|h| {
                health.insert(h.service, h);
            })
            .map_err(e)?;
        Ok(())
    }
}

fn control(
    command: u32,
    lockstep: bool,
    start_ns: u64,
    end_tick: u64,
    ack: u64,
    armed: bool,
) -> RunControl {
    RunControl {
        header: Header::default(),
        command,
        lockstep: u32::from(lockstep),
        start_ns,
        end_tick,
        ack_tick: ack,
        armed: u32::from(armed),
        reserved: 0,
    }
}

/// Runs the graph of `opts.profile`; returns rows and summary. Nothing is left running and the
/// domain's shared memory is removed, also on error and on Ctrl-C.
pub fn run(opts: &RunOptions) -> Result<RunOutcome, String> {
    let profile = &opts.profile;
    polyknee_common::signals::install();
    ipc::init_iceoryx_logging();
    let domain = Domain::from_env_or(&profile.run.domain).map_err(|e| e.to_string())?;
    let cleaned = domain.cleanup_dead_nodes();
    let mut events = Vec::new();
    if !cleaned.is_empty() {
        events.push(format!(
            "cleaned stale resources of dead nodes: {}",
            cleaned.join(", ")
        ));
    }
    if let Some(alive) = alive_nodes(&domain) {
        return Err(format!(
            "domain `{}` is in use by running processes ({alive}); stop them, or run in another domain with --domain NAME or {}",
            domain.prefix,
            ipc::DOMAIN_ENV
        ));
    }
    std::fs::create_dir_all(&opts.work_dir)
        .map_err(|e| format!("cannot create `{}`: {e}", opts.work_dir.display()))?;
    let resolved = opts.work_dir.join("profile.resolved.toml");
    profile
        .write(&resolved)
        .map_err(|e| format!("cannot write `{}`: {e}", resolved.display()))?;

    let mut procs: Vec<ServiceProcess> = Vec::new();
    let result = run_inner(opts, &domain, &resolved, &mut procs, &mut events);
    // stop everything, whatever happened
    let grace = if result.is_ok() {
        Duration::from_secs(3)
    } else {
        Duration::ZERO
    };
    let notes = graph::stop_all(&mut procs, grace);
    events.extend(notes);
    let cleaned = domain.cleanup_dead_nodes();
    if !cleaned.is_empty() {
        events.push(format!("cleaned after stop: {}", cleaned.join(", ")));
    }
    let outcome = result;
    // the supervisor's own ports are dropped inside run_inner; remove what is left
    let removed = domain.remove_files();
    if removed > 0 {
        events.push(format!(
            "removed {removed} shared-memory files of domain `{}`",
            domain.prefix
        ));
    }
    outcome.map(|(rows, summary)| RunOutcome {
        rows,
        summary,
        events,
    })
}

/// Names of the live nodes of `domain`, if any.
pub fn alive_nodes(domain: &Domain) -> Option<String> {
    let names: Vec<String> = domain.live_nodes().into_iter().map(|(_, n)| n).collect();
    if names.is_empty() {
        None
    } else {
        Some(names.join(", "))
    }
}

fn graph_of(opts: &RunOptions) -> Vec<ServiceId> {
    ServiceId::ALL
        .into_iter()
        .filter(|s| *s != ServiceId::PlantSim || opts.profile.services.plant_sim)
        .filter(|s| *s != ServiceId::Recorder || opts.record.is_some())
        .collect()
}

/// Starts `id`: the recorder gets its output file (a restarted one a file of its own, so the
/// first recording is kept), a restarted plant-sim the leg's last rod length.
fn spawn(
    id: ServiceId,
    opts: &RunOptions,
    resolved: &std::path::Path,
    domain: &Domain,
    restart: usize,
    env: &[(&str, String)],
) -> Result<ServiceProcess, String> {
    let mut args = Vec::new();
    if let (ServiceId::Recorder, Some(path)) = (id, &opts.record) {
        let out = if restart == 0 {
            path.clone()
        } else {
            path.with_extension(format!("restart{restart}.mcap"))
        };
        args = vec!["--out".to_string(), out.display().to_string()];
    }
    graph::spawn_with(id, resolved, &domain.prefix, &opts.work_dir, &args, env)
}

fn run_inner(
    opts: &RunOptions,
    domain: &Domain,
    resolved: &std::path::Path,
    procs: &mut Vec<ServiceProcess>,
    events: &mut Vec<String>,
) -> Result<(Vec<Row>, Summary), String> {
    let profile = &opts.profile;
    let lockstep = profile.run.lockstep;
    let e = |e: ipc::IpcError| e.to_string();
    let node = domain.node("polyknee-supervisor").map_err(e)?;
    let buf = topics::RECORDER_BUFFER;
    let taps = Taps {
        enc: domain.subscriber(&node, &topics::ENCODER, buf).map_err(e)?,
        reference: domain
            .subscriber(&node, &topics::REFERENCE, buf)
            .map_err(e)?,
        status: domain
            .subscriber(&node, &topics::CONTROLLER_STATUS, buf)
            .map_err(e)?,
        motor: domain
            .subscriber(&node, &topics::MOTOR_STATE, buf)
            .map_err(e)?,
        plant: domain
            .subscriber(&node, &topics::PLANT_STATE, buf)
            .map_err(e)?,
        health: domain.subscriber(&node, &topics::HEALTH, 256).map_err(e)?,
    };
    let mut run_ctl = domain.publisher(&node, &topics::RUN_CONTROL).map_err(e)?;
    let mut event_pub = domain.publisher(&node, &topics::EVENTS).map_err(e)?;
    let mut events_sent = 0usize;
    let end_tick = profile.run.end_tick();
    run_ctl
        .publish(control(run_command::WAIT, lockstep, 0, end_tick, 0, false))
        .map_err(e)?;

    let mut rec = Recorder::new(profile.run.period_s());
    let mut health: HashMap<u32, Health> = HashMap::new();
    let t_wall = Instant::now();

    // ordered start: each service must be READY before the next starts
    for id in graph_of(opts) {
        procs.push(spawn(id, opts, resolved, domain, 0, &[])?);
        let t0 = Instant::now();
        loop {
            taps.drain(&mut rec, &mut health)?;
            if health
                .get(&(id as u32))
                .is_some_and(|h| h.state == service_state::READY)
            {
                events.push(format!(
                    "{} ready after {:.0} ms",
                    id.name(),
                    t0.elapsed().as_secs_f64() * 1e3
                ));
                break;
            }
            if let Some(p) = procs.last_mut()
                && let Some(status) = p.exited()
            {
                return Err(format!(
                    "{} exited during start-up ({status}); its log `{}` ends with:\n{}",
                    id.name(),
                    p.log.display(),
                    p.log_tail(8)
                ));
            }
            if t0.elapsed() > Duration::from_secs(20) {
                return Err(format!(
                    "{} did not become ready within 20 s; see `{}`",
                    id.name(),
                    opts.work_dir.display()
                ));
            }
            if polyknee_common::signals::stop_requested() {
                return Err("interrupted during start-up".into());
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    // every service is READY: in `auto` the graph is armed now; in `manual` on `polyknee arm`
    let manual = profile.run.arming == Arming::Manual;
    let mut arm_requested = !manual;
    let mut armed = arm_requested;
    let arm_sub = domain.subscriber(&node, &topics::ARM, 16).map_err(e)?;
    if manual {
        events.push("arming is manual: the motor holds until `polyknee arm`".into());
        tracing::warn!(
            "arming is manual: the motor holds until `polyknee arm --domain {}`",
            domain.prefix
        );
    }
    let start_ns = now_ns() + 20_000_000;
    run_ctl
        .publish(control(
            run_command::START,
            lockstep,
            start_ns,
            end_tick,
            0,
            armed,
        ))
        .map_err(e)?;
    events.push(format!(
        "started {} ({}, {} Hz, {} s)",
        profile.name,
        if lockstep { "lockstep" } else { "real time" },
        profile.run.rate_hz,
        profile.run.duration_s
    ));
    let t_run = Instant::now();
    let mut last_ack = 0u64;
    let mut last_progress = Instant::now();
    let mut interrupted = false;
    let mut restart_times: HashMap<u32, Vec<Instant>> = HashMap::new();
    let mut last_start_sent = Instant::now();
    let mut carried: HashMap<u32, (u64, u64)> = HashMap::new();
    let mut restarts: std::collections::BTreeMap<String, u64> = std::collections::BTreeMap::new();
    loop {
        taps.drain(&mut rec, &mut health)?;
        let done = if lockstep {
            // tick k is complete once the motor (last in the chain) has answered it
            if let Some((&k, _)) = rec.motor.iter().next_back() {
                rec.finalize(k.min(end_tick));
            }
            rec.next_tick > end_tick
        } else {
            if let Some((&k, _)) = rec.enc.iter().next_back() {
                rec.finalize(k.saturating_sub(5));
            }
            now_ns() >= start_ns + (profile.run.duration_s * 1e9) as u64
        };
        arm_sub
            .drain(|r| {
                arm_requested = r.arm == 1;
            })
            .map_err(e)?;
        // armed while requested and every service of the graph is up (READY or RUNNING)
        let all_up = graph_of(opts).into_iter().all(|id| {
            health.get(&(id as u32)).is_some_and(|h| {
                h.state == service_state::READY
                    || h.state == service_state::RUNNING
                    || h.state == service_state::DONE
            })
        });
        let now_armed = arm_requested && all_up;
        if now_armed != armed {
            armed = now_armed;
            events.push(format!(
                "graph {} at t = {:.3} s",
                if armed { "armed" } else { "disarmed" },
                rec.rows.last().map_or(0.0, |r| r.t_s)
            ));
            last_start_sent = Instant::now() - Duration::from_secs(1);
        }
        // the recorder process must keep up too: its heartbeat's tick is what it has written
        let ack = match health.get(&(ServiceId::Recorder as u32)) {
            Some(h) if opts.record.is_some() && lockstep => {
                rec.next_tick.saturating_sub(1).min(h.header.tick)
            }
            _ => rec.next_tick.saturating_sub(1),
        };
        // the event log goes to the recorder too
        for line in &events[events_sent..] {
            let level = if line.starts_with("WARNING") {
                event_level::WARNING
            } else {
                event_level::INFO
            };
            let _ = event_pub.publish(EventLog::new(level, line));
        }
        events_sent = events.len();
        // lockstep flow control, and a periodic repeat so that a restarted service sees START
        // (history reaches a new subscriber only with the publisher's next send)
        if (lockstep && ack >= last_ack + 32)
            || last_start_sent.elapsed() > Duration::from_millis(50)
        {
            last_start_sent = Instant::now();
            run_ctl
                .publish(control(
                    run_command::START,
                    lockstep,
                    start_ns,
                    end_tick,
                    ack,
                    armed,
                ))
                .map_err(e)?;
            last_ack = ack;
        }
        if opts.progress && last_progress.elapsed() > Duration::from_millis(250) {
            last_progress = Instant::now();
            let t = rec.rows.last().map_or(0.0, |r| r.t_s);
            let err = rec.rows.last().map_or(0.0, |r| r.error_deg);
            eprint!(
                "\r  t = {t:7.2} s / {:.1} s   knee error {err:+.3} deg   wall {:.1} s   ",
                profile.run.duration_s,
                t_run.elapsed().as_secs_f64()
            );
            let _ = std::io::stderr().flush();
        }
        if done {
            break;
        }
        if polyknee_common::signals::stop_requested() {
            interrupted = true;
            events.push("interrupted (Ctrl-C): stopping".into());
            break;
        }
        for p in procs.iter_mut() {
            let Some((status, success)) = p.exit_status() else {
                continue;
            };
            let id = p.id;
            let sup = &profile.supervisor;
            let allowed = match sup.policy(id) {
                RestartPolicy::Never => false,
                RestartPolicy::OnFailure => !success,
                RestartPolicy::Always => true,
            };
            let history = restart_times.entry(id as u32).or_default();
            history.retain(|t: &Instant| t.elapsed().as_secs_f64() < sup.window_s);
            if !allowed || history.len() as u64 >= sup.max_restarts {
                return Err(format!(
                    "{} died during the run ({status}){}; its log `{}` ends with:\n{}",
                    id.name(),
                    if allowed {
                        format!(
                            ", {} restarts within {} s already",
                            history.len(),
                            sup.window_s
                        )
                    } else {
                        format!(" and its restart policy is {:?}", sup.policy(id))
                    },
                    p.log.display(),
                    p.log_tail(8)
                ));
            }
            let backoff = Duration::from_millis(sup.backoff_ms << history.len().min(10));
            let cleaned = domain.cleanup_dead_nodes();
            events.push(format!(
                "{} died ({status}) at t = {:.3} s; cleaned {} dead node(s); restart {} of {} after {backoff:?}",
                id.name(),
                rec.rows.last().map_or(0.0, |r| r.t_s),
                cleaned.len(),
                history.len() + 1,
                sup.max_restarts
            ));
            // the dead instance's counters stay in the totals
            if let Some(h) = health.remove(&(id as u32)) {
                let c = carried.entry(id as u32).or_insert((0, 0));
                c.0 += h.deadline_misses;
                c.1 += h.faults;
            }
            std::thread::sleep(backoff);
            // a new plant-sim resumes the leg where the dead one left it
            let env: Vec<(&str, String)> =
                match rec.plant.values().max_by_key(|st| st.header.stamp_ns) {
                    Some(st) if id == ServiceId::PlantSim => {
                        vec![(
                            polyknee_plant_sim::shell::RESUME_ROD_ENV,
                            st.rod_mm.to_string(),
                        )]
                    }
                    _ => Vec::new(),
                };
            let n = restarts.get(id.name()).copied().unwrap_or(0) as usize + 1;
            *p = spawn(id, opts, resolved, domain, n, &env)?;
            history.push(Instant::now());
            *restarts.entry(id.name().to_string()).or_default() += 1;
        }
        std::thread::sleep(Duration::from_micros(if lockstep { 200 } else { 2000 }));
    }
    if opts.progress {
        eprintln!();
    }
    let wall_s = t_run.elapsed().as_secs_f64();
    // counters as of the end of the run (holds during the shutdown are not misses)
    let carry = |id: u32, pick: fn(&(u64, u64)) -> u64| carried.get(&id).map_or(0, pick);
    let deadline_misses_by_service: std::collections::BTreeMap<String, u64> = health
        .values()
        .filter_map(|h| {
            ServiceId::from_u32(h.service).map(|id| {
                (
                    id.name().to_string(),
                    h.deadline_misses + carry(h.service, |c| c.0),
                )
            })
        })
        .collect();
    run_ctl
        .publish(control(
            run_command::STOP,
            lockstep,
            start_ns,
            end_tick,
            rec.next_tick,
            false,
        ))
        .map_err(e)?;
    events.push(format!(
        "stop sent after {:.2} s",
        t_wall.elapsed().as_secs_f64()
    ));
    // let the services see STOP and leave on their own
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) && procs.iter_mut().any(|p| p.exited().is_none()) {
        let _ = taps.drain(&mut rec, &mut health);
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = taps.drain(&mut rec, &mut health);
    if !lockstep {
        rec.finalize(rec.enc.keys().next_back().copied().unwrap_or(0));
    }
    let faults_by_service: std::collections::BTreeMap<String, u64> = health
        .values()
        .filter_map(|h| {
            ServiceId::from_u32(h.service)
                .map(|id| (id.name().to_string(), h.faults + carry(h.service, |c| c.1)))
        })
        .collect();
    let rejected_commands = health
        .get(&(ServiceId::Motor as u32))
        .map_or(0, |h| h.faults);
    let inputs: Vec<crate::record::InputTiming> = health
        .values()
        .filter_map(|h| ServiceId::from_u32(h.service).map(|id| (id, h)))
        .flat_map(|(id, h)| {
            h.inputs
                .iter()
                .filter_map(move |i| crate::record::InputTiming::from_health(id.name(), i))
        })
        .collect();
    // ordered shutdown: the motor service's last word must be a commanded hold (or a disabled
    // drive), whether it left on STOP or at the end of the run
    let last_motor = rec
        .motor
        .values()
        .max_by_key(|m| m.header.stamp_ns)
        .copied();
    let shutdown_hold_confirmed = match last_motor {
        Some(m) if matches!(m.drive_state, drive_state::HOLDING | drive_state::DISABLED) => {
            events.push(format!(
                "actuator commanded to hold: last motor state {} (speed {:.1} rpm, ramping to 0 at the acceleration limit)",
                if m.drive_state == drive_state::HOLDING {
                    "HOLDING"
                } else {
                    "DISABLED"
                },
                m.speed_rpm
            ));
            true
        }
        Some(m) => {
            events.push(format!(
                "WARNING: the motor's last state was drive state {} at {:.1} rpm, not a hold",
                m.drive_state, m.speed_rpm
            ));
            false
        }
        None => {
            events.push("WARNING: no motor state at the end of the run: hold not confirmed".into());
            false
        }
    };
    let mut rows = std::mem::take(&mut rec.rows);
    if !lockstep {
        let limit = profile.run.duration_s + 1e-9;
        rows.retain(|r| r.t_s <= limit);
    }
    let facts = RunFacts {
        mode: if lockstep { "lockstep" } else { "real-time" }.into(),
        deadline_misses_by_service,
        rejected_commands,
        faults_by_service,
        restarts_by_service: restarts,
        inputs,
        shutdown_hold_confirmed,
        wall_s,
    };
    let summary = Summary::new(profile, &rows, facts);
    if interrupted {
        events.push(format!("recorded {} rows before the interrupt", rows.len()));
    }
    Ok((rows, summary))
}
