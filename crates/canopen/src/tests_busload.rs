//! Frames per control cycle and bus load at 1 Mbit/s (worst-case bit stuffing), computed from
//! the frame lengths and measured on the simulated bus at 500 Hz and 1 kHz.

use super::frame_bits_worst_case as bits;
use super::host_config::DriveHostConfig;
use super::tests_pair::{MS, Pair};

const BITRATE: f64 = 1.0e6;

#[test]
fn frame_lengths_match_the_notes() {
    // docs/HARDWARE.md, bus schedule: 0 B ≈ 55 µs, 2 B ≈ 75 µs, 6 B ≈ 115 µs, 8 B ≈ 135 µs at 1 Mbit/s
    assert_eq!(
        [bits(0), bits(1), bits(2), bits(6), bits(8)],
        [55, 65, 75, 115, 135]
    );
    // one cycle: RPDO1 (6 B) + SYNC (0 B) + TPDO1 (6 B) + TPDO2 (8 B)
    let cycle = bits(6) + bits(0) + bits(6) + bits(8);
    assert_eq!(cycle, 420);
    let hb = 2.0 * f64::from(bits(1)) / 0.020; // host + drive heartbeat every 20 ms, bit/s
    for (hz, want) in [(500.0, 0.2165), (1000.0, 0.4265)] {
        let load = (f64::from(cycle) * hz + hb) / BITRATE;
        assert!((load - want).abs() < 1e-9, "{hz} Hz: {load}");
    }
}

/// Runs 1 s of Running at `period_ns` and returns (frames per cycle, bus load).
fn measured(cfg: &DriveHostConfig, period_ns: u64) -> (f64, f64) {
    let mut p = Pair::with_period(cfg, period_ns);
    p.host.start(0).unwrap();
    p.run_until_event(2000 * MS, |e| *e == super::host::DriveEvent::Enabled);
    p.host.set_target_rpm(1500.0);
    p.run_ms(100);
    let (t0, from) = (p.now_ns, p.log.len());
    p.run_ms(1000);
    let window = &p.log[from..];
    let total_bits: u32 = window.iter().map(|(_, f)| bits(f.len())).sum();
    let cycles = window.iter().filter(|(_, f)| f.id() == 0x080).count();
    let pdo_frames = window.iter().filter(|(_, f)| f.id() < 0x700).count();
    let secs = (p.now_ns - t0) as f64 * 1e-9;
    (
        pdo_frames as f64 / cycles as f64,
        f64::from(total_bits) / secs / BITRATE,
    )
}

#[test]
fn bus_load_measured_at_500_hz_and_1_khz() {
    let (fpc, load) = measured(&DriveHostConfig::default(), 2 * MS);
    println!(
        "500 Hz: {fpc} frames per cycle (+ heartbeats), bus load {:.2} %",
        100.0 * load
    );
    assert_eq!(fpc, 4.0);
    assert!((load - 0.2165).abs() < 0.002, "500 Hz load {load}");
    let cfg = DriveHostConfig {
        interpolation_period_ms: 1,
        ..DriveHostConfig::default()
    };
    let (fpc, load) = measured(&cfg, MS);
    println!(
        "1 kHz: {fpc} frames per cycle (+ heartbeats), bus load {:.2} %",
        100.0 * load
    );
    assert_eq!(fpc, 4.0);
    assert!((load - 0.4265).abs() < 0.002, "1 kHz load {load}");
}
