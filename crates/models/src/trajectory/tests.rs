//! Tests of the reference generators.

use super::gait::*;
use super::*;
use crate::kinematics::rod_mm_from_knee_deg;
use proptest::prelude::*;

fn traj(kind: TrajectoryKind) -> Trajectory {
    Trajectory::new(&PlannerConfig {
        kind,
        ..PlannerConfig::default()
    })
    .unwrap()
}

const KINDS: [TrajectoryKind; 5] = [
    TrajectoryKind::Sine,
    TrajectoryKind::Gait,
    TrajectoryKind::Chirp,
    TrajectoryKind::Step,
    TrajectoryKind::Excitation,
];

fn knee4(p: &Reference) -> [f64; 4] {
    [p.knee_deg, p.knee_deg_s, p.knee_deg_s2, p.knee_deg_s3]
}

fn rod4(p: &Reference) -> [f64; 4] {
    [p.rod_mm, p.rod_mm_s, p.rod_mm_s2, p.rod_mm_s3]
}

/// Checks each derivative against a central difference of the one below it.
fn assert_derivatives(tr: &Trajectory, t: f64, what: &str, get: fn(&Reference) -> [f64; 4]) {
    // the excitation's fast move has a 4th derivative ~4·10⁴ mm/s⁴: a smaller step keeps the
    // difference's truncation (h²/6·f⁗) under the tolerance
    let h = if tr.kind() == TrajectoryKind::Excitation {
        5e-6
    } else {
        2e-5
    };
    let (a, b, c) = (
        get(&tr.sample(t - h)),
        get(&tr.sample(t)),
        get(&tr.sample(t + h)),
    );
    for k in 0..3 {
        let fd = (c[k] - a[k]) / (2.0 * h);
        // Truncation ~h^2 f'''/6, rounding ~1e-16 |f|/h.
        let tol = 1e-6 * (1.0 + b[k + 1].abs()) + 1e-12 * (1.0 + b[k].abs()) / h;
        assert!(
            (fd - b[k + 1]).abs() < tol,
            "{:?} {what} derivative {} at t = {t}: analytic {} vs fd {fd}",
            tr.kind(),
            k + 1,
            b[k + 1]
        );
    }
}

#[test]
fn sine_is_the_papers_experiment() {
    let tr = traj(TrajectoryKind::Sine);
    let p0 = tr.sample(0.0);
    assert!((p0.knee_deg - 10.0).abs() < 1e-12 && p0.knee_deg_s.abs() < 1e-12);
    assert!((tr.sample(5.0).knee_deg - 70.0).abs() < 1e-12);
    assert!((tr.sample(10.0).knee_deg - 10.0).abs() < 1e-9);
    assert_eq!(tr.start_knee_deg(), 10.0);
    // §5: 139.05 mm at 10 deg, about 38.9 mm at 70 deg (eq. 10).
    assert!((p0.rod_mm - 139.05).abs() < 0.01);
    assert!((tr.sample(5.0).rod_mm - 38.9).abs() < 0.05);
    // Peak velocity amp·2πf = 30·2π·0.1 deg/s at t = 2.5 s.
    assert!((tr.sample(2.5).knee_deg_s - 30.0 * TAU * 0.1).abs() < 1e-9);
}

#[test]
fn before_the_start_every_kind_is_at_rest_at_its_start() {
    for kind in KINDS {
        let tr = traj(kind);
        for t in [-5.0, -1e-9, f64::NAN, f64::NEG_INFINITY, f64::INFINITY] {
            let p = tr.sample(t);
            assert_eq!(p.knee_deg, tr.start_knee_deg(), "{kind:?} {t}");
            assert_eq!([p.knee_deg_s, p.knee_deg_s2, p.knee_deg_s3], [0.0; 3]);
            assert_eq!([p.rod_mm_s, p.rod_mm_s2, p.rod_mm_s3], [0.0; 3]);
            assert_eq!(p.rod_mm, rod_mm_from_knee_deg(tr.start_knee_deg()));
        }
        // ... and starts there with zero velocity.
        let p = tr.sample(0.0);
        assert!((p.knee_deg - tr.start_knee_deg()).abs() < 1e-12 && p.knee_deg_s.abs() < 1e-12);
    }
}

#[test]
fn derivatives_match_finite_differences_for_each_kind() {
    for kind in KINDS {
        let tr = traj(kind);
        // Avoid the kinks by design: t = 0 (sine/chirp acceleration jump) and the chirp end.
        for i in 0..300 {
            let t = 0.0137 + 0.4391 * i as f64;
            if (t - 120.0).abs() < 0.01 {
                continue;
            }
            assert_derivatives(&tr, t, "knee", knee4);
            assert_derivatives(&tr, t, "rod", rod4);
        }
    }
}

