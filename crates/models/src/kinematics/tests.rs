//! Tests of the four-bar (eq. 1–7) and the rod polynomials (eq. 10, 11, Table 1).

use super::rod::*;
use super::*;
use proptest::prelude::*;

/// AMT203-V: 12 bits, 4096 counts per turn.
const DEG_PER_COUNT: f64 = 360.0 / 4096.0;

fn default_bar() -> FourBar {
    FourBar::new(&LinkageConfig::default()).unwrap()
}

/// Knee angles from `lo` to `hi` inclusive in steps of about `step`.
fn sweep(lo: f64, hi: f64, step: f64) -> impl Iterator<Item = f64> {
    let n = ((hi - lo) / step).round() as usize;
    (0..=n).map(move |i| lo + (hi - lo) * i as f64 / n as f64)
}

#[test]
fn default_is_a_grashof_double_rocker() {
    let cfg = LinkageConfig::default();
    // s + l < p + q (30 + 70 < 40 + 70) and the shortest link is the coupler.
    assert_eq!(cfg.grashof_class(), GrashofClass::DoubleRocker);
    assert!((cfg.grashof_margin_mm() - 10.0).abs() < 1e-12);
    let links = [cfg.ground_mm, cfg.input_mm, cfg.rocker_mm];
    assert!(links.iter().all(|&l| cfg.coupler_mm < l));
    assert!(
        [cfg.ground_mm, cfg.input_mm, cfg.coupler_mm, cfg.rocker_mm]
            .iter()
            .all(|l| (20.0..=80.0).contains(l))
    );
}

#[test]
fn grashof_classes_by_shortest_link() {
    let mut c = LinkageConfig::default();
    (c.ground_mm, c.input_mm, c.coupler_mm, c.rocker_mm) = (20.0, 50.0, 45.0, 40.0);
    assert_eq!(c.grashof_class(), GrashofClass::DoubleCrank);
    (c.ground_mm, c.input_mm, c.coupler_mm, c.rocker_mm) = (50.0, 20.0, 45.0, 40.0);
    assert_eq!(c.grashof_class(), GrashofClass::CrankRocker);
    (c.ground_mm, c.input_mm, c.coupler_mm, c.rocker_mm) = (40.0, 40.0, 30.0, 30.0);
    assert_eq!(c.grashof_class(), GrashofClass::ChangePoint);
    (c.ground_mm, c.input_mm, c.coupler_mm, c.rocker_mm) = (60.0, 30.0, 40.0, 45.0);
    assert_eq!(c.grashof_class(), GrashofClass::TripleRocker);
}

#[test]
fn default_encoder_range_stays_inside_one_turn() {
    let fb = default_bar();
    let (e0, e90) = fb.encoder_range_deg();
    assert!((e0 - 159.934).abs() < 2e-3, "{e0}");
    assert!((e90 - 202.981).abs() < 2e-3, "{e90}");
    let (lo, hi) = fb.covered_encoder_range_deg();
    assert!(
        (lo - 156.290).abs() < 2e-3 && (hi - 208.473).abs() < 2e-3,
        "{lo} {hi}"
    );
    assert_eq!(fb.covered_knee_range_deg(), (-10.0, 100.0));
    // Flexion turns the encoder forward, and the range is far from 0/360.
    assert!(lo > 90.0 && hi < 270.0 && e0 < e90);
}

#[test]
fn closes_over_the_covered_range() {
    let fb = default_bar();
    let (lo, hi) = fb.covered_encoder_range_deg();
    for e in sweep(lo, hi, 0.01) {
        let r = fb.closure_residual_mm(e).unwrap();
        assert!(r < 1e-9, "residual {r} mm at encoder {e} deg");
    }
}

#[test]
fn knee_encoder_knee_round_trip() {
    let fb = default_bar();
    for knee in sweep(-10.0, 100.0, 0.01) {
        let e = fb.encoder_deg_from_knee_deg(knee).unwrap();
        let back = fb.knee_deg_from_encoder_deg(e).unwrap();
        assert!(
            (back - knee).abs() < 1e-9,
            "knee {knee} -> enc {e} -> {back}"
        );
    }
    let (lo, hi) = fb.covered_encoder_range_deg();
    for e in sweep(lo, hi, 0.01) {
        let back = fb
            .encoder_deg_from_knee_deg(fb.knee_deg_from_encoder_deg(e).unwrap())
            .unwrap();
        assert!((back - e).abs() < 1e-9, "enc {e} -> {back}");
    }
}

#[test]
fn covers_at_least_minus_5_to_95_deg() {
    let fb = default_bar();
    for knee in sweep(-5.0, 95.0, 0.5) {
        assert!(fb.encoder_deg_from_knee_deg(knee).is_ok(), "{knee}");
    }
    // The rod stroke 0..150 mm maps to −4.19..91.40 deg (eq. 10), inside the covered range.
    for rod in [0.0, 150.0] {
        assert!(
            fb.encoder_deg_from_knee_deg(knee_deg_from_rod_mm(rod))
                .is_ok()
        );
    }
}

