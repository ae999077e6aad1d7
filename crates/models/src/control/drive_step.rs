//! The observers' shared prediction step: the motor's second-order speed response to a held
//! command and the rod it drives, one RK4 substep, then the drive's speed and acceleration
//! limits.

use super::model::ControlModel;

/// The state the step advances: rod position, mm; motor speed, rpm; its rate, rpm/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct DriveState {
    /// Rod position, mm.
    pub x_mm: f64,
    /// Motor speed, rpm.
    pub w_rpm: f64,
    /// Motor acceleration, rpm/s.
    pub wd_rpm_s: f64,
}

/// One RK4 substep of `h_s` of (x, ω, ω̇) with the command `u_rpm` held; `gain(ω)` is the rod
/// speed per motor speed, mm/s per rpm (the model's, scaled as the observer learns it). Then
/// ω and ω̇ are limited to the drive's, and ω̇ zeroed where it would push ω past its limit.
pub(crate) fn drive_substep(
    m: &ControlModel,
    s: DriveState,
    h_s: f64,
    u_rpm: f64,
    gain: impl Fn(f64) -> f64,
) -> DriveState {
    let w2 = m.a1_per_s2();
    let c = m.a2_per_s();
    let deriv =
        |w: f64, wd: f64| -> (f64, f64, f64) { (gain(w) * w, wd, w2 * (u_rpm - w) - c * wd) };
    let h = h_s;
    let (w0, wd0) = (s.w_rpm, s.wd_rpm_s);
    let k1 = deriv(w0, wd0);
    let k2 = deriv(w0 + 0.5 * h * k1.1, wd0 + 0.5 * h * k1.2);
    let k3 = deriv(w0 + 0.5 * h * k2.1, wd0 + 0.5 * h * k2.2);
    let k4 = deriv(w0 + h * k3.1, wd0 + h * k3.2);
    let x = s.x_mm + h / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
    let w = w0 + h / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
    let wd = wd0 + h / 6.0 * (k1.2 + 2.0 * k2.2 + 2.0 * k3.2 + k4.2);
    let (amax, wmax) = (m.max_accel_rpm_s, m.max_speed_rpm);
    let mut out = DriveState {
        x_mm: x,
        w_rpm: w.clamp(-wmax, wmax),
        wd_rpm_s: wd.clamp(-amax, amax),
    };
    if w.abs() > wmax && w * out.wd_rpm_s > 0.0 {
        out.wd_rpm_s = 0.0;
    }
    out
}
