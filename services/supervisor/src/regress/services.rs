//! One replay loop per service: the recorded inputs through the core's entry points, in the
//! order and with the pairing the service's shell uses in lockstep, each output compared.

use std::collections::BTreeMap;

use polyknee_common::inject::FaultInjector;
use polyknee_common::msg::{
    ControllerStatus, EncoderSample, HasHeader, MotorCommand, MotorState, PlantState,
    ReferenceSample, RunControl, ServiceId, controller_state, encoder_status,
};
use polyknee_common::profile::{EncoderBackend, MotorBackend};
use polyknee_common::timing;
use polyknee_common::topics;
use polyknee_controller::core::ControllerCore;
use polyknee_controller::pairing::Decision;
use polyknee_encoder::backend::{EncoderBackend as _, SimEncoder};
use polyknee_encoder::core::EncoderCore;
use polyknee_motor::backend::SimMotor;
use polyknee_motor::core::MotorCore;
use polyknee_planner::core::PlannerCore;
use polyknee_plant_sim::core::PlantSimCore;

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

/// The ticks of `samples` the way every shell takes them: in order, each tick once, a tick
/// not newer than the last one handled skipped.
fn fresh_ticks<T: HasHeader>(samples: &[T]) -> impl Iterator<Item = &T> {
    let mut last: Option<u64> = None;
    samples.iter().filter(move |s| {
        let t = s.header().tick;
        let fresh = last.is_none_or(|l| t > l);
        if fresh {
            last = Some(t);
        }
        fresh
    })
}

/// Controller: encoder sample k, the references up to tick k and the motor's states of the
/// ticks before k handed to its input pairing as the shell drains them; each decision of the
/// pairing (a step on the pair of tick k → motor command k with the injected faults and status
/// k, or a stale hold) as the shell takes it; at the end, the shell's leaving hold when the
/// recording has it.
pub fn controller(run: &RecordedRun, cmp: &mut Comparer) -> Result<(), ReplayError> {
    let p = &run.profile;
    let encoder = run.inputs::<EncoderSample>()?;
    let references = run.inputs::<ReferenceSample>()?;
    let motor = run.inputs::<MotorState>()?;
    let (rec_cmd, rec_status) = (
        run.outputs::<MotorCommand>()?,
        run.outputs::<ControllerStatus>()?,
    );
    let mut core =
        ControllerCore::new(p).map_err(|e| core_err(Service::Controller)(e.to_string()))?;
    let mut faults = FaultInjector::for_service(p, ServiceId::Controller);
    // lockstep: the pairing without deadlines, from the START the recording holds
    core.inputs
        .start(run.start().map_or(0, |s| timing::start_of(&s)));
    let (mut next_motor, mut next_ref) = (0usize, 0usize);
    // two publishers, two sequences
    let (mut st_seq, mut cmd_seq) = (0u64, 0u64);
    let (cmd_topic, st_topic) = (topics::MOTOR_COMMAND.name, topics::CONTROLLER_STATUS.name);
    for enc in &encoder {
        let (tick, now) = (enc.header.tick, enc.header.stamp_ns);
        core.inputs.on_encoder(*enc, now);
        // in lockstep motor state k-1 is out before encoder sample k
        while let Some(m) = motor.get(next_motor).filter(|m| m.header.tick < tick) {
            core.on_motor_state(m);
            next_motor += 1;
        }
        while let Some(r) = references.get(next_ref).filter(|r| r.header.tick <= tick) {
            core.inputs.on_reference(*r, r.header.stamp_ns.max(now));
            next_ref += 1;
        }
        let (cmd, st) = match core.inputs.poll(now) {
            Some(Decision::Step(e, r)) => {
                let (mut cmd, st) = core.step(&e, &r);
                faults.command(e.header.tick, &mut cmd);
                (cmd, st)
            }
            Some(Decision::Hold(t)) => core.stale_hold(t, controller_state::HOLD_STALE),
            None => continue,
        };
        let (cmd, st) = (with_seq(cmd, &mut cmd_seq), with_seq(st, &mut st_seq));
        cmp.check(st_topic, st.header.tick, &rec_status, &st);
        cmp.check(cmd_topic, cmd.header.tick, &rec_cmd, &cmd);
    }
    let stop = core.inputs.last_done().map_or(0, |t| t.saturating_add(1));
    if rec_cmd.contains_key(&stop) {
        let (cmd, _) = core.hold(stop, controller_state::HOLD_STALE);
        cmp.check(cmd_topic, stop, &rec_cmd, &with_seq(cmd, &mut cmd_seq));
    }
    cmp.unmatched(cmd_topic, &rec_cmd);
    cmp.unmatched(st_topic, &rec_status);
    Ok(())
}

