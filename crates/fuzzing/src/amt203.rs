//! AMT203 targets: MISO byte streams into `PositionRead` ([`amt203_read`]) and `SetZero`
//! ([`amt203_zero`]), and the virtual SPI link's datagrams into a simulated encoder that a
//! host reads through the link ([`amt203_link`]).

use polyknee_amt203::link::{self, DATAGRAM_LEN, Reply, Request};
use polyknee_amt203::{
    Amt203Device, Amt203DeviceConfig, Counts, DRAIN_POLLS, Fault, NOP, Next, PositionRead, RD_POS,
    ReadError, SET_ZERO, SetZero, ZERO_DONE,
};

use crate::input::Input;

/// Most bytes a sequence may take (the calling contract of `PositionRead`).
fn max_bytes(max_polls: u32) -> u32 {
    DRAIN_POLLS + 1 + max_polls.max(1) + 2
}

/// Target `amt203_read`: `max_polls` from the first byte, then MISO bytes, one per exchange,
/// into `PositionRead` (restarted after each end).
///
/// Invariants: the host clocks out only NOP and `rd_pos`, `rd_pos` once per sequence, and
/// ends within `DRAIN_POLLS + 1 + max_polls + 2` bytes; a decoded position is within
/// 0–4095 counts and is exactly the MSB/LSB pair that followed the echo of `rd_pos`; a byte
/// after the end is `OutOfSequence`.
pub fn amt203_read(data: &[u8]) {
    let mut inp = Input::new(data);
    let max_polls = 1 + u32::from(inp.u8() % 32);
    while !inp.is_empty() {
        let mut read = PositionRead::new(max_polls);
        let mut mosi = read.start();
        assert_eq!(mosi, NOP, "invariant `a read starts with the drain`");
        let mut sent: Vec<u8> = vec![mosi];
        let mut seen: Vec<u8> = Vec::new();
        loop {
            if inp.is_empty() {
                return;
            }
            let miso = inp.u8();
            seen.push(miso);
            assert!(
                seen.len() as u32 <= max_bytes(max_polls),
                "invariant `a read ends within its byte bound`: {} bytes, max_polls {max_polls}",
                seen.len()
            );
            match read.on_miso(miso) {
                Ok(Next::Send(b)) => {
                    assert!(
                        b == NOP || b == RD_POS,
                        "invariant `a read clocks out only NOP and rd_pos`: 0x{b:02X}"
                    );
                    sent.push(b);
                    mosi = b;
                }
                Ok(Next::Done(c)) => {
                    check_position(c, &sent, &seen);
                    break;
                }
                Err(_) => break,
            }
        }
        let _ = mosi;
        assert_eq!(
            read.on_miso(inp.u8()),
            Err(ReadError::OutOfSequence),
            "invariant `a byte after the end is out of sequence`"
        );
    }
}

fn check_position(c: Counts, sent: &[u8], seen: &[u8]) {
    assert!(
        c.get() < 4096,
        "invariant `a decoded position is within 0–4095 counts`: {}",
        c.get()
    );
    let n = seen.len();
    assert!(
        n >= 3,
        "invariant `a position follows an echo`: {seen:02X?}"
    );
    let (echo, msb, lsb) = (seen[n - 3], seen[n - 2], seen[n - 1]);
    assert_eq!(
        echo, RD_POS,
        "invariant `a position follows the echo of rd_pos`"
    );
    assert_eq!(
        c.get(),
        (u16::from(msb & 0x0F) << 8) | u16::from(lsb),
        "invariant `the position is the MSB/LSB after the echo`"
    );
    assert_eq!(msb & 0xF0, 0, "invariant `the MSB's upper nibble is zero`");
    assert_eq!(
        sent.iter().filter(|&&b| b == RD_POS).count(),
        1,
        "invariant `rd_pos is sent once per read`"
    );
}

