//! The supervisor core in virtual time: no processes, no shared memory, no sleeps.

use polyknee_common::msg::{
    Health, MotorState, ServiceId, drive_state, run_command, service_state,
};
use polyknee_common::profile::{Arming, Profile, RestartPolicy};
use polyknee_common::timing::{InputHealth, topic_index};
use polyknee_common::topics;

use super::policy::{GiveUp, backoff_ns};
use super::*;

const MS: u64 = 1_000_000;
const S: u64 = 1_000_000_000;

/// The default graph without the recorder, in start order.
const GRAPH: [ServiceId; 5] = [
    ServiceId::PlantSim,
    ServiceId::Motor,
    ServiceId::Encoder,
    ServiceId::Planner,
    ServiceId::Controller,
];

/// A core driven by hand: virtual time, fake pids, every action kept.
struct Harness {
    core: SupervisorCore,
    now: u64,
    next_pid: u32,
    pids: Vec<(ServiceId, u32)>,
}

impl Harness {
    fn new(cfg: Config) -> Self {
        Self {
            core: SupervisorCore::new(cfg),
            now: 1_000 * S,
            next_pid: 100,
            pids: Vec::new(),
        }
    }

    fn with(edit: impl FnOnce(&mut Profile)) -> Self {
        let mut p = Profile {
            name: "test".into(),
            ..Profile::default()
        };
        edit(&mut p);
        Self::new(Config::new(&p, GRAPH.to_vec(), "test-domain"))
    }

    fn pid(&self, id: ServiceId) -> u32 {
        self.pids
            .iter()
            .rev()
            .find(|(s, _)| *s == id)
            .map_or(0, |(_, p)| *p)
    }

    /// Every action due, answering spawns with a new pid (as the shell does).
    fn actions(&mut self) -> Vec<Action> {
        let mut out = Vec::new();
        while let Some(a) = self.core.poll_action() {
            if let Action::Spawn { id, .. } = a {
                self.next_pid += 1;
                self.pids.push((id, self.next_pid));
                let pid = self.next_pid;
                self.core.handle_event(self.now, Event::Spawned { id, pid });
            }
            out.push(a);
        }
        out
    }

    fn event(&mut self, e: Event) {
        self.core.handle_event(self.now, e);
    }

    /// Lets `dt_ns` pass in one step, then a pass of the core.
    fn advance(&mut self, dt_ns: u64) -> Vec<Action> {
        self.now += dt_ns;
        self.core.handle_timeout(self.now);
        self.actions()
    }

    /// Lets `dt_ns` pass in passes of `step_ns`; returns every action.
    fn run_for(&mut self, dt_ns: u64, step_ns: u64) -> Vec<Action> {
        let end = self.now + dt_ns;
        let mut all = Vec::new();
        while self.now < end {
            all.extend(self.advance(step_ns.min(end - self.now)));
        }
        all
    }

    fn beat(&mut self, id: ServiceId, state: u32) {
        let h = health(id, self.pid(id), state);
        self.event(Event::Health(h));
    }

    fn exit(&mut self, id: ServiceId, success: bool) {
        let status = if success {
            "exit status: 0"
        } else {
            "signal: 9 (SIGKILL)"
        };
        self.event(Event::Exited {
            id,
            status: status.into(),
            success,
        });
    }

    /// Through the ordered start: every service READY in turn; returns the actions.
    fn start_all(&mut self) -> Vec<Action> {
        self.core.start(self.now);
        let mut all = self.actions();
        for id in GRAPH {
            all.extend(self.advance(MS));
            self.beat(id, service_state::READY);
            all.extend(self.advance(MS));
        }
        assert_eq!(self.core.phase(), Phase::Running, "{all:#?}");
        all
    }

    /// Every service reports RUNNING.
    fn all_running(&mut self) {
        for id in GRAPH {
            self.beat(id, service_state::RUNNING);
        }
    }
}

fn health(id: ServiceId, pid: u32, state: u32) -> Health {
    Health {
        service: id as u32,
        state,
        pid,
        ..Health::default()
    }
}

fn spawns(actions: &[Action]) -> Vec<(ServiceId, u64)> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Spawn { id, instance } => Some((*id, *instance)),
            _ => None,
        })
        .collect()
}

/// (command, armed, ack_tick) of every run-control message.
fn sends(actions: &[Action]) -> Vec<(u32, bool, u64)> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Send(rc) => Some((rc.command, rc.armed == 1, rc.ack_tick)),
            _ => None,
        })
        .collect()
}

fn logs(actions: &[Action]) -> Vec<String> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Log(l) => Some(l.clone()),
            _ => None,
        })
        .collect()
}

fn failure(actions: &[Action]) -> Option<Failure> {
    actions.iter().find_map(|a| match a {
        Action::Fail(f) => Some(f.clone()),
        _ => None,
    })
}