/// Planner: encoder sample k (its tick) → reference k.
pub fn planner(run: &RecordedRun, cmp: &mut Comparer) -> Result<(), ReplayError> {
    let encoder = run.inputs::<EncoderSample>()?;
    let recorded = run.outputs::<ReferenceSample>()?;
    let core =
        PlannerCore::new(&run.profile).map_err(|e| core_err(Service::Planner)(e.to_string()))?;
    let mut seq = 0;
    for enc in fresh_ticks(&encoder) {
        let tick = enc.header.tick;
        let r = with_seq(core.reference(tick), &mut seq);
        cmp.check(topics::REFERENCE.name, tick, &recorded, &r);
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
/// tick k, armed as the supervisor said → motor state k; at the end, the shell's leaving hold
/// (no command, no knee angle) when the recording has it.
pub fn motor(run: &RecordedRun, cmp: &mut Comparer) -> Result<(), ReplayError> {
    let p = &run.profile;
    if p.services.motor != MotorBackend::Sim {
        return Err(ReplayError::Backend {
            service: Service::Motor,
            backend: format!("{:?}", p.services.motor).to_lowercase(),
        });
    }
    let commands = run.inputs::<MotorCommand>()?;
    let knee: BTreeMap<u64, f64> = run
        .inputs::<EncoderSample>()?
        .into_iter()
        .filter(|e| e.status == encoder_status::OK)
        .map(|e| (e.header.tick, e.knee_deg))
        .collect();
    let mut runs = run.inputs::<RunControl>()?;
    runs.sort_by_key(|r| r.header.stamp_ns);
    let recorded = run.outputs::<MotorState>()?;
    let stamp = |tick: u64, or: u64| {
        recorded
            .get(&tick)
            .and_then(|v| v["header"]["stamp_ns"].as_u64())
            .unwrap_or(or)
    };
    let (period_ns, period_s) = (p.run.period_ns(), p.run.period_s());
    let backend = SimMotor::new(&p.motor, p.hydraulics.step_us * 1e-6);
    let mut core = MotorCore::new(backend, &p.safety);
    core.set_lockstep(true);
    let (mut last, mut seq) = (None, 0u64);
    for c in fresh_ticks(&commands) {
        let tick = c.header.tick;
        core.guard
            .set_armed(armed_at(&runs, stamp(tick, c.header.stamp_ns)));
        let k = knee.range(..=tick).next_back().map(|(_, k)| *k);
        let s = core.period(tick, tick.saturating_mul(period_ns), Some(c), k, period_s);
        cmp.check(
            topics::MOTOR_STATE.name,
            tick,
            &recorded,
            &with_seq(s, &mut seq),
        );
        last = Some(tick);
    }
    if let Some(stop) = last
        .and_then(|t| t.checked_add(1))
        .filter(|t| recorded.contains_key(t))
    {
        core.guard.set_armed(armed_at(&runs, stamp(stop, u64::MAX)));
        let s = core.period(stop, stop.saturating_mul(period_ns), None, None, period_s);
        cmp.check(
            topics::MOTOR_STATE.name,
            stop,
            &recorded,
            &with_seq(s, &mut seq),
        );
    }
    cmp.unmatched(topics::MOTOR_STATE.name, &recorded);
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
    let mut core = EncoderCore::new(p).map_err(|e| core_err(Service::Encoder)(e.to_string()))?;
    let e = &p.encoder;
    let mut sim = SimEncoder::new(e.counts_per_turn as u32, e.noise_counts, p.run.seed);
    let mut faults = FaultInjector::for_service(p, ServiceId::Encoder);
    let mut seq = 0;
    for s in fresh_ticks(&plant) {
        let tick = s.header.tick;
        sim.set_truth(s.encoder_deg);
        let counts = sim.read_counts().ok().map(|c| faults.counts(tick, c).0);
        let out = with_seq(core.convert(tick, counts), &mut seq);
        cmp.check(topics::ENCODER.name, tick, &recorded, &out);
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
    let mut core = PlantSimCore::new(p).map_err(|e| core_err(Service::PlantSim)(e.to_string()))?;
    let end_tick = run.start().map_or(u64::MAX, |s| s.end_tick);
    let period_s = p.run.period_s();
    // the first state of tick 0 recorded is the one before START (seq 0) when the recorder
    // was up in time, else the one at START (seq 1)
    let mut seq = 0u64;
    let before_start = with_seq(core.state(0), &mut seq);
    let at_start = with_seq(core.state(0), &mut seq);
    let first_seq = recorded
        .get(&0)
        .and_then(|v| v["header"]["seq"].as_u64())
        .unwrap_or(0);
    let s0 = if first_seq == 0 {
        before_start
    } else {
        at_start
    };
    cmp.check(topic, 0, &recorded, &s0);
    let mut tick = 0u64;
    for m in fresh_ticks(&motor) {
        if m.header.tick != tick || tick >= end_tick {
            continue;
        }
        core.advance(period_s, m.speed_start_rpm, m.speed_rpm);
        tick += 1;
        let s = with_seq(core.state(tick), &mut seq);
        cmp.check(topic, tick, &recorded, &s);
    }
    cmp.unmatched(topic, &recorded);
    Ok(())
}
