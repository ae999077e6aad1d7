//! Wiring: plant state (simulation) → [`EncoderNode`] (backend, core) → `polyknee/encoder`.

use polyknee_common::msg::{EncoderSample, PlantState, RunControl, ServiceId};
use polyknee_common::node::Node;
use polyknee_common::profile::EncoderBackend as Backend;
use polyknee_common::topics;
use polyknee_runtime::clock::now_ns;
use polyknee_runtime::ipc::{self, IpcError, PortListener};
use polyknee_runtime::runner::{self, Inputs, Outputs};
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use crate::node::{EncoderNode, Source};

/// The encoder's subscriber: the simulated plant's state (its truth in simulation profiles).
struct Subs {
    plant: ipc::Sub<PlantState>,
}

impl Inputs<EncoderNode> for Subs {
    fn take(&self, node: &mut EncoderNode) -> Result<(), IpcError> {
        self.plant.drain(|s| node.handle_input(s, now_ns()))?;
        Ok(())
    }
    fn awaited(&self) -> Vec<&dyn ipc::Awaited> {
        vec![&self.plant]
    }
    fn listeners(&self) -> Vec<&PortListener> {
        vec![self.plant.listener()]
    }
}

/// The encoder's publisher.
struct Pubs {
    encoder: ipc::Pub<EncoderSample>,
}

impl Outputs<EncoderNode> for Pubs {
    fn put(&mut self, s: EncoderSample) -> Result<(), IpcError> {
        self.encoder.publish(s)
    }
}

/// Runs the encoder service until STOP or a signal.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::Encoder, args)?;
    let source = open_backend(&ctx.profile)?;
    let mut node = EncoderNode::new(&ctx.profile, source)
        .map_err(|e| ServiceError::Model(format!("encoder: {e}")))?;
    let subs = Subs {
        plant: ctx
            .domain
            .subscriber(&ctx.node, &topics::PLANT_STATE, topics::CONTROL_BUFFER)?,
    };
    let mut pubs = Pubs {
        encoder: ctx.domain.publisher(&ctx.node, &topics::ENCODER)?,
    };
    let Some(start) = ctx.wait_for_start()? else {
        return Ok(());
    };
    tracing::info!("encoder: started ({})", mode_name(&start));
    runner::run(&mut ctx, &mut node, &subs, &mut pubs, &start)
}

/// The encoder backend of the profile: the model-level simulation, or the AMT203-V over the
/// virtual link to plant-sim or over spidev.
fn open_backend(p: &polyknee_common::profile::Profile) -> Result<Source, ServiceError> {
    use crate::amt203::{NoDelay, VirtualSpi};
    use crate::backend::Amt203Backend;
    use polyknee_common::profile::SpiLink;
    let e = &p.encoder;
    match p.services.encoder {
        Backend::Sim => Ok(Source::sim(p)),
        Backend::Amt203 => match e.link {
            SpiLink::Virtual => {
                let spi = VirtualSpi::from_config(&e.amt203)
                    .map_err(|err| ServiceError::Model(err.to_string()))?;
                let b = Amt203Backend::new(spi, NoDelay, &e.amt203);
                Ok(Source::Device(Box::new(b)))
            }
            SpiLink::Spidev => open_spidev(p),
        },
    }
}

#[cfg(feature = "spidev")]
fn open_spidev(p: &polyknee_common::profile::Profile) -> Result<Source, ServiceError> {
    use crate::amt203::StdDelay;
    use crate::backend::Amt203Backend;
    let e = &p.encoder;
    let spi = crate::amt203::open_spidev(&e.amt203)
        .map_err(|err| ServiceError::Model(err.to_string()))?;
    let b = Amt203Backend::new(spi, StdDelay, &e.amt203);
    Ok(Source::Device(Box::new(b)))
}

#[cfg(not(feature = "spidev"))]
fn open_spidev(_p: &polyknee_common::profile::Profile) -> Result<Source, ServiceError> {
    Err(ServiceError::Model(
        "encoder: this build has no spidev backend; rebuild polyknee-encoder with `--features spidev` (a default feature)".into(),
    ))
}

fn mode_name(r: &RunControl) -> &'static str {
    if r.lockstep == 1 {
        "lockstep"
    } else {
        "real time"
    }
}
