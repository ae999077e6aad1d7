//! Wiring: plant state (simulation) → [`EncoderNode`] (backend, core) → `polyknee/encoder`.

use polyknee_common::msg::{RunControl, ServiceId};
use polyknee_common::profile::EncoderBackend as Backend;
use polyknee_common::topics;
use polyknee_runtime::runner::{self, OneInput, OneOutput};
use polyknee_runtime::service::{ServiceArgs, ServiceContext, ServiceError};

use crate::node::{EncoderNode, Source};

/// Runs the encoder service until STOP or a signal.
pub fn run(args: &ServiceArgs) -> Result<(), ServiceError> {
    let mut ctx = ServiceContext::open(ServiceId::Encoder, args)?;
    let source = open_backend(&ctx.profile)?;
    let mut node = EncoderNode::new(&ctx.profile, source)
        .map_err(|e| ServiceError::Model(format!("encoder: {e}")))?;
    // the simulated plant's state: the encoder's truth in simulation profiles
    let plant = ctx
        .domain
        .subscriber(&ctx.node, &topics::PLANT_STATE, topics::CONTROL_BUFFER)?;
    let encoder = ctx.domain.publisher(&ctx.node, &topics::ENCODER)?;
    let Some(start) = ctx.wait_for_start()? else {
        return Ok(());
    };
    tracing::info!("encoder: started ({})", mode_name(&start));
    let (inputs, mut outputs) = (OneInput(plant), OneOutput(encoder));
    runner::run(&mut ctx, &mut node, &inputs, &mut outputs, &start)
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
