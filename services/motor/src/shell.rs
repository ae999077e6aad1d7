//! Wiring: `polyknee/motor/command` → [`MotorNode`] (guard, drive, the command's watchdog) →
//! `polyknee/motor/state`; with the model-level motor also `polyknee/plant/state` in (its
//! encoder and torque read the simulated pump's shaft).

use std::time::Duration;

use polyknee_common::msg::{EncoderSample, MotorCommand, MotorState, PlantState, ServiceId};
use polyknee_common::node::Node;
use polyknee_common::profile::{CanTransportKind, MotorBackend as Backend};
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc::{self, IpcError, PortListener};
use polyknee_runtime::runner::{self, Inputs, Outputs};
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use polyknee_common::inject::can::CanFaultGate;

use crate::backend::{MotorBackend, SimMotor};
use crate::can_fault::FaultyLink;
use crate::core::MotorCore;
use crate::epos4::CanLink;
use crate::node::{MotorInput, MotorNode};

/// Runs the motor service until STOP or a signal; leaves the drive holding.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let ctx = ServiceContext::open(ServiceId::Motor, args)?;
    // ports first: once the drive is enabled its RPDO watchdog wants a cycle every period
    let commands =
        ctx.domain
            .subscriber(&ctx.node, &topics::MOTOR_COMMAND, topics::CONTROL_BUFFER)?;
    let state = ctx.domain.publisher(&ctx.node, &topics::MOTOR_STATE)?;
    // the freshest knee angle, for the range-of-motion guard
    let encoder = ctx
        .domain
        .subscriber(&ctx.node, &topics::ENCODER, topics::CONTROL_BUFFER)?;
    // the model-level motor's encoder and torque read the simulated plant
    let plant = match ctx.profile.services.motor {
        Backend::Sim => Some(ctx.domain.subscriber(
            &ctx.node,
            &topics::PLANT_STATE,
            topics::CONTROL_BUFFER,
        )?),
        Backend::Epos4 => None,
    };
    let ports = Ports {
        commands,
        encoder,
        plant,
        state,
    };
    let p = &ctx.profile;
    match p.services.motor {
        Backend::Sim => {
            let b = SimMotor::of_profile(p);
            run_with(ctx, ports, b)
        }
        Backend::Epos4 => match p.can.transport {
            CanTransportKind::Cannelloni => {
                let bus = polyknee_transport::cannelloni::UdpCannelloni::open(&p.can.cannelloni)
                    .map_err(|e| ServiceError::Model(format!("motor: cannelloni link: {e}")))?;
                with_can_faults(ctx, ports, bus, "cannelloni")
            }
            CanTransportKind::Socketcan => {
                let bus = crate::socketcan::SocketCanTransport::open(&p.can.interface)
                    .map_err(|e| ServiceError::Model(e.to_string()))?;
                with_can_faults(ctx, ports, bus, "SocketCAN")
            }
        },
    }
}

/// The EPOS4 on `bus`, behind the profile's CAN faults if it lists any (`motor:can-drop`,
/// `motor:can-delay`).
fn with_can_faults<T: CanLink>(
    ctx: ServiceContext,
    ports: Ports,
    bus: T,
    link: &str,
) -> Result<(), ServiceError> {
    let gate = CanFaultGate::for_profile(&ctx.profile);
    if gate.is_empty() {
        epos4_on(ctx, ports, bus, link)
    } else {
        epos4_on(ctx, ports, FaultyLink::new(bus, gate), link)
    }
}

/// Connects the EPOS4 on `bus` (enabled at 0 rpm) and runs.
fn epos4_on<T: CanLink>(
    ctx: ServiceContext,
    ports: Ports,
    bus: T,
    link: &str,
) -> Result<(), ServiceError> {
    let p = &ctx.profile;
    let drive_cfg =
        crate::epos4::drive_config(p).map_err(|e| ServiceError::Model(e.to_string()))?;
    let drive = crate::epos4::Epos4::connect(
        &drive_cfg,
        &p.sensing,
        bus,
        p.run.period_ns(),
        Duration::from_secs(10),
    )
    .map_err(|e| ServiceError::Model(e.to_string()))?;
    tracing::info!(
        "motor: EPOS4 node {} enabled (CSV) over {link}",
        p.drive.node_id
    );
    run_with(ctx, ports, drive)
}

/// The motor's ports: commands, the encoder (and the plant, for the model-level motor) in,
/// its state out.
pub struct Ports {
    commands: ipc::Sub<MotorCommand>,
    /// The freshest knee angle, for the range-of-motion guard (it does not wake the loop).
    encoder: ipc::Sub<EncoderSample>,
    /// The simulated plant's state, for the model-level motor's sensors (it does not wake the
    /// loop).
    plant: Option<ipc::Sub<PlantState>>,
    state: ipc::Pub<MotorState>,
}

/// The motor's subscribers.
struct Subs {
    commands: ipc::Sub<MotorCommand>,
    encoder: ipc::Sub<EncoderSample>,
    plant: Option<ipc::Sub<PlantState>>,
}

impl<B: MotorBackend> Inputs<MotorNode<B>> for Subs {
    fn take(&self, node: &mut MotorNode<B>) -> Result<(), IpcError> {
        self.commands
            .drain(|c| node.handle_input(MotorInput::Command(c), now_ns()))?;
        self.encoder
            .drain(|e| node.handle_input(MotorInput::Encoder(e), now_ns()))?;
        // after the commands: the plant published state k before command k was made, so once
        // command k is taken, state k is here too
        if let Some(plant) = &self.plant {
            plant.drain(|p| node.handle_input(MotorInput::Plant(p), now_ns()))?;
        }
        Ok(())
    }
    fn awaited(&self) -> Vec<&dyn ipc::Awaited> {
        vec![&self.commands]
    }
    fn listeners(&self) -> Vec<&PortListener> {
        vec![self.commands.listener()]
    }
    fn wait_device(&self, node: &MotorNode<B>, timeout: Duration) {
        node.core.wait_link(timeout);
    }
}

/// The motor's publisher.
struct Pubs {
    state: ipc::Pub<MotorState>,
}

impl<B: MotorBackend> Outputs<MotorNode<B>> for Pubs {
    fn put(&mut self, s: MotorState) -> Result<(), IpcError> {
        self.state.publish(s)
    }
}

fn run_with<B: MotorBackend>(
    mut ctx: ServiceContext,
    ports: Ports,
    backend: B,
) -> Result<(), ServiceError> {
    let mut node = MotorNode::new(&ctx.profile, backend);
    let Some(start) = wait_for_start_idling(&mut ctx, &mut node.core)? else {
        node.core.shutdown_backend();
        return Ok(());
    };
    let subs = Subs {
        commands: ports.commands,
        encoder: ports.encoder,
        plant: ports.plant,
    };
    let mut pubs = Pubs { state: ports.state };
    runner::run(&mut ctx, &mut node, &subs, &mut pubs, &start)
}

/// Waits for START while keeping the drive alive (its idle cycle once a period).
fn wait_for_start_idling<B: MotorBackend>(
    ctx: &mut ServiceContext,
    core: &mut MotorCore<B>,
) -> Result<Option<polyknee_common::msg::RunControl>, ServiceError> {
    let period_ns = ctx.profile.run.period_ns();
    let mut next_idle = now_ns();
    ctx.wait_for_start_with(Duration::from_nanos(period_ns), || {
        let now = now_ns();
        if now >= next_idle {
            core.idle(now);
            next_idle = now + period_ns;
        }
        Ok(())
    })
}
