//! Tick → reference sample. No I/O.

use polyknee_common::msg::{Header, ReferenceSample};
use polyknee_common::profile::Profile;
use polyknee_common::trajectory::Trajectory;
use polyknee_common::validate::ConfigError;

/// The planner's core: the trajectory sampled at tick × period.
#[derive(Debug, Clone)]
pub struct PlannerCore {
    trajectory: Trajectory,
    period_s: f64,
}

impl PlannerCore {
    /// Builds the trajectory of the profile's `[planner]`.
    pub fn new(profile: &Profile) -> Result<Self, ConfigError> {
        Ok(Self {
            trajectory: Trajectory::new(&profile.planner)?,
            period_s: profile.run.period_s(),
        })
    }

    /// The reference for `tick`.
    pub fn reference(&self, tick: u64) -> ReferenceSample {
        let t_s = tick as f64 * self.period_s;
        let r = self.trajectory.sample(t_s);
        let header = Header {
            tick,
            ..Header::default()
        };
        ReferenceSample::new(header, t_s, &r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_of_tick_k_is_the_trajectory_at_k_periods() {
        let p = Profile::default();
        let core = PlannerCore::new(&p).unwrap();
        let r0 = core.reference(0);
        assert_eq!(r0.header.tick, 0);
        assert!((r0.knee_deg - 10.0).abs() < 1e-12 && r0.knee_deg_s == 0.0);
        let r = core.reference(2500); // 5 s at 500 Hz: the sine's maximum
        assert!((r.t_s - 5.0).abs() < 1e-12);
        assert!((r.knee_deg - 70.0).abs() < 1e-9);
        assert!((r.rod_mm - 38.92).abs() < 0.01, "{}", r.rod_mm);
    }
}
