//! The lockstep graph in one thread: the five service nodes, no processes and no IPC. Each
//! sample goes to its topic's subscribers in the order the lockstep chain delivers it (plant →
//! motor (the model-level motor's sensors), encoder → planner, controller, motor; planner → controller → motor → controller, plant), and
//! each node's outputs are taken as its process's runner takes them, so a batch run and a
//! multi-process lockstep run of the same profile give the same rows. The rules of a tick
//! (de-duplication, injection, publish order, the lockstep window) are the nodes' own
//! ([`polyknee_common::node::Node`]); this loop only routes samples. Used for tests, sweeps and
//! convergence.

use std::collections::VecDeque;

use polyknee_common::msg::{
    ControllerStatus, EncoderSample, MotorState, PlantState, ReferenceSample, RunControl,
    run_command,
};
use polyknee_common::node::{Node, Wake};
use polyknee_common::profile::Profile;
use polyknee_controller::node::{ControllerInput, ControllerNode, ControllerOutput};
use polyknee_encoder::node::{EncoderNode, Source};
use polyknee_motor::backend::{MotorBackend, SimMotor};
use polyknee_motor::node::{MotorInput, MotorNode};
use polyknee_planner::node::PlannerNode;
use polyknee_plant_sim::core::PlantSimCore;
use polyknee_plant_sim::node::{PlantDevices, PlantNode};
use polyknee_runtime::clock::now_ns;

use crate::record::Row;

mod wire;

