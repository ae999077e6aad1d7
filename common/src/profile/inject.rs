//! `[inject]` and `--inject`: the faults a run injects.

use super::*;

/// `[inject]`: faults to inject, never active unless listed.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InjectConfig {
    /// Entries `service:kind@seconds`, e.g. `controller:nan@5`, `encoder:freeze@3`,
    /// `encoder:spike@4`, `motor:can-drop@3`, `motor:can-delay@6`.
    pub faults: Vec<String>,
    /// Length of a `motor:can-drop` / `motor:can-delay` window, ms (default 150, 1..=5000):
    /// every CAN frame the motor service sends or receives in it is lost (drop) or held back
    /// until its end and then delivered in order (delay).
    pub can_window_ms: u64,
}

/// The default `inject.can_window_ms`, ms: longer than the drive's RPDO timeout (3 control
/// periods) and its heartbeat consumer (100 ms), so both watchdogs act.
pub const CAN_WINDOW_MS_DEFAULT: u64 = 150;

impl Default for InjectConfig {
    fn default() -> Self {
        Self {
            faults: Vec::new(),
            can_window_ms: CAN_WINDOW_MS_DEFAULT,
        }
    }
}

/// One injected fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Injection {
    /// Kind (`nan`, `freeze`, `spike`).
    pub kind: InjectKind,
    /// From this simulated/run time on, s.
    pub at_s: f64,
}

/// Kinds of injected faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InjectKind {
    /// controller: NaN speed commands.
    Nan,
    /// encoder: the reading stops changing.
    Freeze,
    /// encoder: one reading jumps by a quarter turn.
    Spike,
    /// motor (CAN backend only): every CAN frame sent or received is lost for
    /// `inject.can_window_ms`.
    CanDrop,
    /// motor (CAN backend only): every CAN frame sent or received is held back for
    /// `inject.can_window_ms`, then delivered in order.
    CanDelay,
}

impl InjectKind {
    /// True for the kinds that act on the motor service's CAN link.
    pub fn is_can(self) -> bool {
        matches!(self, InjectKind::CanDrop | InjectKind::CanDelay)
    }
}

/// What an injection entry looks like, for error messages.
pub const INJECT_SYNTAX: &str = "SERVICE:KIND@SECONDS with controller:nan, encoder:freeze, encoder:spike, motor:can-drop or motor:can-delay (the last two on a CAN motor, services.motor = \"epos4\") and a time ≥ 0 s, e.g. encoder:freeze@3";

/// Why an injection entry (`--inject` or `inject.faults`) is malformed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InjectError {
    /// Not `SERVICE:KIND@SECONDS`.
    #[error(
        "`{0}` is not SERVICE:KIND@SECONDS; write e.g. --inject encoder:freeze@3 (faults: controller:nan, encoder:freeze, encoder:spike, motor:can-drop, motor:can-delay)"
    )]
    Syntax(String),
    /// The time is not a finite number of seconds ≥ 0.
    #[error(
        "`{entry}`: `{at}` is not a time in seconds ≥ 0; write e.g. --inject {service}:{kind}@5"
    )]
    Time {
        /// The entry as given.
        entry: String,
        /// Its part after `@`.
        at: String,
        /// Its service.
        service: String,
        /// Its kind.
        kind: String,
    },
    /// A service/kind pair no injector knows.
    #[error(
        "`{entry}`: no fault `{kind}` for service `{service}`; the faults are controller:nan, encoder:freeze and encoder:spike, and on a CAN motor (services.motor = \"epos4\") motor:can-drop and motor:can-delay"
    )]
    Unknown {
        /// The entry as given.
        entry: String,
        /// Its service.
        service: String,
        /// Its kind.
        kind: String,
    },
}

impl Injection {
    /// Parses `SERVICE:KIND@SECONDS` (an optional `s` after the time); returns the service name
    /// and the injection.
    pub fn parse(entry: &str) -> Result<(String, Injection), InjectError> {
        let syntax = || InjectError::Syntax(entry.to_string());
        let (svc, rest) = entry.split_once(':').ok_or_else(syntax)?;
        let (kind, at) = rest.split_once('@').ok_or_else(syntax)?;
        let at_s = at
            .trim_end_matches('s')
            .parse::<f64>()
            .ok()
            .filter(|t| t.is_finite() && *t >= 0.0)
            .ok_or_else(|| InjectError::Time {
                entry: entry.to_string(),
                at: at.to_string(),
                service: svc.to_string(),
                kind: kind.to_string(),
            })?;
        let kind = match (svc, kind) {
            ("controller", "nan") => InjectKind::Nan,
            ("encoder", "freeze") => InjectKind::Freeze,
            ("encoder", "spike") => InjectKind::Spike,
            ("motor", "can-drop") => InjectKind::CanDrop,
            ("motor", "can-delay") => InjectKind::CanDelay,
            _ => {
                return Err(InjectError::Unknown {
                    entry: entry.to_string(),
                    service: svc.to_string(),
                    kind: kind.to_string(),
                });
            }
        };
        Ok((svc.to_string(), Injection { kind, at_s }))
    }
}

/// Checks one `--inject` argument (a clap value parser): the argument back when it is
/// `SERVICE:KIND@SECONDS` with a known fault, else why not and how to write it.
pub fn parse_inject_arg(arg: &str) -> Result<String, InjectError> {
    Injection::parse(arg).map(|_| arg.to_string())
}

impl InjectConfig {
    /// The injections for `service` (`controller`, `encoder`).
    pub fn for_service(&self, service: &str) -> Vec<Injection> {
        self.faults
            .iter()
            .filter_map(|e| Injection::parse(e).ok())
            .filter(|(s, _)| s == service)
            .map(|(_, i)| i)
            .collect()
    }

    /// Every entry parses; a CAN fault needs a CAN motor (`services.motor = "epos4"`) in real
    /// time (the drive's watchdogs run on the wall clock); `can_window_ms` in 1..=5000 ms.
    pub(super) fn validate(&self, motor: MotorBackend, lockstep: bool) -> Result<(), ConfigError> {
        check_range_u64("inject", "can_window_ms", self.can_window_ms, 1, 5000, "ms")?;
        for e in &self.faults {
            let (_, i) = Injection::parse(e).map_err(|_| {
                crate::validate::relation_error("inject", "faults", format!("{e:?}"), INJECT_SYNTAX)
            })?;
            if i.kind.is_can() && motor != MotorBackend::Epos4 {
                return Err(crate::validate::relation_error(
                    "inject",
                    "faults",
                    format!("{e:?}"),
                    "no CAN fault on a motor without CAN (services.motor = \"sim\"): drop the entry, or run a CAN profile (services.motor = \"epos4\", e.g. profiles/sim-wire.toml)",
                ));
            }
            if i.kind.is_can() && lockstep {
                return Err(crate::validate::relation_error(
                    "inject",
                    "faults",
                    format!("{e:?}"),
                    "a CAN fault in real time only (run.lockstep = false): the drive's watchdogs run on the wall clock; drop --lockstep",
                ));
            }
        }
        Ok(())
    }
}
