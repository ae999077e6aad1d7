//! The recorder's per-pass rules, over plain values: when to acknowledge a motor-state tick
//! (lockstep flow control), when to flush a chunk left open, when to look for pruned files,
//! and how long a real-time pass waits before the next drain. No I/O, no clock.

/// Motor-state ticks between two acknowledging heartbeats.
pub const ACK_STEP_TICKS: u64 = 128;
/// Real time: shortest time between two drains, ns (samples queue meanwhile).
pub const COALESCE_NS: u64 = 5_000_000;

/// What one pass of the recorder does after its drain.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PassActions {
    /// Send a heartbeat now acknowledging this motor-state tick.
    pub ack_tick: Option<u64>,
    /// Flush the open chunk (it has been open for longer than `recorder.chunk_s`).
    pub flush: bool,
    /// A chunk was written since the last pass: look for files pruned by the size limit.
    pub check_pruned: bool,
}

/// The recorder's pass rules (see the module).
#[derive(Debug, Clone)]
pub struct Pace {
    acked: u64,
    flushes: u64,
    flushed_ns: u64,
    max_chunk_age_ns: u64,
    lockstep: bool,
}

impl Pace {
    /// Rules of a run (`lockstep` or real time) whose chunks may stay open for
    /// `max_chunk_age_ns`, starting at `now_ns` with `flushes` chunks written.
    pub fn new(lockstep: bool, max_chunk_age_ns: u64, flushes: u64, now_ns: u64) -> Self {
        Self {
            acked: 0,
            flushes,
            flushed_ns: now_ns,
            max_chunk_age_ns,
            lockstep,
        }
    }

    /// After a drain at `now_ns`: the highest motor-state tick written, the chunks written so
    /// far and the bytes of the open chunk.
    pub fn pass(
        &mut self,
        now_ns: u64,
        motor_tick: u64,
        flushes: u64,
        open_chunk_bytes: u64,
    ) -> PassActions {
        let mut a = PassActions::default();
        if motor_tick >= self.acked + ACK_STEP_TICKS {
            self.acked = motor_tick;
            a.ack_tick = Some(motor_tick);
        }
        if flushes != self.flushes {
            (self.flushes, self.flushed_ns) = (flushes, now_ns);
            a.check_pruned = true;
        } else if open_chunk_bytes > 0
            && now_ns.saturating_sub(self.flushed_ns) > self.max_chunk_age_ns
        {
            a.flush = true;
        }
        a
    }

    /// How long to wait after a pass that began at `pass_ns`, now `now_ns`, before the next
    /// drain, ns: real time coalesces a few periods' samples per wake-up; lockstep never waits
    /// (the plant waits for its acknowledgement).
    pub fn coalesce_ns(&self, pass_ns: u64, now_ns: u64) -> u64 {
        if self.lockstep {
            0
        } else {
            COALESCE_NS.saturating_sub(now_ns.saturating_sub(pass_ns))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tick_is_acknowledged_every_step_and_not_between() {
        let mut p = Pace::new(true, u64::MAX, 0, 0);
        assert_eq!(p.pass(0, ACK_STEP_TICKS - 1, 0, 0).ack_tick, None);
        assert_eq!(
            p.pass(0, ACK_STEP_TICKS, 0, 0).ack_tick,
            Some(ACK_STEP_TICKS)
        );
        assert_eq!(p.pass(0, ACK_STEP_TICKS + 5, 0, 0).ack_tick, None);
        let far = 10 * ACK_STEP_TICKS;
        assert_eq!(p.pass(0, far, 0, 0).ack_tick, Some(far));
    }

    #[test]
    fn an_open_chunk_is_flushed_once_older_than_its_age_and_a_write_restarts_the_age() {
        let age = 1_000_000_000;
        let mut p = Pace::new(false, age, 0, 0);
        assert!(!p.pass(age, 0, 0, 100).flush, "not older yet");
        assert!(!p.pass(age + 1, 0, 0, 0).flush, "nothing open");
        assert!(p.pass(age + 1, 0, 0, 100).flush);
        // a chunk written at 2 s: pruned files are looked for, the age starts again
        let a = p.pass(2 * age, 0, 1, 100);
        assert!(a.check_pruned && !a.flush);
        assert!(!p.pass(3 * age, 0, 1, 100).flush);
        assert!(p.pass(3 * age + 1, 0, 1, 100).flush);
    }

    #[test]
    fn real_time_coalesces_and_lockstep_never_waits() {
        let rt = Pace::new(false, 0, 0, 0);
        assert_eq!(rt.coalesce_ns(0, 1_000_000), COALESCE_NS - 1_000_000);
        assert_eq!(rt.coalesce_ns(0, 2 * COALESCE_NS), 0);
        assert_eq!(Pace::new(true, 0, 0, 0).coalesce_ns(0, 0), 0);
    }
}
