//! Reference generators of the planner: the knee-angle reference and the rod-length reference
//! (eq. 10) with their 1st–3rd time derivatives, as functions of time. No I/O, no clock: time is
//! an argument, so the same [`Trajectory`] serves the planner process, lockstep and batch runs.
//!
//! Kinds ([`TrajectoryKind`]); each starts at rest:
//! - `sine`: the paper's experiment (§5, Figure 12): θ(t) = mid − amp·cos(2πft), 0.1 Hz between
//!   10° and 70°, at the minimum at t = 0 with zero velocity.
//! - `gait`: a normal gait-cycle knee angle ([`gait`] module data, Fourier fit) scaled into the
//!   band, blended in from its heel-strike angle over the first cycle with a C³ smoothstep.
//! - `chirp`: a linear sweep from `chirp_start_hz` to `chirp_end_hz` over `chirp_duration_s`,
//!   same band, then on at the end frequency.
//! - `step`: a septic smoothstep from the minimum to the maximum at `step_at_s` over
//!   `step_rise_s` (bounded 3rd derivative).
//! - `excitation`: the identification experiment of `polyknee identify` ([`excitation`]):
//!   seeded holds, fast moves, slow ramps and windowed multisines inside the band.
//!
//! The knee derivatives are analytic; the rod reference comes from
//! [`crate::kinematics::rod_derivatives`] (chain rule of eq. 10).
//!
//! Where to start: [`PlannerConfig::default`] → [`Trajectory::new`] → [`Trajectory::sample`].

pub mod excitation;
pub mod gait;
mod smoothstep;

#[cfg(test)]
mod tests;

use crate::kinematics::rod_derivatives;
pub use crate::reference::Reference;
use crate::validate::{ConfigError, check_range, relation_error};
use std::f64::consts::TAU;

/// Prefix of the planner's configuration keys.
const SECTION: &str = "planner";
/// Least part of the band the excitation's hold angles range over, deg.
const EXCITATION_MIN_ROOM_DEG: f64 = 10.0;

/// Which reference the planner generates.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrajectoryKind {
    /// θ = mid − amp·cos(2πft) (the paper's 0.1 Hz experiment).
    Sine,
    /// Normal gait-cycle knee angle, scaled into the band.
    Gait,
    /// Linear-frequency sine sweep.
    Chirp,
    /// Septic-smoothstep step from the minimum to the maximum.
    Step,
    /// The identification experiment ([`excitation`]): holds, fast moves, slow ramps and
    /// multisines between seeded angles of the band.
    Excitation,
}

/// Configuration of the planner's reference (flat: every kind's fields are always present, so
/// `--set planner.freq_hz=0.2` works whatever the kind).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Reference kind.
    pub kind: TrajectoryKind,
    /// Lower end of the knee band, deg (0..=90). Paper §5: 10 deg.
    pub min_knee_deg: f64,
    /// Upper end of the knee band, deg (0..=90, above `min_knee_deg`). Paper §5: 70 deg.
    pub max_knee_deg: f64,
    /// Sine frequency, Hz. Paper §5: 0.1 Hz.
    pub freq_hz: f64,
    /// Duration of one gait cycle, s. Default 20 s: peak knee speed ≈19 deg/s, like the paper's
    /// 0.1 Hz sine; at 10 s (≈38 deg/s) the 5000 rpm motor saturates (bandwidth 0.21 Hz, §5).
    pub gait_period_s: f64,
    /// Chirp start frequency, Hz.
    pub chirp_start_hz: f64,
    /// Chirp end frequency, Hz (may be below the start: a down-sweep).
    pub chirp_end_hz: f64,
    /// Chirp sweep duration, s; after it the sine goes on at `chirp_end_hz`.
    pub chirp_duration_s: f64,
    /// Time at which the step starts, s.
    pub step_at_s: f64,
    /// Rise time of the step (0 → 100 %), s.
    pub step_rise_s: f64,
    /// Excitation: seed of its hold angles and multisine phases.
    pub excitation_seed: u64,
    /// Excitation: peak amplitude of the multisine, deg (0..=20; hold angles keep this far
    /// inside the band).
    pub excitation_amplitude_deg: f64,
    /// Excitation: lowest multisine frequency, Hz.
    pub excitation_min_hz: f64,
    /// Excitation: highest multisine frequency, Hz.
    pub excitation_max_hz: f64,
    /// Excitation: duration of each hold, s.
    pub excitation_hold_s: f64,
    /// Excitation: duration of a multisine move, s (a slow ramp lasts twice this).
    pub excitation_move_s: f64,
    /// Excitation: duration of a fast move, s (short enough that the command saturates).
    pub excitation_fast_move_s: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            kind: TrajectoryKind::Sine,
            min_knee_deg: 10.0,
            max_knee_deg: 70.0,
            freq_hz: 0.1,
            gait_period_s: 20.0,
            chirp_start_hz: 0.05,
            chirp_end_hz: 0.5,
            chirp_duration_s: 120.0,
            step_at_s: 2.0,
            step_rise_s: 4.0,
            excitation_seed: 1,
            excitation_amplitude_deg: 6.0,
            excitation_min_hz: 0.2,
            excitation_max_hz: 1.5,
            excitation_hold_s: 2.0,
            excitation_move_s: 6.0,
            excitation_fast_move_s: 1.0,
        }
    }
}

