//! `[sensing]`: the drive's measurements as the graph reads them, and how the simulated drive
//! makes them.

use crate::validate::{ConfigError, check_range, check_range_u64};

/// Section `sensing`.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensingConfig {
    /// Motor encoder increments per motor turn, as the drive counts them (0x6064's scale;
    /// 2048 = a 512-CPT quadrature encoder, the Maxon MR/ENX class). The simulated drive
    /// quantises the motor shaft to it.
    pub motor_counts_per_turn: u64,
    /// The motor's rated torque (the drive's 0x6076), mN·m: 0x6077 is per mille of it
    /// (not in the paper; 95 mN·m, the order of a 200 W, 24 V Maxon EC motor's nominal torque).
    pub rated_torque_mnm: f64,
    /// Simulation: the pump's mechanical efficiency, the fraction of the motor's torque that
    /// becomes pressure (not in the paper; 0.85, a small axial-piston pump's order).
    pub sim_pump_efficiency: f64,
    /// Simulation: the motor's friction torque (bearings, the gear), mN·m, against the motion.
    pub sim_friction_torque_mnm: f64,
    /// Simulation: standard deviation of the torque reading's noise, mN·m (0: none).
    pub sim_torque_noise_mnm: f64,
    /// Simulation: the motor position the drive reports at the start, increments (a drive's
    /// position is wherever it was powered; set it near ±2³¹ to bring a wrap within a run).
    pub sim_start_inc: i64,
}

impl Default for SensingConfig {
    fn default() -> Self {
        Self {
            motor_counts_per_turn: 2048,
            rated_torque_mnm: 95.0,
            sim_pump_efficiency: 0.85,
            sim_friction_torque_mnm: 2.0,
            sim_torque_noise_mnm: 0.5,
            sim_start_inc: 0,
        }
    }
}

