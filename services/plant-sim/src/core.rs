//! The plant for one control period. No I/O.

use polyknee_common::hydraulics::{EhaPlant, MotorModel};
use polyknee_common::kinematics::{FourBar, knee_deg_from_rod_mm, rod_mm_from_knee_deg};
use polyknee_common::msg::{Header, PlantState};
use polyknee_common::profile::Profile;
use polyknee_common::trajectory::Trajectory;

/// EHA + leg + linkage: what the simulated encoder sees.
#[derive(Debug, Clone)]
pub struct PlantSimCore {
    plant: EhaPlant,
    fourbar: FourBar,
    last_encoder_deg: f64,
    motor_rpm: f64,
    motor: MotorModel,
    substep_s: f64,
    drive_state: u32,
}

impl PlantSimCore {
    /// The plant of the profile, at rest at the reference's start angle (no initial error,
    /// as in the paper's experiment), kept inside the soft limits of the range of motion.
    pub fn new(profile: &Profile) -> Result<Self, String> {
        Self::resumed(profile, None)
    }

    /// Like [`PlantSimCore::new`], but at rest at `rod_mm` when given (a restarted plant-sim
    /// resumes the leg where its predecessor left it: the world does not jump back to the
    /// start). A non-finite `rod_mm` is ignored; the angle is kept inside the soft limits.
    pub fn resumed(profile: &Profile, rod_mm: Option<f64>) -> Result<Self, String> {
        let fourbar = FourBar::new(&profile.kinematics).map_err(|e| format!("kinematics: {e}"))?;
        let start_knee = match rod_mm.filter(|r| r.is_finite()) {
            Some(r) => knee_deg_from_rod_mm(r),
            None => Trajectory::new(&profile.planner)
                .map_err(|e| format!("planner: {e}"))?
                .start_knee_deg(),
        }
        .clamp(
            profile.safety.soft_min_knee_deg,
            profile.safety.soft_max_knee_deg,
        );
        let plant = EhaPlant::new(&profile.hydraulics, rod_mm_from_knee_deg(start_knee))
            .map_err(|e| format!("hydraulics: {e}"))?;
        let last_encoder_deg = fourbar.encoder_deg_from_knee_deg(start_knee).unwrap_or(0.0);
        Ok(Self {
            plant,
            fourbar,
            last_encoder_deg,
            motor_rpm: 0.0,
            motor: MotorModel::new(&profile.motor),
            substep_s: profile.hydraulics.step_us * 1e-6,
            drive_state: polyknee_common::msg::sim_drive::NONE,
        })
    }

    /// Integrates `dt_s` with the motor speed going linearly from `speed_start_rpm` to
    /// `speed_end_rpm`.
    pub fn advance(&mut self, dt_s: f64, speed_start_rpm: f64, speed_end_rpm: f64) {
        self.plant.advance(dt_s, speed_start_rpm, speed_end_rpm);
        self.motor_rpm = speed_end_rpm;
    }

    /// Integrates `dt_s` with plant-sim's own motor model following `command_rpm` (the
    /// simulated drive's velocity set point); returns the motor speed at the end, rpm.
    pub fn advance_with_motor(&mut self, dt_s: f64, command_rpm: f64) -> f64 {
        let start = self.motor.speed_rpm();
        self.motor.advance(command_rpm, dt_s, self.substep_s);
        let end = self.motor.speed_rpm();
        self.advance(dt_s, start, end);
        end
    }

    /// Records the simulated drive's state (a `sim_drive` code) for the published state.
    pub fn set_drive_state(&mut self, code: u32) {
        self.drive_state = code;
    }

    /// The true state, stamped with `tick`.
    pub fn state(&mut self, tick: u64) -> PlantState {
        let s = self.plant.snapshot();
        let knee_deg = knee_deg_from_rod_mm(s.rod_mm);
        if let Ok(e) = self.fourbar.encoder_deg_from_knee_deg(knee_deg) {
            self.last_encoder_deg = e;
        }
        PlantState {
            header: Header {
                tick,
                ..Header::default()
            },
            rod_mm: s.rod_mm,
            rod_mm_s: s.rod_mm_s,
            knee_deg,
            encoder_deg: self.last_encoder_deg,
            p1_bar: s.p1_bar,
            p2_bar: s.p2_bar,
            pump_flow_mm3_s: s.pump_flow_mm3_s,
            leakage_mm3_s: s.leakage_mm3_s,
            makeup_mm3_s: s.makeup_mm3_s,
            relief_mm3_s: s.relief_mm3_s,
            end_stop: i32::from(s.end_stop),
            drive_state: self.drive_state,
            motor_rpm: self.motor_rpm,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_at_rest_at_the_reference_start_and_holds_at_zero_speed() {
        let p = Profile::default();
        let mut core = PlantSimCore::new(&p).unwrap();
        let s0 = core.state(0);
        assert!((s0.knee_deg - 10.0).abs() < 1e-6, "{}", s0.knee_deg);
        assert!((s0.rod_mm - 139.05).abs() < 0.01, "{}", s0.rod_mm);
        for _ in 0..500 {
            core.advance(0.002, 0.0, 0.0);
        }
        let s1 = core.state(500);
        assert!(
            (s1.rod_mm - s0.rod_mm).abs() < 0.1,
            "hydraulic lock: {} → {}",
            s0.rod_mm,
            s1.rod_mm
        );
        assert_eq!(s1.header.tick, 500);
    }

    #[test]
    fn positive_motor_speed_extends_the_rod_and_flexion_falls() {
        let p = Profile::default();
        let mut core = PlantSimCore::new(&p).unwrap();
        let s0 = core.state(0);
        for _ in 0..250 {
            core.advance(0.002, 2000.0, 2000.0);
        }
        let s1 = core.state(250);
        assert!(
            s1.rod_mm < s0.rod_mm + 15.0 && s1.rod_mm > s0.rod_mm + 5.0,
            "{}",
            s1.rod_mm
        );
        assert!(s1.knee_deg < s0.knee_deg);
        assert!(s1.p1_bar > s1.p2_bar);
    }
}
