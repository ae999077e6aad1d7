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

/// The five nodes of a simulation profile: the motor on `B`, the plant with devices `D`.
struct Graph<B, D> {
    plant: PlantNode<D>,
    encoder: EncoderNode,
    planner: PlannerNode,
    controller: ControllerNode,
    motor: MotorNode<B>,
}

/// The most passes a batch run waits on the drive for one answer (each pass lets it serve).
const DEVICE_PASSES: usize = 1000;

impl<B: MotorBackend, D: PlantDevices> Graph<B, D> {
    fn new(profile: &Profile, motor: B, encoder: Source, devices: D) -> Result<Self, BatchError> {
        let core = PlantSimCore::new(profile)?;
        Ok(Self {
            plant: PlantNode::new(profile, core, devices),
            encoder: EncoderNode::new(profile, encoder)?,
            planner: PlannerNode::new(profile).map_err(BatchError::Planner)?,
            controller: ControllerNode::new(profile).map_err(BatchError::Controller)?,
            motor: MotorNode::new(profile, motor),
        })
    }

    /// The motor's states, waiting on its drive while it awaits an answer (as its runner
    /// does).
    fn take_motor(&mut self, queue: &mut VecDeque<Sample>) {
        for _ in 0..DEVICE_PASSES {
            while let Some(m) = self.motor.poll_output() {
                queue.push_back(Sample::Motor(m));
            }
            if !matches!(self.motor.poll_timeout(), Wake::Device { .. }) {
                return;
            }
            self.motor.core.wait_link(std::time::Duration::ZERO);
        }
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
                self.take_motor(queue);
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
/// The model-level motor, or (sim-wire) the EPOS4 driver on the simulated drive; the
/// model-level encoder or the AMT203-V driver on the simulated encoder.
pub fn run_batch(profile: &Profile) -> Result<Vec<Row>, BatchError> {
    let mut devices = wire::Devices::default();
    let encoder = wire::encoder(profile, &mut devices)?;
    match profile.services.motor {
        polyknee_common::profile::MotorBackend::Sim => {
            let motor = SimMotor::new(&profile.motor, profile.hydraulics.step_us * 1e-6);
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
    let t0_ns = now_ns();
    let mut queue = VecDeque::new();
    graph.start(&run, t0_ns, &mut queue);
    let mut rows = Vec::with_capacity(end_tick as usize + 1);
    let mut tick = Tick::default();
    while let Some(s) = queue.pop_front() {
        let now_ns = t0_ns + tick_of(&s).saturating_mul(period_ns);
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
