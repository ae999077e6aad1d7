//! Wiring: encoder + reference (same tick) → core → motor command and status.

use std::collections::VecDeque;
use std::time::Duration;

use polyknee_common::clock::now_ns;
use polyknee_common::ipc;
use polyknee_common::msg::{
    EncoderSample, ReferenceSample, ServiceId, controller_state, service_state,
};
use polyknee_common::service::{ServiceArgs, ServiceContext, ServiceError};
use polyknee_common::timing::InputClock;
use polyknee_common::topics;

use crate::core::ControllerCore;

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
    let period_s = ctx.profile.run.period_s();
    let nan_at_s = ctx
        .profile
        .inject
        .for_service("controller")
        .into_iter()
        .find(|i| i.kind == polyknee_common::profile::InjectKind::Nan)
        .map(|i| i.at_s);
    if let Some(at) = nan_at_s {
        tracing::warn!("controller: injected fault armed: NaN speed commands from t = {at} s");
    }
    let period_ns = ctx.profile.run.period_ns();
    let mut waiter = polyknee_common::rt::Waiter::new(
        ctx.profile
            .rt
            .for_service(polyknee_common::msg::ServiceId::Controller)
            .strategy(),
    );
    let mut enc_clock = InputClock::new(&topics::ENCODER, period);
    let mut ref_clock = InputClock::new(&topics::REFERENCE, period);
    // the first sample is due one period after the start time
    let first_due_ns = now_ns().max(start.start_ns + ctx.profile.run.period_ns());
    enc_clock.arm(first_due_ns);
    ref_clock.arm(first_due_ns);
    let mut latest_enc: Option<EncoderSample> = None;
    let mut refs: VecDeque<ReferenceSample> = VecDeque::new();
    let mut last_done: Option<u64> = None;
    // the first sample is due one period after the start time
    let mut last_input_ns = now_ns().max(start.start_ns + ctx.profile.run.period_ns());
    loop {
        encoder.consume_events();
        reference.consume_events();
        run.consume_events();
        encoder.drain_timed(&mut enc_clock, |s| latest_enc = Some(s))?;
        // after the encoder: in lockstep, motor state k-1 is out before encoder sample k
        motor.drain(|m| core.on_motor_state(&m))?;
        reference.drain_timed(&mut ref_clock, |r| {
            refs.push_back(r);
            if refs.len() > 64 {
                refs.pop_front();
            }
        })?;
        if let Some(enc) = latest_enc {
            let tick = enc.header.tick;
            let fresh = last_done.is_none_or(|t| tick > t);
            if fresh && let Some(r) = refs.iter().find(|r| r.header.tick == tick).copied() {
                refs.retain(|r| r.header.tick > tick);
                let (mut cmd, st) = core.step(&enc, &r);
                if nan_at_s.is_some_and(|at| tick as f64 * period_s >= at) {
                    // injected fault (`--inject controller:nan@T`): the motor guard must catch it
                    cmd.speed_rpm = f64::NAN;
                    cmd.mode = polyknee_common::msg::MotorMode::Run as u32;
                }
                // status first: once the motor answers tick k, everything of tick k is out
                // (the recorder relies on that order)
                status.publish(st)?;
                command.publish(cmd)?;
                ctx.counters.published += 1;
                last_done = Some(tick);
                last_input_ns = now_ns();
            }
        }
        if !lockstep && now_ns().saturating_sub(last_input_ns) > deadline.as_nanos() as u64 {
            // encoder (or planner) silent: hold, once per deadline
            core.deadline_misses += 1;
            ctx.counters.deadline_misses += 1;
            let tick = last_done.map_or(0, |t| t + 1);
            let (cmd, st) = core.stale_hold(tick, controller_state::HOLD_STALE);
            command.publish(cmd)?;
            status.publish(st)?;
            last_input_ns = now_ns();
        }
        if !lockstep {
            let now = now_ns();
            enc_clock.check(now);
            ref_clock.check(now);
        }
        ctx.counters.inputs = [enc_clock.health(), ref_clock.health()];
        ctx.counters.faults = core.faults();
        ctx.heartbeat(last_done.unwrap_or(0), service_state::RUNNING);
        let timeout = if lockstep {
            Duration::from_millis(100)
        } else {
            deadline
        };
        if ctx.should_stop() {
            break;
        }
        let go_on = if lockstep {
            ipc::wait(&ws, timeout)?
        } else {
            // the next encoder sample is due at the start of the next tick (rt.controller.wait)
            let expected = start.start_ns + (last_done.map_or(0, |t| t) + 1) * period_ns;
            waiter.wait(
                Some(expected),
                timeout,
                || encoder.has_samples() || reference.has_samples(),
                |t| ipc::wait(&ws, t),
            )?
        };
        if !go_on {
            break;
        }
    }
    // leave the actuator in hold
    let (cmd, _) = core.hold(last_done.map_or(0, |t| t + 1), controller_state::HOLD_STALE);
    let _ = command.publish(cmd);
    ctx.send_health(last_done.unwrap_or(0), service_state::STOPPING);
    Ok(())
}