#[test]
fn gait_stays_in_the_band_and_fills_it() {
    let tr = traj(TrajectoryKind::Gait);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..50_000 {
        let k = tr.sample(i as f64 * 1e-3).knee_deg;
        assert!((10.0 - 1e-9..=70.0 + 1e-9).contains(&k), "{k} at {i} ms");
        lo = lo.min(k);
        hi = hi.max(k);
    }
    assert!(lo < 10.0 + 1e-3 && hi > 70.0 - 1e-3, "{lo} {hi}");
    // A band inside 0..90 deg other than the default.
    let tr = Trajectory::new(&PlannerConfig {
        kind: TrajectoryKind::Gait,
        min_knee_deg: 0.0,
        max_knee_deg: 90.0,
        ..PlannerConfig::default()
    })
    .unwrap();
    for i in 0..5_000 {
        let k = tr.sample(i as f64 * 1e-2).knee_deg;
        assert!((-1e-9..=90.0 + 1e-9).contains(&k), "{k}");
    }
}

#[test]
fn gait_starts_at_rest_and_joins_the_cycle_smoothly() {
    // a 10 s cycle (the default is 20 s, slow enough for the 5000 rpm actuator)
    let tr = Trajectory::new(&PlannerConfig {
        kind: TrajectoryKind::Gait,
        gait_period_s: 10.0,
        ..PlannerConfig::default()
    })
    .unwrap();
    let p = tr.sample(0.0);
    assert_eq!(knee4(&p)[1..], [0.0; 3]);
    // Heel strike: (5.16 − 3.93)/(60.62 − 3.93)·60 + 10 deg.
    assert!(
        (tr.start_knee_deg() - 11.308).abs() < 1e-3,
        "{}",
        tr.start_knee_deg()
    );
    // Across the end of the fade-in (t = 10 s) all four are continuous.
    let (a, b) = (
        knee4(&tr.sample(10.0 - 1e-9)),
        knee4(&tr.sample(10.0 + 1e-9)),
    );
    for k in 0..4 {
        assert!(
            (a[k] - b[k]).abs() < 1e-5 * (1.0 + a[k].abs()),
            "{k}: {a:?} {b:?}"
        );
    }
    // After the fade-in it repeats every period.
    let (a, b) = (knee4(&tr.sample(13.7)), knee4(&tr.sample(23.7)));
    for k in 0..4 {
        assert!((a[k] - b[k]).abs() < 1e-9 * (1.0 + a[k].abs()));
    }
    // Peak velocity of the default cycle: ≈38 deg/s, at the sine's −3 dB bandwidth level.
    let vmax = (0..10_000)
        .map(|i| tr.sample(10.0 + i as f64 * 1e-3).knee_deg_s.abs())
        .fold(0.0, f64::max);
    assert!((vmax - 38.08).abs() < 0.1, "{vmax}");
}

#[test]
fn gait_fit_reproduces_its_data_and_coefficients() {
    // The constants are the DFT of the 50 samples truncated at six harmonics.
    let y = &GAIT_KNEE_DATA_DEG[..50];
    let a0 = y.iter().sum::<f64>() / 50.0;
    assert!((a0 - GAIT_FOURIER_A0_DEG).abs() < 1e-12);
    for k in 1..=6 {
        let (mut a, mut b) = (0.0, 0.0);
        for (n, v) in y.iter().enumerate() {
            let arg = TAU * (k * n) as f64 / 50.0;
            a += v * arg.cos() / 25.0;
            b += v * arg.sin() / 25.0;
        }
        assert!((a - GAIT_FOURIER_A_DEG[k - 1]).abs() < 1e-12, "a{k}");
        assert!((b - GAIT_FOURIER_B_DEG[k - 1]).abs() < 1e-12, "b{k}");
    }
    let err: Vec<f64> = GAIT_KNEE_DATA_DEG
        .iter()
        .enumerate()
        .map(|(n, v)| gait::fit(n as f64 / 50.0)[0] - v)
        .collect();
    let rms = (err[..50].iter().map(|e| e * e).sum::<f64>() / 50.0).sqrt();
    let max = err.iter().fold(0.0_f64, |m, e| m.max(e.abs()));
    assert!(rms < 0.11 && max < 0.35, "rms {rms} max {max}");
    let (lo, hi) = gait::fit_extremes();
    assert!(
        (lo - 3.9275).abs() < 1e-3 && (hi - 60.6206).abs() < 1e-3,
        "{lo} {hi}"
    );
}