impl SensingConfig {
    /// Range checks; `prefix` is the dotted section name.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range_u64(
            prefix,
            "motor_counts_per_turn",
            self.motor_counts_per_turn,
            4,
            1 << 24,
            "increments per turn",
        )?;
        check_range(
            prefix,
            "rated_torque_mnm",
            self.rated_torque_mnm,
            1.0,
            100_000.0,
            "mN·m",
        )?;
        check_range(
            prefix,
            "sim_pump_efficiency",
            self.sim_pump_efficiency,
            0.1,
            1.0,
            "",
        )?;
        check_range(
            prefix,
            "sim_friction_torque_mnm",
            self.sim_friction_torque_mnm,
            0.0,
            10_000.0,
            "mN·m",
        )?;
        check_range(
            prefix,
            "sim_torque_noise_mnm",
            self.sim_torque_noise_mnm,
            0.0,
            10_000.0,
            "mN·m",
        )?;
        let wrap = i64::from(i32::MAX);
        if !(-wrap..=wrap).contains(&self.sim_start_inc) {
            return check_range(
                prefix,
                "sim_start_inc",
                self.sim_start_inc as f64,
                -wrap as f64,
                wrap as f64,
                "increments",
            );
        }
        Ok(())
    }

    /// Motor turns of one increment.
    pub fn turns_per_inc(&self) -> f64 {
        1.0 / self.motor_counts_per_turn as f64
    }

    /// The position actual (0x6064) the simulated drive reports after `turns` motor turns from
    /// its start: `sim_start_inc` + ⌊turns × `motor_counts_per_turn`⌋, wrapped to INT32 as the
    /// drive's counter wraps (a non-finite `turns` reads as 0 turns), increments.
    pub fn sim_position_inc(&self, turns: f64) -> i32 {
        let counts = (turns * self.motor_counts_per_turn as f64).floor();
        let counts = if counts.is_finite() { counts as i64 } else { 0 };
        // modulo 2³²: the drive's INT32 wraps, it does not saturate
        self.sim_start_inc.wrapping_add(counts) as i32
    }

    /// The torque per mille reading of `torque_mnm` (0x6077), saturated to INT16.
    pub fn permille_of_mnm(&self, torque_mnm: f64) -> i16 {
        let p = (torque_mnm / self.rated_torque_mnm * 1000.0).round();
        if p.is_finite() {
            p.clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
        } else {
            0
        }
    }

    /// The torque of a per mille reading (0x6077), mN·m.
    pub fn mnm_of_permille(&self, permille: i16) -> f64 {
        f64::from(permille) * self.rated_torque_mnm / 1000.0
    }

    /// The simulated motor torque for a pump pressure difference `dp_bar` (forward minus
    /// return chamber, positive when the motor pushes the rod out) at motor speed `rpm`, for a
    /// pump of `displacement_mm3_per_rev` behind a `gear_ratio`:1 gear, mN·m. Driving, the
    /// motor gives Δp·D/(2π·gear)/η; driven by the load (the pressure with the motion), η·Δp·D/…;
    /// friction opposes the motion.
    pub fn sim_torque_mnm(
        &self,
        dp_bar: f64,
        rpm: f64,
        displacement_mm3_per_rev: f64,
        gear_ratio: f64,
    ) -> f64 {
        // bar·mm³ = 1e5 Pa · 1e-9 m³ = 1e-4 N·m; per radian and per gear turn; in mN·m
        let ideal =
            dp_bar * displacement_mm3_per_rev * 1e-4 / (2.0 * std::f64::consts::PI) / gear_ratio
                * 1e3;
        let eta = self.sim_pump_efficiency;
        let hydraulic = if ideal * rpm >= 0.0 {
            ideal / eta
        } else {
            ideal * eta
        };
        let friction = if rpm.abs() > 1e-9 {
            self.sim_friction_torque_mnm.copysign(rpm)
        } else {
            0.0
        };
        hydraulic + friction
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torque_of_the_papers_pump_by_hand() {
        let s = SensingConfig {
            sim_friction_torque_mnm: 0.0,
            sim_pump_efficiency: 0.8,
            ..SensingConfig::default()
        };
        // 10 bar, 800 mm³/rev, 6:1: 1e6 Pa · 0.8e-6 m³ / 2π / 6 = 21.22 mN·m ideal; /0.8 driving
        let t = s.sim_torque_mnm(10.0, 1000.0, 800.0, 6.0);
        assert!((t - 21.2207 / 0.8).abs() < 1e-3, "{t}");
        // the load drives the motor: the drive sees less
        let t = s.sim_torque_mnm(10.0, -1000.0, 800.0, 6.0);
        assert!((t - 21.2207 * 0.8).abs() < 1e-3, "{t}");
        assert_eq!(s.permille_of_mnm(9.5), 100);
        assert_eq!(s.mnm_of_permille(100), 9.5);
        assert_eq!(s.permille_of_mnm(f64::NAN), 0);
        assert_eq!(s.permille_of_mnm(1e9), i16::MAX);
    }

    #[test]
    fn position_is_floored_to_increments_and_wraps_as_int32() {
        let s = SensingConfig {
            sim_start_inc: 10,
            ..SensingConfig::default()
        };
        assert_eq!(s.sim_position_inc(0.0), 10);
        assert_eq!(s.sim_position_inc(1.0), 10 + 2048);
        // ⌊0.4 × 2048⌋ = ⌊819.2⌋ = 819; ⌊−0.4 × 2048⌋ = −820
        assert_eq!(s.sim_position_inc(0.4), 829);
        assert_eq!(s.sim_position_inc(-0.4), 10 - 820);
        assert_eq!(s.sim_position_inc(f64::NAN), 10);
        let near = SensingConfig {
            sim_start_inc: i64::from(i32::MAX) - 100,
            ..SensingConfig::default()
        };
        // 1 turn past: 2048 − 100 − 1 increments past i32::MIN
        assert_eq!(near.sim_position_inc(1.0), i32::MIN + 2048 - 101);
        assert_eq!(
            near.sim_position_inc(1.0)
                .wrapping_sub(near.sim_position_inc(0.0)),
            2048
        );
    }

    #[test]
    fn out_of_range_keys_are_named() {
        let bad = SensingConfig {
            motor_counts_per_turn: 0,
            ..SensingConfig::default()
        };
        let e = bad.validate("sensing").unwrap_err().to_string();
        assert!(e.contains("`sensing.motor_counts_per_turn`"), "{e}");
        let bad = SensingConfig {
            rated_torque_mnm: f64::NAN,
            ..SensingConfig::default()
        };
        let e = bad.validate("sensing").unwrap_err().to_string();
        assert!(e.contains("`sensing.rated_torque_mnm`"), "{e}");
        let bad = SensingConfig {
            sim_start_inc: 1 << 40,
            ..SensingConfig::default()
        };
        let e = bad.validate("sensing").unwrap_err().to_string();
        assert!(e.contains("`sensing.sim_start_inc`"), "{e}");
        assert!(SensingConfig::default().validate("sensing").is_ok());
    }
}
