//! Drawing a [`Snapshot`] with ratatui widgets: a header, the topic table, the service table.

use ratatui::Frame;
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Cell, Paragraph, Row, Table};

use super::TopError;
use super::model::{ServiceRow, Snapshot, TopicRow};
use super::names;

/// The key help shown under the tables in the interactive view.
pub const HELP: &str = "q, Esc or Ctrl-C quits";

/// Width of the plain-text frame of `--once`, columns.
pub const TEXT_WIDTH: u16 = 118;

const HEADER_ROWS: u16 = 5;

/// Rows the frame needs to show every table row (and the help line).
pub fn frame_height(snap: &Snapshot) -> u16 {
    let topics = snap.topics.len() as u16 + 3;
    let services = (snap.services.len().max(1) as u16).saturating_add(3);
    HEADER_ROWS + topics + services + 1
}

/// Draws `snap` on the whole frame, with the key help at the bottom.
pub fn render(snap: &Snapshot, frame: &mut Frame) {
    draw(snap, frame, Some(HELP));
}

/// `snap` as plain text, `width` columns wide (the `--once` output), trailing blanks trimmed.
pub fn to_text(snap: &Snapshot, width: u16) -> Result<String, TopError> {
    let mut terminal = Terminal::new(TestBackend::new(width, frame_height(snap)))
        .map_err(|e| TopError::Text(e.to_string()))?;
    terminal
        .draw(|f| draw(snap, f, None))
        .map_err(|e| TopError::Text(e.to_string()))?;
    Ok(buffer_text(terminal.backend().buffer()))
}

/// The symbols of `buf`, one line per row, trailing blanks trimmed.
pub fn buffer_text(buf: &Buffer) -> String {
    let width = usize::from(buf.area.width.max(1));
    let mut out = String::new();
    for row in buf.content.chunks(width) {
        let line: String = row.iter().map(|c| c.symbol()).collect();
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}

fn draw(snap: &Snapshot, frame: &mut Frame, help: Option<&str>) {
    let topics_h = snap.topics.len() as u16 + 3;
    let services_h = (snap.services.len().max(1) as u16).saturating_add(3);
    let [head, topics, services, foot] = Layout::vertical([
        Constraint::Length(HEADER_ROWS),
        Constraint::Length(topics_h),
        Constraint::Length(services_h),
        Constraint::Min(u16::from(help.is_some())),
    ])
    .areas(frame.area());
    frame.render_widget(header(snap), head);
    frame.render_widget(topic_table(&snap.topics), topics);
    frame.render_widget(service_table(&snap.services), services);
    if let Some(h) = help {
        frame.render_widget(Paragraph::new(h).style(dim()), Rect { height: 1, ..foot });
    }
}

fn dim() -> Style {
    Style::default().fg(Color::DarkGray)
}

fn bold() -> Style {
    Style::default().add_modifier(Modifier::BOLD)
}

fn header(snap: &Snapshot) -> Paragraph<'static> {
    let graph = match snap.graph {
        None => "no data".to_string(),
        Some(g) => format!(
            "{}, {}, {}",
            names::command_name(g.command),
            if g.lockstep { "lockstep" } else { "real time" },
            if g.armed { "armed" } else { "not armed" }
        ),
    };
    let drive = snap
        .drive_state
        .map_or_else(|| "no data".to_string(), names::drive_name);
    let line1 = Line::from(vec![
        Span::styled("domain ", dim()),
        Span::styled(snap.domain.clone(), bold()),
        Span::styled("   graph ", dim()),
        Span::raw(graph),
        Span::styled("   drive ", dim()),
        Span::raw(drive),
        Span::styled(format!("   interval {:.0} ms", snap.interval_ms), dim()),
    ]);
    let line2 = Line::from(vec![
        Span::styled("sensing ", dim()),
        Span::raw(sensing_text(snap.sensing.as_ref())),
    ]);
    let line3 = Line::from(snap.note.clone());
    Paragraph::new(vec![line1, line2, line3]).block(
        Block::default()
            .borders(Borders::ALL)
            .title(" polyknee top "),
    )
}

