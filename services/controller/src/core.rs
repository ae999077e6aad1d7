//! One control period over plain values. No I/O, no clock.

use polyknee_common::control::{ControlOutput, Controller, ControllerKind, RodReference};
use polyknee_common::msg::{
    ControllerStatus, EncoderSample, Header, MotorCommand, ReferenceSample, controller_state,
    encoder_status,
};
use polyknee_common::profile::Profile;
use polyknee_common::validate::ConfigError;

/// The controller service's core: the control law plus hold logic.
#[derive(Debug, Clone)]
pub struct ControllerCore {
    controller: Controller,
    kind: ControllerKind,
    tracking: bool,
    /// Encoder deadline misses seen by the shell (reported in the status).
    pub deadline_misses: u64,
}

fn kind_code(k: ControllerKind) -> u32 {
    match k {
        ControllerKind::Smc => 0,
        ControllerKind::Pid => 1,
        ControllerKind::OpenLoop => 2,
    }
}

impl ControllerCore {
    /// Builds the control law of the profile's `[controller]` on the nominal model of its
    /// `[hydraulics]` and `[motor]`.
    pub fn new(profile: &Profile) -> Result<Self, ConfigError> {
        let controller = Controller::new(
            &profile.controller,
            &profile.control_model(),
            profile.run.period_s(),
        )?;
        Ok(Self {
            kind: controller.kind(),
            controller,
            tracking: false,
            deadline_misses: 0,
        })
    }

    /// One period: measurement and reference of the same tick → command and status.
    /// An invalid measurement gives a hold; tracking restarts from the next valid one.
    pub fn step(
        &mut self,
        enc: &EncoderSample,
        reference: &ReferenceSample,
    ) -> (MotorCommand, ControllerStatus) {
        let tick = enc.header.tick;
        if enc.status != encoder_status::OK || !enc.rod_mm.is_finite() {
            return self.hold(tick, controller_state::HOLD_INVALID);
        }
        if !self.tracking {
            self.controller.reset(enc.rod_mm);
            self.tracking = true;
        }
        let r = RodReference {
            rod_mm: reference.rod_mm,
            rod_mm_s: reference.rod_mm_s,
            rod_mm_s2: reference.rod_mm_s2,
            rod_mm_s3: reference.rod_mm_s3,
        };
        let out = self.controller.step(enc.rod_mm, &r);
        if out.hold || !out.speed_rpm.is_finite() {
            return self.hold(tick, controller_state::HOLD_INVALID);
        }
        (
            MotorCommand::run(tick, out.speed_rpm),
            self.status(tick, controller_state::RUNNING, &out),
        )
    }

    /// A hold command (zero speed) for `tick`, e.g. when the encoder is stale.
    pub fn hold(&mut self, tick: u64, state: u32) -> (MotorCommand, ControllerStatus) {
        self.tracking = false;
        let out = ControlOutput {
            speed_rpm: 0.0,
            s: 0.0,
            error_mm: 0.0,
            u_hat: 0.0,
            k: 0.0,
            saturated: false,
            hold: true,
            rod_est_mm: 0.0,
            rod_est_mm_s: 0.0,
            rod_est_mm_s2: 0.0,
        };
        (MotorCommand::hold(tick), self.status(tick, state, &out))
    }

    fn status(&self, tick: u64, state: u32, o: &ControlOutput) -> ControllerStatus {
        ControllerStatus {
            header: Header {
                tick,
                ..Header::default()
            },
            kind: kind_code(self.kind),
            state,
            s: o.s,
            error_mm: o.error_mm,
            u_hat: o.u_hat,
            k: o.k,
            speed_cmd_rpm: o.speed_rpm,
            rod_est_mm: o.rod_est_mm,
            rod_est_mm_s: o.rod_est_mm_s,
            rod_est_mm_s2: o.rod_est_mm_s2,
            saturated: u32::from(o.saturated),
            reserved: 0,
            deadline_misses: self.deadline_misses,
        }
    }
}
