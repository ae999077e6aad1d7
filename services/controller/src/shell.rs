//! Wiring: encoder + reference (same tick) → core → motor command and status.

use std::time::Duration;

use polyknee_common::clock::now_ns;
use polyknee_common::ipc;
use polyknee_common::msg::{ServiceId, controller_state, service_state};
use polyknee_common::service::{ServiceArgs, ServiceContext, ServiceError};
use polyknee_common::topics;

use crate::core::ControllerCore;
use crate::pairing::Decision;

/// Runs the controller until STOP or a signal.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::Controller, args)?;
    let mut core = ControllerCore::new(&ctx.profile)
        .map_err(|e| ServiceError::Model(format!("controller: {e}")))?;
    let encoder = ctx
        .domain
        .subscriber(&ctx.node, &topics::ENCODER, topics::CONTROL_BUFFER)?;
    let reference = ctx
        .domain
        .subscriber(&ctx.node, &topics::REFERENCE, topics::CONTROL_BUFFER)?;
    // the motor's actual speed, for the frozen-encoder check (no deadline of its own)
    let motor = ctx
        .domain
        .subscriber(&ctx.node, &topics::MOTOR_STATE, topics::CONTROL_BUFFER)?;
    let mut command = ctx.domain.publisher(&ctx.node, &topics::MOTOR_COMMAND)?;
    let mut status = ctx
        .domain
        .publisher(&ctx.node, &topics::CONTROLLER_STATUS)?;
    let Some(start) = ctx.wait_for_start()? else {
        return Ok(());
    };
    let lockstep = start.lockstep == 1;
    let run = ctx.run_control();
    let ws = ipc::waitset()?;
    let attach = |l| {
        ws.attach_notification(l)
            .map_err(|e| ServiceError::Model(format!("attach: {e:?}")))
    };
    let _g1 = attach(encoder.listener())?;
    let _g2 = attach(reference.listener())?;
    let _g3 = attach(run.listener())?;
    let period = Duration::from_nanos(ctx.profile.run.period_ns());
    let deadline = topics::ENCODER.deadline(period);
    // injected faults (`--inject controller:nan@T`): the motor guard must catch them
    let mut faults =
        polyknee_common::inject::FaultInjector::for_service(&ctx.profile, ServiceId::Controller);
    for a in faults.armed() {
        tracing::warn!("controller: injected fault armed: {a}");
    }
    let period_ns = ctx.profile.run.period_ns();
    let mut waiter = polyknee_common::rt::Waiter::new(
        ctx.profile
            .rt
            .for_service(polyknee_common::msg::ServiceId::Controller)
            .strategy(),
    );
    start_inputs(&mut core, &start, period_ns);
    loop {
        encoder.consume_events();
        reference.consume_events();
        run.consume_events();
        encoder.drain(|s| core.inputs.on_encoder(s, now_ns()))?;
        // after the encoder: in lockstep, motor state k-1 is out before encoder sample k
        motor.drain(|m| core.on_motor_state(&m))?;
        reference.drain(|r| core.inputs.on_reference(r, now_ns()))?;
        match core.inputs.poll(now_ns()) {
            Some(Decision::Step(enc, r)) => {
                let tick = enc.header.tick;
                let (mut cmd, st) = core.step(&enc, &r);
                if let Some(e) = faults.command(tick, &mut cmd) {
                    tracing::warn!("controller: injected fault: {e}");
                }
                // status first: once the motor answers tick k, everything of tick k is out
                // (the recorder relies on that order)
                status.publish(st)?;
                command.publish(cmd)?;
                ctx.counters.published += 1;
            }
            Some(Decision::Hold(tick)) => {
                // encoder (or planner) silent for a deadline: hold, once per deadline
                let (cmd, st) = core.stale_hold(tick, controller_state::HOLD_STALE);
                command.publish(cmd)?;
                status.publish(st)?;
            }
            None => {}
        }
        let last_done = core.inputs.last_done();
        ctx.counters.inputs = core.inputs.health();
        ctx.counters.deadline_misses = core.inputs.deadline_misses();
        ctx.counters.faults = core.faults();
        ctx.heartbeat(last_done.unwrap_or(0), service_state::RUNNING);
        if ctx.should_stop() {
            break;
        }
        let go_on = if lockstep {
            ipc::wait(&ws, Duration::from_millis(100))?
        } else {
            // the next encoder sample is due at the start of the next tick (rt.controller.wait)
            let expected = start.start_ns + (last_done.map_or(0, |t| t) + 1) * period_ns;
            waiter.wait(
                Some(expected),
                deadline,
                || encoder.has_samples() || reference.has_samples(),
                |t| ipc::wait(&ws, t),
            )?
        };
        if !go_on {
            break;
        }
    }
    // leave the actuator in hold
    let last_done = core.inputs.last_done();
    let (cmd, _) = core.hold(last_done.map_or(0, |t| t + 1), controller_state::HOLD_STALE);
    let _ = command.publish(cmd);
    ctx.send_health(last_done.unwrap_or(0), service_state::STOPPING);
    Ok(())
}

/// START for the inputs of the run `start` began: deadlines in real time (the first samples due
/// a period after the start), figures only in lockstep.
fn start_inputs(
    core: &mut ControllerCore,
    start: &polyknee_common::msg::RunControl,
    period_ns: u64,
) {
    let start_fig_ns = polyknee_common::timing::start_of(start);
    if start.lockstep == 1 {
        core.inputs.start(start_fig_ns);
    } else {
        let first_due_ns = now_ns().max(start.start_ns + period_ns);
        core.inputs.arm(start_fig_ns, first_due_ns);
    }
}
