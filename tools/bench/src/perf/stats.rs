//! Figures of the benches: percentiles of latency samples, CPU time and resident memory of a
//! process (from `/proc`), and the raw sample files the bench's helper processes write.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use polyknee_common::stats::percentile;

use super::{PerfError, file_err};
use serde::{Deserialize, Serialize};

/// Percentiles of a set of durations, µs (nearest-rank: the p-th percentile is the smallest
/// sample with at least p % of the samples at or below it; [`polyknee_common::stats::percentile`],
/// the one definition every bench and `polyknee top` use).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Number of samples.
    pub samples: usize,
    /// Smallest, µs.
    pub min_us: f64,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Largest, µs.
    pub max_us: f64,
    /// Mean, µs.
    pub mean_us: f64,
}

impl Percentiles {
    /// Percentiles of `ns` (sorted in place); all NaN when empty.
    pub fn of_ns(ns: &mut [u64]) -> Self {
        ns.sort_unstable();
        let n = ns.len();
        let at = |q: f64| percentile(ns, q).map_or(f64::NAN, |v| v as f64 / 1e3);
        let mean = if n == 0 {
            f64::NAN
        } else {
            ns.iter().map(|&v| v as f64).sum::<f64>() / n as f64 / 1e3
        };
        Self {
            samples: n,
            min_us: at(0.0),
            p50_us: at(0.5),
            p99_us: at(0.99),
            p999_us: at(0.999),
            max_us: at(1.0),
            mean_us: mean,
        }
    }

    /// `min / p50 / p99 / p99.9 / max` with one decimal.
    pub fn row(&self) -> String {
        format!(
            "{:.1} / {:.1} / {:.1} / {:.1} / {:.1}",
            self.min_us, self.p50_us, self.p99_us, self.p999_us, self.max_us
        )
    }
}

/// How many of `ns` are above `limit_ns`.
pub fn count_over(ns: &[u64], limit_ns: u64) -> u64 {
    ns.iter().filter(|&&v| v > limit_ns).count() as u64
}

/// CPU time of the calling process so far (CLOCK_PROCESS_CPUTIME_ID), ns.
pub fn process_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// utime + stime of process `pid` (`self` for the caller) from `/proc/<pid>/stat`, in clock
/// ticks (`sysconf(_SC_CLK_TCK)`, usually 100 per second).
pub fn stat_cpu_ticks(pid: &str) -> Result<u64, PerfError> {
    let path = PathBuf::from(format!("/proc/{pid}/stat"));
    let text = std::fs::read_to_string(&path).map_err(file_err(&path))?;
    parse_stat_ticks(&text).ok_or_else(|| PerfError::Contents {
        path,
        what: "no utime/stime fields".into(),
    })
}

/// utime + stime (fields 14 and 15) of a `/proc/<pid>/stat` line.
pub fn parse_stat_ticks(text: &str) -> Option<u64> {
    // the command name (field 2) is in parentheses and may hold spaces
    let rest = &text[text.rfind(')')? + 1..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    // rest starts at field 3 (state): utime is field 14 → index 11
    let utime: u64 = f.get(11)?.parse().ok()?;
    let stime: u64 = f.get(12)?.parse().ok()?;
    Some(utime + stime)
}

/// Clock ticks per second of `/proc/<pid>/stat`.
pub fn clock_ticks_per_s() -> u64 {
    // SAFETY: sysconf has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 { t as u64 } else { 100 }
}

/// Resident memory of a process, KiB, from `/proc/<pid>/status`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Memory {
    /// VmRSS: resident now, KiB.
    pub rss_kib: u64,
    /// VmHWM: the largest resident size so far, KiB.
    pub hwm_kib: u64,
    /// RssAnon: of VmRSS, private memory (heap, stacks), KiB.
    pub anon_kib: u64,
    /// RssFile: of VmRSS, mapped files (the executable's and libraries' pages), KiB.
    pub file_kib: u64,
    /// RssShmem: of VmRSS, shared memory (iceoryx2's segments), KiB.
    pub shmem_kib: u64,
}

/// VmRSS and VmHWM of `pid`.
pub fn memory(pid: u32) -> Result<Memory, PerfError> {
    let path = PathBuf::from(format!("/proc/{pid}/status"));
    let text = std::fs::read_to_string(&path).map_err(file_err(&path))?;
    parse_status(&text).ok_or_else(|| PerfError::Contents {
        path,
        what: "no VmRSS/VmHWM lines".into(),
    })
}

