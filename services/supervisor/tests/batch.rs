//! The five cores closed in one process (no IPC): tracking, convergence, rates.

use polyknee_common::profile::Profile;
use polyknee_supervisor::batch::run_batch;
use polyknee_supervisor::record::{RunFacts, Summary};

fn summary(sets: &[&str]) -> Summary {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let p = Profile::load(None, &sets).expect("profile");
    let rows = run_batch(&p).expect("batch run");
    Summary::new(&p, &rows, RunFacts::default())
}

/// The tracking figures with `coarse` and with `fine` (a halved plant step) differ by less
/// than a millidegree. With the 12-bit encoder the loop is discontinuous (a 1e-12 mm difference
/// can flip a count and move the command), so the integrator's convergence is shown on the
/// same closed loop with a 20-bit encoder; the 12-bit figures are checked too.
fn halving_the_step_changes_the_tracking_result_by_less_than_a_millidegree(
    coarse: &[&str],
    fine: &[&str],
) {
    for bits in ["20-bit", "12-bit"] {
        let with = |sets: &[&str]| {
            let mut v = sets.to_vec();
            if bits == "20-bit" {
                v.push("encoder.counts_per_turn=1048576");
            }
            summary(&v)
        };
        let (a, b) = (with(coarse), with(fine));
        let d_max = (a.max_abs_true_error_deg - b.max_abs_true_error_deg).abs();
        let d_rms = (a.rms_true_error_deg - b.rms_true_error_deg).abs();
        eprintln!(
            "{bits} encoder: {coarse:?} max {:.6} rms {:.6} deg; {fine:?} max {:.6} rms {:.6} deg; |d max| {d_max:.2e} deg, |d rms| {d_rms:.2e} deg",
            a.max_abs_true_error_deg,
            a.rms_true_error_deg,
            b.max_abs_true_error_deg,
            b.rms_true_error_deg
        );
        assert!(d_max < 1e-3, "{bits}: max error changed by {d_max} deg");
        assert!(d_rms < 1e-3, "{bits}: rms error changed by {d_rms} deg");
    }
}

#[test]
fn halving_the_rosenbrock_step_changes_the_tracking_result_by_less_than_a_millidegree() {
    // the default integrator: its own step is implicit_step_us (step_us is not its step)
    halving_the_step_changes_the_tracking_result_by_less_than_a_millidegree(
        &[
            "hydraulics.integrator=rosenbrock",
            "hydraulics.implicit_step_us=100",
        ],
        &[
            "hydraulics.integrator=rosenbrock",
            "hydraulics.implicit_step_us=50",
        ],
    );
}

#[test]
fn halving_the_rk4_step_changes_the_tracking_result_by_less_than_a_millidegree() {
    halving_the_step_changes_the_tracking_result_by_less_than_a_millidegree(
        &["hydraulics.integrator=rk4", "hydraulics.step_us=20"],
        &["hydraulics.integrator=rk4", "hydraulics.step_us=10"],
    );
}

#[test]
fn smc_tracks_at_500_hz_and_1_khz_and_beats_pid() {
    let smc = summary(&[]);
    let smc_1k = summary(&["run.rate_hz=1000"]);
    let pid = summary(&["controller.kind=pid"]);
    eprintln!(
        "batch: SMC 500 Hz max {:.4} rms {:.4}; SMC 1 kHz max {:.4} rms {:.4}; PID 500 Hz max {:.4} rms {:.4} (deg)",
        smc.max_abs_error_deg,
        smc.rms_error_deg,
        smc_1k.max_abs_error_deg,
        smc_1k.rms_error_deg,
        pid.max_abs_error_deg,
        pid.rms_error_deg
    );
    assert!(smc.max_abs_error_deg <= 0.2, "{smc:?}");
    assert!(smc_1k.max_abs_error_deg <= 0.2, "{smc_1k:?}");
    assert_eq!(smc_1k.samples, 30_001);
    assert!(pid.max_abs_error_deg > smc.max_abs_error_deg, "{pid:?}");
    assert!(pid.rms_error_deg > smc.rms_error_deg, "{pid:?}");
}

