//! Wiring: encoder + reference (same tick) → core → motor command and status.

use std::time::Duration;

use polyknee_common::inject::FaultInjector;
use polyknee_common::msg::{
    ControllerStatus, EncoderSample, MotorCommand, MotorState, ReferenceSample, ServiceId,
    controller_state, service_state,
};
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc;
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use crate::core::ControllerCore;
use crate::pairing::Decision;

/// The controller's subscribers.
struct Inputs {
    encoder: ipc::Sub<EncoderSample>,
    reference: ipc::Sub<ReferenceSample>,
    /// The motor's actual speed, for the frozen-encoder check (no deadline of its own).
    motor: ipc::Sub<MotorState>,
}

impl Inputs {
    fn open(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        let (d, n, buf) = (&ctx.domain, &ctx.node, topics::CONTROL_BUFFER);
        Ok(Self {
            encoder: d.subscriber(n, &topics::ENCODER, buf)?,
            reference: d.subscriber(n, &topics::REFERENCE, buf)?,
            motor: d.subscriber(n, &topics::MOTOR_STATE, buf)?,
        })
    }

    /// Feeds the core what arrived.
    fn take(&self, core: &mut ControllerCore) -> Result<(), ServiceError> {
        self.encoder
            .drain(|s| core.inputs.on_encoder(s, now_ns()))?;
        // after the encoder: in lockstep, motor state k-1 is out before encoder sample k
        self.motor.drain(|m| core.on_motor_state(&m))?;
        self.reference
            .drain(|r| core.inputs.on_reference(r, now_ns()))?;
        Ok(())
    }
}

/// The controller's publishers.
struct Outputs {
    command: ipc::Pub<MotorCommand>,
    status: ipc::Pub<ControllerStatus>,
}

impl Outputs {
    fn open(ctx: &ServiceContext) -> Result<Self, ServiceError> {
        Ok(Self {
            command: ctx.domain.publisher(&ctx.node, &topics::MOTOR_COMMAND)?,
            status: ctx
                .domain
                .publisher(&ctx.node, &topics::CONTROLLER_STATUS)?,
        })
    }

    /// Does what the pairing decides now: a step on a pair of one tick (with the injected
    /// faults), a hold on a missed deadline, or nothing.
    fn act(
        &mut self,
        ctx: &mut ServiceContext,
        core: &mut ControllerCore,
        faults: &mut FaultInjector,
    ) -> Result<(), ServiceError> {
        match core.inputs.poll(now_ns()) {
            Some(Decision::Step(enc, r)) => {
                let tick = enc.header.tick;
                let (mut cmd, st) = core.step(&enc, &r);
                if let Some(e) = faults.command(tick, &mut cmd) {
                    tracing::warn!("controller: injected fault: {e}");
                }
                // status first: once the motor answers tick k, everything of tick k is out
                // (the recorder relies on that order)
                self.status.publish(st)?;
                self.command.publish(cmd)?;
                ctx.counters.published += 1;
            }
            Some(Decision::Hold(tick)) => {
                // encoder (or planner) silent for a deadline: hold, once per deadline
                let (cmd, st) = core.stale_hold(tick, controller_state::HOLD_STALE);
                self.command.publish(cmd)?;
                self.status.publish(st)?;
            }
            None => {}
        }
        Ok(())
    }

    /// Leaves the actuator in hold and says so.
    fn leave_holding(&mut self, ctx: &mut ServiceContext, core: &mut ControllerCore) {
        let last_done = core.inputs.last_done();
        let (cmd, _) = core.hold(last_done.map_or(0, |t| t + 1), controller_state::HOLD_STALE);
        let _ = self.command.publish(cmd);
        ctx.send_health(last_done.unwrap_or(0), service_state::STOPPING);
    }
}

/// The counters and the heartbeat; returns the last tick done.
fn report(ctx: &mut ServiceContext, core: &ControllerCore) -> Option<u64> {
    let last_done = core.inputs.last_done();
    ctx.counters.inputs = core.inputs.health();
    ctx.counters.deadline_misses = core.inputs.deadline_misses();
    ctx.counters.faults = core.faults();
    ctx.heartbeat(last_done.unwrap_or(0), service_state::RUNNING);
    last_done
}

/// The injected faults (`--inject controller:nan@T`), announced: the motor guard must catch
/// them.
fn armed_faults(profile: &polyknee_common::profile::Profile) -> FaultInjector {
    let faults = FaultInjector::for_service(profile, ServiceId::Controller);
    for a in faults.armed() {
        tracing::warn!("controller: injected fault armed: {a}");
    }
    faults
}

/// Runs the controller until STOP or a signal.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::Controller, args)?;
    let mut core = ControllerCore::new(&ctx.profile)
        .map_err(|e| ServiceError::Model(format!("controller: {e}")))?;
    let inputs = Inputs::open(&ctx)?;
    let mut outputs = Outputs::open(&ctx)?;
    let Some(start) = ctx.wait_for_start()? else {
        return Ok(());
    };
    let lockstep = start.lockstep == 1;
    let run = ctx.run_control();
    let ws = ipc::waitset()?;
    let _guards = ipc::attach_all(
        &ws,
        &[
            inputs.encoder.listener(),
            inputs.reference.listener(),
            run.listener(),
        ],
    )?;
    let period_ns = ctx.profile.run.period_ns();
    let deadline = topics::ENCODER.deadline(Duration::from_nanos(period_ns));
    let mut faults = armed_faults(&ctx.profile);
    let mut waiter = polyknee_runtime::rt::Waiter::new(
        ctx.profile
            .rt
            .for_service(polyknee_common::msg::ServiceId::Controller)
            .strategy(),
    );
    start_inputs(&mut core, &start, period_ns);
    let awaited: [&dyn ipc::Awaited; 3] = [&inputs.encoder, &inputs.reference, &run];
    let spin = ctx.profile.run.lockstep_spin();
    loop {
        inputs.take(&mut core)?;
        outputs.act(&mut ctx, &mut core, &mut faults)?;
        let last_done = report(&mut ctx, &core);
        if ctx.should_stop() {
            break;
        }
        let go_on = if lockstep {
            ipc::handoff(&ws, &awaited, spin, Duration::from_millis(100))?
        } else {
            // the next encoder sample is due at the start of the next tick (rt.controller.wait)
            let expected = start.start_ns + (last_done.map_or(0, |t| t) + 1) * period_ns;
            waiter.wait(
                Some(expected),
                deadline,
                || inputs.encoder.has_samples() || inputs.reference.has_samples(),
                |t| ipc::block_on(&ws, &awaited, t),
            )?
        };
        if !go_on {
            break;
        }
    }
    outputs.leave_holding(&mut ctx, &mut core);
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
