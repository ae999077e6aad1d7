//! One replay loop per service: the recorded inputs handed to the service's node
//! ([`polyknee_common::node::Node`], the same rules its process runs) in the order the lockstep
//! chain delivers them, each output compared.

use polyknee_common::msg::{
    ControllerStatus, EncoderSample, HasHeader, MotorCommand, MotorState, PlantState,
    ReferenceSample, RunControl, run_command,
};
use polyknee_common::node::Node;
use polyknee_common::profile::{EncoderBackend, MotorBackend};
use polyknee_common::topics;
use polyknee_controller::node::{ControllerInput, ControllerNode, ControllerOutput};
use polyknee_encoder::node::{EncoderNode, Source};
use polyknee_motor::backend::SimMotor;
use polyknee_motor::node::{MotorInput, MotorNode};
use polyknee_planner::node::PlannerNode;
use polyknee_plant_sim::core::PlantSimCore;
use polyknee_plant_sim::node::{NoDevices, PlantNode};

use super::compare::Comparer;
use super::tape::RecordedRun;
use super::{ReplayError, Service};

fn core_err(service: Service) -> impl Fn(String) -> ReplayError {
    move |detail| ReplayError::Core { service, detail }
}

/// Stamps `sample` with the sequence number a fresh publisher gives its `n`-th sample.
fn with_seq<T: HasHeader>(mut sample: T, n: &mut u64) -> T {
    sample.header_mut().seq = *n;
    *n += 1;
    sample
}

/// The lockstep START the recording holds (a lockstep START of its profile when it holds
/// none).
fn start_of(run: &RecordedRun) -> RunControl {
    run.start().unwrap_or(RunControl {
        command: run_command::START,
        lockstep: 1,
        end_tick: run.profile.run.end_tick(),
        ..RunControl::default()
    })
}

/// Controller: encoder sample k, the references up to tick k and the motor's states of the
/// ticks before k handed to its input pairing as the shell drains them; each decision of the
/// pairing (a step on the pair of tick k → motor command k with the injected faults and status
/// k, or a stale hold) as the shell takes it; at the end, the shell's leaving hold when the
/// recording has it.
pub fn controller(run: &RecordedRun, cmp: &mut Comparer) -> Result<(), ReplayError> {
    let encoder = run.inputs::<EncoderSample>()?;
    let references = run.inputs::<ReferenceSample>()?;
    let motor = run.inputs::<MotorState>()?;
    let (rec_cmd, rec_status) = (
        run.outputs::<MotorCommand>()?,
        run.outputs::<ControllerStatus>()?,
    );
    let mut node = ControllerNode::new(&run.profile)
        .map_err(|e| core_err(Service::Controller)(e.to_string()))?;
    node.handle_start(&start_of(run), 0);
    let (mut next_motor, mut next_ref) = (0usize, 0usize);
    // two publishers, two sequences
    let (mut st_seq, mut cmd_seq) = (0u64, 0u64);
    let (cmd_topic, st_topic) = (topics::MOTOR_COMMAND.name, topics::CONTROLLER_STATUS.name);
    let mut check = |node: &mut ControllerNode, cmp: &mut Comparer, only_recorded: bool| {
        while let Some(o) = node.poll_output() {
            match o {
                ControllerOutput::Status(st) => {
                    let st = with_seq(st, &mut st_seq);
                    cmp.check(st_topic, st.header.tick, &rec_status, &st);
                }
                ControllerOutput::Command(c) => {
                    let c = with_seq(c, &mut cmd_seq);
                    if !only_recorded || rec_cmd.contains_key(&c.header.tick) {
                        cmp.check(cmd_topic, c.header.tick, &rec_cmd, &c);
                    }
                }
            }
        }
    };
    for enc in &encoder {
        let (tick, now) = (enc.header.tick, enc.header.stamp_ns);
        node.handle_input(ControllerInput::Encoder(*enc), now);
        // in lockstep motor state k-1 is out before encoder sample k
        while let Some(m) = motor.get(next_motor).filter(|m| m.header.tick < tick) {
            node.handle_input(ControllerInput::Motor(*m), now);
            next_motor += 1;
        }
        while let Some(r) = references.get(next_ref).filter(|r| r.header.tick <= tick) {
            node.handle_input(ControllerInput::Reference(*r), r.header.stamp_ns.max(now));
            next_ref += 1;
        }
        check(&mut node, cmp, false);
    }
    // the shell's leaving hold, when the recording has it
    node.handle_stop(u64::MAX);
    check(&mut node, cmp, true);
    cmp.unmatched(cmd_topic, &rec_cmd);
    cmp.unmatched(st_topic, &rec_status);
    Ok(())
}

