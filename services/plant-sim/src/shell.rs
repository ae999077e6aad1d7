//! Wiring: `polyknee/motor/state` → physics → `polyknee/plant/state`.

use std::time::Duration;

use polyknee_common::clock::{now_ns, sleep_until_ns};
use polyknee_common::ipc;
use polyknee_common::msg::{MotorState, RunControl, ServiceId, service_state};
use polyknee_common::service::{ServiceArgs, ServiceContext, ServiceError};
use polyknee_common::topics;

use crate::core::PlantSimCore;

/// Runs the plant simulation until STOP or a signal.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::PlantSim, args)?;
    let mut core = PlantSimCore::new(&ctx.profile).map_err(ServiceError::Model)?;
    let motor = ctx
        .domain
        .subscriber(&ctx.node, &topics::MOTOR_STATE, topics::CONTROL_BUFFER)?;
    let mut publisher = ctx.domain.publisher(&ctx.node, &topics::PLANT_STATE)?;
    // the initial state, so that late subscribers (the encoder) see the leg at once
    publisher.publish(core.state(0))?;
    let Some(start) = ctx.wait_for_start()? else {
        return Ok(());
    };
    if start.lockstep == 1 {
        lockstep(&mut ctx, &start, &mut core, &motor, &mut publisher)
    } else {
        real_time(&mut ctx, &start, &mut core, &motor, &mut publisher)
    }
}

fn lockstep(
    ctx: &mut ServiceContext,
    start: &RunControl,
    core: &mut PlantSimCore,
    motor: &ipc::Sub<MotorState>,
    publisher: &mut ipc::Pub<polyknee_common::msg::PlantState>,
) -> Result<(), ServiceError> {
    let run = ctx.run_control();
    let ws = ipc::waitset()?;
    let _g1 = ws
        .attach_notification(motor.listener())
        .map_err(|e| ServiceError::Model(format!("attach: {e:?}")))?;
    let _g2 = ws
        .attach_notification(run.listener())
        .map_err(|e| ServiceError::Model(format!("attach: {e:?}")))?;
    let period_s = ctx.profile.run.period_s();
    let end_tick = start.end_tick;
    let mut tick = 0u64;
    let mut published_tick = 0u64;
    publisher.publish(core.state(0))?;
    let mut pending = Vec::new();
    loop {
        motor.consume_events();
        run.consume_events();
        motor.drain(|m| pending.push(m))?;
        for m in pending.drain(..) {
            if m.header.tick == tick && tick < end_tick {
                core.advance(period_s, m.speed_start_rpm, m.speed_rpm);
                tick += 1;
            }
        }
        // flow control: never run further ahead of the recorder than its queue holds
        let ack = ctx.poll_run().map_or(0, |r| r.ack_tick);
        if tick > published_tick && tick <= ack + topics::LOCKSTEP_WINDOW_TICKS {
            publisher.publish(core.state(tick))?;
            ctx.counters.published += 1;
            published_tick = tick;
            if tick == end_tick {
                ctx.send_health(tick, service_state::DONE);
            }
        }
        let state = if published_tick >= end_tick {
            service_state::DONE
        } else {
            service_state::RUNNING
        };
        ctx.heartbeat(published_tick, state);
        if ctx.should_stop() || !ipc::wait(&ws, Duration::from_millis(100))? {
            break;
        }
    }
    ctx.send_health(published_tick, service_state::STOPPING);
    Ok(())
}

fn real_time(
    ctx: &mut ServiceContext,
    start: &RunControl,
    core: &mut PlantSimCore,
    motor: &ipc::Sub<MotorState>,
    publisher: &mut ipc::Pub<polyknee_common::msg::PlantState>,
) -> Result<(), ServiceError> {
    let period = ctx.profile.run.period_ns();
    let period_s = ctx.profile.run.period_s();
    // half a period ahead of the encoder's schedule, so each sample sees a fresh state
    let mut tick = now_ns().saturating_sub(start.start_ns) / period;
    let mut speed = 0.0;
    loop {
        tick += 1;
        sleep_until_ns((start.start_ns + tick * period).saturating_sub(period / 2));
        let end_speed = motor.latest()?.map_or(speed, |m| m.speed_rpm);
        core.advance(period_s, speed, end_speed);
        speed = end_speed;
        publisher.publish(core.state(tick))?;
        ctx.counters.published += 1;
        ctx.heartbeat(tick, service_state::RUNNING);
        if ctx.should_stop() {
            break;
        }
    }
    ctx.send_health(tick, service_state::STOPPING);
    Ok(())
}
