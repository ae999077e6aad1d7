//! The identification experiment (`planner.kind = "excitation"`): a seeded reference that
//! excites what `polyknee identify` estimates, closed loop under the profile's controller.
//!
//! The reference is a chain of *holds* and *moves* between seeded knee angles inside the band.
//! Each move is a septic smoothstep (C³, zero 1st–3rd derivatives at both ends) from one hold
//! angle to the next; the moves cycle through four kinds, each for one part of the plant:
//!
//! | move | duration | on top | excites |
//! |---|---|---|---|
//! | fast | `excitation_fast_move_s` | — | the motor's speed limit and response (the command saturates) |
//! | multisine | `excitation_move_s` | windowed multisine | entrained air, the load's inertia, the drive's delay |
//! | slow ramp | 2 × `excitation_move_s` | — | seal friction (steady motion at low speed) |
//! | multisine | `excitation_move_s` | windowed multisine | as above, other phases |
//!
//! and every hold (`excitation_hold_s`) stands at another angle, so the leg's weight loads the
//! cylinder differently: leakage and load. The multisine is `EXCITATION_TONES` sines
//! log-spaced from `excitation_min_hz` to `excitation_max_hz`, each of amplitude
//! `excitation_amplitude_deg / EXCITATION_TONES` with seeded phases, faded in and out over the
//! first and last `WINDOW_FRACTION` of the move by the smoothstep (so the sum stays inside
//! `±excitation_amplitude_deg` and the reference stays C³). Hold angles keep that distance from
//! the band's ends, so the whole reference stays inside `[min_knee_deg, max_knee_deg]`.
//!
//! The schedule has `CYCLES` holds and moves and then repeats (the last move returns to the
//! first angle), so the reference is defined for every time; one pass lasts about
//! `CYCLES / 4 × (4·hold + fast + 4·move)` — 272 s with the defaults, the first 120 s of which
//! already hold every kind of move three times.

use std::f64::consts::TAU;

use super::smoothstep;
use crate::disturbance::noise::Noise;

/// Sines in the multisine.
pub const EXCITATION_TONES: usize = 5;
/// Holds and moves before the schedule repeats (a multiple of the four move kinds).
pub const CYCLES: usize = 32;
/// Fraction of a multisine move over which the multisine fades in (and out).
const WINDOW_FRACTION: f64 = 0.2;
/// The noise stream of the schedule (a constant of its own, see [`Noise::new`]).
const STREAM: u64 = 0x4558_4349_5445; // "EXCITE"

/// The excitation's parameters, from `[planner]` (validated there).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExcitationParams {
    /// Band, deg.
    pub lo_deg: f64,
    /// Band, deg.
    pub hi_deg: f64,
    /// Seed of the schedule.
    pub seed: u64,
    /// Peak multisine amplitude, deg.
    pub amplitude_deg: f64,
    /// Multisine band, Hz.
    pub min_hz: f64,
    /// Multisine band, Hz.
    pub max_hz: f64,
    /// Each hold, s.
    pub hold_s: f64,
    /// Multisine moves, s (slow ramps twice as long).
    pub move_s: f64,
    /// Fast moves, s.
    pub fast_move_s: f64,
}

/// One step of the schedule: a hold at `from_deg`, then a move to `to_deg`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Step {
    /// Start of the hold, s from the schedule's start.
    start_s: f64,
    from_deg: f64,
    to_deg: f64,
    move_s: f64,
    /// The multisine's phases on this move (`None`: a plain move).
    phases: Option<[f64; EXCITATION_TONES]>,
}

/// The seeded schedule, ready to sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Excitation {
    steps: Vec<Step>,
    hold_s: f64,
    pass_s: f64,
    amp_deg: f64,
    freqs_hz: [f64; EXCITATION_TONES],
}

