//! systemd notifications of `polyknee run` (`Type=notify` units): the thin shell around the
//! `sd-notify` crate. Nothing is sent without `NOTIFY_SOCKET` in the environment.
//!
//! - `READY=1` once, when START was sent: every service of the graph reported READY.
//! - `WATCHDOG=1` every quarter of `WATCHDOG_USEC` (so at least twice per watchdog interval),
//!   and only while [`SupervisorCore::healthy`]: a hung supervisor, a service down or stuck in
//!   its restarts, or an input past its deadline for a whole heartbeat interval stops the pings,
//!   and systemd kills and restarts the unit.
//! - `STOPPING=1` once, when the stop sequence begins (the end of the run, SIGTERM, a failure).
//! - `STATUS=…` when the health changes, so `systemctl status polyknee` says why.
//!
//! The decision is the core's; this only times the pings and sends.

use std::time::Duration;

use crate::supervise::{Phase, SupervisorCore};

/// Where notifications go (the real one is [`SdNotify`]; tests record them).
pub trait Sink {
    /// Sends one notification, `KEY=VALUE` lines.
    fn send(&mut self, msg: &str);
}

/// Notifications through `sd_notify::notify` (to `NOTIFY_SOCKET`; errors are logged once).
#[derive(Debug, Default)]
pub struct SdNotify {
    warned: bool,
}

impl Sink for SdNotify {
    fn send(&mut self, msg: &str) {
        let state = sd_notify::NotifyState::Custom(msg);
        if let Err(e) = sd_notify::notify(&[state]) {
            if !self.warned {
                tracing::warn!("systemd notification `{msg}` not sent: {e}");
            }
            self.warned = true;
        }
    }
}

/// What has been sent, and when the next ping is due.
#[derive(Debug)]
pub struct Notifier<S: Sink> {
    sink: Option<S>,
    /// Ping period (a quarter of the watchdog interval), ns; `None`: no watchdog.
    ping_every_ns: Option<u64>,
    last_ping_ns: Option<u64>,
    ready: bool,
    stopping: bool,
    status: String,
}

impl Notifier<SdNotify> {
    /// From the environment: nothing without `NOTIFY_SOCKET`; pings when `WATCHDOG_USEC` is
    /// set (and `WATCHDOG_PID`, if set, is this process).
    pub fn from_env() -> Self {
        let enabled = std::env::var_os("NOTIFY_SOCKET").is_some();
        let watchdog = sd_notify::watchdog_enabled();
        Self::new(enabled.then(SdNotify::default), watchdog)
    }
}

impl<S: Sink> Notifier<S> {
    /// Sends to `sink` (`None`: nothing at all); pings at a quarter of `watchdog` if given.
    pub fn new(sink: Option<S>, watchdog: Option<Duration>) -> Self {
        let ping_every_ns = watchdog
            .filter(|w| !w.is_zero())
            .map(|w| (w.as_nanos() / 4).clamp(1, u128::from(u64::MAX)) as u64);
        Self {
            sink,
            ping_every_ns,
            last_ping_ns: None,
            ready: false,
            stopping: false,
            status: String::new(),
        }
    }

    /// The ping period, ns (`None`: no watchdog).
    pub fn ping_every_ns(&self) -> Option<u64> {
        self.ping_every_ns
    }

    /// After a pass of `core` at `now_ns`: READY, a ping if due and healthy, STOPPING, STATUS.
    pub fn update(&mut self, core: &SupervisorCore, now_ns: u64) {
        if self.sink.is_none() {
            return;
        }
        let health = core.health_report(now_ns);
        if !self.ready && core.run_started_ns().is_some() {
            self.ready = true;
            self.send("READY=1");
        }
        let stopping = matches!(
            core.phase(),
            Phase::Stopping(_) | Phase::Done | Phase::Failed
        );
        if stopping {
            self.stopping();
            return;
        }
        let status = match &health {
            Ok(()) if core.armed() => "running: healthy, armed".to_string(),
            Ok(()) => "running: healthy, disarmed (motor holds)".to_string(),
            Err(why) => format!("unhealthy: {why}"),
        };
        if self.ready && status != self.status {
            self.send(&format!("STATUS={status}"));
            self.status = status;
        }
        let due = match (self.ping_every_ns, self.last_ping_ns) {
            (Some(_), None) => true,
            (Some(every), Some(last)) => now_ns.saturating_sub(last) >= every,
            (None, _) => false,
        };
        if due && health.is_ok() {
            self.last_ping_ns = Some(now_ns);
            self.send("WATCHDOG=1");
        }
    }

