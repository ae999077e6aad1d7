//! Real-time options of one service process, and the wait of its loop.
//!
//! Every service takes an [`RtConfig`] from its profile (`[rt.encoder]`, `[rt.controller]`, …,
//! see [`RtProfile`]) and calls `polyknee_runtime::rt::apply` once at start, before it spawns threads: CPU affinity,
//! SCHED_FIFO priority, `mlockall`, timer slack. Without the privilege an option needs, `apply`
//! returns a warning and the process runs on with the normal setting — never an error.
//!
//! The wait: `Waiter::wait` (polyknee-runtime) wraps the loop's blocking wait (`ipc::wait(&ws, timeout)`), and
//! `sleep_until` the encoder's absolute `clock_nanosleep`. With [`WaitKind::SleepThenPoll`]
//! the process sleeps until `lead_us` before the input is expected, then polls for it until
//! `poll_us` after that time, then blocks on the event as before. Why: on a 2-vCPU VM waking a
//! sleeping process costs 4–60 µs, far more than the shared-memory transfer (< 1 µs); a process
//! that is already running when the sample lands sees it at once. A late or silent publisher
//! costs at most `lead_us + poll_us` of spinning per period.
//!
//! This module holds the options and the pure decisions (no I/O); applying them and waiting is
//! `polyknee_runtime::rt`. Time is CLOCK_MONOTONIC ns.

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::validate::{ConfigError, check_range_u64, key, relation_error};

/// Largest CPU index accepted in [`RtConfig::cpus`] (the kernel's `CPU_SETSIZE` − 1).
pub const MAX_CPU: usize = 1023;

/// How a loop waits for its next input.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum WaitKind {
    /// Block on the input's event (a wake-up per sample).
    #[default]
    Block,
    /// Sleep until `lead_us` before the expected sample, then poll until `poll_us` after it,
    /// then block.
    SleepThenPoll,
}

/// `[rt.<service>]`: the real-time options of one service process.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtConfig {
    /// CPUs the process may run on (`sched_setaffinity`); empty: wherever the scheduler likes.
    pub cpus: Vec<usize>,
    /// SCHED_FIFO priority 1..=99 (`sched_setscheduler`); 0: the normal scheduler.
    pub fifo_priority: u32,
    /// Lock all pages in RAM, present and future (`mlockall(MCL_CURRENT | MCL_FUTURE)`).
    pub mlockall: bool,
    /// Timer slack, ns (`prctl(PR_SET_TIMERSLACK)`); 0: keep the kernel's (50 µs for normal
    /// tasks; SCHED_FIFO tasks have none).
    pub timer_slack_ns: u64,
    /// How the loop waits for its input.
    pub wait: WaitKind,
    /// [`WaitKind::SleepThenPoll`]: wake this long before the expected input, µs.
    pub lead_us: u64,
    /// [`WaitKind::SleepThenPoll`]: poll until this long after the expected input, µs.
    pub poll_us: u64,
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            cpus: Vec::new(),
            fifo_priority: 0,
            mlockall: false,
            timer_slack_ns: 0,
            wait: WaitKind::Block,
            // measured with `polyknee bench chain`: 30 µs covers the timer's usual lateness on
            // the 2-vCPU VM; polling up to 500 µs past the due time costs CPU only when the
            // sample is late, and keeps late samples off the (cross-CPU) event wake-up
            lead_us: 30,
            poll_us: 500,
        }
    }
}

/// The wait of a loop, as `Waiter` (polyknee-runtime) and `sleep_until` use it.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum WaitStrategy {
    /// Block on the event.
    Block,
    /// Sleep until `lead_ns` before the expected time, poll until `poll_ns` after it.
    SleepThenPoll {
        /// Wake-up lead before the expected time, ns.
        lead_ns: u64,
        /// Polling past the expected time, ns.
        poll_ns: u64,
    },
}

