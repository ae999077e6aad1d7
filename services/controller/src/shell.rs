//! Wiring: encoder + reference (same tick) → [`ControllerNode`] → motor command and status.

use polyknee_common::msg::{
    ControllerStatus, EncoderSample, MotorCommand, MotorState, ReferenceSample, ServiceId,
};
use polyknee_common::node::Node;
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc::{self, IpcError, PortListener};
use polyknee_runtime::runner::{self, Inputs, Outputs};
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use crate::node::{ControllerInput, ControllerNode, ControllerOutput};

/// The controller's subscribers.
struct Subs {
    encoder: ipc::Sub<EncoderSample>,
    reference: ipc::Sub<ReferenceSample>,
    /// The motor's actual speed, for the frozen-encoder check (no deadline of its own; it
    /// does not wake the loop).
    motor: ipc::Sub<MotorState>,
}

impl Inputs<ControllerNode> for Subs {
    fn take(&self, node: &mut ControllerNode) -> Result<(), IpcError> {
        use ControllerInput as I;
        self.encoder
            .drain(|s| node.handle_input(I::Encoder(s), now_ns()))?;
        // after the encoder: in lockstep, motor state k-1 is out before encoder sample k
        self.motor
            .drain(|m| node.handle_input(I::Motor(m), now_ns()))?;
        self.reference
            .drain(|r| node.handle_input(I::Reference(r), now_ns()))?;
        Ok(())
    }
    fn awaited(&self) -> Vec<&dyn ipc::Awaited> {
        vec![&self.encoder, &self.reference]
    }
    fn listeners(&self) -> Vec<&PortListener> {
        vec![self.encoder.listener(), self.reference.listener()]
    }
}

/// The controller's publishers.
struct Pubs {
    command: ipc::Pub<MotorCommand>,
    status: ipc::Pub<ControllerStatus>,
}

impl Outputs<ControllerNode> for Pubs {
    fn put(&mut self, out: ControllerOutput) -> Result<(), IpcError> {
        match out {
            ControllerOutput::Command(c) => self.command.publish(c),
            ControllerOutput::Status(s) => self.status.publish(s),
        }
    }
}

/// Runs the controller until STOP or a signal; leaves the actuator holding.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::Controller, args)?;
    let mut node = ControllerNode::new(&ctx.profile)
        .map_err(|e| ServiceError::Model(format!("controller: {e}")))?;
    let (d, n, buf) = (&ctx.domain, &ctx.node, topics::CONTROL_BUFFER);
    let subs = Subs {
        encoder: d.subscriber(n, &topics::ENCODER, buf)?,
        reference: d.subscriber(n, &topics::REFERENCE, buf)?,
        motor: d.subscriber(n, &topics::MOTOR_STATE, buf)?,
    };
    let mut pubs = Pubs {
        command: d.publisher(n, &topics::MOTOR_COMMAND)?,
        status: d.publisher(n, &topics::CONTROLLER_STATUS)?,
    };
    let Some(start) = ctx.wait_for_start()? else {
        return Ok(());
    };
    runner::run(&mut ctx, &mut node, &subs, &mut pubs, &start)
}
