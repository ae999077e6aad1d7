//! One control period over plain values. No I/O, no clock.

use polyknee_common::control::{
    ControlOutput, Controller, ControllerKind, Feedback, MeasuredRate, REJOIN_MIN_MM, Rejoin,
};
use polyknee_common::kinematics::rod_mm_from_knee_deg;
use polyknee_common::msg::{
    ControllerStatus, EncoderSample, Header, MotorCommand, MotorState, ReferenceSample,
    controller_flags, controller_state, drive_state, encoder_status,
};
use polyknee_common::profile::Profile;
use polyknee_common::validate::ConfigError;

use crate::fused::{Fused, FusedFeedback};
use crate::pairing::Pairing;

/// The controller service's core: the control law plus hold logic.
#[derive(Debug, Clone)]
pub struct ControllerCore {
    controller: Controller,
    kind: ControllerKind,
    tracking: bool,
    /// The inputs: pairing by tick, deadlines, stale holds (its misses go into the status).
    pub inputs: Pairing,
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
    /// Tick of the last measurement used (for missed periods).
    last_tick: Option<u64>,
    /// Periods the drive goes on with a command before it holds (the command's deadline).
    hold_after_periods: u64,
    /// A hold was sent since the last command (the drive ramps to 0 from there).
    hold_sent: bool,
    /// The motor's actual speed, rpm, with the tick of the command it applied.
    motor_rpm: Option<(u64, f64)>,
    /// Blend back onto the reference after a restart of tracking off it, s (0: none).
    rejoin_s: f64,
    rejoin: Option<Rejoin>,
    /// Restarts of tracking that blended back onto the reference.
    pub rejoins: u64,
    /// Periods ridden through without a reset (missed samples of short gaps).
    pub ridden_through_periods: u64,
    flags: u32,
    /// `controller.feedback = "fused"`: the estimator and its freeze check.
    pub fused: Option<FusedFeedback>,
    /// `controller.fusion.rate_to_law`: the law takes the fused rod speed.
    rate_to_law: bool,
}

/// The longest gap in the measurements, s, that control rides through: the observer is carried
/// over the missed periods with the commands the drive had (the last one, or 0 after a stale
/// hold) instead of restarting from rest. A scheduling hiccup of a few periods on a loaded
/// machine then costs no tracking; a longer outage (a restarted encoder, ≥ 70 ms) restarts
/// tracking from the measurement as before.
pub const RIDE_THROUGH_S: f64 = 0.02;

