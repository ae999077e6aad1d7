//! Wiring: `polyknee/encoder` (tick) → [`PlannerNode`] → `polyknee/reference`.

use polyknee_common::msg::ServiceId;
use polyknee_common::topics;
use polyknee_runtime::runner::{self, OneInput, OneOutput};
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use crate::node::PlannerNode;

/// Runs the planner until STOP or a signal.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::Planner, args)?;
    let mut node =
        PlannerNode::new(&ctx.profile).map_err(|e| ServiceError::Model(format!("planner: {e}")))?;
    let encoder = ctx
        .domain
        .subscriber(&ctx.node, &topics::ENCODER, topics::CONTROL_BUFFER)?;
    let reference = ctx.domain.publisher(&ctx.node, &topics::REFERENCE)?;
    let Some(start) = ctx.wait_for_start()? else {
        return Ok(());
    };
    let (inputs, mut outputs) = (OneInput(encoder), OneOutput(reference));
    runner::run(&mut ctx, &mut node, &inputs, &mut outputs, &start)
}
