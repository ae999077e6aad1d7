//! The EPOS4 driver's watch on TPDO2 (position actual 0x6064, torque actual 0x6077, error
//! code 0x603F): counted for the lockstep answer, judged fresh for the report, reported once
//! when a drive answers SYNC without it.

use polyknee_common::canopen::host_config::DriveHostConfig;
use polyknee_common::canopen::pdo::Tpdo2;
use polyknee_common::canopen::{CanFrame, NodeId};

/// Enabled SYNCs answered by TPDO1 but never by a TPDO2 after which the missing TPDO2 is
/// reported (once) and no longer awaited.
pub const TPDO2_MISSING_SYNCS: u64 = 50;

/// What the driver knows of the drive's TPDO2 (0x280 + node: position actual 0x6064, torque
/// actual 0x6077, error code 0x603F): counted as TPDO1 is, for the lockstep answer, and
/// judged missing when enabled SYNCs go by without one.
#[derive(Debug, Clone)]
pub(super) struct Tpdo2Watch {
    pub(super) node: Option<NodeId>,
    /// `drive.map_tpdo2`: the start-up script maps it.
    pub(super) mapped: bool,
    /// TPDO2 frames seen (by COB-ID).
    pub(super) seen: u64,
    /// SYNCs sent so far (cycles).
    pub(super) syncs: u64,
    /// The SYNC count when the last valid TPDO2 came.
    pub(super) valid_at_sync: Option<u64>,
    /// SYNCs sent with the drive Running and TPDO1 answering, none of them by a TPDO2.
    pub(super) enabled_syncs: u64,
    /// Judged missing (reported once): no longer awaited.
    pub(super) missing: bool,
    /// SYNCs sent whose TPDO2 has not come yet (awaited ones only).
    pub(super) in_flight: u64,
    /// SYNCs a TPDO2 stays fresh for (`drive.feedback_timeout_cycles`).
    pub(super) fresh_syncs: u64,
}

impl Tpdo2Watch {
    pub(super) fn new(cfg: &DriveHostConfig) -> Self {
        Self {
            node: NodeId::new(cfg.node_id).ok(),
            mapped: cfg.map_tpdo2,
            seen: 0,
            syncs: 0,
            valid_at_sync: None,
            enabled_syncs: 0,
            missing: false,
            in_flight: 0,
            fresh_syncs: u64::from(cfg.feedback_timeout_cycles),
        }
    }

    /// A frame came: counts it if it is the node's TPDO2.
    pub(super) fn on_frame(&mut self, node_id: u8, f: &CanFrame) {
        if f.id() != 0x280 + u16::from(node_id) {
            return;
        }
        self.seen += 1;
        self.in_flight = self.in_flight.saturating_sub(1);
        if self.node.is_some_and(|n| Tpdo2::parse(f, n).is_ok()) {
            self.valid_at_sync = Some(self.syncs);
        }
    }

    /// Whether a lockstep period waits for the TPDO2 of its SYNC.
    pub(super) fn awaited(&self) -> bool {
        self.mapped && !self.missing
    }

    /// Whether the host's position and torque actual are the drive's, and fresh: a valid
    /// TPDO2 came within the last `fresh_syncs` SYNCs.
    pub(super) fn fresh(&self) -> bool {
        self.mapped
            && self
                .valid_at_sync
                .is_some_and(|s| self.syncs.saturating_sub(s) <= self.fresh_syncs)
    }

    /// After a SYNC with the drive Running whose TPDO1 came: a drive that answers TPDO1 but
    /// has never sent TPDO2 for [`TPDO2_MISSING_SYNCS`] of them has it missing. The error is
    /// the caller's to log (`Some` once).
    pub(super) fn after_answered_sync(&mut self, node_id: u8) -> Option<String> {
        if !self.mapped || self.missing || self.seen > 0 {
            return None;
        }
        self.enabled_syncs += 1;
        (self.enabled_syncs >= TPDO2_MISSING_SYNCS).then(|| self.give_up(node_id))
    }

    /// TPDO2 is missing: no longer awaited; the error text.
    pub(super) fn give_up(&mut self, node_id: u8) -> String {
        self.missing = true;
        self.in_flight = 0;
        format!(
            "motor: node {node_id} answers SYNC with TPDO1 but sent no TPDO2 (COB-ID 0x{:03X}, mapping 0x1A01: position actual 0x6064, torque actual 0x6077, error code 0x603F) in {} enabled periods: the motor's state carries no position or torque (sensing = 0); check the drive's TPDO2 mapping and that 0x1801:01 is enabled, or set drive.map_tpdo2 = false for a drive that refuses it (then controller.feedback = \"fused\" is refused)",
            0x280 + u16::from(node_id),
            self.enabled_syncs.max(1),
        )
    }
}
