//! Arming: the motor follows commands only while the graph is armed.
//!
//! Armed = arm requested and every service of the graph up (READY, RUNNING or DONE). With
//! `run.arming = "auto"` the request stands from START on; with `"manual"` it comes from
//! `polyknee arm` (`polyknee disarm` withdraws it, in both modes). A service that dies takes the
//! graph down to disarmed (the motor holds) until its new instance is up; the request itself is
//! kept, so the graph is armed again once every service runs — as docs/SAFETY.md says for a
//! restart. An arm request that arrives before the graph was started is ignored.

use polyknee_common::profile::Arming;

/// Arm request and armed state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ArmState {
    manual: bool,
    requested: bool,
    armed: bool,
}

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

    /// `polyknee arm` (true) or `polyknee disarm` (false).
    pub fn request(&mut self, arm: bool) {
        self.requested = arm;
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
