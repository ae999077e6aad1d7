//! The one-byte-per-transaction rule shared by the AMT203 links that implement `SpiDevice`.

use embedded_hal::spi::Operation;
use polyknee_amt203::NOP;

fn op_bytes(op: &Operation<'_, u8>) -> usize {
    match op {
        Operation::Read(r) => r.len(),
        Operation::Write(w) => w.len(),
        Operation::Transfer(r, w) => r.len().max(w.len()),
        Operation::TransferInPlace(b) => b.len(),
        Operation::DelayNs(_) => 0,
    }
}

/// Runs a transaction of at most one byte through `exchange` (MOSI → MISO; a read sends NOP).
/// A transaction of more bytes exchanges nothing and returns `multi(bytes)`.
pub fn transaction<E>(
    operations: &mut [Operation<'_, u8>],
    multi: impl FnOnce(usize) -> E,
    mut exchange: impl FnMut(u8) -> Result<u8, E>,
) -> Result<(), E> {
    let bytes: usize = operations.iter().map(op_bytes).sum();
    if bytes > 1 {
        return Err(multi(bytes));
    }
    for op in operations.iter_mut() {
        match op {
            Operation::Read(r) => {
                if let Some(b) = r.first_mut() {
                    *b = exchange(NOP)?;
                }
            }
            Operation::Write(w) => {
                if let Some(&b) = w.first() {
                    exchange(b)?;
                }
            }
            Operation::Transfer(r, w) => {
                if r.is_empty() && w.is_empty() {
                    continue;
                }
                let miso = exchange(w.first().copied().unwrap_or(NOP))?;
                if let Some(b) = r.first_mut() {
                    *b = miso;
                }
            }
            Operation::TransferInPlace(buf) => {
                if let Some(b) = buf.first_mut() {
                    *b = exchange(*b)?;
                }
            }
            // a delay inside a transaction keeps chip select low; nothing to simulate
            Operation::DelayNs(_) => {}
        }
    }
    Ok(())
}
