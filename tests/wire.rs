//! Multi-process tests of the hardware protocols (issue #3): the motor service's EPOS4 driver
//! and the encoder's AMT203 driver against plant-sim's simulated devices, across processes.

use std::process::Stdio;
use std::time::{Duration, Instant};

use polyknee_common::msg::{
    Header, Health, MotorCommand, PlantState, RunControl, ServiceId, run_command, service_state,
    sim_drive,
};
use polyknee_common::topics;
use polyknee_runtime::ipc::Domain;
use polyknee_tests::{
    TICKS_PER_S, TestRun, signal, text, try_wait_until, wait_exit, wait_for_pid, wire_sets,
};

/// The control period of the sim-wire profile (500 Hz), at which this test commands the motor.
const PERIOD: Duration = Duration::from_millis(2);

/// Consecutive plant samples at the commanded speed that count as "the drive follows".
const FOLLOWING_SAMPLES: u32 = 50;

/// Real-time tests of this file take turns: five processes each on a 2-core machine.
fn real_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

#[test]
fn sim_wire_tracks_the_paper_sine_in_lockstep_like_the_model_level_profile() {
    let t = TestRun::new("wire");
    let mut args = vec![
        "--lockstep".to_string(),
        "--profile".into(),
        "profiles/sim-wire.toml".into(),
    ];
    for s in wire_sets() {
        args.push("--set".into());
        args.push(s);
    }
    let (out, summary) = t.run(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(out.status.success(), "{}", text(&out));
    let s = summary.expect("summary");
    let max = s["max_abs_error_deg"].as_f64().expect("max");
    eprintln!(
        "sim-wire lockstep: max {max:.4} deg, rms {} deg",
        s["rms_error_deg"]
    );
    assert_eq!(s["samples"], 15001);
    assert!(max <= 0.3, "sim-wire max error {max} deg > 0.3 deg: {s}");
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}

/// What [`kill_the_motor_service`] saw.
struct Killed {
    /// From the kill to the drive standing (quick stop or fault, |speed| < 5 rpm).
    after: Duration,
    /// The plant's last state then.
    last: PlantState,
    /// plant-sim's log (the simulated EPOS4's EMCYs, in hex).
    plant_log: String,
    /// The restarted motor service's log and the plant once it followed 1000 rpm again, if
    /// restarted.
    restarted: Option<(String, PlantState)>,
}

/// This test is the supervisor and the controller of a real-time sim-wire run: plant-sim and
/// the motor service with `extra` settings, 1000 rpm until the drive follows, kill -9 the
/// motor service, wait until the simulated drive stands; with `restart`, start a new motor
/// service as the supervisor would, run again and command 1000 rpm until the drive follows.
fn kill_the_motor_service(tag: &str, extra: &[&str], restart: bool) -> Killed {
    let _one_at_a_time = real_time();
    let t = TestRun::new(tag);
    let mut sets = wire_sets();
    sets.extend(extra.iter().map(|s| s.to_string()));
    let spawn = |name: &str, log: &str| {
        let mut c = t.service(name);
        c.arg("--profile").arg("profiles/sim-wire.toml");
        for s in &sets {
            c.arg("--set").arg(s);
        }
        c.current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .env("RUST_LOG", "info,iceoryx2_bb_loggers=warn")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(t.dir.join(log)).expect("log"))
            .spawn()
            .expect("spawn")
    };
    let read = |log: &str| std::fs::read_to_string(t.dir.join(log)).unwrap_or_default();
    let logs = || {
        format!(
            "--- motor\n{}\n--- motor (restarted)\n{}\n--- plant-sim\n{}",
            read("motor.log"),
            read("motor-2.log"),
            read("plant-sim.log")
        )
    };
    let domain = Domain::new(&t.domain).expect("domain");
    let node = domain.node("test-supervisor").expect("node");
    let mut run_ctl = domain
        .publisher(&node, &topics::RUN_CONTROL)
        .expect("run control");
    let health = domain
        .subscriber(&node, &topics::HEALTH, 64)
        .expect("health");
    let plant = domain
        .subscriber(&node, &topics::PLANT_STATE, 64)
        .expect("plant");
    let mut cmd = domain
        .publisher(&node, &topics::MOTOR_COMMAND)
        .expect("command");
    let ctl = |command| RunControl {
        header: Header::default(),
        command,
        lockstep: 0,
        start_ns: polyknee_runtime::clock::now_ns(),
        end_tick: u64::MAX / 4,
        ack_tick: 0,
        armed: 1,
        reserved: 0,
    };
    let wait_ready = |id: ServiceId| {
        let mut seen = String::from("no heartbeat");
        let ready = try_wait_until(
            &format!("{} READY", id.name()),
            Duration::from_secs(20),
            polyknee_tests::POLL,
            || {
                let mut ready = false;
                health
                    .drain(|h: Health| {
                        if h.service == id as u32 {
                            ready |= h.state == service_state::READY;
                            seen = format!("state {} at tick {}", h.state, h.header.tick);
                        }
                    })
                    .expect("health");
                if ready { Ok(()) } else { Err(seen.clone()) }
            },
        );
        if let Err(e) = ready {
            panic!("{e}\n{}", logs());
        }
    };
    // 1000 rpm each period, until the drive follows it in FOLLOWING_SAMPLES plant samples in a
    // row; the plant's last state
    let mut command_1000_rpm = |last: &mut PlantState| -> Result<(), polyknee_tests::Timeout> {
        let mut k = 0u64;
        let mut following = 0u32;
        try_wait_until(
            "the drive following 1000 rpm (operation enabled, within 20 rpm)",
            Duration::from_secs(10),
            PERIOD,
            || {
                cmd.publish(MotorCommand::run(k, 1000.0)).expect("command");
                k += 1;
                plant
                    .drain(|p| {
                        let follows = p.drive_state == sim_drive::OPERATION_ENABLED
                            && (p.motor_rpm - 1000.0).abs() < 20.0;
                        following = if follows { following + 1 } else { 0 };
                        *last = p;
                    })
                    .expect("plant");
                if following >= FOLLOWING_SAMPLES {
                    Ok(())
                } else {
                    Err(format!("{last:?}"))
                }
            },
        )
    };
    run_ctl.publish(ctl(run_command::WAIT)).expect("wait");
    let mut plant_sim = spawn("plant-sim", "plant-sim.log");
    wait_ready(ServiceId::PlantSim);
    let mut motor = spawn("motor", "motor.log");
    wait_ready(ServiceId::Motor);
    run_ctl.publish(ctl(run_command::START)).expect("start");
    let mut last = PlantState::default();
    if let Err(e) = command_1000_rpm(&mut last) {
        for c in [&mut motor, &mut plant_sim] {
            let _ = c.kill();
            let _ = c.wait();
        }
        panic!("{e}\n{}", logs());
    }
    signal(motor.id(), 9);
    let killed = Instant::now();
    let _ = motor.wait();
    let stopped_after = try_wait_until(
        "the drive standing (quick stop or fault, |speed| < 5 rpm) after kill -9 of the motor service",
        Duration::from_secs(5),
        Duration::from_millis(1),
        || {
            let mut stood = None;
            plant
                .drain(|p| {
                    let stopping =
                        p.drive_state == sim_drive::QUICK_STOP || p.drive_state == sim_drive::FAULT;
                    if stopping && p.motor_rpm.abs() < 5.0 && stood.is_none() {
                        stood = Some(killed.elapsed());
                    }
                    last = p;
                })
                .expect("plant");
            stood.ok_or_else(|| format!("{last:?}"))
        },
    );
    let after = stopped_after.unwrap_or_else(|e| panic!("{e}\n{}", logs()));
    let stopped = last;
    let mut restarted = None;
    let mut motor_exit = None;
    let mut followed_again = None;
    if restart {
        // the supervisor's restart: a new instance, then the run goes on
        let mut motor = spawn("motor", "motor-2.log");
        wait_ready(ServiceId::Motor);
        run_ctl.publish(ctl(run_command::START)).expect("start");
        let mut again = PlantState::default();
        followed_again = Some(command_1000_rpm(&mut again));
        restarted = Some((read("motor-2.log"), again));
        run_ctl.publish(ctl(run_command::STOP)).expect("stop");
        motor_exit = Some(wait_exit(
            &mut motor,
            "the restarted motor service after STOP",
            Duration::from_secs(5),
        ));
    }
    run_ctl.publish(ctl(run_command::STOP)).expect("stop");
    let plant_exit = wait_exit(
        &mut plant_sim,
        "plant-sim after STOP",
        Duration::from_secs(5),
    );
    for exit in motor_exit.into_iter().chain([plant_exit]) {
        if let Err(e) = exit {
            panic!("{e}\n{}", logs());
        }
    }
    if let Some(Err(e)) = followed_again {
        panic!(
            "the restarted motor service did not bring the drive back: {e}\n{}",
            logs()
        );
    }
    let plant_log = read("plant-sim.log");
    drop((run_ctl, health, plant, cmd, node));
    domain.cleanup_dead_nodes();
    Killed {
        after,
        last: stopped,
        plant_log,
        restarted,
    }
}

