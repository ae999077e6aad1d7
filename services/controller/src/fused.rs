//! `controller.feedback = "fused"`: the rod length the law gets is the fused estimator's
//! (crate `polyknee-models`, `sensing::fusion`), and the frozen-encoder check counts the rod
//! travel the motor's encoder measured. No I/O.

use polyknee_common::msg::{EncoderSample, MotorState, motor_sensing};
use polyknee_common::profile::Profile;
use polyknee_common::sensing::fusion::{
    FreezeWatch, FusedEstimate, FusedEstimator, Lock, MotorSample,
};

/// What the fused feedback says about one period's reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fused {
    /// No motor position has come yet: the law runs on the encoder alone.
    EncoderOnly,
    /// The fused rod length, mm, and the estimate behind it.
    Rod(f64, FusedEstimate),
    /// The AMT203-V's counts stood still while the motor moved the rod this far, mm.
    Frozen(f64),
    /// The encoder and the motor disagree beyond the gate for too long: hold, start again.
    LostLock,
}

/// The fused feedback of the controller core.
#[derive(Debug, Clone)]
pub struct FusedFeedback {
    estimator: FusedEstimator,
    freeze: FreezeWatch,
    /// Motor-measured rod travel since the last reading, mm.
    travel_mm: f64,
    /// The last estimate (for the status).
    pub last: Option<FusedEstimate>,
    /// Times the estimator lost lock.
    pub lost_events: u64,
    /// The tick of the newest motor state with a position.
    last_motor_tick: Option<u64>,
    /// A motor position older than this many periods is stale: the drive's samples stopped
    /// (`safety.command_deadline_periods` + 1, the age the frozen check allows the speed too).
    stale_after_periods: u64,
}

impl FusedFeedback {
    /// The estimator of `profile` (`controller.fusion`, `[sensing]`, the pump and cylinder).
    pub fn new(profile: &Profile) -> Self {
        let f = &profile.controller.fusion;
        Self {
            estimator: FusedEstimator::new(
                f,
                &profile.control_model(),
                profile.sensing.motor_counts_per_turn,
                profile.run.period_s(),
            ),
            freeze: FreezeWatch::new(f.freeze_travel_mm),
            travel_mm: 0.0,
            last: None,
            lost_events: 0,
            last_motor_tick: None,
            stale_after_periods: profile.safety.command_deadline_periods + 1,
        }
    }

    /// A motor state: its position (when it carries one) enters the estimator. The position
    /// is a measurement whatever the drive's state: a disabled motor that stands reports no
    /// travel.
    pub fn on_motor_state(&mut self, ms: &MotorState) {
        if ms.sensing & motor_sensing::POSITION == 0 {
            return;
        }
        let s = MotorSample {
            tick: ms.header.tick,
            position_inc: ms.position_inc,
            speed_start_rpm: ms.speed_start_rpm,
            speed_rpm: ms.speed_rpm,
            torque_mnm: (ms.sensing & motor_sensing::TORQUE != 0).then_some(ms.torque_mnm),
        };
        if let Some(t) = self.estimator.motor(&s) {
            self.travel_mm += t;
            self.last_motor_tick = Some(ms.header.tick);
        }
    }

    /// Whether the newest motor position is too old for `tick` (or there is none).
    fn motor_stale(&self, tick: u64) -> bool {
        self.last_motor_tick
            .is_none_or(|t| tick.saturating_sub(t) > self.stale_after_periods)
    }

    /// The period's valid reading `enc`: the freeze check, then the estimate. While the
    /// drive's samples have stopped (a motor service restarting, a CAN link down) the law runs
    /// on the encoder alone, and the estimator starts again from the encoder once they come
    /// back: it never extrapolates a stale motor speed.
    pub fn measure(&mut self, enc: &EncoderSample) -> Fused {
        let travel = std::mem::take(&mut self.travel_mm);
        if self.freeze.step(enc.counts, travel) {
            return Fused::Frozen(self.freeze.travel_mm());
        }
        if self.motor_stale(enc.header.tick) {
            if self.last_motor_tick.is_some() {
                self.estimator.reset();
                self.last_motor_tick = None;
            }
            self.last = None;
            return Fused::EncoderOnly;
        }
        let Some(e) = self.estimator.correct(enc.header.tick, Some(enc.rod_mm)) else {
            return Fused::EncoderOnly;
        };
        self.last = Some(e);
        if e.lock == Lock::Lost {
            self.lost_events += 1;
            self.estimator.reset();
            return Fused::LostLock;
        }
        Fused::Rod(e.rod_mm, e)
    }

    /// A period without a valid reading: the estimator goes on with the motor alone.
    pub fn skip(&mut self, tick: u64) {
        if let Some(e) = self.estimator.correct(tick, None) {
            self.last = Some(e);
        }
    }
}

#[cfg(test)]
#[path = "fused_tests.rs"]
mod tests;
