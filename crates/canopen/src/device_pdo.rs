//! The simulated drive's PDO runtime, driven by the mapping in its object dictionary
//! (0x1400/0x1600 RPDO, 0x1800/0x1A00 TPDO), so the host's start-up script is what makes the
//! PDOs of docs/HARDWARE.md, drive start-up exist:
//! - PDOs only in NMT Operational; only valid PDOs (COB-ID bit 31 clear), found by COB-ID;
//! - an RPDO whose length differs from its mapping is ignored and raises 0x8210 (PDO length
//!   error; the EPOS4 names "too short", a longer one is treated alike here [I]);
//! - RPDO transmission type 0–240: latched, applied at the next SYNC; 254/255: at once; the
//!   whole RPDO is written before the controlword is evaluated (EposLib's simulator fix);
//! - at SYNC the TPDOs of type 1–240 (every n-th SYNC) and 0 (if changed) are sampled and
//!   sent *before* the latched RPDOs are applied, so a handshake step shows in the TPDO of the
//!   next SYNC (docs/HARDWARE.md, drive start-up, timing caveat);
//! - TPDOs of type 254/255 are sent on change, no faster than their inhibit time (100 µs units).

use super::cia402::Controlword;
use super::device::DriveDevice;
use super::emcy::codes;
use super::frame::{CanFrame, PdoNum};
use super::nmt::NmtState;
use super::pdo::{MapEntry, map_len, pack, unpack};

/// A PDO's configuration as read from the object dictionary.
struct PdoConfig {
    cob: u16,
    ttype: u8,
    inhibit_ns: u64,
    map: Vec<MapEntry>,
}

impl DriveDevice {
    fn pdo_config(&self, pdo: PdoNum, rx: bool) -> PdoConfig {
        let (comm, map_index) = if rx {
            (0x1400, 0x1600)
        } else {
            (0x1800, 0x1A00)
        };
        let k = pdo.offset();
        let n = self.od.value(map_index + k, 0).clamp(0, 12) as u8;
        PdoConfig {
            cob: (self.od.raw(comm + k, 1) & 0x7FF) as u16,
            ttype: self.od.value(comm + k, 2) as u8,
            inhibit_ns: if rx {
                0
            } else {
                self.od.value(comm + k, 3) as u64 * 100_000
            },
            map: (1..=n)
                .map(|s| MapEntry::from_raw(self.od.raw(map_index + k, s)))
                .collect(),
        }
    }

    /// A frame that is not NMT, SYNC, heartbeat or this node's SDO: an RPDO if its id is the
    /// COB-ID of a valid RPDO.
    pub(crate) fn on_maybe_rpdo(&mut self, frame: &CanFrame) {
        if self.nmt != NmtState::Operational {
            return;
        }
        let Some(pdo) = self.pdo_by_cob(frame.id(), true) else {
            return;
        };
        let cfg = self.pdo_config(pdo, true);
        if cfg.map.is_empty() {
            return;
        }
        let mut values = [0u32; 12];
        if map_len(&cfg.map).is_none() || unpack(&cfg.map, frame.data(), &mut values).is_none() {
            self.raise_error(codes::PDO_LENGTH);
            return;
        }
        self.last_rpdo_ns = Some(self.now_ns);
        if cfg.ttype <= 240 {
            self.rpdo_latch[usize::from(pdo.offset())] = Some(values);
        } else {
            self.apply_rpdo(&cfg.map, &values);
        }
    }

    /// Writes every mapped value, then evaluates the controlword if one is mapped.
    fn apply_rpdo(&mut self, map: &[MapEntry], values: &[u32; 12]) {
        let mut cw = None;
        for (e, &v) in map.iter().zip(values.iter()) {
            if (e.index, e.sub) == (0x6040, 0) {
                cw = Some(Controlword(v as u16));
            } else {
                self.od.set(e.index, e.sub, v);
                if (e.index, e.sub) == (0x6060, 0) {
                    self.od.set(0x6061, 0, v);
                }
            }
        }
        if let Some(cw) = cw {
            self.apply_controlword(cw);
        }
    }

    fn sample_tpdo(&self, cfg: &PdoConfig) -> Option<CanFrame> {
        let values: Vec<u32> = cfg
            .map
            .iter()
            .map(|e| self.object_raw(e.index, e.sub))
            .collect();
        pack(cfg.cob, &cfg.map, &values)
    }

    fn tpdo_valid(&self, pdo: PdoNum) -> bool {
        self.od.raw(0x1800 + pdo.offset(), 1) & super::device_od::COB_INVALID == 0
    }

    pub(crate) fn on_sync(&mut self) {
        if self.nmt != NmtState::Operational {
            return;
        }
        let now = self.now_ns;
        for pdo in PdoNum::ALL {
            let k = usize::from(pdo.offset());
            if !self.tpdo_valid(pdo) {
                continue;
            }
            let cfg = self.pdo_config(pdo, false);
            let send = match cfg.ttype {
                0 => true,
                1..=240 => {
                    self.tpdo_sync_count[k] = self.tpdo_sync_count[k].saturating_add(1);
                    self.tpdo_sync_count[k] >= cfg.ttype
                }
                _ => false,
            };
            if !send || cfg.map.is_empty() {
                continue;
            }
            self.tpdo_sync_count[k] = 0;
            if let Some(frame) = self.sample_tpdo(&cfg) {
                let changed = self.tpdo_last[k].is_none_or(|(_, last)| last != frame);
                if cfg.ttype != 0 || changed {
                    self.outbox.push_back(frame);
                    self.tpdo_last[k] = Some((now, frame));
                }
            }
        }
        for pdo in PdoNum::ALL {
            let k = usize::from(pdo.offset());
            if let Some(values) = self.rpdo_latch[k].take() {
                let cfg = self.pdo_config(pdo, true);
                self.apply_rpdo(&cfg.map, &values);
            }
        }
    }

    /// Event-driven TPDOs (type 254/255): send on change, respecting the inhibit time.
    pub(crate) fn event_tpdos(&mut self) {
        if self.nmt != NmtState::Operational {
            self.tpdo_due_ns = [None; 4];
            return;
        }
        let now = self.now_ns;
        for pdo in PdoNum::ALL {
            let k = usize::from(pdo.offset());
            self.tpdo_due_ns[k] = None;
            if !self.tpdo_valid(pdo) {
                continue;
            }
            let cfg = self.pdo_config(pdo, false);
            if cfg.ttype < 254 || cfg.map.is_empty() {
                continue;
            }
            let Some(frame) = self.sample_tpdo(&cfg) else {
                continue;
            };
            match self.tpdo_last[k] {
                Some((_, last)) if last == frame => {}
                Some((t, _)) if now < t + cfg.inhibit_ns => {
                    self.tpdo_due_ns[k] = Some(t + cfg.inhibit_ns)
                }
                _ => {
                    self.outbox.push_back(frame);
                    self.tpdo_last[k] = Some((now, frame));
                }
            }
        }
    }
}
