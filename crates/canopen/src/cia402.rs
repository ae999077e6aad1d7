//! CiA 402 drive state machine (CiA 402, EPOS4 Firmware Specification): controlword commands, statusword decoding
//! with the standard masks, the device-side transition table and the host-side "next
//! controlword towards Operation enabled".
//!
//! Transition numbers follow CiA 402 / IEC 61800-7-201:
//! ```text
//! NotReady ─1→ SwitchOnDisabled ─2→ ReadyToSwitchOn ─3→ SwitchedOn ─4→ OperationEnabled
//!                 ↑  ←7 (RTSO)  ←6 (SO→RTSO)  ←8 (OE→RTSO)  ←5 (OE→SO)  ←10 (SO)  ←9 (OE)
//!                 └─12── QuickStopActive ←11── OperationEnabled;  QSA ─16→ OE
//! any ─13→ FaultReactionActive ─14→ Fault ─15 (bit 7 rising edge)→ SwitchOnDisabled
//! ```

use std::fmt;

/// Controlword 0x6040 (u16). Bits: 0 switch on, 1 enable voltage, 2 quick stop (active low),
/// 3 enable operation, 7 fault reset (rising edge), 8 halt.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Controlword(pub u16);

impl Controlword {
    /// Shutdown `0xxx x110` → Ready to switch on (transitions 2, 6, 8).
    pub const SHUTDOWN: Self = Self(0x0006);
    /// Switch on `0xxx 0111` → Switched on (3); also Disable operation (5).
    pub const SWITCH_ON: Self = Self(0x0007);
    /// Disable operation `0xxx 0111` → Switched on (5).
    pub const DISABLE_OPERATION: Self = Self(0x0007);
    /// Enable operation `0xxx 1111` → Operation enabled (4, 16; 3+4 from Ready to switch on).
    pub const ENABLE_OPERATION: Self = Self(0x000F);
    /// Disable voltage `0xxx xx0x` → Switch on disabled (7, 9, 10, 12).
    pub const DISABLE_VOLTAGE: Self = Self(0x0000);
    /// Quick stop `0xxx x01x` → Quick stop active (11), Switch on disabled (7, 10).
    pub const QUICK_STOP: Self = Self(0x0002);
    /// Fault reset: bit 7, acting on its rising edge (15). Send 0x0000 first, then this.
    pub const FAULT_RESET: Self = Self(0x0080);

    /// Bit 7 (fault reset) set.
    pub const fn fault_reset_bit(self) -> bool {
        self.0 & 0x0080 != 0
    }

    /// The device command this word encodes (bits 0–3, bit 7). Bit 7 set reads as
    /// [`Cia402Command::FaultReset`]; the edge is the device's business.
    pub const fn command(self) -> Cia402Command {
        let w = self.0;
        if w & 0x0080 != 0 {
            Cia402Command::FaultReset
        } else if w & 0x0002 == 0 {
            Cia402Command::DisableVoltage
        } else if w & 0x0004 == 0 {
            Cia402Command::QuickStop
        } else if w & 0x0001 == 0 {
            Cia402Command::Shutdown
        } else if w & 0x0008 == 0 {
            Cia402Command::SwitchOn
        } else {
            Cia402Command::EnableOperation
        }
    }
}

/// The commands of the CiA 402 controlword table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Cia402Command {
    /// `xxx0 x110`.
    Shutdown,
    /// `xxx0 0111` (= Disable operation).
    SwitchOn,
    /// `xxx0 1111`.
    EnableOperation,
    /// `xxx0 xx0x`.
    DisableVoltage,
    /// `xxx0 x01x`.
    QuickStop,
    /// Bit 7 set.
    FaultReset,
}

