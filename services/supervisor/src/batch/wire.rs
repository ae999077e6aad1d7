//! The devices of a sim-wire profile in one thread: the EPOS4 driver and the simulated EPOS4 on
//! an in-process CAN bus, the AMT203-V driver and the simulated AMT203-V on an in-process SPI
//! link. The drive serves whenever its host waits on the link, so host and drive take their
//! turns in the lockstep chain's order; no sockets, no threads.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Duration;

use polyknee_common::amt203::Amt203Device;
use polyknee_common::canopen::transport::{MemoryBus, MemoryEndpoint};
use polyknee_common::canopen::{CanError, CanFrame, CanTransport};
use polyknee_common::msg::PlantState;
use polyknee_common::profile::{EncoderBackend, MotorBackend, Profile, SpiLink};
use polyknee_drive::sensors::SimSensors;
use polyknee_encoder::amt203::{NoDelay, SharedSimSpi};
use polyknee_encoder::backend::Amt203Backend;
use polyknee_encoder::node::Source;
use polyknee_motor::epos4::{CanLink, Epos4};
use polyknee_plant_sim::core::PlantSimCore;
use polyknee_plant_sim::node::PlantDevices;
use polyknee_plant_sim::sim_drive::LoopDrive;

use super::BatchError;

/// The host's end of the in-process CAN bus; waiting on it lets the drive serve.
pub struct WireLink {
    bus: MemoryEndpoint,
    drive: Rc<RefCell<LoopDrive>>,
}

impl CanTransport for WireLink {
    fn send(&mut self, frame: &CanFrame) -> Result<(), CanError> {
        self.bus.send(frame)
    }
    fn recv(&mut self) -> Result<Option<CanFrame>, CanError> {
        self.bus.recv()
    }
}

impl CanLink for WireLink {
    fn wait(&self, _timeout: Duration) {
        self.drive.borrow_mut().serve();
    }
}

/// The simulated devices plant-sim's node drives in a batch run.
#[derive(Default)]
pub struct Devices {
    drive: Option<(Rc<RefCell<LoopDrive>>, SimSensors)>,
    encoder: Option<Rc<RefCell<Amt203Device>>>,
}

impl PlantDevices for Devices {
    fn drive_command_rpm(&self) -> Option<f64> {
        self.drive
            .as_ref()
            .map(|(d, _)| d.borrow().velocity_command_rpm())
    }

    fn set_virtual_time(&self, now_ns: u64) {
        if let Some((d, _)) = &self.drive {
            d.borrow_mut().set_virtual_time(now_ns);
        }
    }

    fn update(&self, core: &mut PlantSimCore, state: &mut PlantState) {
        if let Some(dev) = &self.encoder {
            dev.borrow_mut().set_angle_deg(state.encoder_deg);
        }
        if let Some((d, sensors)) = &self.drive {
            core.set_drive_state(d.borrow_mut().show_plant(sensors, state));
        }
    }
}

/// The encoder's source of `profile` and the simulated AMT203-V it reads, if any.
pub fn encoder(profile: &Profile, devices: &mut Devices) -> Result<Source, BatchError> {
    let e = &profile.encoder;
    match profile.services.encoder {
        EncoderBackend::Sim => Ok(Source::sim(profile)),
        EncoderBackend::Amt203 if profile.services.sim_amt203 && e.link == SpiLink::Virtual => {
            let dev = Rc::new(RefCell::new(Amt203Device::new(&profile.sim_encoder)));
            devices.encoder = Some(dev.clone());
            let spi = SharedSimSpi::new(dev);
            Ok(Source::Device(Box::new(Amt203Backend::new(
                spi, NoDelay, &e.amt203,
            ))))
        }
        EncoderBackend::Amt203 => Err(BatchError::Hardware(
            "services.encoder = \"amt203\" reads a real AMT203-V: batch runs simulated devices only; set services.sim_amt203 = true with encoder.link = \"virtual\", or use `polyknee run`".into(),
        )),
    }
}

/// The EPOS4 driver connected to the simulated drive on an in-process bus, the drive kept in
/// `devices`.
pub fn epos4(profile: &Profile, devices: &mut Devices) -> Result<Epos4<WireLink>, BatchError> {
    if profile.services.motor != MotorBackend::Epos4 || !profile.services.sim_epos4 {
        return Err(BatchError::Hardware(
            "services.motor = \"epos4\" drives a real EPOS4: batch runs simulated devices only; set services.sim_epos4 = true, or use `polyknee run`".into(),
        ));
    }
    let bus = MemoryBus::new();
    let drive = LoopDrive::new(&profile.sim_drive, bus.endpoint())
        .map_err(|e| BatchError::Drive(e.to_string()))?;
    let drive = Rc::new(RefCell::new(drive));
    // its boot-up goes out before the host is on the bus, as a drive powered before the
    // motor service starts
    drive.borrow_mut().serve();
    devices.drive = Some((
        drive.clone(),
        SimSensors::new(&profile.sensing, profile.run.seed),
    ));
    let cfg = polyknee_motor::epos4::drive_config(profile)
        .map_err(|e| BatchError::Drive(e.to_string()))?;
    let link = WireLink {
        bus: bus.endpoint(),
        drive,
    };
    Epos4::connect(
        &cfg,
        &profile.sensing,
        link,
        profile.run.period_ns(),
        Duration::from_secs(10),
    )
    .map_err(|e| BatchError::Drive(e.to_string()))
}
