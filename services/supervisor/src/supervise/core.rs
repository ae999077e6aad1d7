//! [`SupervisorCore`]: the run's state machine.

use std::collections::{BTreeMap, VecDeque};
use std::time::Duration;

use polyknee_common::msg::service_state;
use polyknee_common::msg::{Header, Health, MotorState, RunControl, ServiceId, run_command};

use super::arming::ArmState;
use super::counters::Counters;
use super::flow::{self, Flow};
use super::health::{HealthBook, Unhealthy};
use super::policy::RestartBook;
use super::stop::{self, StopStage, StopStep};
use super::{Action, Config, Event, Failure, OperatorAnswer, OperatorCommand};
use crate::record::RunFacts;

/// Where the run is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// Not started ([`SupervisorCore::start`]).
    Idle,
    /// Ordered start: `graph[index]` was spawned at `since_ns` and is not READY yet.
    Starting {
        /// Index into the graph.
        index: usize,
        /// When it was spawned, ns.
        since_ns: u64,
    },
    /// START sent: supervising.
    Running,
    /// STOP sent.
    Stopping(StopStage),
    /// The stop sequence is over ([`Action::Finish`] given).
    Done,
    /// [`Action::Fail`] given.
    Failed,
}

/// A service's process, as far as the core knows.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Life {
    /// Not spawned yet.
    NotStarted,
    /// Spawned; `pid` once the shell reported it.
    Alive { pid: Option<u32> },
    /// Died; its next instance starts at `at_ns`.
    RestartDue { at_ns: u64 },
    /// Ended, not restarted; heartbeats of its last instance (`pid`) still count.
    Gone { pid: Option<u32> },
    /// Died, its restart called off by the stop: its counters were carried, nothing counts.
    Dead,
}

#[derive(Debug, Clone)]
struct Slot {
    id: ServiceId,
    life: Life,
    restarts: u64,
}

/// What the summary takes from the core once the stop sequence is over.
#[derive(Debug, Clone)]
pub struct Finished {
    /// The counters, restarts, input timing, shutdown hold and wall time of the run.
    pub facts: RunFacts,
    /// Event-log lines to add (the shutdown-hold check).
    pub log: Vec<String>,
}

/// The supervisor's decisions, I/O-free.
///
/// Calling contract (as quinn-proto's `Connection`): [`start`](Self::start) once; then, each
/// pass, feed what arrived with [`handle_event`](Self::handle_event), call
/// [`handle_timeout`](Self::handle_timeout), and do every [`poll_action`](Self::poll_action) in
/// order (a [`Action::Spawn`] is answered with [`Event::Spawned`]). `now_ns` (CLOCK_MONOTONIC)
/// never decreases. [`poll_timeout`](Self::poll_timeout) says when the next timer is due.
#[derive(Debug, Clone)]
pub struct SupervisorCore {
    cfg: Config,
    phase: Phase,
    slots: Vec<Slot>,
    counters: Counters,
    beats: HealthBook,
    book: RestartBook,
    arm: ArmState,
    flow: Flow,
    next_tick: u64,
    t_s: f64,
    begin_ns: u64,
    start_ns: u64,
    run_started_ns: Option<u64>,
    wall_ns: u64,
    interrupted: bool,
    out: VecDeque<Action>,
}

impl SupervisorCore {
    /// A core for one run of `cfg`.
    pub fn new(cfg: Config) -> Self {
        let slots = cfg
            .graph
            .iter()
            .map(|&id| Slot {
                id,
                life: Life::NotStarted,
                restarts: 0,
            })
            .collect();
        Self {
            arm: ArmState::new(cfg.arming),
            cfg,
            phase: Phase::Idle,
            slots,
            counters: Counters::default(),
            beats: HealthBook::default(),
            book: RestartBook::default(),
            flow: Flow::started(0),
            next_tick: 0,
            t_s: 0.0,
            begin_ns: 0,
            start_ns: 0,
            run_started_ns: None,
            wall_ns: 0,
            interrupted: false,
            out: VecDeque::new(),
        }
    }