/// The EMCY codes in plant-sim's log (`simulated EPOS4: EMCY 0x8130: …`).
fn emcy_codes(log: &str) -> Vec<String> {
    log.lines()
        .filter_map(|l| l.split("simulated EPOS4: EMCY ").nth(1))
        .filter_map(|r| r.get(..6).map(str::to_string))
        .collect()
}

#[test]
fn killing_the_motor_service_trips_the_rpdo_watchdog_first() {
    // parallel tests load this 2-core machine: watchdogs with room for scheduling hiccups
    // (RPDO watchdog 3 × 50 ms, heartbeat consumer 250 ms); 50 ms is accepted for the
    // simulated drive only
    let k = kill_the_motor_service(
        "kill",
        &[
            "drive.interpolation_period_ms=50",
            "drive.feedback_timeout_cycles=50",
            "drive.consumer_heartbeat_ms=250",
        ],
        false,
    );
    eprintln!(
        "motor service killed: the simulated EPOS4 stopped the motor after {:?} (state {}), EMCY {:?}",
        k.after,
        k.last.drive_state,
        emcy_codes(&k.plant_log)
    );
    assert_eq!(
        emcy_codes(&k.plant_log).first().map(String::as_str),
        Some("0x8250"),
        "the RPDO timeout is the first watchdog:\n{}",
        k.plant_log
    );
    assert_eq!(k.last.drive_state, sim_drive::FAULT);
    // RPDO timeout 150 ms + the 60,000 rpm/s ramp from 1000 rpm (17 ms) + 300 ms CI slack
    assert!(
        k.after < Duration::from_millis(150 + 17 + 300),
        "stopped only after {:?}",
        k.after
    );
}

