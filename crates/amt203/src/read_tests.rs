use proptest::prelude::*;

use super::*;
use crate::codec::{NOP, RD_POS, SET_ZERO, WAIT, ZERO_DONE};

/// Feeds `miso` byte by byte; returns the MOSI bytes sent and the outcome (None = unfinished).
fn run_read(max_polls: u32, miso: &[u8]) -> (Vec<u8>, Option<Result<Counts, ReadError>>) {
    let mut r = PositionRead::new(max_polls);
    let mut sent = vec![r.start()];
    for &b in miso {
        match r.on_miso(b) {
            Ok(Next::Send(m)) => sent.push(m),
            Ok(Next::Done(c)) => return (sent, Some(Ok(c))),
            Err(e) => return (sent, Some(Err(e))),
        }
    }
    (sent, None)
}

#[test]
fn reads_position_after_one_wait_byte() {
    let (sent, out) = run_read(20, &[WAIT, WAIT, WAIT, RD_POS, 0x0A, 0xBC]);
    assert_eq!(sent, [NOP, RD_POS, NOP, NOP, NOP, NOP]);
    assert_eq!(out, Some(Ok(Counts(0x0ABC))));
}

#[test]
fn drains_stale_fifo_before_the_command() {
    // a stale echo + MSB/LSB of an interrupted read come out first; the command waits for idle
    let (sent, out) = run_read(20, &[RD_POS, 0x03, 0x21, WAIT, WAIT, RD_POS, 0x07, 0xFF]);
    assert_eq!(sent, [NOP, NOP, NOP, NOP, RD_POS, NOP, NOP, NOP]);
    assert_eq!(out, Some(Ok(Counts(0x07FF))));
}

#[test]
fn stuck_high_miso_fails_the_drain_with_a_hint() {
    let (sent, out) = run_read(20, &[0xFF; 40]);
    assert_eq!(sent.len(), DRAIN_POLLS as usize);
    let e = out.expect("finished").expect_err("no position from 0xFF");
    assert_eq!(
        e,
        ReadError::NotIdle {
            polls: 17,
            seen: Seen::Every(0xFF)
        }
    );
    let msg = e.to_string();
    assert!(msg.contains("every byte 0xFF"), "{msg}");
    assert!(msg.contains("5 V supply"), "{msg}");
    assert!(msg.contains("level shifter"), "{msg}");
}

#[test]
fn never_ready_stops_after_max_polls() {
    let (sent, out) = run_read(20, &[WAIT; 100]);
    // 1 drain + the command + 20 polls
    assert_eq!(sent.len(), 22);
    assert_eq!(out, Some(Err(ReadError::NoEcho { polls: 20 })));
    assert!(
        ReadError::NoEcho { polls: 20 }
            .to_string()
            .starts_with("AMT203 gave no echo after 20 polls")
    );
}

#[test]
fn a_busy_reply_to_the_command_is_a_desync() {
    let (_, out) = run_read(20, &[WAIT, 0x42]);
    assert_eq!(
        out,
        Some(Err(ReadError::Unexpected {
            byte: 0x42,
            phase: Phase::Command
        }))
    );
    let (_, out) = run_read(20, &[WAIT, WAIT, 0x0B]);
    assert_eq!(
        out,
        Some(Err(ReadError::Unexpected {
            byte: 0x0B,
            phase: Phase::Echo
        }))
    );
}

#[test]
fn non_zero_msb_nibble_is_a_framing_error() {
    let (_, out) = run_read(20, &[WAIT, WAIT, RD_POS, 0x5A, 0x00]);
    assert_eq!(out, Some(Err(ReadError::Framing { msb: 0x5A })));
}

#[test]
fn bytes_after_the_end_are_out_of_sequence() {
    let mut r = PositionRead::new(5);
    assert_eq!(r.on_miso(WAIT), Err(ReadError::OutOfSequence));
    r.start();
    assert_eq!(r.on_miso(WAIT), Ok(Next::Send(RD_POS)));
    for b in [WAIT, RD_POS, 0x00] {
        assert!(matches!(r.on_miso(b), Ok(Next::Send(NOP))));
    }
    assert_eq!(r.on_miso(0x01), Ok(Next::Done(Counts(1))));
    assert_eq!(r.on_miso(WAIT), Err(ReadError::OutOfSequence));
}

