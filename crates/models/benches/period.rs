//! One control period (2 ms, the paper's 500 Hz) of each core of `polyknee batch` that lives in
//! this crate: reference, controller (SMC with its observer), observer alone, motor model,
//! kinematics, and the plant with each integrator. `cargo bench -p polyknee-models`.
//! See: #15 (docs/PERFORMANCE.md "Integrator and batch speed").

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use polyknee_models::control::{
    ControlModel, Controller, ControllerConfig, ObserverConfig, RodObserver,
};
use polyknee_models::hydraulics::{
    EhaPlant, HydraulicsConfig, Integrator, MotorConfig, MotorModel,
};
use polyknee_models::kinematics::{FourBar, LinkageConfig, knee_deg_from_rod_mm};
use polyknee_models::trajectory::{PlannerConfig, Trajectory};

const PERIOD: f64 = 2e-3;
const MOTOR_SUBSTEP: f64 = 20e-6;

/// A slow ±2000 rpm square wave (the rod travels ±17 mm, never into a stop), rpm.
fn command(k: u64) -> f64 {
    if (k / 500).is_multiple_of(2) {
        2000.0
    } else {
        -2000.0
    }
}

fn plant(c: &mut Criterion, name: &str, integrator: Integrator) {
    let cfg = HydraulicsConfig {
        integrator,
        ..HydraulicsConfig::default()
    };
    let mut plant = EhaPlant::new(&cfg, 75.0).expect("default plant");
    let mut motor = MotorModel::new(&MotorConfig::default());
    let mut speeds = Vec::with_capacity(1000);
    for k in 0..1000 {
        let before = motor.speed_rpm();
        motor.advance(command(k), PERIOD, MOTOR_SUBSTEP);
        speeds.push((before, motor.speed_rpm()));
    }
    let mut k = 0usize;
    c.bench_function(name, |b| {
        b.iter(|| {
            let (r0, r1) = speeds[k % 1000];
            k += 1;
            plant.advance(black_box(PERIOD), r0, r1);
            black_box(plant.snapshot().rod_mm)
        })
    });
}

fn cores(c: &mut Criterion) {
    let traj = Trajectory::new(&PlannerConfig::default()).expect("default planner");
    let mut k = 0u64;
    c.bench_function("reference (sine sample)", |b| {
        b.iter(|| {
            k += 1;
            black_box(traj.sample(black_box(k as f64 * PERIOD)))
        })
    });

    let mut ctl = Controller::new(
        &ControllerConfig::default(),
        &ControlModel::default(),
        PERIOD,
    )
    .expect("default controller");
    let mut k = 0u64;
    c.bench_function("controller (SMC + observer)", |b| {
        b.iter(|| {
            k += 1;
            let r = traj.sample(k as f64 * PERIOD);
            // the rod 0.05 mm behind the reference
            black_box(ctl.step(black_box(r.rod_mm - 0.05), &r))
        })
    });

    let mut obs = RodObserver::new(&ObserverConfig::default(), &ControlModel::default(), PERIOD);
    obs.reset(75.0);
    let mut k = 0u64;
    c.bench_function("observer (correct + predict)", |b| {
        b.iter(|| {
            k += 1;
            obs.correct(black_box(75.0 + 1e-3 * (k % 100) as f64));
            obs.predict(black_box(command(k)));
            black_box(obs.estimate())
        })
    });

    let mut motor = MotorModel::new(&MotorConfig::default());
    let mut k = 0u64;
    c.bench_function("motor model (20 us substeps)", |b| {
        b.iter(|| {
            k += 1;
            motor.advance(black_box(command(k)), PERIOD, MOTOR_SUBSTEP);
            black_box(motor.speed_rpm())
        })
    });

    // the batch converts rod → knee → encoder (plant-sim) and encoder → knee (encoder core)
    let fourbar = FourBar::new(&LinkageConfig::default()).expect("default linkage");
    let mut k = 0u64;
    c.bench_function("kinematics rod -> knee (Newton on eq. 10)", |b| {
        b.iter(|| {
            k += 1;
            black_box(knee_deg_from_rod_mm(black_box(40.0 + (k % 100) as f64)))
        })
    });
    let mut k = 0u64;
    c.bench_function("kinematics knee -> encoder (four-bar)", |b| {
        b.iter(|| {
            k += 1;
            black_box(fourbar.encoder_deg_from_knee_deg(black_box(10.0 + 0.6 * (k % 100) as f64)))
        })
    });
    let mut k = 0u64;
    let (lo, hi) = fourbar.covered_encoder_range_deg();
    c.bench_function("kinematics encoder -> knee (four-bar)", |b| {
        b.iter(|| {
            k += 1;
            let e = lo + (hi - lo) * 0.01 * (k % 100) as f64;
            black_box(fourbar.knee_deg_from_encoder_deg(black_box(e)).ok())
        })
    });

    plant(c, "plant rk4 (20 us)", Integrator::Rk4);
    plant(c, "plant rosenbrock (100 us)", Integrator::Rosenbrock);
}

criterion_group!(benches, cores);
criterion_main!(benches);
