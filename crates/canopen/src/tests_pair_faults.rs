//! Pair stories about failures: a dead host (heartbeat consumer, RPDO timeout), a drive left
//! at factory defaults, EMCY and fault reset, heartbeat recovery, clean shutdown, an unplugged
//! drive, SDO aborts and identity mismatch, a restarted host finding the drive in Fault, an
//! unconfirmed shutdown, and determinism.

use super::Cia402State;
use super::device::{DeviceEvent, DriveDevice, DriveDeviceConfig};
use super::emcy::Emcy;
use super::frame::CanFrame;
use super::host::{DriveEvent, FaultKind, HostPhase};
use super::host_config::DriveHostConfig;
use super::nmt::NmtState;
use super::tests_pair::{MS, Pair};

fn cfg_without_rpdo_timeout() -> DriveHostConfig {
    DriveHostConfig {
        interpolation_period_ms: 0,
        ..DriveHostConfig::default()
    }
}

#[test]
fn silent_host_makes_a_configured_drive_quick_stop_within_its_consumer_time() {
    let mut p = Pair::enabled(&cfg_without_rpdo_timeout()); // isolate the heartbeat consumer
    p.host.set_target_rpm(1000.0);
    p.run_ms(200);
    let t0 = p.now_ns;
    p.host_alive = false; // SIGKILL
    p.run_ms(300);
    let (te, code) = p
        .emcys()
        .into_iter()
        .find(|(t, _)| *t >= t0)
        .expect("an EMCY");
    assert_eq!(code, 0x8130);
    let dt_ms = (te - t0) as f64 / 1e6;
    assert!(
        (80.0..=100.0).contains(&dt_ms),
        "EMCY {dt_ms} ms after the host died"
    );
    // quick-stop ramp 0x6085 = 60,000 rpm/s: 1000 rpm → 0 in 16.7 ms, then Fault
    let at = |to| {
        p.dev_events
            .iter()
            .find(|(t, e)| {
                *t >= t0
                    && *e
                        == DeviceEvent::State {
                            from: Cia402State::FaultReactionActive,
                            to,
                        }
            })
            .map(|(t, _)| *t)
    };
    let tf = at(Cia402State::Fault).expect("fault reaction ends in Fault");
    let ramp_ms = (tf - te) as f64 / 1e6;
    assert!((16.0..=18.0).contains(&ramp_ms), "ramp took {ramp_ms} ms");
    assert_eq!(p.dev.velocity_command_rpm(p.now_ns), 0.0);
    assert_eq!(p.dev.state(), Cia402State::Fault);
    assert_eq!(p.dev.nmt_state(), NmtState::PreOperational); // 0x1029:01 = 0
}

#[test]
fn silent_host_trips_the_rpdo_timeout_first_in_csv() {
    let mut p = Pair::enabled(&DriveHostConfig::default()); // 0x60C2 = 2 ms
    p.host.set_target_rpm(1000.0);
    p.run_ms(100);
    let t0 = p.now_ns;
    p.host_alive = false;
    p.run_ms(50);
    let (te, code) = p
        .emcys()
        .into_iter()
        .find(|(t, _)| *t >= t0)
        .expect("an EMCY");
    assert_eq!(code, 0x8250);
    assert!(te - t0 <= 6 * MS, "0x8250 after {} ms", (te - t0) / MS);
    assert_eq!(p.dev.velocity_command_rpm(p.now_ns), 0.0);
}

