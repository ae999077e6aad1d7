//! `polyknee bench`: benchmarks that print their figures (never timing assertions in tests).

use std::time::Duration;

use polyknee_common::canopen::cannelloni::{CannelloniConfig, UdpCannelloni};
use polyknee_common::canopen::device::DriveDeviceConfig;
use polyknee_common::canopen::host_config::DriveHostConfig;
use polyknee_common::clock::{now_ns, sleep_until_ns};
use polyknee_motor::backend::MotorBackend;
use polyknee_motor::epos4::Epos4;
use polyknee_plant_sim::sim_drive::SimDrive;
use serde::Serialize;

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

/// Percentiles of `ns` (sorted in place).
pub fn latency(ns: &mut [u64]) -> Latency {
    ns.sort_unstable();
    let at = |q: f64| {
        if ns.is_empty() {
            f64::NAN
        } else {
            ns[((ns.len() - 1) as f64 * q).round() as usize] as f64 / 1e3
        }
    };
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
pub fn can_loopback(rate_hz: u64, seconds: f64) -> Result<Latency, String> {
    let ports: Vec<u16> = (0..2)
        .map(|_| {
            std::net::UdpSocket::bind("127.0.0.1:0")
                .and_then(|s| s.local_addr())
                .map(|a| a.port())
                .map_err(|e| format!("bench: no free UDP port: {e}"))
        })
        .collect::<Result<_, _>>()?;
    let host_side = CannelloniConfig {
        bind_addr: format!("127.0.0.1:{}", ports[0]),
        peer_addr: format!("127.0.0.1:{}", ports[1]),
    };
    let _drive = SimDrive::spawn(&DriveDeviceConfig::default(), &host_side)?;
    // let its power-on boot-up pass before the host listens (the host resets it anyway)
    std::thread::sleep(Duration::from_millis(100));
    let bus = UdpCannelloni::open(&host_side).map_err(|e| e.to_string())?;
    let period_ns = 1_000_000_000 / rate_hz.max(1);
    let cfg = DriveHostConfig {
        interpolation_period_ms: (period_ns / 1_000_000).clamp(1, 255) as u8,
        ..DriveHostConfig::default()
    };
    let mut host = Epos4::connect(&cfg, bus, period_ns, Duration::from_secs(5))?;
    host.set_lockstep(true); // wait for the TPDO of each SYNC
    let n = (seconds * rate_hz as f64) as usize;
    let mut lat = Vec::with_capacity(n);
    let mut next = now_ns();
    for k in 0..n {
        next += period_ns;
        sleep_until_ns(next);
        let t0 = now_ns();
        let _ = host.apply(
            t0,
            if k % 1000 < 500 { 1000.0 } else { -1000.0 },
            true,
            1e-3,
        );
        lat.push(now_ns() - t0);
    }
    host.shutdown();
    Ok(latency(&mut lat))
}
