//! The Maxon 200 W motor as its drive's velocity loop presents it (Table 3: 5000 rpm limit).
//!
//! The drive runs the motor in a speed loop; from the outside the speed follows the command as
//! a second-order system (natural frequency `response_hz`, damping ratio `damping`) with the
//! rate of change clamped to `max_accel_rpm_per_s` and the speed clamped to `±max_speed_rpm`:
//!
//! ```text
//! a' = ωn²·(u − n) − 2ζωn·a,   a ∈ [−a_max, a_max]     (a = dn/dt, rpm/s)
//! n' = a,                      n ∈ [−n_max, n_max]     (n: motor speed, rpm)
//! u  = clamp(command, ±n_max);  a non-finite command (NaN, ±∞) is u = 0 (hold)
//! ```
//! integrated with semi-implicit Euler (a first, then n with the new a), substeps at most
//! `min(substep_s, 1/(10·ωn))` so that a coarse caller cannot make it unstable. Because the
//! speed is advanced with the clamped `a`, the acceleration limit holds exactly between
//! substeps, and the speed clamp makes the limit a hard bound (at the limit `a` is zeroed).

use crate::validate::{ConfigError, check_range};

/// Substeps are never shorter than this, s (1 µs: a guard against an endless loop).
const MIN_SUBSTEP_S: f64 = 1.0e-6;

/// Motor and drive speed-loop model parameters (section `motor`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorConfig {
    /// Speed limit of the drive, rpm (Table 2/3: 5000 rpm).
    pub max_speed_rpm: f64,
    /// Acceleration limit of the drive's speed ramp, rpm/s (not in the paper; 60,000 rpm/s,
    /// i.e. 0 → 5000 rpm in 83 ms, a typical EPOS4 profile acceleration for a 200 W motor).
    pub max_accel_rpm_per_s: f64,
    /// Natural frequency of the closed speed loop, Hz (not in the paper; 20 Hz).
    pub response_hz: f64,
    /// Damping ratio of the closed speed loop (not in the paper; 0.8).
    pub damping: f64,
}

impl Default for MotorConfig {
    fn default() -> Self {
        Self {
            max_speed_rpm: 5000.0,
            max_accel_rpm_per_s: 60_000.0,
            response_hz: 20.0,
            damping: 0.8,
        }
    }
}

impl MotorConfig {
    /// Checks every field's range; `prefix` is the dotted section name (e.g. `"motor"`).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range(
            prefix,
            "max_speed_rpm",
            self.max_speed_rpm,
            1.0,
            20_000.0,
            "rpm",
        )?;
        check_range(
            prefix,
            "max_accel_rpm_per_s",
            self.max_accel_rpm_per_s,
            100.0,
            1.0e7,
            "rpm/s",
        )?;
        check_range(prefix, "response_hz", self.response_hz, 0.1, 1000.0, "Hz")?;
        check_range(prefix, "damping", self.damping, 0.05, 5.0, "")?;
        Ok(())
    }
}

/// Speed response of the motor and drive (see the module doc for the equations). No I/O.
#[derive(Debug, Clone, PartialEq)]
pub struct MotorModel {
    max_speed_rpm: f64,
    max_accel_rpm_s: f64,
    omega_n: f64,
    damping: f64,
    speed_rpm: f64,
    accel_rpm_s: f64,
}

impl MotorModel {
    /// A motor at rest. The configuration is used as given; call [`MotorConfig::validate`]
    /// first (non-finite or non-positive values are replaced by the defaults so this never
    /// produces NaN).
    pub fn new(cfg: &MotorConfig) -> Self {
        let d = MotorConfig::default();
        let pick = |v: f64, dv: f64| if v.is_finite() && v > 0.0 { v } else { dv };
        Self {
            max_speed_rpm: pick(cfg.max_speed_rpm, d.max_speed_rpm),
            max_accel_rpm_s: pick(cfg.max_accel_rpm_per_s, d.max_accel_rpm_per_s),
            omega_n: 2.0 * std::f64::consts::PI * pick(cfg.response_hz, d.response_hz),
            damping: pick(cfg.damping, d.damping),
            speed_rpm: 0.0,
            accel_rpm_s: 0.0,
        }
    }

    /// Advances by `dt_s` seconds with the command held, in substeps of at most `substep_s`
    /// (and never more than `1/(10·ωn)` nor less than 1 µs). `command_rpm` NaN or ±∞ is treated as 0 rpm (hold);
    /// finite commands are clamped to `±max_speed_rpm`. `dt_s` non-finite or ≤ 0 does nothing;
    /// `dt_s` above 10 s is clamped to 10 s (a guard against an endless loop).
    pub fn advance(&mut self, command_rpm: f64, dt_s: f64, substep_s: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let dt_s = dt_s.min(10.0);
        let u = if command_rpm.is_finite() {
            command_rpm.clamp(-self.max_speed_rpm, self.max_speed_rpm)
        } else {
            0.0
        };
        let h_cap = 0.1 / self.omega_n;
        let h_max = if substep_s.is_finite() && substep_s > 0.0 {
            substep_s.clamp(MIN_SUBSTEP_S, h_cap)
        } else {
            h_cap
        };
        let n = (dt_s / h_max).ceil().max(1.0) as u64;
        let h = dt_s / n as f64;
        let (wn, z) = (self.omega_n, self.damping);
        for _ in 0..n {
            let da = wn * wn * (u - self.speed_rpm) - 2.0 * z * wn * self.accel_rpm_s;
            self.accel_rpm_s =
                (self.accel_rpm_s + h * da).clamp(-self.max_accel_rpm_s, self.max_accel_rpm_s);
            let next = self.speed_rpm + h * self.accel_rpm_s;
            if next.abs() >= self.max_speed_rpm {
                self.speed_rpm = next.clamp(-self.max_speed_rpm, self.max_speed_rpm);
                if self.accel_rpm_s * self.speed_rpm > 0.0 {
                    self.accel_rpm_s = 0.0;
                }
            } else {
                self.speed_rpm = next;
            }
        }
    }

