//! Closed-loop tests on a simple test plant written here (not the project's hydraulic model):
//! 2nd-order motor (ω = 2π·20 rad/s, ζ = 0.8, 60 000 rpm/s, ±5000 rpm), rod speed = G·ω with
//! the A1/A2 asymmetry and a 3 % leakage loss, rod quantised to 0.15 mm, ZOH at the control rate.
//! Reference: the paper's 0.1 Hz knee sine 10°→70°, rod 139.05 → 38.9 mm.

use super::*;

const TOP_MM: f64 = 139.05;
const BOTTOM_MM: f64 = 38.9;
const FREQ_HZ: f64 = 0.1;
const QUANT_MM: f64 = 0.15;
const LEAK: f64 = 0.03;

/// The test plant (independent of the controller's code: own integrator, own gains).
struct Plant {
    x_mm: f64,
    w_rpm: f64,
    wd_rpm_s: f64,
}

impl Plant {
    fn advance(&mut self, u_rpm: f64, dt_s: f64) {
        let wm = 2.0 * std::f64::consts::PI * 20.0;
        let (zeta, amax, wmax) = (0.8, 60_000.0, 5000.0);
        let g_ext = 800.0 / 6.0 / 60.0 / (std::f64::consts::PI * 100.0);
        let g_ret = 800.0 / 6.0 / 60.0 / (std::f64::consts::PI * 75.0);
        let u = u_rpm.clamp(-wmax, wmax);
        let n = 100;
        let h = dt_s / n as f64;
        for _ in 0..n {
            // semi-implicit Euler, accel and speed limits
            let acc = wm * wm * (u - self.w_rpm) - 2.0 * zeta * wm * self.wd_rpm_s;
            self.wd_rpm_s = (self.wd_rpm_s + h * acc).clamp(-amax, amax);
            self.w_rpm = (self.w_rpm + h * self.wd_rpm_s).clamp(-wmax, wmax);
            let g = if self.w_rpm >= 0.0 { g_ext } else { g_ret };
            self.x_mm += h * (1.0 - LEAK) * g * self.w_rpm;
        }
    }

    fn measure(&self) -> f64 {
        (self.x_mm / QUANT_MM).round() * QUANT_MM
    }
}

fn sine(t: f64) -> RodReference {
    let mid = 0.5 * (TOP_MM + BOTTOM_MM);
    let amp = 0.5 * (TOP_MM - BOTTOM_MM);
    let w = 2.0 * std::f64::consts::PI * FREQ_HZ;
    let (s, c) = (w * t).sin_cos();
    RodReference {
        rod_mm: mid + amp * c,
        rod_mm_s: -amp * w * s,
        rod_mm_s2: -amp * w * w * c,
        rod_mm_s3: amp * w * w * w * s,
    }
}

#[derive(Debug)]
struct Stats {
    max_err_mm: f64,
    rms_err_mm: f64,
    saturated_steps: usize,
    max_du_rpm: f64,
}

/// Runs the sine for 30 s from rest on the reference; errors (true rod − x_d) over 10..=30 s.
fn run(cfg: &ControllerConfig, rate_hz: f64) -> Stats {
    let period = 1.0 / rate_hz;
    let mut c = Controller::new(cfg, &ControlModel::default(), period).unwrap();
    let mut plant = Plant { x_mm: TOP_MM, w_rpm: 0.0, wd_rpm_s: 0.0 };
    let n = (30.0 * rate_hz).round() as usize;
    let (mut max_err, mut sum2, mut count, mut sat, mut max_du) = (0.0f64, 0.0, 0usize, 0, 0.0f64);
    let mut last_u = 0.0;
    for k in 0..=n {
        let t = k as f64 * period;
        let r = sine(t);
        if t >= 10.0 - 1e-9 {
            let e = plant.x_mm - r.rod_mm;
            max_err = max_err.max(e.abs());
            sum2 += e * e;
            count += 1;
        }
        let out = c.step(plant.measure(), &r);
        assert!(!out.hold);
        if t >= 10.0 - 1e-9 {
            sat += out.saturated as usize;
            max_du = max_du.max((out.speed_rpm - last_u).abs());
        }
        last_u = out.speed_rpm;
        plant.advance(out.speed_rpm, period);
    }
    Stats {
        max_err_mm: max_err,
        rms_err_mm: (sum2 / count as f64).sqrt(),
        saturated_steps: sat,
        max_du_rpm: max_du,
    }
}

fn config(kind: ControllerKind) -> ControllerConfig {
    ControllerConfig { kind, ..ControllerConfig::default() }
}

#[test]
fn smc_tracks_the_paper_sine_at_500_hz() {
    let s = run(&config(ControllerKind::Smc), 500.0);
    println!("smc 500 Hz: {s:?}");
    assert!(s.max_err_mm <= 0.25, "{s:?}");
}

#[test]
fn smc_tracks_the_paper_sine_at_1_khz() {
    let s = run(&config(ControllerKind::Smc), 1000.0);
    println!("smc 1 kHz: {s:?}");
    assert!(s.max_err_mm <= 0.25, "{s:?}");
}

#[test]
fn pid_tracks_the_paper_sine() {
    for rate in [500.0, 1000.0] {
        let s = run(&config(ControllerKind::Pid), rate);
        println!("pid {rate} Hz: {s:?}");
        assert!(s.max_err_mm <= 1.0, "{s:?}");
    }
}

#[test]
#[ignore = "tuning sweep; run with --ignored --nocapture"]
fn sweep_smc_gains() {
    for lambda in [15.0, 20.0, 30.0, 40.0] {
        for phi in [100.0, 200.0, 300.0, 600.0] {
            for eta in [5000.0, 20_000.0, 50_000.0] {
                for bw in [2.0, 5.0, 10.0] {
                    let mut cfg = config(ControllerKind::Smc);
                    cfg.smc.lambda_per_s = lambda;
                    cfg.smc.boundary_layer_mm_s2 = phi;
                    cfg.smc.eta_mm_s3 = eta;
                    cfg.observer.bandwidth_hz = bw;
                    let a = run(&cfg, 500.0);
                    let b = run(&cfg, 1000.0);
                    println!(
                        "lambda {lambda} phi {phi} eta {eta} bw {bw}: 500 Hz {:.3}/{:.3} du {:.0}  1 kHz {:.3}/{:.3} du {:.0}",
                        a.max_err_mm, a.rms_err_mm, a.max_du_rpm, b.max_err_mm, b.rms_err_mm, b.max_du_rpm
                    );
                }
            }
        }
    }
}
