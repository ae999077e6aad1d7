//! The host's own recovery from a lost or late CAN link during a run (sans-IO, virtual time).
//!
//! A fault the link caused ([`is_link_fault`]: the drive's RPDO timeout or heartbeat consumer,
//! the host's feedback or heartbeat watch) is recovered by the host itself when
//! `reset_fault_at_start` is on and `link_recovery_attempts` > 0: once a frame from the drive
//! arrives again, [`DriveHost::fault_reset`](super::DriveHost::fault_reset) (NMT Reset
//! Communication, the start-up script, the fault-reset edge) and the enable sequence at 0 rpm,
//! up to `link_recovery_attempts` times per episode ([`DriveEvent::LinkRecovering`], then
//! [`DriveEvent::LinkRecovered`] with `Enabled`). Any other fault in the episode leaves the
//! drive in Fault (power stage off, the rod held by the hydraulic lock) until the end. Only a
//! host that has run: a fault during the start-up is the start-up's error.

use super::host::FaultKind;

/// True for the faults a lost or late CAN link causes (and nothing else): the host's own
/// feedback and heartbeat watches, a boot-up, SDO or enable timeout, the drive leaving
/// Operation enabled by itself, and the drive's communication EMCYs (0x81xx, 0x82xx: RPDO
/// timeout 0x8250, heartbeat 0x8130, …), also as the code of a refused reset. A drive fault of
/// any other kind (overcurrent, …) is never reset automatically.
pub fn is_link_fault(kind: FaultKind, code: u32) -> bool {
    match kind {
        FaultKind::FeedbackLost
        | FaultKind::HeartbeatLost
        | FaultKind::DriveRebooted
        | FaultKind::BootTimeout
        | FaultKind::SdoTimeout
        | FaultKind::EnableTimeout
        | FaultKind::UnexpectedState => true,
        // a reset the drive refused because the link fault came back (0x8250 again) too
        FaultKind::Emcy | FaultKind::DriveFault | FaultKind::FaultResetRefused => {
            (0x8100..0x8300).contains(&code)
        }
        FaultKind::SdoAbort | FaultKind::Identity => false,
    }
}

/// One episode of the automatic recovery (from a fault to Operation enabled again).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkRecovery {
    /// The host reached Running once: recovery applies from then on.
    pub ran: bool,
    /// A fault since the last Running that is not a link fault: no automatic reset.
    pub other_fault: bool,
    /// A link fault since the last Running.
    pub link_fault: bool,
    /// A frame from the drive came since the fault (or the last reset attempt).
    pub heard: bool,
    /// Resets tried in this episode.
    pub attempts: u32,
}

impl LinkRecovery {
    /// A fault was reported.
    pub fn on_fault(&mut self, kind: FaultKind, code: u32) {
        if is_link_fault(kind, code) {
            self.link_fault = true;
            // frames from before the fault do not count: wait for the drive to answer again
            self.heard = false;
        } else {
            self.other_fault = true;
        }
    }

    /// A frame of the drive's node arrived (TPDO, heartbeat, EMCY, SDO): the link is back.
    pub fn on_drive_frame(&mut self) {
        self.heard = true;
    }

    /// Operation enabled reached: the episode ends; `Some(attempts)` when it was a recovery
    /// from a link fault.
    pub fn on_enabled(&mut self) -> Option<u32> {
        let recovered = (self.ran && self.link_fault).then_some(self.attempts);
        *self = Self {
            ran: true,
            ..Self::default()
        };
        recovered
    }

    /// Whether a reset is due now, for a host that is `faulted` with `allowed` attempts.
    pub fn due(&self, faulted: bool, allowed: u32) -> bool {
        faulted
            && self.ran
            && self.link_fault
            && !self.other_fault
            && self.heard
            && self.attempts < allowed
    }

    /// A reset was sent: wait to hear the drive again before the next one.
    pub fn on_reset(&mut self) -> u32 {
        self.attempts += 1;
        self.heard = false;
        self.attempts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_host_that_ran_resets_and_only_link_faults_once_heard() {
        let mut r = LinkRecovery::default();
        r.on_drive_frame();
        r.on_fault(FaultKind::BootTimeout, 0);
        assert!(!r.heard, "a frame before the fault does not count");
        r.on_drive_frame();
        assert!(!r.due(true, 5), "a start-up fault is the start-up's");
        assert_eq!(r.on_enabled(), None);
        r.on_fault(FaultKind::Emcy, 0x8250);
        assert!(!r.due(true, 5), "not heard since");
        r.on_drive_frame();
        assert!(r.due(true, 5));
        assert!(!r.due(false, 5), "not faulted");
        assert!(!r.due(true, 0), "recovery off");
        assert_eq!(r.on_reset(), 1);
        assert!(!r.due(true, 5), "wait to hear the drive again");
        r.on_drive_frame();
        assert!(!r.due(true, 1) && r.due(true, 2));
        assert_eq!(r.on_enabled(), Some(1));
        r.on_fault(FaultKind::Emcy, 0x8250);
        r.on_fault(FaultKind::Emcy, 0x2310); // overcurrent in the same episode
        r.on_drive_frame();
        assert!(!r.due(true, 5), "another fault: never by itself");
    }
}
