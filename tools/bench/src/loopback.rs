//! `polyknee bench can-loopback`: the motor service's EPOS4 driver against the simulated EPOS4
//! over cannelloni on 127.0.0.1, RPDO sent → TPDO received.

use std::time::Duration;

use polyknee_common::canopen::cannelloni::CannelloniConfig;
use polyknee_common::canopen::device::DriveDeviceConfig;
use polyknee_common::canopen::host_config::DriveHostConfig;
use polyknee_common::stats::percentile;
use polyknee_drive::backend::MotorBackend;
use polyknee_drive::epos4::Epos4;
use polyknee_drive::sim_drive::SimDrive;
use polyknee_runtime::clock::{now_ns, sleep_until_ns};
use polyknee_transport::cannelloni::UdpCannelloni;
use serde::Serialize;

use crate::BenchError;

/// Latency percentiles, µs.
#[derive(Debug, Clone, Serialize)]
pub struct Latency {
    /// Samples.
    pub samples: usize,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
}

/// Percentiles of `ns` (sorted in place), nearest rank
/// ([`polyknee_common::stats::percentile`]); NaN when empty.
pub fn latency(ns: &mut [u64]) -> Latency {
    ns.sort_unstable();
    let at = |q: f64| percentile(ns, q).map_or(f64::NAN, |v| v as f64 / 1e3);
    Latency {
        samples: ns.len(),
        p50_us: at(0.5),
        p99_us: at(0.99),
        p999_us: at(0.999),
        max_us: at(1.0),
    }
}

/// The cannelloni loopback: the motor service's EPOS4 driver against the simulated EPOS4 on
/// two UDP sockets of 127.0.0.1 (its serving thread, as in plant-sim), one RPDO + SYNC per
/// period at `rate_hz`; measures RPDO sent → TPDO received.
pub fn can_loopback(rate_hz: u64, seconds: f64) -> Result<Latency, BenchError> {
    let ports: Vec<u16> = (0..2)
        .map(|_| {
            std::net::UdpSocket::bind("127.0.0.1:0")
                .and_then(|s| s.local_addr())
                .map(|a| a.port())
                .map_err(|source| BenchError::Io {
                    what: "no free UDP port".into(),
                    source,
                })
        })
        .collect::<Result<_, _>>()?;
    let host_side = CannelloniConfig {
        bind_addr: format!("127.0.0.1:{}", ports[0]),
        peer_addr: format!("127.0.0.1:{}", ports[1]),
    };
    let _drive = SimDrive::spawn(&DriveDeviceConfig::default(), &host_side, false)
        .map_err(|e| BenchError::Drive(e.to_string()))?;
    // let its power-on boot-up pass before the host listens (the host resets it anyway)
    std::thread::sleep(Duration::from_millis(100));
    let bus = UdpCannelloni::open(&host_side).map_err(|e| BenchError::Drive(e.to_string()))?;
    let period_ns = 1_000_000_000 / rate_hz.max(1);
    let cfg = DriveHostConfig {
        interpolation_period_ms: (period_ns / 1_000_000).clamp(1, 255) as u8,
        ..DriveHostConfig::default()
    };
    let sensing = polyknee_common::sensing::SensingConfig::default();
    let mut host = Epos4::connect(&cfg, &sensing, bus, period_ns, Duration::from_secs(5))
        .map_err(|e| BenchError::Drive(e.to_string()))?;
    host.set_lockstep(true); // each period's answer is the TPDO1 and TPDO2 of its SYNC
    let n = (seconds * rate_hz as f64) as usize;
    let mut lat = Vec::with_capacity(n);
    let mut next = now_ns();
    for k in 0..n {
        next += period_ns;
        sleep_until_ns(next);
        let t0 = now_ns();
        let rpm = if k % 1000 < 500 { 1000.0 } else { -1000.0 };
        if host.apply(t0, rpm, true, 1e-3).is_none() {
            // the TPDO of this SYNC (the EPOS4 gives up after its answer wait)
            while host.poll_answer().is_none() {
                host.wait_link(Duration::from_millis(1));
            }
        }
        lat.push(now_ns() - t0);
    }
    host.shutdown();
    Ok(latency(&mut lat))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_is_the_nearest_rank_of_the_samples() {
        // the p99 of 1..=1000 µs is 990 µs (nearest rank), as in perf's Percentiles
        let mut ns: Vec<u64> = (1..=1000u64).rev().map(|i| i * 1000).collect();
        let l = latency(&mut ns);
        assert_eq!(l.samples, 1000);
        assert_eq!(
            (l.p50_us, l.p99_us, l.p999_us, l.max_us),
            (500.0, 990.0, 999.0, 1000.0)
        );
        let p = crate::perf::stats::Percentiles::of_ns(&mut ns);
        assert_eq!(
            (p.p50_us, p.p99_us, p.p999_us),
            (l.p50_us, l.p99_us, l.p999_us)
        );
        assert!(latency(&mut []).p50_us.is_nan());
    }
}