impl PlannerConfig {
    /// Checks every field's range and `min_knee_deg < max_knee_deg`; `prefix` is the dotted
    /// section (normally `"planner"`).
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        check_range(prefix, "min_knee_deg", self.min_knee_deg, 0.0, 90.0, "deg")?;
        check_range(prefix, "max_knee_deg", self.max_knee_deg, 0.0, 90.0, "deg")?;
        if self.min_knee_deg >= self.max_knee_deg {
            return Err(relation_error(
                prefix,
                "max_knee_deg",
                format!(
                    "{} deg (min_knee_deg = {} deg)",
                    self.max_knee_deg, self.min_knee_deg
                ),
                "a value above min_knee_deg",
            ));
        }
        check_range(prefix, "freq_hz", self.freq_hz, 0.001, 10.0, "Hz")?;
        check_range(prefix, "gait_period_s", self.gait_period_s, 0.5, 600.0, "s")?;
        check_range(
            prefix,
            "chirp_start_hz",
            self.chirp_start_hz,
            0.001,
            10.0,
            "Hz",
        )?;
        check_range(prefix, "chirp_end_hz", self.chirp_end_hz, 0.001, 10.0, "Hz")?;
        check_range(
            prefix,
            "chirp_duration_s",
            self.chirp_duration_s,
            1.0,
            3600.0,
            "s",
        )?;
        check_range(prefix, "step_at_s", self.step_at_s, 0.0, 3600.0, "s")?;
        check_range(prefix, "step_rise_s", self.step_rise_s, 0.01, 600.0, "s")?;
        self.validate_excitation(prefix)
    }

    /// The excitation's keys: ranges, and room for its hold angles inside the band.
    fn validate_excitation(&self, prefix: &str) -> Result<(), ConfigError> {
        let amp = self.excitation_amplitude_deg;
        check_range(prefix, "excitation_amplitude_deg", amp, 0.0, 20.0, "deg")?;
        let (lo, hi) = (self.excitation_min_hz, self.excitation_max_hz);
        check_range(prefix, "excitation_min_hz", lo, 0.01, 5.0, "Hz")?;
        check_range(prefix, "excitation_max_hz", hi, 0.01, 5.0, "Hz")?;
        if hi < lo {
            return Err(relation_error(
                prefix,
                "excitation_max_hz",
                format!("{hi} Hz (excitation_min_hz = {lo} Hz)"),
                "a value at or above excitation_min_hz",
            ));
        }
        check_range(
            prefix,
            "excitation_hold_s",
            self.excitation_hold_s,
            0.1,
            60.0,
            "s",
        )?;
        check_range(
            prefix,
            "excitation_move_s",
            self.excitation_move_s,
            0.5,
            120.0,
            "s",
        )?;
        check_range(
            prefix,
            "excitation_fast_move_s",
            self.excitation_fast_move_s,
            0.2,
            60.0,
            "s",
        )?;
        let room = self.max_knee_deg - self.min_knee_deg - 2.0 * amp;
        if room < EXCITATION_MIN_ROOM_DEG {
            return Err(relation_error(
                prefix,
                "excitation_amplitude_deg",
                format!(
                    "{amp} deg (band {} to {} deg)",
                    self.min_knee_deg, self.max_knee_deg
                ),
                "an amplitude that leaves at least 10 deg of the band for the hold angles: \
                 (max_knee_deg - min_knee_deg - 10) / 2 or less",
            ));
        }
        Ok(())
    }

    /// The excitation's parameters.
    fn excitation(&self) -> excitation::ExcitationParams {
        excitation::ExcitationParams {
            lo_deg: self.min_knee_deg,
            hi_deg: self.max_knee_deg,
            seed: self.excitation_seed,
            amplitude_deg: self.excitation_amplitude_deg,
            min_hz: self.excitation_min_hz,
            max_hz: self.excitation_max_hz,
            hold_s: self.excitation_hold_s,
            move_s: self.excitation_move_s,
            fast_move_s: self.excitation_fast_move_s,
        }
    }
}