/// Planner: encoder sample k (its tick) → reference k.
pub fn planner(run: &RecordedRun, cmp: &mut Comparer) -> Result<(), ReplayError> {
    let encoder = run.inputs::<EncoderSample>()?;
    let recorded = run.outputs::<ReferenceSample>()?;
    let mut node =
        PlannerNode::new(&run.profile).map_err(|e| core_err(Service::Planner)(e.to_string()))?;
    node.handle_start(&start_of(run), 0);
    let mut seq = 0;
    for enc in &encoder {
        node.handle_input(*enc, enc.header.stamp_ns);
        while let Some(r) = node.poll_output() {
            let r = with_seq(r, &mut seq);
            cmp.check(topics::REFERENCE.name, r.header.tick, &recorded, &r);
        }
    }
    cmp.unmatched(topics::REFERENCE.name, &recorded);
    Ok(())
}

/// Whether the graph was armed for the motor state published at `stamp_ns`: the latest run
/// control before it in `runs` (sorted by stamp; none: not armed, as the shell's guard before
/// START).
fn armed_at(runs: &[RunControl], stamp_ns: u64) -> bool {
    let n = runs.partition_point(|r| r.header.stamp_ns <= stamp_ns);
    n.checked_sub(1)
        .and_then(|i| runs.get(i))
        .is_some_and(|r| r.armed == 1)
}

/// Motor (model level): command k with the knee angle of the newest valid encoder sample up to
/// tick k and the plant states up to tick k (its sensors read the newest), armed as the
/// supervisor said → motor state k; at the end, the shell's leaving hold (no command, no knee
/// angle) when the recording has it.
pub fn motor(run: &RecordedRun, cmp: &mut Comparer) -> Result<(), ReplayError> {
    let p = &run.profile;
    if p.services.motor != MotorBackend::Sim {
        return Err(ReplayError::Backend {
            service: Service::Motor,
            backend: format!("{:?}", p.services.motor).to_lowercase(),
        });
    }
    let commands = run.inputs::<MotorCommand>()?;
    let encoder = run.inputs::<EncoderSample>()?;
    let plant = run.inputs::<PlantState>()?;
    let mut runs = run.inputs::<RunControl>()?;
    runs.sort_by_key(|r| r.header.stamp_ns);
    let recorded = run.outputs::<MotorState>()?;
    let stamp = |tick: u64, or: u64| {
        recorded
            .get(&tick)
            .and_then(|v| v["header"]["stamp_ns"].as_u64())
            .unwrap_or(or)
    };
    let armed_then = |stamp_ns: u64| RunControl {
        armed: u32::from(armed_at(&runs, stamp_ns)),
        ..RunControl::default()
    };
    let mut node = MotorNode::new(p, SimMotor::of_profile(p));
    node.handle_start(&start_of(run), 0);
    let (mut next_enc, mut next_plant, mut seq) = (0usize, 0usize, 0u64);
    // the plant states the shell had taken when it applied the period of `tick`
    let mut plant_up_to = |node: &mut MotorNode<SimMotor>, tick: u64| {
        while let Some(s) = plant.get(next_plant).filter(|s| s.header.tick <= tick) {
            node.handle_input(MotorInput::Plant(*s), s.header.stamp_ns);
            next_plant += 1;
        }
    };
    let topic = topics::MOTOR_STATE.name;
    let mut last = None;
    // a command after the last recorded state came as the run stopped (the controller's
    // leaving hold): the motor had left its loop, as the recording shows
    let last_recorded = recorded.keys().next_back().copied().unwrap_or(0);
    for c in commands.iter().filter(|c| c.header.tick <= last_recorded) {
        let tick = c.header.tick;
        while let Some(e) = encoder.get(next_enc).filter(|e| e.header.tick <= tick) {
            node.handle_input(MotorInput::Encoder(*e), e.header.stamp_ns);
            next_enc += 1;
        }
        plant_up_to(&mut node, tick);
        node.handle_control(&armed_then(stamp(tick, c.header.stamp_ns)), 0);
        node.handle_input(MotorInput::Command(*c), c.header.stamp_ns);
        while let Some(s) = node.poll_output() {
            last = Some(s.header.tick);
            cmp.check(topic, s.header.tick, &recorded, &with_seq(s, &mut seq));
        }
    }
    // the shell's leaving hold, when the recording has it
    if let Some(stop) = last
        .and_then(|t| t.checked_add(1))
        .filter(|t| recorded.contains_key(t))
    {
        plant_up_to(&mut node, stop);
        node.handle_control(&armed_then(stamp(stop, u64::MAX)), 0);
        node.handle_stop(0);
        while let Some(s) = node.poll_output() {
            cmp.check(topic, stop, &recorded, &with_seq(s, &mut seq));
        }
    }
    cmp.unmatched(topic, &recorded);
    Ok(())
}

