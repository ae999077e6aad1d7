//! Wiring: `polyknee/encoder` (tick) → [`PlannerNode`] → `polyknee/reference`.

use polyknee_common::msg::{EncoderSample, ReferenceSample, ServiceId};
use polyknee_common::node::Node;
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc::{self, IpcError, PortListener};
use polyknee_runtime::runner::{self, Inputs, Outputs};
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use crate::node::PlannerNode;

/// The planner's subscriber.
struct Subs {
    encoder: ipc::Sub<EncoderSample>,
}

impl Inputs<PlannerNode> for Subs {
    fn take(&self, node: &mut PlannerNode) -> Result<(), IpcError> {
        self.encoder.drain(|s| node.handle_input(s, now_ns()))?;
        Ok(())
    }
    fn awaited(&self) -> Vec<&dyn ipc::Awaited> {
        vec![&self.encoder]
    }
    fn listeners(&self) -> Vec<&PortListener> {
        vec![self.encoder.listener()]
    }
}

/// The planner's publisher.
struct Pubs {
    reference: ipc::Pub<ReferenceSample>,
}

impl Outputs<PlannerNode> for Pubs {
    fn put(&mut self, r: ReferenceSample) -> Result<(), IpcError> {
        self.reference.publish(r)
    }
}

/// Runs the planner until STOP or a signal.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::Planner, args)?;
    let mut node =
        PlannerNode::new(&ctx.profile).map_err(|e| ServiceError::Model(format!("planner: {e}")))?;
    let subs = Subs {
        encoder: ctx
            .domain
            .subscriber(&ctx.node, &topics::ENCODER, topics::CONTROL_BUFFER)?,
    };
    let mut pubs = Pubs {
        reference: ctx.domain.publisher(&ctx.node, &topics::REFERENCE)?,
    };
    let Some(start) = ctx.wait_for_start()? else {
        return Ok(());
    };
    runner::run(&mut ctx, &mut node, &subs, &mut pubs, &start)
}