#[test]
fn drive_left_at_factory_defaults_keeps_running_when_its_host_dies() {
    // A host that skips the start-up script: mode 9 by SDO, NMT start, then the factory RPDO4
    // (controlword + target velocity, applied on reception) to enable at 1000 rpm.
    use super::pdo::MapEntry;
    use super::pdo::pack;
    use super::sdo::{SdoCommand, SdoData, SdoRequest};
    let mut dev = DriveDevice::new(&DriveDeviceConfig::default()).unwrap();
    dev.power_on(0);
    let node = dev.node_id();
    let send = |dev: &mut DriveDevice, t: u64, f: CanFrame| dev.handle_frame(t, &f);
    let mode = SdoRequest {
        node,
        index: 0x6060,
        sub: 0,
        command: SdoCommand::Download(SdoData::i8(9)),
    };
    send(&mut dev, MS, mode.emit());
    send(
        &mut dev,
        2 * MS,
        CanFrame::new(0x000, &[0x01, 0x01]).unwrap(),
    );
    let map = [
        MapEntry::from_raw(0x6040_0010),
        MapEntry::from_raw(0x60FF_0020),
    ];
    for (i, cw) in [0x06u32, 0x07, 0x0F].into_iter().enumerate() {
        let f = pack(0x501, &map, &[cw, 1000]).unwrap();
        send(&mut dev, (3 + i as u64) * MS, f);
    }
    assert_eq!(dev.state(), Cia402State::OperationEnabled);
    assert_eq!(dev.velocity_command_rpm(5 * MS), 1000.0);
    // the host dies; ten seconds later the drive still runs the motor at 1000 rpm
    let mut t = 5 * MS;
    while t < 10_000 * MS {
        t += 10 * MS;
        dev.handle_timeout(t);
    }
    while let Some(f) = dev.poll_transmit() {
        assert!(Emcy::parse(&f).is_err(), "unexpected EMCY {f}");
    }
    assert_eq!(dev.velocity_command_rpm(t), 1000.0);
    assert_eq!(dev.state(), Cia402State::OperationEnabled);
}

#[test]
fn emcy_becomes_a_host_fault_then_fault_reset_makes_it_operational_again() {
    let mut p = Pair::enabled(&DriveHostConfig::default());
    p.host.set_target_rpm(1000.0);
    p.run_ms(200);
    p.dev.inject_fault(p.now_ns, 0x2310); // overcurrent
    p.run_ms(20);
    let fault = p.host_events.iter().find_map(|(_, e)| match e {
        DriveEvent::Fault { kind, code, text } => Some((*kind, *code, text.clone())),
        _ => None,
    });
    let (kind, code, text) = fault.expect("a fault event");
    assert_eq!((kind, code), (FaultKind::Emcy, 0x2310));
    assert_eq!(
        text,
        "node 1 EMCY 0x2310: overcurrent (error register 0x03)"
    );
    assert_eq!(p.host.phase(), HostPhase::Faulted);
    assert_eq!(p.dev.state(), Cia402State::Fault);
    assert_eq!(p.dev.velocity_command_rpm(p.now_ns), 0.0);
    assert_eq!(p.host.status().error_code, 0x2310);
    // the documented procedure: no restart needed for 0x2310
    p.host.fault_reset(p.now_ns).unwrap();
    p.run_until_event(1000 * MS, |e| *e == DriveEvent::Enabled);
    assert_eq!(p.dev.state(), Cia402State::OperationEnabled);
    assert_eq!(p.dev.error_code(), 0);
    assert!(p.emcys().iter().any(|&(_, c)| c == 0), "error-reset EMCY");
    p.host.set_target_rpm(500.0);
    p.run_ms(300);
    assert!((p.host.status().velocity_rpm - 500).abs() <= 5);
}

