//! `polyknee bench faults`: each fault (kill -9 of a service, SIGSTOP of the controller) repeated
//! in real time on the graph the caller runs; fault → hold, restart and recovery from the
//! motor's own samples.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use polyknee_common::profile::Profile;
use polyknee_common::stats::percentile_f64;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::signals::{self, Signal};
use serde::Serialize;

use crate::BenchError;

/// One fault of [`faults`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// kill -9 of a service.
    Kill(polyknee_common::msg::ServiceId),
    /// SIGSTOP of a service for 200 ms, then SIGCONT.
    Stop200ms(polyknee_common::msg::ServiceId),
}

impl Fault {
    fn name(self) -> String {
        match self {
            Fault::Kill(id) => format!("kill -9 {}", id.name()),
            Fault::Stop200ms(id) => format!("SIGSTOP {} 200 ms", id.name()),
        }
    }
    fn service(self) -> polyknee_common::msg::ServiceId {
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

/// Runs the graph of `profile` in real time with the services' pid files and logs in
/// `work_dir`, until `profile.run.duration_s` (the supervisor's `run::run`); its error is shown
/// as the reason of [`BenchError::Run`].
pub type GraphRunner<'a> =
    &'a dyn Fn(&Profile, &Path) -> Result<(), Box<dyn std::error::Error + Send + Sync>>;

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
const FAULTS: [Fault; 6] = {
    use polyknee_common::msg::ServiceId;
    [
        Fault::Kill(ServiceId::Encoder),
        Fault::Kill(ServiceId::Planner),
        Fault::Kill(ServiceId::Controller),
        Fault::Kill(ServiceId::Motor),
        Fault::Kill(ServiceId::PlantSim),
        Fault::Stop200ms(ServiceId::Controller),
    ]
};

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
            let domain = format!("bf{}_{k}_{i}", std::process::id());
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
) -> Result<(Option<Seen>, usize), Box<dyn std::error::Error + Send + Sync>> {
    let mut profile = base.clone();
    profile.run.duration_s = 3.0;
    observed_run(profile, domain, run_graph, move |d, w, e| {
        observe(fault, d, w, e)
    })
}

/// The frame of every observed bench run: `profile` in real time in `domain` (the profile's
/// and the `POLYKNEE_DOMAIN` environment's), run by `run_graph` in this thread with a work
/// directory of its own, `observe(domain, work, ended)` in a thread of its own (`ended` is set
/// once the graph returned); what the observer saw and the files of the domain left behind
/// afterwards. The work directory is removed.
pub(crate) fn observed_run<T: Send + 'static>(
    mut profile: Profile,
    domain: &str,
    run_graph: GraphRunner,
    observe: impl FnOnce(&str, &Path, &AtomicBool) -> Option<T> + Send + 'static,
) -> Result<(Option<T>, usize), Box<dyn std::error::Error + Send + Sync>> {
    profile.run.lockstep = false;
    profile.run.domain = domain.to_string();
    // SAFETY: set before the supervisor reads it; this thread owns the environment.
    unsafe { std::env::set_var(polyknee_runtime::ipc::DOMAIN_ENV, domain) };
    let work = std::env::temp_dir().join(format!("polyknee-bench-{domain}"));
    // the observer: its own node in the run's domain, in a thread of its own
    let (w, d) = (work.clone(), domain.to_string());
    let ended = Arc::new(AtomicBool::new(false));
    let e = Arc::clone(&ended);
    let observer = std::thread::spawn(move || observe(&d, &w, &e));
    let result = run_graph(&profile, &work);
    // a run that ended (or never started) has no pid file to wait for
    ended.store(true, Ordering::SeqCst);
    let seen = observer.join().ok().flatten();
    result?;
    let leaked = polyknee_runtime::ipc::Domain::new(domain)
        .map(|d| d.files().len())
        .unwrap_or(0);
    let _ = std::fs::remove_dir_all(&work);
    Ok((seen, leaked))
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

/// The pid in the pid file of `fault`'s service under `work`, waiting up to 20 s for the graph
/// (`None` at once when the run has `ended`).
fn wait_pid(fault: Fault, work: &Path, ended: &AtomicBool) -> Option<u32> {
    wait_service_pid(fault.service(), work, ended)
}

/// The pid in the pid file of `service` under `work`, waiting up to 20 s for the graph
/// (`None` at once when the run has `ended`).
pub(crate) fn wait_service_pid(
    service: polyknee_common::msg::ServiceId,
    work: &Path,
    ended: &AtomicBool,
) -> Option<u32> {
    let t0 = std::time::Instant::now();
    let pid_file = work.join(format!("{}.pid", service.name()));
    loop {
        if let Some(p) = std::fs::read_to_string(&pid_file)
            .ok()
            .and_then(|s| s.trim().parse().ok())
        {
            return Some(p);
        }
        if t0.elapsed() > Duration::from_secs(20) || ended.load(Ordering::SeqCst) {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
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
    use polyknee_common::msg::{ServiceId, drive_state, service_state};
    let dom = polyknee_runtime::ipc::Domain::new(domain).ok()?;
    let pid = wait_pid(fault, work, ended)?;
    let node = dom.node("polyknee-bench-observer").ok()?;
    let motor = dom
        .subscriber(&node, &polyknee_common::topics::MOTOR_STATE, 2048)
        .ok()?;
    let plant = dom
        .subscriber(&node, &polyknee_common::topics::PLANT_STATE, 2048)
        .ok()?;
    let health = dom
        .subscriber(&node, &polyknee_common::topics::HEALTH, 256)
        .ok()?;
    let mut output = output_stamps(&dom, &node, fault.service())?;
    std::thread::sleep(Duration::from_millis(1500));
    let mut last_good_ns = output(u64::MAX);
    let _ = motor.drain(|_| {});
    let _ = health.drain(|_| {});
    let mut last_rpm = None;
    let _ = plant.drain(|p| last_rpm = Some(p.motor_rpm.abs()));
    let fault_ns = now_ns();
    inject(fault, pid);
    let ms_after = |stamp_ns: u64| stamp_ns.saturating_sub(fault_ns) as f64 / 1e6;
    let (mut hold_ms, mut ready_ms, mut back_ms) = (None, None, None);
    let end = std::time::Instant::now() + Duration::from_millis(1300);
    while std::time::Instant::now() < end {
        // the faulted service's last sample before the fault (a restarted or resumed instance
        // publishes after it)
        if let Some(t) = output(fault_ns) {
            last_good_ns = Some(t);
        }
        let _ = motor.drain(|m| {
            if m.header.stamp_ns > fault_ns {
                if hold_ms.is_none() && m.drive_state == drive_state::HOLDING {
                    hold_ms = Some(ms_after(m.header.stamp_ns));
                }
                if hold_ms.is_some() && back_ms.is_none() && m.drive_state == drive_state::RUNNING {
                    back_ms = Some(ms_after(m.header.stamp_ns));
                }
            }
        });
        if matches!(fault, Fault::Kill(ServiceId::Motor)) {
            let _ = plant.drain(|p| {
                // the drive slowing down by itself: the watchdog's stop
                let rpm = p.motor_rpm.abs();
                if hold_ms.is_none()
                    && p.header.stamp_ns > fault_ns
                    && last_rpm.is_some_and(|l| rpm < l - 1.0)
                {
                    hold_ms = Some(ms_after(p.header.stamp_ns));
                }
                last_rpm = Some(rpm);
            });
        }
        let _ = health.drain(|h| {
            if h.service == fault.service() as u32
                && h.state == service_state::READY
                && h.header.stamp_ns > fault_ns
                && ready_ms.is_none()
            {
                ready_ms = Some(ms_after(h.header.stamp_ns));
            }
        });
        std::thread::sleep(Duration::from_millis(1));
    }
    let h = hold_ms?;
    // the hold's own time, from the fault time and the hold offset
    let hold_ns = fault_ns + (h * 1e6) as u64;
    let from_good_ms = last_good_ns.map_or(f64::NAN, |g| hold_ns.saturating_sub(g) as f64 / 1e6);
    Some(Seen {
        hold_ms: h,
        from_good_ms,
        ready_ms,
        back_ms,
    })
}

/// A closure giving the newest stamp (ns) not after its argument (ns) on the output topic of
/// `id`, `None` when nothing new.
pub(crate) fn output_stamps(
    dom: &polyknee_runtime::ipc::Domain,
    node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    id: polyknee_common::msg::ServiceId,
) -> Option<Box<dyn FnMut(u64) -> Option<u64>>> {
    use polyknee_common::msg::{HasHeader, ServiceId};
    use polyknee_common::topics;
    fn newest<T>(sub: polyknee_runtime::ipc::Sub<T>) -> Box<dyn FnMut(u64) -> Option<u64>>
    where
        T: HasHeader + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static,
    {
        Box::new(move |until_ns| {
            let mut last = None;
            let _ = sub.drain(|s| {
                let t = s.header().stamp_ns;
                if t <= until_ns {
                    last = Some(t);
                }
            });
            last
        })
    }
    let n = topics::RECORDER_BUFFER;
    Some(match id {
        ServiceId::Encoder => newest(dom.subscriber(node, &topics::ENCODER, n).ok()?),
        ServiceId::Planner => newest(dom.subscriber(node, &topics::REFERENCE, n).ok()?),
        ServiceId::Controller => newest(dom.subscriber(node, &topics::MOTOR_COMMAND, n).ok()?),
        ServiceId::Motor => newest(dom.subscriber(node, &topics::MOTOR_STATE, n).ok()?),
        ServiceId::PlantSim => newest(dom.subscriber(node, &topics::PLANT_STATE, n).ok()?),
        ServiceId::Recorder | ServiceId::Bridge => {
            newest(dom.subscriber(node, &topics::HEALTH, 256).ok()?)
        }
    })
}

/// Deadline of the output topic of `id` (for a dead motor service: the drive's watchdog).
pub(crate) fn output_deadline(
    p: &polyknee_common::profile::Profile,
    id: polyknee_common::msg::ServiceId,
) -> Duration {
    use polyknee_common::msg::ServiceId;
    use polyknee_common::topics;
    let period = Duration::from_nanos(p.run.period_ns());
    match id {
        ServiceId::Encoder => topics::ENCODER.deadline(period),
        ServiceId::Planner => topics::REFERENCE.deadline(period),
        ServiceId::Controller => topics::MOTOR_COMMAND.deadline(period),
        ServiceId::Motor => Duration::from_millis(u64::from(p.drive.consumer_heartbeat_ms)),
        ServiceId::PlantSim => topics::PLANT_STATE.deadline(period),
        ServiceId::Recorder | ServiceId::Bridge => topics::HEALTH.deadline(period),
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
    use polyknee_common::msg::ServiceId;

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