#[test]
fn encoder_angle_is_accepted_in_any_turn() {
    let fb = default_bar();
    let e = fb.encoder_deg_from_knee_deg(37.0).unwrap();
    for turn in [-720.0, -360.0, 360.0, 1080.0] {
        let k = fb.knee_deg_from_encoder_deg(e + turn).unwrap();
        assert!((k - 37.0).abs() < 1e-9, "{turn}: {k}");
    }
    // A reading given as −180..180: the working range is 156..209 deg, i.e. −204..−151 deg.
    let k = fb.knee_deg_from_encoder_deg(e - 360.0).unwrap();
    assert!((k - 37.0).abs() < 1e-9);
}

#[test]
fn literal_eq6_gives_the_same_knee_angle() {
    // θ3 = 2·atan((A + √(A²+B²−C²))/(B + C)) as printed (branch Plus), from the config alone.
    let cfg = LinkageConfig::default();
    let fb = default_bar();
    let (a2, a3, a4) = (cfg.input_mm, cfg.coupler_mm, cfg.rocker_mm);
    let (lo, hi) = fb.covered_encoder_range_deg();
    for e in sweep(lo, hi, 0.25) {
        let t4 = (e + cfg.encoder_offset_deg).to_radians();
        let c1 = cfg.ground_mm + a4 * t4.cos();
        let c2 = a4 * t4.sin();
        let (a, b, c) = (
            -2.0 * c2 * a3,
            -2.0 * c1 * a3,
            a2 * a2 - a3 * a3 - c1 * c1 - c2 * c2,
        );
        let t3 = 2.0 * ((a + (a * a + b * b - c * c).sqrt()) / (b + c)).atan();
        let knee = t3.to_degrees() + cfg.phi_deg;
        let diff = (knee - fb.knee_deg_from_encoder_deg(e).unwrap()).rem_euclid(360.0);
        assert!(diff.min(360.0 - diff) < 1e-9, "enc {e}: {diff}");
    }
}

#[test]
fn sensitivity_matches_finite_differences_and_the_documented_band() {
    let fb = default_bar();
    let (e0, e90) = fb.encoder_range_deg();
    let (mut smin, mut smax) = (f64::INFINITY, 0.0_f64);
    for e in sweep(e0, e90, 0.1) {
        let s = fb.knee_per_encoder_deg(e).unwrap();
        let h = 1e-5;
        let fd = (fb.knee_deg_from_encoder_deg(e + h).unwrap()
            - fb.knee_deg_from_encoder_deg(e - h).unwrap())
            / (2.0 * h);
        assert!((s - fd).abs() < 1e-6, "enc {e}: {s} vs {fd}");
        smin = smin.min(s);
        smax = smax.max(s);
    }
    // docs/KINEMATICS.md: 1.82..2.65 over knee 0..90 deg, i.e. 0.160..0.233 deg per count.
    assert!(
        (smin - 1.825).abs() < 2e-3 && (smax - 2.649).abs() < 2e-3,
        "{smin} {smax}"
    );
    assert!(smin * DEG_PER_COUNT > 0.159 && smax * DEG_PER_COUNT < 0.234);
}

#[test]
fn geometry_that_does_not_close_is_an_error() {
    let cfg = LinkageConfig {
        ground_mm: 200.0,
        ..LinkageConfig::default()
    };
    assert!(matches!(
        FourBar::new(&cfg),
        Err(KinematicsError::DoesNotClose { what: "knee", discriminant_mm4, .. }) if discriminant_mm4 < 0.0
    ));
}

#[test]
fn other_construction_errors() {
    let d = LinkageConfig::default;
    let e = FourBar::new(&LinkageConfig {
        coupler_mm: -1.0,
        ..d()
    })
    .unwrap_err();
    assert!(
        matches!(&e, KinematicsError::Config(c) if c.key == "kinematics.coupler_mm"),
        "{e}"
    );
    // The coupler angles of knee −10 deg with φ = −60 deg exist only in the other assembly.
    let e = FourBar::new(&LinkageConfig {
        phi_deg: -60.0,
        ..d()
    })
    .unwrap_err();
    assert_eq!(e, KinematicsError::BranchMismatch { knee_deg: -10.0 });
    // The mirror assembly (branch minus) reaches the range but comes within 30 deg of a toggle.
    let e = FourBar::new(&LinkageConfig {
        branch: Branch::Minus,
        ..d()
    })
    .unwrap_err();
    assert!(matches!(e, KinematicsError::NearToggle { .. }), "{e}");
    let e = FourBar::new(&LinkageConfig {
        encoder_offset_deg: 250.0,
        ..d()
    })
    .unwrap_err();
    assert!(
        matches!(e, KinematicsError::EncoderRangeWraps { .. }),
        "{e}"
    );
    let e = FourBar::new(&LinkageConfig {
        min_toggle_margin_deg: 50.0,
        ..d()
    })
    .unwrap_err();
    assert!(
        matches!(e, KinematicsError::NearToggle { knee_deg, margin_deg, .. }
            if knee_deg == -10.0 && (margin_deg - 43.906).abs() < 1e-2),
        "{e}"
    );
    assert!(
        FourBar::new(&LinkageConfig {
            phi_deg: f64::NAN,
            ..d()
        })
        .is_err()
    );
}

