//! # polyknee-top
//!
//! `polyknee top`: a live terminal view of a running graph (docs/TELEMETRY.md). The only crate of the
//! workspace that links ratatui.
//!
//! Per data topic: rate over the last interval, samples, age of the newest sample, this
//! observer's receive latency (p50/p99) and the deadline misses and smallest slack that the
//! topic's readers report in their heartbeats. Per service (from `polyknee/health`): time since
//! its last heartbeat (`DEAD?` beyond 500 ms), state, pid, restarts seen, misses, faults. A header
//! with the domain, the graph's run state and the motor's drive state.
//!
//! - [`model::TopModel`]: the figures, fed with plain values (no I/O, time passed in).
//! - [`render::render`]: ratatui widgets for one [`model::Snapshot`]; [`render::to_text`] for
//!   `--once`.
//! - [`shell`]: the node `polyknee-top`, which only subscribes and exists only while a graph
//!   is alive in the domain (so `polyknee run` still finds the domain free).
//!
//! Interactive mode uses raw mode and the alternate screen; `q`, Esc or Ctrl-C quits and the
//! terminal is restored on every exit path. `--once` prints one frame as plain text.
#![warn(missing_docs)]

pub mod model;
pub mod names;
pub mod nodes;
pub mod render;
pub mod shell;

use std::io::IsTerminal;
use std::time::Duration;

use polyknee_runtime::ipc::{self, Domain, IpcError};
use ratatui::DefaultTerminal;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};

use model::Snapshot;
use shell::{Flow, View};

/// Shortest refresh interval, ms.
pub const MIN_INTERVAL_MS: u64 = 50;
/// Longest refresh interval, ms.
pub const MAX_INTERVAL_MS: u64 = 60_000;

/// Arguments of `polyknee top`.
#[derive(Debug, Clone, PartialEq, Eq, clap::Args)]
pub struct TopArgs {
    /// Domain (iceoryx2 prefix); default: POLYKNEE_DOMAIN or the default profile's run.domain.
    #[arg(long)]
    pub domain: Option<String>,
    /// Refresh interval, ms (rates and latencies cover one interval).
    #[arg(long, default_value_t = 500,
          value_parser = clap::value_parser!(u64).range(MIN_INTERVAL_MS..=MAX_INTERVAL_MS))]
    pub interval_ms: u64,
    /// Collect one interval, print the frame as plain text and exit (no raw mode).
    #[arg(long)]
    pub once: bool,
}

impl Default for TopArgs {
    fn default() -> Self {
        Self {
            domain: None,
            interval_ms: 500,
            once: false,
        }
    }
}

/// Why `polyknee top` stopped.
#[derive(Debug, thiserror::Error)]
pub enum TopError {
    /// `--interval-ms` outside [`MIN_INTERVAL_MS`]..=[`MAX_INTERVAL_MS`].
    #[error(
        "top: --interval-ms {0} is outside {MIN_INTERVAL_MS}..={MAX_INTERVAL_MS} ms; pick a value in that range"
    )]
    Interval(u64),
    /// The domain name is not one iceoryx2 accepts.
    #[error("top: {0}")]
    Domain(Box<IpcError>),
    /// Interactive mode without a terminal.
    #[error("top: stdout is not a terminal; use `polyknee top --once` for plain text")]
    NotATerminal,
    /// Raw mode or the alternate screen could not be set up.
    #[error("top: cannot set up the terminal ({0}); use `polyknee top --once` for plain text")]
    Terminal(std::io::Error),
    /// Drawing on the terminal failed.
    #[error("top: cannot draw on the terminal: {0}")]
    Draw(std::io::Error),
    /// Reading the keyboard failed.
    #[error("top: cannot read the keyboard: {0}")]
    Keyboard(std::io::Error),
    /// The plain-text frame of `--once` could not be drawn (ratatui's message).
    #[error("top: cannot draw the text frame: {0}")]
    Text(String),
    /// The observer could not open the domain's topics.
    #[error("top: cannot watch domain `{domain}`: {source}{hint}")]
    Watch {
        /// The domain.
        domain: String,
        /// iceoryx2's refusal.
        source: Box<IpcError>,
        /// What to do about it ("" when nothing specific).
        hint: &'static str,
    },
    /// The observer could not wait on the domain's topics (iceoryx2's message).
    #[error("top: cannot wait on domain `{domain}`: {what}")]
    Wait {
        /// The domain.
        domain: String,
        /// What iceoryx2 said.
        what: String,
    },
}

/// The domain `args` names: `--domain`, else `POLYKNEE_DOMAIN`, else the default profile's.
pub fn domain_of(args: &TopArgs) -> Result<Domain, TopError> {
    let d = match &args.domain {
        Some(d) => Domain::new(d),
        None => Domain::from_env_or(&polyknee_common::profile::RunConfig::default().domain),
    };
    d.map_err(|e| TopError::Domain(Box::new(e)))
}

