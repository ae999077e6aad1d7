//! The one reference value of polyknee: what the planner generates, the controller tracks and
//! the `polyknee/reference` topic carries (`ReferenceSample` in `polyknee-common` is this value
//! with a header and the trajectory time, field for field, because a shared-memory payload
//! must be `#[repr(C)]` and derive iceoryx2's `ZeroCopySend`, which this I/O-free crate does
//! not link).

/// One reference instant: the knee angle and the rod length (eq. 10), each with its 1st–3rd
/// time derivatives. The control laws track the rod fields; the knee fields say what that
/// rod length means for the wearer.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    /// Knee angle, deg.
    pub knee_deg: f64,
    /// Knee angular velocity, deg/s.
    pub knee_deg_s: f64,
    /// Knee angular acceleration, deg/s².
    pub knee_deg_s2: f64,
    /// Knee angular jerk, deg/s³.
    pub knee_deg_s3: f64,
    /// Rod length x_d, mm (eq. 10).
    pub rod_mm: f64,
    /// Rod velocity ẋ_d, mm/s.
    pub rod_mm_s: f64,
    /// Rod acceleration ẍ_d, mm/s².
    pub rod_mm_s2: f64,
    /// Rod jerk x_d‴, mm/s³.
    pub rod_mm_s3: f64,
}

impl Reference {
    /// A reference at rest at `rod_mm` (every derivative 0), with the knee angle of that rod
    /// length (eq. 10 inverted; NaN where the rod length is outside the polynomial's range).
    pub fn rod_at_rest(rod_mm: f64) -> Self {
        Self {
            knee_deg: crate::kinematics::knee_deg_from_rod_mm(rod_mm),
            rod_mm,
            ..Self::default()
        }
    }

    /// Whether the four rod values, the ones a control law reads, are finite.
    pub fn rod_is_finite(&self) -> bool {
        self.rod_mm.is_finite()
            && self.rod_mm_s.is_finite()
            && self.rod_mm_s2.is_finite()
            && self.rod_mm_s3.is_finite()
    }
}
