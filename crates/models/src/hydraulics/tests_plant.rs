//! Dynamic tests of the plant: steady speeds, valves, end stops, holding, convergence.

use super::tests::cfg;
use super::*;
use proptest::prelude::*;

/// Control period of the runs, s (1 kHz).
const PERIOD: f64 = 1e-3;
/// Absolute zero, bar gauge.
const FLOOR_BAR: f64 = -1.01325;

/// Runs `plant` for `seconds` with the motor speed `rpm(t)` sampled at period boundaries.
fn run(plant: &mut EhaPlant, seconds: f64, rpm: impl Fn(f64) -> f64) -> Vec<PlantSnapshot> {
    let n = (seconds / PERIOD).round() as usize;
    (0..n)
        .map(|k| {
            let t = k as f64 * PERIOD;
            plant.advance(PERIOD, rpm(t), rpm(t + PERIOD));
            plant.snapshot()
        })
        .collect()
}

/// Runs the plant behind the motor model: command → motor speed → plant, per period.
fn run_with_motor(
    plant: &mut EhaPlant,
    seconds: f64,
    command: impl Fn(f64) -> f64,
) -> Vec<PlantSnapshot> {
    let mut motor = MotorModel::new(&MotorConfig::default());
    let n = (seconds / PERIOD).round() as usize;
    (0..n)
        .map(|k| {
            let before = motor.speed_rpm();
            motor.advance(command(k as f64 * PERIOD), PERIOD, 20e-6);
            plant.advance(PERIOD, before, motor.speed_rpm());
            plant.snapshot()
        })
        .collect()
}

fn plant_with(load_n: f64, x0_mm: f64, edit: impl Fn(&mut HydraulicsConfig)) -> EhaPlant {
    let mut c = cfg();
    c.load_force_n = load_n;
    edit(&mut c);
    EhaPlant::new(&c, x0_mm).unwrap()
}

/// Ideal pump flow, mm³/s, computed from the config's fields (not the model's helper).
fn ideal_flow(c: &HydraulicsConfig, motor_rpm: f64) -> f64 {
    c.displacement_cc_per_rev * 1000.0 * motor_rpm / c.gear_ratio / 60.0
}

/// Mean rod speed over samples `a..b` (1 ms apart), mm/s.
fn mean_speed(r: &[PlantSnapshot], a: usize, b: usize) -> f64 {
    (r[b].rod_mm - r[a].rod_mm) / ((b - a) as f64 * PERIOD)
}

/// Checks a steady speed `v` against eq. 12–14 by hand: it equals (flow − `leak`)/`area` to
/// 0.01 % of that (measured: ~1e-11), and it is measurably below the leak-free flow/area (by
/// at least half the leakage's share), so the test tells "less leakage" from "no leakage": the
/// leakage is 1.4–2.3 % of the flow at ±200 N and 4.5–6.4 % at ±600 N, 140–640 times the
/// tolerance.
fn assert_speed_is_flow_less_leakage(what: &str, v: f64, flow: f64, leak: f64, area: f64) {
    let expected = (flow - leak) / area;
    let leak_free = flow / area;
    let leak_share = leak / flow;
    println!(
        "{what}: {v:.6} mm/s, (Q − leak)/A {expected:.6}, Q/A {leak_free:.6} mm/s, \
         leakage {:.2} % of Q, |v − expected| {:.2e} of expected",
        leak_share * 100.0,
        (v - expected).abs() / expected.abs()
    );
    assert!(
        leak_share > 0.01 && leak_share < 0.1,
        "{what}: leakage {leak} of {flow} mm³/s"
    );
    assert!(
        (v - expected).abs() < 1e-4 * expected.abs(),
        "{what}: {v} mm/s vs (Q − leak)/A = {expected} mm/s"
    );
    assert!(
        leak_free.abs() - v.abs() > 0.5 * leak_share * leak_free.abs(),
        "{what}: {v} mm/s is not measurably below the leak-free {leak_free} mm/s"
    );
}