/// The eight states of the CiA 402 power drive state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Cia402State {
    /// Self-test and initialisation; no command is accepted.
    NotReadyToSwitchOn,
    /// Power stage off; the idle state after boot and after a fault reset.
    SwitchOnDisabled,
    /// Power stage off, ready.
    ReadyToSwitchOn,
    /// Power stage on, no torque.
    SwitchedOn,
    /// Following the command.
    OperationEnabled,
    /// Decelerating per 0x605A, or holding zero (options 5–8).
    QuickStopActive,
    /// Executing the fault reaction (0x605E / 0x6007).
    FaultReactionActive,
    /// Power stage off after a fault; needs a fault reset.
    Fault,
}

impl fmt::Display for Cia402State {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::NotReadyToSwitchOn => "not ready to switch on",
            Self::SwitchOnDisabled => "switch on disabled",
            Self::ReadyToSwitchOn => "ready to switch on",
            Self::SwitchedOn => "switched on",
            Self::OperationEnabled => "operation enabled",
            Self::QuickStopActive => "quick stop active",
            Self::FaultReactionActive => "fault reaction active",
            Self::Fault => "fault",
        })
    }
}

/// Statusword 0x6041 (u16). Decode the state with [`Statusword::state`] (masks), never `==`:
/// bits 4 (voltage enabled), 7 (warning), 9 (remote), 11 (internal limit), 12 (CSV: following
/// the command) vary on a live drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Statusword(pub u16);

/// (mask, value, state) in CiA 402 order (python-canopen `SW_MASK`, CiA 402, EPOS4 Firmware Specification).
const STATE_PATTERNS: [(u16, u16, Cia402State); 8] = [
    (0x4F, 0x00, Cia402State::NotReadyToSwitchOn),
    (0x4F, 0x40, Cia402State::SwitchOnDisabled),
    (0x6F, 0x21, Cia402State::ReadyToSwitchOn),
    (0x6F, 0x23, Cia402State::SwitchedOn),
    (0x6F, 0x27, Cia402State::OperationEnabled),
    (0x6F, 0x07, Cia402State::QuickStopActive),
    (0x4F, 0x0F, Cia402State::FaultReactionActive),
    (0x4F, 0x08, Cia402State::Fault),
];

impl Statusword {
    /// Bit 4: voltage enabled.
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Bit 7: warning.
    pub const WARNING: u16 = 1 << 7;
    /// Bit 9: remote (controlword is processed).
    pub const REMOTE: u16 = 1 << 9;
    /// Bit 11: internal limit active.
    pub const INTERNAL_LIMIT: u16 = 1 << 11;
    /// Bit 12 in CSV: the drive follows the command value.
    pub const FOLLOWING: u16 = 1 << 12;

    /// The state, or `None` for a word that matches no CiA 402 pattern.
    pub fn state(self) -> Option<Cia402State> {
        STATE_PATTERNS
            .iter()
            .find(|(mask, value, _)| self.0 & mask == *value)
            .map(|&(_, _, s)| s)
    }

    /// The state bits of `state` (the canonical value of the table; bits 4, 7, 9, 11, 12 are
    /// for the caller to add).
    pub const fn pattern(state: Cia402State) -> u16 {
        match state {
            Cia402State::NotReadyToSwitchOn => 0x00,
            Cia402State::SwitchOnDisabled => 0x40,
            Cia402State::ReadyToSwitchOn => 0x21,
            Cia402State::SwitchedOn => 0x23,
            Cia402State::OperationEnabled => 0x27,
            Cia402State::QuickStopActive => 0x07,
            Cia402State::FaultReactionActive => 0x0F,
            Cia402State::Fault => 0x08,
        }
    }

    /// Bit 3: fault (also set in Fault reaction active).
    pub const fn fault(self) -> bool {
        self.0 & 0x08 != 0
    }
    /// Bit 7: warning.
    pub const fn warning(self) -> bool {
        self.0 & Self::WARNING != 0
    }
    /// Bit 11: internal limit active (e.g. the velocity or current limit).
    pub const fn internal_limit(self) -> bool {
        self.0 & Self::INTERNAL_LIMIT != 0
    }
    /// Bit 12 in CSV: following the command value.
    pub const fn following(self) -> bool {
        self.0 & Self::FOLLOWING != 0
    }
}

