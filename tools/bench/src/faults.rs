//! `polyknee bench faults`: each fault (kill -9 of a service, SIGSTOP of the controller) repeated
//! in real time on the graph the caller runs; fault → hold, restart and recovery from the
//! motor's own samples.

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use polyknee_common::msg::{ServiceId, drive_state, service_state};
use polyknee_common::profile::Profile;
use polyknee_common::stats::percentile_f64;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::signals::{self, Signal};
use serde::Serialize;

use crate::BenchError;
pub use crate::frame::GraphRunner;
use crate::frame::{RunError, Stamps, Taps, observed_run, output_deadline, run_domain};

/// One fault of [`faults`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// kill -9 of a service.
    Kill(ServiceId),
    /// SIGSTOP of a service for 200 ms, then SIGCONT.
    Stop200ms(ServiceId),
}

impl Fault {
    fn name(self) -> String {
        match self {
            Fault::Kill(id) => format!("kill -9 {}", id.name()),
            Fault::Stop200ms(id) => format!("SIGSTOP {} 200 ms", id.name()),
        }
    }
    fn service(self) -> ServiceId {
        match self {
            Fault::Kill(id) | Fault::Stop200ms(id) => id,
        }
    }
}

/// Figures of one fault over several runs.
#[derive(Debug, Clone, Serialize)]
pub struct FaultFigures {
    /// The fault.
    pub fault: String,
    /// Runs.
    pub runs: usize,
    /// Fault → the motor commanded to hold (first motor state HOLDING; for a killed motor
    /// service: the simulated drive's watchdog starting its stop, or the restarted service's
    /// first hold), ms: p50.
    pub to_hold_p50_ms: f64,
    /// Maximum of the same, ms.
    pub to_hold_max_ms: f64,
    /// The faulted service's last sample (its output topic) → the hold, ms: p50. The bound the
    /// safety chain promises is 2 deadlines of that topic.
    pub last_good_to_hold_p50_ms: f64,
    /// Maximum of the same, ms.
    pub last_good_to_hold_max_ms: f64,
    /// Deadline of the faulted service's output topic, ms.
    pub deadline_ms: f64,
    /// Fault → the restarted service READY, ms (kill only): p50 and max.
    pub restart_p50_ms: f64,
    /// Maximum of the same, ms.
    pub restart_max_ms: f64,
    /// Fault → the motor following a non-zero command again, ms: p50 and max.
    pub recovery_p50_ms: f64,
    /// Maximum of the same, ms.
    pub recovery_max_ms: f64,
    /// Files of the runs' domains left behind, in total.
    pub stale_files: usize,
}

/// What the observer of one run saw, ms after the fault.
#[derive(Debug, Clone, Copy)]
struct Seen {
    /// Fault → hold.
    hold_ms: f64,
    /// The faulted service's last sample before the fault → hold (NaN: none seen).
    from_good_ms: f64,
    /// Fault → the restarted service READY.
    ready_ms: Option<f64>,
    /// Fault → the motor running again.
    back_ms: Option<f64>,
}

/// The faults of the bench, in the order of its table.
const FAULTS: [Fault; 6] = [
    Fault::Kill(ServiceId::Encoder),
    Fault::Kill(ServiceId::Planner),
    Fault::Kill(ServiceId::Controller),
    Fault::Kill(ServiceId::Motor),
    Fault::Kill(ServiceId::PlantSim),
    Fault::Stop200ms(ServiceId::Controller),
];

/// Repeats each fault `runs` times on `base` in real time (3 s runs, the fault at 1.5 s), each
/// run a graph of `run_graph` in a domain of its own, and measures, from the motor's own
/// samples, fault → hold, restart and recovery.
pub fn faults(
    base: &Profile,
    runs: usize,
    run_graph: GraphRunner,
) -> Result<Vec<FaultFigures>, BenchError> {
    let mut out = Vec::new();
    for (k, fault) in FAULTS.into_iter().enumerate() {
        let mut seen = Vec::new();
        let mut stale = 0;
        for i in 0..runs {
            let domain = run_domain("bf", k, i);
            let (s, files) =
                run_once(base, fault, &domain, run_graph).map_err(|source| BenchError::Run {
                    what: format!("{} run {i}", fault.name()),
                    source,
                })?;
            seen.extend(s);
            stale += files;
        }
        out.push(figures(base, fault, &seen, stale));
    }
    Ok(out)
}

