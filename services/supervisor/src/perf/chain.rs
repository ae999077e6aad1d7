//! `polyknee bench chain`: the sensor → actuator chain at 1 kHz in real time — encoder-like
//! publisher (absolute clock) → controller-like relay → motor-like receiver, three processes —
//! over our topics (`polyknee/encoder`, `polyknee/motor/command` in a private domain) and the
//! same three over Unix stream sockets, in the same run, interleaved round by round.
//! Latency = motor receive time − encoder publish stamp (CLOCK_MONOTONIC).

use std::time::Duration;

use polyknee_common::rt::{RtConfig, WaitKind, WaitStats};
use serde::Serialize;

use super::group::{cpu_pct, cpu_pct_stat, measure};
use super::peer::{PeerSpec, Role, Transport};
use super::stats::Percentiles;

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

    fn cpus(self, role: Role) -> Vec<usize> {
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

/// Real-time options of the chain processes.
#[derive(Debug, Clone, clap::Args)]
pub struct ChainRt {
    /// Wait strategy of the three processes.
    #[arg(long, value_enum, default_value = "poll")]
    pub wait: ChainWait,
    /// Poll: wake this long before the expected sample, µs.
    #[arg(long, default_value_t = 30)]
    pub lead_us: u64,
    /// Poll: give up polling this long after the expected time and block, µs.
    #[arg(long, default_value_t = 100)]
    pub poll_us: u64,
    /// Placement of the three processes.
    #[arg(long, value_enum, default_value = "one-cpu")]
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
    /// Also measure every transport × wait × placement × (FIFO off, `--fifo`).
    #[arg(long)]
    pub matrix: bool,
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
        let fifo = if self.fifo == 0 { "normal".to_string() } else { format!("fifo {}", self.fifo) };
        format!(
            "{}, {}, {}, {fifo}",
            self.transport.name(),
            format!("{:?}", self.wait).to_lowercase(),
            format!("{:?}", self.placement).to_lowercase()
        )
    }
}

/// Figures of one variant.
#[derive(Debug, Clone, Serialize)]
pub struct ChainFigures {
    /// The configuration.
    pub variant: ChainVariant,
    /// Encoder periods (recorded ones).
    pub periods: u64,
    /// Motor receive time − encoder publish stamp, µs.
    pub latency: Percentiles,
    /// Recorded periods whose command the motor did not see.
    pub lost: u64,
    /// CPU of encoder + controller + motor over the run, % of one core
    /// (CLOCK_PROCESS_CPUTIME_ID).
    pub cpu_pct: f64,
    /// The same per process: encoder, controller, motor.
    pub cpu_pct_each: [f64; 3],
    /// The same total from `/proc/<pid>/stat` utime + stime (10 ms ticks).
    pub cpu_pct_stat: f64,
    /// Encoder wake-up − due time, µs.
    pub lateness: Percentiles,
    /// |encoder period − nominal|, µs.
    pub period_jitter: Percentiles,
    /// Periods lost because the encoder overran a whole period.
    pub misses: u64,
    /// Wait counters of the controller and the motor.
    pub wait_stats: [WaitStats; 2],
}

/// Builds the peer specs of `v`.
pub(crate) fn specs(v: ChainVariant, rt: &ChainRt, period_ns: u64, warmup: u64, count: u64) -> Vec<PeerSpec> {
    [Role::Motor, Role::Controller, Role::Encoder]
        .into_iter()
        .map(|role| {
            let step = match role {
                Role::Encoder => 0,
                Role::Controller => 1,
                _ => 2,
            };
            PeerSpec {
                role,
                transport: v.transport,
                domain: String::new(),
                dir: Default::default(),
                out: Default::default(),
                period_ns,
                warmup,
                count,
                rt: RtConfig {
                    cpus: v.placement.cpus(role),
                    fifo_priority: if v.fifo == 0 { 0 } else { v.fifo.saturating_sub(step).max(1) },
                    mlockall: rt.mlockall,
                    timer_slack_ns: rt.timer_slack_ns,
                    wait: match v.wait {
                        ChainWait::Block => WaitKind::Block,
                        ChainWait::Poll => WaitKind::SleepThenPoll,
                    },
                    lead_us: rt.lead_us,
                    poll_us: rt.poll_us,
                },
                spin: false,
            }
        })
        .collect()
}

