use super::*;

const T: f64 = 0.002;
const CPT: u64 = 2048;

fn model() -> ControlModel {
    ControlModel::default()
}

fn estimator() -> FusedEstimator {
    FusedEstimator::new(&FusionConfig::default(), &model(), CPT, T)
}

fn sample(tick: u64, position_inc: i32, rpm: f64) -> MotorSample {
    MotorSample {
        tick,
        position_inc,
        speed_start_rpm: rpm,
        speed_rpm: rpm,
        torque_mnm: None,
    }
}

/// One motor turn of the paper's pump (800 mm³/rev, 6:1) on the 20/10 mm cylinder, mm.
fn turn_extend_mm() -> f64 {
    800.0 / 6.0 / (std::f64::consts::PI * 100.0)
}
fn turn_retract_mm() -> f64 {
    800.0 / 6.0 / (std::f64::consts::PI * 75.0)
}

#[test]
fn one_motor_turn_moves_the_rod_by_displacement_over_area() {
    let mut f = estimator();
    assert_eq!(f.motor(&sample(0, 0, 0.0)), Some(0.0));
    assert_eq!(f.correct(0, Some(100.0)).map(|e| e.rod_mm), Some(100.0));
    // +2048 increments in 100 periods at 300 rpm: 0.4244 mm out (A1)
    let t = f.motor(&sample(100, 2048, 300.0)).expect("sample");
    assert!((t - turn_extend_mm()).abs() < 1e-12, "{t}");
    assert!((t - 0.424_413).abs() < 1e-5, "{t}");
    // −2048 back: 0.5659 mm in (A2)
    let t = f.motor(&sample(200, 0, -300.0)).expect("sample");
    assert!((t + turn_retract_mm()).abs() < 1e-12, "{t}");
    let e = f.correct(200, None).expect("estimate");
    let want = 100.0 + turn_extend_mm() - turn_retract_mm();
    assert!((e.rod_mm - want).abs() < 1e-12, "{} vs {want}", e.rod_mm);
    assert_eq!((e.lock, e.rebases), (Lock::Locked, 0));
}

#[test]
fn a_wrap_of_the_int32_position_is_no_jump() {
    let mut f = estimator();
    f.motor(&sample(0, i32::MAX - 100, 3000.0));
    f.correct(0, Some(50.0));
    // 201 increments forward across the wrap: 3000 rpm × 2 ms = 0.1 turn = 204.8 counts
    let t = f.motor(&sample(1, i32::MIN + 100, 3000.0)).expect("sample");
    assert!((t - 201.0 / 2048.0 * turn_extend_mm()).abs() < 1e-12, "{t}");
    assert_eq!(f.estimate().rebases, 0);
}

#[test]
fn a_drive_restart_rebases_the_position_and_the_speeds_carry_the_period() {
    let mut f = estimator();
    f.motor(&sample(0, 1_000_000, 600.0));
    f.correct(0, Some(80.0));
    // the drive came back at 0 increments: a step no 600 rpm could make in 2 ms
    let t = f.motor(&sample(1, 0, 600.0)).expect("sample");
    let by_speed = 600.0 / 60.0 * T * turn_extend_mm();
    assert!((t - by_speed).abs() < 1e-12, "{t} vs {by_speed}");
    assert_eq!(f.estimate().rebases, 1);
    // and from the new base on, increments count again
    let t = f.motor(&sample(2, 41, 600.0)).expect("sample");
    assert!((t - 41.0 / 2048.0 * turn_extend_mm()).abs() < 1e-12);
    assert_eq!(f.estimate().rebases, 1);
}

#[test]
fn the_measurement_update_is_the_kalman_gain_by_hand() {
    let cfg = FusionConfig {
        gain_sigma: 0.0,
        ..FusionConfig::default()
    };
    let mut f = FusedEstimator::new(&cfg, &model(), CPT, T);
    f.motor(&sample(0, 0, 0.0));
    f.correct(0, Some(100.0));
    // P0 = diag(σz², 4); the motor stands still one period: F P Fᵀ + Q
    f.motor(&sample(1, 0, 0.0));
    let (sz2, qr, qd) = (0.01, 0.002_f64.powi(2), 1.0 * T);
    let p00 = sz2 + T * T * 4.0 + qr;
    let p01 = -T * 4.0;
    let p11 = 4.0 + qd;
    // the reading of tick 2 comes one period after the motor's instant: H = [1, −T]
    let h1 = -T;
    let ph0 = p00 + p01 * h1;
    let ph1 = p01 + p11 * h1;
    let s = ph0 + h1 * ph1 + sz2;
    let y = 100.05 - 100.0;
    let e = f.correct(2, Some(100.05)).expect("estimate");
    let r = 100.0 + ph0 / s * y;
    let d = ph1 / s * y;
    assert!((e.drift_mm_s - d).abs() < 1e-12, "{} vs {d}", e.drift_mm_s);
    assert!(
        (e.rod_mm - (r - d * T)).abs() < 1e-12,
        "{} vs {}",
        e.rod_mm,
        r - d * T
    );
    assert!(e.sigma_mm > 0.0 && e.sigma_mm < 0.1, "{}", e.sigma_mm);
}

