//! Wiring: `polyknee/motor/command` → guard → drive → `polyknee/motor/state`, with a watchdog
//! on the command's deadline.

use std::time::Duration;

use polyknee_common::clock::now_ns;
use polyknee_common::ipc;
use polyknee_common::msg::{MotorCommand, ServiceId, service_state};
use polyknee_common::profile::{CanTransportKind, MotorBackend as Backend};
use polyknee_common::service::{ServiceArgs, ServiceContext, ServiceError};
use polyknee_common::timing::InputClock;
use polyknee_common::topics;

use crate::backend::{MotorBackend, SimMotor};
use crate::core::MotorCore;
use crate::watch::CommandWatch;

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
    let ports = (commands, state, encoder);
    let p = &ctx.profile;
    match p.services.motor {
        Backend::Sim => {
            let b = SimMotor::new(&p.motor, p.hydraulics.step_us * 1e-6);
            run_with(ctx, ports, b)
        }
        Backend::Epos4 => match p.can.transport {
            CanTransportKind::Cannelloni => {
                let bus =
                    polyknee_common::canopen::cannelloni::UdpCannelloni::open(&p.can.cannelloni)
                        .map_err(|e| ServiceError::Model(format!("motor: cannelloni link: {e}")))?;
                let drive_cfg = crate::epos4::drive_config(p)
                    .map_err(|e| ServiceError::Model(e.to_string()))?;
                let drive = crate::epos4::Epos4::connect(
                    &drive_cfg,
                    bus,
                    p.run.period_ns(),
                    Duration::from_secs(10),
                )
                .map_err(|e| ServiceError::Model(e.to_string()))?;
                tracing::info!(
                    "motor: EPOS4 node {} enabled (CSV) over cannelloni",
                    p.drive.node_id
                );
                run_with(ctx, ports, drive)
            }
            CanTransportKind::Socketcan => {
                let bus = crate::socketcan::SocketCanTransport::open(&p.can.interface)
                    .map_err(|e| ServiceError::Model(e.to_string()))?;
                let drive_cfg = crate::epos4::drive_config(p)
                    .map_err(|e| ServiceError::Model(e.to_string()))?;
                let drive = crate::epos4::Epos4::connect(
                    &drive_cfg,
                    bus,
                    p.run.period_ns(),
                    Duration::from_secs(10),
                )
                .map_err(|e| ServiceError::Model(e.to_string()))?;
                run_with(ctx, ports, drive)
            }
        },
    }
}

type Ports = (
    ipc::Sub<MotorCommand>,
    ipc::Pub<polyknee_common::msg::MotorState>,
    ipc::Sub<polyknee_common::msg::EncoderSample>,
);

