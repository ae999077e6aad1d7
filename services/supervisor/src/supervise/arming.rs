//! Arming: the motor follows commands only while the graph is armed.
//!
//! Armed = arm requested and every service of the graph up (READY, RUNNING or DONE). With
//! `run.arming = "auto"` the request stands from START on; with `"manual"` it comes from
//! `polyknee arm` (`polyknee disarm` withdraws it, in both modes). A service that dies takes the
//! graph down to disarmed (the motor holds) at once. Then:
//! - `auto`: the request stands, and the graph is armed again once the new instance is up.
//! - `manual`: the death withdraws the request. The graph stays disarmed, also once every
//!   service runs again, until a new `polyknee arm`; an arm request while a service is down (or
//!   its new instance not yet up) is refused, so a request sent before the operator could know
//!   of the death cannot re-arm the graph either.
//!
//! An arm request that arrives before the graph was started is ignored: a new supervisor (a
//! `polyknee run` started after the last one died) never arms by itself on a manual profile.
//! docs/SAFETY.md states these rules.

use polyknee_common::profile::Arming;

/// Arm request and armed state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ArmState {
    manual: bool,
    requested: bool,
    armed: bool,
}

/// An arm request refused (manual arming, the graph not complete).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refused;

impl ArmState {
    /// Before START: nothing requested, not armed.
    pub fn new(arming: Arming) -> Self {
        Self {
            manual: arming == Arming::Manual,
            requested: false,
            armed: false,
        }
    }

    /// At START (every service READY): `auto` requests arming, and is armed at once.
    pub fn at_start(&mut self) {
        self.requested = !self.manual;
        self.armed = self.requested;
    }

    /// Arming is manual (`polyknee arm`).
    pub fn manual(&self) -> bool {
        self.manual
    }

    /// `polyknee arm` (true) or `polyknee disarm` (false), with `all_up`: every service up
    /// now. A disarm is always taken; an arm on a manual profile only while every service is
    /// up.
    pub fn request(&mut self, arm: bool, all_up: bool) -> Result<(), Refused> {
        if arm && self.manual && !all_up {
            return Err(Refused);
        }
        self.requested = arm;
        Ok(())
    }

    /// A service's process ended during the run: on a manual profile the arm request is
    /// withdrawn (`true` when one stood). The armed state follows with [`ArmState::update`].
    pub fn service_died(&mut self) -> bool {
        let withdrawn = self.manual && self.requested;
        if self.manual {
            self.requested = false;
        }
        withdrawn
    }

    /// Whether the graph is armed now.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Re-evaluates with `all_up` (every service up); `Some(armed)` when it changed.
    pub fn update(&mut self, all_up: bool) -> Option<bool> {
        let now = self.requested && all_up;
        (now != self.armed).then(|| {
            self.armed = now;
            now
        })
    }
}
