//! `polyknee bench hop`: one hop, ping-pong between two processes — our topic helpers vs
//! iceoryx2 used directly vs a Unix stream socket, same payloads (56 B out, 40 B back), same
//! placement, in one run; the rounds interleave the transports so that background load
//! spreads over all of them alike.

use polyknee_runtime::rt::RtConfig;
use serde::Serialize;

use super::PerfError;
use super::group::measure;
use super::peer::{PeerSpec, Role, Transport};
use super::stats::Percentiles;

/// Where the two processes run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum HopPlacement {
    /// Both on CPU 0.
    Same,
    /// Ping on CPU 0, pong on CPU 1.
    Cross,
    /// Not pinned.
    None,
}

impl HopPlacement {
    fn cpus(self, role: Role) -> Vec<usize> {
        match (self, role) {
            (HopPlacement::None, _) => vec![],
            (HopPlacement::Cross, Role::Pong) => vec![1],
            _ => vec![0],
        }
    }
}

/// How the receiving side waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum HopWait {
    /// Block on the event / the socket read.
    Block,
    /// Spin on the input (only across CPUs: two spinners on one CPU starve each other).
    Spin,
}

/// `polyknee bench hop` options.
#[derive(Debug, Clone, clap::Args)]
pub struct HopArgs {
    /// Round trips recorded per variant (over all rounds).
    #[arg(long, default_value_t = 30_000)]
    pub iterations: u64,
    /// Round trips not recorded at the start of each round.
    #[arg(long, default_value_t = 1000)]
    pub warmup: u64,
    /// Rounds; each runs every variant once.
    #[arg(long, default_value_t = 3)]
    pub rounds: u64,
    /// Placements to measure.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [HopPlacement::Same, HopPlacement::Cross])]
    pub placements: Vec<HopPlacement>,
    /// Transports to measure.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [Transport::Ours, Transport::Raw, Transport::Uds])]
    pub transports: Vec<Transport>,
    /// Wait strategies to measure.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [HopWait::Block, HopWait::Spin])]
    pub waits: Vec<HopWait>,
    /// SCHED_FIFO priority of both processes (0: the normal scheduler).
    #[arg(long, default_value_t = 0)]
    pub fifo: u32,
    /// Print JSON (latencies in µs).
    #[arg(long)]
    pub json: bool,
}

/// Figures of one variant.
#[derive(Debug, Clone, Serialize)]
pub struct HopFigures {
    /// Transport.
    pub transport: Transport,
    /// Wait.
    pub wait: HopWait,
    /// Placement.
    pub placement: HopPlacement,
    /// One-way latency = round trip / 2, µs.
    pub latency: Percentiles,
    /// CPU of ping + pong over the run, % of one core.
    pub cpu_pct: f64,
}

/// The report of `polyknee bench hop`.
#[derive(Debug, Clone, Serialize)]
pub struct HopReport {
    /// Every variant measured.
    pub variants: Vec<HopFigures>,
    /// Warnings of the real-time options.
    pub warnings: Vec<String>,
}

/// Runs the hop benchmark.
pub fn run_hop(a: &HopArgs) -> Result<HopReport, PerfError> {
    let mut variants = Vec::new();
    for &p in &a.placements {
        for &w in &a.waits {
            if w == HopWait::Spin && p != HopPlacement::Cross {
                continue;
            }
            for &t in &a.transports {
                variants.push((t, w, p));
            }
        }
    }
    if variants.is_empty() {
        return Err(PerfError::Args(
            "bench hop: nothing to measure (spin is measured across CPUs only: add `--placements cross`)".into(),
        ));
    }
    let rounds = a.rounds.max(1);
    let per_round = a.iterations.div_ceil(rounds).max(1);
    let mut pooled: Vec<(Vec<u64>, u64, u64)> = vec![(Vec::new(), 0, 0); variants.len()];
    let mut warnings = Vec::new();
    for _ in 0..rounds {
        for (i, &(t, w, p)) in variants.iter().enumerate() {
            let spec = |role| PeerSpec {
                role,
                transport: t,
                domain: String::new(),
                dir: Default::default(),
                out: Default::default(),
                period_ns: 0,
                warmup: a.warmup,
                count: per_round,
                rt: RtConfig {
                    cpus: p.cpus(role),
                    fifo_priority: a.fifo,
                    ..RtConfig::default()
                },
                spin: w == HopWait::Spin,
            };
            let specs = vec![spec(Role::Pong), spec(Role::Ping)];
            let run_for = std::time::Duration::from_secs(60);
            let out = measure("hop", specs, run_for)
                .map_err(|e| e.in_variant(format!("{} {w:?} {p:?}", t.name())))?;
            let (lat, cpu, wall) = &mut pooled[i];
            lat.extend_from_slice(&out.files[1].latency);
            for r in &out.results {
                *cpu += r.cpu_ns;
                for w in &r.warnings {
                    if !warnings.contains(w) {
                        warnings.push(w.clone());
                    }
                }
            }
            *wall += out.results[1].wall_ns;
        }
    }
    let variants = variants
        .into_iter()
        .zip(pooled)
        .map(
            |((transport, wait, placement), (mut lat, cpu, wall))| HopFigures {
                transport,
                wait,
                placement,
                latency: Percentiles::of_ns(&mut lat),
                cpu_pct: if wall == 0 {
                    0.0
                } else {
                    cpu as f64 / wall as f64 * 100.0
                },
            },
        )
        .collect();
    Ok(HopReport { variants, warnings })
}

/// The report as a table.
pub fn hop_table(r: &HopReport) -> String {
    let mut s = String::from(
        "one hop, one-way = round trip / 2 (µs); EncoderSample 56 B out, MotorCommand 40 B back\n\
         | placement | wait | transport | samples | min / p50 / p99 / p99.9 / max (µs) | vs unix socket p50 / p99 | CPU (% of a core) |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for f in &r.variants {
        let uds = r.variants.iter().find(|u| {
            u.transport == Transport::Uds && u.wait == f.wait && u.placement == f.placement
        });
        let ratio = uds.map_or("-".to_string(), |u| {
            format!(
                "{:.2}× / {:.2}×",
                f.latency.p50_us / u.latency.p50_us,
                f.latency.p99_us / u.latency.p99_us
            )
        });
        s += &format!(
            "| {:?} | {:?} | {} | {} | {} | {} | {:.0} |\n",
            f.placement,
            f.wait,
            f.transport.name(),
            f.latency.samples,
            f.latency.row(),
            ratio,
            f.cpu_pct
        )
        .to_lowercase();
    }
    for w in &r.warnings {
        s += &format!("warning: {w}\n");
    }
    s
}
