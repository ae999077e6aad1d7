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
    p: PlantParams,
}

/// Plant variations; [`PlantParams::BRIEF`] is the plant the tests are specified on.
#[derive(Debug, Clone, Copy)]
struct PlantParams {
    motor_hz: f64,
    zeta: f64,
    leak: f64,
    /// Periods between the command's computation and its effect (0 = plain ZOH).
    delay_periods: usize,
    /// Rod creep independent of the motor (load-driven leakage), mm/s.
    creep_mm_s: f64,
}

impl PlantParams {
    const BRIEF: Self = Self {
        motor_hz: 20.0,
        zeta: 0.8,
        leak: LEAK,
        delay_periods: 0,
        creep_mm_s: 0.0,
    };
}

impl Plant {
    fn advance(&mut self, u_rpm: f64, dt_s: f64) {
        let wm = 2.0 * std::f64::consts::PI * self.p.motor_hz;
        let (zeta, amax, wmax) = (self.p.zeta, 60_000.0, 5000.0);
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
            self.x_mm += h * ((1.0 - self.p.leak) * g * self.w_rpm + self.p.creep_mm_s);
        }
    }

    fn measure(&self) -> f64 {
        (self.x_mm / QUANT_MM).round() * QUANT_MM
    }
}

fn sine(t: f64) -> Reference {
    let mid = 0.5 * (TOP_MM + BOTTOM_MM);
    let amp = 0.5 * (TOP_MM - BOTTOM_MM);
    let w = 2.0 * std::f64::consts::PI * FREQ_HZ;
    let (s, c) = (w * t).sin_cos();
    Reference {
        rod_mm: mid + amp * c,
        rod_mm_s: -amp * w * s,
        rod_mm_s2: -amp * w * w * c,
        rod_mm_s3: amp * w * w * w * s,
        ..Reference::default()
    }
}

#[derive(Debug)]
struct Stats {
    max_err_mm: f64,
    rms_err_mm: f64,
    /// Saturated periods over 10..=30 s.
    saturated_steps: usize,
    /// Saturated periods over the whole run.
    saturated_any: usize,
    /// Largest command change between two periods over 10..=30 s, rpm (chatter indicator).
    max_du_rpm: f64,
}

/// Runs the sine for 30 s from rest on the reference; errors (true rod − x_d) over 10..=30 s.
fn run(cfg: &ControllerConfig, rate_hz: f64) -> Stats {
    run_on(cfg, rate_hz, PlantParams::BRIEF, 0.0)
}

/// As [`run`] on a varied plant, starting `offset_mm` away from the reference.
fn run_on(cfg: &ControllerConfig, rate_hz: f64, p: PlantParams, offset_mm: f64) -> Stats {
    let period = 1.0 / rate_hz;
    let mut c = Controller::new(cfg, &ControlModel::default(), period).unwrap();
    let mut plant = Plant {
        x_mm: TOP_MM + offset_mm,
        w_rpm: 0.0,
        wd_rpm_s: 0.0,
        p,
    };
    let mut pipeline = std::collections::VecDeque::from(vec![0.0; p.delay_periods]);
    let n = (30.0 * rate_hz).round() as usize;
    let (mut max_err, mut sum2, mut count, mut sat, mut max_du) = (0.0f64, 0.0, 0usize, 0, 0.0f64);
    let mut last_u = 0.0;
    let mut sat_any = 0;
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
        sat_any += out.saturated as usize;
        if t >= 10.0 - 1e-9 {
            sat += out.saturated as usize;
            max_du = max_du.max((out.speed_rpm - last_u).abs());
        }
        last_u = out.speed_rpm;
        pipeline.push_back(out.speed_rpm);
        plant.advance(pipeline.pop_front().unwrap_or(0.0), period);
    }
    Stats {
        max_err_mm: max_err,
        rms_err_mm: (sum2 / count as f64).sqrt(),
        saturated_steps: sat,
        saturated_any: sat_any,
        max_du_rpm: max_du,
    }
}