#[test]
fn extending_speed_is_pump_flow_over_cap_area_less_leakage() {
    // a resistive load against extension makes the cap side the driven chamber; the heavier
    // load raises p1 and with it the leakage
    for load_n in [200.0, 600.0] {
        let mut plant = plant_with(load_n, 40.0, |_| {});
        let c = plant.config().clone();
        let r = run(&mut plant, 0.8, |_| 3000.0);
        let v = mean_speed(&r, 500, 799);
        let s = r[650];
        let (p1, p2, pr) = (s.p1_bar, s.p2_bar, c.reservoir_bar);
        assert!(
            s.pilot_open_1 < 1e-6 && p1 > pr && p1 < c.relief_bar,
            "line 1 closed: {s:?}"
        );
        // eq. 12 and 14 by hand: what reaches chamber 1 is pump flow less every leak out of
        // line 1
        let leak = (c.pump_internal_leak_mm3_s_bar + c.cylinder_internal_leak_mm3_s_bar)
            * (p1 - p2)
            + (c.pump_external_leak_mm3_s_bar + c.cylinder_external_leak_mm3_s_bar) * (p1 - pr);
        assert_speed_is_flow_less_leakage(
            &format!("extend +3000 rpm, {load_n} N, p1 {p1:.3} p2 {p2:.3} bar"),
            v,
            ideal_flow(&c, 3000.0),
            leak,
            c.cap_area_mm2(),
        );
    }
}

#[test]
fn retracting_speed_is_pump_flow_over_annulus_less_leakage() {
    // a resistive load pulling the rod out makes the rod side the driven chamber
    for load_n in [-200.0, -600.0] {
        let mut plant = plant_with(load_n, 120.0, |_| {});
        let c = plant.config().clone();
        let r = run(&mut plant, 0.8, |_| -3000.0);
        let v = mean_speed(&r, 500, 799);
        let s = r[650];
        let (p1, p2, pr) = (s.p1_bar, s.p2_bar, c.reservoir_bar);
        assert!(
            s.pilot_open_2 < 1e-6 && p2 > pr && p2 < c.relief_bar,
            "line 2 closed: {s:?}"
        );
        let leak = (c.pump_internal_leak_mm3_s_bar + c.cylinder_internal_leak_mm3_s_bar)
            * (p2 - p1)
            + (c.pump_external_leak_mm3_s_bar + c.cylinder_external_leak_mm3_s_bar) * (p2 - pr);
        assert_speed_is_flow_less_leakage(
            &format!("retract −3000 rpm, {load_n} N, p1 {p1:.3} p2 {p2:.3} bar"),
            v,
            -ideal_flow(&c, 3000.0),
            -leak,
            c.annulus_area_mm2(),
        );
    }
}

#[test]
fn speeds_at_the_5000_rpm_limit() {
    let c = cfg();
    let q = ideal_flow(&c, 5000.0);
    let cases = [
        (200.0, 40.0, 5000.0),
        (0.0, 40.0, 5000.0),
        (0.0, 120.0, -5000.0),
        (-200.0, 120.0, -5000.0),
    ];
    for (load, x0, rpm) in cases {
        let mut plant = plant_with(load, x0, |_| {});
        let r = run(&mut plant, 0.6, |_| rpm);
        let v = mean_speed(&r, 300, 599);
        println!(
            "{rpm:+} rpm, load {load:+} N: {v:+.3} mm/s (Q/A1 {:.3}, Q/A2 {:.3}), p1 {:.2} p2 {:.2} bar",
            q / c.cap_area_mm2(),
            q / c.annulus_area_mm2(),
            r[599].p1_bar,
            r[599].p2_bar
        );
        let bound = q / c.annulus_area_mm2();
        assert!(v.abs() <= bound && v.abs() > 0.95 * q / c.cap_area_mm2());
    }
}