impl RtConfig {
    /// Checks ranges; `p` is the section's key (`rt.encoder`).
    pub fn validate(&self, p: &str) -> Result<(), ConfigError> {
        if self.cpus.len() > 64 {
            return Err(relation_error(
                p,
                "cpus",
                format!("{} entries", self.cpus.len()),
                "at most 64 CPUs",
            ));
        }
        for &c in &self.cpus {
            check_range_u64(p, "cpus", c as u64, 0, MAX_CPU as u64, "")?;
        }
        check_range_u64(p, "fifo_priority", self.fifo_priority.into(), 0, 99, "")?;
        check_range_u64(
            p,
            "timer_slack_ns",
            self.timer_slack_ns,
            0,
            10_000_000,
            "ns",
        )?;
        check_range_u64(p, "lead_us", self.lead_us, 0, 100_000, "µs")?;
        check_range_u64(p, "poll_us", self.poll_us, 0, 100_000, "µs")
    }

    /// The wait strategy these options describe.
    pub fn strategy(&self) -> WaitStrategy {
        match self.wait {
            WaitKind::Block => WaitStrategy::Block,
            WaitKind::SleepThenPoll => WaitStrategy::SleepThenPoll {
                lead_ns: self.lead_us * 1000,
                poll_ns: self.poll_us * 1000,
            },
        }
    }
}

/// `[rt]`: the real-time options of every service.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RtProfile {
    /// polyknee-encoder.
    pub encoder: RtConfig,
    /// polyknee-controller.
    pub controller: RtConfig,
    /// polyknee-motor.
    pub motor: RtConfig,
    /// polyknee-planner.
    pub planner: RtConfig,
    /// polyknee-plant-sim.
    pub plant_sim: RtConfig,
    /// polyknee-recorder.
    pub recorder: RtConfig,
}

impl RtProfile {
    /// Checks every service's options; `p` is the section's key (`rt`).
    pub fn validate(&self, p: &str) -> Result<(), ConfigError> {
        use crate::msg::ServiceId;
        for id in ServiceId::ALL {
            self.for_service(id)
                .validate(&key(p, id.name().replace('-', "_").as_str()))?;
        }
        Ok(())
    }

    /// The options of service `id`.
    pub fn for_service(&self, id: crate::msg::ServiceId) -> &RtConfig {
        use crate::msg::ServiceId::*;
        match id {
            Encoder => &self.encoder,
            Controller => &self.controller,
            Motor => &self.motor,
            Planner => &self.planner,
            PlantSim => &self.plant_sim,
            Recorder => &self.recorder,
            // the bridge runs at the lowest priority (`bridge.nice`), never real time
            Bridge => &NORMAL,
        }
    }
}

/// The normal scheduler, no affinity, no locked memory (what the bridge gets).
static NORMAL: RtConfig = RtConfig {
    cpus: Vec::new(),
    fifo_priority: 0,
    mlockall: false,
    timer_slack_ns: 0,
    wait: WaitKind::Block,
    lead_us: 30,
    poll_us: 500,
};

fn errno_text(e: i32) -> String {
    std::io::Error::from_raw_os_error(e).to_string()
}

/// The warning for a refused SCHED_FIFO priority; `rtprio_limit` is RLIMIT_RTPRIO (`None`:
/// unlimited).
pub fn fifo_warning(who: &str, priority: u32, errno: i32, rtprio_limit: Option<u64>) -> String {
    let limit = rtprio_limit.map_or("unlimited".to_string(), |l| l.to_string());
    if std::io::Error::from_raw_os_error(errno).kind() == std::io::ErrorKind::PermissionDenied {
        format!(
            "{who}: SCHED_FIFO priority {priority} needs CAP_SYS_NICE or root (RLIMIT_RTPRIO is {limit}); running with the normal scheduler"
        )
    } else {
        format!(
            "{who}: SCHED_FIFO priority {priority} refused: {}; running with the normal scheduler",
            errno_text(errno)
        )
    }
}

/// The warning for a refused CPU affinity; `allowed` are the CPUs the process may use.
pub fn affinity_warning(who: &str, cpus: &[usize], errno: i32, allowed: &[usize]) -> String {
    format!(
        "{who}: cannot pin to CPU {} ({}; this process may use CPU {}); running unpinned",
        cpu_list(cpus),
        errno_text(errno),
        cpu_list(allowed)
    )
}

