//! The lockstep graph in one thread: the five service nodes, no processes and no IPC. Each
//! sample goes to its topic's subscribers in the order the lockstep chain delivers it (plant →
//! encoder → planner, controller, motor; planner → controller → motor → controller, plant), and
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
use polyknee_common::node::Node;
use polyknee_common::profile::Profile;
use polyknee_controller::node::{ControllerInput, ControllerNode, ControllerOutput};
use polyknee_encoder::node::{EncoderNode, Source};
use polyknee_motor::backend::SimMotor;
use polyknee_motor::node::{MotorInput, MotorNode};
use polyknee_planner::node::PlannerNode;
use polyknee_plant_sim::core::PlantSimCore;
use polyknee_plant_sim::node::{NoDevices, PlantNode};

use crate::record::Row;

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
}

/// One sample on one of the graph's data topics.
#[derive(Debug, Clone, Copy)]
enum Sample {
    Plant(PlantState),
    Encoder(EncoderSample),
    Reference(ReferenceSample),
    Status(ControllerStatus),
    Command(polyknee_common::msg::MotorCommand),
    Motor(MotorState),
}

/// The five nodes of a model-level simulation profile.
struct Graph {
    plant: PlantNode<NoDevices>,
    encoder: EncoderNode,
    planner: PlannerNode,
    controller: ControllerNode,
    motor: MotorNode<SimMotor>,
}

impl Graph {
    fn new(profile: &Profile) -> Result<Self, BatchError> {
        let core = PlantSimCore::new(profile)?;
        let backend = SimMotor::new(&profile.motor, profile.hydraulics.step_us * 1e-6);
        Ok(Self {
            plant: PlantNode::new(profile, core, NoDevices),
            encoder: EncoderNode::new(profile, Source::sim(profile))?,
            planner: PlannerNode::new(profile).map_err(BatchError::Planner)?,
            controller: ControllerNode::new(profile).map_err(BatchError::Controller)?,
            motor: MotorNode::new(profile, backend),
        })
    }

    /// START (and the run control every runner hands its node right after) at `now_ns`.
    fn start(&mut self, run: &RunControl, now_ns: u64, queue: &mut VecDeque<Sample>) {
        self.plant.handle_start(run, now_ns);
        self.encoder.handle_start(run, now_ns);
        self.planner.handle_start(run, now_ns);
        self.controller.handle_start(run, now_ns);
        self.motor.handle_start(run, now_ns);
        self.plant.handle_control(run, now_ns);
        self.motor.handle_control(run, now_ns);
        self.take_plant(queue);
    }

    /// Hands `s` to its topic's subscribers, queueing what they put out.
    fn deliver(&mut self, s: Sample, now_ns: u64, queue: &mut VecDeque<Sample>) {
        match s {
            Sample::Plant(p) => {
                self.encoder.handle_input(p, now_ns);
                while let Some(e) = self.encoder.poll_output() {
                    queue.push_back(Sample::Encoder(e));
                }
            }
            Sample::Encoder(e) => {
                self.planner.handle_input(e, now_ns);
                self.controller
                    .handle_input(ControllerInput::Encoder(e), now_ns);
                self.motor.handle_input(MotorInput::Encoder(e), now_ns);
                while let Some(r) = self.planner.poll_output() {
                    queue.push_back(Sample::Reference(r));
                }
            }
            Sample::Reference(r) => {
                self.controller
                    .handle_input(ControllerInput::Reference(r), now_ns);
                while let Some(o) = self.controller.poll_output() {
                    queue.push_back(match o {
                        ControllerOutput::Command(c) => Sample::Command(c),
                        ControllerOutput::Status(st) => Sample::Status(st),
                    });
                }
            }
            Sample::Status(_) => {}
            Sample::Command(c) => {
                self.motor.handle_input(MotorInput::Command(c), now_ns);
                while let Some(m) = self.motor.poll_output() {
                    queue.push_back(Sample::Motor(m));
                }
            }
            Sample::Motor(m) => {
                self.controller
                    .handle_input(ControllerInput::Motor(m), now_ns);
                self.plant.handle_input(m, now_ns);
                self.take_plant(queue);
            }
        }
    }

    fn take_plant(&mut self, queue: &mut VecDeque<Sample>) {
        while let Some(p) = self.plant.poll_output() {
            queue.push_back(Sample::Plant(p));
        }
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
pub fn run_batch(profile: &Profile) -> Result<Vec<Row>, BatchError> {
    let period_s = profile.run.period_s();
    let period_ns = profile.run.period_ns();
    let end_tick = profile.run.end_tick();
    let mut graph = Graph::new(profile)?;
    // one run control for the whole run: started, armed, every tick recorded at once
    let run = RunControl {
        command: run_command::START,
        lockstep: 1,
        end_tick,
        ack_tick: end_tick,
        armed: 1,
        ..RunControl::default()
    };
    let mut queue = VecDeque::new();
    graph.start(&run, 0, &mut queue);
    let mut rows = Vec::with_capacity(end_tick as usize + 1);
    let mut tick = Tick::default();
    while let Some(s) = queue.pop_front() {
        let now_ns = tick_of(&s).saturating_mul(period_ns);
        match s {
            Sample::Plant(p) => tick.plant = Some(p),
            Sample::Encoder(e) => tick.encoder = Some(e),
            Sample::Reference(r) => tick.reference = Some(r),
            Sample::Status(st) => tick.status = Some(st),
            Sample::Motor(m) => {
                let t = std::mem::take(&mut tick);
                if let (Some(e), Some(r), Some(st)) = (t.encoder, t.reference, t.status) {
                    let k = m.header.tick;
                    rows.push(Row::from_samples(
                        k as f64 * period_s,
                        &e,
                        &r,
                        &st,
                        Some(&m),
                        t.plant.as_ref(),
                    ));
                }
            }
            Sample::Command(_) => {}
        }
        graph.deliver(s, now_ns, &mut queue);
    }
    Ok(rows)
}

fn tick_of(s: &Sample) -> u64 {
    match s {
        Sample::Plant(p) => p.header.tick,
        Sample::Encoder(e) => e.header.tick,
        Sample::Reference(r) => r.header.tick,
        Sample::Status(st) => st.header.tick,
        Sample::Command(c) => c.header.tick,
        Sample::Motor(m) => m.header.tick,
    }
}
