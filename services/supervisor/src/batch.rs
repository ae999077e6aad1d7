//! All five cores closed in one loop, no processes and no IPC: exactly the lockstep chain
//! (plant → encoder → planner → controller → motor → plant), so a batch run and a multi-process
//! lockstep run of the same profile give the same rows. Used for tests, sweeps and convergence.
//!
//! Injected faults (`--inject`) go through the same [`FaultInjector`]s as in the encoder and
//! controller services, at the same points: the encoder's raw counts before conversion, the
//! controller's command before the motor.

use polyknee_common::inject::FaultInjector;
use polyknee_common::msg::ServiceId;
use polyknee_common::profile::Profile;
use polyknee_controller::core::ControllerCore;
use polyknee_encoder::backend::{EncoderBackend, SimEncoder};
use polyknee_encoder::core::EncoderCore;
use polyknee_motor::backend::SimMotor;
use polyknee_motor::core::MotorCore;
use polyknee_planner::core::PlannerCore;
use polyknee_plant_sim::core::PlantSimCore;

use crate::record::Row;

/// A profile one of the five cores cannot be built from.
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    /// The plant (kinematics, planner start angle, hydraulics).
    #[error(transparent)]
    Plant(#[from] polyknee_plant_sim::core::PlantSimError),
    /// The encoder core.
    #[error("encoder: {0}")]
    Encoder(#[from] polyknee_encoder::core::EncoderCoreError),
    /// The planner core.
    #[error("planner: {0}")]
    Planner(#[source] polyknee_common::validate::ConfigError),
    /// The controller core.
    #[error("controller: {0}")]
    Controller(#[source] polyknee_common::validate::ConfigError),
}

/// Runs `profile` for `profile.run.duration_s` in one process; one row per control period.
pub fn run_batch(profile: &Profile) -> Result<Vec<Row>, BatchError> {
    let period_s = profile.run.period_s();
    let end_tick = profile.run.end_tick();
    let mut plant = PlantSimCore::new(profile)?;
    let mut enc_core = EncoderCore::new(profile)?;
    let mut sim_enc = SimEncoder::new(
        profile.encoder.counts_per_turn as u32,
        profile.encoder.noise_counts,
        profile.run.seed,
    );
    let planner = PlannerCore::new(profile).map_err(BatchError::Planner)?;
    let mut ctl = ControllerCore::new(profile).map_err(BatchError::Controller)?;
    let mut motor = MotorCore::new(
        SimMotor::new(&profile.motor, profile.hydraulics.step_us * 1e-6),
        &profile.safety,
    );
    let mut enc_faults = FaultInjector::for_service(profile, ServiceId::Encoder);
    let mut ctl_faults = FaultInjector::for_service(profile, ServiceId::Controller);
    let mut rows = Vec::with_capacity(end_tick as usize + 1);
    let mut state = plant.state(0);
    for k in 0..=end_tick {
        sim_enc.set_truth(state.encoder_deg);
        let counts = sim_enc.read_counts().ok();
        let enc = enc_core.convert(k, counts.map(|c| enc_faults.counts(k, c).0));
        let r = planner.reference(k);
        let (mut cmd, st) = ctl.step(&enc, &r);
        ctl_faults.command(k, &mut cmd);
        // (the motor state of this period reaches the controller before the next step, as
        // in the graph)
        let ms = motor.period(
            k,
            k * profile.run.period_ns(),
            Some(&cmd),
            (enc.status == polyknee_common::msg::encoder_status::OK).then_some(enc.knee_deg),
            period_s,
        );
        ctl.on_motor_state(&ms);
        rows.push(Row::from_samples(
            k as f64 * period_s,
            &enc,
            &r,
            &st,
            Some(&ms),
            Some(&state),
        ));
        if k < end_tick {
            plant.advance(period_s, ms.speed_start_rpm, ms.speed_rpm);
            state = plant.state(k + 1);
        }
    }
    Ok(rows)
}
