//! Parsing of the dataset's text files: `*.timestamps` and the pose / GPS CSVs.
//!
//! Every parser takes the text and the path it came from, and every error names the path
//! and the 1-based line (FORMAT.md §10: split on whitespace or commas, accept a missing
//! final newline, read timestamps as integers, check CSV headers by name).

use crate::error::{Result, RobotcarError};
use std::path::Path;

/// One line of a `*.timestamps` file: the frame time and the download chunk holding it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TimestampEntry {
    /// Microseconds since the UNIX epoch.
    pub timestamp: i64,
    /// The 1-based tar chunk.
    pub chunk: u32,
}

/// Parses a `*.timestamps` file: one `<timestamp> <chunk>` per line, strictly increasing
/// timestamps. Blank lines are skipped.
pub fn parse_timestamps(text: &str, path: &Path) -> Result<Vec<TimestampEntry>> {
    let mut out: Vec<TimestampEntry> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let n = i + 1;
        let mut fields = line.split_whitespace();
        let Some(t) = fields.next() else { continue };
        let timestamp = parse_timestamp(t, path, n, "timestamp")?;
        let chunk = match fields.next() {
            Some(c) => c
                .parse::<u32>()
                .map_err(|_| RobotcarError::parse(path, n, format!("chunk `{c}` is not a non-negative integer")))?,
            None => return Err(RobotcarError::parse(path, n, "missing the chunk column (`<timestamp> <chunk>`)")),
        };
        if let Some(extra) = fields.next() {
            return Err(RobotcarError::parse(path, n, format!("unexpected third field `{extra}`")));
        }
        if let Some(prev) = out.last()
            && timestamp <= prev.timestamp
        {
            return Err(RobotcarError::parse(
                path,
                n,
                format!("timestamp {timestamp} is not after the previous one ({})", prev.timestamp),
            ));
        }
        out.push(TimestampEntry { timestamp, chunk });
    }
    Ok(out)
}

/// Parses an integer microsecond timestamp (leading zeros allowed), naming the column.
pub(crate) fn parse_timestamp(field: &str, path: &Path, line: usize, column: &str) -> Result<i64> {
    match field.trim().parse::<i64>() {
        Ok(t) if t >= 0 => Ok(t),
        _ => Err(RobotcarError::parse(path, line, format!("column `{column}`: `{field}` is not a timestamp in µs"))),
    }
}

/// A CSV file whose header was checked: its rows with their line numbers.
#[derive(Debug)]
pub(crate) struct Csv<'a> {
    path: &'a Path,
    header: Vec<&'a str>,
    rows: Vec<(usize, Vec<&'a str>)>,
}

impl<'a> Csv<'a> {
    /// Splits `text` into rows and checks that the header's first columns are `expected`
    /// (more columns may follow when `allow_extra`), and that every row has as many fields
    /// as the header.
    pub(crate) fn parse(text: &'a str, path: &'a Path, expected: &[&str], allow_extra: bool) -> Result<Self> {
        let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
        let Some((_, first)) = lines.next() else {
            return Err(RobotcarError::parse(
                path,
                1,
                format!("empty file, expected the header `{}`", expected.join(",")),
            ));
        };
        let header: Vec<&str> = first.trim_start_matches('\u{feff}').split(',').map(str::trim).collect();
        for (k, name) in expected.iter().enumerate() {
            match header.get(k) {
                Some(h) if h == name => {}
                Some(h) => {
                    return Err(RobotcarError::parse(
                        path,
                        1,
                        format!(
                            "header column {} is `{h}`, expected `{name}` (header `{}`)",
                            k + 1,
                            expected.join(",")
                        ),
                    ));
                }
                None => {
                    return Err(RobotcarError::parse(path, 1, format!("header is missing the column `{name}`")));
                }
            }
        }
        if !allow_extra && header.len() > expected.len() {
            return Err(RobotcarError::parse(
                path,
                1,
                format!("header has {} columns, expected {} (`{}`)", header.len(), expected.len(), expected.join(",")),
            ));
        }
        let mut rows = Vec::new();
        for (i, line) in lines {
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != header.len() {
                return Err(RobotcarError::parse(
                    path,
                    i + 1,
                    format!("{} fields, the header has {}", fields.len(), header.len()),
                ));
            }
            rows.push((i + 1, fields));
        }
        Ok(Csv { path, header, rows })
    }

    /// The rows: (1-based line, fields).
    pub(crate) fn rows(&self) -> &[(usize, Vec<&'a str>)] {
        &self.rows
    }

    /// Field `column` of a row, as a finite float.
    pub(crate) fn float(&self, row: &(usize, Vec<&str>), column: usize) -> Result<f64> {
        let s = row.1[column];
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(RobotcarError::parse(
                self.path,
                row.0,
                format!("column `{}`: `{s}` is not a finite number", self.header[column]),
            )),
        }
    }

    /// Field `column` of a row, as a timestamp.
    pub(crate) fn timestamp(&self, row: &(usize, Vec<&str>), column: usize) -> Result<i64> {
        parse_timestamp(row.1[column], self.path, row.0, self.header[column])
    }

    /// An error on a row.
    pub(crate) fn error(&self, line: usize, reason: impl Into<String>) -> RobotcarError {
        RobotcarError::parse(self.path, line, reason)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_parse_without_final_newline() {
        let t = parse_timestamps("1418132416737115 1\n1418132416799606 2", Path::new("s.timestamps")).unwrap();
        assert_eq!(
            t,
            vec![
                TimestampEntry { timestamp: 1418132416737115, chunk: 1 },
                TimestampEntry { timestamp: 1418132416799606, chunk: 2 }
            ]
        );
    }

    #[test]
    fn timestamp_errors_name_file_and_line() {
        let e = parse_timestamps("10 1\nx 1\n", Path::new("a.timestamps")).unwrap_err().to_string();
        assert_eq!(e, "a.timestamps:2: column `timestamp`: `x` is not a timestamp in µs");
        let e = parse_timestamps("10 1\n9 1\n", Path::new("a.timestamps")).unwrap_err().to_string();
        assert!(e.starts_with("a.timestamps:2: timestamp 9 is not after"), "{e}");
        let e = parse_timestamps("10\n", Path::new("a.timestamps")).unwrap_err().to_string();
        assert!(e.contains(":1: missing the chunk"), "{e}");
    }

    #[test]
    fn csv_checks_header_and_field_count() {
        let p = Path::new("vo.csv");
        let e = Csv::parse("a,c\n1,2\n", p, &["a", "b"], false).unwrap_err().to_string();
        assert!(e.starts_with("vo.csv:1: header column 2 is `c`, expected `b`"), "{e}");
        let e = Csv::parse("a,b\n1,2\n1\n", p, &["a", "b"], false).unwrap_err().to_string();
        assert_eq!(e, "vo.csv:3: 1 fields, the header has 2");
        let csv = Csv::parse("a,b\n1,nan\n", p, &["a", "b"], false).unwrap();
        let e = csv.float(&csv.rows()[0], 1).unwrap_err().to_string();
        assert_eq!(e, "vo.csv:2: column `b`: `nan` is not a finite number");
    }
}
