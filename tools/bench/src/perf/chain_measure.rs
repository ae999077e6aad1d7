//! The chain's measurement: the peers of each variant, round by round, pooled into figures.

use std::time::Duration;

use polyknee_runtime::rt::{RtConfig, WaitStats};
use serde::Serialize;

use super::PerfError;
use super::chain::{ChainRt, ChainVariant};
use super::group::{GroupOutput, cpu_pct, cpu_pct_stat, measure};
use super::peer::{PeerResult, PeerSpec, Role};
use super::stats::Percentiles;
/// Figures of one variant.
#[derive(Debug, Clone, Serialize)]
pub struct ChainFigures {
    /// The configuration.
    pub variant: ChainVariant,
    /// Encoder periods (recorded ones).
    pub periods: u64,
    /// Motor receive time − encoder publish stamp, µs.
    pub latency: Percentiles,
    /// Its first stage: encoder publish stamp → controller publish stamp (transfer, the
    /// controller's wait and its work), µs.
    pub stage_controller: Percentiles,
    /// Its second stage: controller publish stamp → motor receive, µs.
    pub stage_motor: Percentiles,
    /// Duration of the encoder's publish call (iceoryx2: send and notify; socket: write), µs.
    pub encoder_publish: Percentiles,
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
    /// Largest VmHWM of each process over the rounds: encoder, controller, motor, KiB.
    pub hwm_kib: [u64; 3],
}

/// Builds the peer specs of `v`.
pub(crate) fn specs(
    v: ChainVariant,
    rt: &ChainRt,
    period_ns: u64,
    warmup: u64,
    count: u64,
) -> Vec<PeerSpec> {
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
                    fifo_priority: if v.fifo == 0 {
                        0
                    } else {
                        v.fifo.saturating_sub(step).max(1)
                    },
                    mlockall: rt.mlockall,
                    timer_slack_ns: rt.timer_slack_ns,
                    wait: match (role, rt.encoder_wait) {
                        (Role::Encoder, Some(w)) => w,
                        _ => v.wait,
                    }
                    .kind(),
                    lead_us: match role {
                        Role::Encoder => rt.encoder_lead_us.unwrap_or(rt.lead_us),
                        Role::Motor => rt.motor_lead_us.unwrap_or(rt.lead_us),
                        _ => rt.lead_us,
                    },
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
) -> Result<(Vec<ChainFigures>, Vec<String>), PerfError> {
    if !(1..=10_000).contains(&rate_hz) {
        return Err(PerfError::Args(format!(
            "bench: --rate-hz {rate_hz} is outside 1..=10000 Hz"
        )));
    }
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(PerfError::Args(format!(
            "bench: --seconds {seconds} must be a positive number of seconds"
        )));
    }
    let period_ns = 1_000_000_000 / rate_hz;
    let rounds = rounds.max(1);
    let count = ((seconds * rate_hz as f64) as u64).div_ceil(rounds).max(1);
    let run_for = Duration::from_nanos(period_ns * (count + warmup));
    let mut pools: Vec<Pool> = variants.iter().map(|_| Pool::default()).collect();
    let mut warnings = Vec::new();
    for _ in 0..rounds {
        for (v, pool) in variants.iter().zip(pools.iter_mut()) {
            let out = measure("chain", specs(*v, rt, period_ns, warmup, count), run_for)
                .map_err(|e| e.in_variant(v.label()))?;
            pool.add(&out, count, &mut warnings);
        }
    }
    let figures = variants
        .iter()
        .zip(pools)
        .map(|(v, p)| p.figures(*v))
        .collect();
    Ok((figures, warnings))
}

/// The samples and counters of one variant over its rounds.
#[derive(Default)]
struct Pool {
    lat: Vec<u64>,
    s1: Vec<u64>,
    s2: Vec<u64>,
    publish: Vec<u64>,
    late: Vec<u64>,
    period: Vec<u64>,
    cpu: [u64; 3],
    wall: [u64; 3],
    ticks: u64,
    misses: u64,
    periods: u64,
    wait: [WaitStats; 2],
    hwm: [u64; 3],
}

