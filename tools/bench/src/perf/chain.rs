//! `polyknee bench chain`: the sensor → actuator chain at 1 kHz in real time — encoder-like
//! publisher (absolute clock) → controller-like relay → motor-like receiver, three processes —
//! over our topics (`polyknee/encoder`, `polyknee/motor/command` in a private domain) and the
//! same three over Unix stream sockets, in the same run, interleaved round by round.
//! Latency = motor receive time − encoder publish stamp (CLOCK_MONOTONIC).

use polyknee_runtime::rt::WaitKind;
use serde::Serialize;

use super::PerfError;
pub use super::chain_measure::{ChainFigures, chain_table, measure_variants};
use super::peer::{Role, Transport};

/// Where the three chain processes run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Placement {
    /// All three on CPU 0.
    OneCpu,
    /// Encoder on CPU 0; controller and motor on CPU 1.
    Pair,
    /// Encoder and motor on CPU 0, controller on CPU 1.
    Spread,
    /// Not pinned.
    None,
}

impl Placement {
    /// All placements.
    pub const ALL: [Placement; 4] = [
        Placement::OneCpu,
        Placement::Pair,
        Placement::Spread,
        Placement::None,
    ];

    pub(crate) fn cpus(self, role: Role) -> Vec<usize> {
        match (self, role) {
            (Placement::None, _) => vec![],
            (Placement::OneCpu, _) | (_, Role::Encoder) => vec![0],
            (Placement::Pair, _) | (Placement::Spread, Role::Controller) => vec![1],
            (Placement::Spread, _) => vec![0],
        }
    }
}

/// The wait of the chain processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ChainWait {
    /// Block on the event (iceoryx2) / a blocking read (socket); the encoder sleeps to its due time.
    Block,
    /// Sleep until `lead_us` before the expected sample, then poll (the encoder spins on the
    /// clock for the lead).
    Poll,
}

impl ChainWait {
    pub(crate) fn kind(self) -> WaitKind {
        match self {
            ChainWait::Block => WaitKind::Block,
            ChainWait::Poll => WaitKind::SleepThenPoll,
        }
    }
}

/// Real-time options of the chain processes.
#[derive(Debug, Clone, clap::Args)]
pub struct ChainRt {
    /// Wait strategy of the three processes.
    #[arg(long, value_enum, default_value = "poll")]
    pub wait: ChainWait,
    /// Poll: wake this long before the expected sample, µs.
    #[arg(long, default_value_t = 30)]
    pub lead_us: u64,
    /// Poll: give up polling this long after the expected time and block, µs (polling past
    /// the expected time costs CPU only when the sample is late).
    #[arg(long, default_value_t = 500)]
    pub poll_us: u64,
    /// Placement of the three processes.
    #[arg(long, value_enum, default_value = "spread")]
    pub placement: Placement,
    /// SCHED_FIFO priority of the encoder (controller −1, motor −2); 0: the normal scheduler.
    #[arg(long, default_value_t = 80)]
    pub fifo: u32,
    /// mlockall in each process.
    #[arg(long)]
    pub mlockall: bool,
    /// Timer slack of each process, ns (0: the kernel's).
    #[arg(long, default_value_t = 0)]
    pub timer_slack_ns: u64,
    /// The encoder's clock: `block` sleeps to the due time, `poll` spins for the lead before
    /// it (default: as `--wait`).
    #[arg(long, value_enum)]
    pub encoder_wait: Option<ChainWait>,
    /// Poll: the encoder's lead, µs (default: `--lead-us`).
    #[arg(long)]
    pub encoder_lead_us: Option<u64>,
    /// Poll: the motor's lead, µs (default: `--lead-us`).
    #[arg(long)]
    pub motor_lead_us: Option<u64>,
}

