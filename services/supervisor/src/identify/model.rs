//! The recorded inputs through the plant's own cores, segment by segment (multiple shooting):
//! the drive's speed loop ([`MotorModel`]) fed the applied commands, and the EHA and leg
//! ([`PlantSimCore`]) fed the drive's measured speed; their residuals against what the rig
//! measured, scaled by the signals' resolutions.

use std::ops::Range;

use polyknee_common::hydraulics::MotorModel;
use polyknee_common::profile::Profile;
use polyknee_plant_sim::core::PlantSimCore;
use rayon::prelude::*;

use super::tape::Tape;

/// Scale of a knee-angle residual, deg (about one AMT203-V count through the linkage).
pub const KNEE_SCALE_DEG: f64 = 0.1;
/// Scale of a torque residual, mN·m (1 % of the Maxon's rated torque).
pub const TORQUE_SCALE_MNM: f64 = 1.0;
/// Scale of a speed residual, rpm.
pub const SPEED_SCALE_RPM: f64 = 20.0;
/// Ticks at a segment's start left out of the residuals: the simulation starts at rest
/// pressures and zero acceleration, the rig did not.
pub const BURN_IN_TICKS: usize = 25;

/// Which signals one residual compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// Motor speed, rpm.
    Speed,
    /// Knee angle, deg.
    Knee,
    /// Motor torque, mN·m.
    Torque,
}

/// The residual layout of one segment: which signal each entry is, and the measured value.
#[derive(Debug, Clone, Default)]
pub struct Layout {
    /// (signal, measured value, its segment's mean) per residual.
    pub entries: Vec<(Signal, f64, f64)>,
}

/// A simulation of segments of `tape` on a profile.
pub struct Simulator<'a> {
    /// The recording.
    pub tape: &'a Tape,
    /// The segments.
    pub segments: &'a [Range<usize>],
    /// Compare the torque too.
    pub torque: bool,
}

impl Simulator<'_> {
    /// Residuals of the motor stage on `profile`, per segment.
    pub fn motor(&self, profile: &Profile) -> Vec<Vec<f64>> {
        let dt = self.tape.period_s;
        let substep = profile.hydraulics.step_us * 1e-6;
        self.segments
            .par_iter()
            .map(|r| {
                let s = &self.tape.samples[r.clone()];
                let mut m = MotorModel::new(&profile.motor);
                m.set_speed(s[0].speed_start_rpm);
                let mut out = Vec::with_capacity(s.len());
                for (i, x) in s.iter().enumerate() {
                    m.advance(x.applied_rpm, dt, substep);
                    if i >= BURN_IN_TICKS {
                        out.push((m.speed_rpm() - x.speed_rpm) / SPEED_SCALE_RPM);
                    }
                }
                out
            })
            .collect()
    }

    /// The motor stage's layout (same order as [`Simulator::motor`]).
    pub fn motor_layout(&self) -> Vec<Layout> {
        self.segments
            .iter()
            .map(|r| {
                let s = &self.tape.samples[r.clone()];
                let vals: Vec<f64> = s.iter().skip(BURN_IN_TICKS).map(|x| x.speed_rpm).collect();
                let mean = mean(&vals);
                Layout {
                    entries: vals.into_iter().map(|v| (Signal::Speed, v, mean)).collect(),
                }
            })
            .collect()
    }

    /// Residuals of the plant stage on `profile`, per segment (a profile the plant cannot be
    /// built from gives `None`).
    pub fn plant(&self, profile: &Profile) -> Option<Vec<Vec<f64>>> {
        let dt = self.tape.period_s;
        self.segments
            .par_iter()
            .map(|r| {
                let s = &self.tape.samples[r.clone()];
                let mut core = PlantSimCore::resumed(profile, s[0].rod_mm).ok()?;
                let mut out = Vec::with_capacity(2 * s.len());
                for (i, x) in s.iter().enumerate() {
                    let st = core.state(x.tick);
                    if i >= BURN_IN_TICKS {
                        if let Some(k) = x.knee_deg {
                            out.push((st.knee_deg - k) / KNEE_SCALE_DEG);
                        }
                        if let (true, Some(t)) = (self.torque, x.torque_mnm) {
                            out.push((st.motor_torque_mnm - t) / TORQUE_SCALE_MNM);
                        }
                    }
                    core.advance(dt, x.speed_start_rpm, x.speed_rpm);
                }
                Some(out)
            })
            .collect()
    }

    /// The plant stage's layout (same order as [`Simulator::plant`]).
    pub fn plant_layout(&self) -> Vec<Layout> {
        self.segments
            .iter()
            .map(|r| {
                let s = self.tape.samples[r.clone()]
                    .get(BURN_IN_TICKS..)
                    .unwrap_or(&[]);
                let knees: Vec<f64> = s.iter().filter_map(|x| x.knee_deg).collect();
                let torques: Vec<f64> = s.iter().filter_map(|x| x.torque_mnm).collect();
                let (mk, mt) = (mean(&knees), mean(&torques));
                let mut entries = Vec::new();
                for x in s.iter() {
                    if let Some(k) = x.knee_deg {
                        entries.push((Signal::Knee, k, mk));
                    }
                    if let (true, Some(t)) = (self.torque, x.torque_mnm) {
                        entries.push((Signal::Torque, t, mt));
                    }
                }
                Layout { entries }
            })
            .collect()
    }
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// The NRMSE fit of one signal, % (100: perfect; 0: as good as each segment's mean):
/// 100·(1 − ‖y − ŷ‖ / ‖y − ȳ‖), ȳ the mean of each segment (multiple shooting restarts from
/// the measurement, so a segment's offset says nothing of the model). `None` where the signal
/// is absent or constant.
pub fn fit_pct(layouts: &[Layout], residuals: &[Vec<f64>], signal: Signal) -> Option<f64> {
    let scale = match signal {
        Signal::Speed => SPEED_SCALE_RPM,
        Signal::Knee => KNEE_SCALE_DEG,
        Signal::Torque => TORQUE_SCALE_MNM,
    };
    let (mut err, mut var) = (0.0, 0.0);
    for (l, r) in layouts.iter().zip(residuals) {
        for (&(s, y, m), e) in l.entries.iter().zip(r) {
            if s == signal {
                err += (e * scale).powi(2);
                var += (y - m).powi(2);
            }
        }
    }
    (var > 0.0).then(|| 100.0 * (1.0 - (err / var).sqrt()))
}