/// Where the device goes when the quick stop ends (0x605A, CiA 402, EPOS4 Firmware Specification): option 5–8 stay in
/// Quick stop active, 0–4 go to Switch on disabled.
pub const fn quick_stop_holds(quick_stop_option: i16) -> bool {
    matches!(quick_stop_option, 5..=8)
}

/// Device side: the state after the controlword `cw` is evaluated in `state`.
/// `fault_reset_edge` is true when bit 7 rose since the previous evaluation (the device keeps
/// the previous word); `fault_reset_allowed` is false while the fault cause persists.
/// `quick_stop_option` is 0x605A (transition 16 only for options 5–8; 0 = disable drive at
/// once). Automatic transitions (1, 12 after the ramp, 13, 14) are the device's, not here.
pub fn device_next_state(
    state: Cia402State,
    cw: Controlword,
    fault_reset_edge: bool,
    fault_reset_allowed: bool,
    quick_stop_option: i16,
) -> Cia402State {
    use Cia402Command as C;
    use Cia402State as S;
    match (state, cw.command()) {
        (S::Fault, _) if fault_reset_edge && fault_reset_allowed => S::SwitchOnDisabled, // 15
        (S::Fault | S::FaultReactionActive | S::NotReadyToSwitchOn, _) => state,
        (_, C::FaultReset) => state,
        (S::SwitchOnDisabled, C::Shutdown) => S::ReadyToSwitchOn, // 2
        (S::ReadyToSwitchOn, C::SwitchOn) => S::SwitchedOn,       // 3
        (S::ReadyToSwitchOn, C::EnableOperation) => S::OperationEnabled, // 3+4 (EPOS4)
        (S::ReadyToSwitchOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled, // 7
        (S::SwitchedOn, C::EnableOperation) => S::OperationEnabled, // 4
        (S::SwitchedOn, C::Shutdown) => S::ReadyToSwitchOn,       // 6
        (S::SwitchedOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled, // 10
        (S::OperationEnabled, C::SwitchOn) => S::SwitchedOn,      // 5
        (S::OperationEnabled, C::Shutdown) => S::ReadyToSwitchOn, // 8
        (S::OperationEnabled, C::DisableVoltage) => S::SwitchOnDisabled, // 9
        (S::OperationEnabled, C::QuickStop) if quick_stop_option == 0 => S::SwitchOnDisabled,
        (S::OperationEnabled, C::QuickStop) => S::QuickStopActive, // 11
        (S::QuickStopActive, C::DisableVoltage) => S::SwitchOnDisabled, // 12
        (S::QuickStopActive, C::EnableOperation) if quick_stop_holds(quick_stop_option) => {
            S::OperationEnabled // 16
        }
        _ => state,
    }
}

/// Host side: the controlword that moves a drive in `state` one step towards Operation
/// enabled (docs/HARDWARE.md, drive start-up step 10: 0x0006 until Ready to switch on, 0x0007 until Switched on,
/// 0x000F). Quick stop active goes back through Switch on disabled (0x0000) rather than
/// resuming directly (transition 16), so that an enable always starts from a known state.
/// Fault and Fault reaction active give 0x0000: a fault reset is an explicit procedure
/// (`DriveHost::fault_reset`), never automatic.
pub const fn controlword_toward_enabled(state: Cia402State) -> Controlword {
    match state {
        Cia402State::NotReadyToSwitchOn | Cia402State::SwitchOnDisabled => Controlword::SHUTDOWN,
        Cia402State::ReadyToSwitchOn => Controlword::SWITCH_ON,
        Cia402State::SwitchedOn | Cia402State::OperationEnabled => Controlword::ENABLE_OPERATION,
        Cia402State::QuickStopActive | Cia402State::FaultReactionActive | Cia402State::Fault => {
            Controlword::DISABLE_VOLTAGE
        }
    }
}
