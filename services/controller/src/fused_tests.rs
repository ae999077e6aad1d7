//! The controller core on fused feedback, against a drive and rod simulated here: the motor
//! follows the command at the acceleration limit, its encoder counts 2048 per turn, the rod
//! moves displacement over area, the AMT203-V is quantised to 0.15 mm.

use polyknee_common::control::Feedback;
use polyknee_common::msg::{
    EncoderSample, Header, MotorState, ReferenceSample, controller_flags, controller_state,
    drive_state, motor_sensing,
};
use polyknee_common::profile::Profile;

use crate::core::ControllerCore;

const QUANTUM_MM: f64 = 0.15;

/// What happens to the AMT203-V (or the drive's states) from a tick on.
#[derive(Clone, Copy)]
enum Fault {
    None,
    /// Stuck at its reading from this tick on.
    FrozenFrom(u64),
    /// Jumps by this much (mm) from this tick on, and stays plausible to its own checks.
    SlipFrom(u64, f64),
    /// The drive's states stop from this tick for this many periods (the motor turns on).
    MotorSilentFrom(u64, u64),
}

/// One period of a run.
#[derive(Debug, Clone, Copy)]
struct Period {
    /// True rod length, mm.
    rod_mm: f64,
    /// Status flags.
    flags: u32,
    /// Controller state.
    state: u32,
    /// The fused estimate's error, mm (NaN on the encoder alone).
    fused_error_mm: f64,
    /// The AMT203-V's error, mm.
    encoder_error_mm: f64,
}