#[test]
fn heartbeat_fault_recovers_through_reset_communication() {
    // the documented manual procedure: the host's own recovery off
    let mut p = Pair::enabled(&DriveHostConfig {
        link_recovery_attempts: 0,
        ..cfg_without_rpdo_timeout()
    });
    p.host.set_target_rpm(800.0);
    p.run_ms(100);
    p.host_alive = false; // a stall of 150 ms
    p.run_ms(150);
    assert!(p.dev.reset_communication_required());
    p.host_alive = true;
    p.run_ms(5);
    assert!(p.host_events.iter().any(|(_, e)| matches!(
        e,
        DriveEvent::Fault {
            kind: FaultKind::Emcy,
            code: 0x8130,
            ..
        }
    )));
    assert_eq!(p.host.phase(), HostPhase::Faulted);
    p.host.fault_reset(p.now_ns).unwrap();
    p.run_until_event(2000 * MS, |e| *e == DriveEvent::Enabled);
    assert!(!p.dev.reset_communication_required());
    assert_eq!(p.dev.read_object(0x1016, 1).unwrap(), 0x007F_0064); // script ran again
    p.host.set_target_rpm(300.0);
    p.run_ms(300);
    assert!((p.host.status().velocity_rpm - 300).abs() <= 5);
}

#[test]
fn host_quick_stop_holds_zero_then_fault_reset_re_enables() {
    let mut p = Pair::enabled(&DriveHostConfig::default());
    p.host.set_target_rpm(2000.0);
    p.run_ms(200);
    p.host.quick_stop(p.now_ns).unwrap();
    p.run_ms(100); // 2000 rpm at 60,000 rpm/s: 33 ms
    assert_eq!(p.dev.state(), Cia402State::QuickStopActive); // 0x605A = 6: hold
    assert_eq!(p.dev.velocity_command_rpm(p.now_ns), 0.0);
    assert_eq!(p.host.phase(), HostPhase::QuickStopping);
    assert!(p.emcys().is_empty());
    p.host.fault_reset(p.now_ns).unwrap();
    p.run_until_event(1000 * MS, |e| *e == DriveEvent::Enabled);
    assert_eq!(
        p.host.status().target_rpm,
        0,
        "re-enabled at 0 rpm, not at the old target"
    );
    assert!(p.host.quick_stop(p.now_ns).is_ok() && p.host.start(p.now_ns).is_err());
}

#[test]
fn fault_reset_after_a_failed_start_up_runs_the_script_again() {
    let mut p = Pair::new(&DriveHostConfig::default());
    p.dev_connected = false;
    p.host.start(0).unwrap();
    p.run_until_event(3000 * MS, |e| {
        matches!(
            e,
            DriveEvent::Fault {
                kind: FaultKind::BootTimeout,
                ..
            }
        )
    });
    p.dev_connected = true;
    p.host.fault_reset(p.now_ns).unwrap();
    p.run_until_event(2000 * MS, |e| *e == DriveEvent::Enabled);
    assert_eq!(p.dev.state(), Cia402State::OperationEnabled);
}

#[test]
fn clean_shutdown_disables_stops_and_leaves_no_fault_behind() {
    let mut p = Pair::enabled(&DriveHostConfig::default());
    p.host.set_target_rpm(1000.0);
    p.run_ms(200);
    p.host.shutdown(p.now_ns).unwrap();
    p.run_until_event(1000 * MS, |e| *e == DriveEvent::ShutdownComplete);
    assert_eq!(p.host.phase(), HostPhase::Stopped);
    assert_eq!(p.dev.state(), Cia402State::ReadyToSwitchOn);
    assert_eq!(p.dev.nmt_state(), NmtState::Stopped);
    assert_eq!(p.dev.read_object(0x1016, 1).unwrap(), 0);
    assert_eq!(p.dev.velocity_command_rpm(p.now_ns), 0.0);
    let n_emcy = p.emcys().len();
    p.host_alive = false;
    p.run_ms(1000);
    assert_eq!(p.emcys().len(), n_emcy, "no EMCY after a clean shutdown");
    assert_eq!(p.dev.state(), Cia402State::ReadyToSwitchOn);
}