fn run_with<B: MotorBackend>(
    mut ctx: ServiceContext,
    ports: Ports,
    backend: B,
) -> Result<(), ServiceError> {
    let mut core = MotorCore::new(backend, &ctx.profile.safety);
    let (commands, mut state, encoder) = ports;
    let mut knee: Option<(u64, f64)> = None;
    let period_ns = ctx.profile.run.period_ns();
    let period_s = ctx.profile.run.period_s();
    let Some(start) = wait_for_start_idling(&mut ctx, &mut core)? else {
        core.shutdown_backend();
        return Ok(());
    };
    let lockstep = start.lockstep == 1;
    core.set_lockstep(lockstep);
    let run = ctx.run_control();
    let ws = ipc::waitset()?;
    let _g1 = ws
        .attach_notification(commands.listener())
        .map_err(|e| ServiceError::Model(format!("attach: {e:?}")))?;
    let _g2 = ws
        .attach_notification(run.listener())
        .map_err(|e| ServiceError::Model(format!("attach: {e:?}")))?;
    // lockstep time: the wall time of the start plus tick × period (monotonic for the drive)
    let t0_ns = now_ns();
    let mut last_tick: Option<u64> = None;
    let mut pending = Vec::new();
    let (mut watch, mut enc_clock) = input_clocks(&ctx, &start);
    let mut waiter = polyknee_common::rt::Waiter::new(
        ctx.profile
            .rt
            .for_service(polyknee_common::msg::ServiceId::Motor)
            .strategy(),
    );
    loop {
        commands.consume_events();
        run.consume_events();
        commands.drain(|c| pending.push((c, now_ns())))?;
        encoder.drain_timed(&mut enc_clock, |e| {
            if e.status == polyknee_common::msg::encoder_status::OK {
                knee = Some((e.header.tick, e.knee_deg));
            }
        })?;
        core.guard
            .set_armed(ctx.poll_run().is_some_and(|r| r.armed == 1));
        if lockstep {
            for (c, at) in pending.drain(..) {
                watch.on_command(c, at);
                if last_tick.is_some_and(|t| c.header.tick <= t) {
                    continue;
                }
                last_tick = Some(c.header.tick);
                let now = t0_ns + c.header.tick * period_ns;
                // in lockstep the knee angle of the command's own tick
                let k = knee.filter(|(t, _)| *t <= c.header.tick).map(|(_, k)| k);
                let s = core.period(c.header.tick, now, Some(&c), k, period_s);
                state.publish(s)?;
                ctx.counters.published += 1;
            }
        } else {
            for (c, at) in pending.drain(..) {
                watch.on_command(c, at);
                last_tick = Some(c.header.tick);
            }
            // the watchdog: the latest command while fresh, else a hold
            let now = now_ns();
            let p = watch.period(now);
            let s = core.period(
                p.tick,
                now,
                p.command.as_ref(),
                knee.map(|(_, k)| k),
                p.dt_s,
            );
            state.publish(s)?;
            ctx.counters.published += 1;
            enc_clock.check(now_ns());
        }
        ctx.counters.inputs = [watch.clock().health(), enc_clock.health()];
        ctx.counters.deadline_misses = polyknee_common::timing::misses_of(&ctx.counters.inputs);
        ctx.counters.faults = core.guard.rejected + core.guard.rom_holds;
        ctx.heartbeat(last_tick.unwrap_or(0), service_state::RUNNING);
        if ctx.should_stop() {
            break;
        }
        let go_on = if lockstep {
            ipc::wait(&ws, Duration::from_millis(100))?
        } else {
            // the next command follows the next encoder tick (rt.motor.wait)
            let expected = start.start_ns + (last_tick.map_or(0, |t| t) + 1) * period_ns;
            waiter.wait(
                Some(expected),
                Duration::from_nanos(period_ns),
                || commands.has_samples(),
                |t| ipc::wait(&ws, t),
            )?
        };
        if !go_on {
            break;
        }
    }
    // leave the drive holding, then safe
    let now = lockstep.then(|| t0_ns + last_tick.map_or(0, |t| t + 1) * period_ns);
    leave_holding(&mut ctx, &mut core, &mut state, last_tick, now);
    Ok(())
}

/// The last period: a hold at `now_ns` (lockstep time, or the clock's now), then the drive
/// left safe and the last heartbeat sent.
fn leave_holding<B: MotorBackend>(
    ctx: &mut ServiceContext,
    core: &mut MotorCore<B>,
    state: &mut ipc::Pub<polyknee_common::msg::MotorState>,
    last_tick: Option<u64>,
    now_ns: Option<u64>,
) {
    let now = now_ns.unwrap_or_else(polyknee_common::clock::now_ns);
    let period_s = ctx.profile.run.period_s();
    let s = core.period(last_tick.map_or(0, |t| t + 1), now, None, None, period_s);
    let _ = state.publish(s);
    core.shutdown_backend();
    ctx.send_health(last_tick.unwrap_or(0), service_state::STOPPING);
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

/// The command's watchdog and the encoder's clock for the run `start` began: deadlines from a
/// period after the start in real time, figures only in lockstep.
fn input_clocks(
    ctx: &ServiceContext,
    start: &polyknee_common::msg::RunControl,
) -> (CommandWatch, InputClock) {
    let period_ns = ctx.profile.run.period_ns();
    let deadline_ns = ctx.profile.safety.command_deadline_periods * period_ns;
    let mut watch = CommandWatch::new(
        Duration::from_nanos(deadline_ns),
        ctx.profile.run.period_s(),
    );
    let mut enc_clock = InputClock::new(&topics::ENCODER, Duration::from_nanos(period_ns));
    let start_fig_ns = polyknee_common::timing::start_of(start);
    if start.lockstep == 1 {
        watch.start(start_fig_ns);
        enc_clock.start(start_fig_ns);
    } else {
        // the first sample is due one period after the start time
        let first_due_ns = now_ns().max(start.start_ns + period_ns);
        watch.arm(start_fig_ns, first_due_ns);
        enc_clock.arm(start_fig_ns, first_due_ns);
    }
    (watch, enc_clock)
}
