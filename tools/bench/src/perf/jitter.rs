//! `polyknee bench jitter`: the encoder clock over a long run (default 10 minutes) with the
//! whole chain running behind it: wake-up lateness, period jitter and deadline misses.

use serde::Serialize;

use super::PerfError;
use super::chain::{ChainFigures, ChainRt, ChainVariant, measure_variants};
use super::peer::Transport;
use super::stats::Percentiles;

/// `polyknee bench jitter` options.
#[derive(Debug, Clone, clap::Args)]
pub struct JitterArgs {
    /// Duration, s.
    #[arg(long, default_value_t = 600.0)]
    pub seconds: f64,
    /// Encoder rate, Hz.
    #[arg(long, default_value_t = 1000)]
    pub rate_hz: u64,
    /// Real-time options.
    #[command(flatten)]
    pub rt: ChainRt,
    /// Print JSON (µs).
    #[arg(long)]
    pub json: bool,
}

/// The report of `polyknee bench jitter`.
#[derive(Debug, Clone, Serialize)]
pub struct JitterReport {
    /// Periods recorded.
    pub periods: u64,
    /// Periods lost because the clock overran a whole period.
    pub misses: u64,
    /// Misses per 100 000 periods.
    pub misses_per_100k: f64,
    /// |period − nominal| p99, µs (the target: ≤ 50 µs).
    pub jitter_p99_us: f64,
    /// |period − nominal|, µs.
    pub period_jitter: Percentiles,
    /// Wake-up − due time, µs.
    pub lateness: Percentiles,
    /// Chain latency and CPU over the same run.
    pub chain: ChainFigures,
    /// Warnings of the real-time options.
    pub warnings: Vec<String>,
}

/// Runs the jitter benchmark.
pub fn run_jitter(a: &JitterArgs) -> Result<JitterReport, PerfError> {
    let v = ChainVariant {
        transport: Transport::Ours,
        wait: a.rt.wait,
        placement: a.rt.placement,
        fifo: a.rt.fifo,
    };
    let (mut figs, warnings) = measure_variants(&[v], &a.rt, a.rate_hz, a.seconds, 500, 1)?;
    let chain = figs
        .pop()
        .ok_or_else(|| PerfError::Protocol("bench jitter: no figures".into()))?;
    Ok(JitterReport {
        periods: chain.periods,
        misses: chain.misses,
        misses_per_100k: chain.misses as f64 * 1e5 / chain.periods.max(1) as f64,
        jitter_p99_us: chain.period_jitter.p99_us,
        period_jitter: chain.period_jitter,
        lateness: chain.lateness,
        chain,
        warnings,
    })
}

/// The report as text.
pub fn jitter_text(r: &JitterReport) -> String {
    let ok = |b: bool| if b { "met" } else { "NOT met" };
    let mut s = format!(
        "encoder clock ({}), {} periods\n  wake-up lateness (µs)  min / p50 / p99 / p99.9 / max  {}\n  period jitter (µs)     min / p50 / p99 / p99.9 / max  {}\n  misses                 {} ({:.2} per 100 000 periods)\n  chain latency (µs)     {}\n  CPU (% of a core)      {:.1}\n",
        r.chain.variant.label(),
        r.periods,
        r.lateness.row(),
        r.period_jitter.row(),
        r.misses,
        r.misses_per_100k,
        r.chain.latency.row(),
        r.chain.cpu_pct
    );
    s += &format!(
        "target jitter p99 ≤ 50 µs: {}\n",
        ok(r.jitter_p99_us <= 50.0)
    );
    s += &format!(
        "target misses ≤ 1 per 100 000: {}\n",
        ok(r.misses_per_100k <= 1.0)
    );
    for w in &r.warnings {
        s += &format!("warning: {w}\n");
    }
    s
}
