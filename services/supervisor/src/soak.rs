//! `polyknee soak`: a long real-time run with recording that shows nothing drifts — deadline
//! misses per million samples, the resident memory of every process at the start and the end,
//! the recording complete (every tick of every per-tick topic present once) and the tracking
//! error of the first and the last window — optionally with the machine under load from CPU-hog
//! threads of our own (`--stress N`).
//!
//! The run is `polyknee run`'s ([`crate::run::run`]); a sampler thread reads `VmRSS` from
//! `/proc/<pid>/status` of every service (pid files in the work directory) and of the
//! supervisor every [`RSS_EVERY_S`]; the recording is read back afterwards with the recorder's
//! reader, so a cut or missing file is a finding, not a crash.

pub mod ledger;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use polyknee_common::msg::{EncoderSample, MotorCommand, MotorState, PlantState, ReferenceSample};
use polyknee_common::profile::Profile;
use polyknee_common::topics;
use polyknee_recorder::reader::{RawMessage, decode, visit_recording};
use serde::Serialize;

use ledger::{ErrorWindow, TickFigures, TickLedger, WindowFigures};

/// How often the sampler reads every process's resident memory, s.
pub const RSS_EVERY_S: f64 = 10.0;

/// What a soak is asked to do.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    /// The validated profile (rate and duration already applied).
    pub profile: Profile,
    /// CPU-hog threads running for the whole run (0: none).
    pub stress_threads: usize,
    /// Length of the tracking windows at the start (after `run.settle_s`) and the end, s.
    pub window_s: f64,
    /// Where the work directory and the recording go (kept).
    pub dir: PathBuf,
    /// Draw `polyknee run`'s progress line.
    pub progress: bool,
}

/// Resident memory of one process over the run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProcessMemory {
    /// Service name, or `supervisor`.
    pub process: String,
    /// Pid at the first sample.
    pub pid_start: u32,
    /// Pid at the last sample (another pid: the service was restarted).
    pub pid_end: u32,
    /// VmRSS at the first sample, KiB.
    pub rss_start_kib: u64,
    /// VmRSS at the last sample, KiB.
    pub rss_end_kib: u64,
    /// Largest VmRSS sampled, KiB.
    pub rss_max_kib: u64,
    /// Samples taken.
    pub samples: usize,
}

/// Deadline misses of one service.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ServiceMisses {
    /// Service.
    pub service: String,
    /// Input samples it took (over its subscribed topics).
    pub samples: u64,
    /// Deadlines that passed without a sample.
    pub misses: u64,
    /// `misses / samples · 10⁶`.
    pub misses_per_million: f64,
}

/// What the recording holds of one topic.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TopicFigures {
    /// By sequence number (`header.seq`, per publisher from 0): a hole is a sample published
    /// but not recorded.
    pub seq: TickFigures,
    /// By control tick over the run: a hole is a tick the publisher skipped (it was late by
    /// a whole period, a deadline miss) or published before the recorder subscribed.
    pub ticks: TickFigures,
}

