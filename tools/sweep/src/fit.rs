//! The fundamental of a sampled sine by least squares, one frequency-response point of a run,
//! and the −3 dB crossing of a sweep.

use std::f64::consts::TAU;

use serde::Serialize;

use super::SweepError;
use polyknee_runlog::Row;

/// Fits `y ≈ offset + amplitude·sin(2π·freq_hz·t + phase_rad)` by least squares on
/// sin/cos/1 over the largest whole number of cycles from the first sample (all samples when
/// they cover less than one cycle). Non-finite samples are skipped. Returns
/// `(amplitude, phase_rad, offset)`, amplitude ≥ 0 and phase in (−π, π]; all NaN with fewer than
/// three finite samples or a degenerate time base.
pub fn fit_fundamental(t_s: &[f64], y: &[f64], freq_hz: f64) -> (f64, f64, f64) {
    const NAN3: (f64, f64, f64) = (f64::NAN, f64::NAN, f64::NAN);
    let pts: Vec<(f64, f64)> = t_s
        .iter()
        .zip(y)
        .filter(|(t, y)| t.is_finite() && y.is_finite())
        .map(|(t, y)| (*t, *y))
        .collect();
    if pts.len() < 3 || !(freq_hz.is_finite() && freq_hz > 0.0) {
        return NAN3;
    }
    let (first, last) = (pts[0].0, pts[pts.len() - 1].0);
    let dt = (last - first) / (pts.len() - 1) as f64;
    // a few per cent of a cycle short still counts as the whole cycle (rounding of the end tick)
    let cycles = ((last - first + dt) * freq_hz + 0.02).floor();
    let end = if cycles >= 1.0 {
        first + cycles / freq_hz - dt / 2.0
    } else {
        f64::INFINITY
    };
    let w = TAU * freq_hz;
    // normal equations of the columns sin, cos, 1
    let mut m = [[0.0f64; 3]; 3];
    let mut v = [0.0f64; 3];
    for &(t, y) in pts.iter().filter(|(t, _)| *t < end) {
        let x = [(w * t).sin(), (w * t).cos(), 1.0];
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += x[i] * x[j];
            }
            v[i] += x[i] * y;
        }
    }
    let Some([a, b, c]) = solve3(m, v) else {
        return NAN3;
    };
    (a.hypot(b), b.atan2(a), c)
}

/// Solves `m·x = v` by Gaussian elimination with partial pivoting; `None` when singular.
fn solve3(mut m: [[f64; 3]; 3], mut v: [f64; 3]) -> Option<[f64; 3]> {
    let scale = m.iter().flatten().fold(0.0f64, |s, x| s.max(x.abs()));
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    for col in 0..3 {
        let pivot = (col..3).max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))?;
        if m[pivot][col].abs() <= 1e-12 * scale {
            return None;
        }
        m.swap(col, pivot);
        v.swap(col, pivot);
        let pivot_row = m[col];
        for row in col + 1..3 {
            let f = m[row][col] / pivot_row[col];
            for (x, p) in m[row].iter_mut().zip(pivot_row).skip(col) {
                *x -= f * p;
            }
            v[row] -= f * v[col];
        }
    }
    let mut x = [0.0f64; 3];
    for row in (0..3).rev() {
        let s: f64 = (row + 1..3).map(|k| m[row][k] * x[k]).sum();
        x[row] = (v[row] - s) / m[row][row];
    }
    x.iter().all(|x| x.is_finite()).then_some(x)
}

/// One point of the frequency response: measured knee angle against the reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SweepPoint {
    /// Reference frequency, Hz.
    pub freq_hz: f64,
    /// |Y1| / |R1| of the fundamentals, dB.
    pub gain_db: f64,
    /// arg(Y1) − arg(R1), deg; negative is a lag. In (−180, 180] from [`analyze`];
    /// [`unwrap_phases`] makes a sweep continuous.
    pub phase_deg: f64,
    /// Max |measured − reference| over the window, deg.
    pub max_abs_error_deg: f64,
    /// Fraction of the window's periods with a saturated command.
    pub saturated_fraction: f64,
}

/// The response at `freq_hz` of a run's `rows` over t ≥ `from_s` (whole cycles of the
/// reference from there on).
pub fn analyze(rows: &[Row], freq_hz: f64, from_s: f64) -> Result<SweepPoint, SweepError> {
    let window: Vec<&Row> = rows.iter().filter(|r| r.t_s >= from_s - 1e-9).collect();
    let span_s = match (window.first(), window.last()) {
        (Some(a), Some(b)) if window.len() > 2 => {
            b.t_s - a.t_s + (b.t_s - a.t_s) / (window.len() - 1) as f64
        }
        _ => 0.0,
    };
    if !(span_s.is_finite() && span_s * freq_hz >= 0.98) {
        return Err(SweepError::TooShort {
            freq_hz,
            from_s,
            span_s,
        });
    }
    let t: Vec<f64> = window.iter().map(|r| r.t_s).collect();
    let col = |f: fn(&Row) -> f64| window.iter().map(|r| f(r)).collect::<Vec<f64>>();
    let (ra, rp, _) = fit_fundamental(&t, &col(|r| r.ref_knee_deg), freq_hz);
    let (ya, yp, _) = fit_fundamental(&t, &col(|r| r.knee_deg), freq_hz);
    if !(ra.is_finite() && ya.is_finite() && ra > 1e-9) {
        return Err(SweepError::NoFit { freq_hz });
    }
    let phase = wrap_deg((yp - rp).to_degrees());
    let max_err = window
        .iter()
        .map(|r| r.error_deg.abs())
        .filter(|e| e.is_finite())
        .fold(0.0f64, f64::max);
    let sat = window.iter().filter(|r| r.saturated != 0).count();
    Ok(SweepPoint {
        freq_hz,
        gain_db: 20.0 * (ya / ra).log10(),
        phase_deg: phase,
        max_abs_error_deg: max_err,
        saturated_fraction: sat as f64 / window.len() as f64,
    })
}

/// `deg` wrapped into (−180, 180].
fn wrap_deg(deg: f64) -> f64 {
    let w = deg.rem_euclid(360.0);
    if w > 180.0 { w - 360.0 } else { w }
}

/// Makes the phases of `points` (sorted by frequency) continuous: each moves by whole turns to
/// within 180° of the previous, so a lag passing −180° goes on to −200° instead of +160°.
pub fn unwrap_phases(points: &mut [SweepPoint]) {
    for i in 1..points.len() {
        let prev = points[i - 1].phase_deg;
        let p = &mut points[i].phase_deg;
        if prev.is_finite() && p.is_finite() {
            *p = prev + wrap_deg(*p - prev);
        }
    }
}

/// The first frequency where the gain falls through −3 dB, interpolated linearly in
/// log-frequency between the two points around it; `None` when the gain stays above −3 dB or
/// is already below it at the first point.
pub fn minus_3db_hz(points: &[SweepPoint]) -> Option<f64> {
    let pts: Vec<&SweepPoint> = points
        .iter()
        .filter(|p| p.gain_db.is_finite() && p.freq_hz > 0.0)
        .collect();
    let first = pts.first()?;
    if first.gain_db <= -3.0 {
        return None;
    }
    pts.windows(2).find_map(|w| {
        let (a, b) = (w[0], w[1]);
        (a.gain_db > -3.0 && b.gain_db <= -3.0).then(|| {
            let frac = (-3.0 - a.gain_db) / (b.gain_db - a.gain_db);
            let (la, lb) = (a.freq_hz.ln(), b.freq_hz.ln());
            (la + frac * (lb - la)).exp()
        })
    })
}