impl Excitation {
    /// The schedule of `p` (its values already range-checked by the planner's validation).
    pub fn new(p: &ExcitationParams) -> Self {
        let mut rng = Noise::new(p.seed, STREAM);
        let (lo, hi) = (p.lo_deg + p.amplitude_deg, p.hi_deg - p.amplitude_deg);
        let span = (hi - lo).max(0.0);
        // hold angles: seeded, each at least a third of the span from the one before, and the
        // ones that start a fast move at least half of it (so the command saturates)
        let mut angles = Vec::with_capacity(CYCLES + 1);
        let mut prev = lo + 0.5 * span * rng.uniform();
        angles.push(prev);
        for k in 1..CYCLES {
            let min_jump = if k % 4 == 1 { 0.5 } else { 0.33 } * span;
            let mut next = lo + span * rng.uniform();
            for _ in 0..16 {
                if (next - prev).abs() >= min_jump {
                    break;
                }
                next = lo + span * rng.uniform();
            }
            if (next - prev).abs() < min_jump {
                // the far end of the span from `prev`
                next = if prev - lo > hi - prev { lo } else { hi };
            }
            angles.push(next);
            prev = next;
        }
        angles.push(angles[0]);
        let mut steps = Vec::with_capacity(CYCLES);
        let mut t = 0.0;
        for k in 0..CYCLES {
            let (move_s, multisine) = match k % 4 {
                0 => (p.fast_move_s, false),
                2 => (2.0 * p.move_s, false),
                _ => (p.move_s, true),
            };
            let phases = multisine.then(|| std::array::from_fn(|_| TAU * rng.uniform()));
            steps.push(Step {
                start_s: t,
                from_deg: angles[k],
                to_deg: angles[k + 1],
                move_s,
                phases,
            });
            t += p.hold_s + move_s;
        }
        let ratio = (p.max_hz / p.min_hz).max(1.0);
        let freqs_hz = std::array::from_fn(|i| {
            p.min_hz * ratio.powf(i as f64 / (EXCITATION_TONES - 1) as f64)
        });
        Self {
            steps,
            hold_s: p.hold_s,
            pass_s: t,
            amp_deg: p.amplitude_deg,
            freqs_hz,
        }
    }

    /// Knee angle where it starts (at rest), deg.
    pub fn start_deg(&self) -> f64 {
        self.steps.first().map_or(0.0, |s| s.from_deg)
    }

    /// Duration of one pass of the schedule, s.
    pub fn pass_s(&self) -> f64 {
        self.pass_s
    }

    /// `[θ, θ', θ'', θ''']` at `t_s ≥ 0` (deg, deg/s, deg/s², deg/s³).
    pub fn knee(&self, t_s: f64) -> [f64; 4] {
        let t = t_s % self.pass_s;
        let i = self
            .steps
            .partition_point(|s| s.start_s <= t)
            .saturating_sub(1);
        let Some(s) = self.steps.get(i) else {
            return [self.start_deg(), 0.0, 0.0, 0.0];
        };
        let move_start = s.start_s + self.hold_s;
        let w = smoothstep::ramp(t, move_start, s.move_s);
        let d = s.to_deg - s.from_deg;
        let mut knee = [s.from_deg + d * w[0], d * w[1], d * w[2], d * w[3]];
        if let (Some(phases), true) = (s.phases, t > move_start) {
            let window = self.window(t - move_start, s.move_s);
            let tones = self.multisine(t - move_start, &phases);
            let [w0, w1, w2, w3] = window;
            let [m0, m1, m2, m3] = tones;
            let add = [
                w0 * m0,
                w1 * m0 + w0 * m1,
                w2 * m0 + 2.0 * w1 * m1 + w0 * m2,
                w3 * m0 + 3.0 * w2 * m1 + 3.0 * w1 * m2 + w0 * m3,
            ];
            for (k, a) in knee.iter_mut().zip(add) {
                *k += a;
            }
        }
        knee
    }

    /// The fade of the multisine at `u_s` into a move of `move_s`: up over the first
    /// `WINDOW_FRACTION`, 1, down over the last; with its time derivatives.
    fn window(&self, u_s: f64, move_s: f64) -> [f64; 4] {
        let fade = WINDOW_FRACTION * move_s;
        if u_s < 0.5 * move_s {
            smoothstep::ramp(u_s, 0.0, fade)
        } else {
            // S((move − u)/fade): the odd derivatives change sign
            let [s0, s1, s2, s3] = smoothstep::ramp(move_s - u_s, 0.0, fade);
            [s0, -s1, s2, -s3]
        }
    }

    /// Σ a·sin(2πf·u + φ) and its time derivatives.
    fn multisine(&self, u_s: f64, phases: &[f64; EXCITATION_TONES]) -> [f64; 4] {
        let a = self.amp_deg / EXCITATION_TONES as f64;
        let mut out = [0.0; 4];
        for (f, ph) in self.freqs_hz.iter().zip(phases) {
            let w = TAU * f;
            let (s, c) = (w * u_s + ph).sin_cos();
            out[0] += a * s;
            out[1] += a * w * c;
            out[2] -= a * w * w * s;
            out[3] -= a * w * w * w * c;
        }
        out
    }
}
