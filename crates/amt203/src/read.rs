//! The host side of the AMT203-V protocol as sans-IO state machines: [`PositionRead`] and
//! [`SetZero`]. Each exchanges one byte per chip-select cycle; the caller moves the bytes.
//!
//! Calling contract: `let mut mosi = m.start();` then, for each byte clocked out, feed the MISO
//! byte that came back during that same exchange to `on_miso`; on [`Next::Send`] exchange that
//! byte next; stop at [`Next::Done`] or an error. A sequence ends after at most
//! [`DRAIN_POLLS`]` + 1 + max_polls + 2` bytes, so a dead or busy encoder can never hang a loop.
//!
//! Both sequences first **drain** the output FIFO with [`NOP`]s until the encoder answers idle
//! ([`WAIT`]), so that a stale MSB/LSB is never mistaken for an echo (CUI AMT20 datasheet).

use std::fmt;

use super::codec::{Counts, FIFO_LEN, NOP, RD_POS, SET_ZERO, WAIT, ZERO_DONE};

/// Most [`NOP`]s sent to drain the FIFO before a command: 16 stale bytes, then idle.
pub const DRAIN_POLLS: u32 = FIFO_LEN as u32 + 1;

/// What the next exchange is, or the result of the sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Next<T = Counts> {
    /// Exchange this MOSI byte next (one chip-select cycle) and feed back its MISO byte.
    Send(u8),
    /// The sequence is complete.
    Done(T),
}

/// The bytes seen while draining, for the diagnosis of [`ReadError::NotIdle`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seen {
    /// Every byte was this value (0xFF: MISO floating high; 0x00: MISO held low).
    Every(u8),
    /// The bytes differed; the last one.
    Mixed {
        /// The last byte seen.
        last: u8,
    },
}

impl Seen {
    fn push(seen: Option<Self>, byte: u8) -> Self {
        match seen {
            None => Self::Every(byte),
            Some(Self::Every(b)) if b == byte => Self::Every(b),
            Some(_) => Self::Mixed { last: byte },
        }
    }
}

/// Where in a sequence an unexpected byte arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// During the command byte itself, which must come back idle after a drain.
    Command,
    /// While polling for the echo of `rd_pos` (only 0xA5 or 0x10 are valid).
    Echo,
    /// While polling for the set-zero confirmation (only 0xA5 or 0x80 are valid).
    ZeroConfirm,
}

impl fmt::Display for Phase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Command => "clocking in a command after the drain (expected idle 0xA5)",
            Self::Echo => "waiting for the echo of rd_pos (expected 0xA5 or 0x10)",
            Self::ZeroConfirm => "waiting for the set-zero confirmation (expected 0xA5 or 0x80)",
        })
    }
}

/// Why a read or set-zero sequence failed. Each is a protocol fault, not a bus error: the bytes
/// were exchanged but made no sense.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadError {
    /// The FIFO never drained to idle (0xA5) in `polls` NOPs: MISO stuck (0xFF unpowered or
    /// disconnected, 0x00 held low) or the bus is garbled.
    NotIdle {
        /// NOPs sent.
        polls: u32,
        /// What came back.
        seen: Seen,
    },
    /// Only 0xA5 for `polls` NOPs after `rd_pos`: the encoder is busy, starting up or failed.
    NoEcho {
        /// NOPs sent after the command.
        polls: u32,
    },
    /// Only 0xA5 for `polls` NOPs after `set_zero_point`: the EEPROM write never completed.
    ZeroNotConfirmed {
        /// NOPs sent after the command.
        polls: u32,
    },
    /// A byte that is not valid at this point of the sequence (desynchronised or noisy bus).
    Unexpected {
        /// The MISO byte.
        byte: u8,
        /// Where it arrived.
        phase: Phase,
    },
    /// The MSB after the echo had a non-zero upper nibble (framing error; no checksum exists).
    Framing {
        /// The MSB as received.
        msb: u8,
    },
    /// A byte was fed before `start()` or after the sequence ended (a driver bug).
    OutOfSequence,
}

