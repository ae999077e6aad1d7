//! Helpers for the multi-process tests: find the binaries, give every test its own iceoryx2
//! domain and work directory, and check that nothing is left behind.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

/// Directory holding `polyknee` and the `polyknee-*` service binaries (target/<profile>/).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target dir")
        .to_path_buf();
    for b in [
        "polyknee",
        "polyknee-encoder",
        "polyknee-motor",
        "polyknee-controller",
        "polyknee-planner",
        "polyknee-plant-sim",
    ] {
        assert!(
            dir.join(b).is_file(),
            "`{}` is missing: build the binaries first with `cargo build --workspace --bins` (the README's test command does)",
            dir.join(b).display()
        );
    }
    dir
}

/// A private domain and work directory for one test; checks and removes leftovers on drop.
pub struct TestRun {
    /// iceoryx2 prefix.
    pub domain: String,
    /// Work directory (logs, outputs).
    pub dir: PathBuf,
}

impl TestRun {
    /// A fresh domain named after `tag`.
    pub fn new(tag: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let domain = format!("t{}_{}_{}", std::process::id(), n, tag);
        let dir = std::env::temp_dir().join(format!("polyknee-test-{domain}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create test dir");
        Self { domain, dir }
    }

    /// A `polyknee` command in this test's domain and directory.
    pub fn polyknee(&self) -> Command {
        let mut c = Command::new(bin_dir().join("polyknee"));
        c.env("POLYKNEE_DOMAIN", &self.domain)
            .env("POLYKNEE_RUNS_DIR", self.dir.join("runs"))
            .env("RUST_LOG", "warn")
            .current_dir(env!("CARGO_MANIFEST_DIR").to_string() + "/..");
        c
    }

    /// Starts `polyknee run --quiet --work-dir WORK ARGS…` in the background (real time unless
    /// ARGS say otherwise); stdout discarded, stderr piped for the assertion messages.
    pub fn spawn_run(&self, work: &Path, args: &[&str]) -> std::process::Child {
        self.polyknee()
            .args(["run", "--quiet"])
            .arg("--work-dir")
            .arg(work)
            .args(args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("polyknee run")
    }

    /// A service binary in this test's domain.
    pub fn service(&self, name: &str) -> Command {
        let mut c = Command::new(bin_dir().join(format!("polyknee-{name}")));
        c.env("POLYKNEE_DOMAIN", &self.domain);
        c
    }

    /// Runs `polyknee run --lockstep` with `args`; returns output and the parsed summary.
    pub fn run(&self, args: &[&str]) -> (Output, Option<serde_json::Value>) {
        let summary = self.dir.join(format!("summary-{}.json", uniq()));
        let out = self
            .polyknee()
            .arg("run")
            .arg("--quiet")
            .arg("--work-dir")
            .arg(self.dir.join(format!("work-{}", uniq())))
            .arg("--summary")
            .arg(&summary)
            .args(args)
            .output()
            .expect("start polyknee");
        let json = std::fs::read_to_string(&summary)
            .ok()
            .and_then(|s| serde_json::from_str(&s).ok());
        (out, json)
    }

    /// Files of this domain left in /dev/shm or its iceoryx2 root.
    pub fn leftovers(&self) -> Vec<PathBuf> {
        polyknee_common::ipc::Domain::new(&self.domain)
            .expect("domain")
            .files()
    }
}

fn uniq() -> u32 {
    static N: AtomicU32 = AtomicU32::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}

impl Drop for TestRun {
    fn drop(&mut self) {
        if let Ok(d) = polyknee_common::ipc::Domain::new(&self.domain) {
            d.remove_files();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// `stdout + stderr` of a finished command, for assertion messages.
pub fn text(out: &Output) -> String {
    format!(
        "status {}\n--- stdout\n{}\n--- stderr\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// The pid of `service` of a run whose work directory is `work` (its `<service>.pid` file),
/// waiting up to 20 s for the graph to start it.
pub fn wait_for_pid(work: &std::path::Path, service: &str) -> u32 {
    let pid_file = work.join(format!("{service}.pid"));
    let t0 = std::time::Instant::now();
    loop {
        if let Some(pid) = std::fs::read_to_string(&pid_file)
            .ok()
            .and_then(|s| s.trim().parse().ok())
        {
            return pid;
        }
        assert!(
            t0.elapsed() < std::time::Duration::from_secs(20),
            "no pid file {}",
            pid_file.display()
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Sends `sig` to `pid` (a process this test started).
pub fn signal(pid: u32, sig: i32) {
    unsafe extern "C" {
        fn kill(pid: i32, sig: i32) -> i32;
    }
    // SAFETY: kill(2) on a process of our own test run.
    unsafe { kill(pid as i32, sig) };
}

/// The rows of a `--csv` file as numbers (header skipped; unparsable fields are NaN).
pub fn read_csv(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .expect("csv")
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect()
}
