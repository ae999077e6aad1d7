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
use polyknee_common::msg::{ReferenceSample, ServiceId, drive_state, service_state};
use polyknee_common::profile::Profile;
use polyknee_common::stats::percentile_f64;
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc::Sub;
use polyknee_runtime::signals::{self, Signal};
use serde::Serialize;

use crate::BenchError;
use crate::frame::{
    GraphRunner, RunError, Stamps, Taps, observed_run, output_deadline, read_pid, run_domain,
    work_dir,
};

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

    /// The service a kill or stop silences; `None` for the faults the graph injects.
    pub fn silenced(self) -> Option<ServiceId> {
        match self {
            Action::Kill(s) | Action::Stop(s, _) => Some(s),
            Action::Spike | Action::Nan | Action::Freeze | Action::CanDrop | Action::CanDelay => {
                None
            }
        }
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
        let domain = run_domain("bc", seed, i);
        // a graph that does not come up (or fails) is a finding of the campaign, not its end:
        // counted, its logs kept, and the next run goes on
        let r = match run_once(base, &planned, i, &domain, run_graph) {
            Ok(r) => r,
            Err(e) => {
                failed += 1;
                violations.push(format!(
                    "run {i}: the graph did not run through: {e} (logs kept in {})",
                    work_dir(&domain).display()
                ));
                continue;
            }
        };
        violations.extend(run_violations(i, &domain, &r));
        soft += usize::from(r.soft_limit.is_some());
        leaked += r.leaked;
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

/// The broken promises of run `run` in `domain`, in words: files left behind, the soft limits
/// left, then each fault's.
fn run_violations(run: usize, domain: &str, r: &RunResult) -> Vec<String> {
    let mut out = Vec::new();
    if r.leaked > 0 {
        out.push(format!(
            "run {run}: {} files of domain {domain} left behind",
            r.leaked
        ));
    }
    if let Some(v) = &r.soft_limit {
        out.push(format!("run {run}: {v}"));
    }
    for o in &r.outcomes {
        for v in &o.violations {
            out.push(format!(
                "run {run}: {} at {:.2} s: {v}",
                o.fault.action.kind(),
                o.fault.at_s
            ));
        }
    }
    out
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
    /// Every planned fault, judged.
    outcomes: Vec<Outcome>,
    /// Files of the run's domain left in /dev/shm.
    leaked: usize,
    /// The true knee leaving the soft limits, in words.
    soft_limit: Option<String>,
}

/// One run of the faults `planned` in `domain`: the graph (which injects the spike, NaN,
/// freeze and CAN faults itself) in this thread, the observer (which sends the kill and stop
/// signals and judges every fault) in another.
fn run_once(
    base: &Profile,
    planned: &[Planned],
    run: usize,
    domain: &str,
    run_graph: GraphRunner,
) -> Result<RunResult, RunError> {
    let mut profile = base.clone();
    profile.run.duration_s = RUN_S;
    profile
        .inject
        .faults
        .extend(planned.iter().filter_map(inject_entry));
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

/// The `inject.faults` entry of a fault the graph injects itself (`encoder:spike@2.1`);
/// `None` for the kill and stop faults, which the observer sends as signals.
fn inject_entry(p: &Planned) -> Option<String> {
    let what = match p.action {
        Action::Spike => "encoder:spike",
        Action::Nan => "controller:nan",
        Action::Freeze => "encoder:freeze",
        Action::CanDrop => "motor:can-drop",
        Action::CanDelay => "motor:can-delay",
        Action::Kill(_) | Action::Stop(..) => return None,
    };
    Some(format!("{what}@{}", p.at_s))
}

/// Per-fault state of the observer (stamps CLOCK_MONOTONIC ns).
struct Watch {
    /// The fault.
    fault: Planned,
    /// When it was injected (CLOCK_MONOTONIC ns), once it was.
    at_ns: Option<u64>,
    /// The silenced service's last sample before the fault (an injected fault: the fault).
    last_good_ns: Option<u64>,
    /// The hold: HOLDING, the drive's watchdog ramp, or the drive standing.
    hold_ns: Option<u64>,
    /// The killed service READY again.
    ready_ns: Option<u64>,
    /// Error below the threshold since (ns), after the fault.
    good_since_ns: Option<u64>,
    /// Tracking recovered (the start of the good stretch).
    recovered_ns: Option<u64>,
    /// Knee at the fault, deg (for the frozen encoder's travel).
    knee_at_fault: f64,
    /// Largest |knee − knee at the fault| since, deg.
    max_travel_deg: f64,
    /// |plant motor speed| at the fault, rpm (the drive's quick-stop ramp starts near it).
    rpm_at_fault: f64,
    /// The drive below [`STAND_RPM`] since (ns), after a CAN fault.
    stand_since_ns: Option<u64>,
}

/// One plant sample as the observer reads it.
#[derive(Debug, Clone, Copy)]
struct PlantSample {
    /// Its stamp, CLOCK_MONOTONIC ns.
    stamp_ns: u64,
    /// The true knee, deg.
    knee_deg: f64,
    /// |motor speed|, rpm.
    rpm: f64,
    /// Its tick.
    tick: u64,
}

impl Watch {
    /// `fault`, not injected yet.
    fn new(fault: Planned) -> Self {
        Watch {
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
        }
    }

    /// True when the fault is not injected yet and its time has come (`run_t_s`, s).
    fn is_due(&self, run_t_s: f64) -> bool {
        self.at_ns.is_none() && run_t_s >= self.fault.at_s
    }

    /// The fault injected at `at_ns` (ns), the true knee `knee_deg` and the plant's
    /// |motor speed| `last_rpm` (rpm) then; `newest` holds the newest output stamp (ns) of each
    /// of [`SERVICES`]. A silenced service's last good sample is its newest; an injected
    /// fault's is the fault itself.
    fn mark_injected(
        &mut self,
        at_ns: u64,
        knee_deg: f64,
        last_rpm: Option<f64>,
        newest: &[Option<u64>],
    ) {
        self.at_ns = Some(at_ns);
        self.knee_at_fault = knee_deg;
        self.rpm_at_fault = last_rpm.unwrap_or(f64::NAN);
        match self.fault.action.silenced() {
            Some(s) => {
                if let Some(k) = SERVICES.iter().position(|x| *x == s) {
                    self.last_good_ns = newest.get(k).copied().flatten();
                }
            }
            None => self.last_good_ns = Some(at_ns),
        }
    }

    /// A plant sample `s`; `err_deg` is |true knee − reference| then, `last_rpm` the
    /// |motor speed| of the sample before (rpm). Only samples after the fault count.
    fn on_plant(&mut self, s: PlantSample, err_deg: f64, last_rpm: Option<f64>) {
        let Some(at) = self.at_ns else { return };
        if s.stamp_ns <= at {
            return;
        }
        self.silent_motor_hold(s, last_rpm);
        self.can_stand_hold(s);
        if self.knee_at_fault.is_finite() {
            self.max_travel_deg = self
                .max_travel_deg
                .max((s.knee_deg - self.knee_at_fault).abs());
        }
        self.track_recovery(s.stamp_ns, err_deg);
    }

    /// A silent motor service: the drive's watchdog ramps the speed down (the plant turns at
    /// the last commanded speed until then); held at the first sample more than 1 rpm slower
    /// than the one before.
    fn silent_motor_hold(&mut self, s: PlantSample, last_rpm: Option<f64>) {
        if matches!(self.fault.action.silenced(), Some(ServiceId::Motor))
            && self.hold_ns.is_none()
            && last_rpm.is_some_and(|l| s.rpm < l - 1.0)
        {
            self.hold_ns = Some(s.stamp_ns);
        }
    }

    /// A CAN fault: the drive's own watchdog stops it; held once it stands (below
    /// [`STAND_RPM`] for [`STAND_FOR_MS`]), from when it began to stand.
    fn can_stand_hold(&mut self, s: PlantSample) {
        if !self.fault.action.is_can() || self.hold_ns.is_some() {
            return;
        }
        if s.rpm < STAND_RPM {
            let since = *self.stand_since_ns.get_or_insert(s.stamp_ns);
            if ms_between(since, s.stamp_ns) >= STAND_FOR_MS {
                self.hold_ns = Some(since);
            }
        } else {
            self.stand_since_ns = None;
        }
    }

    /// Tracking recovered once the error (`err_deg`, deg) stayed below [`RECOVERED_DEG`] for
    /// [`RECOVERED_FOR_MS`], from when it went below.
    fn track_recovery(&mut self, stamp_ns: u64, err_deg: f64) {
        if self.recovered_ns.is_some() {
            return;
        }
        if err_deg < RECOVERED_DEG {
            let since = *self.good_since_ns.get_or_insert(stamp_ns);
            if (stamp_ns - since) as f64 / 1e6 >= RECOVERED_FOR_MS {
                self.recovered_ns = Some(since);
            }
        } else {
            self.good_since_ns = None;
        }
    }

    /// A motor state (`state` at `stamp_ns`): the first HOLDING after a fault that is not on
    /// the CAN link is its hold.
    fn on_motor(&mut self, stamp_ns: u64, state: u32) {
        if let Some(at) = self.at_ns
            && self.hold_ns.is_none()
            && !self.fault.action.is_can()
            && stamp_ns > at
            && state == drive_state::HOLDING
        {
            self.hold_ns = Some(stamp_ns);
        }
    }

    /// A health sample: the killed service READY after the kill is its restart.
    fn on_health(&mut self, service: u32, state: u32, stamp_ns: u64) {
        if let (Some(at), Action::Kill(s)) = (self.at_ns, self.fault.action)
            && service == s as u32
            && state == service_state::READY
            && stamp_ns > at
            && self.ready_ns.is_none()
        {
            self.ready_ns = Some(stamp_ns);
        }
    }
}

/// The observer's picture of one run: a [`Watch`] per planned fault and what they are judged
/// by, fed the samples the observer drains.
struct Observation {
    /// One per planned fault, in the plan's order.
    watches: Vec<Watch>,
    /// The first time the true knee left the soft limits, in words.
    soft_limit: Option<String>,
    /// Run time of the newest plant sample, s.
    run_t_s: f64,
    /// The newest reference knee, deg.
    ref_knee_deg: f64,
    /// The newest true knee, deg.
    knee_deg: f64,
    /// |motor speed| of the newest plant sample, rpm.
    last_rpm: Option<f64>,
    /// The newest output stamp of each of [`SERVICES`], ns.
    newest: Vec<Option<u64>>,
    /// The control period, s.
    period_s: f64,
    /// The soft limits of the true knee, deg.
    soft_deg: (f64, f64),
}

impl Observation {
    /// The faults `planned` of a run of `profile`, none injected yet.
    fn new(profile: &Profile, planned: &[Planned]) -> Self {
        Observation {
            watches: planned.iter().map(|&f| Watch::new(f)).collect(),
            soft_limit: None,
            run_t_s: 0.0,
            ref_knee_deg: f64::NAN,
            knee_deg: f64::NAN,
            last_rpm: None,
            newest: vec![None; SERVICES.len()],
            period_s: profile.run.period_s(),
            soft_deg: (
                profile.safety.soft_min_knee_deg,
                profile.safety.soft_max_knee_deg,
            ),
        }
    }

    /// A plant sample: the run time, the soft limits, every watch.
    fn on_plant(&mut self, s: PlantSample) {
        self.knee_deg = s.knee_deg;
        self.run_t_s = self.run_t_s.max(s.tick as f64 * self.period_s);
        if self.soft_limit.is_none() {
            self.soft_limit = soft_limit_breach(s.knee_deg, self.soft_deg, s.tick);
        }
        let err_deg = (s.knee_deg - self.ref_knee_deg).abs();
        for w in self.watches.iter_mut() {
            w.on_plant(s, err_deg, self.last_rpm);
        }
        self.last_rpm = Some(s.rpm);
    }

    /// Injects every fault that is due: the kill and stop signals to the services' pids under
    /// `work` (a stop holds this thread for its length); the graph injects the others itself at
    /// their time, which is taken as the fault's.
    fn inject_due(&mut self, work: &Path) {
        for w in self.watches.iter_mut() {
            if !w.is_due(self.run_t_s) {
                continue;
            }
            w.mark_injected(now_ns(), self.knee_deg, self.last_rpm, &self.newest);
            send_signal(w.fault.action, work);
        }
    }

    /// The outcome of every fault of run `run`; a fault's window ends at the next fault's
    /// injection or at `end_ns` (ns).
    fn outcomes(&self, profile: &Profile, run: usize, end_ns: u64) -> Vec<Outcome> {
        let w = &self.watches;
        (0..w.len())
            .map(|i| {
                let next_ns = w.get(i + 1).and_then(|n| n.at_ns).unwrap_or(end_ns);
                judge(profile, &w[i], run, next_ns)
            })
            .collect()
    }
}

/// The breach of the soft limits `(lo, hi)` (deg) by a true knee of `knee_deg` at `tick`, in
/// words; `None` within them.
fn soft_limit_breach(knee_deg: f64, (lo, hi): (f64, f64), tick: u64) -> Option<String> {
    (knee_deg < lo || knee_deg > hi).then(|| {
        format!(
            "true knee {knee_deg:.2} deg outside the soft limits {lo}..={hi} deg at tick {tick}"
        )
    })
}

/// Sends the signals of a kill or stop fault to its service's pid under `work` (a stop: SIGSTOP,
/// its length, SIGCONT); nothing for the faults the graph injects. A service without a pid
/// file is not signalled.
fn send_signal(action: Action, work: &Path) {
    match action {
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
        Action::Spike | Action::Nan | Action::Freeze | Action::CanDrop | Action::CanDelay => {}
    }
}

/// The chaos observer's taps: the common ones, the reference and every service's output.
struct ChaosTaps {
    /// Newest output stamps of each of [`SERVICES`].
    outputs: Vec<Stamps>,
    /// The planner's reference (2048 samples).
    reference: Sub<ReferenceSample>,
    /// Motor state, plant state, health; the node and the domain (dropped last).
    taps: Taps,
}

impl ChaosTaps {
    /// Waits for the graph (plant-sim's pid file) and opens the observer's node and
    /// subscriptions in `domain`; `None` when the graph never came up or anything failed.
    fn attach(domain: &str, work: &Path, ended: &AtomicBool) -> Option<Self> {
        let (taps, _) = Taps::attach(
            domain,
            work,
            ended,
            ServiceId::PlantSim,
            "polyknee-bench-chaos",
        )?;
        let reference = taps
            .dom
            .subscriber(&taps.node, &topics::REFERENCE, 2048)
            .ok()?;
        let outputs = SERVICES
            .iter()
            .map(|&s| taps.output_stamps(s))
            .collect::<Option<Vec<_>>>()?;
        Some(ChaosTaps {
            outputs,
            reference,
            taps,
        })
    }

    /// Drains everything new into `obs`: output stamps, reference, plant, motor, health.
    fn drain_into(&mut self, obs: &mut Observation) {
        let now = now_ns();
        for (k, out) in self.outputs.iter_mut().enumerate() {
            if let Some(t) = out(now) {
                obs.newest[k] = Some(t);
            }
        }
        let _ = self.reference.drain(|r| obs.ref_knee_deg = r.knee_deg);
        let _ = self.taps.plant.drain(|p| {
            obs.on_plant(PlantSample {
                stamp_ns: p.header.stamp_ns,
                knee_deg: p.knee_deg,
                rpm: p.motor_rpm.abs(),
                tick: p.header.tick,
            })
        });
        let _ = self.taps.motor.drain(|m| {
            for w in obs.watches.iter_mut() {
                w.on_motor(m.header.stamp_ns, m.drive_state);
            }
        });
        let _ = self.taps.health.drain(|h| {
            for w in obs.watches.iter_mut() {
                w.on_health(h.service, h.state, h.header.stamp_ns);
            }
        });
    }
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
    let mut taps = ChaosTaps::attach(domain, work, ended)?;
    let mut obs = Observation::new(profile, planned);
    let deadline_end = Instant::now() + Duration::from_secs_f64(RUN_S + 20.0);
    // the observer leaves a few periods before the run's end, so that its node is gone before
    // the supervisor removes the domain
    let leave_s = RUN_S - 5.0 * obs.period_s;
    while !ended.load(Ordering::SeqCst) && Instant::now() < deadline_end && obs.run_t_s < leave_s {
        taps.drain_into(&mut obs);
        obs.inject_due(work);
        std::thread::sleep(Duration::from_millis(1));
    }
    let outcomes = obs.outcomes(profile, run, now_ns());
    Some((outcomes, obs.soft_limit))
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
    let ms = ms_between;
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

    fn sample(stamp_ns: u64, knee_deg: f64, rpm: f64) -> PlantSample {
        PlantSample {
            stamp_ns,
            knee_deg,
            rpm,
            tick: 0,
        }
    }

    #[test]
    fn the_graph_injects_what_has_an_entry_and_the_observer_signals_the_rest() {
        let at = |action| Planned { at_s: 2.5, action };
        assert_eq!(
            inject_entry(&at(Action::CanDelay)).as_deref(),
            Some("motor:can-delay@2.5")
        );
        assert_eq!(
            inject_entry(&at(Action::Nan)).as_deref(),
            Some("controller:nan@2.5")
        );
        assert_eq!(inject_entry(&at(Action::Kill(ServiceId::Motor))), None);
        assert_eq!(
            Action::Stop(ServiceId::Planner, 30).silenced(),
            Some(ServiceId::Planner)
        );
        assert_eq!(Action::Freeze.silenced(), None);
    }

    #[test]
    fn a_watch_takes_only_samples_after_its_fault() {
        let mut w = watch(Action::CanDrop);
        // before the fault: nothing counts
        w.on_plant(sample(900_000_000, 40.0, 0.0), 0.0, Some(0.0));
        assert!(w.stand_since_ns.is_none() && w.good_since_ns.is_none());
        // standing from 1.01 s: held from then once it stood 20 ms
        w.on_plant(sample(1_010_000_000, 40.5, 1.0), 2.0, Some(3000.0));
        w.on_plant(sample(1_025_000_000, 40.5, 1.0), 2.0, Some(1.0));
        assert_eq!(w.hold_ns, None);
        w.on_plant(sample(1_030_000_000, 41.0, 1.0), 2.0, Some(1.0));
        assert_eq!(w.hold_ns, Some(1_010_000_000));
        assert_eq!(w.max_travel_deg, 1.0);
        // a CAN fault's hold is the standing drive's, never a motor state's
        let mut w = watch(Action::CanDelay);
        w.on_motor(1_001_000_000, drive_state::HOLDING);
        assert_eq!(w.hold_ns, None);
        let mut w = watch(Action::Kill(ServiceId::Motor));
        w.on_motor(999_000_000, drive_state::HOLDING);
        assert_eq!(w.hold_ns, None);
        w.on_health(ServiceId::Motor as u32, service_state::READY, 1_200_000_000);
        assert_eq!(w.ready_ns, Some(1_200_000_000));
        // a silent motor service: held at the first sample 1 rpm slower than the one before
        w.on_plant(sample(1_002_000_000, 40.0, 2999.5), 0.5, Some(3000.0));
        assert_eq!(w.hold_ns, None);
        w.on_plant(sample(1_003_000_000, 40.0, 2990.0), 0.5, Some(2999.5));
        assert_eq!(w.hold_ns, Some(1_003_000_000));
    }

    #[test]
    fn recovery_needs_the_error_below_the_threshold_for_its_time() {
        let mut w = watch(Action::Spike);
        w.track_recovery(1_100_000_000, 0.5);
        w.track_recovery(1_200_000_000, 2.0);
        assert_eq!(w.good_since_ns, None);
        w.track_recovery(1_300_000_000, 0.5);
        w.track_recovery(1_599_000_000, 0.5);
        assert_eq!(w.recovered_ns, None);
        w.track_recovery(1_600_000_000, 0.5);
        assert_eq!(w.recovered_ns, Some(1_300_000_000));
    }

    #[test]
    fn an_observation_injects_what_is_due_and_ends_each_window_at_the_next_fault() {
        let p = Profile::load(None, &[]).expect("profile");
        let plan = [
            Planned {
                at_s: 2.0,
                action: Action::Spike,
            },
            Planned {
                at_s: 5.0,
                action: Action::Freeze,
            },
        ];
        let mut obs = Observation::new(&p, &plan);
        assert!(obs.watches[0].is_due(2.0) && !obs.watches[1].is_due(2.0));
        obs.watches[0].mark_injected(1_000, 40.0, Some(12.0), &obs.newest);
        assert!(!obs.watches[0].is_due(3.0));
        assert_eq!(obs.watches[0].last_good_ns, Some(1_000));
        assert_eq!(obs.watches[0].rpm_at_fault, 12.0);
        let o = obs.outcomes(&p, 0, 9_000);
        assert_eq!(o.len(), 2);
        assert_eq!(
            o[1].violations,
            ["never injected: the run ended before its time"]
        );
        let (lo, hi) = obs.soft_deg;
        assert_eq!(soft_limit_breach((lo + hi) / 2.0, obs.soft_deg, 7), None);
        let breach = soft_limit_breach(hi + 1.0, obs.soft_deg, 7).unwrap_or_default();
        assert!(breach.ends_with("at tick 7"), "{breach}");
        obs.on_plant(PlantSample {
            stamp_ns: 2_000,
            knee_deg: hi + 1.0,
            rpm: 3.0,
            tick: 10,
        });
        assert_eq!(
            obs.soft_limit.as_deref(),
            Some(breach.replace("tick 7", "tick 10").as_str())
        );
        assert_eq!(obs.run_t_s, 10.0 * obs.period_s);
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