/// One run of `fault` in `domain`: the graph in this thread, the observer (which injects the
/// fault) in another; what the observer saw and the files the domain kept afterwards.
fn run_once(
    base: &Profile,
    fault: Fault,
    domain: &str,
    run_graph: GraphRunner,
) -> Result<(Option<Seen>, usize), RunError> {
    let mut profile = base.clone();
    profile.run.duration_s = 3.0;
    observed_run(profile, domain, run_graph, move |d, w, e| {
        observe(fault, d, w, e)
    })
}

/// The figures of `fault` over the runs in `seen`.
fn figures(base: &Profile, fault: Fault, seen: &[Seen], stale: usize) -> FaultFigures {
    let mut hold: Vec<f64> = seen.iter().map(|s| s.hold_ms).collect();
    let mut from_good: Vec<f64> = seen
        .iter()
        .map(|s| s.from_good_ms)
        .filter(|g| g.is_finite())
        .collect();
    let mut restart: Vec<f64> = seen.iter().filter_map(|s| s.ready_ms).collect();
    let mut recovery: Vec<f64> = seen.iter().filter_map(|s| s.back_ms).collect();
    FaultFigures {
        fault: fault.name(),
        runs: hold.len(),
        to_hold_p50_ms: percentile_f64(&mut hold, 0.5),
        to_hold_max_ms: percentile_f64(&mut hold, 1.0),
        last_good_to_hold_p50_ms: percentile_f64(&mut from_good, 0.5),
        last_good_to_hold_max_ms: percentile_f64(&mut from_good, 1.0),
        deadline_ms: output_deadline(base, fault.service()).as_secs_f64() * 1e3,
        restart_p50_ms: percentile_f64(&mut restart, 0.5),
        restart_max_ms: percentile_f64(&mut restart, 1.0),
        recovery_p50_ms: percentile_f64(&mut recovery, 0.5),
        recovery_max_ms: percentile_f64(&mut recovery, 1.0),
        stale_files: stale,
    }
}

/// Injects `fault` into process `pid` (kill -9, or SIGSTOP for 200 ms then SIGCONT).
fn inject(fault: Fault, pid: u32) {
    // a process that is already gone leaves nothing to measure; the observer sees no hold
    match fault {
        Fault::Kill(_) => {
            let _ = signals::send(pid, Signal::Kill);
        }
        Fault::Stop200ms(_) => {
            let _ = signals::send(pid, Signal::Stop);
            std::thread::sleep(Duration::from_millis(200));
            let _ = signals::send(pid, Signal::Cont);
        }
    }
}

/// The observer of one run: waits for the graph, lets it run 1.5 s, injects `fault` and
/// watches motor state, plant state and health for 1.3 s. `None` when it saw no hold.
fn observe(fault: Fault, domain: &str, work: &Path, ended: &AtomicBool) -> Option<Seen> {
    let (taps, pid) = Taps::attach(
        domain,
        work,
        ended,
        fault.service(),
        "polyknee-bench-observer",
    )?;
    let mut output = taps.output_stamps(fault.service())?;
    std::thread::sleep(Duration::from_millis(1500));
    let last_good_ns = output(u64::MAX);
    let _ = taps.motor.drain(|_| {});
    let _ = taps.health.drain(|_| {});
    let mut last_rpm = None;
    let _ = taps.plant.drain(|p| last_rpm = Some(p.motor_rpm.abs()));
    let mut after = AfterFault::new(fault, now_ns(), last_good_ns, last_rpm);
    inject(fault, pid);
    let end = Instant::now() + Duration::from_millis(1300);
    while Instant::now() < end {
        watch_once(&taps, &mut output, &mut after);
        std::thread::sleep(Duration::from_millis(1));
    }
    after.seen()
}

/// One look of the observer after the fault: the faulted service's output, then motor state,
/// plant state (a killed motor service only) and health, each drained into `after`.
fn watch_once(taps: &Taps, output: &mut Stamps, after: &mut AfterFault) {
    // the faulted service's last sample before the fault (a restarted or resumed instance
    // publishes after it)
    after.on_output(output(after.fault_ns));
    let _ = taps
        .motor
        .drain(|m| after.on_motor(m.header.stamp_ns, m.drive_state));
    if after.watches_drive_stop() {
        let _ = taps
            .plant
            .drain(|p| after.on_plant(p.header.stamp_ns, p.motor_rpm.abs()));
    }
    let _ = taps
        .health
        .drain(|h| after.on_health(h.service, h.state, h.header.stamp_ns));
}

