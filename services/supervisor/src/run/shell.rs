//! The shell of `polyknee run`: the supervisor's ports, the service processes and the clock.
//! It moves samples, reads the clock and does what the core says; every decision is
//! [`SupervisorCore`]'s.

use std::io::{IsTerminal, Write};
use std::path::Path;
use std::time::Duration;

use iceoryx2::prelude::{Node, ipc as iox};
use polyknee_common::msg::{
    ArmRequest, ControllerStatus, EncoderSample, EventLog, Health, MotorState, PlantState,
    ReferenceSample, RunControl, ServiceId, event_level,
};
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc::{Domain, IpcError, Pub, Sub};
use polyknee_runtime::operator::OperatorServer;

use super::sink::RowSink;
use super::{CsvReport, RunError, RunOptions, spawn};
use crate::graph::ServiceProcess;
use crate::record::{Row, Summary};
use crate::supervise::{Action, Event, Failure, Phase, SupervisorCore};
use polyknee_runlog::Recorder;

/// The supervisor's subscribers of the recorded topics and of the heartbeats.
struct Taps {
    enc: Sub<EncoderSample>,
    reference: Sub<ReferenceSample>,
    status: Sub<ControllerStatus>,
    motor: Sub<MotorState>,
    plant: Sub<PlantState>,
    health: Sub<Health>,
}

impl Taps {
    fn open(domain: &Domain, node: &Node<iox::Service>) -> Result<Self, IpcError> {
        let buf = topics::RECORDER_BUFFER;
        Ok(Self {
            enc: domain.subscriber(node, &topics::ENCODER, buf)?,
            reference: domain.subscriber(node, &topics::REFERENCE, buf)?,
            status: domain.subscriber(node, &topics::CONTROLLER_STATUS, buf)?,
            motor: domain.subscriber(node, &topics::MOTOR_STATE, buf)?,
            plant: domain.subscriber(node, &topics::PLANT_STATE, buf)?,
            health: domain.subscriber(node, &topics::HEALTH, 256)?,
        })
    }

    /// Takes every waiting sample into `rec` and every heartbeat into `health`.
    fn drain(&self, rec: &mut Recorder, health: &mut Vec<Health>) -> Result<(), IpcError> {
        // order matters for lockstep: the chain publishes plant k → encoder k → reference k →
        // status k → motor k (→ plant k+1). Draining from the last stage back to the first means
        // that once motor k has been taken, every earlier stage's tick k was already published
        // and is taken by the drains that follow (the reverse order races: the whole chain can
        // complete a tick between draining the plant and draining the motor)
        self.motor.drain(|s| {
            rec.motor.insert(s.header.tick, s);
        })?;
        self.status.drain(|s| {
            rec.status.insert(s.header.tick, s);
        })?;
        self.reference.drain(|s| {
            rec.reference.insert(s.header.tick, s);
        })?;
        self.enc.drain(|s| {
            rec.enc.insert(s.header.tick, s);
        })?;
        self.plant.drain(|s| {
            rec.plant.insert(s.header.tick, s);
        })?;
        self.health.drain(|h| health.push(h))?;
        Ok(())
    }
}

/// The supervisor's side of one run: ports, the joined rows, what was reported to the core.
pub(super) struct Shell<'a> {
    opts: &'a RunOptions,
    domain: &'a Domain,
    resolved: &'a Path,
    taps: Taps,
    arm: Sub<ArmRequest>,
    /// `polyknee arm`/`disarm`/`stop`, acknowledged; its request event is the pass's wait.
    operator: OperatorServer,
    run_ctl: Pub<RunControl>,
    event_pub: Pub<EventLog>,
    events_sent: usize,
    rec: Recorder,
    /// Where the joined rows go (summary figures, CSV, kept rows).
    sink: RowSink,
    /// Services whose current process's exit the core was told of.
    reported: Vec<ServiceId>,
    /// The progress line is drawn: asked for, and stderr is a terminal (a journal or a file
    /// gets no `\r` updates).
    progress: bool,
    last_progress_ns: u64,
    /// The recorder's write failure was reported (its heartbeat's `faults` went above 0).
    recording_failed: bool,
    /// Event-log lines found by a pass, logged by the next [`Shell::act`].
    notes: Vec<String>,
    // dropped last: the ports above belong to it
    _node: Node<iox::Service>,
}