fn kind_code(k: ControllerKind) -> u32 {
    match k {
        ControllerKind::Smc => 0,
        ControllerKind::Pid => 1,
        ControllerKind::OpenLoop => 2,
        ControllerKind::EsoSmc => 3,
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
            inputs: Pairing::new(std::time::Duration::from_nanos(profile.run.period_ns())),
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
            last_tick: None,
            hold_after_periods: profile.safety.command_deadline_periods,
            hold_sent: false,
            motor_rpm: None,
            rejoin_s: profile.controller.rejoin_s,
            rejoin: None,
            rejoins: 0,
            ridden_through_periods: 0,
            flags: 0,
            fused: (profile.controller.feedback == Feedback::Fused)
                .then(|| FusedFeedback::new(profile)),
            rate_to_law: profile.controller.fusion.rate_to_law,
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
        // a missing or rejected reading: hold this period; a valid one within RIDE_THROUGH_S
        // resumes tracking where it was
        let transient = encoder_status::NO_READING | encoder_status::IMPLAUSIBLE;
        if enc.status != encoder_status::OK && enc.status & !transient == 0 {
            if let Some(f) = &mut self.fused {
                f.skip(tick);
            }
            return self.stale_hold(tick, controller_state::HOLD_INVALID);
        }
        if enc.status != encoder_status::OK || !enc.rod_mm.is_finite() {
            if let Some(f) = &mut self.fused {
                f.skip(tick);
            }
            return self.hold(tick, controller_state::HOLD_INVALID);
        }
        if self.frozen(enc) {
            self.flags = controller_flags::ENCODER_FROZEN;
            return self.hold(tick, controller_state::HOLD_INVALID);
        }
        let mut rate = None;
        let measured_rod_mm = match self.fused.as_mut().map(|f| f.measure(enc)) {
            None | Some(Fused::EncoderOnly) => enc.rod_mm,
            Some(Fused::Rod(rod_mm, e)) => {
                rate = self.rate_to_law.then_some(MeasuredRate {
                    rod_mm_s: e.rod_mm_s,
                    driven_mm_s: e.driven_mm_s,
                });
                rod_mm
            }
            Some(Fused::Frozen(travel_mm)) => {
                self.flags = controller_flags::ENCODER_FROZEN;
                if self.tracking {
                    self.frozen_events += 1;
                    tracing::warn!(
                        "controller: encoder frozen at {} counts while the motor's encoder measured {travel_mm:.2} mm of rod travel: holding",
                        enc.counts
                    );
                }
                return self.hold(tick, controller_state::HOLD_INVALID);
            }
            Some(Fused::LostLock) => {
                self.flags = controller_flags::FUSION_LOST;
                tracing::warn!(
                    "controller: the AMT203-V and the motor's encoder disagree beyond the gate (controller.fusion.gate_sigma, gate_min_mm): holding, the estimator starts again from the encoder"
                );
                return self.hold(tick, controller_state::HOLD_INVALID);
            }
        };
        let reference = &self.clamp(reference);
        let missed = self
            .last_tick
            .map_or(0, |t| tick.saturating_sub(t).saturating_sub(1));
        if self.tracking && missed as f64 * self.period_s > RIDE_THROUGH_S {
            self.tracking = false;
        }
        let t_s = tick as f64 * self.period_s;
        if self.tracking {
            self.ride_through(missed);
        } else {
            self.restart_tracking(measured_rod_mm, reference.rod_mm, t_s);
        }
        self.last_tick = Some(tick);
        let mut r = reference.reference();
        if let Some(j) = self.rejoin {
            match j.blend(t_s, &r) {
                Some(blended) => r = blended,
                None => self.rejoin = None,
            }
        }
        let out = self.controller.step_measured(measured_rod_mm, rate, &r);
        if out.hold || !out.speed_rpm.is_finite() {
            return self.hold(tick, controller_state::HOLD_INVALID);
        }
        self.last_cmd_rpm = out.speed_rpm;
        self.hold_sent = false;
        (
            MotorCommand::run(tick, out.speed_rpm),
            self.status(tick, controller_state::RUNNING, &out),
        )
    }

    /// A frozen encoder: the motor turned the rod several counts' worth without a change of
    /// `enc.counts` (its actual speed: a stopped or dead drive does not make the encoder
    /// suspect). Counted and logged once tracking sees it.
    fn frozen(&mut self, enc: &EncoderSample) -> bool {
        if self.last_counts == Some(enc.counts) {
            let rpm = self.motor_rpm_at(enc.header.tick).unwrap_or(0.0);
            self.travel_since_change_mm += (rpm * self.gain_mm_s_per_rpm * self.period_s).abs();
        } else {
            self.last_counts = Some(enc.counts);
            self.travel_since_change_mm = 0.0;
        }
        if self.travel_since_change_mm <= self.frozen_travel_mm {
            return false;
        }
        if self.tracking {
            self.frozen_events += 1;
            tracing::warn!(
                "controller: encoder frozen at {} counts while the rod should have moved {:.1} mm: holding",
                enc.counts,
                self.travel_since_change_mm
            );
        }
        true
    }

    /// Tracking restarts from the measured rod length `rod_mm` at `t_s`; standing off the
    /// trajectory (`ref_rod_mm`; it went on during a hold), it comes back smoothly.
    fn restart_tracking(&mut self, rod_mm: f64, ref_rod_mm: f64, t_s: f64) {
        self.controller.reset(rod_mm);
        self.tracking = true;
        self.rejoin = (self.rejoin_s > 0.0 && (ref_rod_mm - rod_mm).abs() > REJOIN_MIN_MM)
            .then(|| Rejoin::new(rod_mm, t_s, self.rejoin_s));
        if self.rejoin.is_some() {
            self.rejoins += 1;
        }
    }

    /// Carries the observer over `missed` periods with what the drive had: the last command
    /// until it was stale, then a hold.
    fn ride_through(&mut self, missed: u64) {
        for i in 0..missed {
            let sent = if !self.hold_sent && i < self.hold_after_periods {
                self.last_cmd_rpm
            } else {
                0.0
            };
            self.controller.advance(sent);
        }
        self.ridden_through_periods += missed;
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

    /// The motor service's latest state (its actual speed drives the frozen-encoder check).
    ///
    /// Only a drive that follows the commands (RUNNING or HOLDING) counts: a faulted or
    /// disabled one does not turn the pump on the controller's behalf, and its reported speed
    /// may be the last feedback before the CAN link failed (the EPOS4 host keeps the last
    /// TPDO's velocity), which would otherwise count as rod travel while the leg stands and
    /// latch a frozen-encoder hold that outlives the link fault.
    pub fn on_motor_state(&mut self, ms: &MotorState) {
        if let Some(f) = &mut self.fused {
            f.on_motor_state(ms);
        }
        let follows = matches!(ms.drive_state, drive_state::RUNNING | drive_state::HOLDING);
        if !follows {
            self.motor_rpm = None;
        } else if ms.speed_rpm.is_finite() {
            self.motor_rpm = Some((ms.header.tick, ms.speed_rpm));
        }
    }

    /// The motor's actual speed for the period before `tick`, rpm, if its state is not older
    /// than the command's deadline (`None`: unknown, e.g. the motor service is down).
    fn motor_rpm_at(&self, tick: u64) -> Option<f64> {
        self.motor_rpm
            .filter(|(t, _)| t + self.hold_after_periods + 1 >= tick)
            .map(|(_, rpm)| rpm)
    }

    /// Faults seen so far (frozen encoder events; reference clamps are counted separately).
    pub fn faults(&self) -> u64 {
        self.frozen_events
    }

    /// A hold command (zero speed) for `tick`: tracking restarts from the next valid
    /// measurement (invalid input, shutdown).
    pub fn hold(&mut self, tick: u64, state: u32) -> (MotorCommand, ControllerStatus) {
        self.tracking = false;
        self.last_cmd_rpm = 0.0;
        self.stale_hold(tick, state)
    }

    /// A hold command (zero speed) for `tick` because the encoder is late or gave no valid
    /// reading: a measurement within [`RIDE_THROUGH_S`] of the last one resumes tracking
    /// without a restart.
    pub fn stale_hold(&mut self, tick: u64, state: u32) -> (MotorCommand, ControllerStatus) {
        self.hold_sent = true;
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

    /// The fused estimator's last estimate (fused feedback only).
    fn fused_last(&self) -> Option<polyknee_common::sensing::fusion::FusedEstimate> {
        self.fused.as_ref().and_then(|f| f.last)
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
            deadline_misses: self.inputs.deadline_misses(),
            fused_rod_mm: self.fused_last().map_or(f64::NAN, |e| e.rod_mm),
            fused_sigma_mm: self.fused_last().map_or(f64::NAN, |e| e.sigma_mm),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tracks an extending rod ramp on an ideal drive (speed follows the command at the
    /// acceleration limit; the rod integrates it) for 2 s; the encoder is silent for `gap`
    /// ticks from tick 600 (the drive goes on with the last command for the command's deadline,
    /// then holds) or, with `no_reading`, reports "no reading" for them (the controller holds).
    /// Returns the commands sent per tick and the core.
    fn ramp_with_gap(gap: u64, no_reading: bool) -> (Vec<(u64, f64)>, ControllerCore) {
        ramp_on(&Profile::default(), 20.0, gap, no_reading)
    }

    /// [`ramp_with_gap`] with `profile` and a ramp of `v_mm_s`.
    fn ramp_on(
        profile: &Profile,
        v_mm_s: f64,
        gap: u64,
        no_reading: bool,
    ) -> (Vec<(u64, f64)>, ControllerCore) {
        let mut core = ControllerCore::new(profile).expect("profile");
        let dt = profile.run.period_s();
        let gain = profile.control_model().gain_extend_mm_s_per_rpm;
        let accel = profile.safety.max_accel_rpm_per_s;
        let hold_after = profile.safety.command_deadline_periods;
        let (mut rod, mut w, mut cmd, mut age) = (60.0, 0.0, 0.0, 0u64);
        let mut sent = Vec::new();
        for tick in 0..1600u64 {
            let in_gap = (600..600 + gap).contains(&tick);
            if !in_gap || no_reading {
                let t = tick as f64 * dt;
                let enc = EncoderSample {
                    header: Header {
                        tick,
                        ..Default::default()
                    },
                    counts: (rod * 100.0) as u32,
                    status: if in_gap {
                        encoder_status::NO_READING
                    } else {
                        encoder_status::OK
                    },
                    rod_mm: rod,
                    knee_deg: 45.0,
                    ..Default::default()
                };
                let r = ReferenceSample {
                    header: enc.header,
                    t_s: t,
                    knee_deg: 45.0,
                    rod_mm: 60.0 + v_mm_s * t,
                    rod_mm_s: v_mm_s,
                    ..Default::default()
                };
                let (c, _) = core.step(&enc, &r);
                cmd = c.speed_rpm;
                age = 0;
                if !in_gap {
                    sent.push((tick, cmd));
                }
            } else {
                age += 1;
            }
            // the drive: the command while fresh, else hold; speed at the acceleration limit
            let target = if age < hold_after { cmd } else { 0.0 };
            w += (target - w).clamp(-accel * dt, accel * dt);
            rod += w * gain * dt;
        }
        (sent, core)
    }

    /// Largest difference of the commands after tick 600 between two runs, rpm.
    fn largest_difference(a: &[(u64, f64)], b: &[(u64, f64)]) -> f64 {
        b.iter()
            .filter(|(t, _)| *t >= 600)
            .filter_map(|(t, c)| {
                a.iter()
                    .find(|(ta, _)| ta == t)
                    .map(|(_, ca)| (c - ca).abs())
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn a_short_gap_is_ridden_through_without_restarting_from_rest() {
        let (steady, _) = ramp_with_gap(0, false);
        let cruise = steady.last().map(|(_, c)| *c).expect("commands");
        assert!(cruise > 2000.0, "ramp cruise command {cruise} rpm");
        // 3 missed ticks = 6 ms at 500 Hz: beyond the 3-period deadline, inside the window
        let (gapped, core) = ramp_with_gap(3, false);
        assert_eq!(core.ridden_through_periods, 3);
        let d = largest_difference(&steady, &gapped);
        assert!(
            d < 0.1 * cruise,
            "after a 6 ms gap the command left the steady run's by {d:.0} rpm (cruise {cruise:.0} rpm)"
        );
    }

    #[test]
    fn a_long_gap_restarts_tracking_from_the_measurement() {
        let (steady, _) = ramp_with_gap(0, false);
        let cruise = steady.last().map(|(_, c)| *c).expect("commands");
        // 40 missed ticks = 80 ms (a restarted encoder): beyond RIDE_THROUGH_S
        let (gapped, core) = ramp_with_gap(40, false);
        assert_eq!(core.ridden_through_periods, 0);
        // restarted from rest, the command starts far below the cruise speed
        let first = gapped
            .iter()
            .find(|(t, _)| *t >= 640)
            .map(|(_, c)| *c)
            .expect("a command after the gap");
        assert!(
            first < 0.5 * cruise,
            "first command after an 80 ms gap {first:.0} rpm (cruise {cruise:.0} rpm)"
        );
    }

    #[test]
    fn a_short_run_of_missing_readings_holds_then_resumes_where_it_was() {
        let (steady, _) = ramp_with_gap(0, false);
        let cruise = steady.last().map(|(_, c)| *c).expect("commands");
        let (gapped, core) = ramp_with_gap(2, true);
        assert_eq!(core.ridden_through_periods, 2);
        let d = largest_difference(&steady, &gapped);
        assert!(
            d < 0.1 * cruise,
            "after 2 missing readings the command left the steady run's by {d:.0} rpm (cruise {cruise:.0} rpm)"
        );
    }

    /// Feeds `n` periods of an unchanging encoder reading and a far reference, with the motor
    /// reporting `motor_rpm` (or nothing); returns how many periods were flagged frozen.
    fn frozen_periods(n: u64, motor_rpm: Option<f64>) -> u64 {
        frozen_periods_in(n, motor_rpm, drive_state::RUNNING)
    }

    /// As [`frozen_periods`], with the drive reporting `state` (a `drive_state` code).
    fn frozen_periods_in(n: u64, motor_rpm: Option<f64>, state: u32) -> u64 {
        let profile = Profile::default();
        let mut core = ControllerCore::new(&profile).expect("default profile");
        let mut frozen = 0;
        for tick in 0..n {
            if let (Some(rpm), Some(t)) = (motor_rpm, tick.checked_sub(1)) {
                core.on_motor_state(&MotorState {
                    header: Header {
                        tick: t,
                        ..Default::default()
                    },
                    speed_rpm: rpm,
                    drive_state: state,
                    ..Default::default()
                });
            }
            let enc = EncoderSample {
                header: Header {
                    tick,
                    ..Default::default()
                },
                counts: 1234,
                rod_mm: 100.0,
                knee_deg: 40.0,
                ..Default::default()
            };
            let r = ReferenceSample {
                header: enc.header,
                knee_deg: 40.0,
                rod_mm: 130.0,
                ..Default::default()
            };
            let (_, st) = core.step(&enc, &r);
            if st.flags & controller_flags::ENCODER_FROZEN != 0 {
                frozen += 1;
            }
        }
        frozen
    }

    #[test]
    fn the_encoder_is_suspect_only_when_the_motor_turns_without_a_count_change() {
        // 1 s at 500 Hz; 3000 rpm moves the rod ~21 mm/s: 3 mm after ~0.14 s
        assert!(frozen_periods(500, Some(3000.0)) > 300);
        // a stopped drive (quick stop, dead motor service restarting) or no motor state at all
        assert_eq!(frozen_periods(500, Some(0.0)), 0);
        assert_eq!(frozen_periods(500, None), 0);
        // a holding drive still turns (ramping down): its speed counts
        assert!(frozen_periods_in(500, Some(3000.0), drive_state::HOLDING) > 300);
    }

    #[test]
    fn a_faulted_or_disabled_drive_never_makes_the_encoder_suspect() {
        // the EPOS4 host keeps the last TPDO's velocity after the CAN link failed: 5000 rpm
        // reported by a faulted drive while the leg stands must not latch a frozen hold that
        // outlives the link fault (tests/can_faults.rs)
        assert_eq!(frozen_periods_in(500, Some(5000.0), drive_state::FAULT), 0);
        assert_eq!(
            frozen_periods_in(500, Some(5000.0), drive_state::DISABLED),
            0
        );
    }

    #[test]
    fn after_a_long_hold_the_leg_rejoins_the_trajectory_smoothly_not_at_full_speed() {
        // a slow ramp (5 mm/s); a 0.8 s outage: the drive holds, the reference runs 4 mm ahead
        let v = 5.0;
        let profile = Profile::default();
        let rpm_per_mm_s = 1.0 / profile.control_model().gain_extend_mm_s_per_rpm;
        let (sent, core) = ramp_on(&profile, v, 400, false);
        assert_eq!(core.rejoins, 1);
        let peak_after = |sent: &[(u64, f64)]| {
            sent.iter()
                .filter(|(t, _)| *t >= 1000)
                .map(|(_, c)| c.abs())
                .fold(0.0, f64::max)
        };
        let peak = peak_after(&sent);
        let mut at_once = profile.clone();
        at_once.controller.rejoin_s = 0.0;
        let (sent0, core0) = ramp_on(&at_once, v, 400, false);
        assert_eq!(core0.rejoins, 0);
        let peak0 = peak_after(&sent0);
        // the blend: the ramp's speed plus at most 1.875 × 4 mm / 1 s, with 30 % for the loop
        let bound = 1.3 * (v + 1.875 * 4.0) * rpm_per_mm_s;
        eprintln!(
            "peak after a 0.8 s hold: {peak:.0} rpm rejoining over 1 s (bound {bound:.0}), {peak0:.0} rpm at once"
        );
        assert!(peak < bound, "peak {peak:.0} rpm > {bound:.0} rpm");
        assert!(
            peak0 > 2.0 * peak,
            "at once the catch-up is much faster: {peak0:.0} vs {peak:.0} rpm"
        );
    }
}