/// What the observer of one run has seen of `fault` since it was injected; fed the samples it
/// drains, it decides nothing else.
#[derive(Debug, Clone, PartialEq)]
struct AfterFault {
    /// The fault.
    fault: Fault,
    /// When it was injected, CLOCK_MONOTONIC ns.
    fault_ns: u64,
    /// The faulted service's last sample before the fault, ns.
    last_good_ns: Option<u64>,
    /// |motor speed| of the last plant sample, rpm.
    last_rpm: Option<f64>,
    /// Fault → the motor held, ms.
    hold_ms: Option<f64>,
    /// Fault → the restarted service READY, ms.
    ready_ms: Option<f64>,
    /// Fault → the motor running again after the hold, ms.
    back_ms: Option<f64>,
}

impl AfterFault {
    /// `fault` injected at `fault_ns` (ns), the faulted service's newest sample and the plant's
    /// |motor speed| (rpm) before it.
    fn new(fault: Fault, fault_ns: u64, last_good_ns: Option<u64>, last_rpm: Option<f64>) -> Self {
        AfterFault {
            fault,
            fault_ns,
            last_good_ns,
            last_rpm,
            hold_ms: None,
            ready_ms: None,
            back_ms: None,
        }
    }

    /// ms from the fault to `stamp_ns` (0 before it).
    fn ms_after(&self, stamp_ns: u64) -> f64 {
        stamp_ns.saturating_sub(self.fault_ns) as f64 / 1e6
    }

    /// The newest sample of the faulted service not after the fault, ns (`None`: nothing new).
    fn on_output(&mut self, newest_ns: Option<u64>) {
        if let Some(t) = newest_ns {
            self.last_good_ns = Some(t);
        }
    }

    /// A motor state (`drive_state` at `stamp_ns`): the first HOLDING after the fault is the
    /// hold, the first RUNNING after the hold the recovery.
    fn on_motor(&mut self, stamp_ns: u64, state: u32) {
        if stamp_ns <= self.fault_ns {
            return;
        }
        if self.hold_ms.is_none() && state == drive_state::HOLDING {
            self.hold_ms = Some(self.ms_after(stamp_ns));
        }
        if self.hold_ms.is_some() && self.back_ms.is_none() && state == drive_state::RUNNING {
            self.back_ms = Some(self.ms_after(stamp_ns));
        }
    }

    /// True when the plant is watched: a killed motor service publishes no hold, the drive's
    /// watchdog stops the motor by itself.
    fn watches_drive_stop(&self) -> bool {
        matches!(self.fault, Fault::Kill(ServiceId::Motor))
    }

    /// A plant sample (|motor speed| `rpm` at `stamp_ns`): the drive slowing down by itself
    /// after the fault (more than 1 rpm below the sample before) is the watchdog's stop.
    fn on_plant(&mut self, stamp_ns: u64, rpm: f64) {
        if self.hold_ms.is_none()
            && stamp_ns > self.fault_ns
            && self.last_rpm.is_some_and(|l| rpm < l - 1.0)
        {
            self.hold_ms = Some(self.ms_after(stamp_ns));
        }
        self.last_rpm = Some(rpm);
    }

    /// A health sample: the faulted service READY after the fault is its restart.
    fn on_health(&mut self, service: u32, state: u32, stamp_ns: u64) {
        if service == self.fault.service() as u32
            && state == service_state::READY
            && stamp_ns > self.fault_ns
            && self.ready_ms.is_none()
        {
            self.ready_ms = Some(self.ms_after(stamp_ns));
        }
    }

    /// What was seen; `None` without a hold.
    fn seen(&self) -> Option<Seen> {
        let h = self.hold_ms?;
        // the hold's own time, from the fault time and the hold offset
        let hold_ns = self.fault_ns + (h * 1e6) as u64;
        let from_good_ms = self
            .last_good_ns
            .map_or(f64::NAN, |g| hold_ns.saturating_sub(g) as f64 / 1e6);
        Some(Seen {
            hold_ms: h,
            from_good_ms,
            ready_ms: self.ready_ms,
            back_ms: self.back_ms,
        })
    }
}