    /// Begins the ordered start at `now_ns`: WAIT on run control, then the first service.
    pub fn start(&mut self, now_ns: u64) {
        if self.phase != Phase::Idle {
            return;
        }
        self.begin_ns = now_ns;
        self.send(run_command::WAIT, 0, false);
        match self.cfg.graph.first() {
            Some(&id) => self.spawn_first(0, id, now_ns),
            None => self.begin_run(now_ns),
        }
    }

    /// Feeds one event that arrived by `now_ns`.
    pub fn handle_event(&mut self, now_ns: u64, event: Event) {
        match event {
            Event::Health(h) => self.on_health(now_ns, h),
            Event::ArmRequest(arm) => self.on_arm_request(arm),
            Event::Progress { next_tick, t_s } => {
                self.next_tick = next_tick;
                self.t_s = t_s;
            }
            Event::Spawned { id, pid } => {
                if let Some(s) = self.slot_mut(id)
                    && s.life == (Life::Alive { pid: None })
                {
                    s.life = Life::Alive { pid: Some(pid) };
                }
            }
            Event::Exited {
                id,
                status,
                success,
            } => self.on_exit(now_ns, id, status, success),
            Event::StopRequested => {
                self.on_stop_requested(now_ns, "interrupted (Ctrl-C): stopping".into())
            }
            Event::StopCommand { pid } => self.on_stop_requested(
                now_ns,
                format!("stop requested by `polyknee stop` (pid {pid}): stopping"),
            ),
        }
    }

    /// Time passed: makes every decision that is due at `now_ns`.
    pub fn handle_timeout(&mut self, now_ns: u64) {
        match self.phase {
            Phase::Starting { index, since_ns } => self.poll_start(now_ns, index, since_ns),
            Phase::Running => self.poll_run(now_ns),
            Phase::Stopping(stage) => self.poll_stop(now_ns, stage),
            Phase::Idle | Phase::Done | Phase::Failed => {}
        }
    }

    /// The next thing to do.
    pub fn poll_action(&mut self) -> Option<Action> {
        self.out.pop_front()
    }

    /// When the next timer is due, ns (`None`: nothing waits on time).
    pub fn poll_timeout(&self) -> Option<u64> {
        let t = &self.cfg.timing;
        match self.phase {
            Phase::Starting { since_ns, .. } => Some(since_ns + t.start_timeout_ns + 1),
            Phase::Running => {
                // a run until stopped (`duration_ns` u64::MAX) never ends by itself
                let end = (!self.cfg.lockstep)
                    .then_some(self.start_ns.saturating_add(self.cfg.duration_ns));
                let restarts = self.slots.iter().filter_map(|s| match s.life {
                    Life::RestartDue { at_ns } => Some(at_ns),
                    _ => None,
                });
                restarts
                    .chain(end)
                    .chain([self.flow.next_repeat_ns(t)])
                    .min()
            }
            Phase::Stopping(stage) => Some(stage.due_ns(t)),
            Phase::Idle | Phase::Done | Phase::Failed => None,
        }
    }

    /// How often the shell should look at its inputs in this phase, ns.
    pub fn poll_interval_ns(&self) -> u64 {
        let t = &self.cfg.timing;
        match self.phase {
            Phase::Running if self.cfg.lockstep => t.lockstep_poll_ns,
            Phase::Running => t.real_time_poll_ns,
            Phase::Stopping(_) | Phase::Done | Phase::Failed => t.stop_poll_ns,
            Phase::Idle | Phase::Starting { .. } => t.start_poll_ns,
        }
    }

    /// Where the run is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The graph is armed (the motor follows commands).
    pub fn armed(&self) -> bool {
        self.arm.armed()
    }

    /// The run was stopped by Ctrl-C.
    pub fn interrupted(&self) -> bool {
        self.interrupted
    }

    /// When START was sent, ns.
    pub fn run_started_ns(&self) -> Option<u64> {
        self.run_started_ns
    }

    /// The last heartbeat of `id` that counts (its current instance's).
    pub fn health(&self, id: ServiceId) -> Option<&Health> {
        self.counters.latest(id)
    }

