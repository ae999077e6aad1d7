//! The state behind `polyknee top`: plain values in, a [`Snapshot`] per interval out. No I/O,
//! no clock: every time is an argument (ns of CLOCK_MONOTONIC).

use std::collections::BTreeMap;

use polyknee_common::msg::{
    ControllerStatus, Health, MotorState, RunControl, controller_flags, motor_sensing,
};
use polyknee_common::stats::percentile;
use polyknee_common::timing::{InputHealth, TOPIC_NAMES, topic_index};

use super::names;

/// A service whose last heartbeat is older than this is shown as `DEAD?`, ms.
pub const DEAD_AFTER_MS: f64 = 500.0;

/// Receive latencies kept per topic and interval (more samples in one interval are counted in
/// the rate but left out of the percentiles).
const MAX_LATENCIES: usize = 100_000;

/// The data topics shown, in [`TOPIC_NAMES`] order (index 0 there is the unused slot).
fn data_topics() -> impl Iterator<Item = (usize, &'static str)> {
    TOPIC_NAMES.iter().copied().enumerate().skip(1)
}

#[derive(Debug, Clone, Default)]
struct TopicStats {
    /// Samples since the model started (history samples from before it are not counted).
    samples: u64,
    /// Samples of the current interval.
    interval_samples: u64,
    /// Receive − publish latencies of the current interval, ns.
    latencies_ns: Vec<u64>,
    /// Publish stamp of the newest sample, ns.
    newest_stamp_ns: Option<u64>,
}

#[derive(Debug, Clone)]
struct ServiceStats {
    last: Health,
    /// When the last heartbeat was sent (its stamp; the receive time if unstamped), ns.
    last_beat_ns: u64,
    restarts: u32,
}

/// The graph's run state from the newest [`RunControl`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GraphState {
    /// A `run_command` code (wait, start, stop).
    pub command: u32,
    /// Lockstep (true) or real time.
    pub lockstep: bool,
    /// The supervisor has armed the graph (the motor holds while false).
    pub armed: bool,
}

/// One row of the topic table.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicRow {
    /// Topic name (`polyknee/encoder`, ...).
    pub topic: &'static str,
    /// Samples per second over the last interval, Hz.
    pub rate_hz: f64,
    /// Samples received since the observer attached.
    pub samples: u64,
    /// Now − publish stamp of the newest sample, ms; `None` before any sample.
    pub age_ms: Option<f64>,
    /// Median receive − publish latency over the last interval (the observer's own), µs.
    pub latency_p50_us: Option<f64>,
    /// 99th percentile of the same, µs.
    pub latency_p99_us: Option<f64>,
    /// Services that report reading this topic in their heartbeats.
    pub readers: usize,
    /// Deadline misses the readers report, summed; `None` without readers.
    pub reader_misses: Option<u64>,
    /// Smallest deadline slack any reader reports, µs; `None` before two samples.
    pub reader_slack_min_us: Option<i32>,
}

/// One row of the service table.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceRow {
    /// Service id (a `ServiceId` as `u32`).
    pub id: u32,
    /// Service name (`encoder`, `#N` for an unknown id).
    pub name: String,
    /// Time since its last heartbeat, ms.
    pub liveness_ms: f64,
    /// No heartbeat for more than [`DEAD_AFTER_MS`].
    pub dead: bool,
    /// A `service_state` code.
    pub state: u32,
    /// Process id of the last heartbeat.
    pub pid: u32,
    /// Pid changes observed (restarts by the supervisor).
    pub restarts: u32,
    /// Input deadline misses the service reports.
    pub deadline_misses: u64,
    /// Faults the service reports.
    pub faults: u64,
    /// Samples the service published.
    pub published: u64,
}

