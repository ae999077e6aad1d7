//! `polyknee bench`: benchmarks that print their figures (never timing assertions in tests).

use std::time::Duration;

use polyknee_common::canopen::cannelloni::{CannelloniConfig, UdpCannelloni};
use polyknee_common::canopen::device::DriveDeviceConfig;
use polyknee_common::canopen::host_config::DriveHostConfig;
use polyknee_common::clock::{now_ns, sleep_until_ns};
use polyknee_motor::backend::MotorBackend;
use polyknee_motor::epos4::Epos4;
use polyknee_plant_sim::sim_drive::SimDrive;
use serde::Serialize;

/// Latency percentiles, µs.
#[derive(Debug, Clone, Serialize)]
pub struct Latency {
    /// Samples.
    pub samples: usize,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
}

/// Percentiles of `ns` (sorted in place).
pub fn latency(ns: &mut [u64]) -> Latency {
    ns.sort_unstable();
    let at = |q: f64| {
        if ns.is_empty() {
            f64::NAN
        } else {
            ns[((ns.len() - 1) as f64 * q).round() as usize] as f64 / 1e3
        }
    };
    Latency {
        samples: ns.len(),
        p50_us: at(0.5),
        p99_us: at(0.99),
        p999_us: at(0.999),
        max_us: at(1.0),
    }
}

/// The cannelloni loopback: the motor service's EPOS4 driver against the simulated EPOS4 on
/// two UDP sockets of 127.0.0.1 (its serving thread, as in plant-sim), one RPDO + SYNC per
/// period at `rate_hz`; measures RPDO sent → TPDO received.
pub fn can_loopback(rate_hz: u64, seconds: f64) -> Result<Latency, String> {
    let ports: Vec<u16> = (0..2)
        .map(|_| {
            std::net::UdpSocket::bind("127.0.0.1:0")
                .and_then(|s| s.local_addr())
                .map(|a| a.port())
                .map_err(|e| format!("bench: no free UDP port: {e}"))
        })
        .collect::<Result<_, _>>()?;
    let host_side = CannelloniConfig {
        bind_addr: format!("127.0.0.1:{}", ports[0]),
        peer_addr: format!("127.0.0.1:{}", ports[1]),
    };
    let _drive = SimDrive::spawn(&DriveDeviceConfig::default(), &host_side)?;
    // let its power-on boot-up pass before the host listens (the host resets it anyway)
    std::thread::sleep(Duration::from_millis(100));
    let bus = UdpCannelloni::open(&host_side).map_err(|e| e.to_string())?;
    let period_ns = 1_000_000_000 / rate_hz.max(1);
    let cfg = DriveHostConfig {
        interpolation_period_ms: (period_ns / 1_000_000).clamp(1, 255) as u8,
        ..DriveHostConfig::default()
    };
    let mut host = Epos4::connect(&cfg, bus, period_ns, Duration::from_secs(5))?;
    host.set_lockstep(true); // wait for the TPDO of each SYNC
    let n = (seconds * rate_hz as f64) as usize;
    let mut lat = Vec::with_capacity(n);
    let mut next = now_ns();
    for k in 0..n {
        next += period_ns;
        sleep_until_ns(next);
        let t0 = now_ns();
        let _ = host.apply(
            t0,
            if k % 1000 < 500 { 1000.0 } else { -1000.0 },
            true,
            1e-3,
        );
        lat.push(now_ns() - t0);
    }
    host.shutdown();
    Ok(latency(&mut lat))
}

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

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: kill(2) on a child of this run.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