#[test]
fn ordered_start_spawns_each_service_once_the_previous_is_ready() {
    let mut h = Harness::with(|_| {});
    h.core.start(h.now);
    let a = h.actions();
    assert_eq!(sends(&a), [(run_command::WAIT, false, 0)], "WAIT first");
    assert_eq!(spawns(&a), [(ServiceId::PlantSim, 0)]);
    // nothing moves while plant-sim is only STARTING
    h.beat(ServiceId::PlantSim, service_state::STARTING);
    assert!(spawns(&h.run_for(5 * S, 2 * MS)).is_empty());
    for (i, id) in GRAPH.iter().enumerate() {
        h.beat(*id, service_state::READY);
        let a = h.advance(2 * MS);
        assert!(
            logs(&a)
                .iter()
                .any(|l| l.starts_with(&format!("{} ready after", id.name()))),
            "{a:?}"
        );
        match GRAPH.get(i + 1) {
            Some(next) => {
                assert_eq!(spawns(&a), [(*next, 0)]);
                assert!(
                    sends(&a).is_empty(),
                    "no START before every service is READY"
                );
            }
            None => {
                assert!(spawns(&a).is_empty());
                assert_eq!(sends(&a), [(run_command::START, true, 0)], "auto: armed");
                let start = a.iter().find_map(|x| match x {
                    Action::Send(rc) => Some(rc.start_ns),
                    _ => None,
                });
                assert_eq!(start, Some(h.now + 20 * MS), "tick 0 20 ms after START");
            }
        }
    }
    assert_eq!(h.core.phase(), Phase::Running);
}

#[test]
fn start_up_fails_on_a_timeout_an_exit_or_ctrl_c() {
    let mut h = Harness::with(|_| {});
    h.core.start(h.now);
    h.actions();
    let a = h.run_for(20 * S, 100 * MS);
    assert!(failure(&a).is_none(), "20 s is allowed");
    let a = h.advance(10 * MS);
    assert_eq!(
        failure(&a),
        Some(Failure::StartupTimeout {
            id: ServiceId::PlantSim,
            limit_s: 20
        })
    );
    assert_eq!(h.core.phase(), Phase::Failed);

    let mut h = Harness::with(|_| {});
    h.core.start(h.now);
    h.actions();
    h.beat(ServiceId::PlantSim, service_state::READY);
    h.advance(MS);
    h.exit(ServiceId::PlantSim, false);
    let f = failure(&h.actions()).expect("failure");
    assert!(
        matches!(
            f,
            Failure::StartupExit {
                id: ServiceId::PlantSim,
                ..
            }
        ),
        "{f:?}"
    );

    let mut h = Harness::with(|_| {});
    h.core.start(h.now);
    h.actions();
    h.event(Event::StopRequested);
    assert_eq!(failure(&h.actions()), Some(Failure::Interrupted));
}

#[test]
fn a_crash_is_restarted_after_its_back_off_while_the_others_are_supervised() {
    let mut h = Harness::with(|p| p.supervisor.backoff_ms = 400);
    h.start_all();
    h.all_running();
    h.advance(MS);
    let old = h.pid(ServiceId::Controller);
    h.exit(ServiceId::Controller, false);
    let a = h.actions();
    assert!(spawns(&a).is_empty(), "no restart before the back-off");
    assert!(
        a.contains(&Action::CleanDeadNodes {
            after: ServiceId::Controller
        }),
        "{a:?}"
    );
    assert!(
        logs(&a)[0].contains("controller died (signal: 9 (SIGKILL))")
            && logs(&a)[0].contains("restart 1 of 3 after 400ms"),
        "{a:?}"
    );
    // the next pass disarms at once: the motor holds while the controller is away
    let a = h.advance(MS);
    assert_eq!(sends(&a), [(run_command::START, false, 0)]);
    assert!(!h.core.armed());
    // a late heartbeat of the dead instance does not bring it back up
    h.event(Event::Health(health(
        ServiceId::Controller,
        old,
        service_state::RUNNING,
    )));
    // during the back-off: START goes on being repeated, and another crash is handled
    let a = h.run_for(200 * MS, 2 * MS);
    assert!(sends(&a).len() >= 3, "START repeated every 50 ms: {a:?}");
    assert!(!h.core.armed(), "a stale heartbeat does not re-arm");
    h.exit(ServiceId::Encoder, false);
    let a = h.actions();
    assert!(logs(&a)[0].starts_with("encoder died"), "{a:?}");
    let a = h.run_for(198 * MS, 2 * MS);
    assert!(spawns(&a).is_empty(), "{a:?}");
    let a = h.run_for(4 * MS, 2 * MS);
    assert_eq!(spawns(&a), [(ServiceId::Controller, 1)], "after 400 ms");
    let a = h.run_for(200 * MS, 2 * MS);
    assert_eq!(
        spawns(&a),
        [(ServiceId::Encoder, 1)],
        "its own 400 ms later"
    );
    assert_ne!(h.pid(ServiceId::Controller), old);
    // both new instances up: armed again (the arm request stands)
    h.beat(ServiceId::Controller, service_state::READY);
    assert!(!h.core.armed());
    h.beat(ServiceId::Encoder, service_state::READY);
    let a = h.advance(MS);
    assert!(h.core.armed(), "{a:?}");
    assert_eq!(sends(&a), [(run_command::START, true, 0)]);
    assert!(logs(&a).iter().any(|l| l.starts_with("graph armed")));
}

