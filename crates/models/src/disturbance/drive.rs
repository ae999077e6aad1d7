//! The drive and the bus (`[disturbance.drive]`), beyond the speed loop and limits of
//! `[motor]`: a transport delay of whole control periods, a dead band and a speed quantum.
//!
//! - Delay: the EPOS4 takes a CANopen RPDO on the SYNC after it arrives and the TPDO with its
//!   speed goes out on the next one (EPOS4 Firmware Specification, PDO transmission type 1,
//!   synchronous): one control period from command to motion, 0 in the ideal plant.
//! - Quantum: the target velocity object 0x60FF is an INT32 in the drive's velocity unit,
//!   1 rpm by default (EPOS4 Firmware Specification, "SI unit velocity").
//! - Dead band: below a small speed the motor and the pump's pistons do not turn (stiction of
//!   the pump's shoes and the motor's cogging); the datasheets give no figure: 0 by default,
//!   a measured value belongs here.
//!
//! [`DriveLine`] applies them to the motor speed the pump sees: the drive's speed loop is
//! time-invariant, so delaying its set point by N periods is delaying its output by N; the dead
//! band and the quantum act on the speed itself.

use std::collections::VecDeque;

use crate::validate::{ConfigError, check_range, check_range_u64};

/// Section `disturbance.drive`.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveImperfectionConfig {
    /// Whole control periods between the controller's command and the pump's motion (0).
    pub transport_delay_periods: u64,
    /// Speeds below this magnitude give no motion, rpm (0).
    pub dead_band_rpm: f64,
    /// Speeds are rounded to multiples of this, rpm (0: not quantised; the EPOS4's is 1).
    pub speed_quantum_rpm: f64,
    /// The fastest the motor turns under load at the supply voltage, rpm, below the drive's
    /// configured limit `motor.max_speed_rpm` (which the controller also reads): the paper's
    /// Maxon at 24 V may not reach its 5000 rpm. 0: it reaches `motor.max_speed_rpm`. A rig's
    /// truth for `polyknee identify` to find, which writes it as `motor.max_speed_rpm`.
    pub loaded_speed_limit_rpm: f64,
}

impl Default for DriveImperfectionConfig {
    fn default() -> Self {
        Self {
            transport_delay_periods: 0,
            dead_band_rpm: 0.0,
            speed_quantum_rpm: 0.0,
            loaded_speed_limit_rpm: 0.0,
        }
    }
}

impl DriveImperfectionConfig {
    /// Range checks; `prefix` is the dotted section name.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range_u64(
            prefix,
            "transport_delay_periods",
            self.transport_delay_periods,
            0,
            100,
            "periods",
        )?;
        check_range(
            prefix,
            "dead_band_rpm",
            self.dead_band_rpm,
            0.0,
            1000.0,
            "rpm",
        )?;
        check_range(
            prefix,
            "speed_quantum_rpm",
            self.speed_quantum_rpm,
            0.0,
            1000.0,
            "rpm",
        )?;
        check_range(
            prefix,
            "loaded_speed_limit_rpm",
            self.loaded_speed_limit_rpm,
            0.0,
            20_000.0,
            "rpm",
        )
    }

    /// The motor as it turns on this drive: `motor` with its speed limit lowered to
    /// `loaded_speed_limit_rpm` when that is set and lower.
    pub fn loaded_motor(
        &self,
        motor: &crate::hydraulics::MotorConfig,
    ) -> crate::hydraulics::MotorConfig {
        let mut m = motor.clone();
        if self.loaded_speed_limit_rpm > 0.0 {
            m.max_speed_rpm = m.max_speed_rpm.min(self.loaded_speed_limit_rpm);
        }
        m
    }

    /// Whether every part is off (the speed passes unchanged).
    pub fn is_ideal(&self) -> bool {
        self.transport_delay_periods == 0
            && self.dead_band_rpm == 0.0
            && self.speed_quantum_rpm == 0.0
    }

    /// The dead band and quantum applied to one speed, rpm.
    pub fn shape(&self, rpm: f64) -> f64 {
        let r = if rpm.abs() < self.dead_band_rpm {
            0.0
        } else {
            rpm
        };
        if self.speed_quantum_rpm > 0.0 {
            (r / self.speed_quantum_rpm).round() * self.speed_quantum_rpm
        } else {
            r
        }
    }
}

/// The delay line of the motor speed: one [`DriveLine::period`] per control period.
#[derive(Debug, Clone)]
pub struct DriveLine {
    cfg: DriveImperfectionConfig,
    queue: VecDeque<(f64, f64)>,
}

impl DriveLine {
    /// A line at rest (the delayed speeds start at 0 rpm).
    pub fn new(cfg: &DriveImperfectionConfig) -> Self {
        let n = cfg.transport_delay_periods as usize;
        Self {
            cfg: cfg.clone(),
            queue: std::iter::repeat_n((0.0, 0.0), n).collect(),
        }
    }

    /// The drive's speeds at the start and end of this period in, the pump's out, rpm.
    pub fn period(&mut self, start_rpm: f64, end_rpm: f64) -> (f64, f64) {
        if self.cfg.is_ideal() {
            return (start_rpm, end_rpm);
        }
        self.queue.push_back((start_rpm, end_rpm));
        let (s, e) = self.queue.pop_front().unwrap_or((start_rpm, end_rpm));
        (self.cfg.shape(s), self.cfg.shape(e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loaded_limit_lowers_the_motors_speed_limit_only_when_set_and_lower() {
        let m = crate::hydraulics::MotorConfig::default(); // 5000 rpm
        let mut cfg = DriveImperfectionConfig::default();
        assert_eq!(cfg.loaded_motor(&m), m);
        cfg.loaded_speed_limit_rpm = 4200.0;
        assert_eq!(cfg.loaded_motor(&m).max_speed_rpm, 4200.0);
        assert_eq!(cfg.loaded_motor(&m).response_hz, m.response_hz);
        cfg.loaded_speed_limit_rpm = 6000.0;
        assert_eq!(cfg.loaded_motor(&m).max_speed_rpm, 5000.0);
        cfg.loaded_speed_limit_rpm = -1.0;
        assert!(cfg.validate("disturbance.drive").is_err());
    }

    #[test]
    fn delay_of_two_periods_then_dead_band_and_quantum() {
        let cfg = DriveImperfectionConfig {
            transport_delay_periods: 2,
            dead_band_rpm: 10.0,
            speed_quantum_rpm: 1.0,
            ..DriveImperfectionConfig::default()
        };
        let mut d = DriveLine::new(&cfg);
        assert_eq!(d.period(0.0, 100.4), (0.0, 0.0));
        assert_eq!(d.period(100.4, 5.0), (0.0, 0.0));
        assert_eq!(d.period(5.0, -250.6), (0.0, 100.0));
        assert_eq!(
            d.period(-250.6, 0.0),
            (100.0, 0.0),
            "5 rpm is in the dead band"
        );
        assert_eq!(d.period(0.0, 0.0), (0.0, -251.0));
    }

    #[test]
    fn ideal_passes_unchanged() {
        let mut d = DriveLine::new(&DriveImperfectionConfig::default());
        assert_eq!(d.period(1.234, -5.678), (1.234, -5.678));
    }
}
