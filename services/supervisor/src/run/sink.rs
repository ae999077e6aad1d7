//! Where the rows of `polyknee run` go as they are joined: the streaming summary figures, the
//! `--csv` file (written row by row) and, only when asked ([`super::RunOptions::keep_rows`]),
//! a vector. Nothing here grows with the run's length unless rows are kept.

use std::path::PathBuf;

use crate::record::{CsvWriter, Row, SummaryStats};

use super::{CsvReport, RunError, RunOptions};

/// The rows' destinations during one run.
pub(super) struct RowSink {
    stats: SummaryStats,
    kept: Option<Vec<Row>>,
    csv: Option<Csv>,
    /// Real time: rows after the run's end (joined while the services stop) are dropped, s.
    limit_s: f64,
    last: Option<Row>,
}

/// The `--csv` file being written.
struct Csv {
    path: PathBuf,
    /// `None` once a write failed (nothing more is written).
    writer: Option<CsvWriter>,
    rows: usize,
    error: Option<String>,
}

impl RowSink {
    /// The sink of a run of `opts`; creates the CSV file (with its header) if one is asked for.
    pub(super) fn open(opts: &RunOptions) -> Result<Self, RunError> {
        let run = &opts.profile.run;
        let csv = match &opts.csv {
            Some(path) => Some(Csv {
                writer: Some(CsvWriter::create(path).map_err(|source| RunError::Csv {
                    path: path.clone(),
                    source,
                })?),
                path: path.clone(),
                rows: 0,
                error: None,
            }),
            None => None,
        };
        Ok(Self {
            stats: SummaryStats::new(run.settle_s),
            kept: opts.keep_rows.then(Vec::new),
            csv,
            limit_s: if run.lockstep {
                f64::INFINITY
            } else {
                run.duration_s + 1e-9
            },
            last: None,
        })
    }

    /// Takes the next row of the run (in tick order).
    pub(super) fn push(&mut self, row: Row) {
        if row.t_s > self.limit_s {
            return;
        }
        self.stats.push(&row);
        if let Some(csv) = &mut self.csv {
            csv.push(&row);
        }
        if let Some(kept) = &mut self.kept {
            kept.push(row);
        }
        self.last = Some(row);
    }

    /// The newest row taken.
    pub(super) fn last(&self) -> Option<&Row> {
        self.last.as_ref()
    }

    /// Rows taken.
    pub(super) fn samples(&self) -> usize {
        self.stats.samples()
    }

    /// The figures, the kept rows (empty unless asked for) and what became of the CSV file
    /// (flushed here).
    pub(super) fn finish(self) -> (SummaryStats, Vec<Row>, Option<CsvReport>) {
        let csv = self.csv.map(Csv::finish);
        (self.stats, self.kept.unwrap_or_default(), csv)
    }
}

impl Csv {
    fn push(&mut self, row: &Row) {
        let Some(w) = &mut self.writer else {
            return;
        };
        match w.push(row) {
            Ok(()) => self.rows += 1,
            Err(e) => {
                tracing::warn!(
                    "cannot write `{}` (row at t = {:.3} s): {e}; no more rows go to it",
                    self.path.display(),
                    row.t_s
                );
                self.error = Some(e.to_string());
                self.writer = None;
            }
        }
    }

    fn finish(mut self) -> CsvReport {
        if let Some(w) = self.writer.take()
            && let Err(e) = w.finish()
        {
            self.error.get_or_insert(e.to_string());
        }
        CsvReport {
            path: self.path,
            rows: self.rows,
            error: self.error,
        }
    }
}
