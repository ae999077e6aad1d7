//! Applying a service's real-time options, and the wait of its loop (system calls).
//!
//! The options, their validation and the pure wait plan are `polyknee_runtime::rt`, re-exported
//! here so that one path reaches both.

use std::time::Duration;

pub use polyknee_common::rt::*;

use crate::clock::{now_ns, sleep_until_ns};

fn errno() -> i32 {
    std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
}

fn errno_text(e: i32) -> String {
    std::io::Error::from_raw_os_error(e).to_string()
}

fn rlimit(resource: libc::__rlimit_resource_t) -> Option<u64> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `r` is a valid, writable rlimit.
    let rc = unsafe { libc::getrlimit(resource, &mut r) };
    (rc == 0 && r.rlim_cur != libc::RLIM_INFINITY).then_some(r.rlim_cur)
}

/// The CPUs the calling thread may run on.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; the kernel writes at most its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..=MAX_CPU)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

/// Applies `cfg` to the calling thread (and so to the threads it spawns later); `who` names
/// the process in the warnings. Returns one warning per option that could not be applied.
pub fn apply(cfg: &RtConfig, who: &str) -> Vec<String> {
    let mut warnings = Vec::new();
    if cfg.timer_slack_ns > 0 {
        // SAFETY: PR_SET_TIMERSLACK takes one integer argument.
        let rc =
            unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, cfg.timer_slack_ns as libc::c_ulong) };
        if rc != 0 {
            warnings.push(format!(
                "{who}: timer slack {} ns refused: {}; running with the kernel's",
                cfg.timer_slack_ns,
                errno_text(errno())
            ));
        }
    }
    if !cfg.cpus.is_empty() {
        // SAFETY: a zeroed cpu_set_t is a valid empty set; every index is ≤ MAX_CPU (validated,
        // and filtered here again) so CPU_SET stays inside it.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &c in cfg.cpus.iter().filter(|&&c| c <= MAX_CPU) {
                libc::CPU_SET(c, &mut set);
            }
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if rc != 0 {
            warnings.push(affinity_warning(who, &cfg.cpus, errno(), &allowed_cpus()));
        }
    }
    if cfg.mlockall {
        // SAFETY: mlockall has no memory-safety preconditions.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            let e = errno();
            warnings.push(mlock_warning(who, e, rlimit(libc::RLIMIT_MEMLOCK)));
        }
    }
    if cfg.fifo_priority > 0 {
        let param = libc::sched_param {
            sched_priority: cfg.fifo_priority.min(99) as libc::c_int,
        };
        // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
            let e = errno();
            warnings.push(fifo_warning(
                who,
                cfg.fifo_priority,
                e,
                rlimit(libc::RLIMIT_RTPRIO),
            ));
        }
    }
    warnings
}

/// Sleeps until `due_ns` (CLOCK_MONOTONIC): [`WaitStrategy::Block`] sleeps to it directly,
/// [`WaitStrategy::SleepThenPoll`] sleeps to `lead_ns` before it and spins on the clock for the
/// rest (a periodic clock without the timer's wake-up lateness). Returns the time woken, ns.
pub fn sleep_until(strategy: WaitStrategy, due_ns: u64) -> u64 {
    match strategy {
        WaitStrategy::Block => {
            sleep_until_ns(due_ns);
            now_ns()
        }
        WaitStrategy::SleepThenPoll { lead_ns, .. } => {
            let wake = due_ns.saturating_sub(lead_ns);
            if now_ns() < wake {
                sleep_until_ns(wake);
            }
            loop {
                let now = now_ns();
                if now >= due_ns || crate::signals::stop_requested() {
                    return now;
                }
                std::hint::spin_loop();
            }
        }
    }
}

/// The wait of a service loop: a [`WaitStrategy`] and its counters.
#[derive(Debug, Clone)]
pub struct Waiter {
    strategy: WaitStrategy,
    stats: WaitStats,
}

impl Waiter {
    /// A waiter with `strategy`.
    pub fn new(strategy: WaitStrategy) -> Self {
        Self {
            strategy,
            stats: WaitStats::default(),
        }
    }

    /// The strategy.
    pub fn strategy(&self) -> WaitStrategy {
        self.strategy
    }

    /// The counters so far.
    pub fn stats(&self) -> WaitStats {
        self.stats
    }

