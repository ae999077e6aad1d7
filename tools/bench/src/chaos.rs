//! `polyknee bench chaos`: real-time runs in which seeded random faults hit random services at
//! random moments, several per run, and every fault is checked against the safety chain's
//! promises (docs/SAFETY.md):
//!
//! - **hold**: a fault that silences a service for longer than its bound brings the motor to
//!   HOLDING within the bound from the service's last good sample — 2 deadlines of its output
//!   topic (3 for plant-sim, one stage more; the drive's heartbeat watchdog for the motor
//!   service) — plus [`SLACK_MS`] for a loaded machine; an injected NaN command within 2
//!   command deadlines of its tick;
//! - **restart**: a killed service is READY again (the supervisor's restart policy);
//! - **recovery**: tracking is back (|true knee − reference| < [`RECOVERED_DEG`] for
//!   [`RECOVERED_FOR_MS`]) before the next fault or the end of the run;
//! - **soft limits**: the true knee never leaves `safety.soft_min_knee_deg ..= soft_max_knee_deg`;
//!   after a frozen encoder it moves at most [`FREEZE_TRAVEL_DEG`];
//! - **leaks**: nothing of the run's domain is left in `/dev/shm` after it.
//!
//! Faults: kill -9 and SIGSTOP (20–400 ms) of encoder, planner, controller, motor or
//! plant-sim, a spiking encoder reading (transient), and as a run's last fault sometimes a
//! terminal one (NaN commands or a frozen encoder, which hold to the end). When the profile's
//! motor is on CAN (`services.motor = "epos4"`, profiles/sim-wire.toml) the recoverable faults
//! also include a window of dropped and one of delayed CAN frames (`motor:can-drop`,
//! `motor:can-delay`, `inject.can_window_ms`, 150 ms by default): the drive's RPDO watchdog
//! must stop the motor within [`can_hold_bound_ms`] of the window's start (the drive standing,
//! |speed| < [`STAND_RPM`] for [`STAND_FOR_MS`]), the motor service re-enables the drive by
//! itself once the link is back, and tracking must recover as after any other fault. A
//! profile without CAN draws exactly the plans it drew before.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use polyknee_common::hydraulics::quick_stop_ms;
use polyknee_common::msg::{ServiceId, drive_state, service_state};
use polyknee_common::profile::Profile;
use polyknee_common::stats::percentile_f64;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::signals::{self, Signal};
use serde::Serialize;

use crate::BenchError;
use crate::faults::{GraphRunner, observed_run, output_deadline, output_stamps, wait_service_pid};

/// Slack on every hold bound for a loaded 2-core machine, ms (as `tests/holds.rs`).
pub const SLACK_MS: f64 = 40.0;
/// Tracking counts as recovered below this error, deg.
pub const RECOVERED_DEG: f64 = 1.0;
/// … held this long, ms.
pub const RECOVERED_FOR_MS: f64 = 300.0;
/// Largest knee travel after a frozen encoder, deg (docs/SAFETY.md: ≤ 2.9° measured).
pub const FREEZE_TRAVEL_DEG: f64 = 4.0;
/// Length of one chaos run, s.
pub const RUN_S: f64 = 12.5;
/// The drive stands below this speed, rpm (as `tests/wire.rs`).
pub const STAND_RPM: f64 = 5.0;
/// … for this long, ms (a sine's zero crossing passes 5 rpm in ≈ 3 ms).
pub const STAND_FOR_MS: f64 = 20.0;

/// The services faults hit.
const SERVICES: [ServiceId; 5] = [
    ServiceId::Encoder,
    ServiceId::Planner,
    ServiceId::Controller,
    ServiceId::Motor,
    ServiceId::PlantSim,
];

/// One fault of a chaos run (serialised as its description, e.g. `SIGSTOP motor 120 ms`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// kill -9 of a service.
    Kill(ServiceId),
    /// SIGSTOP of a service for this many ms, then SIGCONT.
    Stop(ServiceId, u64),
    /// One encoder reading a quarter turn off (`encoder:spike`).
    Spike,
    /// NaN speed commands from then on (`controller:nan`; terminal).
    Nan,
    /// The encoder reading frozen from then on (`encoder:freeze`; terminal).
    Freeze,
    /// Every CAN frame of the motor service lost for `inject.can_window_ms`
    /// (`motor:can-drop`; CAN profiles only).
    CanDrop,
    /// Every CAN frame of the motor service held back for `inject.can_window_ms`, then
    /// delivered in order (`motor:can-delay`; CAN profiles only).
    CanDelay,
}

