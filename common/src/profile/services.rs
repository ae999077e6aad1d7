//! `[services]` and `[can]`: the backend of each service and the CAN link.

use super::*;

/// Encoder backends.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EncoderBackend {
    /// Quantises the simulated plant's linkage angle (model level).
    #[default]
    Sim,
    /// The AMT203-V over SPI (`encoder.link`: the real spidev or the virtual link to plant-sim).
    Amt203,
}

/// Motor backends.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum MotorBackend {
    /// The model-level motor of `[motor]`.
    #[default]
    Sim,
    /// A Maxon EPOS4 over CANopen (CiA 402, cyclic synchronous velocity) on `[can]`.
    Epos4,
}

/// Where the planner's reference comes from.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PlannerBackend {
    /// polyknee-planner, on this machine, from `[planner]`.
    #[default]
    Local,
    /// A planner on another host over Zenoh: the planner slot runs `polyknee-bridge --role
    /// planner`, which forwards `polyknee/<domain>/reference` (see `[bridge]` `planner_*`).
    Zenoh,
}

/// SPI links of the AMT203 backend.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SpiLink {
    /// UDP link to the simulated AMT203 in plant-sim (`encoder.amt203.virtual_addr`).
    #[default]
    Virtual,
    /// Linux spidev (`encoder.amt203.device_path`).
    Spidev,
}

/// CAN transports of the EPOS4 backend.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum CanTransportKind {
    /// CAN frames over UDP in the cannelloni v2 format (`can.cannelloni`).
    #[default]
    Cannelloni,
    /// The kernel's SocketCAN on `can.interface`.
    Socketcan,
}

/// `[can]`: the bus between the motor service and the drive.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CanConfig {
    /// Transport.
    pub transport: CanTransportKind,
    /// SocketCAN interface (`can0`).
    pub interface: String,
    /// Bit rate the bus is set up with, bit/s (documentation and bus-load figures; set with `ip link`).
    pub bitrate_bps: u64,
    /// The motor service's end of the cannelloni link; plant-sim's simulated drive binds the
    /// peer address and sends back to the bind address.
    pub cannelloni: crate::canopen::cannelloni::CannelloniConfig,
}

impl Default for CanConfig {
    fn default() -> Self {
        Self {
            transport: CanTransportKind::Cannelloni,
            interface: "can0".into(),
            bitrate_bps: 1_000_000,
            cannelloni: crate::canopen::cannelloni::CannelloniConfig {
                bind_addr: "127.0.0.1:21002".into(),
                peer_addr: "127.0.0.1:21001".into(),
            },
        }
    }
}

impl CanConfig {
    pub(super) fn validate(&self, p: &str) -> Result<(), ConfigError> {
        check_range_u64(
            p,
            "bitrate_bps",
            self.bitrate_bps,
            20_000,
            1_000_000,
            "bit/s",
        )?;
        if self.interface.is_empty() || self.interface.len() > 15 {
            return Err(crate::validate::relation_error(
                p,
                "interface",
                format!("{:?}", self.interface),
                "a network interface name of 1–15 characters, e.g. \"can0\"",
            ));
        }
        self.cannelloni
            .validate(&crate::validate::key(p, "cannelloni"))
    }
}

/// `[services]`: the process graph.
#[cfg_attr(feature = "arbitrary", derive(arbitrary::Arbitrary))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServicesConfig {
    /// Encoder backend.
    pub encoder: EncoderBackend,
    /// Motor backend.
    pub motor: MotorBackend,
    /// Planner: `local` (polyknee-planner) or `zenoh` (a planner on another host).
    pub planner: PlannerBackend,
    /// Run the plant simulation process.
    pub plant_sim: bool,
    /// plant-sim simulates the EPOS4 node on the `[can]` link (for the `epos4` motor backend).
    pub sim_epos4: bool,
    /// plant-sim simulates the AMT203-V on the virtual SPI link (for the `amt203` encoder).
    pub sim_amt203: bool,
}

impl Default for ServicesConfig {
    fn default() -> Self {
        Self {
            encoder: EncoderBackend::Sim,
            motor: MotorBackend::Sim,
            planner: PlannerBackend::Local,
            plant_sim: true,
            sim_epos4: false,
            sim_amt203: false,
        }
    }
}