/// The Markdown table `polyknee bench faults` prints: one line per fault, "p50 / max" per
/// figure, "—" where nothing was measured (no restart after SIGSTOP).
pub fn faults_table(figs: &[FaultFigures]) -> String {
    let mut s = String::from(
        "| fault | runs | fault → hold p50 / max (ms) | last good sample → hold p50 / max (ms) | deadline (ms) | restart p50 / max (ms) | recovery p50 / max (ms) | stale files |\n|---|---|---|---|---|---|---|---|\n",
    );
    // "p50 / max" with `digits` decimals; "—" where nothing was measured (no restart)
    let pair = |p50: f64, max: f64, digits: usize| {
        if p50.is_finite() && max.is_finite() {
            format!("{p50:.digits$} / {max:.digits$}")
        } else {
            "—".to_string()
        }
    };
    for f in figs {
        s += &format!(
            "| {} | {} | {} | {} | {:.0} | {} | {} | {} |\n",
            f.fault,
            f.runs,
            pair(f.to_hold_p50_ms, f.to_hold_max_ms, 1),
            pair(f.last_good_to_hold_p50_ms, f.last_good_to_hold_max_ms, 1),
            f.deadline_ms,
            pair(f.restart_p50_ms, f.restart_max_ms, 0),
            pair(f.recovery_p50_ms, f.recovery_max_ms, 0),
            f.stale_files
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seen(hold_ms: f64, ready_ms: Option<f64>) -> Seen {
        Seen {
            hold_ms,
            from_good_ms: hold_ms + 1.0,
            ready_ms,
            back_ms: None,
        }
    }

    #[test]
    fn figures_are_nearest_rank_and_nan_where_nothing_was_measured() {
        let base = Profile::default();
        let runs: Vec<Seen> = (1..=20).map(|k| seen(f64::from(k), None)).collect();
        let f = figures(&base, Fault::Stop200ms(ServiceId::Controller), &runs, 0);
        assert_eq!(f.runs, 20);
        // nearest rank: the p50 of 1..=20 is the 10th sample
        assert_eq!((f.to_hold_p50_ms, f.to_hold_max_ms), (10.0, 20.0));
        assert_eq!(f.last_good_to_hold_p50_ms, 11.0);
        assert!(f.restart_p50_ms.is_nan() && f.recovery_max_ms.is_nan());
        let table = faults_table(&[f]);
        let line = table.lines().nth(2).unwrap_or_default();
        assert_eq!(
            line, "| SIGSTOP controller 200 ms | 20 | 10.0 / 20.0 | 11.0 / 21.0 | 6 | — | — | 0 |",
            "{table}"
        );
    }

    #[test]
    fn after_a_fault_the_first_hold_then_the_first_run_and_the_restart_count() {
        let mut a = AfterFault::new(
            Fault::Kill(ServiceId::Controller),
            1_000_000_000,
            Some(990_000_000),
            None,
        );
        assert!(!a.watches_drive_stop());
        // before the fault nothing counts; RUNNING before a hold is no recovery
        a.on_motor(999_000_000, drive_state::HOLDING);
        a.on_motor(1_001_000_000, drive_state::RUNNING);
        assert_eq!((a.hold_ms, a.back_ms), (None, None));
        a.on_output(None);
        a.on_output(Some(995_000_000));
        a.on_motor(1_005_000_000, drive_state::HOLDING);
        a.on_motor(1_006_000_000, drive_state::HOLDING);
        a.on_motor(1_150_000_000, drive_state::RUNNING);
        a.on_health(
            ServiceId::Encoder as u32,
            service_state::READY,
            1_100_000_000,
        );
        a.on_health(
            ServiceId::Controller as u32,
            service_state::READY,
            1_120_000_000,
        );
        let s = a.seen().expect("a hold");
        assert_eq!((s.hold_ms, s.from_good_ms), (5.0, 10.0));
        assert_eq!((s.ready_ms, s.back_ms), (Some(120.0), Some(150.0)));
    }

    #[test]
    fn a_killed_motor_service_is_held_by_the_drive_slowing_down() {
        let mut a = AfterFault::new(Fault::Kill(ServiceId::Motor), 1_000, None, Some(3000.0));
        assert!(a.watches_drive_stop());
        a.on_plant(2_000_000, 2999.5);
        assert_eq!(a.hold_ms, None);
        a.on_plant(3_000_000, 2990.0);
        assert_eq!(a.hold_ms, Some(2.999));
        let s = a.seen().expect("a hold");
        assert!(s.from_good_ms.is_nan());
        assert_eq!(
            AfterFault::new(Fault::Kill(ServiceId::Motor), 0, None, None)
                .seen()
                .map(|s| s.hold_ms),
            None
        );
    }

    #[test]
    fn a_failing_graph_names_the_fault_and_the_run() {
        let base = Profile::default();
        let refuse =
            |_: &Profile, _: &Path| -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
                Err("no graph today".into())
            };
        let e = faults(&base, 1, &refuse).err().map(|e| e.to_string());
        assert_eq!(e.as_deref(), Some("kill -9 encoder run 0: no graph today"));
    }
}