    /// Waits for input expected at `expected_ns` (CLOCK_MONOTONIC; `None`: unknown) for at most
    /// `timeout`. `ready` says, without consuming it, whether input is there; `block` is the
    /// loop's blocking wait (e.g. `|t| ipc::wait(&ws, t)`, `false`: stop). Returns `false` when
    /// the process was asked to stop.
    pub fn wait<E>(
        &mut self,
        expected_ns: Option<u64>,
        timeout: Duration,
        mut ready: impl FnMut() -> bool,
        mut block: impl FnMut(Duration) -> Result<bool, E>,
    ) -> Result<bool, E> {
        self.stats.waits += 1;
        let now = now_ns();
        let plan = WaitPlan::new(self.strategy, expected_ns, now, timeout);
        let Some(poll_until) = plan.poll_until_ns else {
            self.stats.blocked += 1;
            return block(timeout);
        };
        if ready() {
            self.stats.ready_at_once += 1;
            return Ok(!crate::signals::stop_requested());
        }
        if let Some(t) = plan.sleep_until_ns {
            sleep_until_ns(t);
            if crate::signals::stop_requested() {
                return Ok(false);
            }
        }
        let t0 = now_ns();
        if expected_ns.is_some_and(|e| t0 > e) {
            self.stats.woke_late += 1;
        }
        loop {
            if ready() {
                self.stats.ready_in_poll += 1;
                self.stats.poll_ns += now_ns().saturating_sub(t0);
                return Ok(!crate::signals::stop_requested());
            }
            let t = now_ns();
            if t >= poll_until {
                self.stats.poll_ns += t.saturating_sub(t0);
                break;
            }
            std::hint::spin_loop();
        }
        self.stats.blocked += 1;
        let left = plan.block_until_ns.saturating_sub(now_ns());
        block(Duration::from_nanos(left))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unavailable_options_give_warnings_not_errors() {
        // in a thread of its own: the options apply to the calling thread only
        let w = std::thread::spawn(|| {
            let cfg = RtConfig {
                cpus: vec![MAX_CPU],
                fifo_priority: 10,
                ..RtConfig::default()
            };
            apply(&cfg, "test")
        })
        .join()
        .unwrap();
        assert!(
            w.iter()
                .any(|w| w.starts_with("test: cannot pin to CPU 1023")),
            "{w:?}"
        );
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            assert!(
                w.iter().any(|w| w.contains("SCHED_FIFO priority 10")),
                "{w:?}"
            );
        }
        assert!(apply(&RtConfig::default(), "test").is_empty());
    }

    #[test]
    fn waiter_returns_on_input_seen_while_polling_and_blocks_otherwise() {
        let strategy = WaitStrategy::SleepThenPoll {
            lead_ns: 0,
            poll_ns: 5_000_000,
        };
        let mut w = Waiter::new(strategy);
        let mut calls = 0;
        let r: Result<bool, ()> = w.wait(
            Some(now_ns()),
            Duration::from_secs(1),
            || {
                calls += 1;
                calls >= 3
            },
            |_| panic!("must not block"),
        );
        assert_eq!(r, Ok(true));
        assert_eq!(calls, 3);
        assert_eq!((w.stats().ready_in_poll, w.stats().blocked), (1, 0));
        // input never comes: one blocking wait, with what is left of the timeout
        let mut blocked_for = None;
        let r: Result<bool, ()> = w.wait(
            Some(now_ns()),
            Duration::from_secs(1),
            || false,
            |t| {
                blocked_for = Some(t);
                Ok(true)
            },
        );
        assert_eq!(r, Ok(true));
        assert!(blocked_for.is_some_and(|t| t <= Duration::from_secs(1)));
        // input already there: no sleep, no poll
        assert_eq!(
            w.wait::<()>(
                Some(u64::MAX),
                Duration::from_secs(1),
                || true,
                |_| Ok(true)
            ),
            Ok(true)
        );
        let st = w.stats();
        assert_eq!((st.waits, st.ready_at_once, st.blocked), (3, 1, 1));
        // Block: straight to the blocking wait
        let mut b = Waiter::new(WaitStrategy::Block);
        assert_eq!(
            b.wait::<()>(Some(0), Duration::ZERO, || true, |_| Ok(false)),
            Ok(false)
        );
        assert_eq!(b.stats().blocked, 1);
    }
}