/// The rod of a leaking pump: true travel = motor travel − leak·t; the AMT203-V quantises to
/// `quantum_mm` with a seeded flicker. Returns (RMS error, final drift) after `seconds`.
fn leak_run(
    leak_mm_s: f64,
    retract_ratio: f64,
    seconds: f64,
    quantum_mm: f64,
) -> (f64, f64, FusedEstimator) {
    let mut f = estimator();
    let mut noise = crate::disturbance::noise::Noise::new(3, 1);
    let (mut rod, mut inc, mut sq, mut n) = (100.0_f64, 0i64, 0.0, 0u64);
    let ticks = (seconds / T) as u64;
    let mut last = None;
    for k in 0..ticks {
        // a 0.2 Hz sine of motor speed, 1500 rpm peak
        let rpm = 1500.0 * (2.0 * std::f64::consts::PI * 0.2 * k as f64 * T).sin();
        // the drive's answer to the command of tick k − 1: position at its start
        f.motor(&sample(k.saturating_sub(1), inc as i32, rpm));
        let read = ((rod / quantum_mm) + 0.5 * noise.gaussian()).round() * quantum_mm;
        let e = f.correct(k, Some(read)).expect("started");
        if k as f64 * T > seconds / 2.0 {
            sq += (e.rod_mm - rod).powi(2);
            n += 1;
        }
        last = Some(e);
        // the period: the motor turns at rpm, the rod follows less the leak
        let turns = rpm / 60.0 * T;
        inc += (turns * CPT as f64).round() as i64;
        let g = if turns >= 0.0 {
            turn_extend_mm()
        } else {
            retract_ratio * turn_retract_mm()
        };
        rod += turns * g - leak_mm_s * T;
    }
    let e = last.expect("ran");
    ((sq / n as f64).sqrt(), e.drift_mm_s, f)
}

#[test]
fn it_learns_the_leak_and_reads_far_finer_than_a_count() {
    let (rms, drift, f) = leak_run(1.0, 1.0, 30.0, 0.15);
    let e = f.estimate();
    eprintln!(
        "fused RMS {rms:.4} mm, drift {drift:.3} mm/s, σ {:.4} mm",
        e.sigma_mm
    );
    // a count is 0.15 mm (σ 0.043 mm, flicker on top): fused, a fraction of it
    assert!(rms < 0.02, "RMS {rms} mm");
    assert!((drift - 1.0).abs() < 0.3, "drift {drift} mm/s");
    assert_eq!((e.lock, e.rejected), (Lock::Locked, 0));
    assert!(e.sigma_mm < 0.03, "{}", e.sigma_mm);
}

#[test]
fn it_learns_that_a_loaded_cylinder_retracts_metered_by_its_cap_side() {
    // the rod retracts at 75 % of Dₘ/A2 (and leaks 0.5 mm/s)
    let (rms, _, f) = leak_run(0.5, 0.75, 60.0, 0.15);
    let (g_ext, g_ret) = f.gain_errors();
    eprintln!("metered: RMS {rms:.4} mm, gains {g_ext:+.3} {g_ret:+.3}");
    assert!((g_ret + 0.25).abs() < 0.05, "retracting gain error {g_ret}");
    assert!(g_ext.abs() < 0.05, "extending gain error {g_ext}");
    assert!(rms < 0.02, "RMS {rms} mm");
}

#[test]
fn an_implausible_reading_is_rejected_and_many_lose_the_lock() {
    let mut f = estimator();
    f.motor(&sample(0, 0, 0.0));
    f.correct(0, Some(100.0));
    let before = f.estimate();
    f.motor(&sample(1, 0, 0.0));
    let e = f.correct(2, Some(108.0)).expect("estimate");
    assert_eq!(e.rejected, 1);
    assert!((e.rod_mm - before.rod_mm).abs() < 1e-9, "{}", e.rod_mm);
    for k in 2..25 {
        f.motor(&sample(k, 0, 0.0));
        assert_eq!(
            f.correct(k + 1, Some(108.0)).map(|e| e.lock),
            Some(Lock::Locked)
        );
    }
    f.motor(&sample(25, 0, 0.0));
    let e = f.correct(26, Some(108.0)).expect("estimate");
    assert_eq!((e.lock, e.rejected), (Lock::Lost, 25));
    // a plausible reading does not bring the lock back: only a reset does
    f.motor(&sample(26, 0, 0.0));
    assert_eq!(f.correct(27, Some(100.0)).map(|e| e.lock), Some(Lock::Lost));
    f.reset();
    f.motor(&sample(27, 0, 0.0));
    let e = f.correct(28, Some(108.0)).expect("estimate");
    assert_eq!(e.lock, Lock::Locked);
    assert!((e.rod_mm - 108.0).abs() < 1e-9);
}

