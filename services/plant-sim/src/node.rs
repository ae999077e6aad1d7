//! Plant-sim's per-tick rules ([`Node`]). Lockstep: the initial state at START, then for the
//! motor state of the current tick k one period integrated → the state of tick k+1, up to the
//! run's end tick, never further ahead of the recorder than its queue holds
//! ([`topics::LOCKSTEP_WINDOW_TICKS`] past its acknowledged tick). Real time: a state every
//! period, half a period ahead of the encoder's clock; with no motor state for the drive's
//! heartbeat time the model-level drive ramps to a stop ([`DriveWatchdog`]).

use std::collections::VecDeque;
use std::time::Duration;

use polyknee_common::msg::{MotorState, PlantState, RunControl, service_state};
use polyknee_common::node::{Node, NodeReport, Wake};
use polyknee_common::profile::Profile;
use polyknee_common::timing::{self, InputClock};
use polyknee_common::topics;

use crate::core::{DriveWatchdog, PlantSimCore};

/// The simulated devices at the hardware interfaces, as the plant's node sees them.
pub trait PlantDevices {
    /// The simulated drive's latched velocity set point, rpm (`None`: no simulated drive; the
    /// motor service's state drives the plant).
    fn drive_command_rpm(&self) -> Option<f64>;
    /// The simulated drive's time, ns (lockstep: simulated time).
    fn set_virtual_time(&self, now_ns: u64);
    /// Shows the devices the state about to be published (the true angle, the motor speed)
    /// and records the drive's state in it.
    fn update(&self, core: &mut PlantSimCore, state: &mut PlantState);
}

/// No simulated devices: the model-level motor drives the plant.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoDevices;

impl PlantDevices for NoDevices {
    fn drive_command_rpm(&self) -> Option<f64> {
        None
    }
    fn set_virtual_time(&self, _now_ns: u64) {}
    fn update(&self, _core: &mut PlantSimCore, _state: &mut PlantState) {}
}

/// Plant-sim's node: [`PlantSimCore`] and its devices.
pub struct PlantNode<D> {
    /// The physics.
    pub core: PlantSimCore,
    devices: D,
    lockstep: bool,
    period_ns: u64,
    period_s: f64,
    start_ns: u64,
    end_tick: u64,
    /// Lockstep: the time of the start (the simulated drive's tick 0), ns.
    t0_ns: u64,
    /// The tick the plant's state is at.
    tick: u64,
    /// The last tick whose state was queued (lockstep).
    published_tick: u64,
    /// The recorder's acknowledged tick (lockstep flow control).
    ack_tick: u64,
    /// Real time: the newest motor speed since the last period, rpm.
    latest_rpm: Option<f64>,
    watchdog: DriveWatchdog,
    motor_clock: InputClock,
    out: VecDeque<PlantState>,
}

impl<D: PlantDevices> PlantNode<D> {
    /// The plant of `core`'s profile `profile` with `devices`.
    pub fn new(profile: &Profile, core: PlantSimCore, devices: D) -> Self {
        let period_ns = profile.run.period_ns();
        Self {
            core,
            devices,
            lockstep: true,
            period_ns,
            period_s: profile.run.period_s(),
            start_ns: 0,
            end_tick: profile.run.end_tick(),
            t0_ns: 0,
            tick: 0,
            published_tick: 0,
            ack_tick: 0,
            latest_rpm: None,
            watchdog: DriveWatchdog::new(
                u64::from(profile.drive.consumer_heartbeat_ms) * 1_000_000,
                profile.motor.max_accel_rpm_per_s,
                0,
            ),
            motor_clock: InputClock::new(&topics::MOTOR_STATE, Duration::from_nanos(period_ns)),
            out: VecDeque::new(),
        }
    }

    /// The state of the current tick as the devices see it.
    fn queue_state(&mut self) {
        let mut st = self.core.state(self.tick);
        self.devices.update(&mut self.core, &mut st);
        self.out.push_back(st);
    }

    /// The state published before START (for late subscribers: the encoder sees the leg at
    /// once).
    pub fn initial_state(&mut self) -> PlantState {
        let mut st = self.core.state(0);
        self.devices.update(&mut self.core, &mut st);
        st
    }

