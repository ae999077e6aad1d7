//! `[run]`: rate, duration, lockstep, domain, arming.

use super::*;

/// `[run]`: timing and domain.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// iceoryx2 domain (prefix); `POLYKNEE_DOMAIN` overrides it.
    pub domain: String,
    /// Control rate, Hz (500 as in the paper, 1000 selectable).
    pub rate_hz: u64,
    /// Run length, s; `"forever"` in the profile (here: `f64::INFINITY`) runs until SIGTERM,
    /// SIGINT or `polyknee stop`.
    #[serde(with = "duration_or_forever")]
    pub duration_s: f64,
    /// Deterministic lockstep instead of real time.
    pub lockstep: bool,
    /// Lockstep: how long a stage polls for its input (yielding the CPU between looks) before
    /// it blocks on the input's event, µs; 0: block at once. Polling hand-offs make no system
    /// call; a blocking one costs a notify and a wake-up. Real-time runs ignore it.
    pub lockstep_spin_us: u64,
    /// Seed of every pseudo-random source (encoder noise).
    pub seed: u64,
    /// Start of the error statistics window, s (the paper's transient is excluded).
    pub settle_s: f64,
    /// `auto`: the graph arms itself once every service runs (simulation); `manual`: the motor
    /// holds until `polyknee arm` (hardware).
    pub arming: Arming,
}

/// How the graph is armed.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Arming {
    /// Armed as soon as every service is running.
    #[default]
    Auto,
    /// Armed by `polyknee arm` once every service is running.
    Manual,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            domain: "polyknee".into(),
            rate_hz: 500,
            duration_s: 30.0,
            lockstep: false,
            lockstep_spin_us: 200,
            seed: 1,
            settle_s: 10.0,
            arming: Arming::Auto,
        }
    }
}

impl RunConfig {
    /// Control period, ns.
    pub fn period_ns(&self) -> u64 {
        1_000_000_000 / self.rate_hz.max(1)
    }
    /// Control period, s.
    pub fn period_s(&self) -> f64 {
        self.period_ns() as f64 * 1e-9
    }
    /// Lockstep: the poll before a hand-off blocks (`polyknee_runtime::ipc::handoff`).
    pub fn lockstep_spin(&self) -> std::time::Duration {
        std::time::Duration::from_micros(self.lockstep_spin_us)
    }
    /// Last tick of the run (`u64::MAX` for a run until stopped).
    pub fn end_tick(&self) -> u64 {
        if self.forever() {
            return u64::MAX;
        }
        (self.duration_s / self.period_s()).round() as u64
    }
    /// The run lasts until it is stopped (`duration_s = "forever"`).
    pub fn forever(&self) -> bool {
        self.duration_s == f64::INFINITY
    }
    /// The run length for people: `12.5 s`, or `until stopped`.
    pub fn duration_label(&self) -> String {
        if self.forever() {
            "until stopped".into()
        } else {
            format!("{} s", self.duration_s)
        }
    }
    pub(super) fn validate(&self, p: &str) -> Result<(), ConfigError> {
        check_range_u64(p, "rate_hz", self.rate_hz, 100, 2000, "Hz")?;
        if 1_000_000_000 % self.rate_hz != 0 {
            return Err(crate::validate::relation_error(
                p,
                "rate_hz",
                format!("{} Hz", self.rate_hz),
                "a rate that divides 1 s into whole nanoseconds (e.g. 500 or 1000 Hz)",
            ));
        }
        if !self.forever() {
            check_range(p, "duration_s", self.duration_s, 0.01, 86_400.0, "s").map_err(|e| {
                ConfigError {
                    allowed: format!("{} (or {FOREVER:?}: until stopped)", e.allowed),
                    ..e
                }
            })?;
        }
        check_range(p, "settle_s", self.settle_s, 0.0, 86_400.0, "s")?;
        check_range_u64(
            p,
            "lockstep_spin_us",
            self.lockstep_spin_us,
            0,
            100_000,
            "µs",
        )?;
        if !crate::topics::is_valid_domain(&self.domain) {
            return Err(crate::validate::relation_error(
                p,
                "domain",
                format!("{:?}", self.domain),
                "1–64 characters from [A-Za-z0-9_-]",
            ));
        }
        Ok(())
    }
}

/// The word `run.duration_s` takes for a run until stopped (SIGTERM, SIGINT, `polyknee stop`).
pub const FOREVER: &str = "forever";

/// Keys that take a number or a word (check_keys lets the string through to serde, which
/// names what is allowed).
pub(super) const NUMBER_OR_WORD_KEYS: [&str; 1] = ["run.duration_s"];

/// `run.duration_s`: seconds (a number), or [`FOREVER`] ↔ `f64::INFINITY`.
mod duration_or_forever {
    use serde::de::{self, Unexpected, Visitor};
    use serde::{Deserializer, Serializer};

    use super::FOREVER;

    const EXPECTED: &str =
        "a number of seconds (0.01..=86400), or \"forever\" to run until stopped";

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if *v == f64::INFINITY {
            s.serialize_str(FOREVER)
        } else {
            s.serialize_f64(*v)
        }
    }

    struct Seconds;

    impl Visitor<'_> for Seconds {
        type Value = f64;

        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str(EXPECTED)
        }

        fn visit_f64<E: de::Error>(self, v: f64) -> Result<f64, E> {
            // an infinite number is not a way to say "forever" (NaN goes on to the range check)
            if v.is_infinite() {
                return Err(E::invalid_value(Unexpected::Float(v), &EXPECTED));
            }
            Ok(v)
        }

        fn visit_i64<E: de::Error>(self, v: i64) -> Result<f64, E> {
            Ok(v as f64)
        }

        fn visit_u64<E: de::Error>(self, v: u64) -> Result<f64, E> {
            Ok(v as f64)
        }

        fn visit_str<E: de::Error>(self, v: &str) -> Result<f64, E> {
            if v == FOREVER {
                Ok(f64::INFINITY)
            } else {
                Err(E::invalid_value(Unexpected::Str(v), &EXPECTED))
            }
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        d.deserialize_any(Seconds)
    }
}
