//! Smooth valve characteristics used by the plant (SI: Pa, m³/s, m³/(s·Pa)).
//!
//! Every valve is a conductance, never a switch, so that the right-hand side of the ODE is C¹
//! in the pressures and the fixed-step RK4 keeps its order (a kink at a cracking pressure would
//! cost accuracy every time a valve opens; a jump would cost stability).
//!
//! - A *check* or *relief* valve passes `G · ramp(Δp − crack)`, where `ramp` is the C¹
//!   "soft-plus" of [`smooth_ramp`]: zero below the cracking pressure, quadratic over a band of
//!   `valve_smoothing_bar`, then linear with slope `G` (the flow gain, mm³/s per bar of opening
//!   pressure). The linear gain also bounds the RK4 stiffness `β·h·G/V` (see
//!   [`super::HydraulicsConfig::validate`]).
//! - A *pilot-operated* check valve opens by the pressure of the **other** line; its opening
//!   `s ∈ [0, 1]` is a first-order lag (spool time constant) of [`smoothstep`] of the pilot
//!   pressure, and with it open the valve passes `G_pilot · s · (p_reservoir − p_line)` in either
//!   direction.

/// C¹ ramp: `0` for `u ≤ 0`, `u²/(2w)` for `0 < u < w`, `u − w/2` for `u ≥ w` (same unit as `u`).
pub fn smooth_ramp(u: f64, w: f64) -> f64 {
    if u <= 0.0 {
        0.0
    } else if u < w {
        u * u / (2.0 * w)
    } else {
        u - 0.5 * w
    }
}

/// C¹ step from 0 (`u ≤ 0`) to 1 (`u ≥ 1`): `3u² − 2u³` in between; slope at most 1.5.
pub fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// Check valve from the reservoir into a line, m³/s (≥ 0): opens when the line falls
/// `crack_pa` below the reservoir.
pub fn check_flow(g: f64, p_reservoir: f64, p_line: f64, crack_pa: f64, band_pa: f64) -> f64 {
    g * smooth_ramp(p_reservoir - crack_pa - p_line, band_pa)
}

/// Relief valve from a line to the reservoir, m³/s (≥ 0): cracks at `p_set` (gauge).
pub fn relief_flow(g: f64, p_line: f64, p_set: f64, band_pa: f64) -> f64 {
    g * smooth_ramp(p_line - p_set, band_pa)
}

/// Pilot-opened path of a pilot-operated check valve, m³/s into the line (negative = venting
/// the line to the reservoir). `opening` is the spool state in [0, 1].
pub fn pilot_flow(g: f64, opening: f64, p_reservoir: f64, p_line: f64) -> f64 {
    g * opening.clamp(0.0, 1.0) * (p_reservoir - p_line)
}

/// Target opening of a pilot-operated check valve for the pilot (other line) pressure:
/// starts to open at `p_reservoir + crack_pa`, fully open `band_pa` higher.
pub fn pilot_target(p_pilot: f64, p_reservoir: f64, crack_pa: f64, band_pa: f64) -> f64 {
    smoothstep((p_pilot - p_reservoir - crack_pa) / band_pa)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_is_continuous_with_continuous_slope() {
        let w = 0.2;
        assert_eq!(smooth_ramp(-1.0, w), 0.0);
        assert_eq!(smooth_ramp(0.0, w), 0.0);
        // value and slope match at u = w
        let below = smooth_ramp(w - 1e-9, w);
        let above = smooth_ramp(w + 1e-9, w);
        assert!((below - above).abs() < 1e-8);
        assert!((smooth_ramp(w, w) - w / 2.0).abs() < 1e-15);
        let slope = (smooth_ramp(w + 1e-6, w) - smooth_ramp(w - 1e-6, w)) / 2e-6;
        assert!((slope - 1.0).abs() < 1e-4);
        assert!((smooth_ramp(5.0, w) - 4.9).abs() < 1e-12);
    }

    #[test]
    fn smoothstep_limits() {
        assert_eq!(smoothstep(-3.0), 0.0);
        assert_eq!(smoothstep(0.5), 0.5);
        assert_eq!(smoothstep(7.0), 1.0);
    }

    #[test]
    fn valves_pass_flow_only_in_their_direction() {
        let g = 1.0;
        // line above reservoir: the make-up check is shut
        assert_eq!(check_flow(g, 2.0, 3.0, 0.3, 0.2), 0.0);
        // line well below: flow in
        assert!(check_flow(g, 2.0, 0.0, 0.3, 0.2) > 1.0);
        // below the relief setting: shut
        assert_eq!(relief_flow(g, 30.0, 35.0, 0.2), 0.0);
        assert!(relief_flow(g, 36.0, 35.0, 0.2) > 0.0);
        // an open pilot check vents a line that is above the reservoir
        assert!(pilot_flow(g, 1.0, 2.0, 5.0) < 0.0);
        assert_eq!(pilot_target(2.0, 2.0, 2.0, 2.0), 0.0);
        assert_eq!(pilot_target(10.0, 2.0, 2.0, 2.0), 1.0);
    }
}