    /// Whether the graph is healthy at `now_ns` (what `WATCHDOG=1` is sent on): running,
    /// every service alive, up and heard from, every input within its deadline; see
    /// [`super::health`].
    pub fn healthy(&self, now_ns: u64) -> bool {
        self.health_report(now_ns).is_ok()
    }

    /// [`SupervisorCore::healthy`], with the first reason it is not.
    pub fn health_report(&self, now_ns: u64) -> Result<(), Unhealthy> {
        match self.phase {
            Phase::Running => {}
            Phase::Idle | Phase::Starting { .. } => return Err(Unhealthy::NotRunning("starting")),
            Phase::Stopping(_) | Phase::Done => return Err(Unhealthy::NotRunning("stopping")),
            Phase::Failed => return Err(Unhealthy::NotRunning("failed")),
        }
        let timeout = self.cfg.timing.heartbeat_timeout_ns;
        // the bridge (`!arms()`) is no part of the graph's health
        for s in self.slots.iter().filter(|s| s.id.arms()) {
            if !matches!(s.life, Life::Alive { .. }) {
                return Err(Unhealthy::Down(s.id));
            }
            if !self.counters.up(s.id) {
                return Err(Unhealthy::NotUp(s.id));
            }
            self.beats.check(s.id, now_ns, timeout)?;
        }
        Ok(())
    }

    /// The summary's figures, once [`Action::Finish`] was given (and the last heartbeats fed);
    /// `last_motor` is the motor service's newest state.
    pub fn finished(&self, last_motor: Option<&MotorState>) -> Finished {
        let (confirmed, line) = stop::shutdown_hold(last_motor);
        let restarts: BTreeMap<String, u64> = self
            .slots
            .iter()
            .filter(|s| s.restarts > 0)
            .map(|s| (s.id.name().to_string(), s.restarts))
            .collect();
        let facts = RunFacts {
            mode: if self.cfg.lockstep {
                "lockstep"
            } else {
                "real-time"
            }
            .into(),
            deadline_misses_by_service: self.counters.misses_by_service(),
            rejected_commands: self.counters.rejected_commands(),
            faults_by_service: self.counters.faults_by_service(),
            restarts_by_service: restarts,
            inputs: self.counters.inputs(),
            shutdown_hold_confirmed: confirmed,
            wall_s: self.wall_ns as f64 * 1e-9,
        };
        Finished {
            facts,
            log: vec![line],
        }
    }

    fn slot_mut(&mut self, id: ServiceId) -> Option<&mut Slot> {
        self.slots.iter_mut().find(|s| s.id == id)
    }

    fn log(&mut self, line: String) {
        self.out.push_back(Action::Log(line));
    }

    fn send(&mut self, command: u32, ack_tick: u64, armed: bool) {
        self.out.push_back(Action::Send(RunControl {
            header: Header::default(),
            command,
            lockstep: u32::from(self.cfg.lockstep),
            start_ns: self.start_ns,
            end_tick: self.cfg.end_tick,
            ack_tick,
            armed: u32::from(armed),
            reserved: 0,
        }));
    }

    fn fail(&mut self, failure: Failure) {
        self.out.push_back(Action::Fail(failure));
        self.phase = Phase::Failed;
    }

    /// A heartbeat counts if it is the current instance's (a dead one's late heartbeats do
    /// not bring a service back up).
    fn on_health(&mut self, now_ns: u64, h: Health) {
        let Some(slot) = ServiceId::from_u32(h.service).and_then(|id| self.slot_mut(id)) else {
            return;
        };
        let counts = match slot.life {
            Life::Alive { pid } | Life::Gone { pid } => pid.is_none_or(|p| p == h.pid),
            Life::NotStarted | Life::RestartDue { .. } | Life::Dead => false,
        };
        if counts {
            self.beats.seen(now_ns, &h, !self.cfg.lockstep);
            self.counters.seen(h);
        }
    }

    /// `polyknee arm` / `polyknee disarm` on the unacknowledged topic (the bridge's disarm).
    fn on_arm_request(&mut self, arm: bool) {
        if self.phase != Phase::Running {
            return;
        }
        let _ = self.arm_request(arm);
    }

