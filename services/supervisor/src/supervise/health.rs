//! Whether the graph is healthy: what `polyknee run` feeds the systemd watchdog on
//! (`WATCHDOG=1` only while [`super::SupervisorCore::healthy`] holds).
//!
//! Healthy means, at `now`:
//! - the run is in its running phase (START sent, no stop begun);
//! - every service of the graph is alive (its process runs; none is waiting for a restart) and
//!   up (its last heartbeat says READY, RUNNING or DONE);
//! - every service was heard from within [`super::Timing::heartbeat_timeout_ns`] (heartbeats
//!   come every 100 ms: a hung or stopped process goes silent);
//! - in real time, every input of every RUNNING service is within its deadline: judged from two
//!   of the service's heartbeats at least [`JUDGE_MIN_NS`] apart (by their publish stamps), the
//!   input took a sample in between, and the deadlines it missed in between cover less than half
//!   of that interval (misses × deadline < interval / 2). A late wake-up (one or two misses) is
//!   no fault; an input silent for most of 100 ms is. The verdict stands until the next
//!   judgement. In lockstep no deadline is supervised, and inputs are not judged.
//!
//! No I/O: times are passed in (ns of CLOCK_MONOTONIC).

use std::collections::BTreeMap;

use polyknee_common::msg::{Health, ServiceId, service_state};
use polyknee_common::timing::{InputHealth, TOPIC_NAMES};

/// Two heartbeats of a service are compared only when their stamps are at least this far
/// apart, ns (a pair closer than that may legitimately hold no new sample).
pub const JUDGE_MIN_NS: u64 = 50_000_000;

/// Why the graph is not healthy.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Unhealthy {
    /// The run is not in its running phase.
    #[error("the graph is not running ({0})")]
    NotRunning(&'static str),
    /// A service's process is not running (dead, waiting for its restart).
    #[error("{} is down", .0.name())]
    Down(ServiceId),
    /// A service's process runs but has not reported READY (yet).
    #[error("{} is not up", .0.name())]
    NotUp(ServiceId),
    /// No heartbeat of a service for longer than the heartbeat timeout.
    #[error("{}: no heartbeat for {silent_ms} ms", id.name())]
    Silent {
        /// Which service.
        id: ServiceId,
        /// Since its last heartbeat, ms.
        silent_ms: u64,
    },
    /// An input of a service is not within its deadline.
    #[error("{}: input {fault}", id.name())]
    Input {
        /// The reader.
        id: ServiceId,
        /// What is wrong with which input.
        fault: InputFault,
    },
}

/// An input that is not within its deadline, over the interval between two heartbeats.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InputFault {
    /// No sample taken in the interval.
    #[error("`{topic}` took no sample in {interval_ms} ms")]
    NoSample {
        /// The topic.
        topic: &'static str,
        /// The interval, ms.
        interval_ms: u64,
    },
    /// Its missed deadlines cover half the interval or more.
    #[error("`{topic}` missed {misses} deadlines of {deadline_us} µs in {interval_ms} ms")]
    Late {
        /// The topic.
        topic: &'static str,
        /// Deadlines missed in the interval.
        misses: u64,
        /// Its deadline, µs.
        deadline_us: u32,
        /// The interval, ms.
        interval_ms: u64,
    },
}

/// What the watchdog decision knows of one service's heartbeats.
#[derive(Debug, Clone)]
struct Beats {
    /// When its last heartbeat was received, ns.
    heard_ns: u64,
    /// The heartbeat the next judgement compares with (RUNNING, the current instance's).
    base: Option<Health>,
    /// The last judgement of its inputs.
    verdict: Result<(), InputFault>,
}

/// The heartbeats of every service as far as health goes.
#[derive(Debug, Clone, Default)]
pub struct HealthBook {
    beats: BTreeMap<u32, Beats>,
}

impl HealthBook {
    /// A heartbeat `h` of the current instance of its service arrived at `now_ns`;
    /// `judge_inputs`: deadlines are supervised (real time).
    pub fn seen(&mut self, now_ns: u64, h: &Health, judge_inputs: bool) {
        let b = self.beats.entry(h.service).or_insert(Beats {
            heard_ns: now_ns,
            base: None,
            verdict: Ok(()),
        });
        b.heard_ns = now_ns;
        let running = h.state == service_state::RUNNING;
        let same = |base: &Health| base.pid == h.pid && base.state == service_state::RUNNING;
        match &b.base {
            _ if !running || !judge_inputs => {
                b.base = None;
                b.verdict = Ok(());
            }
            Some(base) if same(base) => {
                let interval = h.header.stamp_ns.saturating_sub(base.header.stamp_ns);
                if interval >= JUDGE_MIN_NS {
                    b.verdict = judge(base, h, interval);
                    b.base = Some(*h);
                }
            }
            _ => {
                b.base = Some(*h);
                b.verdict = Ok(());
            }
        }
    }

    /// `id`'s process died: nothing of it counts any more.
    pub fn forget(&mut self, id: ServiceId) {
        self.beats.remove(&(id as u32));
    }

    /// `id` was heard from within `timeout_ns` of `now_ns` and its inputs were within their
    /// deadlines when last judged.
    pub fn check(&self, id: ServiceId, now_ns: u64, timeout_ns: u64) -> Result<(), Unhealthy> {
        let Some(b) = self.beats.get(&(id as u32)) else {
            return Err(Unhealthy::NotUp(id));
        };
        let silent = now_ns.saturating_sub(b.heard_ns);
        if silent > timeout_ns {
            return Err(Unhealthy::Silent {
                id,
                silent_ms: silent / 1_000_000,
            });
        }
        b.verdict
            .clone()
            .map_err(|fault| Unhealthy::Input { id, fault })
    }
}

/// Every input of `last` against the same input in `base`, `interval_ns` earlier.
fn judge(base: &Health, last: &Health, interval_ns: u64) -> Result<(), InputFault> {
    for i in last.inputs.iter().filter(|i| i.topic != 0) {
        if let Some(b) = base.inputs.iter().find(|b| b.topic == i.topic) {
            judge_input(b, i, interval_ns)?;
        }
    }
    Ok(())
}

fn judge_input(base: &InputHealth, last: &InputHealth, interval_ns: u64) -> Result<(), InputFault> {
    let topic = TOPIC_NAMES.get(last.topic as usize).copied().unwrap_or("?");
    let interval_ms = interval_ns / 1_000_000;
    if last.samples <= base.samples {
        return Err(InputFault::NoSample { topic, interval_ms });
    }
    let misses = u64::from(last.misses.saturating_sub(base.misses));
    let missed_ns = misses.saturating_mul(u64::from(last.deadline_us) * 1000);
    if missed_ns.saturating_mul(2) >= interval_ns {
        return Err(InputFault::Late {
            topic,
            misses,
            deadline_us: last.deadline_us,
            interval_ms,
        });
    }
    Ok(())
}
