//! The frame every observed bench run shares (`polyknee bench faults`, `polyknee bench
//! chaos`): the graph of a profile in real time in a domain and work directory of its own, an
//! observer thread with its own node in that domain ([`Taps`]: motor state, plant state,
//! health, the services' output topics and pid files), and the files the domain left behind.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::{Node, ZeroCopySend, ipc};
use polyknee_common::msg::{HasHeader, Health, MotorState, PlantState, ServiceId};
use polyknee_common::profile::Profile;
use polyknee_common::topics;
use polyknee_runtime::ipc::{Domain, Sub};

/// Runs the graph of `profile` in real time with the services' pid files and logs in
/// `work_dir`, until `profile.run.duration_s` (the supervisor's `run::run`); its error is shown
/// as the reason of [`crate::BenchError::Run`].
pub type GraphRunner<'a> =
    &'a dyn Fn(&Profile, &Path) -> Result<(), Box<dyn std::error::Error + Send + Sync>>;

/// The error of one observed run: the runner's, or why its observer saw nothing.
pub(crate) type RunError = Box<dyn std::error::Error + Send + Sync>;

/// A closure giving the newest stamp (ns) not after its argument (ns) on one output topic,
/// `None` when nothing new ([`output_stamps`]).
pub(crate) type Stamps = Box<dyn FnMut(u64) -> Option<u64>>;

/// How long [`wait_service_pid`] waits for a pid file.
const PID_WAIT: Duration = Duration::from_secs(20);

/// The domain of run `run` of group `group` of the bench tagged `tag` (`bf`: faults, `bc`:
/// chaos), unique to this process: `<tag><pid>_<group>_<run>`.
pub(crate) fn run_domain(tag: &str, group: impl std::fmt::Display, run: usize) -> String {
    format!("{tag}{}_{group}_{run}", std::process::id())
}

/// The work directory (pid files, logs) of the run in `domain`; kept when the run failed.
pub(crate) fn work_dir(domain: &str) -> PathBuf {
    std::env::temp_dir().join(format!("polyknee-bench-{domain}"))
}

/// The frame of every observed bench run: `profile` in real time in `domain` (the profile's
/// and the `POLYKNEE_DOMAIN` environment's), run by `run_graph` in this thread with a work
/// directory of its own ([`work_dir`]), `observe(domain, work, ended)` in a thread of its own
/// (`ended` is set once the graph returned); what the observer saw and the files of the domain
/// left behind afterwards. The work directory is removed.
pub(crate) fn observed_run<T: Send + 'static>(
    mut profile: Profile,
    domain: &str,
    run_graph: GraphRunner,
    observe: impl FnOnce(&str, &Path, &AtomicBool) -> Option<T> + Send + 'static,
) -> Result<(Option<T>, usize), RunError> {
    profile.run.lockstep = false;
    profile.run.domain = domain.to_string();
    // SAFETY: set before the supervisor reads it; this thread owns the environment.
    unsafe { std::env::set_var(polyknee_runtime::ipc::DOMAIN_ENV, domain) };
    let work = work_dir(domain);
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
    let leaked = Domain::new(domain).map(|d| d.files().len()).unwrap_or(0);
    let _ = std::fs::remove_dir_all(&work);
    Ok((seen, leaked))
}

/// The pid in the pid file `<name>.pid` under `work` now (it changes when the service
/// restarts); `None` while there is none or it does not parse.
pub(crate) fn read_pid_file(work: &Path, name: &str) -> Option<u32> {
    std::fs::read_to_string(work.join(format!("{name}.pid")))
        .ok()
        .and_then(|s| s.trim().parse().ok())
}

/// The pid of `service` under `work` now ([`read_pid_file`]).
pub(crate) fn read_pid(work: &Path, service: ServiceId) -> Option<u32> {
    read_pid_file(work, service.name())
}

/// The pid in the pid file of `service` under `work`, waiting up to 20 s for the graph
/// (`None` at once when the run has `ended`).
pub(crate) fn wait_service_pid(service: ServiceId, work: &Path, ended: &AtomicBool) -> Option<u32> {
    let t0 = Instant::now();
    loop {
        if let Some(p) = read_pid(work, service) {
            return Some(p);
        }
        if t0.elapsed() > PID_WAIT || ended.load(Ordering::SeqCst) {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The observer's node in a run's domain and the topics every observer watches. The
/// subscriptions are declared before the node and the node before the domain: they are dropped
/// in that order.
pub(crate) struct Taps {
    /// Motor state (2048 samples).
    pub motor: Sub<MotorState>,
    /// Plant state (2048 samples).
    pub plant: Sub<PlantState>,
    /// Health (256 samples).
    pub health: Sub<Health>,
    /// The observer's node.
    pub node: Node<ipc::Service>,
    /// The run's domain.
    pub dom: Domain,
}

impl Taps {
    /// Waits for the pid file of `wait_for` under `work` (the graph is up; `None` once the run
    /// `ended` first), then opens node `node_name` in `domain` and its subscriptions; the taps
    /// and that pid. `None` when anything failed.
    pub(crate) fn attach(
        domain: &str,
        work: &Path,
        ended: &AtomicBool,
        wait_for: ServiceId,
        node_name: &str,
    ) -> Option<(Taps, u32)> {
        let dom = Domain::new(domain).ok()?;
        let pid = wait_service_pid(wait_for, work, ended)?;
        let node = dom.node(node_name).ok()?;
        let taps = Taps {
            motor: dom.subscriber(&node, &topics::MOTOR_STATE, 2048).ok()?,
            plant: dom.subscriber(&node, &topics::PLANT_STATE, 2048).ok()?,
            health: dom.subscriber(&node, &topics::HEALTH, 256).ok()?,
            node,
            dom,
        };
        Some((taps, pid))
    }

    /// [`output_stamps`] of `id` on this node.
    pub(crate) fn output_stamps(&self, id: ServiceId) -> Option<Stamps> {
        output_stamps(&self.dom, &self.node, id)
    }
}

/// A closure giving the newest stamp (ns) not after its argument (ns) on the output topic of
/// `id`, `None` when nothing new.
pub(crate) fn output_stamps(
    dom: &Domain,
    node: &Node<ipc::Service>,
    id: ServiceId,
) -> Option<Stamps> {
    fn newest<T>(sub: Sub<T>) -> Stamps
    where
        T: HasHeader + std::fmt::Debug + ZeroCopySend + Copy + 'static,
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
pub(crate) fn output_deadline(p: &Profile, id: ServiceId) -> Duration {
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
