//! Restart policy: whether a service whose process ended is restarted, and after how long.
//!
//! `[supervisor]` gives each service a policy (`never`, `on-failure`, `always`), a limit of
//! `max_restarts` restarts within `window_s`, and a back-off of `backoff_ms` that doubles with
//! each restart still inside the window (at most 2¹⁰ × `backoff_ms`).

use polyknee_common::msg::ServiceId;
use polyknee_common::profile::{RestartPolicy, SupervisorConfig};

/// Why a service is not restarted.
#[derive(Debug, Clone, PartialEq)]
pub enum GiveUp {
    /// Its policy does not restart this kind of exit.
    Policy(RestartPolicy),
    /// It was restarted `restarts` times within the last `window_s` already.
    TooMany {
        /// Restarts inside the window.
        restarts: usize,
        /// The window, s.
        window_s: f64,
    },
}

impl std::fmt::Display for GiveUp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GiveUp::Policy(p) => write!(f, " and its restart policy is {p:?}"),
            GiveUp::TooMany { restarts, window_s } => {
                write!(f, ", {restarts} restarts within {window_s} s already")
            }
        }
    }
}

/// A restart to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Restart {
    /// Which restart inside the window this is (1 = the first).
    pub attempt: usize,
    /// The limit inside the window.
    pub of: u64,
    /// Back-off before the new process starts, ns.
    pub backoff_ns: u64,
}

/// The restarts done per service (their times, ns) and the decision for the next.
#[derive(Debug, Clone, Default)]
pub struct RestartBook {
    history: Vec<(ServiceId, Vec<u64>)>,
}

impl RestartBook {
    /// Decides on the end of `id`'s process at `now_ns` (`success`: exit status 0).
    pub fn on_exit(
        &mut self,
        cfg: &SupervisorConfig,
        id: ServiceId,
        success: bool,
        now_ns: u64,
    ) -> Result<Restart, GiveUp> {
        let policy = cfg.policy(id);
        let allowed = match policy {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => !success,
            RestartPolicy::Always => true,
        };
        let window_ns = cfg.window_s * 1e9;
        let history = self.history_mut(id);
        history.retain(|t| ((now_ns.saturating_sub(*t)) as f64) < window_ns);
        let n = history.len();
        if !allowed {
            return Err(GiveUp::Policy(policy));
        }
        if n as u64 >= cfg.max_restarts {
            return Err(GiveUp::TooMany {
                restarts: n,
                window_s: cfg.window_s,
            });
        }
        Ok(Restart {
            attempt: n + 1,
            of: cfg.max_restarts,
            backoff_ns: backoff_ns(cfg.backoff_ms, n),
        })
    }

    /// Notes that `id` was restarted at `now_ns`.
    pub fn restarted(&mut self, id: ServiceId, now_ns: u64) {
        self.history_mut(id).push(now_ns);
    }

    fn history_mut(&mut self, id: ServiceId) -> &mut Vec<u64> {
        let i = match self.history.iter().position(|(s, _)| *s == id) {
            Some(i) => i,
            None => {
                self.history.push((id, Vec::new()));
                self.history.len() - 1
            }
        };
        &mut self.history[i].1
    }
}

/// Back-off before the restart that follows `earlier` restarts inside the window, ns:
/// `backoff_ms` doubled per earlier restart, at most 2¹⁰ times.
pub fn backoff_ns(backoff_ms: u64, earlier: usize) -> u64 {
    (backoff_ms << earlier.min(10)).saturating_mul(1_000_000)
}
