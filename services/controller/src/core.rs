//! One control period over plain values. No I/O, no clock.

use polyknee_common::control::{ControlOutput, Controller, ControllerKind, RodReference};
use polyknee_common::kinematics::rod_mm_from_knee_deg;
use polyknee_common::msg::{
    ControllerStatus, EncoderSample, Header, MotorCommand, ReferenceSample, controller_flags,
    controller_state, encoder_status,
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
    /// Periods the reference was clamped to the soft limits.
    pub reference_clamps: u64,
    /// Times the encoder was found frozen.
    pub frozen_events: u64,
    soft_min_knee_deg: f64,
    soft_max_knee_deg: f64,
    frozen_travel_mm: f64,
    gain_mm_s_per_rpm: f64,
    period_s: f64,
    last_counts: Option<u32>,
    travel_since_change_mm: f64,
    last_cmd_rpm: f64,
    flags: u32,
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
            reference_clamps: 0,
            frozen_events: 0,
            soft_min_knee_deg: profile.safety.soft_min_knee_deg,
            soft_max_knee_deg: profile.safety.soft_max_knee_deg,
            frozen_travel_mm: profile.safety.frozen_travel_mm,
            gain_mm_s_per_rpm: profile.control_model().gain_extend_mm_s_per_rpm,
            period_s: profile.run.period_s(),
            last_counts: None,
            travel_since_change_mm: 0.0,
            last_cmd_rpm: 0.0,
            flags: 0,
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
        self.flags = 0;
        if enc.status != encoder_status::OK || !enc.rod_mm.is_finite() {
            return self.hold(tick, controller_state::HOLD_INVALID);
        }
        // a frozen encoder: the rod would have moved several counts' worth without a change
        if self.last_counts == Some(enc.counts) {
            self.travel_since_change_mm +=
                (self.last_cmd_rpm * self.gain_mm_s_per_rpm * self.period_s).abs();
        } else {
            self.last_counts = Some(enc.counts);
            self.travel_since_change_mm = 0.0;
        }
        if self.travel_since_change_mm > self.frozen_travel_mm {
            if self.tracking {
                self.frozen_events += 1;
                tracing::warn!(
                    "controller: encoder frozen at {} counts while the rod should have moved {:.1} mm: holding",
                    enc.counts,
                    self.travel_since_change_mm
                );
            }
            self.flags = controller_flags::ENCODER_FROZEN;
            let out = self.hold(tick, controller_state::HOLD_INVALID);
            return out;
        }
        let reference = &self.clamp(reference);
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
        self.last_cmd_rpm = out.speed_rpm;
        (
            MotorCommand::run(tick, out.speed_rpm),
            self.status(tick, controller_state::RUNNING, &out),
        )
    }

    /// The reference clamped 0.5° inside the soft limits of the range of motion (flagged,
    /// counted), so that tracking error and quantisation stay inside; the motor's guard at the
    /// limits themselves is the backstop.
    fn clamp(&mut self, r: &ReferenceSample) -> ReferenceSample {
        const MARGIN_DEG: f64 = 0.5;
        let k = r.knee_deg.clamp(
            self.soft_min_knee_deg + MARGIN_DEG,
            self.soft_max_knee_deg - MARGIN_DEG,
        );
        if k == r.knee_deg || !r.knee_deg.is_finite() {
            return *r;
        }
        self.reference_clamps += 1;
        self.flags |= controller_flags::REFERENCE_CLAMPED;
        ReferenceSample {
            knee_deg: k,
            knee_deg_s: 0.0,
            knee_deg_s2: 0.0,
            knee_deg_s3: 0.0,
            rod_mm: rod_mm_from_knee_deg(k),
            rod_mm_s: 0.0,
            rod_mm_s2: 0.0,
            rod_mm_s3: 0.0,
            ..*r
        }
    }

    /// Faults seen so far (frozen encoder events; reference clamps are counted separately).
    pub fn faults(&self) -> u64 {
        self.frozen_events
    }

    /// A hold command (zero speed) for `tick`, e.g. when the encoder is stale.
    pub fn hold(&mut self, tick: u64, state: u32) -> (MotorCommand, ControllerStatus) {
        self.tracking = false;
        self.last_cmd_rpm = 0.0;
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
            flags: self.flags,
            deadline_misses: self.deadline_misses,
        }
    }
}