fn stuck_hint(seen: Seen) -> String {
    match seen {
        Seen::Every(0xFF) => "every byte 0xFF: MISO floats high, the encoder is unpowered or \
             disconnected; check the 5 V supply and the MISO level shifter"
            .to_string(),
        Seen::Every(0x00) => "every byte 0x00: MISO is held low; check the MISO wiring and \
             level shifter and the 5 V supply"
            .to_string(),
        Seen::Every(b) => format!(
            "every byte 0x{b:02X}: the bus is stuck or garbled; check the wiring and lower \
             `speed_hz`"
        ),
        Seen::Mixed { last } => format!(
            "mixed bytes, last 0x{last:02X}: the bus is noisy; check the cable length and \
             shielding and lower `speed_hz`"
        ),
    }
}

impl fmt::Display for ReadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::NotIdle { polls, seen } => write!(
                f,
                "AMT203 never answered idle (0xA5) in {polls} drain polls ({})",
                stuck_hint(seen)
            ),
            Self::NoEcho { polls } => write!(
                f,
                "AMT203 gave no echo after {polls} polls (every byte 0xA5, busy): the encoder \
                 is still starting up (up to 200 ms after power-on) or has failed; check its \
                 5 V supply, keep the shaft still at power-on, or raise `max_polls`"
            ),
            Self::ZeroNotConfirmed { polls } => write!(
                f,
                "AMT203 did not confirm set-zero (0x80) after {polls} polls (every byte 0xA5): \
                 the EEPROM write did not finish; raise `zero_max_polls` or `zero_poll_gap_us`"
            ),
            Self::Unexpected { byte, phase } => write!(
                f,
                "AMT203 sent 0x{byte:02X} while {phase}: the bus is out of sync or noisy; check \
                 the wiring and lower `speed_hz`"
            ),
            Self::Framing { msb } => write!(
                f,
                "AMT203 position MSB 0x{msb:02X} has non-zero upper bits (framing error): bus \
                 noise or a byte slip; check the wiring and lower `speed_hz`"
            ),
            Self::OutOfSequence => write!(
                f,
                "AMT203 byte fed outside a sequence (before start or after the end): driver bug"
            ),
        }
    }
}

impl std::error::Error for ReadError {}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    NotStarted,
    Drain { polls: u32, seen: Option<Seen> },
    Command,
    Poll { polls: u32 },
    Msb,
    Lsb { msb: u8 },
    Finished,
}

/// The drain → command → poll core shared by both sequences.
#[derive(Debug, Clone, Copy)]
struct Sequence {
    command: u8,
    max_polls: u32,
    state: State,
}

/// What the shared core decided for one MISO byte.
enum Step {
    Send(u8),
    /// A non-WAIT byte during the poll phase: the sequence-specific part decides.
    Polled(u8),
}

impl Sequence {
    fn new(command: u8, max_polls: u32) -> Self {
        Self {
            command,
            max_polls: max_polls.max(1),
            state: State::NotStarted,
        }
    }

    fn start(&mut self) -> u8 {
        self.state = State::Drain {
            polls: 1,
            seen: None,
        };
        NOP
    }

    fn fail(&mut self, e: ReadError) -> Result<Step, ReadError> {
        self.state = State::Finished;
        Err(e)
    }

    fn on_miso(&mut self, miso: u8) -> Result<Step, ReadError> {
        match self.state {
            State::Drain { polls, seen } => {
                if miso == WAIT {
                    self.state = State::Command;
                    return Ok(Step::Send(self.command));
                }
                let seen = Seen::push(seen, miso);
                if polls >= DRAIN_POLLS {
                    return self.fail(ReadError::NotIdle { polls, seen });
                }
                self.state = State::Drain {
                    polls: polls + 1,
                    seen: Some(seen),
                };
                Ok(Step::Send(NOP))
            }
            // the reply to the command byte was clocked out before the command arrived: after a
            // drain it must be idle
            State::Command if miso == WAIT => {
                self.state = State::Poll { polls: 1 };
                Ok(Step::Send(NOP))
            }
            State::Command => self.fail(ReadError::Unexpected {
                byte: miso,
                phase: Phase::Command,
            }),
            State::Poll { polls } if miso == WAIT => {
                if polls >= self.max_polls {
                    let e = if self.command == SET_ZERO {
                        ReadError::ZeroNotConfirmed { polls }
                    } else {
                        ReadError::NoEcho { polls }
                    };
                    return self.fail(e);
                }
                self.state = State::Poll { polls: polls + 1 };
                Ok(Step::Send(NOP))
            }
            State::Poll { .. } => Ok(Step::Polled(miso)),
            State::NotStarted | State::Finished | State::Msb | State::Lsb { .. } => {
                self.fail(ReadError::OutOfSequence)
            }
        }
    }
}