/// Everything a soak measured.
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    /// Profile name.
    pub profile: String,
    /// Control rate, Hz.
    pub rate_hz: u64,
    /// Run length asked for, s.
    pub duration_s: f64,
    /// CPU-hog threads.
    pub stress_threads: usize,
    /// Wall time of the run, s.
    pub wall_s: f64,
    /// Per service.
    pub misses: Vec<ServiceMisses>,
    /// All services: misses per million input samples.
    pub misses_per_million: f64,
    /// Per process, start to end.
    pub memory: Vec<ProcessMemory>,
    /// The recording's files.
    pub recording_files: Vec<PathBuf>,
    /// Their size, bytes.
    pub recording_bytes: u64,
    /// A file of it was cut (read up to the damage).
    pub recording_truncated: bool,
    /// Per per-tick topic: its ticks and its sequence numbers in the recording.
    pub topics: BTreeMap<String, TopicFigures>,
    /// Every sample published on those topics is in the recording once: no hole and no repeat
    /// in any publisher's sequence numbers, no file cut.
    pub recording_complete: bool,
    /// Tracking at the start (after the settle time).
    pub tracking_start: WindowFigures,
    /// Tracking at the end.
    pub tracking_end: WindowFigures,
    /// `polyknee run`'s whole-run figures.
    pub max_abs_true_error_deg: f64,
    /// RMS of the same, degrees.
    pub rms_true_error_deg: f64,
    /// Restarts per service (0 expected).
    pub restarts_by_service: BTreeMap<String, u64>,
    /// Motor guard interventions (holds, rejected commands).
    pub rejected_commands: u64,
    /// Faults per service.
    pub faults_by_service: BTreeMap<String, u64>,
    /// The motor confirmed its hold after STOP.
    pub shutdown_hold_confirmed: bool,
}

/// Why a soak could not run or be read back.
#[derive(Debug, thiserror::Error)]
pub enum SoakError {
    /// The run failed.
    #[error("soak: the run failed: {0}")]
    Run(#[from] crate::run::RunError),
    /// The directory could not be made.
    #[error("soak: cannot create `{}`: {source}; choose another with --dir", path.display())]
    Dir {
        /// The directory.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The recording could not be read at all.
    #[error("soak: the recording `{}` cannot be read: {source}", path.display())]
    Recording {
        /// The file.
        path: PathBuf,
        /// Why (boxed: the reader's error is large).
        source: Box<polyknee_recorder::RecorderError>,
    },
}

/// Runs the soak of `opts`.
pub fn soak(opts: &SoakOptions) -> Result<SoakReport, SoakError> {
    let dir_err = |source| SoakError::Dir {
        path: opts.dir.clone(),
        source,
    };
    std::fs::create_dir_all(&opts.dir).map_err(dir_err)?;
    let work = opts.dir.join("work");
    // the pid files of an earlier soak in the same directory would be sampled as this one's
    let _ = std::fs::remove_dir_all(&work);
    let mcap = opts.dir.join("soak.mcap");
    for p in polyknee_recorder::split::parts_of(&mcap) {
        let _ = std::fs::remove_file(p);
    }
    let stop = Arc::new(AtomicBool::new(false));
    let hogs = hogs(opts.stress_threads, &stop);
    // the sampler paces itself on this channel: it wakes at once when the run ends
    let (end_tx, end_rx) = std::sync::mpsc::channel::<()>();
    let sampler = {
        let work = work.clone();
        std::thread::spawn(move || sample_memory(&work, &end_rx))
    };
    let run = crate::run::run(&crate::run::RunOptions {
        profile: opts.profile.clone(),
        work_dir: work,
        progress: opts.progress,
        record: Some(mcap.clone()),
        csv: None,
        keep_rows: false,
    });
    stop.store(true, Ordering::SeqCst);
    drop(end_tx);
    for h in hogs {
        let _ = h.join();
    }
    let memory = sampler.join().unwrap_or_default();
    let out = run?;
    let s = &out.summary;
    let misses = misses_by_service(s);
    let all = misses
        .iter()
        .fold((0, 0), |(m, n), s| (m + s.misses, n + s.samples));
    let rec = read_back(&opts.profile, &mcap, opts.window_s)?;
    Ok(SoakReport {
        profile: s.profile.clone(),
        rate_hz: opts.profile.run.rate_hz,
        duration_s: opts.profile.run.duration_s,
        stress_threads: opts.stress_threads,
        wall_s: s.wall_s,
        misses_per_million: per_million(all.0, all.1),
        misses,
        memory,
        recording_complete: rec.topics.values().all(|t| t.seq.complete()) && !rec.truncated,
        recording_files: rec.files,
        recording_bytes: rec.bytes,
        recording_truncated: rec.truncated,
        topics: rec.topics,
        tracking_start: rec.start,
        tracking_end: rec.end,
        max_abs_true_error_deg: s.max_abs_true_error_deg,
        rms_true_error_deg: s.rms_true_error_deg,
        restarts_by_service: s.restarts_by_service.clone(),
        rejected_commands: s.rejected_commands,
        faults_by_service: s.faults_by_service.clone(),
        shutdown_hold_confirmed: s.shutdown_hold_confirmed,
    })
}

/// The deadline misses of each service of `s` over the samples its inputs took.
fn misses_by_service(s: &crate::record::Summary) -> Vec<ServiceMisses> {
    s.deadline_misses_by_service
        .iter()
        .map(|(service, &m)| {
            let samples: u64 = s
                .inputs
                .iter()
                .filter(|i| &i.service == service)
                .map(|i| i.samples)
                .sum();
            ServiceMisses {
                service: service.clone(),
                samples,
                misses: m,
                misses_per_million: per_million(m, samples),
            }
        })
        .collect()
}

fn per_million(m: u64, n: u64) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        m as f64 / n as f64 * 1e6
    }
}

