//! Recording targets: MCAP files into `polyknee replay` / `polyknee plot`'s reader
//! ([`mcap_replay`]) and CSV files into `polyknee plot`'s reader ([`csv_plot`]).

use std::io::Write;

use polyknee_plot::PlotData;
use polyknee_plot::csv::parse_rows;
use polyknee_recording::rows as replay;

/// Target `mcap_replay`: the bytes as a stand-alone `.mcap` file, through `replay::load`
/// (the reader `polyknee replay` and `polyknee plot` use; the file lives in a temporary
/// directory, removed afterwards).
///
/// Invariants: total (an `Ok` or an error naming the file, never a panic, never a hang);
/// rows come out in strictly increasing time.
pub fn mcap_replay(data: &[u8]) {
    let Ok(dir) = tempfile::tempdir() else {
        return;
    };
    let path = dir.path().join("fuzz.mcap");
    let Ok(mut f) = std::fs::File::create(&path) else {
        return;
    };
    if f.write_all(data).is_err() {
        return;
    }
    drop(f);
    match replay::load(&path) {
        Ok(r) => {
            for w in r.rows.windows(2) {
                assert!(
                    w[1].t_s > w[0].t_s,
                    "invariant `replayed rows in increasing time`: {} then {}",
                    w[0].t_s,
                    w[1].t_s
                );
            }
        }
        Err(e) => {
            let text = e.to_string();
            assert!(
                text.contains("fuzz.mcap") || text.contains("fuzz"),
                "invariant `a recording error names the file`: {text}"
            );
        }
    }
}

/// Target `csv_plot`: the bytes as a CSV file (UTF-8 only) into `parse_rows`, and the rows
/// into the plot's columns.
///
/// Invariants: total; an accepted file gives one plot sample per row in every column.
pub fn csv_plot(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(rows) = parse_rows(text) {
        let d = PlotData::from_rows("fuzz", "", &rows, 5000.0);
        for col in [
            &d.t_s,
            &d.ref_knee_deg,
            &d.knee_deg,
            &d.motor_rpm,
            &d.p1_bar,
        ] {
            assert_eq!(col.len(), rows.len(), "invariant `one plot sample per row`");
        }
    }
}