impl Serialize for Action {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match *self {
            Action::Stop(svc, ms) => s.serialize_str(&format!("SIGSTOP {} {ms} ms", svc.name())),
            a => s.serialize_str(&a.kind()),
        }
    }
}

impl Action {
    /// The row of the table this fault counts in.
    pub fn kind(self) -> String {
        match self {
            Action::Kill(s) => format!("kill -9 {}", s.name()),
            Action::Stop(s, _) => format!("SIGSTOP {}", s.name()),
            Action::Spike => "encoder spike".into(),
            Action::Nan => "NaN commands".into(),
            Action::Freeze => "encoder frozen".into(),
            Action::CanDrop => "CAN frames dropped".into(),
            Action::CanDelay => "CAN frames delayed".into(),
        }
    }

    /// True for the faults on the motor service's CAN link.
    pub fn is_can(self) -> bool {
        matches!(self, Action::CanDrop | Action::CanDelay)
    }
}

/// A fault and when it hits, run time s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Planned {
    /// Run time, s.
    pub at_s: f64,
    /// The fault.
    pub action: Action,
}

/// splitmix64: the seeded stream every plan draws from.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn below(&mut self, n: usize) -> usize {
        (self.unit() * n as f64) as usize % n.max(1)
    }
}

/// The faults of run `run` of seed `seed`: two recoverable ones, in [1.5, 2.5] s and
/// [5.0, 6.0] s, and in one run of three a terminal one in [11.0, 11.5] s. The second fault
/// hits the sine's fast phase, where the reference needs 93 % of the pump's speed: a leg held
/// there for 0.4 s catches up only once the reference slows (t > 7.5 s), so it gets 5 s.
pub fn plan(seed: u64, run: usize) -> Vec<Planned> {
    plan_for(seed, run, false)
}

/// [`plan`] for a profile whose motor is on CAN (`can`): a recoverable fault is then one of
/// seven draws instead of five, the two more being a CAN drop and a CAN delay window; without
/// CAN the draws are exactly [`plan`]'s.
pub fn plan_for(seed: u64, run: usize, can: bool) -> Vec<Planned> {
    let mut rng = Rng(seed ^ (run as u64).wrapping_mul(0xD1B5_4A32_D192_ED03));
    let mut out = Vec::new();
    for lo in [1.5, 5.0] {
        let at_s = lo + rng.unit();
        let service = SERVICES[rng.below(SERVICES.len())];
        let action = match rng.below(if can { 7 } else { 5 }) {
            0 | 1 => Action::Kill(service),
            2 | 3 => Action::Stop(service, 20 + rng.below(381) as u64),
            5 => Action::CanDrop,
            6 => Action::CanDelay,
            _ => Action::Spike,
        };
        out.push(Planned { at_s, action });
    }
    if rng.below(3) == 0 {
        let at_s = 11.0 + 0.5 * rng.unit();
        let action = if rng.below(2) == 0 {
            Action::Nan
        } else {
            Action::Freeze
        };
        out.push(Planned { at_s, action });
    }
    out
}

/// What was measured of one fault.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcome {
    /// Run number.
    pub run: usize,
    /// The fault.
    pub fault: Planned,
    /// Last good sample of the silenced service → HOLDING, ms (NaN: no hold seen or none due).
    pub hold_ms: f64,
    /// The bound that hold is checked against, ms (NaN: no hold due).
    pub hold_bound_ms: f64,
    /// Fault → the killed service READY again, ms.
    pub restart_ms: Option<f64>,
    /// Fault → tracking recovered, ms.
    pub recovery_ms: Option<f64>,
    /// Broken promises, in words (empty: none).
    pub violations: Vec<String>,
}

/// One line of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KindFigures {
    /// Fault kind.
    pub kind: String,
    /// Faults of this kind.
    pub count: usize,
    /// Hold (last good sample → HOLDING), ms: p50, p99, max (over faults with a hold due).
    pub hold_p50_ms: f64,
    /// p99 of the same.
    pub hold_p99_ms: f64,
    /// Maximum of the same.
    pub hold_max_ms: f64,
    /// Fault → tracking recovered, ms: p50 and max.
    pub recovery_p50_ms: f64,
    /// Maximum of the same.
    pub recovery_max_ms: f64,
    /// Broken promises.
    pub violations: usize,
}

/// The whole campaign.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChaosReport {
    /// Runs.
    pub runs: usize,
    /// Seed.
    pub seed: u64,
    /// Per fault kind.
    pub kinds: Vec<KindFigures>,
    /// Files of the runs' domains left in /dev/shm, in total.
    pub leaked_files: usize,
    /// Runs whose true knee left the soft limits.
    pub soft_limit_runs: usize,
    /// Runs whose graph did not start or failed (each also a violation).
    pub failed_runs: usize,
    /// Every broken promise: run, fault, what.
    pub violations: Vec<String>,
    /// Every fault measured.
    pub outcomes: Vec<Outcome>,
}