    /// One period from the current tick: the simulated drive's set point, or the motor
    /// service's speeds `from_rpm → to_rpm`.
    fn advance(&mut self, from_rpm: f64, to_rpm: f64) {
        match self.devices.drive_command_rpm() {
            Some(cmd) => {
                self.core.advance_with_motor(self.period_s, cmd);
            }
            None => self.core.advance(self.period_s, from_rpm, to_rpm),
        }
        self.tick += 1;
    }
}

impl<D: PlantDevices> Node for PlantNode<D> {
    type Input = MotorState;
    type Output = PlantState;

    fn handle_start(&mut self, start: &RunControl, now_ns: u64) {
        self.lockstep = start.lockstep == 1;
        self.start_ns = start.start_ns;
        self.end_tick = start.end_tick;
        let start_fig_ns = timing::start_of(start);
        if self.lockstep {
            // the simulated drive runs on simulated time from here: the start + tick × period
            self.t0_ns = now_ns;
            self.devices.set_virtual_time(now_ns);
            self.motor_clock.start(start_fig_ns);
            self.queue_state();
            return;
        }
        self.tick = now_ns.saturating_sub(start.start_ns) / self.period_ns;
        self.watchdog.restart(now_ns);
        // the first motor state is due one period after the start time
        self.motor_clock
            .arm(start_fig_ns, now_ns.max(start.start_ns + self.period_ns));
    }

    fn handle_input(&mut self, m: MotorState, now_ns: u64) {
        self.motor_clock.on_sample(m.header.stamp_ns, now_ns);
        if !self.lockstep {
            self.latest_rpm = Some(m.speed_rpm);
            return;
        }
        if m.header.tick == self.tick && self.tick < self.end_tick {
            // the drive answered the SYNC of tick k: it follows its latched set point
            self.advance(m.speed_start_rpm, m.speed_rpm);
            self.devices
                .set_virtual_time(self.t0_ns + self.tick * self.period_ns);
        }
    }

    fn handle_control(&mut self, run: &RunControl, _now_ns: u64) {
        self.ack_tick = run.ack_tick;
    }

    fn handle_timeout(&mut self, now_ns: u64) {
        let due = self.next_due_ns();
        if self.lockstep || now_ns < due {
            return;
        }
        let latest = self.latest_rpm.take();
        let (from, to) = if self.devices.drive_command_rpm().is_some() {
            (0.0, 0.0)
        } else {
            self.watchdog.period(latest, now_ns, self.period_s)
        };
        self.advance(from, to);
        self.motor_clock.check(now_ns);
        self.queue_state();
    }

    fn handle_stop(&mut self, _now_ns: u64) {}

    fn poll_output(&mut self) -> Option<PlantState> {
        let window_open = self.tick <= self.ack_tick.saturating_add(topics::LOCKSTEP_WINDOW_TICKS);
        if self.lockstep && self.out.is_empty() && self.tick > self.published_tick && window_open {
            self.queue_state();
            self.published_tick = self.tick;
        }
        self.out.pop_front()
    }

    fn poll_timeout(&self) -> Wake {
        Wake::At {
            at_ns: self.next_due_ns(),
        }
    }

    fn report(&self) -> NodeReport {
        let inputs = [self.motor_clock.health(), Default::default()];
        let (tick, state) = if !self.lockstep {
            (self.tick, service_state::RUNNING)
        } else if self.published_tick >= self.end_tick {
            (self.published_tick, service_state::DONE)
        } else {
            (self.published_tick, service_state::RUNNING)
        };
        NodeReport {
            tick,
            state,
            inputs,
            deadline_misses: timing::misses_of(&inputs),
            faults: 0,
        }
    }
}

impl<D> PlantNode<D> {
    /// Real time: the next period's state is due half a period ahead of the encoder's
    /// schedule, so each sample sees a fresh state.
    fn next_due_ns(&self) -> u64 {
        (self.start_ns + (self.tick + 1) * self.period_ns).saturating_sub(self.period_ns / 2)
    }
}

#[cfg(test)]
#[path = "node_tests.rs"]
mod tests;