/// The warning for a refused `mlockall`; `memlock_limit` is RLIMIT_MEMLOCK in bytes.
pub fn mlock_warning(who: &str, errno: i32, memlock_limit: Option<u64>) -> String {
    let limit = memlock_limit.map_or("unlimited".to_string(), |l| format!("{} KiB", l / 1024));
    format!(
        "{who}: mlockall refused ({}): it needs CAP_IPC_LOCK or an RLIMIT_MEMLOCK above the process size (RLIMIT_MEMLOCK is {limit}); running with pageable memory",
        errno_text(errno)
    )
}

/// `[0, 1, 2, 5]` → `"0-2,5"`.
pub fn cpu_list(cpus: &[usize]) -> String {
    let mut v = cpus.to_vec();
    v.sort_unstable();
    v.dedup();
    let mut parts = Vec::new();
    let mut i = 0;
    while i < v.len() {
        let mut j = i;
        while j + 1 < v.len() && v[j + 1] == v[j] + 1 {
            j += 1;
        }
        parts.push(if i == j {
            v[i].to_string()
        } else {
            format!("{}-{}", v[i], v[j])
        });
        i = j + 1;
    }
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(",")
    }
}

/// What one `Waiter::wait` (polyknee-runtime) will do, from the strategy, the times and the timeout (pure).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WaitPlan {
    /// Sleep until this time first, ns (`None`: poll or block at once).
    pub sleep_until_ns: Option<u64>,
    /// Poll until this time, ns (`None`: no polling).
    pub poll_until_ns: Option<u64>,
    /// Block on the event until this time at the latest, ns.
    pub block_until_ns: u64,
}

impl WaitPlan {
    /// The plan at `now_ns` for input expected at `expected_ns` (`None`: unknown, so block).
    pub fn new(
        strategy: WaitStrategy,
        expected_ns: Option<u64>,
        now_ns: u64,
        timeout: Duration,
    ) -> Self {
        let end = now_ns.saturating_add(timeout.as_nanos().min(u64::MAX.into()) as u64);
        match (strategy, expected_ns) {
            (WaitStrategy::SleepThenPoll { lead_ns, poll_ns }, Some(exp)) => {
                let wake = exp.saturating_sub(lead_ns).min(end);
                let poll_end = exp.saturating_add(poll_ns).min(end).max(wake);
                Self {
                    sleep_until_ns: (wake > now_ns).then_some(wake),
                    poll_until_ns: Some(poll_end),
                    block_until_ns: end,
                }
            }
            _ => Self {
                sleep_until_ns: None,
                poll_until_ns: None,
                block_until_ns: end,
            },
        }
    }
}

/// Counters of a `Waiter` (polyknee-runtime).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct WaitStats {
    /// Calls of `Waiter::wait` (polyknee-runtime).
    pub waits: u64,
    /// The input was there before any sleep.
    pub ready_at_once: u64,
    /// The input was seen while polling.
    pub ready_in_poll: u64,
    /// Polling found nothing (or there was no polling): blocked on the event.
    pub blocked: u64,
    /// Woke from the sleep after the expected time (the lead was too short for the timer).
    pub woke_late: u64,
    /// Time spent polling, ns.
    pub poll_ns: u64,
}

/// The start of tick `tick` of a run that started at `start_ns` with period `period_ns` (when
/// the encoder publishes it): what a loop passes to `Waiter::wait` (polyknee-runtime) as `expected_ns`.
pub fn tick_due_ns(start_ns: u64, period_ns: u64, tick: u64) -> u64 {
    start_ns.saturating_add(tick.saturating_mul(period_ns))
}

#[cfg(test)]
mod tests {
    use super::*;

    const POLL: WaitStrategy = WaitStrategy::SleepThenPoll {
        lead_ns: 50_000,
        poll_ns: 100_000,
    };

    #[test]
    fn defaults_validate_and_block() {
        let c = RtConfig::default();
        assert_eq!(c.validate("rt.encoder"), Ok(()));
        assert_eq!(c.strategy(), WaitStrategy::Block);
        assert_eq!(RtProfile::default().validate("rt"), Ok(()));
    }