/// Runs `runs` chaos runs of seed `seed` on `base` in real time.
pub fn chaos(
    base: &Profile,
    runs: usize,
    seed: u64,
    run_graph: GraphRunner,
) -> Result<ChaosReport, BenchError> {
    let mut outcomes = Vec::new();
    let mut violations = Vec::new();
    let (mut leaked, mut soft, mut failed) = (0, 0, 0);
    let can = base.services.motor == polyknee_common::profile::MotorBackend::Epos4;
    for i in 0..runs {
        let planned = plan_for(seed, i, can);
        let domain = format!("bc{}_{seed}_{i}", std::process::id());
        // a graph that does not come up (or fails) is a finding of the campaign, not its end:
        // counted, its logs kept, and the next run goes on
        let r = match run_once(base, &planned, i, &domain, run_graph) {
            Ok(r) => r,
            Err(e) => {
                failed += 1;
                violations.push(format!(
                    "run {i}: the graph did not run through: {e} (logs kept in {})",
                    std::env::temp_dir()
                        .join(format!("polyknee-bench-{domain}"))
                        .display()
                ));
                continue;
            }
        };
        if r.leaked > 0 {
            violations.push(format!(
                "run {i}: {} files of domain {domain} left behind",
                r.leaked
            ));
        }
        if let Some(v) = &r.soft_limit {
            soft += 1;
            violations.push(format!("run {i}: {v}"));
        }
        leaked += r.leaked;
        for o in &r.outcomes {
            for v in &o.violations {
                violations.push(format!(
                    "run {i}: {} at {:.2} s: {v}",
                    o.fault.action.kind(),
                    o.fault.at_s
                ));
            }
        }
        outcomes.extend(r.outcomes);
    }
    Ok(ChaosReport {
        runs,
        seed,
        kinds: kinds(&outcomes),
        leaked_files: leaked,
        soft_limit_runs: soft,
        failed_runs: failed,
        violations,
        outcomes,
    })
}

/// The per-kind lines of `outcomes`, in the order kinds first appear.
fn kinds(outcomes: &[Outcome]) -> Vec<KindFigures> {
    let mut names: Vec<String> = Vec::new();
    for o in outcomes {
        let k = o.fault.action.kind();
        if !names.contains(&k) {
            names.push(k);
        }
    }
    names.sort();
    names
        .into_iter()
        .map(|kind| {
            let of: Vec<&Outcome> = outcomes
                .iter()
                .filter(|o| o.fault.action.kind() == kind)
                .collect();
            let mut hold: Vec<f64> = of
                .iter()
                .map(|o| o.hold_ms)
                .filter(|h| h.is_finite())
                .collect();
            let mut rec: Vec<f64> = of.iter().filter_map(|o| o.recovery_ms).collect();
            KindFigures {
                count: of.len(),
                hold_p50_ms: percentile_f64(&mut hold, 0.5),
                hold_p99_ms: percentile_f64(&mut hold, 0.99),
                hold_max_ms: percentile_f64(&mut hold, 1.0),
                recovery_p50_ms: percentile_f64(&mut rec, 0.5),
                recovery_max_ms: percentile_f64(&mut rec, 1.0),
                violations: of.iter().map(|o| o.violations.len()).sum(),
                kind,
            }
        })
        .collect()
}

/// The Markdown table of a report.
pub fn table(r: &ChaosReport) -> String {
    let f = |v: f64| {
        if v.is_finite() {
            format!("{v:.1}")
        } else {
            "—".into()
        }
    };
    let mut s = format!(
        "chaos: {} runs of {RUN_S} s, seed {}: {} faults, {} violations, {} files leaked, {} runs outside the soft limits, {} runs that did not run through\n\n\
         | fault | count | hold p50 / p99 / max [ms] | recovery p50 / max [ms] | violations |\n|---|---|---|---|---|\n",
        r.runs,
        r.seed,
        r.outcomes.len(),
        r.violations.len(),
        r.leaked_files,
        r.soft_limit_runs,
        r.failed_runs
    );
    for k in &r.kinds {
        s.push_str(&format!(
            "| {} | {} | {} / {} / {} | {} / {} | {} |\n",
            k.kind,
            k.count,
            f(k.hold_p50_ms),
            f(k.hold_p99_ms),
            f(k.hold_max_ms),
            f(k.recovery_p50_ms),
            f(k.recovery_max_ms),
            k.violations
        ));
    }
    for v in &r.violations {
        s.push_str(&format!("- {v}\n"));
    }
    s
}