#[test]
fn back_off_doubles_within_the_window_then_the_run_gives_up() {
    let mut h = Harness::with(|p| {
        p.supervisor.backoff_ms = 50;
        p.supervisor.max_restarts = 3;
        p.supervisor.window_s = 10.0;
    });
    h.start_all();
    for (n, backoff_ms) in [(1, 50), (2, 100), (3, 200)] {
        h.exit(ServiceId::Planner, false);
        let a = h.actions();
        assert!(
            logs(&a)[0].contains(&format!("restart {n} of 3 after {backoff_ms}ms")),
            "{a:?}"
        );
        let a = h.run_for((backoff_ms - 1) * MS, MS);
        assert!(spawns(&a).is_empty());
        let a = h.run_for(2 * MS, MS);
        assert_eq!(spawns(&a), [(ServiceId::Planner, n)]);
    }
    h.exit(ServiceId::Planner, false);
    assert_eq!(
        failure(&h.actions()),
        Some(Failure::GaveUp {
            id: ServiceId::Planner,
            status: "signal: 9 (SIGKILL)".into(),
            reason: GiveUp::TooMany {
                restarts: 3,
                window_s: 10.0
            }
        })
    );
    assert_eq!(h.core.phase(), Phase::Failed);
    // the doubling stops at 2^10
    assert_eq!(backoff_ns(50, 0), 50 * MS);
    assert_eq!(backoff_ns(50, 10), 50 * 1024 * MS);
    assert_eq!(backoff_ns(50, 30), 50 * 1024 * MS);
}

#[test]
fn restarts_outside_the_window_do_not_count() {
    let mut h = Harness::with(|p| {
        p.supervisor.max_restarts = 1;
        p.supervisor.window_s = 1.0;
    });
    h.start_all();
    h.exit(ServiceId::Motor, false);
    h.actions();
    assert_eq!(spawns(&h.run_for(60 * MS, MS)), [(ServiceId::Motor, 1)]);
    h.run_for(2 * S, 10 * MS);
    h.exit(ServiceId::Motor, false);
    let a = h.actions();
    assert!(failure(&a).is_none(), "{a:?}");
    assert!(logs(&a)[0].contains("restart 1 of 1 after 50ms"), "{a:?}");
}

#[test]
fn the_policy_decides_which_exits_are_restarted() {
    let mut h = Harness::with(|p| p.supervisor.encoder = RestartPolicy::Never);
    h.start_all();
    h.exit(ServiceId::Encoder, false);
    let f = failure(&h.actions()).expect("never");
    assert_eq!(
        f.to_string(),
        "encoder died during the run (signal: 9 (SIGKILL)) and its restart policy is Never"
    );
    // on-failure: a clean exit is not restarted
    let mut h = Harness::with(|_| {});
    h.start_all();
    h.exit(ServiceId::Planner, true);
    let f = failure(&h.actions()).expect("clean exit");
    assert!(
        matches!(
            f,
            Failure::GaveUp {
                reason: GiveUp::Policy(RestartPolicy::OnFailure),
                ..
            }
        ),
        "{f:?}"
    );
    // always: it is
    let mut h = Harness::with(|p| p.supervisor.planner = RestartPolicy::Always);
    h.start_all();
    h.exit(ServiceId::Planner, true);
    assert!(failure(&h.actions()).is_none());
    assert_eq!(spawns(&h.run_for(60 * MS, MS)), [(ServiceId::Planner, 1)]);
}

#[test]
fn manual_arming_holds_until_polyknee_arm() {
    let mut h = Harness::with(|p| p.run.arming = Arming::Manual);
    h.core.start(h.now);
    h.actions();
    // a request before the graph runs is not remembered
    h.event(Event::ArmRequest(true));
    let mut a = Vec::new();
    for id in GRAPH {
        h.beat(id, service_state::READY);
        a.extend(h.advance(MS));
    }
    assert_eq!(
        sends(&a),
        [(run_command::START, false, 0)],
        "manual: not armed"
    );
    assert!(a.contains(&Action::Warn(
        "arming is manual: the motor holds until `polyknee arm --domain test-domain`".into()
    )));
    h.all_running();
    assert!(!h.core.armed());
    assert!(sends(&h.run_for(40 * MS, MS)).is_empty());
    h.event(Event::ArmRequest(true));
    let a = h.advance(MS);
    assert!(h.core.armed());
    assert_eq!(sends(&a), [(run_command::START, true, 0)], "sent at once");
    h.event(Event::ArmRequest(false));
    let a = h.advance(MS);
    assert_eq!(
        sends(&a),
        [(run_command::START, false, 0)],
        "disarm: hold again"
    );
}

#[test]
fn auto_arming_is_armed_at_start_and_disarm_holds() {
    let mut h = Harness::with(|_| {});
    let a = h.start_all();
    assert!(h.core.armed());
    assert!(!a.iter().any(|x| matches!(x, Action::Warn(_))));
    h.all_running();
    h.event(Event::ArmRequest(false));
    h.advance(MS);
    assert!(!h.core.armed());
    h.event(Event::ArmRequest(true));
    h.advance(MS);
    assert!(h.core.armed());
}

/// Warnings for the operator's terminal.
fn warns(actions: &[Action]) -> Vec<String> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Warn(l) => Some(l.clone()),
            _ => None,
        })
        .collect()
}

/// Whether any START of `actions` carried `armed`.
fn any_armed(actions: &[Action]) -> bool {
    sends(actions).iter().any(|s| s.1)
}

