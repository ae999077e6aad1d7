//! `[supervisor]`: restart policy per service, limits and back-off.

use super::*;

/// When the supervisor restarts a service whose process ended during a run.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never: the run stops (every other service is stopped, the actuator holds).
    Never,
    /// When it died of a signal or exited with an error.
    #[default]
    OnFailure,
    /// Whenever it ended.
    Always,
}

/// `[supervisor]`: restart policy per service, limits and backoff.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Policy of polyknee-encoder.
    pub encoder: RestartPolicy,
    /// Policy of polyknee-motor.
    pub motor: RestartPolicy,
    /// Policy of polyknee-controller.
    pub controller: RestartPolicy,
    /// Policy of polyknee-planner.
    pub planner: RestartPolicy,
    /// Policy of polyknee-plant-sim.
    pub plant_sim: RestartPolicy,
    /// Policy of polyknee-recorder.
    pub recorder: RestartPolicy,
    /// Policy of polyknee-bridge (its death never disarms the graph; given up, the run goes on
    /// without it).
    pub bridge: RestartPolicy,
    /// At most this many restarts of one service within `window_s`; then the run stops.
    pub max_restarts: u64,
    /// Window of `max_restarts`, s.
    pub window_s: f64,
    /// Wait before the first restart, ms; doubles with every restart inside the window.
    pub backoff_ms: u64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            encoder: RestartPolicy::OnFailure,
            motor: RestartPolicy::OnFailure,
            controller: RestartPolicy::OnFailure,
            planner: RestartPolicy::OnFailure,
            plant_sim: RestartPolicy::OnFailure,
            recorder: RestartPolicy::OnFailure,
            bridge: RestartPolicy::OnFailure,
            max_restarts: 3,
            window_s: 60.0,
            backoff_ms: 50,
        }
    }
}

impl SupervisorConfig {
    /// The policy of `id`.
    pub fn policy(&self, id: crate::msg::ServiceId) -> RestartPolicy {
        use crate::msg::ServiceId::*;
        match id {
            Encoder => self.encoder,
            Motor => self.motor,
            Controller => self.controller,
            Planner => self.planner,
            PlantSim => self.plant_sim,
            Recorder => self.recorder,
            Bridge => self.bridge,
        }
    }

    pub(super) fn validate(&self, p: &str) -> Result<(), ConfigError> {
        check_range_u64(p, "max_restarts", self.max_restarts, 0, 1000, "")?;
        check_range(p, "window_s", self.window_s, 0.1, 86_400.0, "s")?;
        check_range_u64(p, "backoff_ms", self.backoff_ms, 0, 60_000, "ms")
    }
}