impl<'a> Shell<'a> {
    /// Opens the supervisor's node and ports in `domain`.
    pub(super) fn open(
        opts: &'a RunOptions,
        domain: &'a Domain,
        resolved: &'a Path,
    ) -> Result<Self, RunError> {
        let node = domain.node("polyknee-supervisor")?;
        Ok(Self {
            opts,
            domain,
            resolved,
            taps: Taps::open(domain, &node)?,
            arm: domain.subscriber(&node, &topics::ARM, 16)?,
            operator: OperatorServer::open(domain, &node)?,
            run_ctl: domain.publisher(&node, &topics::RUN_CONTROL)?,
            event_pub: domain.publisher(&node, &topics::EVENTS)?,
            events_sent: 0,
            rec: Recorder::new(opts.profile.run.period_s()),
            sink: RowSink::open(opts)?,
            reported: Vec::new(),
            progress: opts.progress && std::io::stderr().is_terminal(),
            last_progress_ns: 0,
            recording_failed: false,
            notes: Vec::new(),
            _node: node,
        })
    }

    /// Does what the core asks, in order, until it asks nothing more; `true` once the stop
    /// sequence is over ([`Action::Finish`]).
    pub(super) fn act(
        &mut self,
        core: &mut SupervisorCore,
        procs: &mut Vec<ServiceProcess>,
        events: &mut Vec<String>,
    ) -> Result<bool, RunError> {
        let mut finished = false;
        events.append(&mut self.notes);
        while let Some(action) = core.poll_action() {
            match action {
                Action::Spawn { id, instance } => {
                    let pid = self.spawn(id, instance, procs)?;
                    core.handle_event(now_ns(), Event::Spawned { id, pid });
                }
                Action::Send(rc) => self.run_ctl.publish(rc)?,
                Action::CleanDeadNodes { after } => {
                    let n = self.domain.cleanup_dead_nodes().len();
                    events.push(format!(
                        "cleaned {n} dead node(s) after {} died",
                        after.name()
                    ));
                }
                Action::Log(line) => events.push(line),
                Action::Warn(line) => tracing::warn!("{line}"),
                Action::Terminate(id) => {
                    if let Some(p) = procs.iter().find(|p| p.id == id) {
                        p.terminate();
                    }
                }
                Action::Kill(id) => {
                    if let Some(p) = procs.iter_mut().find(|p| p.id == id) {
                        p.kill();
                    }
                }
                Action::Finish => finished = true,
                Action::Fail(f) => return Err(self.failure(f, procs)),
            }
        }
        self.publish_events(events);
        Ok(finished)
    }

    /// Starts `instance` of `id` (replacing its dead predecessor); returns the pid.
    fn spawn(
        &mut self,
        id: ServiceId,
        instance: u64,
        procs: &mut Vec<ServiceProcess>,
    ) -> Result<u32, RunError> {
        // a new plant-sim resumes the leg where the dead one left it
        let env: Vec<(&str, String)> = match self.rec.last_plant() {
            Some(st) if id == ServiceId::PlantSim && instance > 0 => vec![(
                polyknee_plant_sim::shell::RESUME_ROD_ENV,
                st.rod_mm.to_string(),
            )],
            _ => Vec::new(),
        };
        let p = spawn(
            id,
            self.opts,
            self.resolved,
            self.domain,
            instance as usize,
            &env,
        )?;
        let pid = p.child.id();
        match procs.iter_mut().find(|q| q.id == id) {
            Some(slot) => *slot = p,
            None => procs.push(p),
        }
        self.reported.retain(|r| *r != id);
        Ok(pid)
    }