/// `n` CPU-hog threads, spinning until `stop`.
fn hogs(n: usize, stop: &Arc<AtomicBool>) -> Vec<std::thread::JoinHandle<()>> {
    (0..n)
        .map(|_| {
            let stop = Arc::clone(stop);
            std::thread::spawn(move || hog(&stop))
        })
        .collect()
}

/// One CPU-hog thread: spins until `stop`.
fn hog(stop: &AtomicBool) {
    let mut x = 0u64;
    while !stop.load(Ordering::Relaxed) {
        for _ in 0..100_000 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
    }
}

/// VmRSS of `pid`, KiB (`None`: gone or unreadable).
pub fn rss_kib(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Samples every process's memory every [`RSS_EVERY_S`] until `stop` (the first sample once
/// every service's pid file is there, or after 20 s); the bridge too when the profile runs it.
fn sample_memory(work: &Path, end: &std::sync::mpsc::Receiver<()>) -> Vec<ProcessMemory> {
    // `true` once the run has ended (the sender dropped); otherwise waits `d` first
    let ended = |d: Duration| {
        matches!(
            end.recv_timeout(d),
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) | Ok(())
        )
    };
    use polyknee_common::msg::ServiceId;
    let names: Vec<&str> = ServiceId::ALL.iter().map(|s| s.name()).collect();
    let optional: Vec<&str> = ServiceId::OPTIONAL.iter().map(|s| s.name()).collect();
    let pid_of = |name: &str| -> Option<u32> {
        if name == "supervisor" {
            return Some(std::process::id());
        }
        std::fs::read_to_string(work.join(format!("{name}.pid")))
            .ok()?
            .trim()
            .parse()
            .ok()
    };
    let t0 = Instant::now();
    let mut over = false;
    while names.iter().any(|n| pid_of(n).and_then(rss_kib).is_none())
        && t0.elapsed() < Duration::from_secs(20)
    {
        if ended(Duration::from_millis(100)) {
            over = true;
            break;
        }
    }
    let mut mem: BTreeMap<String, ProcessMemory> = BTreeMap::new();
    let mut next = Instant::now();
    while !over {
        if Instant::now() >= next {
            next += Duration::from_secs_f64(RSS_EVERY_S);
            for name in names.iter().chain(&optional).copied().chain(["supervisor"]) {
                let Some(pid) = pid_of(name) else { continue };
                let Some(rss) = rss_kib(pid) else { continue };
                let e = mem.entry(name.to_string()).or_insert(ProcessMemory {
                    process: name.to_string(),
                    pid_start: pid,
                    pid_end: pid,
                    rss_start_kib: rss,
                    rss_end_kib: rss,
                    rss_max_kib: rss,
                    samples: 0,
                });
                e.pid_end = pid;
                e.rss_end_kib = rss;
                e.rss_max_kib = e.rss_max_kib.max(rss);
                e.samples += 1;
            }
        }
        over = ended(Duration::from_millis(100));
    }
    mem.into_values().collect()
}