#[test]
fn chirp_sweeps_from_start_to_end_frequency() {
    let tr = traj(TrajectoryKind::Chirp);
    assert!((tr.sample(0.0).knee_deg - 10.0).abs() < 1e-12);
    // Instantaneous frequency f0 + (f1 − f0)·t/T: phase rate 2π·0.275 Hz at t = 60 s.
    let [_, p1, _, _] = chirp_phase(60.0, 0.05, 0.5, 120.0);
    assert!((p1 - TAU * 0.275).abs() < 1e-12);
    // After the sweep the sine goes on at 0.5 Hz: period 2 s.
    let (a, b) = (tr.sample(130.3), tr.sample(132.3));
    assert!((a.knee_deg - b.knee_deg).abs() < 1e-9 && (a.knee_deg_s - b.knee_deg_s).abs() < 1e-9);
    for i in 0..20_000 {
        let k = tr.sample(i as f64 * 0.01).knee_deg;
        assert!((10.0 - 1e-9..=70.0 + 1e-9).contains(&k));
    }
}

#[test]
fn step_is_a_c3_septic_smoothstep() {
    let tr = traj(TrajectoryKind::Step);
    let before = tr.sample(1.999);
    assert_eq!(knee4(&before), [10.0, 0.0, 0.0, 0.0]);
    let mid = tr.sample(4.0);
    assert!((mid.knee_deg - 40.0).abs() < 1e-12);
    // Peak velocity of the septic smoothstep: 35/16·Δ/T.
    assert!((mid.knee_deg_s - 35.0 / 16.0 * 60.0 / 4.0).abs() < 1e-9);
    assert_eq!(knee4(&tr.sample(6.0 + 1e-9)), [70.0, 0.0, 0.0, 0.0]);
    // |S'''| ≤ 52.5: the jerk is bounded by 52.5·Δ/T³ and vanishes at both ends.
    let bound = 52.5 * 60.0 / 64.0;
    for i in 0..=4000 {
        let j = tr.sample(2.0 + i as f64 * 1e-3).knee_deg_s3;
        assert!(j.abs() <= bound + 1e-9, "{j}");
    }
    assert!(tr.sample(2.0 + 1e-6).knee_deg_s3.abs() < 1e-3);
    assert!(tr.sample(6.0 - 1e-6).knee_deg_s3.abs() < 1e-3);
}

#[test]
fn septic_smoothstep_end_values() {
    assert_eq!(smoothstep::septic(0.0), [0.0; 4]);
    assert_eq!(smoothstep::septic(1.0), [1.0, 0.0, 0.0, 0.0]);
    assert_eq!(smoothstep::septic(f64::NAN), [0.0; 4]);
    let s = smoothstep::septic(0.5);
    assert!((s[0] - 0.5).abs() < 1e-15 && (s[1] - 35.0 / 16.0).abs() < 1e-12);
    assert!((s[3] + 52.5).abs() < 1e-12);
}

#[test]
fn validation_errors_name_the_key() {
    let d = PlannerConfig::default;
    let key = |c: PlannerConfig| Trajectory::new(&c).unwrap_err().key;
    assert_eq!(
        key(PlannerConfig {
            min_knee_deg: 70.0,
            ..d()
        }),
        "planner.max_knee_deg"
    );
    assert_eq!(
        key(PlannerConfig {
            min_knee_deg: 80.0,
            ..d()
        }),
        "planner.max_knee_deg"
    );
    assert_eq!(
        key(PlannerConfig {
            max_knee_deg: 95.0,
            ..d()
        }),
        "planner.max_knee_deg"
    );
    assert_eq!(
        key(PlannerConfig {
            min_knee_deg: -1.0,
            ..d()
        }),
        "planner.min_knee_deg"
    );
    assert_eq!(
        key(PlannerConfig {
            min_knee_deg: f64::NAN,
            ..d()
        }),
        "planner.min_knee_deg"
    );
    assert_eq!(
        key(PlannerConfig {
            freq_hz: 0.0,
            ..d()
        }),
        "planner.freq_hz"
    );
    assert_eq!(
        key(PlannerConfig {
            freq_hz: -0.1,
            ..d()
        }),
        "planner.freq_hz"
    );
    assert_eq!(
        key(PlannerConfig {
            freq_hz: f64::NAN,
            ..d()
        }),
        "planner.freq_hz"
    );
    assert_eq!(
        key(PlannerConfig {
            chirp_start_hz: 0.0,
            ..d()
        }),
        "planner.chirp_start_hz"
    );
    assert_eq!(
        key(PlannerConfig {
            chirp_end_hz: -1.0,
            ..d()
        }),
        "planner.chirp_end_hz"
    );
    assert_eq!(
        key(PlannerConfig {
            gait_period_s: 0.0,
            ..d()
        }),
        "planner.gait_period_s"
    );
    assert_eq!(
        key(PlannerConfig {
            step_rise_s: 0.0,
            ..d()
        }),
        "planner.step_rise_s"
    );
    let e = Trajectory::new(&PlannerConfig {
        min_knee_deg: 70.0,
        ..d()
    })
    .unwrap_err();
    assert!(e.to_string().contains("min_knee_deg = 70 deg"), "{e}");
    assert!(PlannerConfig::default().validate("planner").is_ok());
}