#[test]
fn extension_draws_makeup_flow_for_the_area_difference() {
    let mut plant = plant_with(200.0, 20.0, |_| {});
    let c = plant.config().clone();
    let r = run(&mut plant, 0.6, |_| 5000.0);
    let s = r[599];
    let area_diff = c.cap_area_mm2() - c.annulus_area_mm2();
    let needed = area_diff * s.rod_mm_s;
    println!(
        "extend 5000 rpm: ẋ {:.3} mm/s, make-up {:.1} mm³/s, (A1−A2)ẋ {:.1}",
        s.rod_mm_s, s.makeup_mm3_s, needed
    );
    assert!(s.makeup_mm3_s >= needed && s.makeup_mm3_s < needed + 0.02 * needed);
    // volume balance of the circuit: what comes from the reservoir is what the cylinder takes
    let net = s.makeup_mm3_s - s.vent_mm3_s - s.relief_mm3_s - s.leakage_mm3_s;
    assert!((net - needed).abs() < 1e-3 * needed, "{net} vs {needed}");
    assert_eq!(s.relief_mm3_s, 0.0);
}

#[test]
fn retraction_vents_the_cap_surplus_and_does_not_run_on_the_relief() {
    let mut plant = plant_with(0.0, 140.0, |_| {});
    let c = plant.config().clone();
    let r = run(&mut plant, 0.8, |_| -5000.0);
    let v = mean_speed(&r, 400, 799);
    let s = r[799];
    let q = ideal_flow(&c, 5000.0);
    let surplus = (c.cap_area_mm2() - c.annulus_area_mm2()) * -v;
    println!(
        "retract 5000 rpm, no load: {v:.3} mm/s, vent {:.1} mm³/s (surplus {surplus:.1}), p1 {:.2} p2 {:.2}",
        s.vent_mm3_s, s.p1_bar, s.p2_bar
    );
    assert!(-v > 0.97 * q / c.annulus_area_mm2(), "{v}");
    assert!((s.vent_mm3_s - surplus).abs() < 0.03 * surplus);
    assert_eq!(s.relief_mm3_s, 0.0);
    assert!(s.p1_bar.max(s.p2_bar) < 10.0);
}

#[test]
fn without_pilot_checks_retraction_is_throttled_onto_the_relief_valve() {
    // the circuit without POCVs: the cap surplus has nowhere to go but the pump, so the rod
    // runs at Q/A1 and line 2 spills (A1 − A2)/A1 of the pump flow over its 35 bar relief
    let mut plant = plant_with(0.0, 140.0, |c| c.pilot_conductance_mm3_s_bar = 0.0);
    let c = plant.config().clone();
    let r = run(&mut plant, 0.8, |_| -5000.0);
    let v = mean_speed(&r, 400, 799);
    let s = r[799];
    let q = ideal_flow(&c, 5000.0);
    println!(
        "retract without POCV: {v:.3} mm/s, relief {:.1} mm³/s, p1 {:.2} p2 {:.2}",
        s.relief_mm3_s, s.p1_bar, s.p2_bar
    );
    assert!(-v < 1.01 * q / c.cap_area_mm2(), "{v}");
    assert!(s.p2_bar > c.relief_bar && s.relief_mm3_s > 0.2 * q);
}

#[test]
fn end_stop_holds_within_half_a_mm_and_the_pressure_is_relieved() {
    let c = cfg();
    for (x0, rpm, stop, load) in [
        (140.0, 5000.0, 150.0, 200.0),
        (140.0, 5000.0, 150.0, 0.0),
        (10.0, -5000.0, 0.0, 0.0),
    ] {
        let mut plant = plant_with(load, x0, |_| {});
        let r = run_with_motor(&mut plant, 1.0, |_| rpm);
        let beyond = r
            .iter()
            .map(|s| {
                if stop > 0.0 {
                    s.rod_mm - stop
                } else {
                    -s.rod_mm
                }
            })
            .fold(f64::MIN, f64::max);
        let s = r[999];
        let p_high = if rpm > 0.0 { s.p1_bar } else { s.p2_bar };
        println!(
            "stop {stop}: beyond {beyond:.4} mm, x {:.4}, p {p_high:.3} bar, relief {:.1} mm³/s",
            s.rod_mm, s.relief_mm3_s
        );
        assert!(beyond < 0.5 && (s.rod_mm - stop).abs() < 0.5);
        assert_eq!(s.end_stop, if stop > 0.0 { 1 } else { -1 });
        assert!(p_high > c.relief_bar && p_high < c.relief_bar + 2.0);
        // the pump's flow, less its leakage at 35 bar, goes over the relief valve
        assert!(s.relief_mm3_s > 0.9 * ideal_flow(&c, 5000.0));
    }
}

