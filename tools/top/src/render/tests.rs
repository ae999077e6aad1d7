//! Rendering into ratatui's `TestBackend`, checked cell by cell as text.

use polyknee_common::msg::{Header, Health, MotorState, RunControl, ServiceId, drive_state};
use polyknee_common::msg::{run_command, service_state};
use polyknee_common::timing::TOPIC_NAMES;
use polyknee_common::topics;
use ratatui::Terminal;
use ratatui::backend::TestBackend;

use super::super::model::TopModel;
use super::*;

const MS: u64 = 1_000_000;
const T0: u64 = 5_000 * MS;

fn beat(id: ServiceId, pid: u32, stamp_ns: u64) -> Health {
    Health {
        header: Header {
            stamp_ns,
            ..Header::default()
        },
        service: id as u32,
        state: service_state::RUNNING,
        pid,
        ..Health::default()
    }
}

/// A graph at 500 Hz on the encoder; the planner's last heartbeat is 800 ms old.
fn busy() -> Snapshot {
    let mut m = TopModel::new("lab-1", T0);
    for k in 0..250u64 {
        let stamp = T0 + k * 2 * MS;
        m.on_sample(topics::ENCODER.name, stamp, stamp + 40_000);
        m.on_sample(topics::MOTOR_COMMAND.name, stamp, stamp + 60_000);
    }
    m.on_health(&beat(ServiceId::Encoder, 11, T0 + 450 * MS), T0 + 450 * MS);
    m.on_health(&beat(ServiceId::Planner, 12, T0 - 300 * MS), T0);
    m.on_run(&RunControl {
        command: run_command::START,
        armed: 1,
        ..RunControl::default()
    });
    m.on_motor(&MotorState {
        drive_state: drive_state::RUNNING,
        ..MotorState::default()
    });
    m.set_note("attached to 6 nodes");
    m.snapshot(T0 + 500 * MS)
}

fn screen(snap: &Snapshot, w: u16, h: u16) -> String {
    let mut t = match Terminal::new(TestBackend::new(w, h)) {
        Ok(t) => t,
        Err(e) => panic!("test backend: {e}"),
    };
    if let Err(e) = t.draw(|f| render(snap, f)) {
        panic!("draw: {e}");
    }
    buffer_text(t.backend().buffer())
}

fn line_with<'a>(text: &'a str, what: &str) -> &'a str {
    text.lines()
        .find(|l| l.contains(what))
        .unwrap_or_else(|| panic!("no line with `{what}` in\n{text}"))
}

#[test]
fn frame_shows_topics_rates_services_and_a_dead_marker() {
    let snap = busy();
    let text = screen(&snap, TEXT_WIDTH, frame_height(&snap));
    for name in &TOPIC_NAMES[1..] {
        assert!(text.contains(name), "topic {name} missing in\n{text}");
    }
    let enc = line_with(&text, "polyknee/encoder ");
    assert!(enc.contains("500.0"), "encoder rate: {enc}");
    assert!(enc.contains("250"), "encoder samples: {enc}");
    assert!(enc.contains(" 40 "), "encoder p50 µs: {enc}");
    let cmd = line_with(&text, "polyknee/motor/command");
    assert!(cmd.contains(" 60 "), "command p50 µs: {cmd}");
    let plant = line_with(&text, "polyknee/plant/state");
    assert!(plant.contains("no data"), "silent topic: {plant}");
    let planner = line_with(&text, "planner");
    assert!(
        planner.contains("DEAD? 800"),
        "planner is silent: {planner}"
    );
    let encoder = line_with(&text, "running    ");
    assert!(encoder.contains("encoder") && !encoder.contains("DEAD"));
    assert!(text.contains("lab-1"));
    assert!(text.contains("start, real time, armed"));
    assert!(line_with(&text, "drive").contains("drive running"));
    assert!(text.contains("attached to 6 nodes"));
    assert!(text.contains(HELP));
}

#[test]
fn empty_domain_says_no_data() {
    let mut m = TopModel::new("empty", T0);
    m.set_note("no graph in domain `empty`");
    let snap = m.snapshot(T0 + 500 * MS);
    let text = match to_text(&snap, TEXT_WIDTH) {
        Ok(t) => t,
        Err(e) => panic!("{e}"),
    };
    assert!(line_with(&text, "graph").contains("graph no data"));
    assert!(line_with(&text, "graph").contains("drive no data"));
    assert!(line_with(&text, "polyknee/encoder").contains("no data"));
    let services = text
        .lines()
        .skip_while(|l| !l.contains("services"))
        .nth(2)
        .unwrap_or_default();
    assert!(services.contains("no data"), "service table: {services}");
    assert!(!text.contains(HELP), "the text frame has no key help");
    assert_eq!(text.lines().count(), usize::from(frame_height(&snap)));
}

#[test]
fn a_small_terminal_clips_without_panicking() {
    let snap = busy();
    for (w, h) in [(10, 3), (40, 8), (1, 1), (200, 60)] {
        let text = screen(&snap, w, h);
        assert_eq!(text.lines().count(), usize::from(h));
    }
}

#[test]
fn the_sensing_line_shows_the_drives_measurements_and_the_fused_estimate() {
    use polyknee_common::msg::{ControllerStatus, controller_flags, motor_sensing};
    let mut m = TopModel::new("lab-2", T0);
    let text = |m: &mut TopModel| match to_text(&m.snapshot(T0 + 500 * MS), TEXT_WIDTH) {
        Ok(t) => t,
        Err(e) => panic!("{e}"),
    };
    assert!(line_with(&text(&mut m), "sensing").contains("sensing no data"));
    m.on_motor(&MotorState {
        drive_state: drive_state::RUNNING,
        speed_rpm: 1234.4,
        position_inc: -77,
        torque_mnm: 12.34,
        sensing: motor_sensing::POSITION | motor_sensing::TORQUE,
        ..MotorState::default()
    });
    m.on_status(&ControllerStatus {
        fused_rod_mm: 101.2345,
        fused_sigma_mm: 0.012,
        ..ControllerStatus::default()
    });
    let t = text(&mut m);
    let line = line_with(&t, "sensing");
    for want in [
        "1234 rpm",
        "-77 inc",
        "12.3 mN",
        "fused rod 101.234 ± 0.012 mm",
    ] {
        assert!(line.contains(want), "`{want}` in {line}");
    }
    // a drive without TPDO2, the encoder alone, then lost lock
    m.on_motor(&MotorState::default());
    m.on_status(&ControllerStatus {
        fused_rod_mm: f64::NAN,
        fused_sigma_mm: f64::NAN,
        ..ControllerStatus::default()
    });
    let t = text(&mut m);
    let line = line_with(&t, "sensing");
    assert!(
        line.contains("no TPDO2") && line.contains("encoder feedback"),
        "{line}"
    );
    m.on_status(&ControllerStatus {
        flags: controller_flags::FUSION_LOST,
        ..ControllerStatus::default()
    });
    let t = text(&mut m);
    assert!(line_with(&t, "sensing").contains("LOST LOCK"), "{t}");
}