#[test]
fn auto_a_restart_disarms_until_the_new_instance_is_up_then_the_standing_request_re_arms() {
    // docs/SAFETY.md: "the graph is disarmed (motor holds) until the new instance is up"; with
    // `run.arming = "auto"` the request (made at START) stands through a restart
    let mut h = Harness::with(|p| p.run.arming = Arming::Auto);
    h.start_all();
    h.all_running();
    assert!(h.core.armed());
    h.exit(ServiceId::Motor, false);
    let a = h.actions();
    assert!(
        !logs(&a).iter().any(|l| l.contains("withdrawn")),
        "auto: {a:?}"
    );
    h.advance(MS);
    assert!(!h.core.armed(), "disarmed at once");
    assert_eq!(spawns(&h.run_for(60 * MS, MS)), [(ServiceId::Motor, 1)]);
    assert!(!h.core.armed(), "not before the new instance is up");
    h.beat(ServiceId::Motor, service_state::STARTING);
    h.advance(MS);
    assert!(!h.core.armed(), "STARTING is not up");
    h.beat(ServiceId::Motor, service_state::READY);
    let a = h.advance(MS);
    assert!(h.core.armed(), "up again: armed again");
    assert_eq!(sends(&a), [(run_command::START, true, 0)]);
}

/// A manual core armed by `polyknee arm` with every service running.
fn armed_manual(edit: impl FnOnce(&mut Profile)) -> Harness {
    let mut h = Harness::with(|p| {
        p.run.arming = Arming::Manual;
        edit(p);
    });
    h.start_all();
    h.all_running();
    h.event(Event::ArmRequest(true));
    h.advance(MS);
    assert!(h.core.armed());
    h
}

#[test]
fn manual_a_restart_withdraws_the_arm_request_and_only_a_new_polyknee_arm_re_arms() {
    // docs/SAFETY.md: on a manual profile a restarted service never re-arms the graph by itself
    let mut h = armed_manual(|_| {});
    h.exit(ServiceId::Motor, false);
    let a = h.actions();
    let withdrawn = "arm request withdrawn: motor died at t = 0.000 s; the motor holds until `polyknee arm --domain test-domain`";
    assert!(logs(&a).iter().any(|l| l == withdrawn), "{a:?}");
    assert!(warns(&a).iter().any(|l| l == withdrawn), "{a:?}");
    let a = h.advance(MS);
    assert!(!h.core.armed(), "disarmed at once");
    assert_eq!(sends(&a), [(run_command::START, false, 0)]);
    // an arm while the motor is down (sent before the operator could know of the death) is
    // refused, so it cannot re-arm the graph once the motor is back
    h.event(Event::ArmRequest(true));
    let a = h.actions();
    assert!(
        warns(&a)
            .iter()
            .any(|l| l.starts_with("arm refused") && l.contains("motor is not running")),
        "{a:?}"
    );
    assert_eq!(spawns(&h.run_for(60 * MS, MS)), [(ServiceId::Motor, 1)]);
    h.beat(ServiceId::Motor, service_state::STARTING);
    h.event(Event::ArmRequest(true));
    assert!(
        warns(&h.actions())
            .iter()
            .any(|l| l.starts_with("arm refused")),
        "STARTING is not up: refused too"
    );
    h.beat(ServiceId::Motor, service_state::READY);
    h.advance(MS);
    h.all_running();
    // every service runs again: still disarmed, however long
    let a = h.run_for(10 * S, 10 * MS);
    assert!(!h.core.armed(), "{:?}", logs(&a));
    assert!(
        !any_armed(&a),
        "no START armed after the restart: {:?}",
        sends(&a)
    );
    assert!(sends(&a).len() >= 100, "START repeated, disarmed");
    // a new `polyknee arm` arms it
    h.event(Event::ArmRequest(true));
    let a = h.advance(MS);
    assert!(h.core.armed());
    assert_eq!(sends(&a), [(run_command::START, true, 0)], "sent at once");
}

#[test]
fn manual_any_service_death_withdraws_the_request_a_clean_exit_restarted_by_policy_too() {
    let cases = [
        (ServiceId::Planner, true),
        (ServiceId::Encoder, false),
        (ServiceId::PlantSim, false),
        (ServiceId::Controller, false),
    ];
    for (id, success) in cases {
        let mut h = armed_manual(|p| p.supervisor.planner = RestartPolicy::Always);
        h.exit(id, success);
        let a = h.actions();
        assert!(failure(&a).is_none(), "{id:?}: {a:?}");
        assert!(
            logs(&a)
                .iter()
                .any(|l| l.starts_with("arm request withdrawn")),
            "{id:?}: {a:?}"
        );
        assert_eq!(spawns(&h.run_for(60 * MS, MS)), [(id, 1)], "{id:?}");
        h.beat(id, service_state::READY);
        h.advance(MS);
        h.all_running();
        let a = h.run_for(S, 10 * MS);
        assert!(
            !h.core.armed() && !any_armed(&a),
            "{id:?}: re-armed by itself"
        );
        h.event(Event::ArmRequest(true));
        h.advance(MS);
        assert!(h.core.armed(), "{id:?}: `polyknee arm` after the restart");
    }
    // auto: the same clean exit re-arms once the new instance is up
    let mut h = Harness::with(|p| p.supervisor.planner = RestartPolicy::Always);
    h.start_all();
    h.exit(ServiceId::Planner, true);
    h.actions();
    assert_eq!(spawns(&h.run_for(60 * MS, MS)), [(ServiceId::Planner, 1)]);
    h.beat(ServiceId::Planner, service_state::READY);
    h.advance(MS);
    assert!(h.core.armed(), "auto re-arms");
}