fn config(kind: ControllerKind) -> ControllerConfig {
    ControllerConfig {
        kind,
        ..ControllerConfig::default()
    }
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
fn smc_with_the_literal_f_hat_tracks_too() {
    // eq. 26's f̂ = −a1·ẋ − a2·ẍ without the observer's bias: the leakage is left to k·sat(s/Φ)
    let mut cfg = config(ControllerKind::Smc);
    cfg.smc.bias_compensation = false;
    for rate in [500.0, 1000.0] {
        let s = run(&cfg, rate);
        println!("smc literal f̂ {rate} Hz: {s:?}");
        assert!(s.max_err_mm <= 0.25, "{s:?}");
    }
}

#[test]
fn pid_tracks_the_paper_sine() {
    for rate in [500.0, 1000.0] {
        let s = run(&config(ControllerKind::Pid), rate);
        println!("pid {rate} Hz: {s:?}");
        assert!(s.max_err_mm <= 0.25, "{s:?}");
    }
}

#[test]
fn smc_recovers_from_a_large_initial_offset() {
    // starts 40 mm below the reference: saturated reaching phase, then tracking
    for kind in [ControllerKind::Smc, ControllerKind::Pid] {
        let s = run_on(&config(kind), 500.0, PlantParams::BRIEF, -40.0);
        println!("{kind:?} from -40 mm: {s:?}");
        assert!(s.saturated_any > 0 && s.saturated_steps == 0, "{s:?}");
        assert!(s.max_err_mm <= 0.25, "{s:?}");
    }
}

#[test]
fn smc_tolerates_a_different_drive_delay_and_creep() {
    // drive 15 Hz ζ 0.6 instead of the model's 20 Hz ζ 0.8, 10 % leakage, one period of
    // command delay, 0.5 mm/s creep, start 5 mm off
    let p = PlantParams {
        motor_hz: 15.0,
        zeta: 0.6,
        leak: 0.1,
        delay_periods: 1,
        creep_mm_s: -0.5,
    };
    for rate in [500.0, 1000.0] {
        let s = run_on(&config(ControllerKind::Smc), rate, p, 5.0);
        println!("smc on a mismatched plant {rate} Hz: {s:?}");
        assert!(s.max_err_mm <= 0.25, "{s:?}");
    }
}

#[test]
#[ignore = "tuning sweep; run with --ignored --nocapture"]
fn sweep_smc_gains() {
    // (λ 1/s, Φ mm/s², η mm/s³, observer Hz)
    let candidates = [
        (30.0, 300.0, 20_000.0, 2.0),
        (30.0, 300.0, 20_000.0, 3.0),
        (30.0, 300.0, 20_000.0, 5.0),
        (20.0, 200.0, 20_000.0, 3.0),
        (30.0, 200.0, 20_000.0, 3.0),
        (40.0, 400.0, 20_000.0, 3.0),
    ];
    let variants = [
        PlantParams {
            motor_hz: 15.0,
            zeta: 0.6,
            ..PlantParams::BRIEF
        },
        PlantParams {
            motor_hz: 30.0,
            zeta: 1.0,
            ..PlantParams::BRIEF
        },
        PlantParams {
            leak: 0.10,
            ..PlantParams::BRIEF
        },
        PlantParams {
            delay_periods: 1,
            ..PlantParams::BRIEF
        },
        PlantParams {
            delay_periods: 2,
            ..PlantParams::BRIEF
        },
        PlantParams {
            creep_mm_s: -0.5,
            ..PlantParams::BRIEF
        },
        PlantParams {
            motor_hz: 15.0,
            zeta: 0.6,
            leak: 0.1,
            delay_periods: 1,
            creep_mm_s: -0.5,
        },
    ];
    for (lambda, phi, eta, bw) in candidates {
        let mut cfg = config(ControllerKind::Smc);
        cfg.smc.lambda_per_s = lambda;
        cfg.smc.boundary_layer_mm_s2 = phi;
        cfg.smc.eta_mm_s3 = eta;
        cfg.observer.bandwidth_hz = bw;
        let a = run(&cfg, 500.0);
        let b = run(&cfg, 1000.0);
        let rob: Vec<String> = variants
            .iter()
            .map(|p| {
                let s = run_on(&cfg, 500.0, *p, 5.0);
                format!("{:.3}/{:.0}", s.max_err_mm, s.max_du_rpm)
            })
            .collect();
        println!(
            "lambda {lambda} phi {phi} eta {eta} bw {bw}: 500 Hz {:.3}/{:.3} du {:.0}  1 kHz {:.3}/{:.3} du {:.0} | {}",
            a.max_err_mm,
            a.rms_err_mm,
            a.max_du_rpm,
            b.max_err_mm,
            b.rms_err_mm,
            b.max_du_rpm,
            rob.join(" ")
        );
    }
    for (kp, ki, kd) in [
        (1500.0, 3000.0, 5.0),
        (1000.0, 2000.0, 5.0),
        (2000.0, 5000.0, 10.0),
        (1500.0, 3000.0, 0.0),
    ] {
        let mut cfg = config(ControllerKind::Pid);
        cfg.pid.kp_rpm_per_mm = kp;
        cfg.pid.ki_rpm_per_mm_s = ki;
        cfg.pid.kd_rpm_per_mm_s = kd;
        let a = run(&cfg, 500.0);
        let b = run(&cfg, 1000.0);
        let rob: Vec<String> = variants
            .iter()
            .map(|p| {
                let s = run_on(&cfg, 500.0, *p, 5.0);
                format!("{:.3}/{:.0}", s.max_err_mm, s.max_du_rpm)
            })
            .collect();
        println!(
            "pid {kp} {ki} {kd}: 500 Hz {:.3}/{:.3} du {:.0}  1 kHz {:.3}/{:.3} du {:.0} | {}",
            a.max_err_mm,
            a.rms_err_mm,
            a.max_du_rpm,
            b.max_err_mm,
            b.rms_err_mm,
            b.max_du_rpm,
            rob.join(" ")
        );
    }
}
