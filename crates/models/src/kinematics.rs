//! Kinematics of the polycentric knee: paper §2, eq. 1–11, Table 1.
//!
//! Two independent maps, both free of I/O:
//! - [`FourBar`]: the four-bar linkage of eq. 1–7. The AMT203-V encoder sits on the rocker
//!   `a4` (angle θ4, pivot O_B); the coupler angle θ3 follows in closed form from eq. 3–6 and
//!   the knee angle is θp = θ3 + φ (eq. 7). [`FourBar::encoder_deg_from_knee_deg`] is the exact
//!   inverse, for the simulated encoder. The geometry ([`LinkageConfig`]) is ours: the paper
//!   gives no link lengths; `docs/KINEMATICS.md` says how it was chosen.
//! - [`rod`]: the rod-length polynomials of eq. 10 (knee → rod) and eq. 11 (rod → knee) with
//!   the coefficients of Table 1, the chain rule for the 1st–3rd derivatives, and an exact
//!   inverse of eq. 10.
//!
//! Angles are in degrees and lengths in millimetres at every public boundary (names say so);
//! radians are used inside only.
//!
//! Where to start: [`LinkageConfig::default`] → [`FourBar::new`] →
//! [`FourBar::knee_deg_from_encoder_deg`]; then [`rod::rod_mm_from_knee_deg`].

mod four_bar;
mod linkage;
pub mod rod;

#[cfg(test)]
mod tests;

pub use four_bar::FourBar;
pub use linkage::{Branch, GrashofClass, LinkageConfig};
pub use rod::{
    knee_deg_from_rod_mm, knee_deg_from_rod_mm_poly, knee_rate_from_rod_rate, rod_derivatives,
    rod_mm_from_knee_deg,
};

use crate::validate::ConfigError;

/// Why a four-bar could not be built or an angle could not be converted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// A field of the [`LinkageConfig`] is out of range (from [`LinkageConfig::validate`]).
    #[error("linkage configuration: {0}")]
    Config(#[from] ConfigError),
    /// An input angle is NaN or infinite.
    #[error("{what} angle is {value}, not a finite number; check the sensor or the reference")]
    NotFinite {
        /// Which input (`"encoder"` or `"knee"`).
        what: &'static str,
        /// The value given.
        value: f64,
    },
    /// The loop equation (eq. 1) has no real solution at this angle: A² + B² − C² < 0 in
    /// eq. 6 (or its counterpart in the inverse). The links cannot be assembled there.
    #[error(
        "the four-bar does not close at {what} {angle_deg:.4} deg (A²+B²−C² = {discriminant_mm4:.4e} mm⁴ < 0); \
         check ground_mm, input_mm, coupler_mm, rocker_mm and phi_deg"
    )]
    DoesNotClose {
        /// Which angle was given (`"encoder"` or `"knee"`).
        what: &'static str,
        /// The angle, deg.
        angle_deg: f64,
        /// The discriminant A² + B² − C² of eq. 6, mm⁴ (negative).
        discriminant_mm4: f64,
    },
    /// The coupler angle of this knee angle can be assembled, but only on the other branch of
    /// eq. 6 (the mirror assembly).
    #[error(
        "knee {knee_deg:.4} deg is reachable only on the other branch of eq. 6; switch `branch`"
    )]
    BranchMismatch {
        /// Knee angle, deg.
        knee_deg: f64,
    },
    /// Inside the covered knee range the linkage comes closer than allowed to a toggle
    /// position of the encoder rocker (input a2 and coupler a3 collinear), where θ4 stops while
    /// the knee still moves and eq. 6 loses precision.
    #[error(
        "knee {knee_deg:.4} deg is {margin_deg:.2} deg from a toggle position (a2 and a3 collinear), \
         less than min_toggle_margin_deg = {required_deg} deg; change the link lengths or phi_deg"
    )]
    NearToggle {
        /// Knee angle, deg.
        knee_deg: f64,
        /// Angle between the lines of a2 and a3 (folded to 0..=90), deg.
        margin_deg: f64,
        /// The configured minimum, deg.
        required_deg: f64,
    },
    /// Inside the covered knee range the rocker angle θ4 does not change monotonically (or
    /// jumps) with the knee angle, so one encoder reading would mean two knee angles.
    #[error(
        "the encoder angle is not monotonic in the knee angle near knee {knee_deg:.4} deg; \
         change the link lengths, phi_deg or the covered range"
    )]
    NotMonotonic {
        /// Knee angle, deg.
        knee_deg: f64,
    },
    /// An angle outside the range the linkage was validated for.
    #[error(
        "{what} angle {value_deg} deg is outside the covered range {min_deg:.4}..={max_deg:.4} deg"
    )]
    OutOfRange {
        /// Which input (`"encoder"` or `"knee"`).
        what: &'static str,
        /// The value given, deg (an encoder angle as given, before wrapping into 0..360).
        value_deg: f64,
        /// Lower end of the covered range, deg.
        min_deg: f64,
        /// Upper end of the covered range, deg.
        max_deg: f64,
    },
    /// The encoder angles of the covered knee range cross 0/360 deg, so the raw reading would
    /// jump inside the working range.
    #[error(
        "the encoder range {start_deg:.3}..{end_deg:.3} deg (before wrapping) crosses 0/360 deg; \
         change encoder_offset_deg so that the whole range lies inside 0..360 deg"
    )]
    EncoderRangeWraps {
        /// Encoder angle at the lower end of the covered knee range, unwrapped, deg.
        start_deg: f64,
        /// Encoder angle at the upper end of the covered knee range, unwrapped, deg.
        end_deg: f64,
    },
}