#[test]
fn with_the_rpdo_watchdog_off_the_heartbeat_consumer_stops_the_drive_and_a_restart_resets_it() {
    // drive.interpolation_period_ms = 0: the simulated EPOS4 has no RPDO timeout, so only its
    // heartbeat consumer (0x1016, 250 ms) can stop the motor once the host is dead
    let k = kill_the_motor_service(
        "hbkill",
        &[
            "drive.interpolation_period_ms=0",
            "drive.feedback_timeout_cycles=50",
            "drive.consumer_heartbeat_ms=250",
        ],
        true,
    );
    let codes = emcy_codes(&k.plant_log);
    eprintln!(
        "motor service killed, RPDO watchdog off: stopped after {:?} (state {}), EMCY {codes:?}",
        k.after, k.last.drive_state
    );
    assert_eq!(
        codes.first().map(String::as_str),
        Some("0x8130"),
        "the heartbeat consumer's EMCY:\n{}",
        k.plant_log
    );
    assert!(!codes.iter().any(|c| c == "0x8250"), "{codes:?}");
    assert_eq!(k.last.drive_state, sim_drive::FAULT);
    // the last host heartbeat is at most one period (20 ms) before the kill
    assert!(
        k.after >= Duration::from_millis(250 - 20),
        "stopped after {:?}: before the heartbeat consumer could have fired",
        k.after
    );
    // consumer 250 ms + ramp 17 ms + 300 ms CI slack
    assert!(
        k.after < Duration::from_millis(250 + 17 + 300),
        "stopped only after {:?}",
        k.after
    );
    let (log, again) = k.restarted.expect("restarted");
    assert!(
        log.contains("node 1 is in fault at start-up (error 0x8130"),
        "the restarted motor service reports the fault it resets:\n{log}"
    );
    eprintln!(
        "restarted motor service: drive state {} at {:.0} rpm",
        again.drive_state, again.motor_rpm
    );
}

