//! Normal gait-cycle knee angle, as a truncated Fourier series fitted to published data.
//!
//! Source: Schwartz M.H., Rozumalski A., Trost J.P. (2008), "The effect of walking speed on the
//! gait of typically developing children", *J. Biomech.* 41(8):1639–1650: the mean sagittal
//! knee flexion angle over one gait cycle (initial contact to initial contact), as tabulated
//! at every 2 % of the cycle in `detrend1d/csv/kneeflex.csv` of T. Pataky's `detrend1d`
//! repository (github.com/0todd0000/detrend1d). The shape is the textbook one (Perry's
//! phases): ≈5° at initial contact, ≈20° loading-response peak at 12 %, ≈7° in terminal
//! stance (42 %), toe-off near 60 %, ≈60° swing peak at 72 %, back to ≈4° before the next
//! contact. The data and the fit are in `docs/KINEMATICS.md`.
//!
//! Fit: least squares of a0 + Σ_{k=1..6} (a_k·cos 2πku + b_k·sin 2πku) to the 50 samples
//! u = 0, 0.02, …, 0.98 (the 100 % sample is the next cycle's 0 %), which on a uniform grid is
//! the discrete Fourier transform truncated at k = 6. Residual: RMS 0.10°, max 0.34° (the data
//! are given to 0.1°). The fitted curve spans 3.928..60.621°.

use std::f64::consts::TAU;

/// Mean knee flexion, deg, at 0, 2, …, 100 % of the gait cycle (Schwartz et al. 2008, via
/// `detrend1d/csv/kneeflex.csv`).
pub const GAIT_KNEE_DATA_DEG: [f64; 51] = [
    5.5, 7.9, 11.0, 14.4, 17.2, 18.9, 19.7, 19.6, 18.9, 18.0, 16.9, 15.7, 14.5, 13.2, 12.0, 10.8,
    9.8, 8.8, 7.9, 7.2, 6.8, 6.7, 7.1, 8.0, 9.5, 11.6, 14.4, 18.1, 22.6, 28.0, 34.1, 40.6, 47.0,
    52.5, 56.8, 59.4, 60.5, 60.0, 58.2, 55.0, 50.8, 45.5, 39.5, 32.9, 26.0, 19.0, 12.6, 7.5, 4.5,
    3.8, 5.2,
];

/// Mean term a0 of the fit, deg.
pub const GAIT_FOURIER_A0_DEG: f64 = 23.337999999999997;
/// Cosine coefficients a1..a6 of the fit, deg.
pub const GAIT_FOURIER_A_DEG: [f64; 6] = [
    -1.980787219339893,
    -14.121735442744205,
    -0.6187941358879665,
    -0.8946818300958543,
    -0.5978134488724619,
    0.039694459797320114,
];
/// Sine coefficients b1..b6 of the fit, deg.
pub const GAIT_FOURIER_B_DEG: [f64; 6] = [
    -18.90366963121807,
    6.961511053354093,
    4.515603839707294,
    0.6410544770788544,
    0.7418431989414157,
    0.23751908938919908,
];

/// The fitted knee angle and its derivatives with respect to the cycle phase u (cycles):
/// `[g (deg), dg/du, d²g/du², d³g/du³]`.
pub(super) fn fit(u: f64) -> [f64; 4] {
    let mut out = [GAIT_FOURIER_A0_DEG, 0.0, 0.0, 0.0];
    for (k, (a, b)) in GAIT_FOURIER_A_DEG
        .iter()
        .zip(GAIT_FOURIER_B_DEG)
        .enumerate()
    {
        let w = TAU * (k + 1) as f64;
        let (s, c) = (w * u).sin_cos();
        let p = a * c + b * s; // the term
        let q = b * c - a * s; // its derivative / w
        out[0] += p;
        out[1] += w * q;
        out[2] -= w * w * p;
        out[3] -= w * w * w * q;
    }
    out
}

/// Minimum and maximum of the fitted curve over one cycle, deg (dense scan, then Newton on
/// dg/du = 0).
pub(super) fn fit_extremes() -> (f64, f64) {
    const N: usize = 2000;
    let (mut umin, mut umax) = (0.0, 0.0);
    let (mut gmin, mut gmax) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..N {
        let u = i as f64 / N as f64;
        let g = fit(u)[0];
        if g < gmin {
            (gmin, umin) = (g, u);
        }
        if g > gmax {
            (gmax, umax) = (g, u);
        }
    }
    let refine = |mut u: f64, fallback: f64| {
        for _ in 0..20 {
            let [_, d1, d2, _] = fit(u);
            if d2 == 0.0 {
                break;
            }
            u -= d1 / d2;
        }
        let g = fit(u)[0];
        // Keep the scanned value if Newton wandered off to another stationary point.
        if (g - fallback).abs() < 0.01 {
            g
        } else {
            fallback
        }
    };
    (refine(umin, gmin).min(gmin), refine(umax, gmax).max(gmax))
}
