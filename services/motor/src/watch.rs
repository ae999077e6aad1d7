//! The command watchdog: which command the guard gets each real-time period. No I/O, no clock:
//! times are arguments (ns of CLOCK_MONOTONIC).
//!
//! The latest command is followed while it is younger than `safety.command_deadline_periods`
//! periods; after that the guard gets nothing and holds (and, after
//! `safety.disable_after_hold_s` of holding, disables the drive); the next fresh command is
//! followed again. Every deadline that passed without a command is one miss on the command's
//! [`InputClock`], whether the late command or the period's check noticed it first.

use std::time::Duration;

use polyknee_common::msg::MotorCommand;
use polyknee_common::timing::InputClock;
use polyknee_common::topics;

/// What one real-time period applies (see [`CommandWatch::period`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodInput {
    /// Tick of the latest command taken (0 before any): the stamp of the motor state.
    pub tick: u64,
    /// The command to follow, `None` when it is stale or none came yet (hold).
    pub command: Option<MotorCommand>,
    /// Time since the previous period, s (at most 10 periods; one period for the first).
    pub dt_s: f64,
}

/// Freshness of `polyknee/motor/command` in real time.
#[derive(Debug, Clone)]
pub struct CommandWatch {
    clock: InputClock,
    latest: Option<MotorCommand>,
    last_period_ns: Option<u64>,
    period_s: f64,
}

impl CommandWatch {
    /// A watchdog with the command deadline `deadline` for a control period of `period_s` s.
    pub fn new(deadline: Duration, period_s: f64) -> Self {
        Self {
            clock: InputClock::with_deadline(topics::MOTOR_COMMAND.name, deadline),
            latest: None,
            last_period_ns: None,
            period_s,
        }
    }

    /// START at `start_ns`; the first command is due at `first_due_ns` (real time).
    pub fn arm(&mut self, start_ns: u64, first_due_ns: u64) {
        self.clock.arm(start_ns, first_due_ns);
    }

    /// START at `start_ns` without a deadline (lockstep: the commands come by tick).
    pub fn start(&mut self, start_ns: u64) {
        self.clock.start(start_ns);
    }

    /// `cmd` was taken at `now_ns`; it becomes the latest (a deadline that ended without a
    /// command before it is counted now).
    pub fn on_command(&mut self, cmd: MotorCommand, now_ns: u64) {
        self.latest = Some(cmd);
        self.clock.on_sample(cmd.header.stamp_ns, now_ns);
    }

    /// The period starting at `now_ns`: the latest command if it is fresh, else none (hold).
    /// Counts the deadlines that ended without a command.
    pub fn period(&mut self, now_ns: u64) -> PeriodInput {
        self.clock.check(now_ns);
        let fresh = self.clock.fresh(now_ns);
        let dt_s = self.last_period_ns.map_or(self.period_s, |t| {
            (now_ns.saturating_sub(t) as f64 * 1e-9).min(10.0 * self.period_s)
        });
        self.last_period_ns = Some(now_ns);
        PeriodInput {
            tick: self.latest.map_or(0, |c| c.header.tick),
            command: self.latest.filter(|_| fresh),
            dt_s,
        }
    }