/// One position read: drain, `rd_pos`, bounded polls on 0xA5, echo 0x10, MSB, LSB.
///
/// ```text
/// MOSI 0x00 → MISO 0xA5      drain (repeats while stale bytes come out, ≤ 17)
/// MOSI 0x10 → MISO 0xA5      the command; its reply must be idle
/// MOSI 0x00 → MISO 0xA5      0…max_polls−1 waits
/// MOSI 0x00 → MISO 0x10      echo: data ready
/// MOSI 0x00 → MISO MSB       bits 11..8 (upper nibble must be 0)
/// MOSI 0x00 → MISO LSB       bits 7..0  → Done(Counts)
/// ```
/// `Done` is only ever returned for the two bytes that followed an echo of `rd_pos`.
#[derive(Debug, Clone, Copy)]
pub struct PositionRead {
    seq: Sequence,
}

impl PositionRead {
    /// A read that gives up after `max_polls` NOPs without echo (at least 1).
    pub fn new(max_polls: u32) -> Self {
        Self {
            seq: Sequence::new(RD_POS, max_polls),
        }
    }

    /// Begins (or restarts) the sequence; returns the first MOSI byte.
    pub fn start(&mut self) -> u8 {
        self.seq.start()
    }

    /// Feeds the MISO byte of the last exchange.
    pub fn on_miso(&mut self, miso: u8) -> Result<Next<Counts>, ReadError> {
        match self.seq.state {
            State::Msb => {
                let r = Counts::from_bytes(miso, 0);
                if let Err(e) = r {
                    self.seq.state = State::Finished;
                    return Err(e);
                }
                self.seq.state = State::Lsb { msb: miso };
                return Ok(Next::Send(NOP));
            }
            State::Lsb { msb } => {
                self.seq.state = State::Finished;
                return Counts::from_bytes(msb, miso).map(Next::Done);
            }
            _ => {}
        }
        match self.seq.on_miso(miso)? {
            Step::Send(b) => Ok(Next::Send(b)),
            Step::Polled(RD_POS) => {
                self.seq.state = State::Msb;
                Ok(Next::Send(NOP))
            }
            Step::Polled(byte) => {
                self.seq.state = State::Finished;
                Err(ReadError::Unexpected {
                    byte,
                    phase: Phase::Echo,
                })
            }
        }
    }
}

/// Set-zero: drain, `set_zero_point`, bounded polls on 0xA5 until 0x80.
///
/// ```text
/// MOSI 0x00 → MISO 0xA5      drain
/// MOSI 0x70 → MISO 0xA5      the command
/// MOSI 0x00 → MISO 0xA5 …    EEPROM write in progress (poll ~2 ms apart, ≤ 20)
/// MOSI 0x00 → MISO 0x80      stored → Done(())
/// ```
/// The new zero takes effect only after the encoder is power-cycled (datasheet); zero only while
/// stationary, and not on every boot (EEPROM endurance).
#[derive(Debug, Clone, Copy)]
pub struct SetZero {
    seq: Sequence,
}

impl SetZero {
    /// A set-zero that gives up after `max_polls` NOPs without 0x80 (at least 1).
    pub fn new(max_polls: u32) -> Self {
        Self {
            seq: Sequence::new(SET_ZERO, max_polls),
        }
    }

    /// Begins (or restarts) the sequence; returns the first MOSI byte.
    pub fn start(&mut self) -> u8 {
        self.seq.start()
    }

    /// True while the next exchange is a poll for the confirmation (the driver waits
    /// `zero_poll_gap_us` between those, not the short inter-byte gap).
    pub fn is_polling(&self) -> bool {
        matches!(self.seq.state, State::Poll { .. })
    }

    /// Feeds the MISO byte of the last exchange.
    pub fn on_miso(&mut self, miso: u8) -> Result<Next<()>, ReadError> {
        match self.seq.on_miso(miso)? {
            Step::Send(b) => Ok(Next::Send(b)),
            Step::Polled(ZERO_DONE) => {
                self.seq.state = State::Finished;
                Ok(Next::Done(()))
            }
            Step::Polled(byte) => {
                self.seq.state = State::Finished;
                Err(ReadError::Unexpected {
                    byte,
                    phase: Phase::ZeroConfirm,
                })
            }
        }
    }
}

#[cfg(test)]
#[path = "read_tests.rs"]
mod tests;
