//! Display names of the codes carried in heartbeats, run control and motor state.

use polyknee_common::msg::{ServiceId, drive_state, run_command, service_state};

/// The short name of a service id (`encoder`, `plant-sim`, ...; `#N` for an unknown id).
pub fn service_name(id: u32) -> String {
    ServiceId::from_u32(id).map_or_else(|| format!("#{id}"), |s| s.name().to_string())
}

/// The name of a [`service_state`] code.
pub fn state_name(state: u32) -> String {
    match state {
        service_state::STARTING => "starting".into(),
        service_state::READY => "ready".into(),
        service_state::RUNNING => "running".into(),
        service_state::DONE => "done".into(),
        service_state::STOPPING => "stopping".into(),
        other => format!("state {other}"),
    }
}

/// The name of a [`run_command`] code.
pub fn command_name(command: u32) -> String {
    match command {
        run_command::WAIT => "wait".into(),
        run_command::START => "start".into(),
        run_command::STOP => "stop".into(),
        other => format!("command {other}"),
    }
}

/// The name of a [`drive_state`] code of the motor service.
pub fn drive_name(state: u32) -> String {
    match state {
        drive_state::DISABLED => "disabled".into(),
        drive_state::RUNNING => "running".into(),
        drive_state::HOLDING => "holding".into(),
        drive_state::FAULT => "FAULT".into(),
        other => format!("drive state {other}"),
    }
}

/// Order of a service id in the table: start order of [`ServiceId::ALL`], unknown ids last.
pub fn service_order(id: u32) -> usize {
    ServiceId::ALL
        .iter()
        .position(|s| *s as u32 == id)
        .unwrap_or(ServiceId::ALL.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_have_names_and_unknown_codes_say_so() {
        assert_eq!(service_name(ServiceId::PlantSim as u32), "plant-sim");
        assert_eq!(service_name(42), "#42");
        assert_eq!(state_name(service_state::RUNNING), "running");
        assert_eq!(state_name(9), "state 9");
        assert_eq!(command_name(run_command::START), "start");
        assert_eq!(drive_name(drive_state::HOLDING), "holding");
        assert_eq!(drive_name(7), "drive state 7");
        assert!(service_order(ServiceId::Recorder as u32) < service_order(42));
    }
}