    /// The command's timing (for the heartbeat).
    pub fn clock(&self) -> &InputClock {
        &self.clock
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::SimMotor;
    use crate::core::MotorCore;
    use polyknee_common::msg::{Header, drive_state};
    use polyknee_common::profile::Profile;

    const MS: u64 = 1_000_000;

    fn command(tick: u64, rpm: f64, stamp_ns: u64) -> MotorCommand {
        MotorCommand {
            header: Header {
                tick,
                stamp_ns,
                ..Header::default()
            },
            ..MotorCommand::run(tick, rpm)
        }
    }

    /// The motor core and its watchdog at 500 Hz (deadline 3 periods = 6 ms), disabling the
    /// drive after 0.1 s of holding; START at 0, first command due at 2 ms.
    fn motor() -> (CommandWatch, MotorCore<SimMotor>) {
        let mut p = Profile::default();
        p.safety.disable_after_hold_s = 0.1;
        let period_ns = p.run.period_ns();
        assert_eq!(period_ns, 2 * MS);
        let deadline = Duration::from_nanos(p.safety.command_deadline_periods * period_ns);
        let mut w = CommandWatch::new(deadline, p.run.period_s());
        w.arm(0, period_ns);
        let core = MotorCore::new(
            SimMotor::new(&p.motor, 1e-4, &p.sensing, p.run.seed),
            &p.safety,
        );
        (w, core)
    }

    /// One period of the real-time loop at `now_ns` with the commands `taken` (with the time
    /// each was taken at) first: the motor state's drive state and commanded speed.
    fn period(
        w: &mut CommandWatch,
        core: &mut MotorCore<SimMotor>,
        taken: &[(MotorCommand, u64)],
        now_ns: u64,
    ) -> (u32, f64) {
        for (c, at) in taken {
            w.on_command(*c, *at);
        }
        let p = w.period(now_ns);
        let s = core
            .period(p.tick, now_ns, p.command.as_ref(), None, p.dt_s)
            .expect("the model-level motor answers at once");
        (s.drive_state, s.applied_rpm)
    }

    #[test]
    fn a_silent_controller_makes_the_motor_hold_then_disable_and_a_fresh_command_recovers() {
        let (mut w, mut core) = motor();
        let mut t = 2 * MS;
        // fresh commands every period: followed (ramping up at 120 rpm per period)
        for k in 1..=10u64 {
            let c = command(k, 500.0, t - 100_000);
            let (state, rpm) = period(&mut w, &mut core, &[(c, t - 50_000)], t);
            assert_eq!(state, drive_state::RUNNING);
            assert_eq!(rpm, (120.0 * k as f64).min(500.0));
            t += 2 * MS;
        }
        assert_eq!(w.clock().misses(), 0);
        // the controller goes silent after the command taken at 19.95 ms
        let last = t - 2 * MS - 50_000;
        let mut held_at = None;
        let mut disabled_at = None;
        while t < last + 200 * MS {
            let (state, rpm) = period(&mut w, &mut core, &[], t);
            let age = t - last;
            if age <= 6 * MS {
                assert_eq!(
                    (state, rpm),
                    (drive_state::RUNNING, 500.0),
                    "fresh at {age} ns"
                );
            } else {
                assert_ne!(state, drive_state::RUNNING, "stale at {age} ns");
                held_at.get_or_insert(age);
                if state == drive_state::DISABLED {
                    disabled_at.get_or_insert(age);
                    assert_eq!(rpm, 0.0);
                }
            }
            t += 2 * MS;
        }
        // held in the first period after the 6 ms deadline, disabled 0.1 s of holding later
        let held_at = held_at.expect("held");
        assert!(
            held_at > 6 * MS && held_at <= 8 * MS,
            "held {held_at} ns after"
        );
        let disabled_at = disabled_at.expect("disabled");
        assert!(
            disabled_at >= held_at + 98 * MS && disabled_at <= held_at + 102 * MS,
            "disabled {disabled_at} ns after the last command (held at {held_at})"
        );
        // one miss per deadline of the silence (≈ 200 ms / 6 ms)
        let silence = t - 2 * MS - last;
        assert_eq!(u64::from(w.clock().misses()), (silence - 1) / (6 * MS));
        // a fresh command: followed again (the ramp from 0 at the acceleration limit)
        let c = command(200, 500.0, t - 100_000);
        let (state, rpm) = period(&mut w, &mut core, &[(c, t - 50_000)], t);
        assert_eq!(state, drive_state::RUNNING);
        assert!(rpm > 0.0 && rpm <= 500.0, "{rpm} rpm");
        assert!(core.guard.stale_holds > 90, "{}", core.guard.stale_holds);
    }

    #[test]
    fn a_late_command_is_a_miss_whether_taken_before_or_after_the_check() {
        // last command at 2 ms; the next one is taken 7 ms later, in the same wake-up as the
        // period's check: counted once either way, and followed (it is fresh now)
        let (mut w, mut core) = motor();
        period(
            &mut w,
            &mut core,
            &[(command(1, 300.0, 1_900_000), 2 * MS)],
            2 * MS,
        );
        let late = command(2, 300.0, 8 * MS);
        let (state, _) = period(&mut w, &mut core, &[(late, 9 * MS)], 9 * MS + 10_000);
        assert_eq!(state, drive_state::RUNNING);
        assert_eq!(w.clock().misses(), 1);
        assert!(w.clock().health().slack_min_us < 0);
        let (mut w2, mut core2) = motor();
        period(
            &mut w2,
            &mut core2,
            &[(command(1, 300.0, 1_900_000), 2 * MS)],
            2 * MS,
        );
        let p = w2.period(9 * MS);
        assert_eq!(p.command, None, "stale at the check: hold");
        w2.on_command(late, 9 * MS + 10_000);
        assert_eq!(w2.clock().misses(), 1);
        assert_eq!(w2.period(9 * MS + 20_000).command, Some(late));
        // exactly on the deadline: still fresh, no miss
        let (mut w3, mut core3) = motor();
        period(
            &mut w3,
            &mut core3,
            &[(command(1, 300.0, 1_900_000), 2 * MS)],
            2 * MS,
        );
        assert!(w3.period(8 * MS).command.is_some());
        assert_eq!(w3.clock().misses(), 0);
        assert!(w3.period(8 * MS + 1).command.is_none());
        assert_eq!(w3.clock().misses(), 1);
    }

    #[test]
    fn before_the_first_command_the_motor_holds() {
        let (mut w, mut core) = motor();
        assert_eq!(
            period(&mut w, &mut core, &[], 2 * MS).0,
            drive_state::HOLDING
        );
        assert_eq!(w.period(9 * MS).tick, 0);
        assert_eq!(w.clock().misses(), 1, "the first command was due at 2 ms");
    }
}
