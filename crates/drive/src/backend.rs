//! The drive. The model-level motor is here; the EPOS4 over CANopen implements the same trait.

use polyknee_common::hydraulics::{MotorConfig, MotorModel};
use polyknee_common::msg::PlantState;
use polyknee_common::sensing::SensingConfig;

use crate::sensors::SimSensors;

/// What the drive reports after one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveReport {
    /// Speed at the start of the period, rpm.
    pub speed_start_rpm: f64,
    /// Speed at the end of the period, rpm.
    pub speed_rpm: f64,
    /// Drive fault code (0 = none): the EPOS4's 0x603F error code when it has one.
    pub fault_code: u32,
    /// The drive's own state as a `msg::drive_state` code (RUNNING = power stage enabled,
    /// DISABLED, FAULT), `None` when the backend has no separate drive (the model motor).
    pub drive_state: Option<u32>,
    /// Position actual 0x6064 at the SYNC of the period (its start), increments of the motor
    /// encoder (`sensing.motor_counts_per_turn` per turn; wraps as INT32); `None` when the
    /// backend has none (no TPDO2 seen yet, or not mapped).
    pub position_inc: Option<i32>,
    /// Torque actual 0x6077 at the same instant, mN·m; `None` as `position_inc`.
    pub torque_mnm: Option<f64>,
}

/// A motor drive that follows a speed command.
pub trait MotorBackend {
    /// Applies `speed_rpm` (enabled) or switches the power stage off for the period of `dt_s`
    /// seconds that starts at `now_ns` (virtual time in lockstep). Returns at once: the report,
    /// or `None` when the drive's answer is still to come (lockstep over CAN: the TPDO of the
    /// SYNC just sent), to be taken with [`MotorBackend::poll_answer`].
    fn apply(
        &mut self,
        now_ns: u64,
        speed_rpm: f64,
        enabled: bool,
        dt_s: f64,
    ) -> Option<DriveReport>;
    /// The report of the period [`MotorBackend::apply`] left awaiting, once its answer came (or
    /// the backend gave up waiting for it); takes what arrived, never blocks. Default: none is
    /// ever awaited.
    fn poll_answer(&mut self) -> Option<DriveReport> {
        None
    }
    /// Waits up to `timeout` for the drive's link to have something to read (I/O: only a
    /// runner calls it, while an answer is awaited). Default: returns at once.
    fn wait_link(&self, _timeout: std::time::Duration) {}
    /// Keeps the drive alive while no run is going (hold cycles, heartbeat); default: nothing.
    fn idle(&mut self, _now_ns: u64) {}
    /// Lockstep: each period waits for the drive's answer; default: nothing to change.
    fn set_lockstep(&mut self, _on: bool) {}
    /// The run started at `start_ns` (clock ns, tick 0); default: nothing (a CAN link with
    /// injected faults times its windows from it).
    fn start_run(&mut self, _start_ns: u64) {}
    /// Leaves the drive safe at the end (disable, stop); default: nothing.
    fn shutdown(&mut self) {}
    /// Simulation: the newest plant state (ground truth), for a model-level drive whose motor
    /// encoder sits on the simulated pump's shaft; call it before the period it applies to.
    /// Default: nothing (a real drive reads its own encoder).
    fn sense_plant(&mut self, _plant: &PlantState) {}
    /// Whether this backend reads the plant through [`MotorBackend::sense_plant`] (its shell
    /// then subscribes to the plant's state). Default: false.
    fn senses_plant(&self) -> bool {
        false
    }
}

/// The model-level motor: the drive's velocity loop, speed and acceleration limits
/// (see [`MotorModel`]), and its encoder and torque reading taken from the newest plant state
/// ([`MotorBackend::sense_plant`]; none before the first).
#[derive(Debug, Clone)]
pub struct SimMotor {
    model: MotorModel,
    substep_s: f64,
    sensors: SimSensors,
    plant: Option<PlantState>,
}

impl SimMotor {
    /// A simulated motor integrated with substeps of at most `substep_s`, its sensors those of
    /// `sensing` with the noise seed `seed` (`run.seed`).
    pub fn new(cfg: &MotorConfig, substep_s: f64, sensing: &SensingConfig, seed: u64) -> Self {
        Self {
            model: MotorModel::new(cfg),
            substep_s,
            sensors: SimSensors::new(sensing, seed),
            plant: None,
        }
    }