#[test]
fn set_zero_polls_until_0x80() {
    let mut z = SetZero::new(20);
    let mut sent = vec![z.start()];
    let mut done = false;
    for b in [WAIT, WAIT, WAIT, WAIT, ZERO_DONE] {
        match z.on_miso(b) {
            Ok(Next::Send(m)) => sent.push(m),
            Ok(Next::Done(())) => done = true,
            Err(e) => panic!("{e}"),
        }
    }
    assert!(done);
    assert_eq!(sent, [NOP, SET_ZERO, NOP, NOP, NOP]);
}

#[test]
fn set_zero_gives_up_and_rejects_an_echo() {
    let mut z = SetZero::new(3);
    z.start();
    let mut last = Ok(Next::Send(0));
    for b in [WAIT; 10] {
        last = z.on_miso(b);
        if last.is_err() {
            break;
        }
    }
    assert_eq!(last, Err(ReadError::ZeroNotConfirmed { polls: 3 }));
    let mut z = SetZero::new(3);
    z.start();
    let _ = z.on_miso(WAIT);
    let _ = z.on_miso(WAIT);
    assert!(z.is_polling());
    assert_eq!(
        z.on_miso(RD_POS),
        Err(ReadError::Unexpected {
            byte: RD_POS,
            phase: Phase::ZeroConfirm
        })
    );
}

fn miso_byte() -> impl Strategy<Value = u8> {
    prop_oneof![
        3 => Just(WAIT),
        2 => Just(RD_POS),
        1 => Just(0x00),
        1 => Just(0xFF),
        1 => Just(ZERO_DONE),
        2 => 0x00u8..=0x0F,
        2 => any::<u8>(),
    ]
}

proptest! {
    /// Any MISO stream: no panic, an end within the bound, and a position only from the two
    /// bytes after an echo that followed `rd_pos` sent after a drain to idle.
    #[test]
    fn position_read_never_invents_a_position(
        miso in proptest::collection::vec(miso_byte(), 0..80),
        max_polls in 1u32..30,
    ) {
        let (sent, out) = run_read(max_polls, &miso);
        let bound = (DRAIN_POLLS + 1 + max_polls + 2) as usize;
        prop_assert!(sent.len() <= bound);
        if miso.len() >= bound {
            prop_assert!(out.is_some(), "no end after {} bytes", miso.len());
        }
        if let Some(Ok(c)) = out {
            let k = sent.len() - 1; // index of the LSB reply
            prop_assert!(k >= 4);
            prop_assert_eq!(miso[k - 2], RD_POS);
            prop_assert_eq!(Ok(c), Counts::from_bytes(miso[k - 1], miso[k]));
            prop_assert!(c.0 < 4096);
            let j = sent.iter().position(|&m| m == RD_POS).expect("rd_pos was sent");
            prop_assert!(j >= 1 && j < k - 2);
            prop_assert_eq!(miso[j - 1], WAIT); // drained to idle before the command
            prop_assert!(miso[j..k - 2].iter().all(|&b| b == WAIT));
            prop_assert!(sent[..j].iter().chain(&sent[j + 1..]).all(|&m| m == NOP));
        }
    }

    /// Any MISO stream into set-zero: no panic, bounded, Done only on 0x80 after the command.
    #[test]
    fn set_zero_is_total(miso in proptest::collection::vec(miso_byte(), 0..60)) {
        let mut z = SetZero::new(20);
        let mut sent = vec![z.start()];
        for (i, &b) in miso.iter().enumerate() {
            match z.on_miso(b) {
                Ok(Next::Send(m)) => sent.push(m),
                Ok(Next::Done(())) => {
                    prop_assert_eq!(b, ZERO_DONE);
                    prop_assert!(sent[..i].contains(&SET_ZERO));
                    break;
                }
                Err(_) => break,
            }
        }
        prop_assert!(sent.len() <= (DRAIN_POLLS + 1 + 20) as usize);
    }
}