/// Target `amt203_zero`: as [`amt203_read`], into `SetZero`.
///
/// Invariants: only NOP and `set_zero_point` are clocked out, the command once; the sequence
/// ends within its byte bound; `Done` only right after a 0x80 that followed the command.
pub fn amt203_zero(data: &[u8]) {
    let mut inp = Input::new(data);
    let max_polls = 1 + u32::from(inp.u8() % 32);
    while !inp.is_empty() {
        let mut zero = SetZero::new(max_polls);
        let first = zero.start();
        assert_eq!(first, NOP, "invariant `a set-zero starts with the drain`");
        let mut commands = 0u32;
        let mut n = 0u32;
        loop {
            if inp.is_empty() {
                return;
            }
            let miso = inp.u8();
            n += 1;
            assert!(
                n <= max_bytes(max_polls),
                "invariant `a set-zero ends within its byte bound`: {n} bytes"
            );
            match zero.on_miso(miso) {
                Ok(Next::Send(b)) => {
                    assert!(
                        b == NOP || b == SET_ZERO,
                        "invariant `set-zero clocks out only NOP and set_zero_point`: 0x{b:02X}"
                    );
                    commands += u32::from(b == SET_ZERO);
                    assert!(commands <= 1, "invariant `set_zero_point is sent once`");
                }
                Ok(Next::Done(())) => {
                    assert_eq!(miso, ZERO_DONE, "invariant `Done only on 0x80`");
                    assert_eq!(commands, 1, "invariant `Done only after the command`");
                    break;
                }
                Err(_) => break,
            }
        }
        assert_eq!(
            zero.on_miso(inp.u8()),
            Err(ReadError::OutOfSequence),
            "invariant `a byte after the end is out of sequence`"
        );
    }
}

/// A host reading the simulated encoder through the link, one request datagram per byte.
struct LinkHost {
    seq: u32,
}

impl LinkHost {
    /// One exchange over the link; `None` if the reply is not the answer to this request.
    fn exchange(&mut self, dev: &mut Amt203Device, mosi: u8) -> Option<u8> {
        self.seq = self.seq.wrapping_add(1);
        let req = Request {
            seq: self.seq,
            mosi,
        };
        let d = req.encode();
        assert_eq!(
            Request::decode(&d),
            Ok(req),
            "invariant `request round trip`"
        );
        let reply = link::serve(dev, &d).ok()?;
        let r = Reply::decode(&reply).ok()?;
        assert_eq!(
            r.seq, self.seq,
            "invariant `the reply repeats the request's seq`"
        );
        Some(r.miso)
    }

    /// A read cut short after `exchanges` exchanges, as a killed encoder service leaves it.
    fn cut_read(&mut self, dev: &mut Amt203Device, exchanges: u8) {
        let mut read = PositionRead::new(20);
        let mut mosi = read.start();
        for _ in 0..exchanges {
            let miso = self.exchange(dev, mosi).unwrap_or(0xFF);
            match read.on_miso(miso) {
                Ok(Next::Send(b)) => mosi = b,
                _ => break,
            }
        }
    }

    /// A full read; `disturbed` is set by the caller when someone else exchanged bytes.
    fn read(&mut self, dev: &mut Amt203Device) -> Result<Counts, ReadError> {
        let mut read = PositionRead::new(20);
        let mut mosi = read.start();
        loop {
            let miso = self.exchange(dev, mosi).unwrap_or(0xFF);
            match read.on_miso(miso)? {
                Next::Send(b) => mosi = b,
                Next::Done(c) => return Ok(c),
            }
        }
    }
}