    /// The motor of `profile` (`[motor]` as loaded, `disturbance.drive.loaded_speed_limit_rpm`;
    /// `hydraulics.step_us`, `[sensing]`, `run.seed`).
    pub fn of_profile(p: &polyknee_common::profile::Profile) -> Self {
        Self::new(
            &p.disturbance.drive.loaded_motor(&p.motor),
            p.hydraulics.step_us * 1e-6,
            &p.sensing,
            p.run.seed,
        )
    }
}

impl MotorBackend for SimMotor {
    fn apply(
        &mut self,
        _now_ns: u64,
        speed_rpm: f64,
        enabled: bool,
        dt_s: f64,
    ) -> Option<DriveReport> {
        let start = self.model.speed_rpm();
        // disabled: no torque; the EHA's hydraulic lock stops the pump, modelled as a zero command
        let cmd = if enabled { speed_rpm } else { 0.0 };
        self.model.advance(cmd, dt_s, self.substep_s);
        let reading = self.plant.as_ref().map(|p| self.sensors.read(p));
        Some(DriveReport {
            speed_start_rpm: start,
            speed_rpm: self.model.speed_rpm(),
            fault_code: 0,
            drive_state: None,
            position_inc: reading.map(|r| r.position_inc),
            torque_mnm: reading.map(|r| self.sensors.torque_mnm(&r)),
        })
    }

    fn sense_plant(&mut self, plant: &PlantState) {
        self.plant = Some(*plant);
    }

    fn senses_plant(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::tests::plant;

    #[test]
    fn the_model_motor_reads_the_plant_quantised_and_wraps_at_i32_max() {
        let sensing = SensingConfig {
            sim_start_inc: i64::from(i32::MAX) - 1000,
            sim_torque_noise_mnm: 0.0,
            ..SensingConfig::default()
        };
        let mut m = SimMotor::new(&MotorConfig::default(), 1e-4, &sensing, 7);
        assert!(m.senses_plant());
        // before the first plant state: nothing sensed
        let r = m.apply(0, 100.0, true, 0.002).expect("report");
        assert_eq!((r.position_inc, r.torque_mnm), (None, None));
        // 0.3 turns: ⌊614.4⌋ = 614 increments; 28.5 mN·m = 300 ‰ of 95 mN·m
        m.sense_plant(&plant(1, 0.3, 28.5));
        let r = m.apply(0, 100.0, true, 0.002).expect("report");
        assert_eq!(r.position_inc, Some(i32::MAX - 1000 + 614));
        assert_eq!(r.torque_mnm, Some(28.5));
        // one more turn: past i32::MAX, as the drive's INT32 wraps
        m.sense_plant(&plant(2, 1.3, 28.52));
        let r2 = m.apply(0, 100.0, true, 0.002).expect("report");
        let p2 = r2.position_inc.expect("position");
        assert!(p2 < 0, "{p2}");
        assert_eq!(p2.wrapping_sub(i32::MAX - 1000 + 614), 2048);
        assert_eq!(r2.torque_mnm, Some(28.5), "quantised to 0.095 mN·m");
        // noise on: seeded, around the true torque
        let noisy = SensingConfig {
            sim_torque_noise_mnm: 1.0,
            ..sensing
        };
        let mut a = SimMotor::new(&MotorConfig::default(), 1e-4, &noisy, 7);
        let mut b = SimMotor::new(&MotorConfig::default(), 1e-4, &noisy, 7);
        let (mut ta, mut tb) = (Vec::new(), Vec::new());
        for k in 0..20 {
            for (m, t) in [(&mut a, &mut ta), (&mut b, &mut tb)] {
                m.sense_plant(&plant(k, 0.0, 28.5));
                t.push(m.apply(0, 0.0, true, 0.002).and_then(|r| r.torque_mnm));
            }
        }
        assert_eq!(ta, tb, "same seed, same readings");
        assert!(
            ta.iter().flatten().all(|t| (t - 28.5).abs() < 6.0),
            "{ta:?}"
        );
        assert!(ta.windows(2).any(|w| w[0] != w[1]), "{ta:?}");
    }
}