    /// `STOPPING=1`, once (also when the run ended in an error before the core stopped).
    pub fn stopping(&mut self) {
        if !self.stopping && self.sink.is_some() {
            self.stopping = true;
            self.send("STOPPING=1");
        }
    }

    /// Gives the sink back (tests).
    pub fn into_sink(self) -> Option<S> {
        self.sink
    }

    fn send(&mut self, msg: &str) {
        if let Some(s) = &mut self.sink {
            s.send(msg);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervise::{Config, Event};
    use polyknee_common::msg::{Health, ServiceId, service_state};
    use polyknee_common::profile::Profile;

    const MS: u64 = 1_000_000;

    #[derive(Default)]
    struct Record(Vec<(u64, String)>, u64);

    impl Sink for Record {
        fn send(&mut self, msg: &str) {
            self.0.push((self.1, msg.to_string()));
        }
    }

    fn beat(core: &mut SupervisorCore, now: u64, id: ServiceId, state: u32) {
        let h = Health {
            service: id as u32,
            state,
            pid: 7,
            ..Health::default()
        };
        core.handle_event(now, Event::Health(h));
    }

    /// One pass of the shell at `now`: the core's decisions, then the notifications.
    fn pass(core: &mut SupervisorCore, n: &mut Notifier<Record>, now: u64) {
        core.handle_timeout(now);
        while core.poll_action().is_some() {}
        if let Some(s) = &mut n.sink {
            s.1 = now;
        }
        n.update(core, now);
    }

    #[test]
    fn ready_then_pings_at_a_quarter_of_the_watchdog_while_healthy_then_stopping() {
        let mut core = SupervisorCore::new(Config::new(
            &Profile::default(),
            vec![ServiceId::Planner],
            "d",
        ));
        let mut n = Notifier::new(Some(Record::default()), Some(Duration::from_secs(1)));
        assert_eq!(n.ping_every_ns(), Some(250 * MS));
        let mut now = 1_000_000 * MS;
        core.start(now);
        core.handle_event(
            now,
            Event::Spawned {
                id: ServiceId::Planner,
                pid: 7,
            },
        );
        pass(&mut core, &mut n, now);
        beat(&mut core, now, ServiceId::Planner, service_state::READY);
        for _ in 0..1000 {
            now += MS;
            if now.is_multiple_of(100 * MS) {
                beat(&mut core, now, ServiceId::Planner, service_state::READY);
            }
            pass(&mut core, &mut n, now);
        }
        // silent for over the heartbeat timeout: no pings
        for _ in 0..2000 {
            now += MS;
            pass(&mut core, &mut n, now);
        }
        core.handle_event(now, Event::StopRequested);
        pass(&mut core, &mut n, now);
        n.stopping();
        let sent = n.into_sink().expect("sink").0;
        let msgs: Vec<&str> = sent.iter().map(|(_, m)| m.as_str()).collect();
        assert_eq!(msgs[0], "READY=1", "{msgs:?}");
        assert_eq!(msgs[1], "STATUS=running: healthy, armed");
        let pings: Vec<u64> = sent
            .iter()
            .filter(|(_, m)| m == "WATCHDOG=1")
            .map(|(t, _)| *t)
            .collect();
        // healthy for ~2 s (1 s of heartbeats, then 1 s until the timeout): 8 pings, 250 ms apart
        assert_eq!(pings.len(), 8, "{msgs:?}");
        assert!(pings.windows(2).all(|w| w[1] - w[0] == 250 * MS));
        assert!(msgs.contains(&"STATUS=unhealthy: planner: no heartbeat for 1001 ms"));
        assert_eq!(msgs.last(), Some(&"STOPPING=1"));
        assert_eq!(msgs.iter().filter(|m| **m == "STOPPING=1").count(), 1);
    }

    #[test]
    fn nothing_is_sent_without_a_socket() {
        let core = SupervisorCore::new(Config::new(&Profile::default(), vec![], "d"));
        let mut n: Notifier<Record> = Notifier::new(None, Some(Duration::from_secs(1)));
        n.update(&core, 0);
        n.stopping();
        assert!(n.into_sink().is_none());
    }
}