/// VmRSS and VmHWM of a `/proc/<pid>/status` text.
pub fn parse_status(text: &str) -> Option<Memory> {
    let field = |name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse::<u64>().ok())
    };
    Some(Memory {
        rss_kib: field("VmRSS:")?,
        hwm_kib: field("VmHWM:")?,
        anon_kib: field("RssAnon:").unwrap_or(0),
        file_kib: field("RssFile:").unwrap_or(0),
        shmem_kib: field("RssShmem:").unwrap_or(0),
    })
}

/// Writes `ns` as little-endian u64 to `path`.
pub fn write_samples(path: &Path, ns: &[u64]) -> Result<(), PerfError> {
    let mut bytes = Vec::with_capacity(ns.len() * 8);
    for v in ns {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::File::create(path)
        .and_then(|mut f| f.write_all(&bytes))
        .map_err(file_err(path))
}

/// Reads a file of [`write_samples`].
pub fn read_samples(path: &Path) -> Result<Vec<u64>, PerfError> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(file_err(path))?;
    if bytes.len() % 8 != 0 {
        return Err(PerfError::Contents {
            path: path.to_path_buf(),
            what: format!("{} bytes is not a whole number of samples", bytes.len()),
        });
    }
    Ok(bytes
        .chunks_exact(8)
        .map(|c| {
            let mut b = [0u8; 8];
            b.copy_from_slice(c);
            u64::from_le_bytes(b)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles_of_known_data() {
        // 1..=1000 µs in a shuffled order
        let mut ns: Vec<u64> = (1..=1000u64)
            .map(|i| (i * 7919 % 1000 + 1) * 1000)
            .collect();
        let p = Percentiles::of_ns(&mut ns);
        assert_eq!(p.samples, 1000);
        assert_eq!(
            (p.min_us, p.p50_us, p.p99_us, p.p999_us, p.max_us),
            (1.0, 500.0, 990.0, 999.0, 1000.0)
        );
        assert!((p.mean_us - 500.5).abs() < 1e-9);
        // one outlier in 100 does not move the median, and the p99 sits below it
        let mut ns: Vec<u64> = (0..100)
            .map(|i| if i == 42 { 5_000_000 } else { 2000 })
            .collect();
        let p = Percentiles::of_ns(&mut ns);
        assert_eq!((p.p50_us, p.p99_us, p.max_us), (2.0, 2.0, 5000.0));
        let p = Percentiles::of_ns(&mut [7000]);
        assert_eq!((p.min_us, p.p50_us, p.p999_us), (7.0, 7.0, 7.0));
        assert!(Percentiles::of_ns(&mut []).p50_us.is_nan());
        assert_eq!(count_over(&[1, 5, 10, 11], 10), 1);
    }

    #[test]
    fn proc_parsers_read_the_fields() {
        let stat = "1234 (polyknee bench) S 1 2 3 4 5 6 7 8 9 10 250 31 0 0 20 0 1 0 99";
        assert_eq!(parse_stat_ticks(stat), Some(281));
        assert_eq!(parse_stat_ticks("garbage"), None);
        let status = "Name:\tx\nVmHWM:\t  5120 kB\nVmRSS:\t  4096 kB\nRssAnon:\t 1000 kB\nRssFile:\t 3000 kB\nRssShmem:\t 96 kB\n";
        assert_eq!(
            parse_status(status),
            Some(Memory {
                rss_kib: 4096,
                hwm_kib: 5120,
                anon_kib: 1000,
                file_kib: 3000,
                shmem_kib: 96,
            })
        );
        assert_eq!(parse_status("Name: x\n"), None);
        assert!(stat_cpu_ticks("self").is_ok());
        assert!(memory(std::process::id()).is_ok_and(|m| m.rss_kib > 0));
    }

    #[test]
    fn sample_files_round_trip() {
        let dir = std::env::temp_dir().join(format!("polyknee-perf-stats-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.samples");
        write_samples(&p, &[1, u64::MAX, 42]).unwrap();
        assert_eq!(read_samples(&p).unwrap(), vec![1, u64::MAX, 42]);
        std::fs::write(&p, [0u8; 5]).unwrap();
        assert!(
            read_samples(&p)
                .unwrap_err()
                .to_string()
                .contains("not a whole number")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