/// Encoder (model level): plant state k (the true linkage angle) → the simulated encoder's
/// counts (noise from the run's seed) → the injected faults → encoder sample k.
pub fn encoder(run: &RecordedRun, cmp: &mut Comparer) -> Result<(), ReplayError> {
    let p = &run.profile;
    if p.services.encoder != EncoderBackend::Sim {
        return Err(ReplayError::Backend {
            service: Service::Encoder,
            backend: format!("{:?}", p.services.encoder).to_lowercase(),
        });
    }
    let plant = run.inputs::<PlantState>()?;
    let recorded = run.outputs::<EncoderSample>()?;
    let mut node = EncoderNode::new(p, Source::sim(p))
        .map_err(|e| core_err(Service::Encoder)(e.to_string()))?;
    node.handle_start(&start_of(run), 0);
    let mut seq = 0;
    for s in &plant {
        node.handle_input(*s, s.header.stamp_ns);
        while let Some(out) = node.poll_output() {
            let out = with_seq(out, &mut seq);
            cmp.check(topics::ENCODER.name, out.header.tick, &recorded, &out);
        }
    }
    cmp.unmatched(topics::ENCODER.name, &recorded);
    Ok(())
}

/// Plant-sim (model-level motor, no simulated drive): its initial state twice (before START,
/// for late subscribers, and at START), then for motor state k of the current tick k the
/// period integrated from the state's start speed to its end speed → plant state k+1, up to
/// the run's end tick, as the shell's lockstep loop does.
pub fn plant_sim(run: &RecordedRun, cmp: &mut Comparer) -> Result<(), ReplayError> {
    let p = &run.profile;
    if p.services.sim_epos4 {
        return Err(ReplayError::Backend {
            service: Service::PlantSim,
            backend: "sim-epos4 (the drive's set point crosses CAN, not the recording)".into(),
        });
    }
    let motor = run.inputs::<MotorState>()?;
    let recorded = run.outputs::<PlantState>()?;
    let topic = topics::PLANT_STATE.name;
    let core = PlantSimCore::new(p).map_err(|e| core_err(Service::PlantSim)(e.to_string()))?;
    let mut node = PlantNode::new(p, core, NoDevices);
    let mut start = start_of(run);
    // every tick counts as recorded: the lockstep window never holds a replay back
    start.ack_tick = u64::MAX;
    // the first state of tick 0 recorded is the one before START (seq 0) when the recorder
    // was up in time, else the one at START (seq 1)
    let mut seq = 0u64;
    let before_start = with_seq(node.initial_state(), &mut seq);
    node.handle_start(&start, 0);
    node.handle_control(&start, 0);
    let first_seq = recorded
        .get(&0)
        .and_then(|v| v["header"]["seq"].as_u64())
        .unwrap_or(0);
    let mut states: Vec<PlantState> = Vec::new();
    while let Some(s) = node.poll_output() {
        states.push(with_seq(s, &mut seq));
    }
    match states.first() {
        Some(at_start) if first_seq != 0 => cmp.check(topic, 0, &recorded, at_start),
        _ => cmp.check(topic, 0, &recorded, &before_start),
    }
    for m in &motor {
        node.handle_input(*m, m.header.stamp_ns);
        while let Some(s) = node.poll_output() {
            let s = with_seq(s, &mut seq);
            cmp.check(topic, s.header.tick, &recorded, &s);
        }
    }
    cmp.unmatched(topic, &recorded);
    Ok(())
}