/// What one frame of `polyknee top` shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Domain name.
    pub domain: String,
    /// A line about the observer's link to the domain (attached, waiting, ended).
    pub note: String,
    /// Length of the interval the rates and latencies cover, ms.
    pub interval_ms: f64,
    /// The newest run control; `None` before any.
    pub graph: Option<GraphState>,
    /// The motor's newest `drive_state` code; `None` before any motor state.
    pub drive_state: Option<u32>,
    /// What the drive and the estimator measure now; `None` before any motor state.
    pub sensing: Option<Sensing>,
    /// One row per data topic, always all of them.
    pub topics: Vec<TopicRow>,
    /// One row per service seen, in start order.
    pub services: Vec<ServiceRow>,
}

/// The drive's newest measurements and the fused estimate (issue 23).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sensing {
    /// Motor speed actual, rpm.
    pub speed_rpm: f64,
    /// Motor position actual, increments (`None`: the drive does not report it, TPDO2).
    pub position_inc: Option<i32>,
    /// Motor torque actual, mN·m (`None`: not reported).
    pub torque_mnm: Option<f64>,
    /// The controller's fused rod length and its σ, mm (`None`: encoder feedback, or no
    /// status yet).
    pub fused_rod_mm: Option<(f64, f64)>,
    /// The estimator reported lost lock (`controller_flags::FUSION_LOST`).
    pub fusion_lost: bool,
}

/// Rates, latencies and liveness of one graph, fed with what the observer receives.
#[derive(Debug, Clone)]
pub struct TopModel {
    domain: String,
    note: String,
    since_ns: u64,
    interval_start_ns: u64,
    topics: Vec<TopicStats>,
    services: BTreeMap<u32, ServiceStats>,
    graph: Option<GraphState>,
    drive_state: Option<u32>,
    sensing: Option<Sensing>,
}

impl TopModel {
    /// An empty model of `domain`, started at `now_ns`: samples published before it (history
    /// given to a late subscriber) only set the newest stamp.
    pub fn new(domain: &str, now_ns: u64) -> Self {
        Self {
            domain: domain.to_string(),
            note: String::new(),
            since_ns: now_ns,
            interval_start_ns: now_ns,
            topics: vec![TopicStats::default(); TOPIC_NAMES.len()],
            services: BTreeMap::new(),
            graph: None,
            drive_state: None,
            sensing: None,
        }
    }

    /// Sets the line about the observer's link (shown in the header).
    pub fn set_note(&mut self, note: impl Into<String>) {
        self.note = note.into();
    }

    /// A sample of `topic` (a name from [`TOPIC_NAMES`]; others are ignored) published at
    /// `stamp_ns` was received at `now_ns`.
    pub fn on_sample(&mut self, topic: &str, stamp_ns: u64, now_ns: u64) {
        let i = topic_index(topic) as usize;
        let Some(t) = self.topics.get_mut(i).filter(|_| i != 0) else {
            return;
        };
        t.newest_stamp_ns = Some(t.newest_stamp_ns.map_or(stamp_ns, |s| s.max(stamp_ns)));
        if stamp_ns < self.since_ns {
            return;
        }
        t.samples += 1;
        t.interval_samples += 1;
        if t.latencies_ns.len() < MAX_LATENCIES {
            t.latencies_ns.push(now_ns.saturating_sub(stamp_ns));
        }
    }

    /// A heartbeat received at `now_ns`. A new pid for a known service counts one restart.
    pub fn on_health(&mut self, h: &Health, now_ns: u64) {
        let beat = if h.header.stamp_ns == 0 {
            now_ns
        } else {
            h.header.stamp_ns
        };
        match self.services.get_mut(&h.service) {
            Some(s) => {
                if s.last.pid != h.pid {
                    s.restarts += 1;
                }
                s.last = *h;
                s.last_beat_ns = s.last_beat_ns.max(beat);
            }
            None => {
                self.services.insert(
                    h.service,
                    ServiceStats {
                        last: *h,
                        last_beat_ns: beat,
                        restarts: 0,
                    },
                );
            }
        }
    }

    /// The newest run control.
    pub fn on_run(&mut self, rc: &RunControl) {
        self.graph = Some(GraphState {
            command: rc.command,
            lockstep: rc.lockstep != 0,
            armed: rc.armed != 0,
        });
    }