    /// Motor shaft speed, rpm (positive = pump delivers into line 1 = rod extends).
    pub fn speed_rpm(&self) -> f64 {
        self.speed_rpm
    }

    /// Rate of change of the motor speed, rpm/s.
    pub fn accel_rpm_s(&self) -> f64 {
        self.accel_rpm_s
    }

    /// Back to rest (0 rpm, 0 rpm/s).
    pub fn reset(&mut self) {
        self.speed_rpm = 0.0;
        self.accel_rpm_s = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1.0e-3;
    const SUB: f64 = 20.0e-6;

    #[test]
    fn default_config_is_valid_and_bad_values_are_named() {
        assert!(MotorConfig::default().validate("motor").is_ok());
        let cfg = MotorConfig {
            response_hz: f64::NAN,
            ..MotorConfig::default()
        };
        let e = cfg.validate("motor").unwrap_err();
        assert_eq!(e.key, "motor.response_hz");
    }

    #[test]
    fn reaches_and_never_exceeds_the_speed_limit_with_accel_limit_respected() {
        let cfg = MotorConfig::default();
        let mut m = MotorModel::new(&cfg);
        let mut prev = m.speed_rpm();
        let mut peak: f64 = 0.0;
        for k in 0..600 {
            // a command far above the limit, then a reversal to far below it
            let cmd = if k < 300 { 9000.0 } else { -9000.0 };
            m.advance(cmd, DT, SUB);
            let n = m.speed_rpm();
            assert!(
                n.abs() <= cfg.max_speed_rpm,
                "speed {n} rpm above the limit"
            );
            let rate = (n - prev).abs() / DT;
            assert!(
                rate <= cfg.max_accel_rpm_per_s * (1.0 + 1e-9),
                "rate {rate} rpm/s above the limit"
            );
            assert!(m.accel_rpm_s().abs() <= cfg.max_accel_rpm_per_s);
            peak = peak.max(n.abs());
            prev = n;
            if k == 299 {
                assert_eq!(n, 5000.0, "did not reach the 5000 rpm limit in 0.3 s");
            }
        }
        assert_eq!(m.speed_rpm(), -5000.0);
        assert_eq!(peak, 5000.0);
    }

    #[test]
    fn ramp_takes_at_least_max_speed_over_max_accel() {
        let cfg = MotorConfig::default();
        let mut m = MotorModel::new(&cfg);
        // 0 → 5000 rpm at 60,000 rpm/s needs at least 83.3 ms
        for _ in 0..80 {
            m.advance(5000.0, DT, SUB);
        }
        assert!(m.speed_rpm() < 5000.0 * 80.0 / 83.4);
    }

    #[test]
    fn small_step_follows_a_second_order_response() {
        // a 100 rpm step stays far from the acceleration limit: linear 2nd order, ζ = 0.8
        let cfg = MotorConfig::default();
        let mut m = MotorModel::new(&cfg);
        for _ in 0..500 {
            m.advance(100.0, DT, SUB);
        }
        assert!((m.speed_rpm() - 100.0).abs() < 1e-3);
        // overshoot of a 2nd-order step at ζ = 0.8 is exp(-πζ/√(1-ζ²)) = 1.52 %
        let mut m = MotorModel::new(&cfg);
        let mut peak: f64 = 0.0;
        for _ in 0..500 {
            m.advance(100.0, 1.0e-4, SUB);
            peak = peak.max(m.speed_rpm());
        }
        assert!((peak - 101.52).abs() < 0.1, "peak {peak} rpm");
    }

    #[test]
    fn nan_or_infinite_command_is_hold() {
        let cfg = MotorConfig::default();
        let mut m = MotorModel::new(&cfg);
        for _ in 0..200 {
            m.advance(3000.0, DT, SUB);
        }
        assert!((m.speed_rpm() - 3000.0).abs() < 1.0);
        for cmd in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut m2 = m.clone();
            for _ in 0..500 {
                m2.advance(cmd, DT, SUB);
            }
            assert!(m2.speed_rpm().abs() < 1e-3, "{cmd} gave {}", m2.speed_rpm());
        }
        // bad time arguments do nothing / stay finite
        let before = m.clone();
        m.advance(1000.0, f64::NAN, SUB);
        m.advance(1000.0, -1.0, SUB);
        assert_eq!(m, before);
        m.advance(1000.0, DT, f64::NAN);
        assert!(m.speed_rpm().is_finite());
        m.reset();
        assert_eq!((m.speed_rpm(), m.accel_rpm_s()), (0.0, 0.0));
    }
}