#[test]
fn unplugged_drive_is_reported_as_heartbeat_and_feedback_loss() {
    let mut p = Pair::enabled(&DriveHostConfig::default());
    p.run_ms(50);
    p.dev_connected = false;
    let t0 = p.now_ns;
    let t = p.run_until_event(500 * MS, |e| matches!(e, DriveEvent::Fault { .. }));
    assert!(
        t - t0 <= 12 * MS,
        "feedback loss after {} ms",
        (t - t0) / MS
    );
    p.run_until_event(500 * MS, |e| matches!(e, DriveEvent::HeartbeatLost { .. }));
    assert!(matches!(
        p.host_events
            .iter()
            .find(|(_, e)| matches!(e, DriveEvent::Fault { .. })),
        Some((
            _,
            DriveEvent::Fault {
                kind: FaultKind::FeedbackLost,
                code: 5,
                ..
            }
        ))
    ));
    assert_eq!(p.host.phase(), HostPhase::Faulted);
}

#[test]
fn sdo_abort_becomes_a_fault_naming_object_value_and_reason() {
    let mut p = Pair::new(&DriveHostConfig::default());
    // the drive refuses CSV: answer the 0x6060 write with abort 0x06090030
    p.tamper = Some(|f| {
        if f.to_string() == "581#6060600000000000" {
            Some(CanFrame::new(0x581, &[0x80, 0x60, 0x60, 0x00, 0x30, 0x00, 0x09, 0x06]).unwrap())
        } else {
            Some(*f)
        }
    });
    p.host.start(0).unwrap();
    p.run_until_event(1000 * MS, |e| matches!(e, DriveEvent::Fault { .. }));
    let Some((_, DriveEvent::Fault { kind, code, text })) = p.host_events.last() else {
        panic!("no fault")
    };
    assert_eq!((*kind, *code), (FaultKind::SdoAbort, 0x0609_0030));
    assert_eq!(
        text,
        "node 1 refused SDO write 0x6060:00 (modes of operation) = 9 (0x09): abort 0x06090030, value range exceeded; check the drive supports CSV mode"
    );
    assert_eq!(p.host.phase(), HostPhase::Faulted);
    p.run_ms(100);
    assert!(
        !p.log.iter().any(|(_, f)| f.id() == 0x201),
        "no RPDO after a failed start-up"
    );
}

#[test]
fn wrong_device_type_stops_the_start_up() {
    let mut p = Pair::new(&DriveHostConfig::default());
    p.tamper = Some(|f| {
        (f.to_string() == "581#4300100092010200")
            .then(|| {
                CanFrame::new(0x581, &[0x43, 0x00, 0x10, 0x00, 0x91, 0x01, 0x02, 0x00]).unwrap()
            })
            .or(Some(*f))
    });
    p.host.start(0).unwrap();
    p.run_until_event(1000 * MS, |e| {
        matches!(
            e,
            DriveEvent::Fault {
                kind: FaultKind::Identity,
                ..
            }
        )
    });
    assert_eq!(p.dev.nmt_state(), NmtState::PreOperational);
}

#[test]
fn the_same_story_twice_gives_the_same_bus_trace() {
    let story = || {
        let mut p = Pair::enabled(&DriveHostConfig::default());
        p.host.set_target_rpm(1234.0);
        p.run_ms(100);
        p.dev.inject_fault(p.now_ns, 0x8611);
        p.run_ms(50);
        p.host.fault_reset(p.now_ns).unwrap();
        p.run_ms(200);
        p.log
    };
    let (a, b) = (story(), story());
    if let Some(i) = (0..a.len().min(b.len())).find(|&i| a[i] != b[i]) {
        panic!("first difference at frame {i}: {:?} vs {:?}", a[i], b[i]);
    }
    assert_eq!(a.len(), b.len());
}

