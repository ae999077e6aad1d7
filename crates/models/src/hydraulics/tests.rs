//! Tests of the configuration: areas and volumes against Tables 2–3, validation, serde.

use super::*;

pub(super) fn cfg() -> HydraulicsConfig {
    HydraulicsConfig::default()
}

#[test]
fn areas_match_tables_2_and_3() {
    let c = cfg();
    // A1 = π·20²/4, A2 = π·(20² − 10²)/4, Ā = (A1 + A2)/2 (eq. 15, Table 2: 274.8894 mm²)
    assert!((c.cap_area_mm2() - 314.159).abs() < 0.01);
    assert!((c.annulus_area_mm2() - 235.619).abs() < 0.01);
    assert!((c.mean_area_mm2() - 274.89).abs() < 0.01);
    assert!((c.mean_area_mm2() - 274.8894).abs() < 1e-4);
    // Table 2: Vt = 41,233 mm³ = Ā·150 mm (the paper neglects the dead volumes)
    assert!((c.paper_total_volume_mm3() - 41_233.0).abs() < 1.0);
    // 0.8 cc/rev through 6:1: 800 mm³ / 6 / 60 s per motor rpm
    assert!((c.flow_per_motor_rpm_mm3_s() - 2.2222).abs() < 1e-4);
}

#[test]
fn chamber_volumes_follow_corrected_eq_14() {
    let c = cfg();
    let (v1, v2) = c.chamber_volumes_mm3(0.0);
    assert!((v1 - 5000.0).abs() < 1e-9);
    assert!((v2 - (5000.0 + 235.619 * 150.0)).abs() < 0.1);
    let (v1, v2) = c.chamber_volumes_mm3(150.0);
    assert!((v1 - (5000.0 + 314.159 * 150.0)).abs() < 0.1);
    assert!(
        (v2 - 5000.0).abs() < 1e-9,
        "chamber 2 shrinks as the rod extends"
    );
}

#[test]
fn hydraulic_natural_frequency_is_several_hundred_hz() {
    let c = cfg();
    let f_mid = c.hydraulic_natural_frequency_hz(75.0);
    let f_0 = c.hydraulic_natural_frequency_hz(0.0);
    let f_s = c.hydraulic_natural_frequency_hz(150.0);
    println!("ω_h/2π: {f_0:.1} Hz at 0 mm, {f_mid:.1} Hz at 75 mm, {f_s:.1} Hz at 150 mm");
    // hand computation with V⁰ = 5 cm³, β = 1.72e9 Pa, m = 1.6 kg
    assert!((f_mid - 401.0).abs() < 1.0, "{f_mid}");
    assert!((f_0 - 758.0).abs() < 1.0, "{f_0}");
    assert!((f_s - 595.0).abs() < 1.0, "{f_s}");
    // the 20 µs step resolves the stiffest of them with ω·h ≈ 0.1
    let omega_h = 2.0 * std::f64::consts::PI * f_0 * c.step_us * 1e-6;
    assert!(omega_h < 0.1, "{omega_h}");
}

#[test]
fn default_configs_are_valid() {
    assert_eq!(cfg().validate("hydraulics"), Ok(()));
    assert_eq!(MotorConfig::default().validate("motor"), Ok(()));
}

