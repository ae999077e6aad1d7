//! CiA 402 both ways: statusword decoding by masks (with the bits a live drive varies), the
//! device-side transition table, the host-side enable helper, and the two driven against each
//! other (including fault → fault reset → operation enabled).

use super::cia402::{
    Cia402Command as C, Cia402State as S, Controlword, Statusword, controlword_toward_enabled,
    device_next_state,
};

const QSO_HOLD: i16 = 6; // EPOS4 factory 0x605A

fn next(state: S, cw: u16) -> S {
    device_next_state(state, Controlword(cw), false, true, QSO_HOLD)
}

#[test]
fn statusword_decodes_with_masks_not_equality() {
    // canonical words (python-canopen / EposLib test vectors)
    for (w, s) in [
        (0x0000, S::NotReadyToSwitchOn),
        (0x0040, S::SwitchOnDisabled),
        (0x0021, S::ReadyToSwitchOn),
        (0x0023, S::SwitchedOn),
        (0x0027, S::OperationEnabled),
        (0x0007, S::QuickStopActive),
        (0x000F, S::FaultReactionActive),
        (0x0008, S::Fault),
    ] {
        assert_eq!(Statusword(w).state(), Some(s), "0x{w:04X}");
        // bits 4 (voltage), 7 (warning), 9 (remote), 11, 12, 15 do not change the state
        assert_eq!(
            Statusword(w | 0x9A90).state(),
            Some(s),
            "0x{:04X}",
            w | 0x9A90
        );
        assert_eq!(Statusword(Statusword::pattern(s)).state(), Some(s));
    }
    // "warm motor" example of the notes: 0x00B7 is still Operation enabled
    assert_eq!(Statusword(0x00B7).state(), Some(S::OperationEnabled));
    assert!(Statusword(0x00B7).warning());
    // no pattern: undecodable, never guessed
    assert_eq!(Statusword(0x0001).state(), None);
    assert_eq!(Statusword(0x0025).state(), None);
}

#[test]
fn controlword_commands_have_the_table_bit_patterns() {
    assert_eq!(Controlword::SHUTDOWN.0, 0x0006);
    assert_eq!(Controlword::SWITCH_ON.0, 0x0007);
    assert_eq!(Controlword::ENABLE_OPERATION.0, 0x000F);
    assert_eq!(Controlword::DISABLE_VOLTAGE.0, 0x0000);
    assert_eq!(Controlword::QUICK_STOP.0, 0x0002);
    assert_eq!(Controlword::FAULT_RESET.0, 0x0080);
    for (w, c) in [
        (0x0006, C::Shutdown),
        (0x0007, C::SwitchOn),
        (0x000F, C::EnableOperation),
        (0x0000, C::DisableVoltage),
        (0x0005, C::DisableVoltage), // xx0x
        (0x0002, C::QuickStop),
        (0x000B, C::QuickStop),       // x01x
        (0x010F, C::EnableOperation), // halt bit and mode bits are don't-care here
        (0x0080, C::FaultReset),
    ] {
        assert_eq!(Controlword(w).command(), c, "0x{w:04X}");
    }
}