    /// An arm (true) or disarm request while running. On a manual profile an arm while a
    /// service is down is refused: `Err` names the service, and the refusal is logged.
    fn arm_request(&mut self, arm: bool) -> Result<(), &'static str> {
        let down = self
            .cfg
            .graph
            .iter()
            .find(|&&id| id.arms() && !self.counters.up(id))
            .copied();
        if self.arm.request(arm, down.is_none()).is_err() {
            let name = down.map_or("a service", ServiceId::name);
            let line = format!(
                "arm refused at t = {:.3} s: {name} is not running (restarting); arm again with `polyknee arm --domain {}` once it runs",
                self.t_s, self.cfg.label.domain
            );
            self.log(line.clone());
            self.out.push_back(Action::Warn(line));
            return Err(name);
        }
        Ok(())
    }

    /// An acknowledged operator command (`polyknee arm`, `disarm`, `stop`) at `now_ns`: does
    /// what the topic's request would, and says what came of it. Before START and after the
    /// stop, arm and disarm are refused (a new supervisor never arms by itself); an arm on an
    /// `auto` profile is refused (it arms itself).
    pub fn handle_operator(&mut self, now_ns: u64, cmd: OperatorCommand) -> OperatorAnswer {
        let stage = Stage::of(self.phase);
        match cmd {
            OperatorCommand::Arm if !self.arm.manual() => OperatorAnswer::Refused(format!(
                "not a manual-arming profile: run.arming = \"auto\" arms the graph itself ({})",
                if self.arm.armed() {
                    "armed now"
                } else {
                    "it arms once every service is up"
                }
            )),
            OperatorCommand::Arm | OperatorCommand::Disarm if stage != Stage::Running => {
                OperatorAnswer::Refused(format!(
                    "the graph is {}: arming follows the graph being up",
                    stage.name()
                ))
            }
            OperatorCommand::Arm => match self.arm_request(true) {
                Ok(()) => OperatorAnswer::Done("armed".into()),
                Err(name) => OperatorAnswer::Refused(format!(
                    "{name} is down (restarting); arm again once it runs"
                )),
            },
            OperatorCommand::Disarm => match self.arm_request(false) {
                Ok(()) => OperatorAnswer::Done("disarmed: the motor holds".into()),
                Err(name) => OperatorAnswer::Refused(format!("{name} is down")),
            },
            OperatorCommand::Stop { pid } => {
                let already = stage == Stage::Stopping;
                self.handle_event(now_ns, Event::StopCommand { pid });
                OperatorAnswer::Stopping(if already {
                    "already stopping".into()
                } else {
                    "stop accepted: the motor holds, the services stop".into()
                })
            }
        }
    }

    fn on_exit(&mut self, now_ns: u64, id: ServiceId, status: String, success: bool) {
        let phase = self.phase;
        let Some(slot) = self.slot_mut(id) else {
            return;
        };
        let Life::Alive { pid } = slot.life else {
            return; // reported already
        };
        slot.life = Life::Gone { pid };
        self.beats.forget(id);
        match phase {
            Phase::Starting { .. } => self.fail(Failure::StartupExit { id, status }),
            Phase::Running => {
                if id.arms() && self.arm.service_died() {
                    let line = format!(
                        "arm request withdrawn: {} died at t = {:.3} s; the motor holds until `polyknee arm --domain {}`",
                        id.name(),
                        self.t_s,
                        self.cfg.label.domain
                    );
                    self.log(line.clone());
                    self.out.push_back(Action::Warn(line));
                }
                self.restart_or_give_up(now_ns, id, status, success)
            }
            Phase::Idle | Phase::Stopping(_) | Phase::Done | Phase::Failed => {}
        }
    }

    fn restart_or_give_up(&mut self, now_ns: u64, id: ServiceId, status: String, success: bool) {
        match self.book.on_exit(&self.cfg.supervisor, id, success, now_ns) {
            // a service outside the armed graph (the bridge) given up: the run goes on
            Err(reason) if !id.arms() => {
                self.log(format!(
                    "{} died ({status}) at t = {:.3} s and is not restarted{reason}; the run goes on without it",
                    id.name(),
                    self.t_s
                ));
                self.out.push_back(Action::CleanDeadNodes { after: id });
            }
            Err(reason) => self.fail(Failure::GaveUp { id, status, reason }),
            Ok(r) => {
                self.log(format!(
                    "{} died ({status}) at t = {:.3} s; restart {} of {} after {:?}",
                    id.name(),
                    self.t_s,
                    r.attempt,
                    r.of,
                    Duration::from_nanos(r.backoff_ns)
                ));
                self.out.push_back(Action::CleanDeadNodes { after: id });
                // its counters stay in the totals; not up until the new instance is
                self.counters.died(id);
                if let Some(s) = self.slot_mut(id) {
                    s.life = Life::RestartDue {
                        at_ns: now_ns + r.backoff_ns,
                    };
                }
            }
        }
    }

    fn on_stop_requested(&mut self, now_ns: u64, why: String) {
        match self.phase {
            Phase::Starting { .. } => self.fail(Failure::Interrupted),
            Phase::Running => {
                self.interrupted = true;
                self.log(why);
                self.begin_stop(now_ns);
            }
            Phase::Idle | Phase::Stopping(_) | Phase::Done | Phase::Failed => {}
        }
    }

    fn spawn_first(&mut self, index: usize, id: ServiceId, now_ns: u64) {
        if let Some(s) = self.slot_mut(id) {
            s.life = Life::Alive { pid: None };
        }
        self.out.push_back(Action::Spawn { id, instance: 0 });
        self.phase = Phase::Starting {
            index,
            since_ns: now_ns,
        };
    }

    /// Ordered start: each service READY before the next is spawned.
    fn poll_start(&mut self, now_ns: u64, index: usize, since_ns: u64) {
        let id = self.cfg.graph[index];
        let ready = self
            .counters
            .latest(id)
            .is_some_and(|h| h.state == service_state::READY);
        if ready {
            self.log(format!(
                "{} ready after {:.0} ms",
                id.name(),
                now_ns.saturating_sub(since_ns) as f64 * 1e-6
            ));
            match self.cfg.graph.get(index + 1) {
                Some(&next) => self.spawn_first(index + 1, next, now_ns),
                None => self.begin_run(now_ns),
            }
        } else if now_ns.saturating_sub(since_ns) > self.cfg.timing.start_timeout_ns {
            self.fail(Failure::StartupTimeout {
                id,
                limit_s: self.cfg.timing.start_timeout_ns / 1_000_000_000,
            });
        }
    }

    /// Every service is READY: START, armed at once in `auto`, on `polyknee arm` in `manual`.
    fn begin_run(&mut self, now_ns: u64) {
        if self.arm.manual() {
            self.log("arming is manual: the motor holds until `polyknee arm`".into());
            self.out.push_back(Action::Warn(format!(
                "arming is manual: the motor holds until `polyknee arm --domain {}`",
                self.cfg.label.domain
            )));
        }
        self.arm.at_start();
        self.start_ns = now_ns + self.cfg.timing.start_delay_ns;
        self.send(run_command::START, 0, self.arm.armed());
        let l = &self.cfg.label;
        let line = format!(
            "started {} ({}, {} Hz, {})",
            l.profile,
            if self.cfg.lockstep {
                "lockstep"
            } else {
                "real time"
            },
            l.rate_hz,
            if l.duration_s.is_finite() {
                format!("{} s", l.duration_s)
            } else {
                "until stopped".into()
            }
        );
        self.log(line);
        self.run_started_ns = Some(now_ns);
        self.flow = Flow::started(now_ns);
        self.phase = Phase::Running;
    }

    /// One pass of supervision: arming, START (flow control), the end of the run, restarts due.
    fn poll_run(&mut self, now_ns: u64) {
        let done = if self.cfg.lockstep {
            // tick k is complete once the motor (last in the chain) has answered it
            self.next_tick > self.cfg.end_tick
        } else {
            now_ns >= self.start_ns.saturating_add(self.cfg.duration_ns)
        };
        let all_up = self
            .cfg
            .graph
            .iter()
            .all(|&id| !id.arms() || self.counters.up(id));
        if let Some(armed) = self.arm.update(all_up) {
            self.log(format!(
                "graph {} at t = {:.3} s",
                if armed { "armed" } else { "disarmed" },
                self.t_s
            ));
            self.flow.force();
        }
        let recorder_tick = (self.cfg.lockstep && self.cfg.graph.contains(&ServiceId::Recorder))
            .then(|| {
                self.counters
                    .latest(ServiceId::Recorder)
                    .map(|h| h.header.tick)
            })
            .flatten();
        let ack = flow::ack_tick(self.next_tick, recorder_tick);
        if self
            .flow
            .due(now_ns, ack, self.cfg.lockstep, &self.cfg.timing)
        {
            self.send(run_command::START, ack, self.arm.armed());
        }
        if done {
            self.begin_stop(now_ns);
        } else {
            self.restarts_due(now_ns);
        }
    }

    /// Spawns the next instance of every service whose back-off is over.
    fn restarts_due(&mut self, now_ns: u64) {
        for i in 0..self.slots.len() {
            let s = &mut self.slots[i];
            let Life::RestartDue { at_ns } = s.life else {
                continue;
            };
            if now_ns < at_ns {
                continue;
            }
            s.restarts += 1;
            s.life = Life::Alive { pid: None };
            let (id, instance) = (s.id, s.restarts);
            self.book.restarted(id, now_ns);
            self.out.push_back(Action::Spawn { id, instance });
        }
    }

    /// The end of the run (or Ctrl-C): counters taken, STOP (disarmed), grace begins.
    fn begin_stop(&mut self, now_ns: u64) {
        self.counters.take_misses();
        self.wall_ns = now_ns.saturating_sub(self.run_started_ns.unwrap_or(now_ns));
        self.send(run_command::STOP, self.next_tick, false);
        self.log(format!(
            "stop sent after {:.2} s",
            now_ns.saturating_sub(self.begin_ns) as f64 * 1e-9
        ));
        for s in &mut self.slots {
            if let Life::RestartDue { .. } = s.life {
                s.life = Life::Dead;
            }
        }
        self.phase = Phase::Stopping(StopStage::Grace { since_ns: now_ns });
    }

    /// The stop sequence: wait, SIGTERM, SIGKILL, then the summary.
    fn poll_stop(&mut self, now_ns: u64, stage: StopStage) {
        let alive: Vec<ServiceId> = self
            .slots
            .iter()
            .filter(|s| matches!(s.life, Life::Alive { .. }))
            .map(|s| s.id)
            .collect();
        match stage.step(now_ns, alive.len(), &self.cfg.timing) {
            StopStep::Wait => {}
            StopStep::Finish => {
                self.out.push_back(Action::Finish);
                self.phase = Phase::Done;
            }
            StopStep::Terminate => {
                let grace = Duration::from_nanos(self.cfg.timing.stop_grace_ns);
                for id in alive {
                    self.log(format!(
                        "{}: did not stop in {grace:?}, sent SIGTERM",
                        id.name()
                    ));
                    self.out.push_back(Action::Terminate(id));
                }
                self.phase = Phase::Stopping(StopStage::Terminated { since_ns: now_ns });
            }
            StopStep::Kill => {
                for id in alive {
                    self.log(format!("{}: killed", id.name()));
                    self.out.push_back(Action::Kill(id));
                    if let Some(s) = self.slot_mut(id)
                        && let Life::Alive { pid } = s.life
                    {
                        s.life = Life::Gone { pid };
                    }
                }
                self.out.push_back(Action::Finish);
                self.phase = Phase::Done;
            }
        }
    }
}

/// The graph's stage as an operator sees it (what an answer names).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    Starting,
    Running,
    Stopping,
}

impl Stage {
    fn of(phase: Phase) -> Self {
        match phase {
            Phase::Idle | Phase::Starting { .. } => Stage::Starting,
            Phase::Running => Stage::Running,
            Phase::Stopping(_) | Phase::Done | Phase::Failed => Stage::Stopping,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Stage::Starting => "starting",
            Stage::Running => "running",
            Stage::Stopping => "stopping",
        }
    }
}