/// A pair whose first host died (SIGKILL) while running at 1000 rpm: the drive's heartbeat
/// consumer made it quick-stop into Fault (0x8130). A new host is started against it.
fn restarted_host_against_a_faulted_drive(cfg: &DriveHostConfig) -> (Pair, usize) {
    let mut p = Pair::enabled(&cfg_without_rpdo_timeout());
    p.host.set_target_rpm(1000.0);
    p.run_ms(100);
    p.host_alive = false;
    p.run_ms(300);
    assert_eq!(p.dev.state(), Cia402State::Fault);
    assert_eq!(p.dev.error_code(), 0x8130);
    // the supervisor restarts the motor service: a fresh host
    p.replace_host(cfg);
    let seen = p.host_events.len();
    p.host.start(p.now_ns).unwrap();
    (p, seen)
}

#[test]
fn a_restarted_host_resets_the_drive_it_finds_in_fault_and_enables_at_zero() {
    let (mut p, seen) = restarted_host_against_a_faulted_drive(&cfg_without_rpdo_timeout());
    p.run_until_event(3000 * MS, |e| *e == DriveEvent::Enabled);
    let events: Vec<&DriveEvent> = p.host_events[seen..].iter().map(|(_, e)| e).collect();
    let resets: Vec<_> = events
        .iter()
        .filter_map(|e| match e {
            DriveEvent::FaultResetAtStart {
                code,
                attempt,
                text,
            } => Some((*code, *attempt, text.clone())),
            _ => None,
        })
        .collect();
    assert_eq!(resets.len(), 1, "{events:?}");
    let (code, attempt, text) = &resets[0];
    assert_eq!((*code, *attempt), (0x8130, 1));
    assert_eq!(
        text,
        "node 1 is in fault at start-up (error 0x8130: CAN heartbeat error (heartbeat consumer or life guarding timeout)); fault reset 1/3 (drive.reset_fault_at_start), then enabling at 0 rpm"
    );
    assert!(
        !events.iter().any(|e| matches!(e, DriveEvent::Fault { .. })),
        "{events:?}"
    );
    assert_eq!(p.host.phase(), HostPhase::Running);
    assert_eq!(p.dev.state(), Cia402State::OperationEnabled);
    assert_eq!(p.dev.error_code(), 0);
    assert_eq!(p.host.status().target_rpm, 0);
    assert_eq!(p.dev.read_object(0x1016, 1).unwrap(), 0x007F_0064); // armed again
    // the edge: 0x0000 then 0x0080 in RPDO1
    let cws: Vec<u16> = p
        .log
        .iter()
        .filter(|(_, f)| f.id() == 0x201)
        .map(|(_, f)| u16::from_le_bytes([f.data()[0], f.data()[1]]))
        .collect();
    let edge = cws.windows(2).position(|w| w == [0x0000, 0x0080]);
    assert!(edge.is_some(), "no fault-reset edge in {cws:04X?}");
    p.host.set_target_rpm(500.0);
    p.run_ms(300);
    assert!((p.host.status().velocity_rpm - 500).abs() <= 5);
}

#[test]
fn a_fault_that_does_not_clear_at_start_up_gives_a_clear_error_after_three_resets() {
    let mut p = Pair::new(&DriveHostConfig::default());
    // the drive reports Fault (statusword 0x0008) and 0x7320 whatever the host sends
    p.tamper = Some(|f| match f.id() {
        0x181 => {
            let mut d = f.data().to_vec();
            d[..2].copy_from_slice(&0x0008u16.to_le_bytes());
            CanFrame::new(0x181, &d).ok()
        }
        0x281 => {
            let mut d = f.data().to_vec();
            d[6..8].copy_from_slice(&0x7320u16.to_le_bytes());
            CanFrame::new(0x281, &d).ok()
        }
        _ => Some(*f),
    });
    p.host.start(0).unwrap();
    let t = p.run_until_event(5000 * MS, |e| matches!(e, DriveEvent::Fault { .. }));
    let attempts = p
        .host_events
        .iter()
        .filter(|(_, e)| matches!(e, DriveEvent::FaultResetAtStart { .. }))
        .count();
    assert_eq!(attempts, 3);
    let Some((_, DriveEvent::Fault { kind, code, text })) = p.host_events.last() else {
        panic!("no fault")
    };
    assert_eq!((*kind, *code), (FaultKind::FaultResetRefused, 0x7320));
    assert_eq!(
        text,
        "node 1 was in fault at start-up and stayed in fault after 3 fault resets (statusword 0x0008, error 0x7320: position sensor error); remove the cause, then restart the motor service, or power-cycle the drive"
    );
    assert_eq!(p.host.phase(), HostPhase::Faulted);
    // three resets of at most enable_timeout_ms (500 ms) each, after a start-up of < 200 ms
    assert!(t <= 1800 * MS, "gave up after {} ms", t / MS);
    p.run_ms(100);
    assert!(
        !p.log
            .iter()
            .any(|(_, f)| f.id() == 0x201 && f.data()[0] == 0x0F),
        "never asked for operation enabled"
    );
}