#[test]
fn a_new_supervisor_on_a_manual_profile_never_arms_by_itself() {
    // a `polyknee run` started after the last one was killed: whatever arm requests came before
    // its START (left over from the old run, or sent while the graph starts) are not
    // remembered; only a `polyknee arm` to the running graph arms it
    let mut h = Harness::with(|p| p.run.arming = Arming::Manual);
    h.event(Event::ArmRequest(true));
    h.core.start(h.now);
    let mut a = h.actions();
    for id in GRAPH {
        h.event(Event::ArmRequest(true));
        h.beat(id, service_state::READY);
        h.event(Event::ArmRequest(true));
        a.extend(h.advance(MS));
    }
    assert_eq!(h.core.phase(), Phase::Running);
    h.all_running();
    a.extend(h.run_for(10 * S, 10 * MS));
    assert!(!h.core.armed());
    assert!(!any_armed(&a), "{:?}", sends(&a));
    h.event(Event::ArmRequest(true));
    h.advance(MS);
    assert!(
        h.core.armed(),
        "armed by the first request to the running graph"
    );
}

#[test]
fn lockstep_flow_sends_start_every_32_acknowledged_ticks_and_waits_for_the_recorder() {
    let mut p = Profile::default();
    p.run.lockstep = true;
    let mut graph = vec![ServiceId::Recorder];
    graph.extend(GRAPH);
    let mut h = Harness::new(Config::new(&p, graph.clone(), "d"));
    h.core.start(h.now);
    h.actions();
    for id in graph {
        h.beat(id, service_state::READY);
        h.advance(MS);
    }
    let a = h.actions();
    assert!(a.is_empty(), "{a:?}");
    let progress = |h: &mut Harness, next_tick: u64, recorder_tick: u64| {
        let mut r = health(
            ServiceId::Recorder,
            h.pid(ServiceId::Recorder),
            service_state::RUNNING,
        );
        r.header.tick = recorder_tick;
        h.event(Event::Health(r));
        h.event(Event::Progress {
            next_tick,
            t_s: 0.0,
        });
        sends(&h.advance(100_000))
    };
    h.all_running();
    assert!(progress(&mut h, 20, 1000).is_empty(), "ack 19 < 32");
    assert_eq!(progress(&mut h, 33, 1000), [(run_command::START, true, 32)]);
    assert!(progress(&mut h, 64, 1000).is_empty(), "ack 63 < 32 + 32");
    assert_eq!(progress(&mut h, 65, 1000), [(run_command::START, true, 64)]);
    // the recorder is behind: the ack follows its heartbeat tick
    assert!(progress(&mut h, 200, 90).is_empty(), "ack 90 < 96");
    assert_eq!(progress(&mut h, 200, 96), [(run_command::START, true, 96)]);
    // the last tick done: START, then STOP with the joined ticks
    let end = p.run.end_tick();
    let s = progress(&mut h, end + 1, end);
    assert_eq!(
        s,
        [
            (run_command::START, true, end),
            (run_command::STOP, false, end + 1)
        ]
    );
    assert!(matches!(h.core.phase(), Phase::Stopping(_)));
}

#[test]
fn stop_sequence_stop_then_grace_then_sigterm_then_sigkill_then_the_summary() {
    let mut h = Harness::with(|_| {});
    h.start_all();
    h.all_running();
    // real time: the run ends duration_s after tick 0
    let a = h.run_for(30 * S + 10 * MS, 10 * MS);
    assert!(
        !sends(&a).contains(&(run_command::STOP, false, 0)),
        "not yet"
    );
    let a = h.run_for(20 * MS, 10 * MS);
    let stop = a
        .iter()
        .position(|x| matches!(x, Action::Send(rc) if rc.command == run_command::STOP));
    assert!(stop.is_some(), "{a:?}");
    assert!(logs(&a).iter().any(|l| l.starts_with("stop sent after")));
    // three leave on their own, two do not
    for id in [ServiceId::PlantSim, ServiceId::Encoder, ServiceId::Planner] {
        h.exit(id, true);
    }
    let a = h.run_for(3 * S - 30 * MS, 10 * MS);
    assert!(a.is_empty(), "grace: {a:?}");
    let a = h.run_for(40 * MS, 10 * MS);
    assert_eq!(
        a.iter()
            .filter(|x| matches!(x, Action::Terminate(_)))
            .collect::<Vec<_>>(),
        [
            &Action::Terminate(ServiceId::Motor),
            &Action::Terminate(ServiceId::Controller)
        ]
    );
    h.exit(ServiceId::Motor, true);
    let a = h.run_for(2 * S, 10 * MS);
    assert!(a.contains(&Action::Kill(ServiceId::Controller)), "{a:?}");
    assert!(!a.contains(&Action::Kill(ServiceId::Motor)));
    assert_eq!(a.last(), Some(&Action::Finish));
    assert_eq!(h.core.phase(), Phase::Done);
    assert!(!h.core.interrupted());
}

#[test]
fn ctrl_c_stops_at_once_and_a_pending_restart_is_called_off() {
    let mut h = Harness::with(|p| p.supervisor.backoff_ms = 500);
    h.start_all();
    h.all_running();
    h.exit(ServiceId::Encoder, false);
    h.actions();
    h.advance(MS);
    h.event(Event::StopRequested);
    let a = h.actions();
    assert_eq!(logs(&a)[0], "interrupted (Ctrl-C): stopping");
    assert_eq!(sends(&a).last().map(|s| s.0), Some(run_command::STOP));
    assert!(h.core.interrupted());
    for id in GRAPH.iter().filter(|i| **i != ServiceId::Encoder) {
        h.exit(*id, true);
    }
    let a = h.run_for(S, 10 * MS);
    assert!(spawns(&a).is_empty(), "no restart after STOP: {a:?}");
    assert_eq!(a, [Action::Finish]);
}

