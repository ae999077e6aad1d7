//! Wiring: `polyknee/motor/state` → [`PlantNode`] (physics, simulated devices) →
//! `polyknee/plant/state`.

use polyknee_common::msg::ServiceId;
use polyknee_common::topics;
use polyknee_runtime::runner::{self, OneInput, OneOutput};
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use crate::amt203_server::Amt203Server;
use crate::core::PlantSimCore;
use crate::node::{PlantDevices, PlantNode};
use crate::sim_drive::SimDrive;
use polyknee_drive::sensors::SimSensors;

/// The simulated devices at the hardware interfaces (profile `services.sim_epos4`,
/// `services.sim_amt203`).
#[derive(Default)]
pub struct Devices {
    /// The EPOS4 on the cannelloni link, and its position and torque sensors.
    pub drive: Option<(SimDrive, SimSensors)>,
    /// The AMT203-V on the virtual SPI link, and the device it serves.
    pub encoder: Option<(
        Amt203Server,
        std::sync::Arc<std::sync::Mutex<polyknee_common::amt203::Amt203Device>>,
    )>,
}

impl Devices {
    fn open(p: &polyknee_common::profile::Profile) -> Result<Self, ServiceError> {
        let mut d = Devices::default();
        if p.services.sim_epos4 {
            let drive = SimDrive::spawn(&p.sim_drive, &p.can.cannelloni, p.run.lockstep)
                .map_err(|e| ServiceError::Model(e.to_string()))?;
            d.drive = Some((drive, SimSensors::new(&p.sensing, p.run.seed)));
            tracing::info!(
                "plant-sim: simulated EPOS4 node {} on {}",
                p.sim_drive.node_id,
                p.can.cannelloni.peer_addr
            );
        }
        if p.services.sim_amt203 {
            let dev = std::sync::Arc::new(std::sync::Mutex::new(
                polyknee_common::amt203::Amt203Device::new(&p.sim_encoder),
            ));
            let server = Amt203Server::spawn_from_config(&p.encoder.amt203, dev.clone())
                .map_err(|e| ServiceError::Model(format!("plant-sim: simulated AMT203: {e}")))?;
            tracing::info!(
                "plant-sim: simulated AMT203-V on {}",
                p.encoder.amt203.virtual_addr
            );
            d.encoder = Some((server, dev));
        }
        Ok(d)
    }
}

impl PlantDevices for Devices {
    fn drive_command_rpm(&self) -> Option<f64> {
        self.drive.as_ref().map(|(d, _)| d.velocity_command_rpm())
    }

    fn set_virtual_time(&self, now_ns: u64) {
        if let Some((d, _)) = &self.drive {
            d.set_virtual_time(now_ns);
        }
    }

    fn update(&self, core: &mut PlantSimCore, state: &mut polyknee_common::msg::PlantState) {
        if let Some((_, dev)) = &self.encoder {
            dev.lock()
                .unwrap_or_else(|p| p.into_inner())
                .set_angle_deg(state.encoder_deg);
        }
        if let Some((drive, sensors)) = &self.drive {
            core.set_drive_state(drive.show_plant(sensors, state));
        }
    }
}

/// Runs the plant simulation until STOP or a signal.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::PlantSim, args)?;
    // a restarted plant-sim resumes the leg where the dead one left it (set by the supervisor)
    let resume_rod_mm = match std::env::var(RESUME_ROD_ENV) {
        Ok(v) => match v.trim().parse::<f64>() {
            Ok(r) if r.is_finite() => {
                tracing::warn!("plant-sim: restarted: resuming the leg at rod length {r:.3} mm");
                Some(r)
            }
            _ => {
                tracing::warn!(
                    "plant-sim: ignoring {RESUME_ROD_ENV}={v:?} (not a rod length in mm); starting at the reference's start angle"
                );
                None
            }
        },
        Err(_) => None,
    };
    let core = PlantSimCore::resumed(&ctx.profile, resume_rod_mm)
        .map_err(|e| ServiceError::Model(e.to_string()))?;
    let motor = ctx
        .domain
        .subscriber(&ctx.node, &topics::MOTOR_STATE, topics::CONTROL_BUFFER)?;
    let mut plant = ctx.domain.publisher(&ctx.node, &topics::PLANT_STATE)?;
    let devices = Devices::open(&ctx.profile)?;
    let mut node = PlantNode::new(&ctx.profile, core, devices);
    // the initial state, so that late subscribers (the encoder) see the leg at once
    plant.publish(node.initial_state())?;
    let Some(start) = ctx.wait_for_start()? else {
        return Ok(());
    };
    let (inputs, mut outputs) = (OneInput(motor), OneOutput(plant));
    runner::run(&mut ctx, &mut node, &inputs, &mut outputs, &start)
}

/// Environment variable with the rod length (mm) a restarted plant-sim resumes the leg at.
pub const RESUME_ROD_ENV: &str = "POLYKNEE_PLANT_RESUME_ROD_MM";
