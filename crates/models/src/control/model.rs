//! The control-oriented model x‴ = f(x, ẋ, ẍ) + b·u in the form of eq. 23/26, built on the
//! dynamics a 500 Hz–1 kHz loop can see: the drive's velocity loop.
//!
//! Motor (drive velocity loop, 2nd order): ω̈ = ω_m²·(u − ω) − 2ζω_m·ω̇ (rpm, rpm/s, rpm/s²).
//! Rod: ẋ = G·ω with G the rod-speed gain (mm/s per rpm), G_ext when extending (cap side A1),
//! G_ret when retracting (annulus A2). Differentiating twice:
//!
//! x‴ = −ω_m²·ẋ − 2ζω_m·ẍ + G·ω_m²·u, so f̂ = −a1·ẋ − a2·ẍ, a1 = ω_m² (1/s²),
//! a2 = 2ζω_m (1/s), b = G·ω_m² (mm/s³ per rpm).
//!
//! The mass enters as in eq. 26, b ∝ 1/m: b(m) = b_nom·m_nom/m over `mass_min_kg..=mass_max_kg`,
//! so b_min/b_max and β = √(b_max/b_min) keep the paper's robustness structure (eq. 23–25). In
//! this model that range acts as a gain-uncertainty margin (±13 % for 1.4–1.8 kg) which covers
//! leakage, area and drive-gain errors.

use crate::validate::{ConfigError, check_range, relation_error};

/// Rod-speed gain of a pump driving one cylinder area, mm/s per motor rpm:
/// `displacement_mm3_per_rev / gear_ratio / 60 / area_mm2` (pump turns `1/gear_ratio` per motor
/// revolution). Paper: 800 mm³/rev, 6:1, A1 = 314.16 mm² → 0.007074 mm/s per rpm.
pub fn rod_gain_mm_s_per_rpm(displacement_mm3_per_rev: f64, gear_ratio: f64, area_mm2: f64) -> f64 {
    displacement_mm3_per_rev / gear_ratio / 60.0 / area_mm2
}

/// Direction of rod motion; positive motor speed (rpm) extends the rod (rod length grows).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Rod length grows; the pump fills the cap side (A1).
    Extend,
    /// Rod length shrinks; the pump fills the annulus side (A2).
    Retract,
}

impl Direction {
    /// Direction of a signed quantity (speed command, motor speed, rod speed); `0` and NaN
    /// count as [`Direction::Extend`].
    pub fn of(value: f64) -> Self {
        if value < 0.0 {
            Direction::Retract
        } else {
            Direction::Extend
        }
    }
}

/// The plant as the controller sees it; the caller fills it from the hydraulics and motor
/// configuration. `Default` is the paper's hardware (Table 2/3: 20/10 mm cylinder, 0.8 cc/rev
/// pump, 6:1 gear, 5000 rpm, 1.6 kg in 1.4–1.8 kg) with a 20 Hz, ζ = 0.8 drive velocity loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlModel {
    /// Rod speed per motor speed when extending (cap side A1), mm/s per rpm.
    pub gain_extend_mm_s_per_rpm: f64,
    /// Rod speed per motor speed when retracting (annulus A2), mm/s per rpm.
    pub gain_retract_mm_s_per_rpm: f64,
    /// Natural frequency of the drive's velocity loop, Hz.
    pub motor_response_hz: f64,
    /// Damping ratio of the drive's velocity loop (dimensionless).
    pub motor_damping: f64,
    /// Speed command limit, rpm (the command is saturated to ±this).
    pub max_speed_rpm: f64,
    /// Acceleration limit of the drive, rpm/s (used by the observer's motor model).
    pub max_accel_rpm_s: f64,
    /// Nominal moved mass m̂, kg (eq. 26).
    pub mass_nominal_kg: f64,
    /// Smallest mass of the uncertainty range, kg (gives b_max).
    pub mass_min_kg: f64,
    /// Largest mass of the uncertainty range, kg (gives b_min).
    pub mass_max_kg: f64,
}