/// Runs `polyknee top` until `q` (or, with `--once`, for one interval).
pub fn run_top(args: &TopArgs) -> Result<(), TopError> {
    if !(MIN_INTERVAL_MS..=MAX_INTERVAL_MS).contains(&args.interval_ms) {
        return Err(TopError::Interval(args.interval_ms));
    }
    let domain = domain_of(args)?;
    let interval = Duration::from_millis(args.interval_ms);
    polyknee_runtime::signals::install();
    ipc::init_iceoryx_logging();
    if args.once {
        return shell::watch(&domain, interval, &mut PrintOnce, true);
    }
    if !std::io::stdout().is_terminal() {
        return Err(TopError::NotATerminal);
    }
    // restores the terminal when dropped: on return, on error and on unwinding
    let _restore = Restore;
    let terminal = ratatui::try_init().map_err(TopError::Terminal)?;
    let mut view = Screen {
        terminal,
        last: None,
    };
    shell::watch(&domain, interval, &mut view, false)
}

/// Leaves raw mode and the alternate screen when dropped.
struct Restore;

impl Drop for Restore {
    fn drop(&mut self) {
        let _ = ratatui::try_restore();
    }
}

/// `--once`: prints the first frame and quits.
struct PrintOnce;

impl View for PrintOnce {
    fn frame(&mut self, snap: &Snapshot) -> Result<Flow, TopError> {
        print!("{}", render::to_text(snap, render::TEXT_WIDTH)?);
        Ok(Flow::Quit)
    }

    fn keys(&mut self) -> Result<Flow, TopError> {
        Ok(Flow::Continue)
    }
}

/// The interactive view on the alternate screen.
struct Screen {
    terminal: DefaultTerminal,
    last: Option<Snapshot>,
}

impl Screen {
    fn draw(&mut self) -> Result<(), TopError> {
        if let Some(snap) = &self.last {
            self.terminal
                .draw(|f| render::render(snap, f))
                .map_err(TopError::Draw)?;
        }
        Ok(())
    }
}

/// Whether `key` asks to quit: `q`, Esc or Ctrl-C.
fn quits(code: KeyCode, modifiers: KeyModifiers) -> bool {
    matches!(code, KeyCode::Char('q') | KeyCode::Esc)
        || (code == KeyCode::Char('c') && modifiers.contains(KeyModifiers::CONTROL))
}

impl View for Screen {
    fn frame(&mut self, snap: &Snapshot) -> Result<Flow, TopError> {
        self.last = Some(snap.clone());
        self.draw()?;
        Ok(Flow::Continue)
    }

    fn keys(&mut self) -> Result<Flow, TopError> {
        while event::poll(Duration::ZERO).map_err(TopError::Keyboard)? {
            match event::read().map_err(TopError::Keyboard)? {
                Event::Key(k) if k.kind == KeyEventKind::Press && quits(k.code, k.modifiers) => {
                    return Ok(Flow::Quit);
                }
                Event::Resize(..) => self.draw()?,
                _ => {}
            }
        }
        Ok(Flow::Continue)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        top: TopArgs,
    }

    #[test]
    fn arguments_parse_with_defaults_and_reject_a_bad_interval() {
        let a = Cli::try_parse_from(["top"]).map(|c| c.top);
        assert_eq!(a.ok(), Some(TopArgs::default()));
        let a = Cli::try_parse_from(["top", "--domain", "lab", "--interval-ms", "250", "--once"]);
        let a = a.map(|c| c.top).ok();
        assert_eq!(
            a,
            Some(TopArgs {
                domain: Some("lab".into()),
                interval_ms: 250,
                once: true
            })
        );
        assert!(Cli::try_parse_from(["top", "--interval-ms", "5"]).is_err());
        let e = run_top(&TopArgs {
            interval_ms: 1,
            ..TopArgs::default()
        });
        assert!(matches!(e, Err(TopError::Interval(1))), "{e:?}");
        assert!(e.is_err_and(|e| e.to_string().contains("--interval-ms 1")));
        let e = domain_of(&TopArgs {
            domain: Some("no/slash".into()),
            ..TopArgs::default()
        });
        assert!(e.is_err_and(|e| e.to_string().contains("no/slash")));
    }

    #[test]
    fn q_escape_and_ctrl_c_quit() {
        assert!(quits(KeyCode::Char('q'), KeyModifiers::NONE));
        assert!(quits(KeyCode::Esc, KeyModifiers::NONE));
        assert!(quits(KeyCode::Char('c'), KeyModifiers::CONTROL));
        assert!(!quits(KeyCode::Char('c'), KeyModifiers::NONE));
        assert!(!quits(KeyCode::Enter, KeyModifiers::NONE));
    }

    /// Run with a graph going: `polyknee run --duration 20 --quiet &` (or set POLYKNEE_DOMAIN /
    /// pass its `--domain` through the environment), then
    /// `cargo test -p polyknee-top --lib tests::once_against_a_running_graph -- --ignored --nocapture`.
    #[test]
    #[ignore = "needs a running graph in the default domain (or POLYKNEE_DOMAIN)"]
    fn once_against_a_running_graph() {
        let args = TopArgs {
            once: true,
            ..TopArgs::default()
        };
        if let Err(e) = run_top(&args) {
            panic!("{e}");
        }
    }

    /// The interactive view, by hand: with a graph going, run the test binary under a terminal
    /// (`script -qc '<test binary> --ignored --nocapture top::tests::interactive' /dev/null`)
    /// and press `q`.
    #[test]
    #[ignore = "needs a terminal and a running graph"]
    fn interactive_against_a_running_graph() {
        if let Err(e) = run_top(&TopArgs::default()) {
            panic!("{e}");
        }
    }
}
