//! [`DriveHostConfig`]: the motor service's CANopen settings (section e.g. `motor.epos4`).

use polyknee_validate::{ConfigError, check_range_u64, relation_error};

/// How the host talks to the EPOS4 and what it writes to it at start-up (docs/HARDWARE.md, drive start-up).
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveHostConfig {
    /// The drive's node-ID, 1..=127 (default 1).
    pub node_id: u8,
    /// The host's own node-ID for its heartbeat `700+id#05`, 1..=127 (default 0x7F = 127).
    pub host_heartbeat_id: u8,
    /// Host heartbeat period, ms (default 20; produced from `cycle`, so a stalled control loop
    /// stops it).
    pub host_heartbeat_period_ms: u32,
    /// Drive heartbeat period written to 0x1017, ms (default 20).
    pub drive_heartbeat_period_ms: u32,
    /// Host-side timeout on the drive's heartbeat, ms (default 100 = 5 periods).
    pub drive_heartbeat_timeout_ms: u32,
    /// Drive-side timeout on the host's heartbeat, written to 0x1016:01, ms (default 100 =
    /// 5 host periods; CiA 301: ≥ 2–3 × the producer period).
    pub consumer_heartbeat_ms: u32,
    /// Time to wait for each SDO response, ms (default 100).
    pub sdo_timeout_ms: u32,
    /// Time to wait for the boot-up after NMT Reset Communication, ms (default 2000).
    pub boot_timeout_ms: u32,
    /// Time allowed from NMT start (or fault reset) to Operation enabled, ms (default 500).
    pub enable_timeout_ms: u32,
    /// Time allowed for Shutdown to reach Ready to switch on, ms (default 200).
    pub shutdown_timeout_ms: u32,
    /// Motor speed limit written to 0x6080 (max motor speed) and 0x607F, motor rpm (default
    /// 5000, Table 3; the 6:1 gear is between motor and pump, not in the drive, CiA 402, EPOS4 Firmware Specification).
    pub max_velocity_rpm: u32,
    /// Quick-stop deceleration 0x6085, rpm/s (default 60,000: 5000 → 0 rpm in 83 ms, the
    /// foundation's motor acceleration limit).
    pub quick_stop_decel_rpm_per_s: u32,
    /// Max acceleration 0x60C5, rpm/s (default 60,000, as the motor model).
    pub max_accel_rpm_per_s: u32,
    /// Interpolation time period 0x60C2:01, ms (×10⁻³ s): the control period; the drive raises
    /// 0x8250 when RPDOs stop (default 2 for 500 Hz; 1 for 1 kHz; 0 disables the check).
    pub interpolation_period_ms: u8,
    /// Abort connection option 0x6007 (default 3 = quick stop; 2 = disable voltage, joint
    /// free: an application decision, docs/SAFETY.md).
    pub abort_connection_option: i16,
    /// Quick stop option 0x605A (default 6 = quick-stop ramp, stay in Quick stop active).
    pub quick_stop_option: i16,
    /// Fault reaction option 0x605E (default 2 = quick-stop ramp).
    pub fault_reaction_option: i16,
    /// Communication error behaviour 0x1029:01 (default 0 = go to Pre-operational).
    pub comm_error_behaviour: u8,
    /// Consecutive cycles without TPDO1 before the host declares the feedback lost (default 5).
    pub feedback_timeout_cycles: u32,
    /// A drive found in Fault at start-up (e.g. it quick-stopped with 0x8130 because the
    /// previous motor-service instance died) gets the fault-reset edge (controlword 0x0000 →
    /// 0x0080) up to `fault_reset_attempts` times before enabling (default true). Enabling
    /// only reaches Operation enabled at 0 rpm; on hardware the supervisor's arming gate
    /// (`run.arming = "manual"`) still holds the motor until `polyknee arm`. false: a drive in
    /// Fault at start-up is an error (reset it with EPOS Studio or a power cycle).
    pub reset_fault_at_start: bool,
    /// Fault-reset edges tried at start-up, each within `enable_timeout_ms` (default 3).
    pub fault_reset_attempts: u32,
    /// Resets the host tries by itself after a link fault during the run (the drive's RPDO
    /// timeout or heartbeat consumer, the host's feedback or heartbeat watch), each once the
    /// drive is heard again, with `reset_fault_at_start` on; 0..=20 (default 5; 0: off, the
    /// drive stays in Fault until the end).
    pub link_recovery_attempts: u32,
    /// Map and enable TPDO2 (0x1801/0x1A01, COB-ID 0x280 + node: position actual 0x6064,
    /// torque actual 0x6077, error code 0x603F) in the start-up script (default true). false:
    /// the script leaves TPDO2 alone, for a drive that refuses the mapping; the motor's state
    /// then carries no position or torque (`MotorState::sensing` = 0) and fused feedback is
    /// refused.
    pub map_tpdo2: bool,
}