#[test]
fn nan_and_out_of_range_inputs_are_errors() {
    let fb = default_bar();
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(matches!(
            fb.knee_deg_from_encoder_deg(bad),
            Err(KinematicsError::NotFinite {
                what: "encoder",
                ..
            })
        ));
        assert!(matches!(
            fb.encoder_deg_from_knee_deg(bad),
            Err(KinematicsError::NotFinite { what: "knee", .. })
        ));
        assert!(fb.closure_residual_mm(bad).is_err());
    }
    assert_eq!(
        fb.encoder_deg_from_knee_deg(120.0),
        Err(KinematicsError::OutOfRange {
            what: "knee",
            value_deg: 120.0,
            min_deg: -10.0,
            max_deg: 100.0
        })
    );
    let e = fb.knee_deg_from_encoder_deg(10.0).unwrap_err();
    assert!(
        matches!(
            e,
            KinematicsError::OutOfRange {
                what: "encoder",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("outside the covered range"), "{e}");
}

#[test]
fn linkage_config_serde_round_trip_and_lowercase_branch() {
    let cfg = LinkageConfig::default();
    let text = toml::to_string(&cfg).unwrap();
    assert!(text.contains("branch = \"plus\""), "{text}");
    assert_eq!(toml::from_str::<LinkageConfig>(&text).unwrap(), cfg);
    let minus: LinkageConfig = toml::from_str("branch = \"minus\"\nground_mm = 41.0").unwrap();
    assert_eq!((minus.branch, minus.ground_mm), (Branch::Minus, 41.0));
    assert!(toml::from_str::<LinkageConfig>("ground = 41.0").is_err());
    assert!(cfg.validate("kinematics").is_ok());
}

// ---- eq. 10 / 11, Table 1 ----

#[test]
fn eq10_matches_the_papers_rod_lengths() {
    // §5: knee 10..70 deg ↔ rod 139.05..38.98 mm.
    assert!((rod_mm_from_knee_deg(10.0) - 139.05).abs() < 0.01);
    assert!((rod_mm_from_knee_deg(70.0) - 38.9).abs() < 0.05);
    assert_eq!(rod_mm_from_knee_deg(0.0), 148.0);
}

#[test]
fn eq10_is_monotonic_on_its_domain() {
    let mut prev = f64::INFINITY;
    for k in sweep(ROD_POLY_MIN_KNEE_DEG, ROD_POLY_MAX_KNEE_DEG, 0.01) {
        let x = rod_mm_from_knee_deg(k);
        assert!(x < prev, "not decreasing at {k}");
        prev = x;
        assert!(rod_derivatives([k, 1.0, 0.0, 0.0])[1] < -0.26);
    }
    // ... and not beyond its stationary point at −8.09 deg.
    assert!(rod_mm_from_knee_deg(-10.0) < rod_mm_from_knee_deg(-8.0));
}

#[test]
fn eq11_inverts_eq10_within_0_15_deg_over_10_to_70() {
    for k in sweep(10.0, 70.0, 0.1) {
        let back = knee_deg_from_rod_mm_poly(rod_mm_from_knee_deg(k));
        assert!((back - k).abs() < 0.15, "{k}: {back}");
    }
}

#[test]
fn exact_inverse_round_trips() {
    for k in sweep(ROD_POLY_MIN_KNEE_DEG, ROD_POLY_MAX_KNEE_DEG, 0.01) {
        let back = knee_deg_from_rod_mm(rod_mm_from_knee_deg(k));
        assert!((back - k).abs() < 1e-9, "{k}: {back}");
    }
    for x in sweep(0.0, 150.0, 0.01) {
        let back = rod_mm_from_knee_deg(knee_deg_from_rod_mm(x));
        assert!((back - x).abs() < 1e-9, "{x}: {back}");
    }
    // The stroke ends, clamping beyond the domain, NaN.
    assert!((knee_deg_from_rod_mm(150.0) - -4.1937).abs() < 1e-3);
    assert!((knee_deg_from_rod_mm(0.0) - 91.3961).abs() < 1e-3);
    assert_eq!(knee_deg_from_rod_mm(400.0), ROD_POLY_MIN_KNEE_DEG);
    assert_eq!(knee_deg_from_rod_mm(-400.0), ROD_POLY_MAX_KNEE_DEG);
    assert!(knee_deg_from_rod_mm(f64::NAN).is_nan());
}

#[test]
fn rod_derivatives_match_finite_differences() {
    // θ(t) = 40 + 30·sin(0.7 t) + 5·cos(1.3 t), deg.
    let knee = |t: f64| 40.0 + 30.0 * (0.7 * t).sin() + 5.0 * (1.3 * t).cos();
    let knee_d = |t: f64| {
        [
            knee(t),
            21.0 * (0.7 * t).cos() - 6.5 * (1.3 * t).sin(),
            -14.7 * (0.7 * t).sin() - 8.45 * (1.3 * t).cos(),
            -10.29 * (0.7 * t).cos() + 10.985 * (1.3 * t).sin(),
        ]
    };
    let x = |t: f64| rod_mm_from_knee_deg(knee(t));
    let h = 1e-3;
    for i in 0..40 {
        let t = 0.37 * i as f64;
        let d = rod_derivatives(knee_d(t));
        let fd1 = (x(t + h) - x(t - h)) / (2.0 * h);
        let fd2 = (x(t + h) - 2.0 * x(t) + x(t - h)) / (h * h);
        let fd3 =
            (x(t + 2.0 * h) - 2.0 * x(t + h) + 2.0 * x(t - h) - x(t - 2.0 * h)) / (2.0 * h * h * h);
        assert!((d[0] - x(t)).abs() < 1e-12);
        assert!(
            (d[1] - fd1).abs() < 1e-5 * (1.0 + d[1].abs()),
            "t {t}: {} vs {fd1}",
            d[1]
        );
        assert!(
            (d[2] - fd2).abs() < 1e-3 * (1.0 + d[2].abs()),
            "t {t}: {} vs {fd2}",
            d[2]
        );
        assert!(
            (d[3] - fd3).abs() < 1e-2 * (1.0 + d[3].abs()),
            "t {t}: {} vs {fd3}",
            d[3]
        );
    }
}

#[test]
fn knee_rate_inverts_the_rod_rate() {
    for k in sweep(0.0, 90.0, 1.0) {
        let rate = knee_rate_from_rod_rate(k, -25.0);
        let x1 = rod_derivatives([k, rate, 0.0, 0.0])[1];
        assert!((x1 + 25.0).abs() < 1e-12, "{k}");
        assert!(rate > 0.0, "retracting the rod flexes the knee");
    }
    assert!(knee_rate_from_rod_rate(-50.0, 10.0).is_finite());
    assert!(knee_rate_from_rod_rate(f64::NAN, 10.0).is_nan());
}

proptest! {
    #[test]
    fn any_f64_never_panics(v in any::<f64>()) {
        let fb = default_bar();
        let _ = fb.knee_deg_from_encoder_deg(v);
        let _ = fb.encoder_deg_from_knee_deg(v);
        let _ = fb.closure_residual_mm(v);
        let _ = fb.knee_per_encoder_deg(v);
        let _ = rod_mm_from_knee_deg(v);
        let _ = rod_derivatives([v, v, v, v]);
        let _ = knee_deg_from_rod_mm_poly(v);
        let _ = knee_deg_from_rod_mm(v);
        let _ = knee_rate_from_rod_rate(v, v);
    }

    #[test]
    fn wrapped_readings_agree(e in 156.3f64..208.4, turns in -5i32..5) {
        let fb = default_bar();
        let a = fb.knee_deg_from_encoder_deg(e).unwrap();
        let b = fb.knee_deg_from_encoder_deg(e + 360.0 * turns as f64).unwrap();
        prop_assert!((a - b).abs() < 1e-6);
    }

    #[test]
    fn any_linkage_never_panics(
        g in any::<f64>(), a2 in 0.0f64..200.0, a3 in 0.0f64..200.0, a4 in 0.0f64..200.0,
        phi in -400.0f64..400.0, off in -400.0f64..400.0, minus in any::<bool>(),
    ) {
        let cfg = LinkageConfig {
            ground_mm: g, input_mm: a2, coupler_mm: a3, rocker_mm: a4, phi_deg: phi,
            encoder_offset_deg: off, branch: if minus { Branch::Minus } else { Branch::Plus },
            ..LinkageConfig::default()
        };
        if let Ok(fb) = FourBar::new(&cfg) {
            let (lo, hi) = fb.covered_encoder_range_deg();
            let k = fb.knee_deg_from_encoder_deg(0.5 * (lo + hi)).unwrap();
            let e = fb.encoder_deg_from_knee_deg(k).unwrap();
            prop_assert!((e - 0.5 * (lo + hi)).abs() < 1e-6);
        }
    }
}
