//! The `rosenbrock` integrator (100 µs) against the reference RK4 at 5 µs (issue 15): closed-loop
//! tracking on the paper's sine, open-loop speeds, the hydraulic natural frequency, end stops
//! and relief valves. See: #15

use super::tests::cfg;
use super::*;
use crate::control::{ControlModel, Controller, ControllerConfig};
use crate::kinematics::knee_deg_from_rod_mm;
use crate::trajectory::{PlannerConfig, Trajectory};

/// The paper's control period, s (500 Hz).
const PERIOD: f64 = 2e-3;
/// Motor model substep, s (the batch's `step_us`).
const MOTOR_SUBSTEP: f64 = 20e-6;

/// RK4 at 5 µs, the reference.
fn reference_cfg() -> HydraulicsConfig {
    HydraulicsConfig {
        integrator: Integrator::Rk4,
        step_us: 5.0,
        ..cfg()
    }
}

/// The integrator under test at its default step.
fn implicit_cfg() -> HydraulicsConfig {
    HydraulicsConfig {
        integrator: Integrator::Rosenbrock,
        ..cfg()
    }
}

/// Tracking errors of the true knee angle over t ≥ `settle_s`, deg, and the knee trace.
#[derive(Debug)]
struct Tracking {
    max_deg: f64,
    rms_deg: f64,
    knee_deg: Vec<f64>,
}

/// The paper's experiment without processes: default SMC and observer on the true rod length,
/// the motor model, the plant `c`, the 0.1 Hz 10°→70° sine for `seconds`.
fn closed_loop(c: &HydraulicsConfig, seconds: f64, settle_s: f64) -> Tracking {
    let traj = Trajectory::new(&PlannerConfig::default()).unwrap();
    let start = traj.sample(0.0);
    let mut plant = EhaPlant::new(c, start.rod_mm).unwrap();
    let mut motor = MotorModel::new(&MotorConfig::default());
    let mut ctl = Controller::new(
        &ControllerConfig::default(),
        &ControlModel::default(),
        PERIOD,
    )
    .unwrap();
    let n = (seconds / PERIOD).round() as usize;
    let (mut max, mut sum2, mut count) = (0.0f64, 0.0, 0usize);
    let mut knee_deg = Vec::with_capacity(n + 1);
    for k in 0..=n {
        let t = k as f64 * PERIOD;
        let r = traj.sample(t);
        let rod = plant.snapshot().rod_mm;
        let knee = knee_deg_from_rod_mm(rod);
        knee_deg.push(knee);
        if t >= settle_s - 1e-9 {
            let e = knee - r.knee_deg;
            max = max.max(e.abs());
            sum2 += e * e;
            count += 1;
        }
        let out = ctl.step(rod, &r);
        let before = motor.speed_rpm();
        motor.advance(out.speed_rpm, PERIOD, MOTOR_SUBSTEP);
        plant.advance(PERIOD, before, motor.speed_rpm());
    }
    Tracking {
        max_deg: max,
        rms_deg: (sum2 / count as f64).sqrt(),
        knee_deg,
    }
}

#[test]
fn closed_loop_tracking_matches_rk4_at_5_us_within_5_millidegrees() {
    // the paper's 30 s run, errors over 10..=30 s as `polyknee batch` reports them
    let a = closed_loop(&reference_cfg(), 30.0, 10.0);
    let b = closed_loop(&implicit_cfg(), 30.0, 10.0);
    let d_max = (a.max_deg - b.max_deg).abs();
    let d_rms = (a.rms_deg - b.rms_deg).abs();
    let worst = a
        .knee_deg
        .iter()
        .zip(&b.knee_deg)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    println!(
        "rk4 5 us: max {:.5} rms {:.5} deg; rosenbrock 100 us: max {:.5} rms {:.5} deg; \
         |d max| {d_max:.2e} |d rms| {d_rms:.2e} deg, largest knee difference {worst:.2e} deg",
        a.max_deg, a.rms_deg, b.max_deg, b.rms_deg
    );
    assert!(d_max <= 0.005, "max tracking error differs by {d_max} deg");
    assert!(d_rms <= 0.005, "rms tracking error differs by {d_rms} deg");
    assert!(worst <= 0.005, "knee angles differ by up to {worst} deg");
}

/// Mean rod speed over 0.4..0.5 s at a constant motor command behind the motor model, mm/s.
fn open_loop_speed(c: &HydraulicsConfig, load_n: f64, x0_mm: f64, command_rpm: f64) -> f64 {
    let c = HydraulicsConfig {
        load_force_n: load_n,
        ..c.clone()
    };
    let mut plant = EhaPlant::new(&c, x0_mm).unwrap();
    let mut motor = MotorModel::new(&MotorConfig::default());
    let mut x = [0.0; 2];
    for k in 0..250 {
        let before = motor.speed_rpm();
        motor.advance(command_rpm, PERIOD, MOTOR_SUBSTEP);
        plant.advance(PERIOD, before, motor.speed_rpm());
        match k {
            199 => x[0] = plant.snapshot().rod_mm,
            249 => x[1] = plant.snapshot().rod_mm,
            _ => {}
        }
    }
    (x[1] - x[0]) / (50.0 * PERIOD)
}

#[test]
fn open_loop_rod_speed_matches_rk4_within_half_a_percent() {
    for (load, x0, rpm) in [
        (200.0, 40.0, 3000.0),
        (-200.0, 120.0, -3000.0),
        (600.0, 40.0, 5000.0),
        (-600.0, 120.0, -5000.0),
        (50.0, 75.0, 500.0),
        (50.0, 75.0, -1500.0),
    ] {
        let a = open_loop_speed(&reference_cfg(), load, x0, rpm);
        let b = open_loop_speed(&implicit_cfg(), load, x0, rpm);
        let rel = (a - b).abs() / a.abs();
        println!("{load} N, {rpm} rpm: rk4 {a:.5} mm/s, rosenbrock {b:.5} mm/s, {rel:.2e}");
        assert!(rel <= 0.005, "{load} N {rpm} rpm: {a} vs {b} mm/s");
    }
}