#[test]
fn with_reset_fault_at_start_off_a_faulted_drive_is_an_error_naming_the_option() {
    let cfg = DriveHostConfig {
        reset_fault_at_start: false,
        ..cfg_without_rpdo_timeout()
    };
    let (mut p, seen) = restarted_host_against_a_faulted_drive(&cfg);
    p.run_until_event(3000 * MS, |e| matches!(e, DriveEvent::Fault { .. }));
    let fault = p.host_events[seen..].iter().find_map(|(_, e)| match e {
        DriveEvent::Fault { kind, text, .. } => Some((*kind, text.clone())),
        _ => None,
    });
    let (kind, text) = fault.expect("a fault");
    assert_eq!(kind, FaultKind::DriveFault);
    assert!(text.contains("drive.reset_fault_at_start is off"), "{text}");
    assert_eq!(p.host.phase(), HostPhase::Faulted);
    assert_eq!(p.dev.state(), Cia402State::Fault);
}

#[test]
fn a_disable_the_drive_never_confirms_quick_stops_and_leaves_the_watchdog_armed() {
    let mut p = Pair::enabled(&cfg_without_rpdo_timeout());
    p.host.set_target_rpm(1000.0);
    p.run_ms(100);
    // from now on the drive's TPDO1 always says Operation enabled (0x0637)
    p.tamper = Some(|f| {
        if f.id() == 0x181 {
            let mut d = f.data().to_vec();
            d[..2].copy_from_slice(&0x0637u16.to_le_bytes());
            CanFrame::new(0x181, &d).ok()
        } else {
            Some(*f)
        }
    });
    let from = p.log.len();
    p.host.shutdown(p.now_ns).unwrap();
    let t0 = p.now_ns;
    let t = p.run_until_event(1000 * MS, |e| {
        matches!(e, DriveEvent::ShutdownUnconfirmed { .. })
    });
    assert!(t - t0 >= 200 * MS, "gave up after {} ms", (t - t0) / MS);
    let Some((_, DriveEvent::ShutdownUnconfirmed { text })) = p.host_events.last() else {
        panic!("no warning")
    };
    assert!(
        text.starts_with(
            "node 1 did not confirm the disable within 200 ms (state operation enabled"
        ),
        "{text}"
    );
    assert!(
        text.contains("heartbeat consumer 0x1016 stays armed"),
        "{text}"
    );
    assert!(
        !p.host_events
            .iter()
            .any(|(_, e)| *e == DriveEvent::ShutdownComplete)
    );
    assert_eq!(p.host.phase(), HostPhase::Stopped);
    let sent: Vec<String> = p.log[from..].iter().map(|(_, f)| f.to_string()).collect();
    let qs = sent.iter().position(|f| f == "201#020000000000");
    let preop = sent.iter().position(|f| f == "000#8001");
    assert!(
        matches!((qs, preop), (Some(a), Some(b)) if a < b),
        "quick stop then NMT Enter Pre-operational: {sent:?}"
    );
    assert!(
        !sent.iter().any(|f| f.starts_with("601#23161001")),
        "0x1016:01 must not be disarmed"
    );
    assert_eq!(p.dev.read_object(0x1016, 1).unwrap(), 0x007F_0064);
    assert_eq!(p.dev.nmt_state(), NmtState::PreOperational);
    // the host is silent now: the armed consumer trips
    let t1 = p.now_ns;
    p.run_ms(300);
    assert!(
        p.emcys().iter().any(|&(t, c)| t >= t1 && c == 0x8130),
        "EMCY {:?}",
        p.emcys()
    );
    assert_eq!(p.dev.velocity_command_rpm(p.now_ns), 0.0);
}