#[test]
fn pressures_stay_between_the_cavitation_floor_and_the_relief_setting() {
    // bang-bang through the motor model, hitting both stops, for two charge pressures
    for pr in [2.0, 0.0] {
        let mut plant = plant_with(0.0, 75.0, |c| c.reservoir_bar = pr);
        let c = plant.config().clone();
        let r = run_with_motor(&mut plant, 16.0, |t| {
            if (t / 4.0) as i64 % 2 == 0 {
                5000.0
            } else {
                -5000.0
            }
        });
        let p_max = r
            .iter()
            .map(|s| s.p1_bar.max(s.p2_bar))
            .fold(f64::MIN, f64::max);
        let p_min = r
            .iter()
            .map(|s| s.p1_bar.min(s.p2_bar))
            .fold(f64::MAX, f64::min);
        let x_max = r.iter().map(|s| s.rod_mm).fold(f64::MIN, f64::max);
        let x_min = r.iter().map(|s| s.rod_mm).fold(f64::MAX, f64::min);
        println!(
            "reservoir {pr} bar: p in [{p_min:.3}, {p_max:.3}] bar, x in [{x_min:.3}, {x_max:.3}] mm"
        );
        assert!(p_max < c.relief_bar + 2.0, "{p_max}");
        assert!(p_min >= FLOOR_BAR, "{p_min}");
        assert!(x_max > 149.9 && x_min < 0.1, "both stops reached");
        assert!(r.iter().any(|s| s.end_stop == 1) && r.iter().any(|s| s.end_stop == -1));
    }
}

#[test]
fn zero_speed_holds_the_rod_by_hydraulic_lock() {
    let mut plant = plant_with(0.0, 75.0, |_| {});
    let c = plant.config().clone();
    let r = run(&mut plant, 2.0, |_| 0.0);
    let drift = r[1999].rod_mm - 75.0;
    // the only motion is leakage: the charge pressure on the rod area, p_R·(A1 − A2), is
    // held by chamber 2 at p2 − p1 = p_R·(A1/A2 − 1); every leak out of chamber 2 at that
    // pressure difference, over A2, bounds the creep speed
    let dp = c.reservoir_bar * (c.cap_area_mm2() / c.annulus_area_mm2() - 1.0);
    let leaks = c.pump_internal_leak_mm3_s_bar
        + c.pump_external_leak_mm3_s_bar
        + c.cylinder_internal_leak_mm3_s_bar
        + c.cylinder_external_leak_mm3_s_bar;
    let bound = leaks * dp / c.annulus_area_mm2() * 2.0;
    println!("hold 2 s: drift {drift:.4} mm (leakage bound {bound:.4} mm)");
    assert!(drift.abs() < bound && drift.abs() < 0.2);
    assert!(r.iter().all(|s| s.rod_mm_s.abs() < 0.1));
}