impl Pool {
    /// Adds one round of `count` periods; new warnings go to `warnings`.
    fn add(&mut self, out: &GroupOutput, count: u64, warnings: &mut Vec<String>) {
        // specs order: motor, controller, encoder
        let (mot, ctl, enc) = (&out.results[0], &out.results[1], &out.results[2]);
        self.lat.extend_from_slice(&out.files[0].latency);
        self.s1.extend_from_slice(&out.files[0].stage1);
        self.s2.extend_from_slice(&out.files[0].stage2);
        self.late.extend_from_slice(&out.files[2].lateness);
        self.publish.extend_from_slice(&out.files[2].publish);
        self.period.extend_from_slice(&out.files[2].period);
        for (i, r) in [enc, ctl, mot].into_iter().enumerate() {
            self.cpu[i] += r.cpu_ns;
            self.wall[i] += r.wall_ns;
            self.ticks += r.cpu_ticks;
            self.hwm[i] = self.hwm[i].max(r.memory.hwm_kib);
            for w in &r.warnings {
                if !warnings.contains(w) {
                    warnings.push(w.clone());
                }
            }
        }
        self.misses += enc.misses;
        self.periods += count;
        for (i, r) in [ctl, mot].into_iter().enumerate() {
            let (a, b) = (&mut self.wait[i], r.wait);
            a.waits += b.waits;
            a.ready_at_once += b.ready_at_once;
            a.ready_in_poll += b.ready_in_poll;
            a.blocked += b.blocked;
            a.woke_late += b.woke_late;
            a.poll_ns += b.poll_ns;
        }
    }

    /// The figures of variant `v`.
    fn figures(mut self, v: ChainVariant) -> ChainFigures {
        let pct = |i: usize| {
            let r = PeerResult {
                cpu_ns: self.cpu[i],
                wall_ns: self.wall[i],
                ..Default::default()
            };
            cpu_pct(&r)
        };
        let each = [pct(0), pct(1), pct(2)];
        let stat = cpu_pct_stat(&PeerResult {
            cpu_ticks: self.ticks,
            wall_ns: self.wall[0],
            ..Default::default()
        });
        ChainFigures {
            variant: v,
            periods: self.periods,
            lost: self.periods.saturating_sub(self.lat.len() as u64),
            latency: Percentiles::of_ns(&mut self.lat),
            stage_controller: Percentiles::of_ns(&mut self.s1),
            stage_motor: Percentiles::of_ns(&mut self.s2),
            encoder_publish: Percentiles::of_ns(&mut self.publish),
            cpu_pct: each.iter().sum(),
            cpu_pct_each: each,
            cpu_pct_stat: stat,
            lateness: Percentiles::of_ns(&mut self.late),
            period_jitter: Percentiles::of_ns(&mut self.period),
            misses: self.misses,
            wait_stats: self.wait,
            hwm_kib: self.hwm,
        }
    }
}

/// The figures as a table.
pub fn chain_table(figs: &[ChainFigures]) -> String {
    let mut s = String::from(
        "| transport, wait, placement, scheduler | periods | latency min / p50 / p99 / p99.9 / max (µs) | enc→ctl / ctl→mot p50 (µs) | lost | CPU enc + ctl + mot = total (% of a core) | encoder lateness p50 / p99 / max (µs) | period jitter p99 (µs) | misses | ctl polled / blocked |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    for f in figs {
        let e = f.cpu_pct_each;
        s += &format!(
            "| {} | {} | {} | {:.1} / {:.1} | {} | {:.1} + {:.1} + {:.1} = {:.1} | {:.1} / {:.1} / {:.0} | {:.1} | {} | {} / {} |\n",
            f.variant.label(),
            f.periods,
            f.latency.row(),
            f.stage_controller.p50_us,
            f.stage_motor.p50_us,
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