/// Repeats each fault `runs` times on the default profile in real time (3 s runs, the fault at
/// 1.5 s) and measures, from the motor's own samples, fault → hold, restart and recovery.
pub fn faults(
    base: &polyknee_common::profile::Profile,
    runs: usize,
) -> Result<Vec<FaultFigures>, String> {
    use polyknee_common::msg::{ServiceId, drive_state, service_state};
    let list = [
        Fault::Kill(ServiceId::Encoder),
        Fault::Kill(ServiceId::Planner),
        Fault::Kill(ServiceId::Controller),
        Fault::Kill(ServiceId::Motor),
        Fault::Kill(ServiceId::PlantSim),
        Fault::Stop200ms(ServiceId::Controller),
    ];
    let mut out = Vec::new();
    for fault in list {
        let (mut hold, mut restart, mut recovery) = (Vec::new(), Vec::new(), Vec::new());
        let mut from_good = Vec::new();
        let mut stale = 0;
        for i in 0..runs {
            let domain = format!("bf{}_{}_{}", std::process::id(), out.len(), i);
            let mut profile = base.clone();
            profile.run.duration_s = 3.0;
            profile.run.lockstep = false;
            profile.run.domain = domain.clone();
            // SAFETY: set before the supervisor reads it; this thread owns the environment.
            unsafe { std::env::set_var(polyknee_common::ipc::DOMAIN_ENV, &domain) };
            let work = std::env::temp_dir().join(format!("polyknee-bench-{domain}"));
            let opts = crate::run::RunOptions {
                profile,
                work_dir: work.clone(),
                progress: false,
                record: None,
            };
            // the observer: its own node in the run's domain, in a thread of its own
            let w = work.clone();
            let d = domain.clone();
            let observer =
                std::thread::spawn(move || -> Option<(f64, f64, Option<f64>, Option<f64>)> {
                    let dom = polyknee_common::ipc::Domain::new(&d).ok()?;
                    let t0 = std::time::Instant::now();
                    // wait for the graph (the pid file of the faulted service)
                    let pid_file = w.join(format!("{}.pid", fault.service().name()));
                    let pid: u32 = loop {
                        if let Some(p) = std::fs::read_to_string(&pid_file)
                            .ok()
                            .and_then(|s| s.trim().parse().ok())
                        {
                            break p;
                        }
                        if t0.elapsed() > Duration::from_secs(20) {
                            return None;
                        }
                        std::thread::sleep(Duration::from_millis(5));
                    };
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
                    match fault {
                        Fault::Kill(_) => signal(pid, libc::SIGKILL),
                        Fault::Stop200ms(_) => {
                            signal(pid, libc::SIGSTOP);
                            std::thread::sleep(Duration::from_millis(200));
                            signal(pid, libc::SIGCONT);
                        }
                    }
                    let (mut hold_ms, mut ready_ms, mut back_ms) = (None, None, None);
                    let end = std::time::Instant::now() + Duration::from_millis(1300);
                    while std::time::Instant::now() < end {
                        // the faulted service's last sample before the fault (a restarted or
                        // resumed instance publishes after it)
                        if let Some(t) = output(fault_ns) {
                            last_good_ns = Some(t);
                        }
                        let _ = motor.drain(|m| {
                            let ms = m.header.stamp_ns.saturating_sub(fault_ns) as f64 / 1e6;
                            if m.header.stamp_ns > fault_ns {
                                if hold_ms.is_none() && m.drive_state == drive_state::HOLDING {
                                    hold_ms = Some(ms);
                                }
                                if hold_ms.is_some()
                                    && back_ms.is_none()
                                    && m.drive_state == drive_state::RUNNING
                                {
                                    back_ms = Some(ms);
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
                                    hold_ms = Some(
                                        p.header.stamp_ns.saturating_sub(fault_ns) as f64 / 1e6,
                                    );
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
                                ready_ms =
                                    Some(h.header.stamp_ns.saturating_sub(fault_ns) as f64 / 1e6);
                            }
                        });
                        std::thread::sleep(Duration::from_millis(1));
                    }
                    let h = hold_ms?;
                    // the hold's own time, from the fault time and the hold offset
                    let hold_ns = fault_ns + (h * 1e6) as u64;
                    let from_good =
                        last_good_ns.map_or(f64::NAN, |g| hold_ns.saturating_sub(g) as f64 / 1e6);
                    Some((h, from_good, ready_ms, back_ms))
                });
            let result = crate::run::run(&opts);
            let seen = observer.join().ok().flatten();
            if let Err(e) = result {
                return Err(format!("{} run {i}: {e}", fault.name()));
            }
            if let Some((h, g, r, b)) = seen {
                hold.push(h);
                if g.is_finite() {
                    from_good.push(g);
                }
                if let Some(r) = r {
                    restart.push(r);
                }
                if let Some(b) = b {
                    recovery.push(b);
                }
            }
            stale += polyknee_common::ipc::Domain::new(&domain)
                .map(|d| d.files().len())
                .unwrap_or(0);
            let _ = std::fs::remove_dir_all(&work);
        }
        out.push(FaultFigures {
            fault: fault.name(),
            runs: hold.len(),
            to_hold_p50_ms: pct(&mut hold, 0.5),
            to_hold_max_ms: pct(&mut hold, 1.0),
            last_good_to_hold_p50_ms: pct(&mut from_good, 0.5),
            last_good_to_hold_max_ms: pct(&mut from_good, 1.0),
            deadline_ms: output_deadline(base, fault.service()).as_secs_f64() * 1e3,
            restart_p50_ms: pct(&mut restart, 0.5),
            restart_max_ms: pct(&mut restart, 1.0),
            recovery_p50_ms: pct(&mut recovery, 0.5),
            recovery_max_ms: pct(&mut recovery, 1.0),
            stale_files: stale,
        });
    }
    Ok(out)
}

/// A closure giving the newest stamp (ns) not after its argument (ns) on the output topic of
/// `id`, `None` when nothing new.
fn output_stamps(
    dom: &polyknee_common::ipc::Domain,
    node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    id: polyknee_common::msg::ServiceId,
) -> Option<Box<dyn FnMut(u64) -> Option<u64>>> {
    use polyknee_common::msg::{HasHeader, ServiceId};
    use polyknee_common::topics;
    fn newest<T>(sub: polyknee_common::ipc::Sub<T>) -> Box<dyn FnMut(u64) -> Option<u64>>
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
        ServiceId::Recorder => newest(dom.subscriber(node, &topics::HEALTH, 256).ok()?),
    })
}

/// Deadline of the output topic of `id` (for a dead motor service: the drive's watchdog).
fn output_deadline(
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
        ServiceId::Recorder => topics::HEALTH.deadline(period),
    }
}