#[test]
fn step_20_us_and_10_us_agree_to_1e_4_mm() {
    // reversals every ~0.6 s with a 6 Hz ripple: both pilot checks open and close
    let tau = 2.0 * std::f64::consts::PI;
    let profile = |t: f64| 4500.0 * (tau * 0.8 * t).sin() + 800.0 * (tau * 6.0 * t).sin();
    // (RK4's convergence; `rosenbrock` against RK4 is in tests_integrator.rs)
    let mut coarse = plant_with(0.0, 75.0, |c| c.integrator = Integrator::Rk4);
    let mut fine = plant_with(0.0, 75.0, |c| {
        c.integrator = Integrator::Rk4;
        c.step_us = 10.0;
    });
    let a = run(&mut coarse, 1.0, profile);
    let b = run(&mut fine, 1.0, profile);
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x.rod_mm - y.rod_mm).abs())
        .fold(0.0, f64::max);
    let dp = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x.p1_bar - y.p1_bar).abs())
        .fold(0.0, f64::max);
    let travel = a.iter().map(|s| s.rod_mm).fold(f64::MIN, f64::max)
        - a.iter().map(|s| s.rod_mm).fold(f64::MAX, f64::min);
    println!(
        "20 vs 10 µs: max |Δx| {worst:.3e} mm, max |Δp1| {dp:.3e} bar over {travel:.2} mm of travel"
    );
    assert!(worst < 1e-4, "{worst}");
    assert!(travel > 10.0);
}

#[test]
fn motor_speed_is_interpolated_linearly_inside_a_period() {
    // one 2 ms period ramping 0 → 4000 rpm is the same as two 1 ms halves via 2000 rpm
    let mut one = plant_with(0.0, 75.0, |_| {});
    let mut two = plant_with(0.0, 75.0, |_| {});
    for _ in 0..50 {
        one.advance(2e-3, 0.0, 4000.0);
        two.advance(1e-3, 0.0, 2000.0);
        two.advance(1e-3, 2000.0, 4000.0);
    }
    let (a, b) = (one.snapshot(), two.snapshot());
    assert!((a.rod_mm - b.rod_mm).abs() < 1e-9, "{a:?} {b:?}");
    assert!((a.p1_bar - b.p1_bar).abs() < 1e-6 && (a.p2_bar - b.p2_bar).abs() < 1e-6);
    assert_eq!(a.pump_flow_mm3_s, b.pump_flow_mm3_s);
}

#[test]
fn bad_time_arguments_leave_the_state_alone() {
    let mut plant = plant_with(0.0, 75.0, |_| {});
    let before = plant.snapshot();
    plant.advance(f64::NAN, 1000.0, 1000.0);
    plant.advance(-1e-3, 1000.0, 1000.0);
    plant.advance(0.0, 1000.0, 1000.0);
    assert_eq!(plant.snapshot(), before);
    // a non-finite load is 0 N
    plant.set_load_force_n(f64::NAN);
    plant.advance(PERIOD, 0.0, 0.0);
    assert!(plant.snapshot().rod_mm.is_finite());
}

fn speed() -> impl Strategy<Value = f64> {
    prop_oneof![
        -20_000.0..20_000.0f64,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(1e300),
        Just(-1e300),
        any::<f64>(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn arbitrary_motor_speeds_never_give_nan(
        speeds in proptest::collection::vec(speed(), 2..40),
        x0 in 0.0..150.0f64,
        dt_ms in 0.5..20.0f64,
    ) {
        let mut plant = plant_with(0.0, x0, |_| {});
        for w in speeds.windows(2) {
            plant.advance(dt_ms * 1e-3, w[0], w[1]);
            let s = plant.snapshot();
            for v in [s.rod_mm, s.rod_mm_s, s.rod_mm_s2, s.p1_bar, s.p2_bar, s.pump_flow_mm3_s,
                      s.q1_mm3_s, s.q2_mm3_s, s.leakage_mm3_s, s.makeup_mm3_s, s.relief_mm3_s] {
                prop_assert!(v.is_finite(), "{s:?}");
            }
            prop_assert!(s.rod_mm > -1.0 && s.rod_mm < 151.0, "{s:?}");
            prop_assert!(s.p1_bar >= FLOOR_BAR && s.p2_bar >= FLOOR_BAR);
        }
    }
}