    /// The graph's state from the newest run control; `None` before any.
    pub fn graph(&self) -> Option<GraphState> {
        self.graph
    }

    /// The newest motor state: its drive state and measurements.
    pub fn on_motor(&mut self, m: &MotorState) {
        self.drive_state = Some(m.drive_state);
        let s = self.sensing.get_or_insert_with(Sensing::default);
        s.speed_rpm = m.speed_rpm;
        s.position_inc = (m.sensing & motor_sensing::POSITION != 0).then_some(m.position_inc);
        s.torque_mnm = (m.sensing & motor_sensing::TORQUE != 0).then_some(m.torque_mnm);
    }

    /// The newest controller status: the fused estimate, where the controller fuses.
    pub fn on_status(&mut self, st: &ControllerStatus) {
        let s = self.sensing.get_or_insert_with(Sensing::default);
        s.fused_rod_mm = (st.fused_rod_mm.is_finite() && st.fused_sigma_mm.is_finite())
            .then_some((st.fused_rod_mm, st.fused_sigma_mm));
        s.fusion_lost = st.flags & controller_flags::FUSION_LOST != 0;
    }

    /// The figures at `now_ns`; closes the current interval (rates and latencies start over).
    pub fn snapshot(&mut self, now_ns: u64) -> Snapshot {
        let interval_ns = now_ns.saturating_sub(self.interval_start_ns);
        let topics = data_topics()
            .map(|(i, name)| self.topic_row(i, name, interval_ns, now_ns))
            .collect();
        let mut services: Vec<ServiceRow> = self
            .services
            .iter()
            .map(|(id, s)| {
                let liveness_ms = now_ns.saturating_sub(s.last_beat_ns) as f64 / 1e6;
                ServiceRow {
                    id: *id,
                    name: names::service_name(*id),
                    liveness_ms,
                    dead: liveness_ms > DEAD_AFTER_MS,
                    state: s.last.state,
                    pid: s.last.pid,
                    restarts: s.restarts,
                    deadline_misses: s.last.deadline_misses,
                    faults: s.last.faults,
                    published: s.last.published,
                }
            })
            .collect();
        services.sort_by_key(|r| (names::service_order(r.id), r.id));
        for t in &mut self.topics {
            t.interval_samples = 0;
            t.latencies_ns.clear();
        }
        self.interval_start_ns = now_ns;
        Snapshot {
            domain: self.domain.clone(),
            note: self.note.clone(),
            interval_ms: interval_ns as f64 / 1e6,
            graph: self.graph,
            drive_state: self.drive_state,
            sensing: self.sensing,
            topics,
            services,
        }
    }

    fn topic_row(
        &mut self,
        i: usize,
        name: &'static str,
        interval_ns: u64,
        now_ns: u64,
    ) -> TopicRow {
        let reports: Vec<InputHealth> = self
            .services
            .values()
            .flat_map(|s| s.last.inputs)
            .filter(|h| h.topic as usize == i)
            .collect();
        let t = &mut self.topics[i];
        t.latencies_ns.sort_unstable();
        let rate_hz = if interval_ns == 0 {
            0.0
        } else {
            t.interval_samples as f64 * 1e9 / interval_ns as f64
        };
        TopicRow {
            topic: name,
            rate_hz,
            samples: t.samples,
            age_ms: t
                .newest_stamp_ns
                .map(|s| now_ns.saturating_sub(s) as f64 / 1e6),
            latency_p50_us: percentile(&t.latencies_ns, 0.50).map(|ns| ns as f64 / 1e3),
            latency_p99_us: percentile(&t.latencies_ns, 0.99).map(|ns| ns as f64 / 1e3),
            readers: reports.len(),
            reader_misses: (!reports.is_empty())
                .then(|| reports.iter().map(|h| u64::from(h.misses)).sum()),
            reader_slack_min_us: reports
                .iter()
                .map(|h| h.slack_min_us)
                .filter(|s| *s != i32::MAX)
                .min(),
        }
    }
}

#[cfg(test)]
mod tests;
