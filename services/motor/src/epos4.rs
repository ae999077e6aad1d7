//! The EPOS4 backend: [`DriveHost`] (the sans-IO CANopen core in `polyknee_common::canopen`)
//! on a CAN transport. Each period: RPDO1 (controlword + target velocity), SYNC, then the
//! TPDOs are decoded into the drive report. In lockstep it waits for the TPDO answering the
//! SYNC before returning, so the chain stays deterministic.

use std::time::{Duration, Instant};

use polyknee_common::canopen::host::{DriveEvent, DriveHost, HostPhase};
use polyknee_common::canopen::host_config::DriveHostConfig;
use polyknee_common::canopen::{CanFrame, CanTransport, Cia402State};
use polyknee_common::clock::now_ns;
use polyknee_common::msg::drive_state;

use crate::backend::{DriveReport, MotorBackend};

/// A transport the backend can block on until a frame arrives.
pub trait CanLink: CanTransport {
    /// Waits until a frame may be readable or `timeout` passed.
    fn wait(&self, timeout: Duration);
}

impl CanLink for polyknee_common::canopen::cannelloni::UdpCannelloni {
    fn wait(&self, timeout: Duration) {
        self.wait_readable(timeout);
    }
}

/// The EPOS4 over CANopen.
pub struct Epos4<T> {
    host: DriveHost,
    bus: T,
    node_id: u8,
    lockstep: bool,
    tpdo1_seen: u64,
    last_now_ns: u64,
    /// Faults the host reported (EMCY, lost heartbeat, SDO aborts), as readable text.
    pub faults: Vec<String>,
}

impl<T: CanLink> Epos4<T> {
    /// Configures and enables the drive: the start-up script by SDO, NMT start, host heartbeat,
    /// CiA 402 to Operation Enabled. Fails with the drive's own reason (SDO abort, EMCY, no
    /// answer) after at most `timeout`.
    pub fn connect(
        cfg: &DriveHostConfig,
        bus: T,
        period_ns: u64,
        timeout: Duration,
    ) -> Result<Self, String> {
        let host = DriveHost::new(cfg).map_err(|e| format!("drive: {e}"))?;
        let mut me = Self {
            host,
            bus,
            node_id: cfg.node_id,
            lockstep: false,
            tpdo1_seen: 0,
            last_now_ns: 0,
            faults: Vec::new(),
        };
        let t0 = Instant::now();
        let now = me.now(now_ns());
        me.host
            .start(now)
            .map_err(|e| format!("cannot start the drive host: {e}"))?;
        let mut next_cycle = now;
        loop {
            let now = me.now(now_ns());
            me.pump(now)?;
            match me.host.status().phase {
                HostPhase::Running => return Ok(me),
                HostPhase::Enabling if now >= next_cycle => {
                    me.host.set_target_rpm(0.0);
                    me.host.cycle(now);
                    me.flush()?;
                    next_cycle = now + period_ns;
                }
                HostPhase::Faulted => {
                    return Err(format!(
                        "EPOS4 node {} start-up failed: {}",
                        me.node_id,
                        me.faults.join("; ")
                    ));
                }
                _ => {}
            }
            if t0.elapsed() > timeout {
                return Err(format!(
                    "EPOS4 node {} did not reach Operation Enabled within {timeout:?} (host phase {:?}{}); check the CAN wiring, bit rate and node id, or that plant-sim simulates the drive (`services.sim_epos4`)",
                    me.node_id,
                    me.host.status().phase,
                    if me.faults.is_empty() {
                        String::new()
                    } else {
                        format!(", {}", me.faults.join("; "))
                    }
                ));
            }
            me.bus.wait(Duration::from_micros(500));
        }
    }

    fn now(&mut self, t: u64) -> u64 {
        self.last_now_ns = self.last_now_ns.max(t);
        self.last_now_ns
    }

    fn flush(&mut self) -> Result<(), String> {
        while let Some(f) = self.host.poll_transmit() {
            self.bus
                .send(&f)
                .map_err(|e| format!("motor: CAN send: {e}"))?;
        }
        Ok(())
    }