#[test]
fn a_forever_run_never_ends_by_itself_and_polyknee_stop_stops_it_as_ctrl_c_does() {
    for lockstep in [false, true] {
        let mut h = Harness::with(|p| {
            p.run.duration_s = f64::INFINITY;
            p.run.lockstep = lockstep;
        });
        h.start_all();
        h.all_running();
        // a day in passes of 10 s, the recorder's joined rows going on in lockstep
        let mut a = Vec::new();
        for k in 1..=8640u64 {
            h.event(Event::Progress {
                next_tick: k * 5000,
                t_s: k as f64 * 10.0,
            });
            a.extend(h.advance(10 * S));
            assert!(h.core.poll_timeout().is_some());
        }
        assert!(
            !sends(&a).iter().any(|s| s.0 == run_command::STOP),
            "lockstep {lockstep}: a run until stopped stopped by itself"
        );
        assert_eq!(h.core.phase(), Phase::Running);
        h.event(Event::StopCommand { pid: 4242 });
        let a = h.actions();
        assert_eq!(
            logs(&a)[0],
            "stop requested by `polyknee stop` (pid 4242): stopping"
        );
        assert_eq!(
            sends(&a).last().map(|s| (s.0, s.1)),
            Some((run_command::STOP, false))
        );
        for id in GRAPH {
            h.exit(id, true);
        }
        assert_eq!(h.run_for(S, 10 * MS), [Action::Finish]);
        assert_eq!(h.core.phase(), Phase::Done);
    }
}

fn input(topic: &str, samples: u64) -> InputHealth {
    InputHealth {
        topic: topic_index(topic),
        samples,
        deadline_us: 6000,
        slack_min_us: i32::MAX,
        ..InputHealth::default()
    }
}

/// The summary facts after a run where the services' last heartbeats arrive in `order`.
fn facts_with_beats_in(order: &[ServiceId]) -> super::core::Finished {
    let mut h = Harness::with(|p| p.run.lockstep = true);
    h.start_all();
    for id in order {
        let mut b = health(*id, h.pid(*id), service_state::STOPPING);
        b.deadline_misses = 1;
        b.faults = *id as u64;
        b.inputs = match id {
            ServiceId::Controller => [
                input(topics::REFERENCE.name, 10),
                input(topics::ENCODER.name, 10),
            ],
            ServiceId::Motor => [input(topics::MOTOR_COMMAND.name, 9), InputHealth::default()],
            ServiceId::Planner => [input(topics::ENCODER.name, 8), InputHealth::default()],
            ServiceId::PlantSim => [input(topics::MOTOR_STATE.name, 7), InputHealth::default()],
            _ => [InputHealth::default(); 2],
        };
        h.event(Event::Health(b));
    }
    let m = MotorState {
        drive_state: drive_state::HOLDING,
        ..MotorState::default()
    };
    h.core.finished(Some(&m))
}

#[test]
fn the_inputs_come_sorted_by_service_and_topic_whatever_order_the_heartbeats_came_in() {
    let a = facts_with_beats_in(&GRAPH);
    let mut reversed = GRAPH;
    reversed.reverse();
    let b = facts_with_beats_in(&reversed);
    let names: Vec<(String, String)> = a
        .facts
        .inputs
        .iter()
        .map(|i| (i.service.clone(), i.topic.clone()))
        .collect();
    let mut sorted = names.clone();
    sorted.sort();
    assert_eq!(names, sorted);
    assert_eq!(names.len(), 5);
    assert_eq!(names[0], ("controller".into(), topics::ENCODER.name.into()));
    assert_eq!(
        a.facts.inputs, b.facts.inputs,
        "whichever heartbeat came first"
    );
    assert_eq!(
        a.facts.deadline_misses_by_service,
        b.facts.deadline_misses_by_service
    );
    assert_eq!(a.facts.faults_by_service, b.facts.faults_by_service);
    assert!(a.facts.shutdown_hold_confirmed);
    assert_eq!(a.facts.deadline_misses_by_service.values().sum::<u64>(), 5);
}

#[test]
fn a_dead_instances_counters_stay_in_the_totals_and_misses_are_taken_at_the_end() {
    let mut h = Harness::with(|_| {});
    h.start_all();
    let beat = |h: &mut Harness, misses: u64, faults: u64| {
        let mut b = health(
            ServiceId::Motor,
            h.pid(ServiceId::Motor),
            service_state::RUNNING,
        );
        b.deadline_misses = misses;
        b.faults = faults;
        h.event(Event::Health(b));
    };
    beat(&mut h, 4, 2);
    h.exit(ServiceId::Motor, false);
    h.actions();
    h.run_for(60 * MS, MS);
    beat(&mut h, 1, 1);
    h.event(Event::StopRequested);
    h.actions();
    // the shutdown's holds: counted by the motor, not as misses of the run
    beat(&mut h, 50, 3);
    let f = h.core.finished(None).facts;
    assert_eq!(f.deadline_misses_by_service["motor"], 5);
    assert_eq!(f.faults_by_service["motor"], 5, "2 carried + 3");
    assert_eq!(f.rejected_commands, 3, "this instance's");
    assert_eq!(f.restarts_by_service["motor"], 1);
    assert!(!f.shutdown_hold_confirmed, "no motor state: not confirmed");
}