impl Default for ControlModel {
    fn default() -> Self {
        let a1_mm2 = std::f64::consts::PI * 10.0 * 10.0; // bore 20 mm
        let a2_mm2 = std::f64::consts::PI * (10.0 * 10.0 - 5.0 * 5.0); // rod 10 mm
        Self {
            gain_extend_mm_s_per_rpm: rod_gain_mm_s_per_rpm(800.0, 6.0, a1_mm2),
            gain_retract_mm_s_per_rpm: rod_gain_mm_s_per_rpm(800.0, 6.0, a2_mm2),
            motor_response_hz: 20.0,
            motor_damping: 0.8,
            max_speed_rpm: 5000.0,
            max_accel_rpm_s: 60_000.0,
            mass_nominal_kg: 1.6,
            mass_min_kg: 1.4,
            mass_max_kg: 1.8,
        }
    }
}

impl ControlModel {
    /// The largest drift an observer's bias may take, mm/s: the rod speed at the motor's top
    /// speed in the faster direction.
    pub fn bias_limit_mm_s(&self) -> f64 {
        self.max_speed_rpm
            * self
                .gain_extend_mm_s_per_rpm
                .max(self.gain_retract_mm_s_per_rpm)
    }

    /// What the drive gets for `command_rpm`: saturated to the model's limit, a non-finite
    /// command counted as 0 (the guard holds on it), rpm.
    pub fn applied_rpm(&self, command_rpm: f64) -> f64 {
        let max = self.max_speed_rpm;
        if command_rpm.is_finite() {
            command_rpm.clamp(-max, max)
        } else {
            0.0
        }
    }

    /// Checks every field's range and `mass_min_kg <= mass_nominal_kg <= mass_max_kg`.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let g = "mm/s per rpm";
        check_range(
            prefix,
            "gain_extend_mm_s_per_rpm",
            self.gain_extend_mm_s_per_rpm,
            1e-6,
            1.0,
            g,
        )?;
        check_range(
            prefix,
            "gain_retract_mm_s_per_rpm",
            self.gain_retract_mm_s_per_rpm,
            1e-6,
            1.0,
            g,
        )?;
        check_range(
            prefix,
            "motor_response_hz",
            self.motor_response_hz,
            0.1,
            1000.0,
            "Hz",
        )?;
        check_range(prefix, "motor_damping", self.motor_damping, 0.05, 5.0, "")?;
        check_range(
            prefix,
            "max_speed_rpm",
            self.max_speed_rpm,
            1.0,
            100_000.0,
            "rpm",
        )?;
        check_range(
            prefix,
            "max_accel_rpm_s",
            self.max_accel_rpm_s,
            1.0,
            1e8,
            "rpm/s",
        )?;
        check_range(
            prefix,
            "mass_nominal_kg",
            self.mass_nominal_kg,
            0.01,
            1000.0,
            "kg",
        )?;
        check_range(prefix, "mass_min_kg", self.mass_min_kg, 0.01, 1000.0, "kg")?;
        check_range(prefix, "mass_max_kg", self.mass_max_kg, 0.01, 1000.0, "kg")?;
        if !(self.mass_min_kg <= self.mass_nominal_kg && self.mass_nominal_kg <= self.mass_max_kg) {
            return Err(relation_error(
                prefix,
                "mass_nominal_kg",
                format!(
                    "{} kg with range {}..={} kg",
                    self.mass_nominal_kg, self.mass_min_kg, self.mass_max_kg
                ),
                "mass_min_kg <= mass_nominal_kg <= mass_max_kg",
            ));
        }
        Ok(())
    }

    /// Drive natural frequency ω_m, rad/s.
    pub fn omega_rad_s(&self) -> f64 {
        2.0 * std::f64::consts::PI * self.motor_response_hz
    }

    /// a1 = ω_m², 1/s² (coefficient of ẋ in f̂ = −a1·ẋ − a2·ẍ).
    pub fn a1_per_s2(&self) -> f64 {
        self.omega_rad_s().powi(2)
    }

    /// a2 = 2ζω_m, 1/s (coefficient of ẍ in f̂).
    pub fn a2_per_s(&self) -> f64 {
        2.0 * self.motor_damping * self.omega_rad_s()
    }

    /// Rod-speed gain G for a direction, mm/s per rpm.
    pub fn gain_mm_s_per_rpm(&self, dir: Direction) -> f64 {
        match dir {
            Direction::Extend => self.gain_extend_mm_s_per_rpm,
            Direction::Retract => self.gain_retract_mm_s_per_rpm,
        }
    }

    /// Rod-speed gain for the direction of a signed motor speed (rpm), mm/s per rpm.
    pub fn gain_for_speed(&self, speed_rpm: f64) -> f64 {
        self.gain_mm_s_per_rpm(Direction::of(speed_rpm))
    }

    /// b at the nominal mass, b = G·ω_m², mm/s³ per rpm.
    pub fn b_nominal(&self, dir: Direction) -> f64 {
        self.gain_mm_s_per_rpm(dir) * self.a1_per_s2()
    }

    /// (b_min, b_max), mm/s³ per rpm: b ∝ 1/m over the mass range (eq. 26), widened by the
    /// fraction `gain_uncertainty` (0 = mass range only).
    pub fn b_range(&self, dir: Direction, gain_uncertainty: f64) -> (f64, f64) {
        let b = self.b_nominal(dir) * self.mass_nominal_kg;
        (
            b / self.mass_max_kg * (1.0 - gain_uncertainty),
            b / self.mass_min_kg * (1.0 + gain_uncertainty),
        )
    }

    /// b̂ = √(b_min·b_max), mm/s³ per rpm (eq. 23).
    pub fn b_hat(&self, dir: Direction, gain_uncertainty: f64) -> f64 {
        let (lo, hi) = self.b_range(dir, gain_uncertainty);
        (lo * hi).sqrt()
    }

    /// β = √(b_max/b_min) ≥ 1 (docs/MODELS.md, where it departs from the printed text: the paper prints the inverse); the same for both
    /// directions.
    pub fn beta(&self, gain_uncertainty: f64) -> f64 {
        let (lo, hi) = self.b_range(Direction::Extend, gain_uncertainty);
        (hi / lo).sqrt()
    }
}

