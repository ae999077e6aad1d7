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
//!
//! Between the clamps the substep is linear, `(a, n − u) ← M·(a, n − u)`, so a period of
//! `N` substeps is `M^N` applied once. [`MotorModel::advance`] does that when bounds of the
//! whole period's substep states (from the largest entries of `M^k`, k = 1..=N, computed once
//! per period length and substep) show that no clamp can act; otherwise it runs the substeps
//! one by one. Both are the same recursion; they differ by rounding only.

use crate::validate::{ConfigError, check_range};

/// Substeps are never shorter than this, s (1 µs: a guard against an endless loop).
const MIN_SUBSTEP_S: f64 = 1.0e-6;

/// Motor and drive speed-loop model parameters (section `motor`).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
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

/// A clamp counts as possibly active when a bound comes within this fraction of its limit
/// (a margin far above the rounding of 500 substeps).
const CLAMP_MARGIN: f64 = 1.0e-9;

/// Speed response of the motor and drive (see the module doc for the equations). No I/O.
/// Equality compares the parameters and the state (not the cached period map).
#[derive(Debug, Clone)]
pub struct MotorModel {
    max_speed_rpm: f64,
    max_accel_rpm_s: f64,
    omega_n: f64,
    damping: f64,
    speed_rpm: f64,
    accel_rpm_s: f64,
    map: Option<PeriodMap>,
}

impl PartialEq for MotorModel {
    fn eq(&self, o: &Self) -> bool {
        (
            self.max_speed_rpm,
            self.max_accel_rpm_s,
            self.omega_n,
            self.damping,
            self.speed_rpm,
            self.accel_rpm_s,
        ) == (
            o.max_speed_rpm,
            o.max_accel_rpm_s,
            o.omega_n,
            o.damping,
            o.speed_rpm,
            o.accel_rpm_s,
        )
    }
}

/// `N` linear substeps of length `h` composed: on `(a, e)` with `e = n − u` (rpm/s, rpm)
/// one substep is `M = [[1 − 2ζωn·h, −ωn²·h], [h·(1 − 2ζωn·h), 1 − ωn²·h²]]`; `p = M^N`,
/// and the largest |entries| over `M^k`, k = 1..=N, bound the states in between.
#[derive(Debug, Clone, Copy)]
struct PeriodMap {
    /// The period and the substep limit the map was built for, s.
    dt_s: f64,
    h_max: f64,
    p: [[f64; 2]; 2],
    /// max_k |M^k_aa|, max_k |M^k_ae| (bounds of a_k by |a0| and |e0|).
    a_by_a: f64,
    a_by_e: f64,
    /// max_k |M^k_ea|, max_k |M^k_ee − 1| (bounds of n_k − n0 by |a0| and |e0|).
    n_by_a: f64,
    n_by_e: f64,
}

