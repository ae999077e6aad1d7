//! One measurement: a private iceoryx2 domain and directory, the peers of a variant, their
//! results and raw samples; everything removed afterwards.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use super::peer::{PeerResult, PeerSpec, run_group};
use super::stats::read_samples;
use super::{PerfError, file_err};

/// A private domain and directory for one group of peers.
pub(crate) struct Scratch {
    /// iceoryx2 prefix.
    pub domain: String,
    /// Sockets, sample files, logs.
    pub dir: PathBuf,
}

impl Scratch {
    /// A fresh one.
    pub(crate) fn new(tag: &str) -> Result<Self, PerfError> {
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let domain = format!("pkb{}_{n}_{tag}", std::process::id());
        let dir = std::env::temp_dir().join(format!("polyknee-bench-{domain}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).map_err(file_err(&dir))?;
        Ok(Self { domain, dir })
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if let Ok(d) = polyknee_runtime::ipc::Domain::new(&self.domain) {
            d.remove_files();
        }
        if std::env::var_os("POLYKNEE_BENCH_KEEP").is_none() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// What a group returned: each peer's result and the raw sample files it wrote.
pub(crate) struct GroupOutput {
    /// Results, in the order of the specs.
    pub results: Vec<PeerResult>,
    /// `<out>.<kind>` of each peer, read back (empty when the peer wrote none).
    pub files: Vec<Files>,
}

/// Raw samples of one peer, ns.
#[derive(Default)]
pub(crate) struct Files {
    /// Latency (motor: receive − encoder stamp; ping: round trip / 2).
    pub latency: Vec<u64>,
    /// Encoder: wake-up − due.
    pub lateness: Vec<u64>,
    /// Encoder: |period − nominal|.
    pub period: Vec<u64>,
    /// Encoder: duration of the publish call (send and notify / socket write).
    pub publish: Vec<u64>,
    /// Motor: encoder publish stamp → controller publish stamp.
    pub stage1: Vec<u64>,
    /// Motor: controller publish stamp → motor receive.
    pub stage2: Vec<u64>,
}

/// Runs `specs` (their `domain`, `dir` and `out` are filled in here) for up to `run_for`.
pub(crate) fn measure(
    tag: &str,
    mut specs: Vec<PeerSpec>,
    run_for: Duration,
) -> Result<GroupOutput, PerfError> {
    let scratch = Scratch::new(tag)?;
    for (i, s) in specs.iter_mut().enumerate() {
        s.domain = scratch.domain.clone();
        s.dir = scratch.dir.clone();
        s.out = scratch.dir.join(format!("{i}-{:?}", s.role).to_lowercase());
    }
    let results = run_group(&specs, run_for)?;
    let read = |s: &PeerSpec, kind: &str| {
        let mut p = s.out.clone().into_os_string();
        p.push(format!(".{kind}"));
        let p = PathBuf::from(p);
        if p.is_file() {
            read_samples(&p)
        } else {
            Ok(Vec::new())
        }
    };
    let mut files = Vec::new();
    for s in &specs {
        files.push(Files {
            latency: read(s, "latency")?,
            lateness: read(s, "lateness")?,
            period: read(s, "period")?,
            publish: read(s, "publish")?,
            stage1: read(s, "stage1")?,
            stage2: read(s, "stage2")?,
        });
    }
    drop(scratch);
    Ok(GroupOutput { results, files })
}

/// CPU use of a peer over its loop, % of one core.
pub(crate) fn cpu_pct(r: &PeerResult) -> f64 {
    if r.wall_ns == 0 {
        return 0.0;
    }
    r.cpu_ns as f64 / r.wall_ns as f64 * 100.0
}

/// The same from `/proc/<pid>/stat` (clock ticks; coarse: 10 ms a tick).
pub(crate) fn cpu_pct_stat(r: &PeerResult) -> f64 {
    if r.wall_ns == 0 {
        return 0.0;
    }
    let ns = r.cpu_ticks as f64 * 1e9 / super::stats::clock_ticks_per_s() as f64;
    ns / r.wall_ns as f64 * 100.0
}