impl Reference {
    /// Builds a sample from `[θ, θ', θ'', θ''']` (deg, deg/s, deg/s², deg/s³).
    fn from_knee(knee: [f64; 4]) -> Self {
        let [x, x1, x2, x3] = rod_derivatives(knee);
        Self {
            knee_deg: knee[0],
            knee_deg_s: knee[1],
            knee_deg_s2: knee[2],
            knee_deg_s3: knee[3],
            rod_mm: x,
            rod_mm_s: x1,
            rod_mm_s2: x2,
            rod_mm_s3: x3,
        }
    }
}

/// The reference of one kind with its parameters, ready to sample.
#[derive(Debug, Clone, PartialEq)]
enum Shape {
    Sine {
        freq_hz: f64,
    },
    Chirp {
        f0_hz: f64,
        f1_hz: f64,
        sweep_s: f64,
    },
    Step {
        at_s: f64,
        rise_s: f64,
    },
    Gait {
        period_s: f64,
        fit_min_deg: f64,
        scale: f64,
    },
    Excitation(Box<excitation::Excitation>),
}

/// A validated reference generator. `sample(t)` is a pure function of time.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    kind: TrajectoryKind,
    lo_deg: f64,
    hi_deg: f64,
    start_deg: f64,
    shape: Shape,
}

impl Trajectory {
    /// Validates `cfg` (keys under `planner.`) and prepares the generator.
    pub fn new(cfg: &PlannerConfig) -> Result<Self, ConfigError> {
        cfg.validate(SECTION)?;
        let (lo, hi) = (cfg.min_knee_deg, cfg.max_knee_deg);
        let (shape, start_deg) = match cfg.kind {
            TrajectoryKind::Sine => (
                Shape::Sine {
                    freq_hz: cfg.freq_hz,
                },
                lo,
            ),
            TrajectoryKind::Chirp => (
                Shape::Chirp {
                    f0_hz: cfg.chirp_start_hz,
                    f1_hz: cfg.chirp_end_hz,
                    sweep_s: cfg.chirp_duration_s,
                },
                lo,
            ),
            TrajectoryKind::Step => (
                Shape::Step {
                    at_s: cfg.step_at_s,
                    rise_s: cfg.step_rise_s,
                },
                lo,
            ),
            TrajectoryKind::Gait => {
                let (gmin, gmax) = gait::fit_extremes();
                let scale = (hi - lo) / (gmax - gmin);
                let start = lo + (gait::fit(0.0)[0] - gmin) * scale;
                let shape = Shape::Gait {
                    period_s: cfg.gait_period_s,
                    fit_min_deg: gmin,
                    scale,
                };
                (shape, start)
            }
            TrajectoryKind::Excitation => {
                let e = excitation::Excitation::new(&cfg.excitation());
                let start = e.start_deg();
                (Shape::Excitation(Box::new(e)), start)
            }
        };
        Ok(Self {
            kind: cfg.kind,
            lo_deg: lo,
            hi_deg: hi,
            start_deg,
            shape,
        })
    }