impl Default for DriveHostConfig {
    fn default() -> Self {
        Self {
            node_id: 1,
            host_heartbeat_id: 0x7F,
            host_heartbeat_period_ms: 20,
            drive_heartbeat_period_ms: 20,
            drive_heartbeat_timeout_ms: 100,
            consumer_heartbeat_ms: 100,
            sdo_timeout_ms: 100,
            boot_timeout_ms: 2000,
            enable_timeout_ms: 500,
            shutdown_timeout_ms: 200,
            max_velocity_rpm: 5000,
            quick_stop_decel_rpm_per_s: 60_000,
            max_accel_rpm_per_s: 60_000,
            interpolation_period_ms: 2,
            abort_connection_option: 3,
            quick_stop_option: 6,
            fault_reaction_option: 2,
            comm_error_behaviour: 0,
            feedback_timeout_cycles: 5,
            reset_fault_at_start: true,
            fault_reset_attempts: 3,
            link_recovery_attempts: 5,
            map_tpdo2: true,
        }
    }
}

impl DriveHostConfig {
    /// Every integer field with its allowed range and unit (a table; an `i16` option below 0
    /// reads as out of range).
    fn ranges(&self) -> [(&'static str, u64, u64, u64, &'static str); 21] {
        let opt = |v: i16| u64::try_from(v).unwrap_or(u64::MAX);
        let max32 = u64::from(u32::MAX);
        [
            ("node_id", self.node_id.into(), 1, 127, ""),
            (
                "host_heartbeat_id",
                self.host_heartbeat_id.into(),
                1,
                127,
                "",
            ),
            (
                "host_heartbeat_period_ms",
                self.host_heartbeat_period_ms.into(),
                1,
                10_000,
                "ms",
            ),
            (
                "drive_heartbeat_period_ms",
                self.drive_heartbeat_period_ms.into(),
                1,
                10_000,
                "ms",
            ),
            (
                "drive_heartbeat_timeout_ms",
                self.drive_heartbeat_timeout_ms.into(),
                2,
                60_000,
                "ms",
            ),
            (
                "consumer_heartbeat_ms",
                self.consumer_heartbeat_ms.into(),
                2,
                65_535,
                "ms",
            ),
            (
                "sdo_timeout_ms",
                self.sdo_timeout_ms.into(),
                1,
                10_000,
                "ms",
            ),
            (
                "boot_timeout_ms",
                self.boot_timeout_ms.into(),
                1,
                60_000,
                "ms",
            ),
            (
                "enable_timeout_ms",
                self.enable_timeout_ms.into(),
                1,
                60_000,
                "ms",
            ),
            (
                "shutdown_timeout_ms",
                self.shutdown_timeout_ms.into(),
                1,
                60_000,
                "ms",
            ),
            (
                "max_velocity_rpm",
                self.max_velocity_rpm.into(),
                1,
                50_000,
                "rpm",
            ),
            (
                "quick_stop_decel_rpm_per_s",
                self.quick_stop_decel_rpm_per_s.into(),
                1,
                max32,
                "rpm/s",
            ),
            (
                "max_accel_rpm_per_s",
                self.max_accel_rpm_per_s.into(),
                1,
                max32,
                "rpm/s",
            ),
            (
                "interpolation_period_ms",
                self.interpolation_period_ms.into(),
                0,
                100,
                "ms",
            ),
            (
                "abort_connection_option",
                opt(self.abort_connection_option),
                0,
                3,
                "",
            ),
            ("quick_stop_option", opt(self.quick_stop_option), 0, 8, ""),
            (
                "fault_reaction_option",
                opt(self.fault_reaction_option),
                0,
                2,
                "",
            ),
            (
                "comm_error_behaviour",
                self.comm_error_behaviour.into(),
                0,
                2,
                "",
            ),
            (
                "feedback_timeout_cycles",
                self.feedback_timeout_cycles.into(),
                1,
                10_000,
                "cycles",
            ),
            (
                "fault_reset_attempts",
                self.fault_reset_attempts.into(),
                1,
                100,
                "",
            ),
            (
                "link_recovery_attempts",
                self.link_recovery_attempts.into(),
                0,
                20,
                "",
            ),
        ]
    }

    /// Checks every field's range and the relations between the heartbeat times.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        for (field, value, lo, hi, unit) in self.ranges() {
            check_range_u64(prefix, field, value, lo, hi, unit)?;
        }
        if self.host_heartbeat_id == self.node_id {
            return Err(relation_error(
                prefix,
                "host_heartbeat_id",
                self.host_heartbeat_id.to_string(),
                "a node-ID different from node_id",
            ));
        }
        if self.consumer_heartbeat_ms < 2 * self.host_heartbeat_period_ms {
            return Err(relation_error(
                prefix,
                "consumer_heartbeat_ms",
                format!("{} ms", self.consumer_heartbeat_ms),
                "at least 2 × host_heartbeat_period_ms (CiA 301)",
            ));
        }
        if self.drive_heartbeat_timeout_ms < 2 * self.drive_heartbeat_period_ms {
            return Err(relation_error(
                prefix,
                "drive_heartbeat_timeout_ms",
                format!("{} ms", self.drive_heartbeat_timeout_ms),
                "at least 2 × drive_heartbeat_period_ms",
            ));
        }
        Ok(())
    }
}