/// A profile one of the five nodes cannot be built from.
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    /// The plant (kinematics, planner start angle, hydraulics).
    #[error(transparent)]
    Plant(#[from] polyknee_plant_sim::core::PlantSimError),
    /// The encoder core.
    #[error("encoder: {0}")]
    Encoder(#[from] polyknee_encoder::core::EncoderCoreError),
    /// The planner core.
    #[error("planner: {0}")]
    Planner(#[source] polyknee_common::validate::ConfigError),
    /// The controller core.
    #[error("controller: {0}")]
    Controller(#[source] polyknee_common::validate::ConfigError),
    /// The simulated drive or the EPOS4 driver on it (sim-wire).
    #[error("motor: {0}")]
    Drive(String),
    /// A profile with a real device: a batch run has simulated devices only.
    #[error("{0}")]
    Hardware(String),
}

/// The five nodes of a simulation profile: the motor on `B`, the plant with devices `D`.
struct Graph<B, D> {
    plant: PlantNode<D>,
    encoder: EncoderNode,
    planner: PlannerNode,
    controller: ControllerNode,
    motor: MotorNode<B>,
    /// The motor subscribes to the plant's state (the model-level motor).
    motor_senses_plant: bool,
}

/// The most passes a batch run waits on the drive for one answer (each pass lets it serve).
const DEVICE_PASSES: usize = 1000;

impl<B: MotorBackend, D: PlantDevices> Graph<B, D> {
    fn new(profile: &Profile, motor: B, encoder: Source, devices: D) -> Result<Self, BatchError> {
        let core = PlantSimCore::new(profile)?;
        let motor_senses_plant = motor.senses_plant();
        Ok(Self {
            motor_senses_plant,
            plant: PlantNode::new(profile, core, devices),
            encoder: EncoderNode::new(profile, encoder)?,
            planner: PlannerNode::new(profile).map_err(BatchError::Planner)?,
            controller: ControllerNode::new(profile).map_err(BatchError::Controller)?,
            motor: MotorNode::new(profile, motor),
        })
    }

    /// The motor's next state, waiting on its drive while it awaits an answer (as its runner
    /// does).
    fn next_motor_state(&mut self) -> Option<MotorState> {
        for _ in 0..DEVICE_PASSES {
            if let Some(m) = self.motor.poll_output() {
                return Some(m);
            }
            if !matches!(self.motor.poll_timeout(), Wake::Device { .. }) {
                return None;
            }
            self.motor.core.wait_link(std::time::Duration::ZERO);
        }
        None
    }

    /// START (and the run control every runner hands its node right after) at `now_ns`.
    fn start(&mut self, run: &RunControl, now_ns: u64) {
        self.plant.handle_start(run, now_ns);
        self.encoder.handle_start(run, now_ns);
        self.planner.handle_start(run, now_ns);
        self.controller.handle_start(run, now_ns);
        self.motor.handle_start(run, now_ns);
        self.plant.handle_control(run, now_ns);
        self.motor.handle_control(run, now_ns);
    }

    /// Plant state `p` down the chain, each node's outputs handed to its topic's subscribers
    /// as they come (plant → encoder → planner, controller, motor; planner → controller →
    /// motor → controller, plant); the rows of the ticks completed, the plant's next states
    /// queued in `next`.
    fn plant_state(&mut self, p: PlantState, at: &Clock, out: &mut Collect) {
        out.tick.plant = Some(p);
        // the motor's subscriber has state k before command k comes (the motor shell drains
        // it after the commands, before applying them)
        if self.motor_senses_plant {
            self.motor
                .handle_input(MotorInput::Plant(p), at.of(p.header.tick));
        }
        self.encoder.handle_input(p, at.of(p.header.tick));
        while let Some(e) = self.encoder.poll_output() {
            let now_ns = at.of(e.header.tick);
            out.tick.encoder = Some(e);
            self.planner.handle_input(e, now_ns);
            self.controller
                .handle_input(ControllerInput::Encoder(e), now_ns);
            self.motor.handle_input(MotorInput::Encoder(e), now_ns);
            while let Some(r) = self.planner.poll_output() {
                out.tick.reference = Some(r);
                self.controller
                    .handle_input(ControllerInput::Reference(r), at.of(r.header.tick));
                self.controller_outputs(at, out);
            }
        }
    }

    /// The controller's outputs: the status kept for the row, each command to the motor and
    /// its state on to the controller and the plant.
    fn controller_outputs(&mut self, at: &Clock, out: &mut Collect) {
        while let Some(o) = self.controller.poll_output() {
            let c = match o {
                ControllerOutput::Status(st) => {
                    out.tick.status = Some(st);
                    continue;
                }
                ControllerOutput::Command(c) => c,
            };
            self.motor
                .handle_input(MotorInput::Command(c), at.of(c.header.tick));
            while let Some(m) = self.next_motor_state() {
                let now_ns = at.of(m.header.tick);
                out.row(&m, at.period_s);
                self.controller
                    .handle_input(ControllerInput::Motor(m), now_ns);
                self.plant.handle_input(m, now_ns);
                while let Some(p) = self.plant.poll_output() {
                    out.next.push_back(p);
                }
            }
        }
    }
}

/// Lockstep time of a batch run: the start plus tick × period.
struct Clock {
    t0_ns: u64,
    period_ns: u64,
    period_s: f64,
}

impl Clock {
    fn of(&self, tick: u64) -> u64 {
        self.t0_ns + tick.saturating_mul(self.period_ns)
    }
}

/// What a batch run collects: the samples of the tick under way, the rows, and the plant's
/// states still to go down the chain.
struct Collect {
    tick: Tick,
    rows: Vec<Row>,
    next: VecDeque<PlantState>,
}

impl Collect {
    /// Motor state `m` closes its tick: its row, when the tick has every sample.
    fn row(&mut self, m: &MotorState, period_s: f64) {
        let t = &mut self.tick;
        if let (Some(e), Some(r), Some(st)) = (&t.encoder, &t.reference, &t.status) {
            let k = m.header.tick;
            self.rows.push(Row::from_samples(
                k as f64 * period_s,
                e,
                r,
                st,
                Some(m),
                t.plant.as_ref(),
            ));
        }
        (t.plant, t.encoder, t.reference, t.status) = (None, None, None, None);
    }
}

/// The samples of one tick, until its row is complete.
#[derive(Default)]
struct Tick {
    plant: Option<PlantState>,
    encoder: Option<EncoderSample>,
    reference: Option<ReferenceSample>,
    status: Option<ControllerStatus>,
}

/// Runs `profile` for `profile.run.duration_s` in one process; one row per control period.
/// The model-level motor, or (sim-wire) the EPOS4 driver on the simulated drive; the
/// model-level encoder or the AMT203-V driver on the simulated encoder.
pub fn run_batch(profile: &Profile) -> Result<Vec<Row>, BatchError> {
    let mut devices = wire::Devices::default();
    let encoder = wire::encoder(profile, &mut devices)?;
    match profile.services.motor {
        polyknee_common::profile::MotorBackend::Sim => {
            let motor = SimMotor::of_profile(profile);
            run_graph(profile, Graph::new(profile, motor, encoder, devices)?)
        }
        polyknee_common::profile::MotorBackend::Epos4 => {
            let motor = wire::epos4(profile, &mut devices)?;
            run_graph(profile, Graph::new(profile, motor, encoder, devices)?)
        }
    }
}

fn run_graph<B: MotorBackend, D: PlantDevices>(
    profile: &Profile,
    mut graph: Graph<B, D>,
) -> Result<Vec<Row>, BatchError> {
    let period_s = profile.run.period_s();
    let period_ns = profile.run.period_ns();
    let end_tick = profile.run.end_tick();
    // one run control for the whole run: started, armed, every tick recorded at once
    let run = RunControl {
        command: run_command::START,
        lockstep: 1,
        end_tick,
        ack_tick: end_tick,
        armed: 1,
        ..RunControl::default()
    };
    // lockstep time from the start, as every service's: a drive's clocks go on from it
    let at = Clock {
        t0_ns: now_ns(),
        period_ns,
        period_s,
    };
    graph.start(&run, at.t0_ns);
    let mut out = Collect {
        tick: Tick::default(),
        rows: Vec::with_capacity(end_tick as usize + 1),
        next: VecDeque::new(),
    };
    while let Some(p) = graph.plant.poll_output() {
        out.next.push_back(p);
    }
    while let Some(p) = out.next.pop_front() {
        graph.plant_state(p, &at, &mut out);
    }
    Ok(out.rows)
}
