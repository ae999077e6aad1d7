//! Wiring: `polyknee/motor/state` → physics → `polyknee/plant/state`.

use std::time::Duration;

use polyknee_common::msg::{MotorState, RunControl, ServiceId, service_state};
use polyknee_common::timing::InputClock;
use polyknee_common::topics;
use polyknee_runtime::clock::{now_ns, sleep_until_ns};
use polyknee_runtime::ipc;
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use crate::amt203_server::Amt203Server;
use crate::core::{DriveWatchdog, PlantSimCore};
use crate::sim_drive::SimDrive;

/// The simulated devices at the hardware interfaces (profile `services.sim_epos4`,
/// `services.sim_amt203`).
#[derive(Default)]
pub struct Devices {
    /// The EPOS4 on the cannelloni link.
    pub drive: Option<SimDrive>,
    /// The AMT203-V on the virtual SPI link, and the device it serves.
    pub encoder: Option<(
        Amt203Server,
        std::sync::Arc<std::sync::Mutex<polyknee_common::amt203::Amt203Device>>,
    )>,
}

impl Devices {
    fn open(p: &polyknee_common::profile::Profile) -> Result<Self, ServiceError> {
        let mut d = Devices::default();
        if p.services.sim_epos4 {
            d.drive = Some(
                SimDrive::spawn(&p.sim_drive, &p.can.cannelloni, p.run.lockstep)
                    .map_err(|e| ServiceError::Model(e.to_string()))?,
            );
            tracing::info!(
                "plant-sim: simulated EPOS4 node {} on {}",
                p.sim_drive.node_id,
                p.can.cannelloni.peer_addr
            );
        }
        if p.services.sim_amt203 {
            let dev = std::sync::Arc::new(std::sync::Mutex::new(
                polyknee_common::amt203::Amt203Device::new(&p.sim_encoder),
            ));
            let server = Amt203Server::spawn_from_config(&p.encoder.amt203, dev.clone())
                .map_err(|e| ServiceError::Model(format!("plant-sim: simulated AMT203: {e}")))?;
            tracing::info!(
                "plant-sim: simulated AMT203-V on {}",
                p.encoder.amt203.virtual_addr
            );
            d.encoder = Some((server, dev));
        }
        Ok(d)
    }

    /// Shows the devices the state about to be published (true angle, motor speed).
    fn update(&self, core: &mut PlantSimCore, state: &mut polyknee_common::msg::PlantState) {
        if let Some((_, dev)) = &self.encoder {
            dev.lock()
                .unwrap_or_else(|p| p.into_inner())
                .set_angle_deg(state.encoder_deg);
        }
        if let Some(drive) = &self.drive {
            drive.set_actual_velocity_rpm(state.motor_rpm);
            let code = drive.state_code();
            core.set_drive_state(code);
            state.drive_state = code;
        }
    }
}

/// Runs the plant simulation until STOP or a signal.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::PlantSim, args)?;
    // a restarted plant-sim resumes the leg where the dead one left it (set by the supervisor)
    let resume_rod_mm = match std::env::var(RESUME_ROD_ENV) {
        Ok(v) => match v.trim().parse::<f64>() {
            Ok(r) if r.is_finite() => {
                tracing::warn!("plant-sim: restarted: resuming the leg at rod length {r:.3} mm");
                Some(r)
            }
            _ => {
                tracing::warn!(
                    "plant-sim: ignoring {RESUME_ROD_ENV}={v:?} (not a rod length in mm); starting at the reference's start angle"
                );
                None
            }
        },
        Err(_) => None,
    };
    let mut core = PlantSimCore::resumed(&ctx.profile, resume_rod_mm)
        .map_err(|e| ServiceError::Model(e.to_string()))?;
    let motor = ctx
        .domain
        .subscriber(&ctx.node, &topics::MOTOR_STATE, topics::CONTROL_BUFFER)?;
    let mut publisher = ctx.domain.publisher(&ctx.node, &topics::PLANT_STATE)?;
    let devices = Devices::open(&ctx.profile)?;
    // the initial state, so that late subscribers (the encoder) see the leg at once
    let mut s0 = core.state(0);
    devices.update(&mut core, &mut s0);
    publisher.publish(s0)?;
    let Some(start) = ctx.wait_for_start()? else {
        return Ok(());
    };
    if start.lockstep == 1 {
        lockstep(
            &mut ctx,
            &start,
            &mut core,
            &devices,
            &motor,
            &mut publisher,
        )
    } else {
        real_time(
            &mut ctx,
            &start,
            &mut core,
            &devices,
            &motor,
            &mut publisher,
        )
    }
}

/// Environment variable with the rod length (mm) a restarted plant-sim resumes the leg at.
pub const RESUME_ROD_ENV: &str = "POLYKNEE_PLANT_RESUME_ROD_MM";

/// Timing of the motor state, the plant's input.
fn motor_clock(ctx: &ServiceContext) -> InputClock {
    InputClock::new(
        &topics::MOTOR_STATE,
        Duration::from_nanos(ctx.profile.run.period_ns()),
    )
}