#[test]
fn two_identical_lockstep_runs_give_summaries_that_differ_only_in_wall_clock_fields() {
    let profile = Profile::default();
    let rows = vec![
        crate::record::Row {
            t_s: 10.0,
            error_deg: 0.1,
            ..Default::default()
        };
        3
    ];
    let mut a = facts_with_beats_in(&GRAPH).facts;
    let mut reversed = GRAPH;
    reversed.reverse();
    let mut b = facts_with_beats_in(&reversed).facts;
    a.wall_s = 1.0;
    b.wall_s = 2.0;
    let sa = crate::record::Summary::new(&profile, &rows, a);
    let mut sb = crate::record::Summary::new(&profile, &rows, b);
    assert_ne!(sa, sb);
    sb.wall_s = sa.wall_s;
    sb.sim_speed = sa.sim_speed;
    assert_eq!(sa, sb);
}

impl Harness {
    /// A RUNNING heartbeat of `id` stamped now, its one input (`polyknee/encoder`, deadline
    /// 6 ms) having taken `samples` and missed `misses` deadlines so far.
    fn beat_inputs(&mut self, id: ServiceId, samples: u64, misses: u32) {
        let mut b = health(id, self.pid(id), service_state::RUNNING);
        b.header.stamp_ns = self.now;
        b.inputs[0] = InputHealth {
            misses,
            ..input(topics::ENCODER.name, samples)
        };
        self.event(Event::Health(b));
    }

    /// [`Harness::beat_inputs`] for every service of the graph.
    fn beats_all(&mut self, samples: u64, misses: u32) {
        for id in GRAPH {
            self.beat_inputs(id, samples, misses);
        }
    }
}

#[test]
fn healthy_while_every_service_is_heard_from_and_takes_its_inputs_within_their_deadlines() {
    let mut h = Harness::with(|_| {});
    assert_eq!(
        h.core.health_report(h.now),
        Err(Unhealthy::NotRunning("starting"))
    );
    h.core.start(h.now);
    h.actions();
    h.beat(ServiceId::PlantSim, service_state::READY);
    h.advance(MS);
    assert!(!h.core.healthy(h.now), "not before every service is READY");
    h.start_all_after_first();
    assert!(
        h.core.healthy(h.now),
        "READY is up: {:?}",
        h.core.health_report(h.now)
    );
    let mut n = 0;
    for _ in 0..5 {
        n += 50;
        h.advance(100 * MS);
        h.beats_all(n, 0);
        assert_eq!(h.core.health_report(h.now), Ok(()));
    }
    // late wake-ups: 2 missed deadlines of 6 ms in 100 ms are no fault
    n += 50;
    h.advance(100 * MS);
    h.beats_all(n, 2);
    assert_eq!(h.core.health_report(h.now), Ok(()));
    // an input that took nothing over a heartbeat interval
    h.advance(100 * MS);
    h.beats_all(n, 2);
    let fault = health::InputFault::NoSample {
        topic: topics::ENCODER.name,
        interval_ms: 100,
    };
    assert_eq!(
        h.core.health_report(h.now),
        Err(Unhealthy::Input {
            id: ServiceId::PlantSim,
            fault
        })
    );
    // samples again, but 9 misses × 6 ms cover more than half of the 100 ms
    n += 10;
    h.advance(100 * MS);
    h.beats_all(n, 11);
    let report = h.core.health_report(h.now);
    assert_eq!(
        report.as_ref().map_err(ToString::to_string),
        Err("plant-sim: input `polyknee/encoder` missed 9 deadlines of 6000 µs in 100 ms".into())
    );
    // in time again
    n += 50;
    h.advance(100 * MS);
    h.beats_all(n, 11);
    assert_eq!(h.core.health_report(h.now), Ok(()));
    // two heartbeats closer than 50 ms are not compared (a pair may hold no new sample)
    h.advance(10 * MS);
    h.beats_all(n, 11);
    assert_eq!(h.core.health_report(h.now), Ok(()));
    // a service not heard from for over a second (hung, stopped)
    for _ in 0..11 {
        n += 50;
        h.advance(100 * MS);
        for id in GRAPH.iter().filter(|i| **i != ServiceId::Controller) {
            h.beat_inputs(*id, n, 11);
        }
    }
    assert_eq!(
        h.core.health_report(h.now),
        Err(Unhealthy::Silent {
            id: ServiceId::Controller,
            silent_ms: 1100
        })
    );
    h.beat_inputs(ServiceId::Controller, n, 11);
    assert_eq!(h.core.health_report(h.now), Ok(()), "heard from again");
}

impl Harness {
    /// The ordered start after plant-sim's READY: every other service READY in turn.
    fn start_all_after_first(&mut self) {
        for id in &GRAPH[1..] {
            self.beat(*id, service_state::READY);
            self.advance(MS);
        }
        assert_eq!(self.core.phase(), Phase::Running);
    }
}

