//! EMCY messages and the EPOS4 device error codes (CiA 301; EPOS4 Firmware Specification
//! ch. 7 as transcribed by Imcab/EposLib `Errors.cpp`).

use super::frame::{CanFrame, CobFunction, DecodeError, NodeId, classify, expect};

/// Bits of the error register (0x1001), byte 2 of an EMCY.
pub mod error_register {
    /// Generic error (set whenever any error is present).
    pub const GENERIC: u8 = 0x01;
    /// Current.
    pub const CURRENT: u8 = 0x02;
    /// Voltage.
    pub const VOLTAGE: u8 = 0x04;
    /// Temperature.
    pub const TEMPERATURE: u8 = 0x08;
    /// Communication error (overrun, error state, heartbeat).
    pub const COMMUNICATION: u8 = 0x10;
    /// Device-profile specific.
    pub const DEVICE_PROFILE: u8 = 0x20;
    /// Manufacturer specific (maxon: "motion error").
    pub const MANUFACTURER: u8 = 0x80;
}

/// EPOS4 error codes the host and the simulated drive name (0x603F, EMCY bytes 0–1).
pub mod codes {
    /// No error / error reset.
    pub const NO_ERROR: u16 = 0x0000;
    /// Generic error.
    pub const GENERIC: u16 = 0x1000;
    /// Overcurrent.
    pub const OVERCURRENT: u16 = 0x2310;
    /// Overvoltage.
    pub const OVERVOLTAGE: u16 = 0x3210;
    /// Undervoltage.
    pub const UNDERVOLTAGE: u16 = 0x3220;
    /// CAN passive mode.
    pub const CAN_PASSIVE: u16 = 0x8120;
    /// CAN heartbeat error (heartbeat consumer timeout).
    pub const HEARTBEAT: u16 = 0x8130;
    /// CAN PDO length error (RPDO too short).
    pub const PDO_LENGTH: u16 = 0x8210;
    /// RPDO timeout in a cyclic mode (no PDO within 0x60C2).
    pub const RPDO_TIMEOUT: u16 = 0x8250;
    /// Following error.
    pub const FOLLOWING: u16 = 0x8611;
    /// Software position limit.
    pub const SOFTWARE_POSITION_LIMIT: u16 = 0x8A82;
    /// System overloaded (warning only).
    pub const SYSTEM_OVERLOADED: u16 = 0xFF01;
}

/// `080+n#` EMCY, DLC 8: error code u16 LE, error register, 5 manufacturer bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Emcy {
    /// The producer.
    pub node: NodeId,
    /// Error code (0x0000 = error reset).
    pub error_code: u16,
    /// Error register 0x1001 ([`error_register`] bits).
    pub error_register: u8,
    /// Manufacturer-specific bytes 3–7 (0 in the EPOS4 examples).
    pub vendor: [u8; 5],
}

impl Emcy {
    /// Decodes `080+n#` with DLC 8 for any node.
    pub fn parse(frame: &CanFrame) -> Result<Self, DecodeError> {
        const WHAT: &str = "EMCY";
        let CobFunction::Emcy(node) = classify(frame.id()) else {
            return Err(DecodeError::WrongId {
                id: frame.id(),
                what: WHAT,
            });
        };
        expect(frame, node.emcy(), 8, WHAT, "8")?;
        let d = frame.raw_data();
        Ok(Self {
            node,
            error_code: u16::from_le_bytes([d[0], d[1]]),
            error_register: d[2],
            vendor: [d[3], d[4], d[5], d[6], d[7]],
        })
    }

    /// Encodes `080+n#` with DLC 8.
    pub fn emit(&self) -> CanFrame {
        let c = self.error_code.to_le_bytes();
        let v = self.vendor;
        CanFrame::from_parts(
            self.node.emcy(),
            8,
            [
                c[0],
                c[1],
                self.error_register,
                v[0],
                v[1],
                v[2],
                v[3],
                v[4],
            ],
        )
    }

    /// Readable text of the error code ([`describe`]).
    pub fn text(&self) -> &'static str {
        describe(self.error_code)
    }
}

/// Readable text for an EPOS4 device error code (EPOS4 Firmware Specification, device errors).
pub fn describe(code: u16) -> &'static str {
    match code {
        0x0000 => "no error (error reset)",
        0x1000 => "generic error",
        0x2310 => "overcurrent",
        0x2320 => "power stage protection",
        0x3210 => "overvoltage",
        0x3220 => "undervoltage",
        0x4210 => "power stage thermal overload",
        0x4380 => "motor thermal overload",
        0x5113 => "logic supply voltage too low",
        0x6320 => "software parameter error",
        0x7320 => "position sensor error",
        0x7380..=0x7392 => "position/Hall/SSI sensor error",
        0x8110 => "CAN overrun (object lost)",
        0x8111 => "CAN overrun",
        0x8120 => "CAN passive mode",
        0x8130 => "CAN heartbeat error (heartbeat consumer or life guarding timeout)",
        0x8150 => "CAN PDO COB-ID collision",
        0x81FD => "CAN bus off",
        0x81FE => "CAN Rx queue overflow",
        0x81FF => "CAN Tx queue overflow",
        0x8210 => "CAN PDO length error (RPDO too short)",
        0x8250 => "RPDO timeout (no PDO within the interpolation time period 0x60C2)",
        0x8611 => "following error",
        0x8A80 => "negative limit switch",
        0x8A81 => "positive limit switch",
        0x8A82 => "software position limit",
        0x8A88 | 0x8A8B => "STO error",
        0xFF01 => "system overloaded (warning only)",
        0xFF02 => "watchdog reset",
        0xFF10 => "controller gain error",
        _ => "unknown error code (see the EPOS4 Firmware Specification, chapter 7)",
    }
}

/// How the drive reacts to a device error (the "Reaction" column of the EPOS4 Firmware Specification's device errors).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorReaction {
    /// Power stage off at once ("device disabled"), then Fault.
    Disable,
    /// The fault reaction of 0x605E, then Fault.
    FaultReactionOption,
    /// The abort-connection reaction of 0x6007 (communication errors).
    AbortConnectionOption,
    /// A warning: EMCY and statusword bit 7, no state change.
    Warning,
}

/// The reaction class of an EPOS4 error code (unknown codes: [`ErrorReaction::Disable`]).
pub fn reaction(code: u16) -> ErrorReaction {
    match code {
        0x6320 | 0x8611 | 0x8A80..=0x8A82 | 0xFF10 => ErrorReaction::FaultReactionOption,
        0x8110..=0x81FF | 0x8210 | 0x8250 => ErrorReaction::AbortConnectionOption,
        0xFF01 => ErrorReaction::Warning,
        _ => ErrorReaction::Disable,
    }
}

/// True for the errors whose fault reset is ignored until an NMT Reset Communication
/// (0x8120 CAN passive, 0x8130 heartbeat; CiA 301, [S, V]).
pub fn needs_reset_communication(code: u16) -> bool {
    matches!(code, 0x8120 | 0x8130)
}

/// The error register (0x1001) the drive shows for `code`: generic plus the class bit.
pub fn register_for(code: u16) -> u8 {
    use error_register as r;
    let class = match code >> 12 {
        0x0 if code == 0 => return 0,
        0x2 => r::CURRENT,
        0x3 | 0x5 => r::VOLTAGE,
        0x4 => r::TEMPERATURE,
        0x6 => r::DEVICE_PROFILE,
        0x8 if code < 0x8300 => r::COMMUNICATION,
        0x7..=0xF => r::MANUFACTURER,
        _ => 0,
    };
    r::GENERIC | class
}