#[test]
fn the_supervisor_restarts_a_killed_motor_service_which_resets_the_drive_fault() {
    let _one_at_a_time = real_time();
    let t = TestRun::new("wsup");
    let work = t.dir.join("work");
    let summary = t.dir.join("summary.json");
    let summary_arg = summary.display().to_string();
    let mut args = vec![
        "--profile".to_string(),
        "profiles/sim-wire.toml".into(),
        "--duration".into(),
        "10".into(),
        "--summary".into(),
        summary_arg,
    ];
    // room for scheduling hiccups on a loaded machine (see the kill tests)
    for s in wire_sets().into_iter().chain([
        "run.settle_s=7.5".to_string(),
        // restart after the RPDO watchdog (150 ms) faulted the drive, so that the new
        // instance finds it in Fault (a quicker restart quick-stops an enabled drive instead:
        // tests_pair_faults)
        "supervisor.backoff_ms=500".into(),
        "drive.interpolation_period_ms=50".into(),
        "drive.feedback_timeout_cycles=50".into(),
        "drive.consumer_heartbeat_ms=250".into(),
    ]) {
        args.push("--set".into());
        args.push(s);
    }
    let run = t.spawn_run(&work, &args.iter().map(String::as_str).collect::<Vec<_>>());
    let pid = wait_for_pid(&work, "motor");
    // kill -9 once the run is 3 s in (the encoder's heartbeat tick), the drive following
    let mut watch = t.health_watch();
    watch.wait_running(
        &ServiceId::ALL,
        ServiceId::Encoder,
        3 * TICKS_PER_S,
        Duration::from_secs(30),
    );
    drop(watch);
    signal(pid, 9);
    let out = run.wait_with_output().expect("run");
    let log = std::fs::read_to_string(work.join("motor.log")).unwrap_or_default();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{}\n{err}\n--- motor\n{log}",
        out.status
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).expect("json");
    assert_eq!(s["restarts_by_service"]["motor"], 1, "{s}");
    assert!(
        // the RPDO timeout (0x8250) at 150 ms, then the heartbeat consumer (0x8130) at 250 ms
        // overwrites 0x603F
        ["0x8250", "0x8130"]
            .iter()
            .any(|c| log.contains(&format!("node 1 is in fault at start-up (error {c}"))),
        "the restarted motor service resets the drive's fault:\n{log}"
    );
    let plant_log = std::fs::read_to_string(work.join("plant-sim.log")).unwrap_or_default();
    let codes = emcy_codes(&plant_log);
    assert_eq!(
        codes.last().map(String::as_str),
        Some("0x0000"),
        "the drive's fault was reset (error-reset EMCY) and no new one followed: {codes:?}"
    );
    for bad in [
        "start-up failed",
        "left operation enabled",
        "stayed in fault",
    ] {
        assert!(!log.contains(bad), "{bad}:\n{log}");
    }
    eprintln!(
        "sim-wire, motor service killed at 3 s, restarted, drive reset: max error over t >= 7.5 s {:.3} deg, frozen encoder periods {}",
        s["max_abs_error_deg"], s["frozen_encoder_periods"]
    );
    // a stopped drive does not make the encoder suspect (the frozen check uses the motor's
    // actual speed), so tracking comes back once the drive follows again
    assert_eq!(s["frozen_encoder_periods"], 0, "{s}");
    let max = s["max_abs_error_deg"].as_f64().expect("max");
    assert!(
        max < 1.0,
        "tracking did not recover after the restart: {max} deg\n{s}"
    );
    assert!(t.leftovers().is_empty(), "stale files: {:?}", t.leftovers());
}