    /// The reference at time `t_s` (s from the start of the run). Before the start (t < 0), and
    /// for a NaN or infinite time, the start point at rest.
    pub fn sample(&self, t_s: f64) -> Reference {
        if !t_s.is_finite() || t_s < 0.0 {
            return Reference::from_knee([self.start_deg, 0.0, 0.0, 0.0]);
        }
        let mid = 0.5 * (self.lo_deg + self.hi_deg);
        let amp = 0.5 * (self.hi_deg - self.lo_deg);
        let knee = match &self.shape {
            &Shape::Sine { freq_hz } => {
                let w = TAU * freq_hz;
                // Reduced by whole periods first, so that no finite time overflows.
                cosine_band(mid, amp, [w * (t_s % (1.0 / freq_hz)), w, 0.0, 0.0])
            }
            &Shape::Chirp {
                f0_hz,
                f1_hz,
                sweep_s,
            } => cosine_band(mid, amp, chirp_phase(t_s, f0_hz, f1_hz, sweep_s)),
            &Shape::Step { at_s, rise_s } => {
                let w = smoothstep::ramp(t_s, at_s, rise_s);
                let d = self.hi_deg - self.lo_deg;
                [self.lo_deg + d * w[0], d * w[1], d * w[2], d * w[3]]
            }
            &Shape::Gait {
                period_s,
                fit_min_deg,
                scale,
            } => self.gait(t_s, period_s, fit_min_deg, scale),
            Shape::Excitation(e) => e.knee(t_s),
        };
        Reference::from_knee(knee)
    }

    /// Knee angle at which the reference starts (at rest), deg: `min_knee_deg`, or for `gait`
    /// the scaled heel-strike angle of the cycle.
    pub fn start_knee_deg(&self) -> f64 {
        self.start_deg
    }

    /// The configured kind.
    pub fn kind(&self) -> TrajectoryKind {
        self.kind
    }

    /// Gait: g(t) scaled into the band, blended in from the start angle over the first cycle,
    /// θ = s + w·(g − s) with w the septic smoothstep (so θ, θ', θ'', θ''' are continuous and
    /// zero-derivative at t = 0, and θ stays inside the band: a convex combination).
    fn gait(&self, t_s: f64, period_s: f64, fit_min_deg: f64, scale: f64) -> [f64; 4] {
        let u = (t_s % period_s) / period_s;
        let [g0, g1, g2, g3] = gait::fit(u);
        let inv = 1.0 / period_s;
        let g = [
            self.lo_deg + (g0 - fit_min_deg) * scale,
            g1 * scale * inv,
            g2 * scale * inv * inv,
            g3 * scale * inv * inv * inv,
        ];
        if t_s >= period_s {
            return g;
        }
        let w = smoothstep::ramp(t_s, 0.0, period_s);
        let d = g[0] - self.start_deg;
        [
            self.start_deg + w[0] * d,
            w[1] * d + w[0] * g[1],
            w[2] * d + 2.0 * w[1] * g[1] + w[0] * g[2],
            w[3] * d + 3.0 * w[2] * g[1] + 3.0 * w[1] * g[2] + w[0] * g[3],
        ]
    }
}

/// θ = mid − amp·cos φ and its time derivatives from the phase `[φ, φ', φ'', φ''']`
/// (rad, rad/s, rad/s², rad/s³).
fn cosine_band(mid: f64, amp: f64, phase: [f64; 4]) -> [f64; 4] {
    let [p, p1, p2, p3] = phase;
    let (s, c) = p.sin_cos();
    [
        mid - amp * c,
        amp * s * p1,
        amp * (c * p1 * p1 + s * p2),
        amp * (-s * p1 * p1 * p1 + 3.0 * c * p1 * p2 + s * p3),
    ]
}

/// Phase of the linear chirp and its derivatives: φ = 2π(f0·t + (f1 − f0)·t²/(2T)) up to T,
/// then on at f1.
fn chirp_phase(t_s: f64, f0_hz: f64, f1_hz: f64, sweep_s: f64) -> [f64; 4] {
    let k = (f1_hz - f0_hz) / sweep_s;
    if t_s <= sweep_s {
        [
            TAU * (f0_hz * t_s + 0.5 * k * t_s * t_s),
            TAU * (f0_hz + k * t_s),
            TAU * k,
            0.0,
        ]
    } else {
        let end = TAU * (f0_hz * sweep_s + 0.5 * k * sweep_s * sweep_s);
        let since = (t_s - sweep_s) % (1.0 / f1_hz);
        [end + TAU * f1_hz * since, TAU * f1_hz, 0.0, 0.0]
    }
}