/// The drive's measurements and the fused estimate, one line.
pub fn sensing_text(s: Option<&crate::model::Sensing>) -> String {
    let Some(s) = s else {
        return "no data".to_string();
    };
    let position = s
        .position_inc
        .map_or_else(|| "no TPDO2".to_string(), |p| format!("{p} inc"));
    let torque = num(s.torque_mnm, 1);
    let fused = match (s.fused_rod_mm, s.fusion_lost) {
        (_, true) => "fused: LOST LOCK (encoder alone)".to_string(),
        (Some((r, sd)), false) => format!("fused rod {r:.3} ± {sd:.3} mm"),
        (None, false) => "encoder feedback".to_string(),
    };
    format!(
        "speed {:.0} rpm   position {position}   torque {torque} mN·m   {fused}",
        s.speed_rpm
    )
}

fn num(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_string(), |v| format!("{v:.digits$}"))
}

fn topic_row(t: &TopicRow) -> Row<'static> {
    let age = t
        .age_ms
        .map_or_else(|| "no data".to_string(), |a| format!("{a:.1}"));
    Row::new(vec![
        Cell::from(t.topic),
        Cell::from(format!("{:.1}", t.rate_hz)),
        Cell::from(t.samples.to_string()),
        Cell::from(age),
        Cell::from(num(t.latency_p50_us, 0)),
        Cell::from(num(t.latency_p99_us, 0)),
        Cell::from(t.readers.to_string()),
        Cell::from(
            t.reader_misses
                .map_or_else(|| "-".into(), |m| m.to_string()),
        ),
        Cell::from(
            t.reader_slack_min_us
                .map_or_else(|| "-".into(), |s| s.to_string()),
        ),
    ])
}

fn topic_table(topics: &[TopicRow]) -> Table<'static> {
    let head = Row::new([
        "topic",
        "rate Hz",
        "samples",
        "age ms",
        "p50 µs",
        "p99 µs",
        "readers",
        "misses",
        "min slack µs",
    ])
    .style(bold());
    let widths = [
        Constraint::Length(27),
        Constraint::Length(8),
        Constraint::Length(9),
        Constraint::Length(10),
        Constraint::Length(8),
        Constraint::Length(8),
        Constraint::Length(7),
        Constraint::Length(7),
        Constraint::Length(12),
    ];
    Table::new(topics.iter().map(topic_row), widths)
        .header(head)
        .block(
            Block::default()
                .borders(Borders::ALL)
                .title(" topics (latency: this observer's receive − publish; misses, slack: reported by readers) "),
        )
}

fn service_row(s: &ServiceRow) -> Row<'static> {
    let (alive, style) = if s.dead {
        (
            format!("DEAD? {:.0}", s.liveness_ms),
            Style::default().fg(Color::Red).add_modifier(Modifier::BOLD),
        )
    } else {
        (format!("{:.0}", s.liveness_ms), Style::default())
    };
    Row::new(vec![
        Cell::from(s.name.clone()),
        Cell::from(alive).style(style),
        Cell::from(names::state_name(s.state)),
        Cell::from(s.pid.to_string()),
        Cell::from(s.restarts.to_string()),
        Cell::from(s.deadline_misses.to_string()),
        Cell::from(s.faults.to_string()),
        Cell::from(s.published.to_string()),
    ])
}

fn service_table(services: &[ServiceRow]) -> Table<'static> {
    let head = Row::new([
        "service",
        "heartbeat ms",
        "state",
        "pid",
        "restarts",
        "misses",
        "faults",
        "published",
    ])
    .style(bold());
    let widths = [
        Constraint::Length(11),
        Constraint::Length(14),
        Constraint::Length(10),
        Constraint::Length(8),
        Constraint::Length(8),
        Constraint::Length(8),
        Constraint::Length(8),
        Constraint::Length(10),
    ];
    let rows: Vec<Row<'static>> = if services.is_empty() {
        vec![Row::new(["no data"])]
    } else {
        services.iter().map(service_row).collect()
    };
    Table::new(rows, widths)
        .header(head)
        .block(Block::default().borders(Borders::ALL).title(" services "))
}

#[cfg(test)]
mod tests;