/// Target `amt203_link`: the virtual SPI link. Ops: a raw datagram into `link::serve`, the
/// angle, a fault, stale FIFO bytes, a power cycle, an interrupted read, a full read.
///
/// Invariants: a datagram that is not a request gives an error and leaves the encoder
/// untouched; a reply decodes only from its exact encoding; an undisturbed full read that
/// succeeds gives exactly the encoder's position (a stale byte is never taken for an echo),
/// within 0–4095 counts.
pub fn amt203_link(data: &[u8]) {
    let mut inp = Input::new(data);
    let mut dev = Amt203Device::new(&device_config(&mut inp));
    let mut host = LinkHost { seq: 0 };
    // whether someone else exchanged bytes with the encoder since the host's last full read
    let mut disturbed = false;
    while !inp.is_empty() {
        match inp.u8() % 7 {
            0 => {
                let len = usize::from(inp.u8() % 12);
                disturbed |= serve_datagram(&mut dev, inp.bytes(len));
            }
            1 => dev.set_angle_deg(f64::from(inp.u16()) * 0.01 - 100.0),
            2 => dev.set_fault(fault(&mut inp)),
            3 => {
                let stale = stale_fifo(&mut inp);
                // an encoder starting up has just lost its FIFO: nothing can be stale in it
                if !dev.is_starting() {
                    dev.inject_stale(&stale);
                }
            }
            4 => {
                dev.power_cycle();
                disturbed = false;
            }
            5 => host.cut_read(&mut dev, inp.u8() % 24),
            _ => {
                check_full_read(&mut host, &mut dev, disturbed);
                disturbed = false;
            }
        }
    }
}

/// The simulated encoder's delays, from the fuzzer's first three bytes (0–3 bytes each).
fn device_config(inp: &mut Input) -> Amt203DeviceConfig {
    Amt203DeviceConfig {
        wait_bytes: u32::from(inp.u8() % 4),
        zero_wait_bytes: u32::from(inp.u8() % 4),
        startup_bytes: u32::from(inp.u8() % 4),
    }
}

/// A fault chosen by the fuzzer's next byte (a stuck MISO takes one more).
fn fault(inp: &mut Input) -> Fault {
    match inp.u8() % 4 {
        0 => Fault::None,
        1 => Fault::StuckMiso(inp.u8()),
        2 => Fault::NeverReady,
        _ => Fault::CorruptMsb,
    }
}

/// Stale FIFO bytes: what a real FIFO can hold, the tail of one to three queued responses
/// (echo, MSB ≤ 0x0F, LSB; or 0x80), never 0xA5 except as an LSB (findings 1 and 3 of
/// docs/RELIABILITY.md "Fuzzing": the harness, not the driver).
fn stale_fifo(inp: &mut Input) -> Vec<u8> {
    let mut queued = Vec::new();
    for _ in 0..1 + inp.u8() % 3 {
        match inp.u8() % 4 {
            0 => queued.push(ZERO_DONE),
            _ => queued.extend([RD_POS, inp.u8() & 0x0F, inp.u8()]),
        }
    }
    let skip = usize::from(inp.u8()) % queued.len();
    queued.split_off(skip)
}

/// The raw datagram `d` into `link::serve`, its invariants checked; true if the encoder
/// answered it (someone else's exchange: the host's next read is disturbed).
fn serve_datagram(dev: &mut Amt203Device, d: &[u8]) -> bool {
    let before = format!("{dev:?}");
    let answered = match link::serve(dev, d) {
        Ok(reply) => {
            let req = Request::decode(d)
                .unwrap_or_else(|e| panic!("invariant `serve answers only requests`: {e}"));
            let r = Reply::decode(&reply)
                .unwrap_or_else(|e| panic!("invariant `serve's reply decodes`: {e}"));
            assert_eq!(r.seq, req.seq, "invariant `the reply repeats the seq`");
            true
        }
        Err(_) => {
            assert_eq!(
                before,
                format!("{dev:?}"),
                "invariant `a datagram that is not a request changes nothing`"
            );
            false
        }
    };
    if let Ok(r) = Reply::decode(d) {
        assert_eq!(
            &r.encode()[..],
            d,
            "invariant `a reply decodes only from its exact encoding`"
        );
        assert_eq!(d.len(), DATAGRAM_LEN);
    }
    answered
}

/// A full read by `host`: a position within 0–4095 counts, and the encoder's own unless the
/// read was `disturbed`.
fn check_full_read(host: &mut LinkHost, dev: &mut Amt203Device, disturbed: bool) {
    let expected = dev.position();
    if let Ok(c) = host.read(dev) {
        assert!(c.get() < 4096, "invariant `position within 0–4095 counts`");
        if !disturbed {
            assert_eq!(
                c, expected,
                "invariant `a successful read gives the encoder's position`"
            );
        }
    }
}
