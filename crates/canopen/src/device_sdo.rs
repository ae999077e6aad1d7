//! The simulated drive's expedited SDO server: generic checks in `device_od.rs`, then the
//! object-specific rules (EPOS4 Firmware Specification) and side effects:
//! - PDO communication and mapping objects only in Pre-operational, mapping only while the PDO
//!   is not valid, mapping entries only with sub 0 = 0; sub 0 = N checks every entry
//!   (0x06040041 not mappable, 0x06040043 wrong bit length, 0x06040042 longer than 8 bytes);
//! - power-disabled-only objects refused with the power stage on (0x08000022);
//! - 0x6060 only the modes of 0x6502; 0x1003:00 only 0; 0x1010/0x1011 only "save"/"load";
//! - requests with DLC ≠ 8 are ignored; segmented/block requests get 0x05040001.

use super::cia402::{Cia402State, Controlword};
use super::device::DriveDevice;
use super::device_od::{COB_INVALID, COB_NO_RTR, LOAD_SIGNATURE, ObjectDictionary, SAVE_SIGNATURE};
use super::frame::{CanFrame, DecodeError};
use super::nmt::NmtState;
use super::pdo::MapEntry;
use super::sdo::{SdoAbortCode, SdoCommand, SdoData, SdoReply, SdoRequest, SdoResponse};

/// Modes offered through 0x6502 = 0x3A5 (PP, PV, HM, CSP, CSV, CST).
const SUPPORTED_MODES: [i64; 6] = [1, 3, 6, 8, 9, 10];

fn is_pdo_comm(index: u16) -> bool {
    matches!(index, 0x1400..=0x1403 | 0x1800..=0x1803)
}

fn is_pdo_map(index: u16) -> bool {
    matches!(index, 0x1600..=0x1603 | 0x1A00..=0x1A03)
}

impl DriveDevice {
    pub(crate) fn on_sdo(&mut self, frame: &CanFrame) {
        if self.nmt == NmtState::Stopped || frame.len() != 8 {
            return;
        }
        let node = self.node;
        let reply = |index, sub, reply| SdoResponse {
            node,
            index,
            sub,
            reply,
        };
        let out = match SdoRequest::parse(frame) {
            Ok(req) => {
                let r = match req.command {
                    SdoCommand::Download(d) => self
                        .sdo_write(req.index, req.sub, d)
                        .map(|()| SdoReply::DownloadAck),
                    SdoCommand::Upload => self.sdo_read(req.index, req.sub).map(SdoReply::Upload),
                    SdoCommand::Abort(_) => return,
                };
                reply(req.index, req.sub, r.unwrap_or_else(SdoReply::Abort))
            }
            Err(DecodeError::Unsupported { .. } | DecodeError::BadField { .. }) => {
                let d = frame.raw_data();
                reply(
                    u16::from_le_bytes([d[1], d[2]]),
                    d[3],
                    SdoReply::Abort(SdoAbortCode::UNKNOWN_COMMAND),
                )
            }
            Err(_) => return,
        };
        self.outbox.push_back(out.emit());
    }

    fn sdo_read(&self, index: u16, sub: u8) -> Result<SdoData, SdoAbortCode> {
        let e = self.od.lookup(index, sub)?;
        SdoData::new(e.ty.size(), self.object_raw(index, sub)).ok_or(SdoAbortCode::GENERAL)
    }

    fn power_stage_on(&self) -> bool {
        use Cia402State as S;
        matches!(
            self.state,
            S::SwitchedOn | S::OperationEnabled | S::QuickStopActive | S::FaultReactionActive
        )
    }