/// What the recording held.
struct ReadBack {
    files: Vec<PathBuf>,
    bytes: u64,
    truncated: bool,
    topics: BTreeMap<String, TopicFigures>,
    start: WindowFigures,
    end: WindowFigures,
}

/// Reads the recording `first` (and its split parts) back: the tick ledger of every per-tick
/// topic and the tracking of the first and last `window_s`.
fn read_back(profile: &Profile, first: &Path, window_s: f64) -> Result<ReadBack, SoakError> {
    let mut tally = Tally::new(profile, window_s);
    let files = polyknee_recorder::split::parts_of(first);
    let (mut bytes, mut truncated) = (0, false);
    for f in &files {
        bytes += std::fs::metadata(f).map(|m| m.len()).unwrap_or(0);
        let outline = visit_recording(f, |m: RawMessage<'_>| tally.take(&m)).map_err(|source| {
            SoakError::Recording {
                path: f.clone(),
                source: Box::new(source),
            }
        })?;
        truncated |= outline.truncated;
    }
    let period_s = profile.run.period_s();
    Ok(ReadBack {
        files,
        bytes,
        truncated,
        topics: tally.topic_figures(),
        start: tally.start.figures(period_s),
        end: tally.end.figures(period_s),
    })
}

/// What the read-back counts: the tracking error at the start and at the end, and per data
/// topic the ledgers of its sequence numbers and ticks.
struct Tally {
    start: ErrorWindow,
    end: ErrorWindow,
    ledgers: BTreeMap<&'static str, (TickLedger, TickLedger)>,
}

impl Tally {
    fn new(profile: &Profile, window_s: f64) -> Self {
        let rate = profile.run.rate_hz as f64;
        let ticks = (profile.run.duration_s * rate).round() as u64;
        let w = (window_s * rate).round() as u64;
        let settle = (profile.run.settle_s * rate).round() as u64;
        let start_from = settle.min(ticks.saturating_sub(w));
        let names = [
            topics::ENCODER.name,
            topics::REFERENCE.name,
            topics::MOTOR_COMMAND.name,
            topics::MOTOR_STATE.name,
            topics::PLANT_STATE.name,
        ];
        // a publisher's sequence numbers: one per tick, the motor's state a few more (it also
        // reports while it holds); a number beyond this bound is counted, not stored
        let seq_bound = ticks.saturating_mul(4).saturating_add(1024);
        Self {
            start: ErrorWindow::new(start_from, (start_from + w).min(ticks)),
            end: ErrorWindow::new(ticks.saturating_sub(w), ticks),
            ledgers: names
                .iter()
                .map(|n| (*n, (TickLedger::new(seq_bound), TickLedger::new(ticks))))
                .collect(),
        }
    }

    /// Counts one recorded message.
    fn take(&mut self, m: &RawMessage<'_>) -> Result<(), polyknee_recorder::RecorderError> {
        let topic = m.channel.topic.as_str();
        let (start, end) = (&mut self.start, &mut self.end);
        let h = match topic {
            t if t == topics::ENCODER.name => {
                let s: EncoderSample = decode(m)?;
                start.measured_knee(s.header.tick, s.knee_deg);
                end.measured_knee(s.header.tick, s.knee_deg);
                s.header
            }
            t if t == topics::REFERENCE.name => {
                let s: ReferenceSample = decode(m)?;
                start.reference(s.header.tick, s.knee_deg);
                end.reference(s.header.tick, s.knee_deg);
                s.header
            }
            t if t == topics::PLANT_STATE.name => {
                let s: PlantState = decode(m)?;
                start.true_knee(s.header.tick, s.knee_deg);
                end.true_knee(s.header.tick, s.knee_deg);
                s.header
            }
            t if t == topics::MOTOR_COMMAND.name => decode::<MotorCommand>(m)?.header,
            t if t == topics::MOTOR_STATE.name => decode::<MotorState>(m)?.header,
            _ => return Ok(()),
        };
        if let Some((seq, tick)) = self.ledgers.get_mut(topic) {
            seq.push(h.seq);
            tick.push(h.tick);
        }
        Ok(())
    }