/// Ring-down of the plant alone at `x0_mm` after a load step 50 → 70 N at 0 rpm: the mean
/// frequency of the first eight periods of the rod speed (zero crossings, interpolated), Hz.
fn ring_frequency_hz(c: &HydraulicsConfig, x0_mm: f64) -> f64 {
    let mut plant = EhaPlant::new(c, x0_mm).unwrap();
    plant.set_load_force_n(70.0);
    let dt = 100e-6;
    let mut crossings = Vec::new();
    let mut last = plant.snapshot().rod_mm_s;
    for k in 1..400 {
        plant.advance(dt, 0.0, 0.0);
        let v = plant.snapshot().rod_mm_s;
        if k > 1 && last > 0.0 && v <= 0.0 {
            crossings.push((k as f64 - 1.0 + last / (last - v)) * dt);
        }
        last = v;
    }
    assert!(crossings.len() > 8, "only {} periods", crossings.len());
    8.0 / (crossings[8] - crossings[0])
}

#[test]
fn hydraulic_natural_frequency_matches_rk4_within_2_percent() {
    let c = cfg();
    for x0 in [40.0, 75.0, 139.0] {
        let a = ring_frequency_hz(&reference_cfg(), x0);
        let b = ring_frequency_hz(&implicit_cfg(), x0);
        let formula = c.hydraulic_natural_frequency_hz(x0);
        let rel = (a - b).abs() / a;
        println!(
            "x {x0} mm: rk4 {a:.2} Hz, rosenbrock {b:.2} Hz ({:.2} %), formula {formula:.1} Hz",
            rel * 100.0
        );
        assert!(rel <= 0.02, "x {x0} mm: {a} vs {b} Hz");
        assert!(
            (a - formula).abs() < 0.1 * formula,
            "rk4 {a} Hz, formula {formula} Hz"
        );
    }
}

#[test]
fn end_stops_and_relief_valves_stay_stable_and_match_rk4() {
    // 5000 rpm into each stop for 1.5 s: the relief valve takes the full pump flow
    for (x0, rpm, stop) in [(140.0, 5000.0, 150.0), (10.0, -5000.0, 0.0)] {
        let run = |c: &HydraulicsConfig| {
            let mut plant = EhaPlant::new(c, x0).unwrap();
            let mut motor = MotorModel::new(&MotorConfig::default());
            (0..750)
                .map(|_| {
                    let before = motor.speed_rpm();
                    motor.advance(rpm, PERIOD, MOTOR_SUBSTEP);
                    plant.advance(PERIOD, before, motor.speed_rpm());
                    plant.snapshot()
                })
                .collect::<Vec<_>>()
        };
        let a = run(&reference_cfg());
        let b = run(&implicit_cfg());
        let high = |s: &PlantSnapshot| if rpm > 0.0 { s.p1_bar } else { s.p2_bar };
        let (ea, eb) = (a[749], b[749]);
        // settled: the last 0.5 s of the high pressure and the rod vary by little (no limit cycle)
        let spread = |r: &[PlantSnapshot], f: &dyn Fn(&PlantSnapshot) -> f64| {
            let w = &r[500..];
            w.iter().map(f).fold(f64::MIN, f64::max) - w.iter().map(f).fold(f64::MAX, f64::min)
        };
        let p_spread = spread(&b, &high);
        let x_spread = spread(&b, &|s| s.rod_mm);
        let p_peak = b.iter().map(high).fold(f64::MIN, f64::max);
        println!(
            "stop {stop}: rk4 x {:.4} mm p {:.3} bar relief {:.0} mm³/s; rosenbrock x {:.4} mm \
             p {:.3} bar relief {:.0} mm³/s, peak {p_peak:.3} bar, last 0.5 s spread {p_spread:.2e} \
             bar {x_spread:.2e} mm",
            ea.rod_mm,
            high(&ea),
            ea.relief_mm3_s,
            eb.rod_mm,
            high(&eb),
            eb.relief_mm3_s
        );
        assert_eq!(eb.end_stop, ea.end_stop);
        assert!((eb.rod_mm - ea.rod_mm).abs() < 1e-3, "rod at the stop");
        assert!((high(&eb) - high(&ea)).abs() < 0.05, "relieved pressure");
        assert!((eb.relief_mm3_s - ea.relief_mm3_s).abs() < 0.005 * ea.relief_mm3_s);
        assert!(p_peak < cfg().relief_bar + 2.0, "peak {p_peak} bar");
        assert!(p_spread < 0.01 && x_spread < 1e-4, "not settled");
    }
}

#[test]
fn integrator_is_chosen_by_name_and_a_wrong_name_is_explained() {
    let c: HydraulicsConfig = toml::from_str("integrator = \"rk4\"").unwrap();
    assert_eq!(c.integrator, Integrator::Rk4);
    let c: HydraulicsConfig = toml::from_str("").unwrap();
    assert_eq!(c.integrator, Integrator::Rosenbrock);
    let e = toml::from_str::<HydraulicsConfig>("integrator = \"euler\"")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("hydraulics.integrator")
            && e.contains("\"rk4\"")
            && e.contains("\"rosenbrock\""),
        "{e}"
    );
    // the implicit step is validated on its own key
    let c = HydraulicsConfig {
        implicit_step_us: 900.0,
        ..cfg()
    };
    assert_eq!(
        c.validate("hydraulics").unwrap_err().key,
        "hydraulics.implicit_step_us"
    );
}