/// What one run gave.
struct RunResult {
    outcomes: Vec<Outcome>,
    leaked: usize,
    soft_limit: Option<String>,
}

fn run_once(
    base: &Profile,
    planned: &[Planned],
    run: usize,
    domain: &str,
    run_graph: GraphRunner,
) -> Result<RunResult, Box<dyn std::error::Error + Send + Sync>> {
    let mut profile = base.clone();
    profile.run.duration_s = RUN_S;
    for p in planned {
        let entry = match p.action {
            Action::Spike => format!("encoder:spike@{}", p.at_s),
            Action::Nan => format!("controller:nan@{}", p.at_s),
            Action::Freeze => format!("encoder:freeze@{}", p.at_s),
            Action::CanDrop => format!("motor:can-drop@{}", p.at_s),
            Action::CanDelay => format!("motor:can-delay@{}", p.at_s),
            Action::Kill(_) | Action::Stop(..) => continue,
        };
        profile.inject.faults.push(entry);
    }
    let (p, plan) = (profile.clone(), planned.to_vec());
    let (seen, leaked) = observed_run(profile, domain, run_graph, move |d, w, e| {
        let mut p = p;
        p.run.domain = d.to_string();
        observe(&p, &plan, run, d, w, e)
    })?;
    let (outcomes, soft_limit) =
        seen.ok_or("the observer saw no plant state (the graph did not run)")?;
    Ok(RunResult {
        outcomes,
        leaked,
        soft_limit,
    })
}

/// Per-fault state of the observer.
struct Watch {
    fault: Planned,
    /// When it was injected (CLOCK_MONOTONIC ns), once it was.
    at_ns: Option<u64>,
    last_good_ns: Option<u64>,
    hold_ns: Option<u64>,
    ready_ns: Option<u64>,
    /// Error below the threshold since (ns), after the fault.
    good_since_ns: Option<u64>,
    recovered_ns: Option<u64>,
    /// Knee at the fault, deg (for the frozen encoder's travel).
    knee_at_fault: f64,
    max_travel_deg: f64,
    /// |plant motor speed| at the fault, rpm (the drive's quick-stop ramp starts near it).
    rpm_at_fault: f64,
    /// The drive below [`STAND_RPM`] since (ns), after a CAN fault.
    stand_since_ns: Option<u64>,
}