#[test]
fn a_host_restarted_before_any_watchdog_fired_quick_stops_then_enables_from_a_known_state() {
    let cfg = cfg_without_rpdo_timeout();
    let mut p = Pair::enabled(&cfg);
    p.host.set_target_rpm(1000.0);
    p.run_ms(200);
    p.host_alive = false; // SIGKILL, and the supervisor restarts it 4 ms later
    p.run_ms(4);
    assert_eq!(p.dev.state(), Cia402State::OperationEnabled);
    let from = p.log.len();
    let seen = p.host_events.len();
    p.replace_host(&cfg);
    p.host.start(p.now_ns).unwrap();
    p.run_ms(1);
    // the first frame quick-stops the drive before Reset Communication disarms its watchdog
    let first: Vec<String> = p.log[from..]
        .iter()
        .take(2)
        .map(|(_, f)| f.to_string())
        .collect();
    assert_eq!(first, ["601#2B40600002000000", "000#8201"]);
    assert_eq!(p.dev.state(), Cia402State::QuickStopActive);
    p.run_until_event(2000 * MS, |e| *e == DriveEvent::Enabled);
    let events: Vec<&DriveEvent> = p.host_events[seen..].iter().map(|(_, e)| e).collect();
    assert_eq!(events, [&DriveEvent::Configured, &DriveEvent::Enabled]);
    assert_eq!(p.dev.state(), Cia402State::OperationEnabled);
    assert_eq!(p.dev.velocity_command_rpm(p.now_ns), 0.0);
    p.run_ms(100);
    assert_eq!(p.host.phase(), HostPhase::Running, "{:?}", p.host_events);
}

/// EMCY codes the device has raised and not yet handed out.
fn drained_emcys(dev: &mut DriveDevice) -> Vec<u16> {
    std::iter::from_fn(|| dev.poll_event())
        .filter_map(|e| match e {
            DeviceEvent::Emcy { code } => Some(code),
            _ => None,
        })
        .collect()
}

#[test]
fn a_clock_switch_restarts_the_drives_watches_instead_of_tripping_them() {
    // a simulated drive that goes from wall time to a lockstep run's simulated time: its clock
    // jumps by the graph's start-up time (300 ms here, on a busy machine)
    let jumped = |rebase: bool| {
        let mut p = Pair::enabled(&DriveHostConfig::default()); // 0x60C2 = 2 ms
        p.host.set_target_rpm(500.0);
        p.run_ms(50);
        let _ = drained_emcys(&mut p.dev);
        let t = p.now_ns + 300 * MS;
        if rebase {
            p.dev.rebase_clock(t);
        }
        p.dev.handle_timeout(t);
        (drained_emcys(&mut p.dev), p.dev.state())
    };
    // without the rebase the jump reads as a silent host: heartbeat consumer 0x8130 (100 ms)
    // or RPDO timeout 0x8250
    let (codes, state) = jumped(false);
    assert!(
        !codes.is_empty() && codes.iter().all(|c| [0x8130, 0x8250].contains(c)),
        "{codes:x?}"
    );
    assert_ne!(state, Cia402State::OperationEnabled);
    // with it, every watch restarts at the new time: nothing trips, the drive stays enabled
    let (codes, state) = jumped(true);
    assert!(codes.is_empty(), "EMCY after a rebase: {codes:x?}");
    assert_eq!(state, Cia402State::OperationEnabled);
}