    /// The error of `f`, with the end of the service's log (and, for the recorder, whether
    /// the recording's directory takes writes: on a full disk its log is empty).
    fn failure(&self, f: Failure, procs: &[ServiceProcess]) -> RunError {
        let proc = f.service().and_then(|id| procs.iter().find(|p| p.id == id));
        let storage = match (f.service(), &self.opts.record) {
            (Some(ServiceId::Recorder), Some(path)) => unwritable(path)
                .map(|why| format!("; {why}"))
                .unwrap_or_default(),
            _ => String::new(),
        };
        let context = storage
            + &match (&f, proc) {
                (Failure::StartupTimeout { .. }, _) => {
                    format!("; see `{}`", self.opts.work_dir.display())
                }
                (Failure::Interrupted, _) | (_, None) => String::new(),
                (_, Some(p)) => format!(
                    "; its log `{}` ends with:\n{}",
                    p.log.display(),
                    p.log_tail(8)
                ),
            };
        RunError::Failed {
            failure: f,
            context,
        }
    }

    /// The event log goes to the recorder too.
    fn publish_events(&mut self, events: &[String]) {
        for line in events.iter().skip(self.events_sent) {
            let level = if line.starts_with("WARNING") {
                event_level::WARNING
            } else {
                event_level::INFO
            };
            let _ = self.event_pub.publish(EventLog::new(level, line));
        }
        self.events_sent = self.events_sent.max(events.len());
    }

    /// One pass: waits for the core's pass period, then feeds it what arrived, the time, a
    /// Ctrl-C and the processes that ended.
    pub(super) fn pass(
        &mut self,
        core: &mut SupervisorCore,
        procs: &mut [ServiceProcess],
    ) -> Result<(), RunError> {
        let mut wait_ns = core.poll_interval_ns();
        if let Some(due) = core.poll_timeout() {
            wait_ns = wait_ns.min(due.saturating_sub(now_ns()));
        }
        // an operator's request ends the wait at once
        self.operator.wait(Duration::from_nanos(wait_ns));
        let mut health = Vec::new();
        self.taps.drain(&mut self.rec, &mut health)?;
        let now = now_ns();
        for h in health {
            self.check_recorder(&h);
            core.handle_event(now, Event::Health(h));
        }
        self.arm
            .drain(|r| core.handle_event(now, Event::ArmRequest(r.arm == 1)))?;
        self.operator
            .serve(|r| super::operator::answer(core, now, r));
        if core.phase() == Phase::Running {
            self.join_rows();
            let (next_tick, t_s) = (self.rec.next_tick, self.rec.last_t_s());
            core.handle_event(now, Event::Progress { next_tick, t_s });
        }
        core.handle_timeout(now);
        if polyknee_runtime::signals::stop_requested() {
            core.handle_event(now, Event::StopRequested);
        }
        for p in procs.iter_mut() {
            if self.reported.contains(&p.id) {
                continue;
            }
            if let Some((status, success)) = p.exit_status() {
                self.reported.push(p.id);
                let id = p.id;
                core.handle_event(
                    now,
                    Event::Exited {
                        id,
                        status,
                        success,
                    },
                );
            }
        }
        self.print_progress(core);
        Ok(())
    }

    /// A recorder heartbeat with faults: its writes failed (a full disk) and it stopped
    /// recording, the run going on; reported once, with what the recording's directory says
    /// to a write now.
    fn check_recorder(&mut self, h: &Health) {
        if self.recording_failed
            || h.service != ServiceId::Recorder as u32
            || h.faults == 0
            || self.opts.record.is_none()
        {
            return;
        }
        self.recording_failed = true;
        let path = self.opts.record.clone().unwrap_or_default();
        let dir = path.parent().unwrap_or(Path::new("."));
        let why = unwritable(&path).unwrap_or_else(|| {
            format!(
                "`{}` takes writes again; the recorder's log `{}` has its error",
                dir.display(),
                self.opts.work_dir.join("recorder.log").display()
            )
        });
        let line = format!(
            "WARNING recorder: writing the recording failed at t = {:.3} s and it records no more; the run goes on (the control loop does not wait on the recorder). The recording up to the failure is kept and readable (`polyknee plot {}`): {why}; free space there, or run with --no-record (recorder.enabled = false)",
            self.rec.last_t_s(),
            dir.display()
        );
        tracing::warn!("{line}");
        self.notes.push(line);
    }