/// `polyknee bench chain` options.
#[derive(Debug, Clone, clap::Args)]
pub struct ChainArgs {
    /// Measured seconds per variant, over all rounds.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Encoder rate, Hz.
    #[arg(long, default_value_t = 1000)]
    pub rate_hz: u64,
    /// Periods not recorded at the start of each round.
    #[arg(long, default_value_t = 500)]
    pub warmup: u64,
    /// Rounds; each runs every variant once.
    #[arg(long, default_value_t = 2)]
    pub rounds: u64,
    /// Real-time options of the measured configuration.
    #[command(flatten)]
    pub rt: ChainRt,
    /// Also measure every transport × wait × placement × scheduler of the `--matrix-*` lists.
    #[arg(long)]
    pub matrix: bool,
    /// `--matrix`: transports.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [Transport::Ours, Transport::Raw, Transport::Uds])]
    pub matrix_transports: Vec<Transport>,
    /// `--matrix`: waits.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [ChainWait::Block, ChainWait::Poll])]
    pub matrix_waits: Vec<ChainWait>,
    /// `--matrix`: placements.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = Placement::ALL)]
    pub matrix_placements: Vec<Placement>,
    /// `--matrix`: SCHED_FIFO priorities of the encoder (0: the normal scheduler); default:
    /// 0 and `--fifo`.
    #[arg(long, value_delimiter = ',')]
    pub matrix_fifos: Vec<u32>,
    /// Print JSON (latencies in µs).
    #[arg(long)]
    pub json: bool,
}

/// One configuration of the chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ChainVariant {
    /// Transport.
    pub transport: Transport,
    /// Wait.
    pub wait: ChainWait,
    /// Placement.
    pub placement: Placement,
    /// SCHED_FIFO priority of the encoder (0: off).
    pub fifo: u32,
}

impl ChainVariant {
    /// One line: `ours, poll, one-cpu, fifo 80`.
    pub fn label(&self) -> String {
        let fifo = if self.fifo == 0 {
            "normal".to_string()
        } else {
            format!("fifo {}", self.fifo)
        };
        format!(
            "{}, {}, {}, {fifo}",
            self.transport.name(),
            format!("{:?}", self.wait).to_lowercase(),
            format!("{:?}", self.placement).to_lowercase()
        )
    }
}

/// The report of `polyknee bench chain`: the measured configuration against the Unix-socket
/// chain (blocking reads) of the same placement and priority, and every variant.
#[derive(Debug, Clone, Serialize)]
pub struct ChainReport {
    /// Chain latency of the configuration, µs: median.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
    /// CPU of its three processes, % of one core.
    pub cpu_pct: f64,
    /// The Unix-socket chain (blocking reads): median, µs.
    pub baseline_p50_us: f64,
    /// 99th percentile, µs.
    pub baseline_p99_us: f64,
    /// 99.9th percentile, µs.
    pub baseline_p999_us: f64,
    /// Maximum, µs.
    pub baseline_max_us: f64,
    /// CPU of its three processes, % of one core.
    pub baseline_cpu_pct: f64,
    /// baseline p50 / p50 (≥ 2 is the target).
    pub speedup_p50: f64,
    /// baseline p99 / p99 (≥ 2 is the target).
    pub speedup_p99: f64,
    /// Encoder period jitter of the configuration, p99, µs.
    pub jitter_p99_us: f64,
    /// Encoder misses of the configuration.
    pub misses: u64,
    /// Commands lost of the configuration.
    pub lost: u64,
    /// The configuration.
    pub config: ChainVariant,
    /// Wake-up lead and polling window, µs.
    pub lead_us: u64,
    /// Polling window past the expected time, µs.
    pub poll_us: u64,
    /// Every variant measured (the first two: configuration and baseline).
    pub variants: Vec<ChainFigures>,
    /// Warnings of the real-time options.
    pub warnings: Vec<String>,
}