#[test]
fn validation_names_the_field() {
    let bad = |f: fn(&mut HydraulicsConfig), key: &str| {
        let mut c = cfg();
        f(&mut c);
        let e = c.validate("hydraulics").unwrap_err();
        assert_eq!(e.key, key, "{e}");
    };
    bad(|c| c.bore_mm = f64::NAN, "hydraulics.bore_mm");
    bad(|c| c.rod_diameter_mm = 20.0, "hydraulics.rod_diameter_mm");
    bad(|c| c.bulk_modulus_bar = -1.0, "hydraulics.bulk_modulus_bar");
    bad(
        |c| c.pump_internal_leak_mm3_s_bar = -0.1,
        "hydraulics.pump_internal_leak_mm3_s_bar",
    );
    bad(|c| c.relief_bar = 5.0, "hydraulics.relief_bar");
    bad(|c| c.mass_kg = 0.0, "hydraulics.mass_kg");
    bad(|c| c.initial_rod_mm = 151.0, "hydraulics.initial_rod_mm");
    // RK4's stability of the fixed step: too coarse for the valves, the end stop, the pilot
    // spool (checked for the `rk4` integrator only; `rosenbrock` is A-stable)
    let bad_rk4 = |f: fn(&mut HydraulicsConfig)| {
        let mut c = cfg();
        f(&mut c);
        assert_eq!(c.validate("hydraulics"), Ok(()), "rosenbrock takes it");
        c.integrator = Integrator::Rk4;
        assert_eq!(
            c.validate("hydraulics").unwrap_err().key,
            "hydraulics.step_us"
        );
    };
    bad_rk4(|c| c.step_us = 100.0);
    bad_rk4(|c| c.relief_conductance_mm3_s_bar = 50_000.0);
    bad_rk4(|c| c.end_stop_stiffness_n_per_mm = 1e7);
    bad_rk4(|c| c.coulomb_friction_n = 1000.0);
    // rosenbrock: the hydraulic mode must be resolved, the pilot lag too
    bad(
        |c| c.implicit_step_us = 800.0,
        "hydraulics.implicit_step_us",
    );
    bad(
        |c| c.pilot_time_constant_ms = 0.15,
        "hydraulics.implicit_step_us",
    );
    // a finer step makes the stiff settings acceptable again
    let mut c = cfg();
    c.integrator = Integrator::Rk4;
    c.relief_conductance_mm3_s_bar = 50_000.0;
    c.step_us = 5.0;
    assert_eq!(c.validate("hydraulics"), Ok(()));
}

#[test]
fn config_reads_from_toml_and_rejects_unknown_keys() {
    let c: HydraulicsConfig = toml::from_str("load_force_n = 150.0\nstep_us = 10.0").unwrap();
    assert_eq!(c.load_force_n, 150.0);
    assert_eq!(c.step_us, 10.0);
    assert_eq!(c.bore_mm, 20.0);
    assert!(toml::from_str::<HydraulicsConfig>("bore = 20.0").is_err());
    let m: MotorConfig = toml::from_str("response_hz = 30.0").unwrap();
    assert_eq!(m.max_speed_rpm, 5000.0);
    assert!(toml::from_str::<MotorConfig>("speed = 1").is_err());
}

#[test]
fn new_rejects_bad_start_and_starts_in_equilibrium() {
    let c = cfg();
    for x in [f64::NAN, -1.0, 150.5] {
        let e = EhaPlant::new(&c, x).unwrap_err();
        assert_eq!(e.key, "hydraulics.initial_rod_mm");
    }
    let mut bad = cfg();
    bad.stroke_mm = 0.0;
    assert_eq!(
        EhaPlant::new(&bad, 0.0).unwrap_err().key,
        "hydraulics.stroke_mm"
    );
    // with a spring and a load, the rod starts at rest with the forces balanced
    for load in [-300.0, 0.0, 200.0] {
        let mut c = cfg();
        c.spring_n_per_m = 2000.0;
        c.load_force_n = load;
        let plant = EhaPlant::new(&c, 75.0).unwrap();
        let s = plant.snapshot();
        assert_eq!(s.rod_mm, 75.0);
        assert_eq!(s.rod_mm_s, 0.0);
        let net = s.p1_bar * 1e5 * c.cap_area_mm2() * 1e-6
            - s.p2_bar * 1e5 * c.annulus_area_mm2() * 1e-6
            - 2000.0 * 0.075
            - load;
        assert!(net.abs() < 1e-9, "load {load}: net force {net} N");
        assert!(s.p1_bar.min(s.p2_bar) >= c.reservoir_bar - 1e-12);
        assert_eq!(s.end_stop, 0);
    }
}
