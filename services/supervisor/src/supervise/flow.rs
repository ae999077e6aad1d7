//! When START goes out again, and the lockstep flow control it carries.
//!
//! START is repeated at least every `repeat_ns` (history reaches a new subscriber only with the
//! publisher's next send, so a restarted service needs a repeat to start), at once when the
//! armed state changed, and — in lockstep — whenever the acknowledged tick moved
//! `ack_step_ticks` on. The acknowledged tick is the last tick the supervisor has joined into a
//! row, and with a recorder in a lockstep graph no later than the recorder's heartbeat tick
//! (what it has written): plant-sim never runs more than `LOCKSTEP_WINDOW_TICKS` past it.

/// The last START sent and whether a new one is due.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Flow {
    last_sent_ns: u64,
    last_ack: u64,
    forced: bool,
}

impl Flow {
    /// START (ack 0) was just sent at `now_ns`.
    pub fn started(now_ns: u64) -> Self {
        Self {
            last_sent_ns: now_ns,
            last_ack: 0,
            forced: false,
        }
    }

    /// Send START with the next pass (the armed state changed).
    pub fn force(&mut self) {
        self.forced = true;
    }

    /// Whether START with `ack` is due at `now_ns`; if so it counts as sent.
    pub fn due(&mut self, now_ns: u64, ack: u64, lockstep: bool, timing: &super::Timing) -> bool {
        let due = self.forced
            || (lockstep && ack >= self.last_ack + timing.ack_step_ticks)
            || now_ns.saturating_sub(self.last_sent_ns) > timing.repeat_ns;
        if due {
            self.forced = false;
            self.last_sent_ns = now_ns;
            self.last_ack = ack;
        }
        due
    }

    /// When the next repeat is due at the latest, ns.
    pub fn next_repeat_ns(&self, timing: &super::Timing) -> u64 {
        self.last_sent_ns + timing.repeat_ns + 1
    }
}

/// The acknowledged tick: the last joined tick (`next_tick − 1`), no later than the recorder's
/// heartbeat tick when `recorder_tick` is given (a recorder in a lockstep graph).
pub fn ack_tick(next_tick: u64, recorder_tick: Option<u64>) -> u64 {
    let joined = next_tick.saturating_sub(1);
    recorder_tick.map_or(joined, |r| joined.min(r))
}