    fn handle(&mut self, now: u64, f: &CanFrame) {
        if f.id() == 0x180 + u16::from(self.node_id) {
            self.tpdo1_seen += 1;
        }
        self.host.handle_frame(now, f);
    }

    /// Feeds every received frame and the timers to the host, sends what it wants to send.
    fn pump(&mut self, now: u64) -> Result<(), String> {
        while let Some(f) = self
            .bus
            .recv()
            .map_err(|e| format!("motor: CAN receive: {e}"))?
        {
            self.handle(now, &f);
        }
        self.host.handle_timeout(now);
        self.flush()?;
        while let Some(ev) = self.host.poll_event() {
            match ev {
                DriveEvent::Fault { .. } | DriveEvent::HeartbeatLost { .. } => {
                    let text = format!("{ev:?}");
                    tracing::error!("motor: drive fault: {text}");
                    self.faults.push(text);
                }
                other => tracing::info!("motor: drive {other:?}"),
            }
        }
        Ok(())
    }

    fn report(&self) -> DriveReport {
        let st = self.host.status();
        let v = f64::from(st.velocity_rpm);
        DriveReport {
            speed_start_rpm: v,
            speed_rpm: v,
            fault_code: if st.phase == HostPhase::Faulted {
                u32::from(st.error_code.max(1))
            } else {
                0
            },
        }
    }

    /// The drive's CiA 402 state as a [`drive_state`] code.
    pub fn drive_state(&self) -> u32 {
        match self.host.status().state {
            Some(Cia402State::OperationEnabled) => drive_state::RUNNING,
            Some(Cia402State::Fault | Cia402State::FaultReactionActive) => drive_state::FAULT,
            _ => drive_state::DISABLED,
        }
    }

    /// Disables the drive and stops it (NMT), waiting up to `timeout` for it to confirm.
    pub fn disable(&mut self, timeout: Duration) {
        let now = self.now(now_ns());
        if self.host.shutdown(now).is_err() {
            return;
        }
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            let now = self.now(now_ns());
            if self.pump(now).is_err() || self.host.status().phase == HostPhase::Stopped {
                return;
            }
            self.host.cycle(now);
            let _ = self.flush();
            self.bus.wait(Duration::from_millis(1));
        }
    }
}

impl<T: CanLink> MotorBackend for Epos4<T> {
    fn apply(&mut self, now_ns_in: u64, speed_rpm: f64, enabled: bool, _dt_s: f64) -> DriveReport {
        let now = self.now(now_ns_in);
        let seen = self.tpdo1_seen;
        self.host
            .set_target_rpm(if enabled { speed_rpm } else { 0.0 });
        self.host.cycle(now);
        if let Err(e) = self.flush().and_then(|_| self.pump(now)) {
            tracing::error!("{e}");
        }
        if self.lockstep {
            // wait for the TPDO of this SYNC (virtual time stays `now`)
            let t0 = Instant::now();
            while self.tpdo1_seen == seen && t0.elapsed() < Duration::from_millis(500) {
                self.bus.wait(Duration::from_millis(1));
                if let Err(e) = self.pump(now) {
                    tracing::error!("{e}");
                    break;
                }
            }
            if self.tpdo1_seen == seen {
                tracing::warn!(
                    "motor: no TPDO from node {} within 500 ms of SYNC",
                    self.node_id
                );
            }
        }
        self.report()
    }

    fn set_lockstep(&mut self, on: bool) {
        self.lockstep = on;
    }

    fn shutdown(&mut self) {
        self.disable(Duration::from_millis(500));
    }

    fn idle(&mut self, now_ns_in: u64) {
        let now = self.now(now_ns_in);
        self.host.set_target_rpm(0.0);
        self.host.cycle(now);
        if let Err(e) = self.flush().and_then(|_| self.pump(now)) {
            tracing::error!("{e}");
        }
    }
}

impl CanLink for crate::socketcan::SocketCanTransport {
    fn wait(&self, timeout: Duration) {
        self.wait_readable(timeout);
    }
}