    fn sdo_write(&mut self, index: u16, sub: u8, data: SdoData) -> Result<(), SdoAbortCode> {
        let raw = self.od.check_write(index, sub, data)?;
        let entry = self.od.lookup(index, sub)?;
        if entry.power_off_only() && self.power_stage_on() {
            return Err(SdoAbortCode::DEVICE_STATE);
        }
        if (is_pdo_comm(index) || is_pdo_map(index)) && self.nmt != NmtState::PreOperational {
            return Err(SdoAbortCode::DEVICE_STATE);
        }
        let value = entry.ty.decode(raw);
        match (index, sub) {
            (0x1400..=0x1403 | 0x1800..=0x1803, 1) => self.check_cob_id(index, raw)?,
            (0x1400..=0x1403 | 0x1800..=0x1803, 2) if (241..=251).contains(&value) => {
                return Err(SdoAbortCode::VALUE_RANGE);
            }
            (0x1800..=0x1803, 2) if (252..=253).contains(&value) => {
                return Err(SdoAbortCode::VALUE_RANGE); // RTR-only PDOs are not modelled
            }
            (0x1800..=0x1803, 3) if self.pdo_valid(index) => {
                return Err(SdoAbortCode::DEVICE_STATE);
            }
            (0x1600..=0x1603 | 0x1A00..=0x1A03, _) => self.check_mapping(index, sub, raw)?,
            (0x6060, 0) if !SUPPORTED_MODES.contains(&value) => {
                return Err(SdoAbortCode::VALUE_RANGE);
            }
            (0x1010, 1) if raw != SAVE_SIGNATURE => return Err(SdoAbortCode::CANNOT_STORE),
            (0x1011, 1) if raw != LOAD_SIGNATURE => return Err(SdoAbortCode::CANNOT_STORE),
            (0x1016, s @ 1..=2) => {
                let other = self.od.raw(0x1016, 3 - s);
                let active = |r: u32| (r >> 16) & 0xFF != 0 && r & 0xFFFF != 0;
                if active(raw) && active(other) && (raw >> 16) == (other >> 16) {
                    return Err(SdoAbortCode::PARAMETER_INCOMPATIBLE);
                }
            }
            _ => {}
        }
        // store, then side effects
        match (index, sub) {
            (0x1010, 1) => self.saved = self.od.clone(),
            (0x1011, 1) => self.saved = ObjectDictionary::factory(self.node),
            (0x1003, 0) => self.history.clear(),
            (0x6040, 0) => self.apply_controlword(Controlword(raw as u16)),
            _ => self.od.set(index, sub, raw),
        }
        match (index, sub) {
            (0x6060, 0) => self.od.set(0x6061, 0, raw),
            (0x1017, 0) => self.schedule_heartbeat(),
            (0x1016, _) => self.consumers = self.consumers_from_od(),
            (0x1800..=0x1803, _) | (0x1A00..=0x1A03, _) => {
                let k = usize::from(index & 0x3);
                self.tpdo_last[k] = None;
                self.tpdo_sync_count[k] = 0;
            }
            _ => {}
        }
        Ok(())
    }

    fn pdo_valid(&self, comm_index: u16) -> bool {
        self.od.raw(comm_index, 1) & COB_INVALID == 0
    }

    /// COB-ID rules (CiA 301): 11-bit only, no change of the CAN-ID while valid; RPDOs
    /// have no RTR bit, TPDOs must keep "no RTR" (bit 30) set (RTR is not modelled).
    fn check_cob_id(&self, index: u16, raw: u32) -> Result<(), SdoAbortCode> {
        let tx = index >= 0x1800;
        let allowed = COB_INVALID | if tx { COB_NO_RTR } else { 0 } | 0x7FF;
        if raw & !allowed != 0 || (tx && raw & COB_NO_RTR == 0) || raw & 0x7FF == 0 {
            return Err(SdoAbortCode::VALUE_RANGE);
        }
        let old = self.od.raw(index, 1);
        let both_valid = old & COB_INVALID == 0 && raw & COB_INVALID == 0;
        if both_valid && (old & 0x7FF) != (raw & 0x7FF) {
            return Err(SdoAbortCode::VALUE_RANGE);
        }
        Ok(())
    }

    fn check_mapping(&self, index: u16, sub: u8, raw: u32) -> Result<(), SdoAbortCode> {
        let comm = index - 0x200; // 0x1600 → 0x1400, 0x1A00 → 0x1800
        if self.pdo_valid(comm) {
            return Err(SdoAbortCode::DEVICE_STATE);
        }
        if sub != 0 {
            return if self.od.value(index, 0) == 0 {
                Ok(())
            } else {
                Err(SdoAbortCode::SUB0_MUST_BE_ZERO)
            };
        }
        let rx = index < 0x1A00;
        let mut bits = 0u32;
        for s in 1..=raw as u8 {
            let m = MapEntry::from_raw(self.od.raw(index, s));
            let Some(e) = self.od.entry(m.index, m.sub) else {
                return Err(SdoAbortCode::NOT_MAPPABLE);
            };
            let direction_ok = !rx || e.access == super::device_od::Access::Rw;
            if !e.mappable() || !direction_ok {
                return Err(SdoAbortCode::NOT_MAPPABLE);
            }
            if u32::from(m.bits) != 8 * u32::from(e.ty.size()) {
                return Err(SdoAbortCode::PARAMETER_INCOMPATIBLE);
            }
            bits += u32::from(m.bits);
        }
        if bits > 64 {
            return Err(SdoAbortCode::PDO_TOO_LONG);
        }
        Ok(())
    }
}
