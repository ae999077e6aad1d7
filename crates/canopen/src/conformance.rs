//! The behaviour every [`CanTransport`] must share, as a reusable suite.
//!
//! A transport implementation (memory, UDP cannelloni, SocketCAN in the motor service, a
//! fault-injecting wrapper without faults) passes when [`check_pair`] returns `Ok` for two
//! endpoints on one bus: nothing pending at start, frames delivered in order and unchanged, no
//! echo of a sender's own frames, and traffic in both directions. The suite returns the first
//! broken promise instead of panicking, so a caller can report it or skip a backend that is
//! absent on this machine.

use crate::frame::CanFrame;
use crate::transport::{CanError, CanTransport};

/// The first promise a transport pair broke.
#[derive(Debug, thiserror::Error)]
pub enum ConformanceError {
    /// The transport itself failed (open, send, receive).
    #[error("transport error during `{step}`: {source}")]
    Transport {
        /// The step of the suite.
        step: &'static str,
        /// What the transport reported.
        #[source]
        source: CanError,
    },
    /// A promise was broken: what was expected and what was seen.
    #[error("`{step}`: expected {expected}, saw {seen}")]
    Broken {
        /// The step of the suite.
        step: &'static str,
        /// What the suite expected.
        expected: String,
        /// What the transport delivered.
        seen: String,
    },
}

/// The frames the suite sends: an RPDO1, a SYNC (no data) and an SDO upload request.
pub fn suite_frames() -> [CanFrame; 3] {
    let frame = |id: u16, data: &[u8]| match CanFrame::new(id, data) {
        Ok(f) => f,
        // the ids and lengths above are valid by construction
        Err(_) => unreachable!("suite frame {id:#x} is valid"),
    };
    [
        frame(0x201, &[0x0F, 0, 0xE8, 3, 0, 0]),
        frame(0x080, &[]),
        frame(0x601, &[0x40, 0x41, 0x60, 0, 0, 0, 0, 0]),
    ]
}

/// Receives up to `n` frames, retrying a bounded number of times (a loopback datagram or a
/// virtual CAN frame is delivered when `send` returns on Linux; the bound guards a hang).
pub fn recv_n(
    t: &mut impl CanTransport,
    n: usize,
    step: &'static str,
) -> Result<Vec<CanFrame>, ConformanceError> {
    let mut out = Vec::new();
    for _ in 0..100_000 {
        if out.len() == n {
            break;
        }
        match t
            .recv()
            .map_err(|source| ConformanceError::Transport { step, source })?
        {
            Some(x) => out.push(x),
            None => std::thread::yield_now(),
        }
    }
    Ok(out)
}

fn expect_none(t: &mut impl CanTransport, step: &'static str) -> Result<(), ConformanceError> {
    match t
        .recv()
        .map_err(|source| ConformanceError::Transport { step, source })?
    {
        None => Ok(()),
        Some(f) => Err(ConformanceError::Broken {
            step,
            expected: "no frame".into(),
            seen: format!("{f:?}"),
        }),
    }
}

fn expect_frames(
    seen: Vec<CanFrame>,
    want: &[CanFrame],
    step: &'static str,
) -> Result<(), ConformanceError> {
    if seen == want {
        Ok(())
    } else {
        Err(ConformanceError::Broken {
            step,
            expected: format!("{want:?}"),
            seen: format!("{seen:?}"),
        })
    }
}

/// Runs the suite on two endpoints `a` and `b` of one bus (nothing else on it).
pub fn check_pair(
    a: &mut impl CanTransport,
    b: &mut impl CanTransport,
) -> Result<(), ConformanceError> {
    expect_none(a, "nothing pending at start")?;
    let frames = suite_frames();
    for x in &frames {
        a.send(x).map_err(|source| ConformanceError::Transport {
            step: "send three frames",
            source,
        })?;
    }
    expect_frames(
        recv_n(b, 3, "in order, unchanged")?,
        &frames,
        "in order, unchanged",
    )?;
    expect_none(b, "exactly three frames")?;
    expect_none(a, "no echo of own frames")?;
    b.send(&frames[1])
        .map_err(|source| ConformanceError::Transport {
            step: "send back",
            source,
        })?;
    expect_frames(
        recv_n(a, 1, "the other direction")?,
        &frames[1..2],
        "the other direction",
    )
}
