//! Wiring: `polyknee/encoder` (tick) → core → `polyknee/reference`.

use std::time::Duration;

use polyknee_common::msg::{ServiceId, service_state};
use polyknee_common::timing::InputClock;
use polyknee_common::topics;
use polyknee_runtime::ipc;
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use crate::core::PlannerCore;

/// Runs the planner until STOP or a signal.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::Planner, args)?;
    let core =
        PlannerCore::new(&ctx.profile).map_err(|e| ServiceError::Model(format!("planner: {e}")))?;
    let encoder = ctx
        .domain
        .subscriber(&ctx.node, &topics::ENCODER, topics::CONTROL_BUFFER)?;
    let mut publisher = ctx.domain.publisher(&ctx.node, &topics::REFERENCE)?;
    let Some(start) = ctx.wait_for_start()? else {
        return Ok(());
    };
    let run = ctx.run_control();
    let ws = ipc::waitset()?;
    let _guards = ipc::attach_all(&ws, &[encoder.listener(), run.listener()])?;
    let deadline = topics::ENCODER.deadline(Duration::from_nanos(ctx.profile.run.period_ns()));
    let mut last_tick: Option<u64> = None;
    let mut ticks = Vec::new();
    let mut enc_clock = InputClock::new(
        &topics::ENCODER,
        Duration::from_nanos(ctx.profile.run.period_ns()),
    );
    // figures from START; in real time the encoder's deadline, its first sample due a period in
    let lockstep = start.lockstep == 1;
    let start_fig_ns = polyknee_common::timing::start_of(&start);
    if lockstep {
        enc_clock.start(start_fig_ns);
    } else {
        let first_due_ns =
            polyknee_runtime::clock::now_ns().max(start.start_ns + ctx.profile.run.period_ns());
        enc_clock.arm(start_fig_ns, first_due_ns);
    }
    // lockstep: poll the encoder briefly before blocking; real time: block (rt has no planner)
    let spin = if lockstep {
        ctx.profile.run.lockstep_spin()
    } else {
        Duration::ZERO
    };
    loop {
        encoder.drain_timed(&mut enc_clock, |s| ticks.push(s.header.tick))?;
        for tick in ticks.drain(..) {
            if last_tick.is_some_and(|t| tick <= t) {
                continue;
            }
            last_tick = Some(tick);
            publisher.publish(core.reference(tick))?;
            ctx.counters.published += 1;
        }
        if !lockstep {
            enc_clock.check(polyknee_runtime::clock::now_ns());
        }
        ctx.counters.inputs[0] = enc_clock.health();
        ctx.counters.deadline_misses = polyknee_common::timing::misses_of(&ctx.counters.inputs);
        ctx.heartbeat(last_tick.unwrap_or(0), service_state::RUNNING);
        let timeout = deadline.max(Duration::from_millis(100));
        if ctx.should_stop() || !ipc::handoff(&ws, &[&encoder, &run], spin, timeout)? {
            break;
        }
    }
    ctx.send_health(last_tick.unwrap_or(0), service_state::STOPPING);
    Ok(())
}
