//! NMT commands, heartbeat / boot-up and SYNC (CiA 301).

use super::frame::CobFunction;
use super::frame::{CanFrame, DecodeError, NMT_COB_ID, NodeId, SYNC_COB_ID, classify, expect};

/// NMT command specifiers (CiA 301; EPOS4 Comm. Guide Table 3-12).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtCommandSpecifier {
    /// 0x01: start remote node → Operational.
    Start,
    /// 0x02: stop remote node → Stopped (only NMT and heartbeat).
    Stop,
    /// 0x80: enter Pre-operational (SDO, no PDO).
    EnterPreOperational,
    /// 0x81: reset node (full software reset; unsaved parameters are lost).
    ResetNode,
    /// 0x82: reset communication (communication objects 0x1000–0x1FFF back to the saved
    /// values, then boot-up; the CiA 402 state is untouched).
    ResetCommunication,
}

impl NmtCommandSpecifier {
    /// The command byte.
    pub const fn code(self) -> u8 {
        match self {
            Self::Start => 0x01,
            Self::Stop => 0x02,
            Self::EnterPreOperational => 0x80,
            Self::ResetNode => 0x81,
            Self::ResetCommunication => 0x82,
        }
    }

    /// The specifier for a command byte, if defined.
    pub const fn from_code(b: u8) -> Option<Self> {
        match b {
            0x01 => Some(Self::Start),
            0x02 => Some(Self::Stop),
            0x80 => Some(Self::EnterPreOperational),
            0x81 => Some(Self::ResetNode),
            0x82 => Some(Self::ResetCommunication),
            _ => None,
        }
    }
}

/// `000#cs nn`: an NMT command for node `nn` (0 = all nodes), DLC 2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct NmtCommand {
    /// What to do.
    pub command: NmtCommandSpecifier,
    /// Target node-ID, 0 = all nodes, else 1..=127.
    pub node: u8,
}

impl NmtCommand {
    /// A command for one node.
    pub fn to(command: NmtCommandSpecifier, node: NodeId) -> Self {
        Self {
            command,
            node: node.get(),
        }
    }

    /// Decodes `000#cs nn`.
    pub fn parse(frame: &CanFrame) -> Result<Self, DecodeError> {
        const WHAT: &str = "NMT command";
        expect(frame, NMT_COB_ID, 2, WHAT, "2")?;
        let d = frame.data();
        let command = NmtCommandSpecifier::from_code(d[0]).ok_or(DecodeError::BadField {
            id: frame.id(),
            what: WHAT,
            field: "command specifier",
            value: u32::from(d[0]),
        })?;
        if d[1] > 127 {
            return Err(DecodeError::BadField {
                id: frame.id(),
                what: WHAT,
                field: "node-ID",
                value: u32::from(d[1]),
            });
        }
        Ok(Self {
            command,
            node: d[1],
        })
    }

    /// Encodes `000#cs nn`.
    pub fn emit(&self) -> CanFrame {
        CanFrame::from_parts(
            NMT_COB_ID,
            2,
            [self.command.code(), self.node & 0x7F, 0, 0, 0, 0, 0, 0],
        )
    }

    /// True if the command is for `node` (or for all nodes).
    pub fn addresses(&self, node: NodeId) -> bool {
        self.node == 0 || self.node == node.get()
    }
}

/// The NMT state byte of a heartbeat (CiA 301).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtState {
    /// 0x00: boot-up message (sent once after initialisation).
    BootUp,
    /// 0x04: Stopped.
    Stopped,
    /// 0x05: Operational.
    Operational,
    /// 0x7F: Pre-operational.
    PreOperational,
}

impl NmtState {
    /// The state byte.
    pub const fn code(self) -> u8 {
        match self {
            Self::BootUp => 0x00,
            Self::Stopped => 0x04,
            Self::Operational => 0x05,
            Self::PreOperational => 0x7F,
        }
    }

    /// The state for a byte, if defined (bit 7, the node-guarding toggle, must be 0).
    pub const fn from_code(b: u8) -> Option<Self> {
        match b {
            0x00 => Some(Self::BootUp),
            0x04 => Some(Self::Stopped),
            0x05 => Some(Self::Operational),
            0x7F => Some(Self::PreOperational),
            _ => None,
        }
    }
}

/// `700+n#ss`: heartbeat (or boot-up when `state` is [`NmtState::BootUp`]), DLC 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Heartbeat {
    /// The producer.
    pub node: NodeId,
    /// Its NMT state.
    pub state: NmtState,
}

impl Heartbeat {
    /// Decodes `700+n#ss` for any node.
    pub fn parse(frame: &CanFrame) -> Result<Self, DecodeError> {
        const WHAT: &str = "heartbeat";
        let CobFunction::Heartbeat(node) = classify(frame.id()) else {
            return Err(DecodeError::WrongId {
                id: frame.id(),
                what: WHAT,
            });
        };
        expect(frame, node.heartbeat(), 1, WHAT, "1")?;
        let b = frame.data()[0];
        let state = NmtState::from_code(b).ok_or(DecodeError::BadField {
            id: frame.id(),
            what: WHAT,
            field: "NMT state",
            value: u32::from(b),
        })?;
        Ok(Self { node, state })
    }

    /// Encodes `700+n#ss`.
    pub fn emit(&self) -> CanFrame {
        CanFrame::from_parts(
            self.node.heartbeat(),
            1,
            [self.state.code(), 0, 0, 0, 0, 0, 0, 0],
        )
    }
}

/// `080#` (or `080#cc` with a counter). EPOS4 has no 0x1019, so the host sends no counter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Sync {
    /// The SYNC counter 1..=240, if the producer uses one.
    pub counter: Option<u8>,
}

impl Sync {
    /// Decodes `080#` or `080#cc`.
    pub fn parse(frame: &CanFrame) -> Result<Self, DecodeError> {
        const WHAT: &str = "SYNC";
        if frame.id() != SYNC_COB_ID {
            return Err(DecodeError::WrongId {
                id: frame.id(),
                what: WHAT,
            });
        }
        match frame.data() {
            [] => Ok(Self { counter: None }),
            [c] => Ok(Self { counter: Some(*c) }),
            _ => Err(DecodeError::WrongLength {
                id: frame.id(),
                what: WHAT,
                got: frame.len(),
                expected: "0 or 1",
            }),
        }
    }

    /// Encodes `080#` or `080#cc`.
    pub fn emit(&self) -> CanFrame {
        match self.counter {
            None => CanFrame::from_parts(SYNC_COB_ID, 0, [0; 8]),
            Some(c) => CanFrame::from_parts(SYNC_COB_ID, 1, [c, 0, 0, 0, 0, 0, 0, 0]),
        }
    }
}
