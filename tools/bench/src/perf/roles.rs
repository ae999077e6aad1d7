//! Inside a helper process: apply the real-time options, then play the role of its spec.

use polyknee_runtime::clock::now_ns;
use polyknee_runtime::rt;

use super::PerfError;
use super::peer::{PeerResult, PeerSpec, Role};
use super::stats::{process_cpu_ns, stat_cpu_ticks};

/// Runs `spec` in this process and returns what it measured.
pub(crate) fn run(spec: &PeerSpec) -> Result<PeerResult, PerfError> {
    let who = format!("bench {}", format!("{:?}", spec.role).to_lowercase());
    let warnings = rt::apply(&spec.rt, &who);
    for w in &warnings {
        eprintln!("{w}");
    }
    let mut r = match spec.role {
        Role::Encoder | Role::Controller | Role::Motor => super::chain_roles::run(spec)?,
        Role::Ping | Role::Pong => super::hop_roles::run(spec)?,
    };
    r.warnings = warnings;
    r.memory = super::stats::memory(std::process::id()).unwrap_or_default();
    Ok(r)
}

/// Wall and CPU time of the measured loop.
pub(crate) struct Meter {
    t0_ns: u64,
    cpu0_ns: u64,
    ticks0: u64,
}

impl Meter {
    /// Starts measuring now.
    pub(crate) fn start() -> Self {
        Self {
            t0_ns: now_ns(),
            cpu0_ns: process_cpu_ns(),
            ticks0: stat_cpu_ticks("self").unwrap_or(0),
        }
    }

    /// A result with the wall and CPU time since [`Meter::start`].
    pub(crate) fn finish(&self) -> PeerResult {
        PeerResult {
            wall_ns: now_ns().saturating_sub(self.t0_ns),
            cpu_ns: process_cpu_ns().saturating_sub(self.cpu0_ns),
            cpu_ticks: stat_cpu_ticks("self")
                .unwrap_or(0)
                .saturating_sub(self.ticks0),
            ..PeerResult::default()
        }
    }
}

/// `<out>.<kind>`.
pub(crate) fn out_file(spec: &PeerSpec, kind: &str) -> std::path::PathBuf {
    let mut p = spec.out.clone().into_os_string();
    p.push(format!(".{kind}"));
    p.into()
}