/// The observer: injects the kill/stop faults at their run times, watches motor, plant,
/// reference and health, and judges each fault. `None` when the graph never ran.
fn observe(
    profile: &Profile,
    planned: &[Planned],
    run: usize,
    domain: &str,
    work: &Path,
    ended: &AtomicBool,
) -> Option<(Vec<Outcome>, Option<String>)> {
    use polyknee_common::topics;
    let dom = polyknee_runtime::ipc::Domain::new(domain).ok()?;
    // the graph is up once plant-sim wrote its pid file
    wait_service_pid(ServiceId::PlantSim, work, ended)?;
    let node = dom.node("polyknee-bench-chaos").ok()?;
    let motor = dom.subscriber(&node, &topics::MOTOR_STATE, 2048).ok()?;
    let plant = dom.subscriber(&node, &topics::PLANT_STATE, 2048).ok()?;
    let reference = dom.subscriber(&node, &topics::REFERENCE, 2048).ok()?;
    let health = dom.subscriber(&node, &topics::HEALTH, 256).ok()?;
    let mut outputs: Vec<Box<dyn FnMut(u64) -> Option<u64>>> = Vec::new();
    for s in SERVICES {
        outputs.push(output_stamps(&dom, &node, s)?);
    }
    let period_s = profile.run.period_s();
    let (soft_lo, soft_hi) = (
        profile.safety.soft_min_knee_deg,
        profile.safety.soft_max_knee_deg,
    );
    let mut watches: Vec<Watch> = planned
        .iter()
        .map(|&fault| Watch {
            fault,
            at_ns: None,
            last_good_ns: None,
            hold_ns: None,
            ready_ns: None,
            good_since_ns: None,
            recovered_ns: None,
            knee_at_fault: f64::NAN,
            max_travel_deg: 0.0,
            rpm_at_fault: f64::NAN,
            stand_since_ns: None,
        })
        .collect();
    let mut soft_limit: Option<String> = None;
    let mut run_t_s = 0.0_f64;
    let mut ref_knee = f64::NAN;
    let mut knee = f64::NAN;
    let mut last_rpm: Option<f64> = None;
    let mut newest: Vec<Option<u64>> = vec![None; SERVICES.len()];
    let deadline_end = Instant::now() + Duration::from_secs_f64(RUN_S + 20.0);
    // the observer leaves a few periods before the run's end, so that its node is gone before
    // the supervisor removes the domain
    let leave_s = RUN_S - 5.0 * period_s;
    while !ended.load(Ordering::SeqCst) && Instant::now() < deadline_end && run_t_s < leave_s {
        let now = now_ns();
        for (k, out) in outputs.iter_mut().enumerate() {
            if let Some(t) = out(now) {
                newest[k] = Some(t);
            }
        }
        let _ = reference.drain(|r| ref_knee = r.knee_deg);
        let mut plant_samples: Vec<(u64, f64, f64, u64)> = Vec::new();
        let _ = plant.drain(|p| {
            plant_samples.push((
                p.header.stamp_ns,
                p.knee_deg,
                p.motor_rpm.abs(),
                p.header.tick,
            ))
        });
        for (stamp, k, rpm, tick) in plant_samples {
            knee = k;
            run_t_s = run_t_s.max(tick as f64 * period_s);
            if (k < soft_lo || k > soft_hi) && soft_limit.is_none() {
                soft_limit = Some(format!(
                    "true knee {k:.2} deg outside the soft limits {soft_lo}..={soft_hi} deg at tick {tick}"
                ));
            }
            let err = (k - ref_knee).abs();
            for w in watches.iter_mut() {
                let Some(at) = w.at_ns else { continue };
                if stamp <= at {
                    continue;
                }
                // a silent motor service: the drive's watchdog ramps the speed down (the plant
                // turns at the last commanded speed until then)
                if matches!(
                    w.fault.action,
                    Action::Kill(ServiceId::Motor) | Action::Stop(ServiceId::Motor, _)
                ) && w.hold_ns.is_none()
                    && last_rpm.is_some_and(|l| rpm < l - 1.0)
                {
                    w.hold_ns = Some(stamp);
                }
                // a CAN fault: the drive's own watchdog stops it; held once it stands
                if w.fault.action.is_can() && w.hold_ns.is_none() {
                    if rpm < STAND_RPM {
                        let since = *w.stand_since_ns.get_or_insert(stamp);
                        if ms_between(since, stamp) >= STAND_FOR_MS {
                            w.hold_ns = Some(since);
                        }
                    } else {
                        w.stand_since_ns = None;
                    }
                }
                if w.knee_at_fault.is_finite() {
                    w.max_travel_deg = w.max_travel_deg.max((k - w.knee_at_fault).abs());
                }
                if w.recovered_ns.is_none() {
                    if err < RECOVERED_DEG {
                        let since = *w.good_since_ns.get_or_insert(stamp);
                        if (stamp - since) as f64 / 1e6 >= RECOVERED_FOR_MS {
                            w.recovered_ns = Some(since);
                        }
                    } else {
                        w.good_since_ns = None;
                    }
                }
            }
            last_rpm = Some(rpm);
        }
        let _ = motor.drain(|m| {
            for w in watches.iter_mut() {
                if let Some(at) = w.at_ns
                    && w.hold_ns.is_none()
                    && !w.fault.action.is_can()
                    && m.header.stamp_ns > at
                    && m.drive_state == drive_state::HOLDING
                {
                    w.hold_ns = Some(m.header.stamp_ns);
                }
            }
        });
        let _ = health.drain(|h| {
            for w in watches.iter_mut() {
                if let (Some(at), Action::Kill(s)) = (w.at_ns, w.fault.action)
                    && h.service == s as u32
                    && h.state == service_state::READY
                    && h.header.stamp_ns > at
                    && w.ready_ns.is_none()
                {
                    w.ready_ns = Some(h.header.stamp_ns);
                }
            }
        });
        // inject what is due (the injected kinds start on their own tick; their time is the
        // first plant sample at or after it)
        for w in watches.iter_mut() {
            if w.at_ns.is_some() || run_t_s < w.fault.at_s {
                continue;
            }
            let at = now_ns();
            w.at_ns = Some(at);
            w.knee_at_fault = knee;
            w.rpm_at_fault = last_rpm.unwrap_or(f64::NAN);
            if let Some(k) = SERVICES.iter().position(
                |s| matches!(w.fault.action, Action::Kill(x) | Action::Stop(x, _) if x == *s),
            ) {
                w.last_good_ns = newest[k];
            }
            match w.fault.action {
                Action::Kill(s) => {
                    if let Some(pid) = read_pid(work, s) {
                        let _ = signals::send(pid, Signal::Kill);
                    }
                }
                Action::Stop(s, ms) => {
                    if let Some(pid) = read_pid(work, s) {
                        let _ = signals::send(pid, Signal::Stop);
                        std::thread::sleep(Duration::from_millis(ms));
                        let _ = signals::send(pid, Signal::Cont);
                    }
                }
                Action::Spike
                | Action::Nan
                | Action::Freeze
                | Action::CanDrop
                | Action::CanDelay => {
                    w.last_good_ns = Some(at);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let end_ns = now_ns();
    let mut outcomes = Vec::new();
    for (i, w) in watches.iter().enumerate() {
        let next_ns = watches.get(i + 1).and_then(|n| n.at_ns).unwrap_or(end_ns);
        outcomes.push(judge(profile, w, run, next_ns));
    }
    Some((outcomes, soft_limit))
}

/// The pid of `service` now (it changes when the service restarts).
fn read_pid(work: &Path, service: ServiceId) -> Option<u32> {
    std::fs::read_to_string(work.join(format!("{}.pid", service.name())))
        .ok()
        .and_then(|s| s.trim().parse().ok())
}

/// Between two clock stamps, ms.
fn ms_between(from: u64, to: u64) -> f64 {
    to.saturating_sub(from) as f64 / 1e6
}

/// The hold bound of a CAN fault window, ms from its start: the simulated drive's RPDO timeout
/// (`sim_drive.rpdo_timeout_periods` × `drive.interpolation_period_ms`; with the RPDO timeout
/// off its heartbeat consumer `drive.consumer_heartbeat_ms`), then its quick stop from `rpm`:
/// the set point's ramp (`drive.quick_stop_decel_rpm_per_s`) and the motor's speed loop
/// following it to below [`STAND_RPM`] (`motor.*`, [`quick_stop_ms`]: the loop's lag behind the
/// ramp and its settling, ≈ 50 ms at the defaults), then standing for [`STAND_FOR_MS`] is not
/// counted (the hold is the start of the standing), plus [`SLACK_MS`]. `None` when the window
/// (`inject.can_window_ms`) is shorter than the watchdog: no hold is due.
pub fn can_hold_bound_ms(profile: &Profile, rpm: f64) -> Option<f64> {
    let d = &profile.drive;
    let watchdog_ms = match d.interpolation_period_ms {
        0 => f64::from(d.consumer_heartbeat_ms),
        ms => f64::from(ms) * f64::from(profile.sim_drive.rpdo_timeout_periods),
    };
    if (profile.inject.can_window_ms as f64) <= watchdog_ms {
        return None;
    }
    let rpm = if rpm.is_finite() {
        rpm.abs()
    } else {
        f64::from(d.max_velocity_rpm)
    };
    let decel = f64::from(d.quick_stop_decel_rpm_per_s.max(1));
    let stop_ms = quick_stop_ms(&profile.motor, rpm, decel, STAND_RPM);
    Some(watchdog_ms + stop_ms + SLACK_MS)
}

/// The hold bound of a fault, ms (`None`: no hold due).
fn hold_bound_ms(profile: &Profile, action: Action) -> Option<f64> {
    let deadline = |s: ServiceId| output_deadline(profile, s).as_secs_f64() * 1e3;
    let silent = |s: ServiceId| match s {
        ServiceId::PlantSim => 3.0 * deadline(s),
        ServiceId::Motor => deadline(s),
        _ => 2.0 * deadline(s),
    };
    match action {
        Action::Kill(s) => Some(silent(s) + SLACK_MS),
        Action::Stop(s, ms) => (ms as f64 > silent(s) + SLACK_MS).then(|| silent(s) + SLACK_MS),
        Action::Nan => {
            let period_ms = profile.run.period_s() * 1e3;
            Some(profile.safety.command_deadline_periods as f64 * period_ms * 2.0 + SLACK_MS)
        }
        Action::Spike | Action::Freeze => None,
        // the speed at the fault is the watch's: see `can_hold_bound_ms`
        Action::CanDrop | Action::CanDelay => can_hold_bound_ms(profile, f64::NAN),
    }
}

fn judge(profile: &Profile, w: &Watch, run: usize, next_ns: u64) -> Outcome {
    let ms = |from: u64, to: u64| to.saturating_sub(from) as f64 / 1e6;
    let mut violations = Vec::new();
    let Some(at) = w.at_ns else {
        return Outcome {
            run,
            fault: w.fault,
            hold_ms: f64::NAN,
            hold_bound_ms: f64::NAN,
            restart_ms: None,
            recovery_ms: None,
            violations: vec!["never injected: the run ended before its time".into()],
        };
    };
    let bound = if w.fault.action.is_can() {
        can_hold_bound_ms(profile, w.rpm_at_fault)
    } else {
        hold_bound_ms(profile, w.fault.action)
    };
    let from = w.last_good_ns.unwrap_or(at);
    let hold_ms = w.hold_ns.map_or(f64::NAN, |h| ms(from, h));
    if let Some(b) = bound {
        match w.hold_ns {
            None => violations.push(format!("no hold (bound {b:.0} ms)")),
            Some(_) if hold_ms > b => {
                violations.push(format!("hold after {hold_ms:.1} ms, bound {b:.0} ms"))
            }
            Some(_) => {}
        }
    }
    let window_ms = ms(at, next_ns);
    let restart_ms = w.ready_ns.map(|r| ms(at, r));
    if matches!(w.fault.action, Action::Kill(_)) && restart_ms.is_none() && window_ms > 2500.0 {
        violations.push(format!("not restarted within {window_ms:.0} ms"));
    }
    let recovery_ms = w.recovered_ns.map(|r| ms(at, r));
    let terminal = matches!(w.fault.action, Action::Nan | Action::Freeze);
    if !terminal && recovery_ms.is_none() && window_ms > 2500.0 {
        violations.push(format!("tracking not back within {window_ms:.0} ms"));
    }
    if matches!(w.fault.action, Action::Freeze) && w.max_travel_deg > FREEZE_TRAVEL_DEG {
        violations.push(format!(
            "the knee moved {:.2} deg after the freeze (at most {FREEZE_TRAVEL_DEG})",
            w.max_travel_deg
        ));
    }
    Outcome {
        run,
        fault: w.fault,
        hold_ms: if bound.is_some() { hold_ms } else { f64::NAN },
        hold_bound_ms: bound.unwrap_or(f64::NAN),
        restart_ms,
        recovery_ms: if terminal { None } else { recovery_ms },
        violations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `plan(1, 0..3)`'s kinds before CAN faults existed.
    const GOLDEN_SEED1: [&[&str]; 3] = [
        &["encoder spike", "SIGSTOP controller"],
        &["kill -9 controller", "kill -9 motor"],
        &["SIGSTOP plant-sim", "SIGSTOP controller"],
    ];

    #[test]
    fn a_plan_is_the_seed_s_and_keeps_its_faults_apart() {
        assert_eq!(plan(1, 3), plan(1, 3));
        assert_ne!(plan(1, 3), plan(2, 3));
        let mut terminal = 0;
        for run in 0..300 {
            let p = plan(7, run);
            assert!(p.len() == 2 || p.len() == 3);
            assert!((1.5..=2.5).contains(&p[0].at_s) && (5.0..=6.0).contains(&p[1].at_s));
            for f in &p[..2] {
                assert!(!matches!(f.action, Action::Nan | Action::Freeze));
                if let Action::Stop(_, ms) = f.action {
                    assert!((20..=400).contains(&ms));
                }
            }
            if let Some(t) = p.get(2) {
                terminal += 1;
                assert!(matches!(t.action, Action::Nan | Action::Freeze) && t.at_s >= 11.0);
                assert!(t.at_s < RUN_S);
            }
        }
        // about one run in three
        assert!((60..=140).contains(&terminal), "{terminal}");
    }

    #[test]
    fn a_short_stop_needs_no_hold_and_a_kill_always_does() {
        let p = Profile::load(None, &[]).expect("profile");
        // controller: 2 deadlines of 6 ms + 40 ms slack
        assert_eq!(
            hold_bound_ms(&p, Action::Kill(ServiceId::Controller)),
            Some(52.0)
        );
        assert_eq!(
            hold_bound_ms(&p, Action::Stop(ServiceId::Controller, 30)),
            None
        );
        assert_eq!(
            hold_bound_ms(&p, Action::Stop(ServiceId::Controller, 300)),
            Some(52.0)
        );
        assert_eq!(hold_bound_ms(&p, Action::Spike), None);
    }

    fn watch(action: Action) -> Watch {
        Watch {
            fault: Planned { at_s: 2.0, action },
            at_ns: Some(1_000_000_000),
            last_good_ns: Some(995_000_000),
            hold_ns: None,
            ready_ns: None,
            good_since_ns: None,
            recovered_ns: None,
            knee_at_fault: 40.0,
            max_travel_deg: 0.0,
            rpm_at_fault: 3000.0,
            stand_since_ns: None,
        }
    }

    #[test]
    fn judging_names_each_broken_promise() {
        let p = Profile::load(None, &[]).expect("profile");
        let next = 5_000_000_000;
        // a kill without hold, restart or recovery: three violations
        let o = judge(&p, &watch(Action::Kill(ServiceId::Encoder)), 0, next);
        assert_eq!(o.violations.len(), 3, "{:?}", o.violations);
        // held 10 ms after the last good sample, restarted, recovered: none
        let mut w = watch(Action::Kill(ServiceId::Encoder));
        w.hold_ns = Some(1_005_000_000);
        w.ready_ns = Some(1_080_000_000);
        w.recovered_ns = Some(1_500_000_000);
        let o = judge(&p, &w, 0, next);
        assert!(o.violations.is_empty(), "{:?}", o.violations);
        assert!((o.hold_ms - 10.0).abs() < 1e-9 && o.recovery_ms == Some(500.0));
        // held too late
        w.hold_ns = Some(1_100_000_000);
        let o = judge(&p, &w, 0, next);
        assert_eq!(o.violations.len(), 1, "{:?}", o.violations);
        // a frozen encoder that let the knee run away
        let mut w = watch(Action::Freeze);
        w.max_travel_deg = 9.0;
        assert_eq!(judge(&p, &w, 0, next).violations.len(), 1);
    }

    #[test]
    fn a_can_profile_draws_can_faults_and_a_sim_profile_the_plans_it_always_drew() {
        let mut can_faults = 0;
        for run in 0..300 {
            assert_eq!(plan_for(7, run, false), plan(7, run));
            assert!(plan(7, run).iter().all(|f| !f.action.is_can()));
            let p = plan_for(7, run, true);
            assert_eq!(p, plan_for(7, run, true), "deterministic");
            assert!((1.5..=2.5).contains(&p[0].at_s) && (5.0..=6.0).contains(&p[1].at_s));
            assert!(
                p.iter().skip(2).all(|f| !f.action.is_can()),
                "never terminal"
            );
            can_faults += p.iter().filter(|f| f.action.is_can()).count();
        }
        // two of seven draws of 600 recoverable faults
        assert!((120..=220).contains(&can_faults), "{can_faults}");
        // the first plans of seed 1 as `polyknee bench chaos --seed 1` drew them before CAN
        // faults existed (golden, from this function before the change)
        let first: Vec<Vec<String>> = (0..3)
            .map(|r| plan(1, r).iter().map(|f| f.action.kind()).collect())
            .collect();
        assert_eq!(first, GOLDEN_SEED1);
    }

    #[test]
    fn a_can_window_is_held_within_the_rpdo_watchdog_and_the_quick_stop_ramp() {
        let p = Profile::load(None, &[r#"services.motor="epos4""#.into()]).expect("profile");
        // 3 × 2 ms RPDO timeout, 3000 rpm at 60,000 rpm/s: a 50 ms ramp, the speed loop's lag
        // and settling (≈ 50 ms more: measured on sim-wire, where the holds of the ramp alone
        // came out ~10 ms above its bound with the 40 ms slack), plus 40 ms slack
        let bound = can_hold_bound_ms(&p, 3000.0).expect("a hold is due");
        let stop_ms = quick_stop_ms(&p.motor, 3000.0, 60_000.0, STAND_RPM);
        assert_eq!(bound, 6.0 + stop_ms + SLACK_MS);
        assert!(stop_ms > 50.0 + 12.7 && stop_ms < 120.0, "{stop_ms}");
        assert_eq!(can_hold_bound_ms(&p, -3000.0), Some(bound));
        // a window shorter than the watchdog needs no hold
        let short = Profile::load(
            None,
            &[
                r#"services.motor="epos4""#.into(),
                "inject.can_window_ms=5".into(),
            ],
        )
        .expect("profile");
        assert_eq!(can_hold_bound_ms(&short, 3000.0), None);
        // judged from the window's start: standing 60 ms after it passes, 200 ms does not
        let mut w = watch(Action::CanDrop);
        w.last_good_ns = w.at_ns;
        w.hold_ns = Some(1_060_000_000);
        w.recovered_ns = Some(1_900_000_000);
        let o = judge(&p, &w, 0, 5_000_000_000);
        assert!(o.violations.is_empty(), "{:?}", o.violations);
        assert!((o.hold_ms - 60.0).abs() < 1e-9 && o.hold_bound_ms == bound);
        w.hold_ns = Some(1_200_000_000);
        w.recovered_ns = None;
        let o = judge(&p, &w, 0, 5_000_000_000);
        assert_eq!(o.violations.len(), 2, "{:?}", o.violations);
    }
}
