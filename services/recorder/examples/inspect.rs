//! `cargo run -p polyknee-recorder --example inspect -- FILE.mcap`: what a recording holds
//! (channels, counts, metadata, span, bytes per second), read with our truncation-safe reader.
use std::io::Write;
use std::process::ExitCode;

fn main() -> ExitCode {
    match inspect() {
        Ok(code) => code,
        // stdout closed (`| head`): nothing more to say
        Err(_) => ExitCode::SUCCESS,
    }
}

fn inspect() -> std::io::Result<ExitCode> {
    let mut out = std::io::stdout().lock();
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: inspect FILE.mcap");
        return Ok(ExitCode::FAILURE);
    };
    let rec = match polyknee_recorder::read_recording(&path) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("{e}");
            return Ok(ExitCode::FAILURE);
        }
    };
    let bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
    writeln!(out, "{path}: {bytes} bytes, truncated: {}", rec.truncated)?;
    for (k, v) in &rec.metadata {
        writeln!(out, "  meta {k} = {v}")?;
    }
    for c in &rec.channels {
        let mut times = rec.messages_on(&c.topic).map(|m| m.log_time_ns);
        let first = times.next();
        let last = times.last().or(first);
        let span_s = match (first, last) {
            (Some(a), Some(b)) => (b.saturating_sub(a)) as f64 * 1e-9,
            _ => 0.0,
        };
        writeln!(
            out,
            "  {:<45} {:>7} msgs  {:>8.3} s  {}",
            c.topic, c.message_count, span_s, c.schema_name
        )?;
    }
    let lo = rec
        .messages
        .iter()
        .map(|m| m.log_time_ns)
        .min()
        .unwrap_or(0);
    let hi = rec
        .messages
        .iter()
        .map(|m| m.log_time_ns)
        .max()
        .unwrap_or(0);
    let span_s = (hi.saturating_sub(lo)) as f64 * 1e-9;
    writeln!(
        out,
        "  {} messages over {span_s:.3} s (log time)",
        rec.messages.len()
    )?;
    if span_s > 0.0 {
        writeln!(
            out,
            "  {:.0} bytes per second of log time",
            bytes as f64 / span_s
        )?;
    }
    Ok(ExitCode::SUCCESS)
}