#[test]
fn device_transitions_forward_and_back() {
    assert_eq!(next(S::SwitchOnDisabled, 0x06), S::ReadyToSwitchOn); // 2
    assert_eq!(next(S::ReadyToSwitchOn, 0x07), S::SwitchedOn); // 3
    assert_eq!(next(S::SwitchedOn, 0x0F), S::OperationEnabled); // 4
    assert_eq!(next(S::ReadyToSwitchOn, 0x0F), S::OperationEnabled); // 3+4, EPOS4
    assert_eq!(next(S::OperationEnabled, 0x07), S::SwitchedOn); // 5
    assert_eq!(next(S::SwitchedOn, 0x06), S::ReadyToSwitchOn); // 6
    assert_eq!(next(S::ReadyToSwitchOn, 0x00), S::SwitchOnDisabled); // 7
    assert_eq!(next(S::ReadyToSwitchOn, 0x02), S::SwitchOnDisabled); // 7 by quick stop
    assert_eq!(next(S::OperationEnabled, 0x06), S::ReadyToSwitchOn); // 8
    assert_eq!(next(S::OperationEnabled, 0x00), S::SwitchOnDisabled); // 9
    assert_eq!(next(S::SwitchedOn, 0x00), S::SwitchOnDisabled); // 10
    assert_eq!(next(S::OperationEnabled, 0x02), S::QuickStopActive); // 11
    assert_eq!(next(S::QuickStopActive, 0x00), S::SwitchOnDisabled); // 12
    assert_eq!(next(S::QuickStopActive, 0x0F), S::OperationEnabled); // 16 (option 6)
    // 16 does not exist for options 0–4: the drive leaves QSA only by disable voltage
    assert_eq!(
        device_next_state(S::QuickStopActive, Controlword(0x0F), false, true, 2),
        S::QuickStopActive
    );
    // quick stop option 0: disable drive at once
    assert_eq!(
        device_next_state(S::OperationEnabled, Controlword(0x02), false, true, 0),
        S::SwitchOnDisabled
    );
    // commands that do not apply leave the state alone
    assert_eq!(next(S::SwitchOnDisabled, 0x0F), S::SwitchOnDisabled);
    assert_eq!(next(S::SwitchOnDisabled, 0x07), S::SwitchOnDisabled);
    assert_eq!(next(S::NotReadyToSwitchOn, 0x06), S::NotReadyToSwitchOn);
    assert_eq!(next(S::FaultReactionActive, 0x80), S::FaultReactionActive);
}

#[test]
fn fault_reset_acts_only_on_the_rising_edge_and_when_allowed() {
    let f = |cw: u16, edge: bool, allowed: bool| {
        device_next_state(S::Fault, Controlword(cw), edge, allowed, QSO_HOLD)
    };
    assert_eq!(f(0x80, true, true), S::SwitchOnDisabled); // 15
    assert_eq!(f(0x80, false, true), S::Fault); // bit 7 held high: no edge
    assert_eq!(f(0x80, true, false), S::Fault); // cause present (0x8130 before reset comm)
    assert_eq!(f(0x0F, false, true), S::Fault); // enable does nothing in Fault
    // bit 7 set in a healthy state is no command
    assert_eq!(next(S::OperationEnabled, 0x8F), S::OperationEnabled);
}

#[test]
fn host_helper_walks_every_state_to_operation_enabled() {
    // the host's controlword applied to the device's table until Operation enabled
    for start in [
        S::NotReadyToSwitchOn,
        S::SwitchOnDisabled,
        S::ReadyToSwitchOn,
        S::SwitchedOn,
        S::QuickStopActive,
    ] {
        let mut s = if start == S::NotReadyToSwitchOn {
            S::SwitchOnDisabled
        } else {
            start
        }; // 1 is automatic
        let mut path = vec![s];
        for _ in 0..6 {
            s = next(s, controlword_toward_enabled(s).0);
            path.push(s);
        }
        assert_eq!(s, S::OperationEnabled, "from {start:?}: {path:?}");
    }
    assert_eq!(
        controlword_toward_enabled(S::Fault),
        Controlword::DISABLE_VOLTAGE
    );
    assert_eq!(
        controlword_toward_enabled(S::FaultReactionActive),
        Controlword::DISABLE_VOLTAGE
    );
}

#[test]
fn fault_then_reset_then_operation_enabled() {
    // the host's documented procedure: 0x0000, then 0x0080 (edge), then the enable sequence
    let mut s = S::Fault;
    let mut last = Controlword(0);
    let mut step = |s: &mut S, cw: Controlword| {
        let edge = cw.fault_reset_bit() && !last.fault_reset_bit();
        last = cw;
        *s = device_next_state(*s, cw, edge, true, QSO_HOLD);
    };
    step(&mut s, Controlword::DISABLE_VOLTAGE);
    assert_eq!(s, S::Fault);
    step(&mut s, Controlword::FAULT_RESET);
    assert_eq!(s, S::SwitchOnDisabled);
    step(&mut s, Controlword::FAULT_RESET); // held: no second edge, no harm
    assert_eq!(s, S::SwitchOnDisabled);
    for _ in 0..3 {
        let cw = controlword_toward_enabled(s);
        step(&mut s, cw);
    }
    assert_eq!(s, S::OperationEnabled);
}