#[test]
fn a_dead_service_leaves_the_graph_unhealthy_until_its_new_instance_is_up() {
    let mut h = Harness::with(|p| p.supervisor.backoff_ms = 400);
    h.start_all();
    h.beats_all(10, 0);
    assert!(h.core.healthy(h.now));
    h.exit(ServiceId::Encoder, false);
    h.actions();
    assert_eq!(
        h.core.health_report(h.now),
        Err(Unhealthy::Down(ServiceId::Encoder))
    );
    // the whole back-off long (the others go on)
    for k in 1..=3 {
        h.advance(100 * MS);
        h.beats_all(10 + 50 * k, 0);
        assert_eq!(
            h.core.health_report(h.now),
            Err(Unhealthy::Down(ServiceId::Encoder))
        );
    }
    assert_eq!(spawns(&h.run_for(101 * MS, MS)), [(ServiceId::Encoder, 1)]);
    assert_eq!(
        h.core.health_report(h.now),
        Err(Unhealthy::NotUp(ServiceId::Encoder)),
        "its process runs, it is not up"
    );
    h.beat(ServiceId::Encoder, service_state::STARTING);
    assert_eq!(
        h.core.health_report(h.now),
        Err(Unhealthy::NotUp(ServiceId::Encoder))
    );
    h.beat(ServiceId::Encoder, service_state::READY);
    h.beats_all(250, 0);
    assert_eq!(h.core.health_report(h.now), Ok(()));
    // the stop sequence: not healthy from STOP on
    h.event(Event::StopRequested);
    h.actions();
    assert_eq!(
        h.core.health_report(h.now),
        Err(Unhealthy::NotRunning("stopping"))
    );
}

#[test]
fn restarts_exhausted_or_a_restart_stuck_in_its_back_off_leave_the_graph_unhealthy() {
    // exhausted: the run fails, never healthy again
    let mut h = Harness::with(|p| p.supervisor.max_restarts = 0);
    h.start_all();
    h.beats_all(10, 0);
    assert!(h.core.healthy(h.now));
    h.exit(ServiceId::Planner, false);
    assert!(failure(&h.actions()).is_some());
    h.beats_all(60, 0);
    assert_eq!(
        h.core.health_report(h.now),
        Err(Unhealthy::NotRunning("failed"))
    );
    // a long back-off: the graph is down the whole time, while the supervisor runs on
    let mut h = Harness::with(|p| p.supervisor.backoff_ms = 30_000);
    h.start_all();
    h.exit(ServiceId::Planner, false);
    h.actions();
    for k in 0..29 {
        h.advance(S);
        h.beats_all(500 * k, 0);
        assert_eq!(
            h.core.health_report(h.now),
            Err(Unhealthy::Down(ServiceId::Planner)),
            "{k} s into the back-off"
        );
    }
}

#[test]
fn in_lockstep_no_deadline_is_supervised_and_inputs_are_not_judged() {
    let mut h = Harness::with(|p| p.run.lockstep = true);
    h.start_all();
    for _ in 0..5 {
        h.advance(100 * MS);
        h.beats_all(7, 1000);
    }
    assert_eq!(h.core.health_report(h.now), Ok(()));
}

/// `polyknee arm`/`disarm`/`stop`, acknowledged: each answer says what came of the request.
#[test]
fn operator_commands_are_answered_with_what_came_of_them() {
    use OperatorAnswer::{Done, Refused, Stopping};
    let mut h = Harness::with(|p| p.run.arming = Arming::Manual);
    h.core.start(h.now);
    h.actions();
    let early = h.core.handle_operator(h.now, OperatorCommand::Arm);
    assert_eq!(
        early,
        Refused("the graph is starting: arming follows the graph being up".into())
    );
    h.start_all();
    h.all_running();
    assert_eq!(
        h.core.handle_operator(h.now, OperatorCommand::Arm),
        Done("armed".into())
    );
    let a = h.advance(MS);
    assert!(h.core.armed());
    assert_eq!(sends(&a), [(run_command::START, true, 0)]);
    assert_eq!(
        h.core.handle_operator(h.now, OperatorCommand::Disarm),
        Done("disarmed: the motor holds".into())
    );
    h.advance(MS);
    assert!(!h.core.armed());
    // the motor killed: the arm is refused naming it
    h.exit(ServiceId::Motor, false);
    h.actions();
    assert_eq!(
        h.core.handle_operator(h.now, OperatorCommand::Arm),
        Refused("motor is down (restarting); arm again once it runs".into())
    );
    h.advance(MS);
    assert!(!h.core.armed(), "a refused arm arms nothing");
    // stop: accepted, then the stop sequence runs as for `polyknee stop` on the topic
    assert_eq!(
        h.core
            .handle_operator(h.now, OperatorCommand::Stop { pid: 42 }),
        Stopping("stop accepted: the motor holds, the services stop".into())
    );
    assert!(matches!(h.core.phase(), Phase::Stopping(_)));
    assert!(
        logs(&h.actions())
            .iter()
            .any(|l| l.contains("stop requested by `polyknee stop` (pid 42)"))
    );
    assert_eq!(
        h.core
            .handle_operator(h.now, OperatorCommand::Stop { pid: 43 }),
        Stopping("already stopping".into())
    );
    assert!(matches!(
        h.core.handle_operator(h.now, OperatorCommand::Disarm),
        Refused(t) if t.starts_with("the graph is stopping")
    ));
}

#[test]
fn an_arm_on_an_auto_profile_is_refused_as_not_manual() {
    let mut h = Harness::with(|_| {});
    h.start_all();
    assert_eq!(
        h.core.handle_operator(h.now, OperatorCommand::Arm),
        OperatorAnswer::Refused(
            "not a manual-arming profile: run.arming = \"auto\" arms the graph itself (armed now)"
                .into()
        )
    );
    assert_eq!(
        h.core.handle_operator(h.now, OperatorCommand::Disarm),
        OperatorAnswer::Done("disarmed: the motor holds".into()),
        "a disarm is always taken"
    );
}