    #[test]
    fn out_of_range_values_name_the_key() {
        let c = RtConfig {
            fifo_priority: 120,
            ..RtConfig::default()
        };
        let e = c.validate("rt.controller").unwrap_err();
        assert_eq!(e.key, "rt.controller.fifo_priority");
        assert_eq!(e.allowed, "0..=99");
        let c = RtConfig {
            cpus: vec![0, 5000],
            ..RtConfig::default()
        };
        assert_eq!(c.validate("rt.motor").unwrap_err().key, "rt.motor.cpus");
        let c = RtConfig {
            poll_us: 1_000_000,
            ..RtConfig::default()
        };
        let e = c.validate("rt.motor").unwrap_err();
        assert_eq!(
            e.to_string(),
            "`rt.motor.poll_us`: 1000000 µs is outside 0..=100000 µs; pick a value in that range"
        );
        let mut p = RtProfile::default();
        p.plant_sim.lead_us = 200_000;
        assert_eq!(p.validate("rt").unwrap_err().key, "rt.plant_sim.lead_us");
    }

    #[test]
    fn toml_keys_and_unknown_keys() {
        let c: RtConfig = toml::from_str(
            "cpus = [1]\nfifo_priority = 80\nwait = \"sleep-then-poll\"\nlead_us = 30\npoll_us = 60",
        )
        .unwrap();
        assert_eq!(c.cpus, vec![1]);
        assert_eq!(
            c.strategy(),
            WaitStrategy::SleepThenPoll {
                lead_ns: 30_000,
                poll_ns: 60_000
            }
        );
        assert!(!c.mlockall, "unset keys take the defaults");
        assert!(toml::from_str::<RtConfig>("cpu = 1").is_err());
        assert!(toml::from_str::<RtConfig>("wait = \"spin\"").is_err());
    }

    #[test]
    fn warning_texts_name_the_option_the_limit_and_the_outcome() {
        assert_eq!(
            fifo_warning("encoder", 80, libc::EPERM, Some(0)),
            "encoder: SCHED_FIFO priority 80 needs CAP_SYS_NICE or root (RLIMIT_RTPRIO is 0); running with the normal scheduler"
        );
        assert!(fifo_warning("motor", 80, libc::EINVAL, None).contains("refused"));
        let w = affinity_warning("controller", &[3], libc::EINVAL, &[0, 1]);
        assert!(w.starts_with("controller: cannot pin to CPU 3 ("), "{w}");
        assert!(
            w.ends_with("this process may use CPU 0-1); running unpinned"),
            "{w}"
        );
        let w = mlock_warning("motor", libc::ENOMEM, Some(8 << 20));
        assert!(w.contains("RLIMIT_MEMLOCK is 8192 KiB"), "{w}");
        assert!(w.ends_with("running with pageable memory"));
        assert_eq!(cpu_list(&[5, 0, 1, 2, 2]), "0-2,5");
        assert_eq!(cpu_list(&[]), "none");
    }

    #[test]
    fn plan_sleeps_to_the_lead_then_polls_past_the_expected_time() {
        let s = Duration::from_secs(1);
        let p = WaitPlan::new(POLL, Some(1_000_000), 0, s);
        assert_eq!(p.sleep_until_ns, Some(950_000));
        assert_eq!(p.poll_until_ns, Some(1_100_000));
        assert_eq!(p.block_until_ns, 1_000_000_000);
        // already inside the lead: poll at once
        let p = WaitPlan::new(POLL, Some(1_000_000), 990_000, s);
        assert_eq!((p.sleep_until_ns, p.poll_until_ns), (None, Some(1_100_000)));
        // the timeout bounds everything
        let p = WaitPlan::new(POLL, Some(1_000_000), 0, Duration::from_micros(500));
        assert_eq!(p.sleep_until_ns, Some(500_000));
        assert_eq!(p.poll_until_ns, Some(500_000));
        // unknown time, or Block: block for the timeout
        for p in [
            WaitPlan::new(POLL, None, 7, s),
            WaitPlan::new(WaitStrategy::Block, Some(1), 7, s),
        ] {
            assert_eq!(p.sleep_until_ns, None);
            assert_eq!(p.poll_until_ns, None);
            assert_eq!(p.block_until_ns, 1_000_000_007);
        }
        assert_eq!(tick_due_ns(100, 10, 3), 130);
    }
}