/// Measures `variants` for `seconds` each (split over `rounds`, interleaved); returns their
/// figures and the warnings of the real-time options.
pub fn measure_variants(
    variants: &[ChainVariant],
    rt: &ChainRt,
    rate_hz: u64,
    seconds: f64,
    warmup: u64,
    rounds: u64,
) -> Result<(Vec<ChainFigures>, Vec<String>), String> {
    if !(1..=10_000).contains(&rate_hz) {
        return Err(format!("bench: --rate-hz {rate_hz} is outside 1..=10000 Hz"));
    }
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(format!("bench: --seconds {seconds} must be a positive number of seconds"));
    }
    let period_ns = 1_000_000_000 / rate_hz;
    let rounds = rounds.max(1);
    let count = ((seconds * rate_hz as f64) as u64).div_ceil(rounds).max(1);
    let run_for = Duration::from_nanos(period_ns * (count + warmup));
    #[derive(Default)]
    struct Pool {
        lat: Vec<u64>,
        late: Vec<u64>,
        period: Vec<u64>,
        cpu: [u64; 3],
        wall: [u64; 3],
        ticks: u64,
        misses: u64,
        periods: u64,
        wait: [WaitStats; 2],
    }
    let mut pools: Vec<Pool> = variants.iter().map(|_| Pool::default()).collect();
    let mut warnings = Vec::new();
    for _ in 0..rounds {
        for (v, pool) in variants.iter().zip(pools.iter_mut()) {
            let out = measure("chain", specs(*v, rt, period_ns, warmup, count), run_for)
                .map_err(|e| format!("{}: {e}", v.label()))?;
            // specs order: motor, controller, encoder
            let (mot, ctl, enc) = (&out.results[0], &out.results[1], &out.results[2]);
            pool.lat.extend_from_slice(&out.files[0].latency);
            pool.late.extend_from_slice(&out.files[2].lateness);
            pool.period.extend_from_slice(&out.files[2].period);
            for (i, r) in [enc, ctl, mot].into_iter().enumerate() {
                pool.cpu[i] += r.cpu_ns;
                pool.wall[i] += r.wall_ns;
                pool.ticks += r.cpu_ticks;
                for w in &r.warnings {
                    if !warnings.contains(w) {
                        warnings.push(w.clone());
                    }
                }
            }
            pool.misses += enc.misses;
            pool.periods += count;
            for (i, r) in [ctl, mot].into_iter().enumerate() {
                let (a, b) = (&mut pool.wait[i], r.wait);
                a.waits += b.waits;
                a.ready_at_once += b.ready_at_once;
                a.ready_in_poll += b.ready_in_poll;
                a.blocked += b.blocked;
                a.woke_late += b.woke_late;
                a.poll_ns += b.poll_ns;
            }
        }
    }
    let figures = variants
        .iter()
        .zip(pools)
        .map(|(v, mut p)| {
            let pct = |i: usize| {
                let r = super::peer::PeerResult {
                    cpu_ns: p.cpu[i],
                    wall_ns: p.wall[i],
                    ..Default::default()
                };
                cpu_pct(&r)
            };
            let each = [pct(0), pct(1), pct(2)];
            let stat = cpu_pct_stat(&super::peer::PeerResult {
                cpu_ticks: p.ticks,
                wall_ns: p.wall[0],
                ..Default::default()
            });
            ChainFigures {
                variant: *v,
                periods: p.periods,
                lost: p.periods.saturating_sub(p.lat.len() as u64),
                latency: Percentiles::of_ns(&mut p.lat),
                cpu_pct: each.iter().sum(),
                cpu_pct_each: each,
                cpu_pct_stat: stat,
                lateness: Percentiles::of_ns(&mut p.late),
                period_jitter: Percentiles::of_ns(&mut p.period),
                misses: p.misses,
                wait_stats: p.wait,
            }
        })
        .collect();
    Ok((figures, warnings))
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
pub fn run_chain(a: &ChainArgs) -> Result<ChainReport, String> {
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
        for fifo in [0, a.rt.fifo] {
            for placement in Placement::ALL {
                for transport in [Transport::Ours, Transport::Uds] {
                    for wait in [ChainWait::Block, ChainWait::Poll] {
                        let v = ChainVariant { transport, wait, placement, fifo };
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

/// The figures as a table.
pub fn chain_table(figs: &[ChainFigures]) -> String {
    let mut s = String::from(
        "| transport, wait, placement, scheduler | periods | latency min / p50 / p99 / p99.9 / max (µs) | lost | CPU enc + ctl + mot = total (% of a core) | encoder lateness p50 / p99 / max (µs) | period jitter p99 (µs) | misses | ctl polled / blocked |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    for f in figs {
        let e = f.cpu_pct_each;
        s += &format!(
            "| {} | {} | {} | {} | {:.1} + {:.1} + {:.1} = {:.1} | {:.1} / {:.1} / {:.0} | {:.1} | {} | {} / {} |\n",
            f.variant.label(),
            f.periods,
            f.latency.row(),
            f.lost,
            e[0],
            e[1],
            e[2],
            f.cpu_pct,
            f.lateness.p50_us,
            f.lateness.p99_us,
            f.lateness.max_us,
            f.period_jitter.p99_us,
            f.misses,
            f.wait_stats[0].ready_in_poll + f.wait_stats[0].ready_at_once,
            f.wait_stats[0].blocked
        );
    }
    s
}

/// The report as text: the table, the comparison and the targets of issue #6.
pub fn chain_text(r: &ChainReport) -> String {
    let mut s = chain_table(&r.variants);
    let ok = |b: bool| if b { "met" } else { "NOT met" };
    s += &format!(
        "\nchain ({}): p50 {:.1} µs, p99 {:.1} µs; unix-socket chain (blocking reads): p50 {:.1} µs, p99 {:.1} µs → {:.1}× / {:.1}×\n",
        r.config.label(), r.p50_us, r.p99_us, r.baseline_p50_us, r.baseline_p99_us, r.speedup_p50, r.speedup_p99
    );
    s += &format!("target p50 ≤ 10 µs: {}\n", ok(r.p50_us <= 10.0));
    s += &format!("target p99 ≤ 25 µs: {}\n", ok(r.p99_us <= 25.0));
    s += &format!(
        "target ≥ 2× the socket chain at p50 and p99: {}\n",
        ok(r.speedup_p50 >= 2.0 && r.speedup_p99 >= 2.0)
    );
    s += &format!("target CPU ≤ 10 % of one core: {:.1} % {}\n", r.cpu_pct, ok(r.cpu_pct <= 10.0));
    for w in &r.warnings {
        s += &format!("warning: {w}\n");
    }
    s
}
