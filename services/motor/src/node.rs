//! The motor's per-tick rules ([`Node`]). Lockstep: one period per new command, at its tick's
//! time, with the knee angle of its own tick. Real time: one period per pass, on the command
//! watchdog's choice (the latest command while fresh, else a hold). Arming follows the run
//! control; at the end one hold period, then the drive is left safe.

use std::collections::VecDeque;
use std::time::Duration;

use polyknee_common::msg::{
    EncoderSample, MotorCommand, MotorState, PlantState, RunControl, encoder_status, service_state,
};
use polyknee_common::node::{Node, NodeReport, Wake};
use polyknee_common::profile::Profile;
use polyknee_common::timing::{self, InputClock};
use polyknee_common::topics;

use crate::backend::MotorBackend;
use crate::core::MotorCore;
use crate::watch::CommandWatch;

/// One input of the motor service.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotorInput {
    /// `polyknee/motor/command`.
    Command(MotorCommand),
    /// `polyknee/encoder` (the freshest knee angle, for the range-of-motion guard).
    Encoder(EncoderSample),
    /// `polyknee/plant/state` (simulation only, for a model-level drive: its motor encoder
    /// and torque read the pump's shaft; see [`MotorBackend::sense_plant`]). Lockstep: the
    /// plant publishes state k before command k is made and not k+1 before motor state k, so
    /// the period of command k reads state k.
    Plant(PlantState),
}

/// The motor service's node: [`MotorCore`] (guard and drive), its command watchdog and the
/// encoder's clock.
pub struct MotorNode<B> {
    /// Guard and drive.
    pub core: MotorCore<B>,
    lockstep: bool,
    period_ns: u64,
    period_s: f64,
    start_ns: u64,
    /// Lockstep time: the time of the start plus tick × period (monotonic for the drive).
    t0_ns: u64,
    /// The freshest valid knee angle: (tick, deg).
    knee: Option<(u64, f64)>,
    last_tick: Option<u64>,
    /// Commands taken and not yet applied, with the time they were taken, ns.
    pending: Vec<(MotorCommand, u64)>,
    watch: CommandWatch,
    enc_clock: InputClock,
    stop: Stop,
    out: VecDeque<MotorState>,
}

/// The longest wait on the drive's link in one pass while its answer is awaited, ns.
const LINK_WAIT_NS: u64 = 1_000_000;

impl<B: MotorBackend> MotorNode<B> {
    /// The motor of `profile` on `backend`.
    pub fn new(profile: &Profile, backend: B) -> Self {
        let period_ns = profile.run.period_ns();
        let deadline_ns = profile.safety.command_deadline_periods * period_ns;
        Self {
            core: MotorCore::new(backend, &profile.safety),
            lockstep: true,
            period_ns,
            period_s: profile.run.period_s(),
            start_ns: 0,
            t0_ns: 0,
            knee: None,
            last_tick: None,
            pending: Vec::new(),
            watch: CommandWatch::new(Duration::from_nanos(deadline_ns), profile.run.period_s()),
            enc_clock: InputClock::new(&topics::ENCODER, Duration::from_nanos(period_ns)),
            stop: Stop::Running,
            out: VecDeque::new(),
        }
    }

    /// Lockstep: the commands taken so far, one period each (a tick not newer than the last
    /// one is skipped); a period waiting for its drive's answer holds the next ones back.
    fn lockstep_periods(&mut self) {
        let mut taken = 0;
        while let Some(&(c, at)) = self.pending.get(taken) {
            if self.core.awaiting() {
                break;
            }
            taken += 1;
            self.watch.on_command(c, at);
            let tick = c.header.tick;
            if self.last_tick.is_some_and(|t| tick <= t) {
                continue;
            }
            self.last_tick = Some(tick);
            let now = self.t0_ns + tick * self.period_ns;
            let knee = self.knee.filter(|(t, _)| *t <= tick).map(|(_, k)| k);
            let s = self.core.period(tick, now, Some(&c), knee, self.period_s);
            self.out.extend(s);
        }
        if taken > 0 {
            self.pending.drain(..taken);
        }
    }