impl PeriodMap {
    fn new(dt_s: f64, h_max: f64, n: u64, h: f64, wn: f64, z: f64) -> Self {
        let m = [
            [1.0 - 2.0 * z * wn * h, -wn * wn * h],
            [h * (1.0 - 2.0 * z * wn * h), 1.0 - wn * wn * h * h],
        ];
        let mut p = [[1.0, 0.0], [0.0, 1.0]];
        let (mut a_by_a, mut a_by_e, mut n_by_a, mut n_by_e) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for _ in 0..n {
            p = [
                [
                    m[0][0] * p[0][0] + m[0][1] * p[1][0],
                    m[0][0] * p[0][1] + m[0][1] * p[1][1],
                ],
                [
                    m[1][0] * p[0][0] + m[1][1] * p[1][0],
                    m[1][0] * p[0][1] + m[1][1] * p[1][1],
                ],
            ];
            a_by_a = a_by_a.max(p[0][0].abs());
            a_by_e = a_by_e.max(p[0][1].abs());
            n_by_a = n_by_a.max(p[1][0].abs());
            n_by_e = n_by_e.max((p[1][1] - 1.0).abs());
        }
        Self {
            dt_s,
            h_max,
            p,
            a_by_a,
            a_by_e,
            n_by_a,
            n_by_e,
        }
    }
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
            map: None,
        }
    }

    /// Advances by `dt_s` seconds with the command held, in substeps of at most `substep_s`
    /// (and never more than `1/(10·ωn)` nor less than 1 µs). `command_rpm` NaN or ±∞ is treated as 0 rpm (hold);
    /// finite commands are clamped to `±max_speed_rpm`. `dt_s` non-finite or ≤ 0 does nothing;
    /// `dt_s` above 10 s is clamped to 10 s (a guard against an endless loop).
    pub fn advance(&mut self, command_rpm: f64, dt_s: f64, substep_s: f64) {
        self.advance_with(command_rpm, dt_s, substep_s, true);
    }

    /// [`MotorModel::advance`]; with `compose` false always substep by substep.
    fn advance_with(&mut self, command_rpm: f64, dt_s: f64, substep_s: f64, compose: bool) {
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
        if compose && self.composed_period(u, dt_s, h_max, n, h) {
            return;
        }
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

    /// The `n` substeps of `h` towards `u` at once ([`PeriodMap`], built for `dt_s` and
    /// `h_max` on first use) when its bounds show that no clamp can act in them; false (and
    /// nothing done) otherwise.
    fn composed_period(&mut self, u: f64, dt_s: f64, h_max: f64, n: u64, h: f64) -> bool {
        let map = match self.map {
            Some(m) if m.dt_s == dt_s && m.h_max == h_max => m,
            _ => {
                let m = PeriodMap::new(dt_s, h_max, n, h, self.omega_n, self.damping);
                self.map = Some(m);
                m
            }
        };
        let (a0, e0) = (self.accel_rpm_s, self.speed_rpm - u);
        let a_bound = map.a_by_a * a0.abs() + map.a_by_e * e0.abs();
        let n_bound = self.speed_rpm.abs() + map.n_by_a * a0.abs() + map.n_by_e * e0.abs();
        if a_bound < self.max_accel_rpm_s * (1.0 - CLAMP_MARGIN)
            && n_bound < self.max_speed_rpm * (1.0 - CLAMP_MARGIN)
        {
            self.accel_rpm_s = map.p[0][0] * a0 + map.p[0][1] * e0;
            self.speed_rpm = u + (map.p[1][0] * a0 + map.p[1][1] * e0);
            return true;
        }
        false
    }

    /// Motor shaft speed, rpm (positive = pump delivers into line 1 = rod extends).
    pub fn speed_rpm(&self) -> f64 {
        self.speed_rpm
    }

    /// Rate of change of the motor speed, rpm/s.
    pub fn accel_rpm_s(&self) -> f64 {
        self.accel_rpm_s
    }

    /// Whether [`MotorModel::advance`] would compose this period (tests only; finite
    /// arguments).
    #[cfg(test)]
    fn composes(&self, command_rpm: f64, dt_s: f64, substep_s: f64) -> bool {
        let mut m = self.clone();
        let u = command_rpm.clamp(-m.max_speed_rpm, m.max_speed_rpm);
        let h_max = substep_s.clamp(MIN_SUBSTEP_S, 0.1 / m.omega_n);
        let n = (dt_s / h_max).ceil().max(1.0) as u64;
        m.composed_period(u, dt_s, h_max, n, dt_s / n as f64)
    }

    /// Back to rest (0 rpm, 0 rpm/s).
    pub fn reset(&mut self) {
        self.speed_rpm = 0.0;
        self.accel_rpm_s = 0.0;
    }

    /// At `speed_rpm` (clamped to the limit; non-finite: 0) with no acceleration: where a
    /// simulation of a recorded run starts from the measured speed (`polyknee identify`).
    pub fn set_speed(&mut self, speed_rpm: f64) {
        let n = if speed_rpm.is_finite() {
            speed_rpm
        } else {
            0.0
        };
        self.speed_rpm = n.clamp(-self.max_speed_rpm, self.max_speed_rpm);
        self.accel_rpm_s = 0.0;
    }
}

/// Step of [`quick_stop_ms`]'s simulation, s.
const STOP_STEP_S: f64 = 1.0e-4;
/// How long [`quick_stop_ms`] watches after the set point reached 0, s (the loop settles in
/// a few `1/(ζ·ωn)`: 10 ms at the defaults).
const STOP_WATCH_S: f64 = 2.0;