#[test]
fn smc_tracks_over_the_design_mass_range_with_its_nominal_model() {
    // the controller keeps m̂ = 1.6 kg (controller.smc.mass_nominal_kg); the leg is 1.4 or 1.8 kg
    for kg in ["1.4", "1.8"] {
        let s = summary(&[&format!("hydraulics.mass_kg={kg}")]);
        eprintln!(
            "SMC, leg {kg} kg, model 1.6 kg: max {:.4} deg, rms {:.4} deg (true {:.4} / {:.4})",
            s.max_abs_error_deg, s.rms_error_deg, s.max_abs_true_error_deg, s.rms_true_error_deg
        );
        assert!(s.max_abs_error_deg <= 0.2, "leg {kg} kg: {s:?}");
    }
    // a nominal mass outside the range the gains are designed for is refused
    let e = Profile::load(None, &["controller.smc.mass_nominal_kg=2.0".into()])
        .expect_err("m̂ beyond mass_max_kg");
    let msg = e.to_string();
    assert!(msg.contains("controller.smc.mass_nominal_kg"), "{msg}");
}

#[test]
fn open_loop_moves_at_the_commanded_speed() {
    // +1000 rpm extends the rod: 800 mm³/rev / 6 / 60 s per rpm over A1 ≈ 7.07 mm/s
    let p = Profile::load(
        None,
        &[
            "controller.kind=open-loop".into(),
            "controller.speed_rpm=1000".into(),
            "run.duration_s=1".into(),
        ],
    )
    .expect("profile");
    let rows = run_batch(&p).expect("run");
    let (a, b) = (&rows[250], &rows[500]);
    let speed = (b.true_rod_mm - a.true_rod_mm) / (b.t_s - a.t_s);
    assert!((speed - 7.07).abs() < 0.5, "rod speed {speed} mm/s");
    assert!(rows.iter().all(|r| r.cmd_rpm == 1000.0));
}

#[test]
fn gait_chirp_and_step_references_run() {
    for kind in ["gait", "chirp", "step"] {
        let s = summary(&[&format!("planner.kind={kind}"), "run.duration_s=20"]);
        eprintln!(
            "{kind}: max {:.3} deg rms {:.3} deg, saturated {:.1} %",
            s.max_abs_error_deg,
            s.rms_error_deg,
            s.saturated_fraction * 100.0
        );
        assert_eq!(s.samples, 10_001);
        assert!(s.max_abs_error_deg.is_finite(), "{kind}: {s:?}");
        if kind != "chirp" {
            // the chirp sweeps past the actuator's bandwidth on purpose
            assert!(s.max_abs_error_deg < 1.0, "{kind}: {s:?}");
        }
    }
}

/// A profile with a real device is refused by batch, naming the key that simulates it.
#[test]
fn batch_refuses_real_devices_naming_the_simulating_key() {
    let p = Profile::load(
        Some(std::path::Path::new("../../profiles/hardware.toml")),
        &[],
    )
    .expect("hardware profile");
    let err = run_batch(&p)
        .expect_err("a real AMT203-V and EPOS4")
        .to_string();
    assert!(err.contains("services.sim_amt203 = true"), "{err}");
    let mut sets = vec!["services.sim_amt203=true".to_string()];
    sets.push("encoder.link=virtual".into());
    sets.push("services.plant_sim=true".into());
    let p = Profile::load(
        Some(std::path::Path::new("../../profiles/hardware.toml")),
        &sets,
    )
    .expect("hardware profile, simulated encoder");
    let err = run_batch(&p).expect_err("a real EPOS4").to_string();
    assert!(err.contains("services.sim_epos4 = true"), "{err}");
}

/// Batch on sim-wire: the EPOS4 driver and the simulated drive on an in-process bus track the
/// paper's sine as the model-level profile does.
#[test]
fn sim_wire_batch_tracks_the_paper_sine() {
    let p = Profile::load(
        Some(std::path::Path::new("../../profiles/sim-wire.toml")),
        &[],
    )
    .expect("sim-wire profile");
    let rows = run_batch(&p).expect("sim-wire batch");
    let s = Summary::new(&p, &rows, RunFacts::default());
    assert_eq!(rows.len() as u64, p.run.end_tick() + 1);
    assert!(s.max_abs_error_deg < 0.3, "{}", s.max_abs_error_deg);
}
