//! Wiring: `polyknee/motor/command` → guard → drive → `polyknee/motor/state`, with a watchdog
//! on the command's deadline.

use std::time::Duration;

use polyknee_common::msg::{
    EncoderSample, MotorCommand, MotorState, RunControl, ServiceId, service_state,
};
use polyknee_common::profile::{CanTransportKind, MotorBackend as Backend};
use polyknee_common::timing::InputClock;
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc;
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use polyknee_common::inject::can::CanFaultGate;

use crate::backend::{MotorBackend, SimMotor};
use crate::can_fault::FaultyLink;
use crate::core::MotorCore;
use crate::epos4::CanLink;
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
                let bus = polyknee_transport::cannelloni::UdpCannelloni::open(&p.can.cannelloni)
                    .map_err(|e| ServiceError::Model(format!("motor: cannelloni link: {e}")))?;
                with_can_faults(ctx, ports, bus, "cannelloni")
            }
            CanTransportKind::Socketcan => {
                let bus = crate::socketcan::SocketCanTransport::open(&p.can.interface)
                    .map_err(|e| ServiceError::Model(e.to_string()))?;
                with_can_faults(ctx, ports, bus, "SocketCAN")
            }
        },
    }
}

/// The EPOS4 on `bus`, behind the profile's CAN faults if it lists any (`motor:can-drop`,
/// `motor:can-delay`).
fn with_can_faults<T: CanLink>(
    ctx: ServiceContext,
    ports: Ports,
    bus: T,
    link: &str,
) -> Result<(), ServiceError> {
    let gate = CanFaultGate::for_profile(&ctx.profile);
    if gate.is_empty() {
        epos4_on(ctx, ports, bus, link)
    } else {
        epos4_on(ctx, ports, FaultyLink::new(bus, gate), link)
    }
}

/// Connects the EPOS4 on `bus` (enabled at 0 rpm) and runs.
fn epos4_on<T: CanLink>(
    ctx: ServiceContext,
    ports: Ports,
    bus: T,
    link: &str,
) -> Result<(), ServiceError> {
    let p = &ctx.profile;
    let drive_cfg =
        crate::epos4::drive_config(p).map_err(|e| ServiceError::Model(e.to_string()))?;
    let drive =
        crate::epos4::Epos4::connect(&drive_cfg, bus, p.run.period_ns(), Duration::from_secs(10))
            .map_err(|e| ServiceError::Model(e.to_string()))?;
    tracing::info!(
        "motor: EPOS4 node {} enabled (CSV) over {link}",
        p.drive.node_id
    );
    run_with(ctx, ports, drive)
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
    let (commands, state, encoder) = ports;
    let Some(start) = wait_for_start_idling(&mut ctx, &mut core)? else {
        core.shutdown_backend();
        return Ok(());
    };
    core.set_lockstep(start.lockstep == 1);
    core.start_run(start.start_ns);
    let run = ctx.run_control();
    let ws = ipc::waitset()?;
    let _guards = ipc::attach_all(&ws, &[commands.listener(), run.listener()])?;
    let mut m = MotorRun::new(&ctx, core, state, start);
    let mut waiter = polyknee_runtime::rt::Waiter::new(
        ctx.profile
            .rt
            .for_service(polyknee_common::msg::ServiceId::Motor)
            .strategy(),
    );
    let awaited: [&dyn ipc::Awaited; 2] = [&commands, &run];
    let spin = ctx.profile.run.lockstep_spin();
    loop {
        m.take_inputs(&mut ctx, &commands, &encoder)?;
        if m.lockstep {
            m.lockstep_periods(&mut ctx)?;
        } else {
            m.rt_period(&mut ctx)?;
        }
        m.report(&mut ctx);
        if ctx.should_stop() {
            break;
        }
        let go_on = if m.lockstep {
            ipc::handoff(&ws, &awaited, spin, Duration::from_millis(100))?
        } else {
            // the next command follows the next encoder tick (rt.motor.wait)
            waiter.wait(
                Some(m.next_expected_ns()),
                Duration::from_nanos(m.period_ns),
                || commands.has_samples(),
                |t| ipc::block_on(&ws, &awaited, t),
            )?
        };
        if !go_on {
            break;
        }
    }
    m.stop(&mut ctx);
    Ok(())
}

