//! Multi-process tests of the hardware protocols (issue #3): the motor service's EPOS4 driver
//! and the encoder's AMT203 driver against plant-sim's simulated devices, across processes.

use std::net::UdpSocket;
use std::process::Stdio;
use std::time::{Duration, Instant};

use polyknee_common::ipc::Domain;
use polyknee_common::msg::{
    Header, Health, MotorCommand, PlantState, RunControl, ServiceId, run_command, service_state,
    sim_drive,
};
use polyknee_common::topics;
use polyknee_tests::{TestRun, signal, text};

/// Free UDP ports on 127.0.0.1 (bound, then released) so parallel tests never share a port.
fn free_ports<const N: usize>() -> [u16; N] {
    let socks: Vec<UdpSocket> = (0..N)
        .map(|_| UdpSocket::bind("127.0.0.1:0").expect("bind"))
        .collect();
    let mut out = [0u16; N];
    for (o, s) in out.iter_mut().zip(&socks) {
        *o = s.local_addr().expect("addr").port();
    }
    out
}

fn wire_sets() -> Vec<String> {
    let [motor, drive, spi] = free_ports::<3>();
    vec![
        format!("can.cannelloni.bind_addr=127.0.0.1:{motor}"),
        format!("can.cannelloni.peer_addr=127.0.0.1:{drive}"),
        format!("encoder.amt203.virtual_addr=127.0.0.1:{spi}"),
    ]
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

#[test]
fn killing_the_motor_service_makes_the_simulated_drive_stop_within_its_watchdog_time() {
    let t = TestRun::new("kill");
    let mut sets = wire_sets();
    // parallel tests load this 2-core machine: watchdogs with room for scheduling hiccups
    // (RPDO watchdog 3 × 50 ms, 50 cycles without TPDO, heartbeat consumer 250 ms)
    sets.push("drive.interpolation_period_ms=50".into());
    sets.push("drive.feedback_timeout_cycles=50".into());
    sets.push("drive.consumer_heartbeat_ms=250".into());
    let spawn = |name: &str| {
        let mut c = t.service(name);
        c.arg("--profile").arg("profiles/sim-wire.toml");
        for s in &sets {
            c.arg("--set").arg(s);
        }
        c.current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(t.dir.join(format!("{name}.log"))).expect("log"))
            .spawn()
            .expect("spawn")
    };
    // this test is the supervisor and the controller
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
        start_ns: polyknee_common::clock::now_ns(),
        end_tick: u64::MAX / 4,
        ack_tick: 0,
        armed: 1,
        reserved: 0,
    };
    run_ctl.publish(ctl(run_command::WAIT)).expect("wait");
    let mut plant_sim = spawn("plant-sim");
    let wait_ready = |id: ServiceId| {
        let t0 = Instant::now();
        let mut ready = false;
        while !ready && t0.elapsed() < Duration::from_secs(20) {
            health
                .drain(|h: Health| {
                    ready |= h.service == id as u32 && h.state == service_state::READY
                })
                .expect("health");
            std::thread::sleep(Duration::from_millis(5));
        }
        let log =
            std::fs::read_to_string(t.dir.join(format!("{}.log", id.name()))).unwrap_or_default();
        assert!(ready, "{} not ready; its log:\n{log}", id.name());
    };
    wait_ready(ServiceId::PlantSim);
    let mut motor = spawn("motor");
    wait_ready(ServiceId::Motor);
    run_ctl.publish(ctl(run_command::START)).expect("start");
    // command 1000 rpm for 1 s at 500 Hz, then kill the motor service
    let mut last = PlantState::default();
    for k in 0..500u64 {
        cmd.publish(MotorCommand::run(k, 1000.0)).expect("command");
        std::thread::sleep(Duration::from_millis(2));
        plant.drain(|p| last = p).expect("plant");
    }
    let logs = || {
        let m = std::fs::read_to_string(t.dir.join("motor.log")).unwrap_or_default();
        let p = std::fs::read_to_string(t.dir.join("plant-sim.log")).unwrap_or_default();
        format!("--- motor\n{m}\n--- plant-sim\n{p}")
    };
    assert_eq!(
        last.drive_state,
        sim_drive::OPERATION_ENABLED,
        "{last:?}\n{}",
        logs()
    );
    assert!(
        (last.motor_rpm - 1000.0).abs() < 20.0,
        "drive follows 1000 rpm: {last:?}"
    );
    signal(motor.id(), 9);
    let killed = Instant::now();
    let _ = motor.wait();
    let mut stopped_after = None;
    while killed.elapsed() < Duration::from_secs(5) && stopped_after.is_none() {
        plant
            .drain(|p| {
                let stopping =
                    p.drive_state == sim_drive::QUICK_STOP || p.drive_state == sim_drive::FAULT;
                if stopping && p.motor_rpm.abs() < 5.0 && stopped_after.is_none() {
                    stopped_after = Some(killed.elapsed());
                }
                last = p;
            })
            .expect("plant");
        std::thread::sleep(Duration::from_millis(1));
    }
    let after =
        stopped_after.unwrap_or_else(|| panic!("the drive kept running: {last:?}\n{}", logs()));
    eprintln!(
        "motor service killed: the simulated EPOS4 stopped the motor after {after:?} (state {})",
        last.drive_state
    );
    // the first watchdog to expire (RPDO 150 ms, heartbeat consumer 250 ms) + the 60,000 rpm/s
    // ramp from 1000 rpm (17 ms); generous for a loaded machine
    assert!(
        after < Duration::from_millis(1000),
        "stopped only after {after:?}"
    );
    run_ctl.publish(ctl(run_command::STOP)).expect("stop");
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(5) && plant_sim.try_wait().ok().flatten().is_none() {
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = plant_sim.kill();
    let _ = plant_sim.wait();
    drop((run_ctl, health, plant, cmd, node));
    domain.cleanup_dead_nodes();
    let _ = text;
}