/// One run of `ticks` periods tracking a rod ramp of `v_mm_s` from 60 mm; returns its periods
/// and the core.
fn run(feedback: Feedback, v_mm_s: f64, ticks: u64, fault: Fault) -> (Vec<Period>, ControllerCore) {
    let mut profile = Profile::default();
    profile.controller.feedback = feedback;
    let mut core = ControllerCore::new(&profile).expect("profile");
    let dt = profile.run.period_s();
    let gain = profile.control_model().gain_extend_mm_s_per_rpm;
    let accel = profile.safety.max_accel_rpm_per_s;
    let cpt = profile.sensing.motor_counts_per_turn as f64;
    let (mut rod, mut w, mut turns) = (60.0_f64, 0.0_f64, 0.0_f64);
    let mut stuck = None;
    let mut flicker = polyknee_common::disturbance::noise::Noise::new(5, 1);
    let mut out = Vec::new();
    for tick in 0..ticks {
        let read = match fault {
            Fault::SlipFrom(t, mm) if tick >= t => rod + mm,
            _ => rod,
        };
        // the AMT203-V's flicker: half a count of seeded noise before its quantiser; a frozen
        // one repeats its last word
        let live = (read / QUANTUM_MM + 0.5 * flicker.gaussian()).round();
        let counts = match fault {
            Fault::FrozenFrom(t) if tick >= t => *stuck.get_or_insert(live),
            _ => live,
        };
        let enc = EncoderSample {
            header: Header {
                tick,
                ..Default::default()
            },
            counts: counts as u32,
            rod_mm: counts * QUANTUM_MM,
            knee_deg: 45.0,
            ..Default::default()
        };
        let t = tick as f64 * dt;
        let r = ReferenceSample {
            header: enc.header,
            t_s: t,
            knee_deg: 45.0,
            rod_mm: 60.0 + v_mm_s * t,
            rod_mm_s: v_mm_s,
            ..Default::default()
        };
        let (c, st) = core.step(&enc, &r);
        out.push(Period {
            rod_mm: rod,
            flags: st.flags,
            state: st.state,
            fused_error_mm: st.fused_rod_mm - rod,
            encoder_error_mm: enc.rod_mm - rod,
        });
        // the drive answers command `tick` with the position at the period's start
        let start_rpm = w;
        let pos = (turns * cpt).floor() as i64;
        let target = c.speed_rpm;
        w += (target - w).clamp(-accel * dt, accel * dt);
        let silent = matches!(fault, Fault::MotorSilentFrom(t, n) if (t..t + n).contains(&tick));
        let state = MotorState {
            header: Header {
                tick,
                ..Default::default()
            },
            speed_start_rpm: start_rpm,
            speed_rpm: w,
            drive_state: drive_state::RUNNING,
            position_inc: pos as i32,
            sensing: motor_sensing::POSITION,
            ..Default::default()
        };
        if !silent {
            core.on_motor_state(&state);
        }
        turns += 0.5 * (start_rpm + w) / 60.0 * dt;
        rod += 0.5 * (start_rpm + w) * gain * dt;
    }
    (out, core)
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (sq, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    (sq / n.max(1) as f64).sqrt()
}

#[test]
fn the_fused_rod_is_several_times_finer_than_the_encoder_s() {
    let (rows, core) = run(Feedback::Fused, 10.0, 2500, Fault::None);
    let settled = &rows[1000..];
    let fused = rms(settled.iter().map(|p| p.fused_error_mm));
    let encoder = rms(settled.iter().map(|p| p.encoder_error_mm));
    assert!(
        fused.is_finite() && fused < encoder / 3.0,
        "fused {fused:.4} mm, encoder {encoder:.4} mm"
    );
    let e = core
        .fused
        .as_ref()
        .and_then(|f| f.last)
        .expect("fused estimate");
    assert!(e.sigma_mm < QUANTUM_MM / 2.0, "{}", e.sigma_mm);
    assert!(
        rows.iter()
            .all(|p| p.flags == 0 && p.state == controller_state::RUNNING)
    );
    // on the encoder alone the status has no fused estimate
    let (plain, _) = run(Feedback::Encoder, 10.0, 50, Fault::None);
    assert!(plain.iter().all(|p| p.fused_error_mm.is_nan()));
}

/// Rod travel from the freeze at tick 1000 to the first frozen hold, mm.
fn travel_to_freeze_hold(feedback: Feedback) -> f64 {
    let (rows, core) = run(feedback, 20.0, 2000, Fault::FrozenFrom(1000));
    let held = rows
        .iter()
        .position(|p| p.flags & controller_flags::ENCODER_FROZEN != 0)
        .expect("the freeze is caught");
    assert!(
        held >= 1000,
        "no false detection before the freeze: tick {held}"
    );
    assert_eq!(core.frozen_events, 1);
    rows[held].rod_mm - rows[1000].rod_mm
}

#[test]
fn the_motor_encoder_catches_a_frozen_encoder_within_a_millimetre() {
    let fused = travel_to_freeze_hold(Feedback::Fused);
    let encoder = travel_to_freeze_hold(Feedback::Encoder);
    // fused: 0.8 mm without a count change (controller.fusion.freeze_travel_mm) plus the
    // count it stood on; encoder alone: 3 mm of command-predicted travel
    assert!(
        fused < 1.0,
        "fused: {fused:.2} mm of travel before the hold"
    );
    assert!(encoder > 2.5, "encoder only: {encoder:.2} mm");
}

#[test]
fn an_encoder_that_slips_loses_the_lock_and_holds() {
    let (rows, core) = run(Feedback::Fused, 10.0, 1500, Fault::SlipFrom(1000, 5.0));
    let lost = rows
        .iter()
        .position(|p| p.flags & controller_flags::FUSION_LOST != 0)
        .expect("the slip is caught");
    // the gate rejects the jumped readings: lose_lock_after (25) of them, then a hold
    assert!((1000..1000 + 30).contains(&lost), "lost at tick {lost}");
    assert_eq!(rows[lost].state, controller_state::HOLD_INVALID);
    let f = core.fused.as_ref().expect("fused");
    assert_eq!(f.lost_events, 1);
    // between the slip and the hold the law ran on the motor's estimate, not the jump
    let moved: f64 = rows[1000..lost]
        .windows(2)
        .map(|w| (w[1].rod_mm - w[0].rod_mm).abs())
        .sum();
    assert!(
        moved < 0.5,
        "{moved:.2} mm moved while the readings were rejected"
    );
}

#[test]
fn while_the_drive_is_silent_the_law_runs_on_the_encoder_and_fuses_again_after() {
    let (rows, core) = run(
        Feedback::Fused,
        10.0,
        2000,
        Fault::MotorSilentFrom(800, 200),
    );
    assert!(
        rows.iter().all(|p| p.flags == 0),
        "no frozen or lost-lock hold"
    );
    // fused before, the encoder alone while silent (past the deadline), fused again after
    assert!(rows[790].fused_error_mm.is_finite());
    assert!(rows[850..1000].iter().all(|p| p.fused_error_mm.is_nan()));
    let after = rms(rows[1500..].iter().map(|p| p.fused_error_mm));
    assert!(after < QUANTUM_MM / 3.0, "fused again: {after:.4} mm");
    assert_eq!(core.fused.as_ref().map(|f| f.lost_events), Some(0));
}
