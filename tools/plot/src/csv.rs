//! Reads back the rows of a run from the CSV `polyknee run --csv FILE` writes
//! ([`polyknee_runlog::write_csv`]); columns are found by name, so older files with fewer columns
//! still load (a missing optional column reads as NaN).

use std::path::Path;

use polyknee_runlog::Row;

use crate::PlotError;

/// What is wrong with a CSV file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CsvError {
    /// No header line.
    #[error("empty file; write one with `polyknee run --csv FILE`")]
    Empty,
    /// A required column is missing from the header.
    #[error("no column `{0}` in the header; expected a file written by `polyknee run --csv FILE`")]
    NoColumn(String),
    /// A line has fewer fields than the column needs.
    #[error("line {line}: {fields} fields, expected {expected}")]
    Fields {
        /// Line number, 1-based.
        line: usize,
        /// Fields found.
        fields: usize,
        /// Columns of the header.
        expected: usize,
    },
    /// A field is not a number.
    #[error("line {line}: `{field}` is not a number (column `{column}`)")]
    NotANumber {
        /// Line number, 1-based.
        line: usize,
        /// The field's text.
        field: String,
        /// Its column.
        column: String,
    },
}

/// Columns a plot cannot do without.
const REQUIRED: &[&str] = &["t_s", "ref_knee_deg", "knee_deg"];

/// The rows of the CSV file `path`.
pub fn read_rows(path: &Path) -> Result<Vec<Row>, PlotError> {
    let text = std::fs::read_to_string(path).map_err(|source| PlotError::ReadCsv {
        path: path.to_path_buf(),
        source,
    })?;
    parse_rows(&text).map_err(|source| PlotError::Csv {
        path: path.to_path_buf(),
        source,
    })
}

/// The rows of CSV text with a header line.
pub fn parse_rows(text: &str) -> Result<Vec<Row>, CsvError> {
    let mut lines = text.lines().enumerate();
    let header: Vec<&str> = match lines.next() {
        Some((_, h)) => h.split(',').map(str::trim).collect(),
        None => return Err(CsvError::Empty),
    };
    let col = |name: &str| header.iter().position(|h| *h == name);
    for name in REQUIRED {
        if col(name).is_none() {
            return Err(CsvError::NoColumn((*name).to_string()));
        }
    }
    let idx = [
        col("t_s"),
        col("ref_knee_deg"),
        col("knee_deg"),
        col("true_knee_deg"),
        col("error_deg"),
        col("motor_rpm"),
        col("cmd_rpm"),
        col("p1_bar"),
        col("p2_bar"),
        col("saturated"),
    ];
    let mut rows = Vec::new();
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let get = |i: Option<usize>| -> Result<f64, CsvError> {
            let Some(i) = i else { return Ok(f64::NAN) };
            let f = fields.get(i).ok_or(CsvError::Fields {
                line: n + 1,
                fields: fields.len(),
                expected: header.len(),
            })?;
            f.parse::<f64>().map_err(|_| CsvError::NotANumber {
                line: n + 1,
                field: (*f).to_string(),
                column: header[i].to_string(),
            })
        };
        let v: Vec<f64> = idx.iter().map(|i| get(*i)).collect::<Result<_, _>>()?;
        let error_deg = if v[4].is_nan() { v[2] - v[1] } else { v[4] };
        rows.push(Row {
            t_s: v[0],
            ref_knee_deg: v[1],
            knee_deg: v[2],
            true_knee_deg: v[3],
            error_deg,
            motor_rpm: v[5],
            cmd_rpm: v[6],
            p1_bar: v[7],
            p2_bar: v[8],
            saturated: u32::from(v[9].is_finite() && v[9] != 0.0),
            ..Row::default()
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_what_write_csv_writes() {
        let dir = std::env::temp_dir().join(format!("polyknee-plot-csv-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let path = dir.join("rows.csv");
        let rows: Vec<Row> = (0..5)
            .map(|k| Row {
                t_s: k as f64 * 0.002,
                ref_knee_deg: 10.0 + k as f64,
                knee_deg: 10.5 + k as f64,
                error_deg: 0.5,
                motor_rpm: 100.0 * k as f64,
                cmd_rpm: 110.0,
                p1_bar: f64::NAN,
                p2_bar: 2.0,
                saturated: (k == 3) as u32,
                ..Row::default()
            })
            .collect();
        polyknee_runlog::write_csv(&path, &rows).expect("write the CSV");
        let back = read_rows(&path).expect("read the CSV back");
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(back.len(), 5);
        assert!((back[4].knee_deg - 14.5).abs() < 1e-9);
        assert!(back[2].p1_bar.is_nan());
        assert_eq!(back[3].saturated, 1);
        assert_eq!(back[2].saturated, 0);
    }

    #[test]
    fn bad_files_name_the_problem() {
        let text =
            |r: Result<Vec<Row>, CsvError>| r.err().map(|e| e.to_string()).unwrap_or_default();
        let e = text(parse_rows("a,b\n1,2\n"));
        assert!(e.contains("no column `t_s`"), "{e}");
        let e = text(parse_rows("t_s,ref_knee_deg,knee_deg\n0,1,x\n"));
        assert!(e.contains("line 2") && e.contains("`x`"), "{e}");
        assert_eq!(
            parse_rows("t_s,ref_knee_deg,knee_deg\n0,1\n").err(),
            Some(CsvError::Fields {
                line: 2,
                fields: 2,
                expected: 3
            })
        );
        assert_eq!(parse_rows("").err(), Some(CsvError::Empty));
    }
}