    /// Joins the complete ticks into rows: in lockstep tick k is complete once the motor (last
    /// in the chain) has answered it; in real time, 5 ticks after the newest encoder sample.
    fn join_rows(&mut self) {
        let rec = &mut self.rec;
        if self.opts.profile.run.lockstep {
            if let Some((&k, _)) = rec.motor.iter().next_back() {
                rec.finalize(k.min(self.opts.profile.run.end_tick()));
            }
        } else if let Some((&k, _)) = rec.enc.iter().next_back() {
            rec.finalize(k.saturating_sub(5));
        }
        self.take_rows();
    }

    /// Moves the rows joined so far into the sink.
    fn take_rows(&mut self) {
        for row in self.rec.rows.drain(..) {
            self.sink.push(row);
        }
    }

    fn print_progress(&mut self, core: &SupervisorCore) {
        let (Some(started), Phase::Running) = (core.run_started_ns(), core.phase()) else {
            return;
        };
        let now = now_ns();
        if !self.progress || now.saturating_sub(self.last_progress_ns) <= 250_000_000 {
            return;
        }
        self.last_progress_ns = now;
        let t = self.rec.last_t_s();
        let err = self.sink.last().map_or(0.0, |r| r.error_deg);
        let run = &self.opts.profile.run;
        let of = if run.forever() {
            "until stopped".to_string()
        } else {
            format!("{:.1} s", run.duration_s)
        };
        eprint!(
            "\r  t = {t:7.2} s / {of}   knee error {err:+.3} deg   wall {:.1} s   ",
            now.saturating_sub(started) as f64 * 1e-9
        );
        let _ = std::io::stderr().flush();
    }

    /// After the stop sequence: the last samples and heartbeats, the summary, the kept rows and
    /// the CSV file's report.
    pub(super) fn summary(
        mut self,
        core: &mut SupervisorCore,
        events: &mut Vec<String>,
    ) -> (Vec<Row>, Summary, Option<CsvReport>) {
        let profile = &self.opts.profile;
        if self.progress && self.last_progress_ns > 0 {
            eprintln!();
        }
        let mut health = Vec::new();
        let _ = self.taps.drain(&mut self.rec, &mut health);
        let now = now_ns();
        for h in health {
            core.handle_event(now, Event::Health(h));
        }
        if !profile.run.lockstep {
            let last = self.rec.enc.keys().next_back().copied().unwrap_or(0);
            self.rec.finalize(last);
        }
        // real time: the sink drops the rows after the run's end (joined while stopping)
        self.take_rows();
        let done = core.finished(self.rec.last_motor().as_ref());
        events.extend(done.log);
        if core.interrupted() {
            events.push(format!(
                "recorded {} rows before the interrupt",
                self.sink.samples()
            ));
        }
        let (stats, rows, csv) = self.sink.finish();
        // every `polyknee stop` waiting: the graph has stopped and the summary is taken
        self.operator.finish();
        let summary = Summary::from_stats(profile, &stats, done.facts);
        (rows, summary, csv)
    }
}

/// Why the directory of the recording `path` takes no writes (a full or read-only file system:
/// the OS's error), or `None` when a small file can be written and removed there.
fn unwritable(path: &Path) -> Option<String> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let probe = dir.join(".polyknee-write-probe");
    // one block of the recorder's write buffer: what its next flush needs at least
    let result = std::fs::write(&probe, vec![0u8; 64 * 1024]);
    let _ = std::fs::remove_file(&probe);
    result
        .err()
        .map(|e| format!("writing in `{}` fails: {e}", dir.display()))
}