/// From the start of a drive's quick stop to the motor standing, ms: the motor runs steadily
/// at `from_rpm`, the drive ramps its set point to 0 at `decel_rpm_per_s` (0x6085), and the
/// speed loop of `cfg` follows it (second order, acceleration limit); the motor stands from
/// the last moment its |speed| is at or above `stand_rpm`. More than the ramp alone
/// (`|from_rpm| / decel`) by the loop's lag behind a ramp, `2ζ/ωn` (12.7 ms at 20 Hz, ζ 0.8),
/// and its settling; a deceleration above the acceleration limit is the limit. Simulated
/// with [`MotorModel`] in 0.1 ms steps; non-finite or non-positive inputs give the ramp of
/// the speed limit at the acceleration limit.
pub fn quick_stop_ms(
    cfg: &MotorConfig,
    from_rpm: f64,
    decel_rpm_per_s: f64,
    stand_rpm: f64,
) -> f64 {
    let mut m = MotorModel::new(cfg);
    let from = if from_rpm.is_finite() {
        from_rpm.clamp(-m.max_speed_rpm, m.max_speed_rpm)
    } else {
        m.max_speed_rpm
    };
    let decel = if decel_rpm_per_s.is_finite() && decel_rpm_per_s > 0.0 {
        decel_rpm_per_s
    } else {
        m.max_accel_rpm_s
    };
    let stand = if stand_rpm.is_finite() && stand_rpm > 0.0 {
        stand_rpm
    } else {
        1.0
    };
    // steady at `from` (10 time constants of the loop, at least 1 s)
    let settle_s = (10.0 / (m.damping * m.omega_n)).max(1.0);
    m.advance(from, settle_s, STOP_STEP_S);
    let ramp_s = from.abs() / decel;
    let steps = ((ramp_s + STOP_WATCH_S) / STOP_STEP_S).ceil() as u64;
    let mut last_moving_s = 0.0;
    for k in 1..=steps {
        let t = k as f64 * STOP_STEP_S;
        let set_point = from.signum() * (from.abs() - decel * t).max(0.0);
        m.advance(set_point, STOP_STEP_S, STOP_STEP_S);
        if m.speed_rpm().abs() >= stand {
            last_moving_s = t;
        }
    }
    last_moving_s * 1e3
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1.0e-3;
    const SUB: f64 = 20.0e-6;

    #[test]
    fn a_quick_stop_takes_the_ramp_plus_the_speed_loop_lag() {
        let cfg = MotorConfig::default();
        let ramp_ms = 3000.0 / 60_000.0 * 1e3; // 50 ms
        let lag_ms = 2.0 * cfg.damping / (2.0 * std::f64::consts::PI * cfg.response_hz) * 1e3;
        let t = quick_stop_ms(&cfg, 3000.0, 60_000.0, 5.0);
        // the lag is a floor; then the error decays as exp(−ζωn·t) (10 ms) from the lag's
        // ≈ 760 rpm to 5 rpm, undershooting zero on the way (ζ < 1): at most 5 of those
        let decay_ms = 1e3 / (cfg.damping * 2.0 * std::f64::consts::PI * cfg.response_hz);
        assert!(
            t > ramp_ms + lag_ms && t < ramp_ms + lag_ms + 5.0 * decay_ms,
            "{t:.1} ms (ramp {ramp_ms} ms, lag {lag_ms:.1} ms, decay {decay_ms:.1} ms)"
        );
        assert_eq!(t, quick_stop_ms(&cfg, -3000.0, 60_000.0, 5.0), "symmetric");
        // a deceleration beyond the acceleration limit is the limit
        let fast = quick_stop_ms(&cfg, 3000.0, 1.0e6, 5.0);
        assert!(fast > ramp_ms, "{fast:.1} ms");
        assert_eq!(quick_stop_ms(&cfg, 0.0, 60_000.0, 5.0), 0.0);
        // nonsense inputs: the full speed at the acceleration limit, never NaN
        let worst = quick_stop_ms(&cfg, f64::NAN, f64::NAN, f64::NAN);
        assert!(
            worst.is_finite() && worst > 5000.0 / 60_000.0 * 1e3,
            "{worst}"
        );
    }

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

    /// The composed period against the substeps one by one, through free motion, both
    /// clamps and reversals, at the batch's period and substep and at coarser ones.
    #[test]
    fn composed_periods_match_the_substeps() {
        let cfg = MotorConfig::default();
        for (dt, sub) in [(2e-3, SUB), (DT, SUB), (2e-3, 100e-6), (0.5e-3, 7e-6)] {
            let (mut fast, mut slow) = (MotorModel::new(&cfg), MotorModel::new(&cfg));
            let mut composed = 0;
            for k in 0..3000u32 {
                // a slow sine with steps and far-off commands mixed in
                let t = f64::from(k) * dt;
                let cmd = match (k / 200) % 4 {
                    0 => 2500.0 * (6.0 * t).sin(),
                    1 => 40.0 * (k % 7) as f64 - 120.0,
                    2 => {
                        if k % 150 < 75 {
                            9000.0
                        } else {
                            -9000.0
                        }
                    }
                    _ => 4900.0 * (25.0 * t).sin(),
                };
                let before = (fast.speed_rpm(), fast.accel_rpm_s());
                if fast.composes(cmd, dt, sub) {
                    composed += 1;
                }
                fast.advance(cmd, dt, sub);
                slow.advance_with(cmd, dt, sub, false);
                let (n, a) = (fast.speed_rpm(), fast.accel_rpm_s());
                assert!(
                    (n - slow.speed_rpm()).abs() <= 1e-9 * 5000.0
                        && (a - slow.accel_rpm_s()).abs() <= 1e-9 * 60_000.0,
                    "dt {dt}, substep {sub}, period {k}, from {before:?}: composed ({n}, {a}), substeps ({}, {})",
                    slow.speed_rpm(),
                    slow.accel_rpm_s()
                );
                // keep the two on the same trajectory (the difference is rounding only)
                slow = fast.clone();
            }
            assert!(
                composed > 300 && composed < 2800,
                "{composed} composed periods"
            );
        }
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