/// Substeps of an observer's prediction over `period_s` of at most `max_substep_us` each
/// (1..=10 000).
pub fn substeps(period_s: f64, max_substep_us: f64) -> u32 {
    (period_s / (max_substep_us * 1e-6))
        .ceil()
        .clamp(1.0, 10_000.0) as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_gains_match_the_pump_and_cylinder() {
        let m = ControlModel::default();
        // 800 mm³/rev / 6 / 60 s / 314.16 mm² = 0.0070736 mm/s per rpm
        assert!((m.gain_extend_mm_s_per_rpm - 0.0070736).abs() < 1e-6);
        assert!((m.gain_retract_mm_s_per_rpm - 0.0094314).abs() < 1e-6);
        // 5000 rpm extends at ≈ 35.4 mm/s
        assert!((m.gain_extend_mm_s_per_rpm * 5000.0 - 35.37).abs() < 0.01);
        assert!(m.validate("controller.model").is_ok());
    }

    #[test]
    fn coefficients_are_those_of_a_20_hz_drive() {
        let m = ControlModel::default();
        let w = 2.0 * std::f64::consts::PI * 20.0;
        assert!((m.a1_per_s2() - w * w).abs() < 1e-9);
        assert!((m.a2_per_s() - 1.6 * w).abs() < 1e-9);
        assert!((m.b_nominal(Direction::Extend) - 0.0070736 * w * w).abs() < 0.02);
    }

    #[test]
    fn beta_is_at_least_one_and_b_hat_is_geometric_mean() {
        let m = ControlModel::default();
        let beta = m.beta(0.0);
        assert!((beta - (1.8f64 / 1.4).sqrt()).abs() < 1e-12);
        assert!(beta >= 1.0);
        assert!(m.beta(0.1) > beta);
        let (lo, hi) = m.b_range(Direction::Retract, 0.0);
        let bh = m.b_hat(Direction::Retract, 0.0);
        assert!(lo < bh && bh < hi);
        assert!((bh / lo - beta).abs() < 1e-12 && (hi / bh - beta).abs() < 1e-12);
        // m̂ = √(1.4·1.8) = 1.587 kg as in Table 2
        let m_hat = m.mass_nominal_kg * m.b_nominal(Direction::Retract) / bh;
        assert!((m_hat - 1.587).abs() < 1e-3);
    }

    #[test]
    fn validate_rejects_bad_values() {
        let m = ControlModel {
            motor_response_hz: f64::NAN,
            ..ControlModel::default()
        };
        let e = m.validate("controller.model").unwrap_err();
        assert_eq!(e.key, "controller.model.motor_response_hz");
        let m = ControlModel {
            mass_nominal_kg: 2.0,
            ..ControlModel::default()
        };
        assert_eq!(m.validate("m").unwrap_err().key, "m.mass_nominal_kg");
    }
}