    /// Per topic: its sequence numbers up to the last one seen, and its ticks.
    fn topic_figures(&self) -> BTreeMap<String, TopicFigures> {
        self.ledgers
            .iter()
            .map(|(k, (seq, tick))| {
                let last = seq.figures_upto(0).last_tick;
                let seq = seq.figures_upto(last.map_or(0, |q| q.saturating_add(1)));
                (
                    k.to_string(),
                    TopicFigures {
                        seq,
                        ticks: tick.figures(),
                    },
                )
            })
            .collect()
    }
}

/// The report as a text table.
pub fn table(r: &SoakReport) -> String {
    let mut s = format!(
        "soak: {} at {} Hz for {:.0} s ({:.0} s wall), {} CPU-hog threads\n",
        r.profile, r.rate_hz, r.duration_s, r.wall_s, r.stress_threads
    );
    s.push_str(&format!(
        "deadline misses: {:.2} per million input samples\n",
        r.misses_per_million
    ));
    for m in &r.misses {
        s.push_str(&format!(
            "  {:<11} {:>10} samples {:>6} misses  {:>8.2} per million\n",
            m.service, m.samples, m.misses, m.misses_per_million
        ));
    }
    s.push_str("resident memory (VmRSS), KiB: start → end (max), samples\n");
    for m in &r.memory {
        let restarted = if m.pid_start != m.pid_end {
            " (restarted)"
        } else {
            ""
        };
        s.push_str(&format!(
            "  {:<11} {:>7} → {:>7} ({:>7}), {}{restarted}\n",
            m.process, m.rss_start_kib, m.rss_end_kib, m.rss_max_kib, m.samples
        ));
    }
    s.push_str(&format!(
        "recording: {} file(s), {:.1} MB, {}{}\n",
        r.recording_files.len(),
        r.recording_bytes as f64 / 1e6,
        if r.recording_complete {
            "complete: every published sample once"
        } else {
            "INCOMPLETE"
        },
        if r.recording_truncated { ", cut" } else { "" }
    ));
    s.push_str("  topic: messages; samples not recorded (seq holes), repeated; ticks skipped by the publisher\n");
    for (t, f) in &r.topics {
        s.push_str(&format!(
            "  {:<24} {:>9}; {} lost, {} repeated; {} ticks skipped{}\n",
            t,
            f.seq.messages,
            f.seq.missing,
            f.seq.duplicates + f.seq.beyond,
            f.ticks.missing,
            if f.ticks.gaps.is_empty() {
                String::new()
            } else {
                format!(" (first: {:?})", f.ticks.gaps)
            }
        ));
    }
    for (name, w) in [("start", &r.tracking_start), ("end", &r.tracking_end)] {
        s.push_str(&format!(
            "tracking {name:<5} {:>7.1}–{:<7.1} s: true max {:.3}° RMS {:.4}°, measured max {:.3}° RMS {:.4}°\n",
            w.from_s,
            w.to_s,
            w.max_true_error_deg,
            w.rms_true_error_deg,
            w.max_error_deg,
            w.rms_error_deg
        ));
    }
    s.push_str(&format!(
        "restarts {:?}, guard interventions {}, faults {:?}, hold at stop {}\n",
        r.restarts_by_service,
        r.rejected_commands,
        r.faults_by_service,
        if r.shutdown_hold_confirmed {
            "confirmed"
        } else {
            "NOT confirmed"
        }
    ));
    s
}