#[test]
fn planner_config_is_flat_and_lowercase() {
    let c: PlannerConfig = toml::from_str("kind = \"gait\"\nfreq_hz = 0.2").unwrap();
    assert_eq!(
        (c.kind, c.freq_hz, c.min_knee_deg),
        (TrajectoryKind::Gait, 0.2, 10.0)
    );
    let text = toml::to_string(&PlannerConfig::default()).unwrap();
    assert!(text.contains("kind = \"sine\""), "{text}");
    assert!(toml::from_str::<PlannerConfig>("frequency = 1.0").is_err());
    assert!(toml::from_str::<PlannerConfig>("kind = \"square\"").is_err());
}

proptest! {
    #[test]
    fn any_time_gives_a_finite_sample(t in any::<f64>(), k in 0usize..5) {
        let p = traj(KINDS[k]).sample(t);
        prop_assert!(knee4(&p).iter().chain(rod4(&p).iter()).all(|v| v.is_finite()));
        prop_assert!((10.0 - 1e-9..=70.0 + 1e-9).contains(&p.knee_deg));
    }
}

#[test]
fn excitation_stays_in_the_band_holds_and_moves_fast_and_slow() {
    let tr = traj(TrajectoryKind::Excitation);
    let (mut lo, mut hi, mut fastest) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
    let mut at_rest_s = 0.0;
    let dt = 2e-3;
    // one whole pass of the schedule (33 s per four moves with the defaults)
    for i in 0..(265.0 / dt) as usize {
        let p = tr.sample(i as f64 * dt);
        assert!(
            (10.0 - 1e-9..=70.0 + 1e-9).contains(&p.knee_deg),
            "{} at {i}",
            p.knee_deg
        );
        lo = lo.min(p.knee_deg);
        hi = hi.max(p.knee_deg);
        fastest = fastest.max(p.knee_deg_s.abs());
        if p.knee_deg_s == 0.0 {
            at_rest_s += dt;
        }
    }
    // holds: 32 of 2 s; the band mostly covered; a fast move far above the 5000 rpm motor's
    // ~38 deg/s (the gait note of PlannerConfig)
    assert!((60.0..70.0).contains(&at_rest_s), "{at_rest_s} s at rest");
    assert!(lo < 25.0 && hi > 55.0, "{lo}..{hi}");
    assert!(fastest > 50.0, "{fastest} deg/s");
}

#[test]
fn excitation_is_the_same_for_a_seed_and_another_for_another() {
    let cfg = |seed| PlannerConfig {
        kind: TrajectoryKind::Excitation,
        excitation_seed: seed,
        ..PlannerConfig::default()
    };
    let a = Trajectory::new(&cfg(1)).unwrap();
    let b = Trajectory::new(&cfg(1)).unwrap();
    let c = Trajectory::new(&cfg(2)).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.sample(47.3), b.sample(47.3));
    assert_ne!(a.sample(47.3).knee_deg, c.sample(47.3).knee_deg);
}

#[test]
fn an_excitation_too_wide_for_its_band_is_refused_naming_the_key() {
    let e = Trajectory::new(&PlannerConfig {
        kind: TrajectoryKind::Excitation,
        min_knee_deg: 20.0,
        max_knee_deg: 40.0,
        excitation_amplitude_deg: 6.0,
        ..PlannerConfig::default()
    })
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("planner.excitation_amplitude_deg") && e.contains("10 deg"),
        "{e}"
    );
    let e = Trajectory::new(&PlannerConfig {
        excitation_min_hz: 2.0,
        excitation_max_hz: 1.0,
        ..PlannerConfig::default()
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("planner.excitation_max_hz"), "{e}");
}
