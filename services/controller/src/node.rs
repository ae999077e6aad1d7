//! The controller's per-tick rules ([`Node`]): the pairing of encoder and reference by tick, a
//! step on each pair (with the injected faults, status published before command), a stale hold
//! once per missed deadline (command before status), and a hold left behind at the end.

use std::collections::VecDeque;
use std::time::Duration;

use polyknee_common::inject::FaultInjector;
use polyknee_common::msg::{
    ControllerStatus, EncoderSample, MotorCommand, MotorState, ReferenceSample, RunControl,
    ServiceId, controller_state, service_state,
};
use polyknee_common::node::{Node, NodeReport, Wake};
use polyknee_common::profile::Profile;
use polyknee_common::timing;
use polyknee_common::topics;
use polyknee_common::validate::ConfigError;

use crate::core::ControllerCore;
use crate::pairing::Decision;

/// One input of the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControllerInput {
    /// `polyknee/encoder`.
    Encoder(EncoderSample),
    /// `polyknee/reference`.
    Reference(ReferenceSample),
    /// `polyknee/motor/state` (the actual speed, for the frozen-encoder check).
    Motor(MotorState),
}

/// One output of the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControllerOutput {
    /// `polyknee/motor/command`.
    Command(MotorCommand),
    /// `polyknee/controller/status`.
    Status(ControllerStatus),
}

/// The controller service's node: [`ControllerCore`] and its injected faults.
#[derive(Debug, Clone)]
pub struct ControllerNode {
    /// The control law, its holds and its input pairing.
    pub core: ControllerCore,
    faults: FaultInjector,
    period_ns: u64,
    deadline_ns: u64,
    start_ns: u64,
    now_ns: u64,
    /// The run ended: no decision after the final hold.
    stopped: bool,
    out: VecDeque<ControllerOutput>,
}

impl ControllerNode {
    /// The controller of `profile`, with its `--inject controller:…` faults (announced).
    pub fn new(profile: &Profile) -> Result<Self, ConfigError> {
        let faults = FaultInjector::for_service(profile, ServiceId::Controller);
        for a in faults.armed() {
            tracing::warn!("controller: injected fault armed: {a}");
        }
        let period_ns = profile.run.period_ns();
        let deadline = topics::ENCODER.deadline(Duration::from_nanos(period_ns));
        Ok(Self {
            core: ControllerCore::new(profile)?,
            faults,
            period_ns,
            deadline_ns: deadline.as_nanos().min(u128::from(u64::MAX)) as u64,
            start_ns: 0,
            now_ns: 0,
            stopped: false,
            out: VecDeque::new(),
        })
    }

    /// Takes the pairing's decision at the latest time handed in.
    fn decide(&mut self) {
        match self.core.inputs.poll(self.now_ns) {
            Some(Decision::Step(enc, r)) => {
                let tick = enc.header.tick;
                let (mut cmd, st) = self.core.step(&enc, &r);
                if let Some(e) = self.faults.command(tick, &mut cmd) {
                    tracing::warn!("controller: injected fault: {e}");
                }
                // status first: once the motor answers tick k, everything of tick k is out
                // (the recorder relies on that order)
                self.out.push_back(ControllerOutput::Status(st));
                self.out.push_back(ControllerOutput::Command(cmd));
            }
            Some(Decision::Hold(tick)) => {
                // encoder (or planner) silent for a deadline: hold, once per deadline
                let (cmd, st) = self.core.stale_hold(tick, controller_state::HOLD_STALE);
                self.out.push_back(ControllerOutput::Command(cmd));
                self.out.push_back(ControllerOutput::Status(st));
            }
            None => {}
        }
    }
}

impl Node for ControllerNode {
    type Input = ControllerInput;
    type Output = ControllerOutput;

    fn handle_start(&mut self, start: &RunControl, now_ns: u64) {
        self.now_ns = now_ns;
        self.start_ns = start.start_ns;
        let start_fig_ns = timing::start_of(start);
        if start.lockstep == 1 {
            self.core.inputs.start(start_fig_ns);
        } else {
            // the first samples are due a period after the start
            let first_due_ns = now_ns.max(start.start_ns + self.period_ns);
            self.core.inputs.arm(start_fig_ns, first_due_ns);
        }
    }

    fn handle_input(&mut self, input: ControllerInput, now_ns: u64) {
        self.now_ns = now_ns;
        match input {
            ControllerInput::Encoder(s) => self.core.inputs.on_encoder(s, now_ns),
            ControllerInput::Reference(r) => self.core.inputs.on_reference(r, now_ns),
            ControllerInput::Motor(m) => self.core.on_motor_state(&m),
        }
    }

    fn handle_timeout(&mut self, now_ns: u64) {
        self.now_ns = now_ns;
    }

    fn handle_stop(&mut self, now_ns: u64) {
        self.now_ns = now_ns;
        self.stopped = true;
        let next = self.core.inputs.last_done().map_or(0, |t| t + 1);
        let (cmd, _) = self.core.hold(next, controller_state::HOLD_STALE);
        self.out.push_back(ControllerOutput::Command(cmd));
    }

    fn poll_output(&mut self) -> Option<ControllerOutput> {
        if self.out.is_empty() && !self.stopped {
            self.decide();
        }
        self.out.pop_front()
    }

    fn poll_timeout(&self) -> Wake {
        // the next encoder sample is due at the start of the next tick (rt.controller.wait)
        let next = self.core.inputs.last_done().map_or(0, |t| t) + 1;
        Wake::Input {
            expected_ns: Some(self.start_ns + next * self.period_ns),
            within_ns: self.deadline_ns,
        }
    }

    fn report(&self) -> NodeReport {
        NodeReport {
            tick: self.core.inputs.last_done().unwrap_or(0),
            state: service_state::RUNNING,
            inputs: self.core.inputs.health(),
            deadline_misses: self.core.inputs.deadline_misses(),
            faults: self.core.faults(),
        }
    }
}

#[cfg(test)]
#[path = "node_tests.rs"]
mod tests;