/// The events of `p` since `from_ns` that match `pred`.
fn events_since(p: &Pair, from_ns: u64, pred: impl Fn(&DriveEvent) -> bool) -> Vec<DriveEvent> {
    p.host_events
        .iter()
        .filter(|(t, e)| *t >= from_ns && pred(e))
        .map(|(_, e)| e.clone())
        .collect()
}

#[test]
fn a_link_fault_during_the_run_is_reset_by_the_host_once_the_drive_answers_again() {
    // docs/SAFETY.md: a lost link quick-stops the drive; the host resets it by itself once the
    // drive is heard again and enables it at 0 rpm
    let mut p = Pair::enabled(&DriveHostConfig::default());
    p.host.set_target_rpm(1000.0);
    p.run_ms(100);
    let t0 = p.now_ns;
    p.dev_connected = false; // the drive's frames lost for 60 ms
    p.run_ms(60);
    assert_eq!(p.host.phase(), HostPhase::Faulted, "feedback lost");
    assert!(
        events_since(&p, t0, |e| matches!(e, DriveEvent::LinkRecovering { .. })).is_empty(),
        "no reset while the drive is silent"
    );
    p.dev_connected = true;
    let t1 = p.now_ns;
    p.run_until_event(2000 * MS, |e| matches!(e, DriveEvent::LinkRecovered { .. }));
    let tries = events_since(&p, t1, |e| matches!(e, DriveEvent::LinkRecovering { .. }));
    assert_eq!(tries[0], DriveEvent::LinkRecovering { attempt: 1, of: 5 });
    assert_eq!(p.host.phase(), HostPhase::Running);
    assert_eq!(p.dev.state(), Cia402State::OperationEnabled);
    assert!(p.host.status().velocity_rpm.abs() <= 5, "enabled at 0 rpm");
    p.host.set_target_rpm(500.0);
    p.run_ms(300);
    assert!((p.host.status().velocity_rpm - 500).abs() <= 5);
}

#[test]
fn a_drive_fault_is_never_reset_by_the_host_and_recovery_can_be_turned_off() {
    let mut p = Pair::enabled(&DriveHostConfig::default());
    p.host.set_target_rpm(1000.0);
    p.run_ms(100);
    p.dev.inject_fault(p.now_ns, 0x2310); // overcurrent: not the link's
    p.run_ms(500);
    assert_eq!(p.host.phase(), HostPhase::Faulted);
    assert!(events_since(&p, 0, |e| matches!(e, DriveEvent::LinkRecovering { .. })).is_empty());

    let mut p = Pair::enabled(&DriveHostConfig {
        link_recovery_attempts: 0,
        ..DriveHostConfig::default()
    });
    p.host.set_target_rpm(1000.0);
    p.run_ms(100);
    p.dev_connected = false;
    p.run_ms(60);
    p.dev_connected = true;
    p.run_ms(500);
    assert_eq!(p.host.phase(), HostPhase::Faulted, "off: left in Fault");
    assert!(events_since(&p, 0, |e| matches!(e, DriveEvent::LinkRecovering { .. })).is_empty());
}

#[test]
fn a_fault_during_the_start_up_is_the_start_ups_not_a_recovery() {
    let mut p = Pair::new(&DriveHostConfig::default());
    p.dev_connected = false; // no boot-up: BootTimeout, a link fault
    p.host.start(p.now_ns).unwrap();
    p.run_ms(2500);
    assert_eq!(p.host.phase(), HostPhase::Faulted);
    p.dev_connected = true;
    p.run_ms(500);
    assert_eq!(
        p.host.phase(),
        HostPhase::Faulted,
        "never ran: no reset by itself"
    );
    assert!(events_since(&p, 0, |e| matches!(e, DriveEvent::LinkRecovering { .. })).is_empty());
}