/// Runs the chain benchmark.
pub fn run_chain(a: &ChainArgs) -> Result<ChainReport, PerfError> {
    let config = ChainVariant {
        transport: Transport::Ours,
        wait: a.rt.wait,
        placement: a.rt.placement,
        fifo: a.rt.fifo,
    };
    let baseline = ChainVariant {
        transport: Transport::Uds,
        wait: ChainWait::Block,
        ..config
    };
    let mut variants = vec![config, baseline];
    if a.matrix {
        let fifos = if a.matrix_fifos.is_empty() {
            vec![0, a.rt.fifo]
        } else {
            a.matrix_fifos.clone()
        };
        for &fifo in &fifos {
            for &placement in &a.matrix_placements {
                for &transport in &a.matrix_transports {
                    for &wait in &a.matrix_waits {
                        let v = ChainVariant {
                            transport,
                            wait,
                            placement,
                            fifo,
                        };
                        if !variants.contains(&v) {
                            variants.push(v);
                        }
                    }
                }
            }
        }
    }
    let (figs, warnings) =
        measure_variants(&variants, &a.rt, a.rate_hz, a.seconds, a.warmup, a.rounds)?;
    let (c, b) = (&figs[0], &figs[1]);
    Ok(ChainReport {
        p50_us: c.latency.p50_us,
        p99_us: c.latency.p99_us,
        p999_us: c.latency.p999_us,
        max_us: c.latency.max_us,
        cpu_pct: c.cpu_pct,
        baseline_p50_us: b.latency.p50_us,
        baseline_p99_us: b.latency.p99_us,
        baseline_p999_us: b.latency.p999_us,
        baseline_max_us: b.latency.max_us,
        baseline_cpu_pct: b.cpu_pct,
        speedup_p50: b.latency.p50_us / c.latency.p50_us,
        speedup_p99: b.latency.p99_us / c.latency.p99_us,
        jitter_p99_us: c.period_jitter.p99_us,
        misses: c.misses,
        lost: c.lost,
        config,
        lead_us: a.rt.lead_us,
        poll_us: a.rt.poll_us,
        variants: figs,
        warnings,
    })
}

/// The report as text: the table, the comparison and the targets of issue #6.
pub fn chain_text(r: &ChainReport) -> String {
    let mut s = chain_table(&r.variants);
    let ok = |b: bool| if b { "met" } else { "NOT met" };
    s += &format!(
        "\nchain ({}): p50 {:.1} µs, p99 {:.1} µs; unix-socket chain (blocking reads): p50 {:.1} µs, p99 {:.1} µs → {:.1}× / {:.1}×\n",
        r.config.label(),
        r.p50_us,
        r.p99_us,
        r.baseline_p50_us,
        r.baseline_p99_us,
        r.speedup_p50,
        r.speedup_p99
    );
    s += &format!("target p50 ≤ 10 µs: {}\n", ok(r.p50_us <= 10.0));
    s += &format!("target p99 ≤ 25 µs: {}\n", ok(r.p99_us <= 25.0));
    s += &format!(
        "target ≥ 2× the socket chain at p50 and p99: {}\n",
        ok(r.speedup_p50 >= 2.0 && r.speedup_p99 >= 2.0)
    );
    s += &format!(
        "target CPU ≤ 10 % of one core: {:.1} % {}\n",
        r.cpu_pct,
        ok(r.cpu_pct <= 10.0)
    );
    s += &raw_comparison(&r.variants);
    for w in &r.warnings {
        s += &format!("warning: {w}\n");
    }
    s
}

/// Ours against raw iceoryx2 with the same wait, placement and scheduler, for every such pair
/// of `variants`: the ratios at p50 and p99 and the 1.2× target of the poll variants.
pub fn raw_comparison(variants: &[ChainFigures]) -> String {
    let mut s = String::new();
    for ours in variants
        .iter()
        .filter(|f| f.variant.transport == Transport::Ours)
    {
        let twin = ChainVariant {
            transport: Transport::Raw,
            ..ours.variant
        };
        let Some(raw) = variants.iter().find(|f| f.variant == twin) else {
            continue;
        };
        let r50 = ours.latency.p50_us / raw.latency.p50_us;
        let r99 = ours.latency.p99_us / raw.latency.p99_us;
        let verdict = if ours.variant.wait != ChainWait::Poll {
            "(block: not a target)"
        } else if r50 <= 1.2 && r99 <= 1.2 {
            "within 1.2×: met"
        } else {
            "within 1.2×: NOT met"
        };
        s += &format!(
            "ours / raw iceoryx2 ({}): p50 {:.1} / {:.1} µs = {r50:.2}×, p99 {:.1} / {:.1} µs = {r99:.2}× {verdict}\n",
            ours.variant.label(),
            ours.latency.p50_us,
            raw.latency.p50_us,
            ours.latency.p99_us,
            raw.latency.p99_us,
        );
    }
    if !s.is_empty() {
        s.insert(0, '\n');
    }
    s
}