/// One run of the motor service after START: the core, its latest inputs and their clocks.
struct MotorRun<B: MotorBackend> {
    core: MotorCore<B>,
    state: ipc::Pub<MotorState>,
    start: RunControl,
    lockstep: bool,
    period_ns: u64,
    period_s: f64,
    /// Lockstep time: the wall time of the start plus tick × period (monotonic for the drive).
    t0_ns: u64,
    /// The freshest valid knee angle: (tick, deg).
    knee: Option<(u64, f64)>,
    last_tick: Option<u64>,
    /// Commands taken this pass, with the time they were taken, ns.
    pending: Vec<(MotorCommand, u64)>,
    watch: CommandWatch,
    enc_clock: InputClock,
}

impl<B: MotorBackend> MotorRun<B> {
    fn new(
        ctx: &ServiceContext,
        core: MotorCore<B>,
        state: ipc::Pub<MotorState>,
        start: RunControl,
    ) -> Self {
        let t0_ns = now_ns();
        let (watch, enc_clock) = input_clocks(ctx, &start);
        Self {
            core,
            state,
            lockstep: start.lockstep == 1,
            start,
            period_ns: ctx.profile.run.period_ns(),
            period_s: ctx.profile.run.period_s(),
            t0_ns,
            knee: None,
            last_tick: None,
            pending: Vec::new(),
            watch,
            enc_clock,
        }
    }

    /// Takes the waiting commands and encoder samples, and the arming state of the run.
    fn take_inputs(
        &mut self,
        ctx: &mut ServiceContext,
        commands: &ipc::Sub<MotorCommand>,
        encoder: &ipc::Sub<EncoderSample>,
    ) -> Result<(), ServiceError> {
        commands.drain(|c| self.pending.push((c, now_ns())))?;
        let knee = &mut self.knee;
        encoder.drain_timed(&mut self.enc_clock, |e| {
            if e.status == polyknee_common::msg::encoder_status::OK {
                *knee = Some((e.header.tick, e.knee_deg));
            }
        })?;
        self.core
            .guard
            .set_armed(ctx.poll_run().is_some_and(|r| r.armed == 1));
        Ok(())
    }

    /// Lockstep: one period per new command, at its tick's time, with the knee angle of its
    /// own tick.
    fn lockstep_periods(&mut self, ctx: &mut ServiceContext) -> Result<(), ServiceError> {
        for (c, at) in self.pending.drain(..) {
            self.watch.on_command(c, at);
            if self.last_tick.is_some_and(|t| c.header.tick <= t) {
                continue;
            }
            self.last_tick = Some(c.header.tick);
            let now = self.t0_ns + c.header.tick * self.period_ns;
            let k = self
                .knee
                .filter(|(t, _)| *t <= c.header.tick)
                .map(|(_, k)| k);
            let s = self
                .core
                .period(c.header.tick, now, Some(&c), k, self.period_s);
            self.state.publish(s)?;
            ctx.counters.published += 1;
        }
        Ok(())
    }

    /// Real time: one period now, on the watchdog's choice (the latest command while fresh,
    /// else a hold).
    fn rt_period(&mut self, ctx: &mut ServiceContext) -> Result<(), ServiceError> {
        for (c, at) in self.pending.drain(..) {
            self.watch.on_command(c, at);
            self.last_tick = Some(c.header.tick);
        }
        let now = now_ns();
        let p = self.watch.period(now);
        let s = self.core.period(
            p.tick,
            now,
            p.command.as_ref(),
            self.knee.map(|(_, k)| k),
            p.dt_s,
        );
        self.state.publish(s)?;
        ctx.counters.published += 1;
        self.enc_clock.check(now_ns());
        Ok(())
    }

    /// The counters and the heartbeat.
    fn report(&self, ctx: &mut ServiceContext) {
        ctx.counters.inputs = [self.watch.clock().health(), self.enc_clock.health()];
        ctx.counters.deadline_misses = polyknee_common::timing::misses_of(&ctx.counters.inputs);
        ctx.counters.faults = self.core.guard.rejected + self.core.guard.rom_holds;
        ctx.heartbeat(self.last_tick.unwrap_or(0), service_state::RUNNING);
    }

    /// When the next command is expected in real time: a period after the last tick's.
    fn next_expected_ns(&self) -> u64 {
        self.start.start_ns + (self.last_tick.map_or(0, |t| t) + 1) * self.period_ns
    }

    /// Leaves the drive holding, then safe.
    fn stop(mut self, ctx: &mut ServiceContext) {
        let now = self
            .lockstep
            .then(|| self.t0_ns + self.last_tick.map_or(0, |t| t + 1) * self.period_ns);
        leave_holding(ctx, &mut self.core, &mut self.state, self.last_tick, now);
    }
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
    let now = now_ns.unwrap_or_else(polyknee_runtime::clock::now_ns);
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