    /// After STOP: the awaited period, then one hold period at the next tick, then the drive
    /// is left safe.
    fn finish(&mut self) {
        if self.core.awaiting() {
            return;
        }
        match self.stop {
            Stop::Running | Stop::Done => {}
            Stop::HoldDue(now_ns) => {
                let next = self.last_tick.map_or(0, |t| t + 1);
                let s = self.core.period(next, now_ns, None, None, self.period_s);
                self.out.extend(s);
                self.stop = Stop::HoldSent;
            }
            Stop::HoldSent => {
                self.core.shutdown_backend();
                self.stop = Stop::Done;
            }
        }
    }
}

/// Where the node is in its leaving.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Stop {
    Running,
    /// STOP came: the hold period is due at this time, ns.
    HoldDue(u64),
    /// The hold period was applied; the drive is left safe once its state is out.
    HoldSent,
    /// The drive was left safe.
    Done,
}

impl<B: MotorBackend> Node for MotorNode<B> {
    type Input = MotorInput;
    type Output = MotorState;

    fn handle_start(&mut self, start: &RunControl, now_ns: u64) {
        self.lockstep = start.lockstep == 1;
        self.start_ns = start.start_ns;
        self.t0_ns = now_ns;
        self.core.set_lockstep(self.lockstep);
        self.core.start_run(start.start_ns);
        let start_fig_ns = timing::start_of(start);
        if self.lockstep {
            self.watch.start(start_fig_ns);
            self.enc_clock.start(start_fig_ns);
        } else {
            // the first sample is due one period after the start time
            let first_due_ns = now_ns.max(start.start_ns + self.period_ns);
            self.watch.arm(start_fig_ns, first_due_ns);
            self.enc_clock.arm(start_fig_ns, first_due_ns);
        }
    }

    fn handle_input(&mut self, input: MotorInput, now_ns: u64) {
        match input {
            MotorInput::Command(c) => self.pending.push((c, now_ns)),
            MotorInput::Plant(p) => self.core.sense_plant(&p),
            MotorInput::Encoder(e) => {
                self.enc_clock.on_sample(e.header.stamp_ns, now_ns);
                if e.status == encoder_status::OK {
                    self.knee = Some((e.header.tick, e.knee_deg));
                }
            }
        }
    }

    fn handle_control(&mut self, run: &RunControl, _now_ns: u64) {
        self.core.guard.set_armed(run.armed == 1);
    }

    fn handle_timeout(&mut self, now_ns: u64) {
        if self.lockstep || self.core.awaiting() || self.stop != Stop::Running {
            return;
        }
        for (c, at) in self.pending.drain(..) {
            self.watch.on_command(c, at);
            self.last_tick = Some(c.header.tick);
        }
        let p = self.watch.period(now_ns);
        let knee = self.knee.map(|(_, k)| k);
        let s = self
            .core
            .period(p.tick, now_ns, p.command.as_ref(), knee, p.dt_s);
        self.out.extend(s);
        self.enc_clock.check(now_ns);
    }

    fn handle_stop(&mut self, now_ns: u64) {
        // (a command still pending is not applied after STOP)
        self.pending.clear();
        let next = self.last_tick.map_or(0, |t| t + 1);
        let at = if self.lockstep {
            self.t0_ns + next * self.period_ns
        } else {
            now_ns
        };
        self.stop = Stop::HoldDue(at);
    }

    fn poll_output(&mut self) -> Option<MotorState> {
        if self.out.is_empty() && self.core.awaiting() {
            self.out.extend(self.core.poll_period());
        }
        if self.out.is_empty() {
            if self.stop != Stop::Running {
                self.finish();
            } else if self.lockstep {
                self.lockstep_periods();
            }
        }
        self.out.pop_front()
    }

    fn poll_timeout(&self) -> Wake {
        if self.core.awaiting() {
            return Wake::Device {
                within_ns: LINK_WAIT_NS,
            };
        }
        // the next command follows the next encoder tick (rt.motor.wait)
        let next = self.last_tick.map_or(0, |t| t) + 1;
        Wake::Input {
            expected_ns: Some(self.start_ns + next * self.period_ns),
            within_ns: self.period_ns,
        }
    }

    fn report(&self) -> NodeReport {
        let inputs = [self.watch.clock().health(), self.enc_clock.health()];
        NodeReport {
            tick: self.last_tick.unwrap_or(0),
            state: service_state::RUNNING,
            inputs,
            deadline_misses: timing::misses_of(&inputs),
            faults: self.core.guard.rejected + self.core.guard.rom_holds,
        }
    }
}

#[cfg(test)]
#[path = "node_tests.rs"]
mod tests;