#[test]
fn stale_and_non_finite_inputs_leave_the_state_finite() {
    let mut f = estimator();
    assert_eq!(f.correct(0, Some(100.0)), None, "no motor sample yet");
    f.motor(&sample(0, 0, 0.0));
    assert_eq!(f.correct(0, None), None, "no reading yet: not started");
    assert_eq!(f.correct(0, Some(f64::NAN)), None);
    f.correct(0, Some(100.0));
    assert_eq!(f.motor(&sample(1, 5, f64::NAN)), None);
    assert_eq!(f.motor(&sample(0, 5, 0.0)), None, "older than the last");
    let e = f.correct(1, Some(f64::INFINITY)).expect("estimate");
    assert!(e.rod_mm.is_finite() && e.sigma_mm.is_finite() && e.rod_mm_s.is_finite());
    assert_eq!(e.rejected, 0, "no reading is not a rejected one");
}

#[test]
fn the_freeze_watch_trips_on_travel_without_a_count() {
    let mut w = FreezeWatch::new(0.8);
    assert!(!w.step(1000, 0.0));
    for _ in 0..7 {
        assert!(!w.step(1000, 0.1));
    }
    assert!((w.travel_mm() - 0.7).abs() < 1e-9);
    assert!(!w.step(1000, 0.1), "0.8 mm is the limit, not past it");
    assert!(w.step(1000, 0.05));
    // a count change clears it; so does a reset
    assert!(!w.step(1001, 0.1));
    assert_eq!(w.travel_mm(), 0.0);
    assert!(!w.step(1001, f64::NAN));
    // back and forth inside a count is no travel
    for i in 0..100 {
        assert!(!w.step(1001, if i % 2 == 0 { 0.5 } else { -0.5 }));
    }
    w.reset();
    assert_eq!(w.travel_mm(), 0.0);
}

#[test]
fn validate_names_the_key() {
    assert!(
        FusionConfig::default()
            .validate("controller.fusion")
            .is_ok()
    );
    let bad = FusionConfig {
        encoder_sigma_mm: 0.0,
        ..FusionConfig::default()
    };
    let e = bad.validate("controller.fusion").unwrap_err().to_string();
    assert!(e.contains("`controller.fusion.encoder_sigma_mm`"), "{e}");
    let bad = FusionConfig {
        lose_lock_after: 0,
        ..FusionConfig::default()
    };
    let e = bad.validate("controller.fusion").unwrap_err().to_string();
    assert!(e.contains("`controller.fusion.lose_lock_after`"), "{e}");
}

#[test]
fn it_learns_a_leakage_that_follows_the_torque() {
    // the rod leaks 0.05 mm/s per mN·m of motor torque; the torque follows the motion's load.
    // A slow drift leaves the torque-borne part to c (with a fast one, d takes it too)
    let cfg = FusionConfig {
        drift_rate_sigma: 0.02,
        ..FusionConfig::default()
    };
    let mut f = FusedEstimator::new(&cfg, &model(), CPT, T);
    let mut noise = crate::disturbance::noise::Noise::new(9, 1);
    let (mut rod, mut inc, mut sq, mut n) = (100.0_f64, 0i64, 0.0, 0u64);
    let leak = 0.05;
    for k in 0..30_000u64 {
        let t = k as f64 * T;
        let rpm = 1500.0 * (2.0 * std::f64::consts::PI * 0.2 * t).sin();
        let torque = 20.0 + 15.0 * (2.0 * std::f64::consts::PI * 0.1 * t).cos();
        f.motor(&MotorSample {
            torque_mnm: Some(torque),
            ..sample(k.saturating_sub(1), inc as i32, rpm)
        });
        let read = ((rod / 0.15) + 0.5 * noise.gaussian()).round() * 0.15;
        let e = f.correct(k, Some(read)).expect("started");
        if k > 20_000 {
            sq += (e.rod_mm - rod).powi(2);
            n += 1;
        }
        let turns = rpm / 60.0 * T;
        inc += (turns * CPT as f64).round() as i64;
        let g = if turns >= 0.0 {
            turn_extend_mm()
        } else {
            turn_retract_mm()
        };
        rod += turns * g - leak * torque * T;
    }
    let rms = (sq / n as f64).sqrt();
    let c = f.leak_mm_s_per_mnm();
    eprintln!("leak by torque: RMS {rms:.4} mm, c {c:.4} mm/s per mN·m");
    assert!((c - leak).abs() < 0.01, "learnt {c} mm/s per mN·m");
    assert!(rms < 0.02, "RMS {rms} mm");
}
