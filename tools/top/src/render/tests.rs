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