fn lockstep(
    ctx: &mut ServiceContext,
    start: &RunControl,
    core: &mut PlantSimCore,
    devices: &Devices,
    motor: &ipc::Sub<MotorState>,
    publisher: &mut ipc::Pub<polyknee_common::msg::PlantState>,
) -> Result<(), ServiceError> {
    let run = ctx.run_control();
    let ws = ipc::waitset()?;
    let _guards = ipc::attach_all(&ws, &[motor.listener(), run.listener()])?;
    let period_s = ctx.profile.run.period_s();
    let end_tick = start.end_tick;
    let mut tick = 0u64;
    let mut published_tick = 0u64;
    // the simulated drive runs on simulated time from here: wall time of the start + tick × period
    let t0_ns = polyknee_runtime::clock::now_ns();
    let period_ns = ctx.profile.run.period_ns();
    if let Some(d) = &devices.drive {
        d.set_virtual_time(t0_ns);
    }
    let mut s0 = core.state(0);
    devices.update(core, &mut s0);
    publisher.publish(s0)?;
    let mut pending = Vec::new();
    let mut motor_clock = motor_clock(ctx);
    motor_clock.start(polyknee_common::timing::start_of(start));
    let spin = ctx.profile.run.lockstep_spin();
    loop {
        motor.drain_timed(&mut motor_clock, |m| pending.push(m))?;
        for m in pending.drain(..) {
            if m.header.tick == tick && tick < end_tick {
                match &devices.drive {
                    // the drive answered the SYNC of tick k: follow its latched set point
                    Some(d) => {
                        core.advance_with_motor(period_s, d.velocity_command_rpm());
                        d.set_virtual_time(t0_ns + (tick + 1) * period_ns);
                    }
                    None => core.advance(period_s, m.speed_start_rpm, m.speed_rpm),
                }
                tick += 1;
            }
        }
        // flow control: never run further ahead of the recorder than its queue holds
        let ack = ctx.poll_run().map_or(0, |r| r.ack_tick);
        if tick > published_tick && tick <= ack + topics::LOCKSTEP_WINDOW_TICKS {
            let mut st = core.state(tick);
            devices.update(core, &mut st);
            publisher.publish(st)?;
            ctx.counters.published += 1;
            published_tick = tick;
            if tick == end_tick {
                ctx.send_health(tick, service_state::DONE);
            }
        }
        ctx.counters.inputs[0] = motor_clock.health();
        let state = if published_tick >= end_tick {
            service_state::DONE
        } else {
            service_state::RUNNING
        };
        ctx.heartbeat(published_tick, state);
        if ctx.should_stop()
            || !ipc::handoff(&ws, &[motor, &run], spin, Duration::from_millis(100))?
        {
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
    devices: &Devices,
    motor: &ipc::Sub<MotorState>,
    publisher: &mut ipc::Pub<polyknee_common::msg::PlantState>,
) -> Result<(), ServiceError> {
    let period = ctx.profile.run.period_ns();
    let period_s = ctx.profile.run.period_s();
    // half a period ahead of the encoder's schedule, so each sample sees a fresh state
    let mut tick = now_ns().saturating_sub(start.start_ns) / period;
    // the model-level drive has the real one's watchdog: with no motor state for
    // `drive.consumer_heartbeat_ms` (the motor service is dead) it ramps to a stop
    let mut watchdog = DriveWatchdog::new(
        u64::from(ctx.profile.drive.consumer_heartbeat_ms) * 1_000_000,
        ctx.profile.motor.max_accel_rpm_per_s,
        now_ns(),
    );
    let mut motor_clock = motor_clock(ctx);
    // the first motor state is due one period after the start time
    motor_clock.arm(
        polyknee_common::timing::start_of(start),
        now_ns().max(start.start_ns + period),
    );
    loop {
        tick += 1;
        sleep_until_ns((start.start_ns + tick * period).saturating_sub(period / 2));
        match &devices.drive {
            Some(d) => {
                motor.drain_timed(&mut motor_clock, |_| {})?;
                core.advance_with_motor(period_s, d.velocity_command_rpm());
            }
            None => {
                let mut latest = None;
                motor.drain_timed(&mut motor_clock, |m| latest = Some(m.speed_rpm))?;
                let (from, to) = watchdog.period(latest, now_ns(), period_s);
                core.advance(period_s, from, to);
            }
        }
        motor_clock.check(now_ns());
        ctx.counters.inputs[0] = motor_clock.health();
        ctx.counters.deadline_misses = polyknee_common::timing::misses_of(&ctx.counters.inputs);
        let mut st = core.state(tick);
        devices.update(core, &mut st);
        publisher.publish(st)?;
        ctx.counters.published += 1;
        ctx.heartbeat(tick, service_state::RUNNING);
        if ctx.should_stop() {
            break;
        }
    }
    ctx.send_health(tick, service_state::STOPPING);
    Ok(())
}
