//! Delimited text: `.csv` (with or without a header row), `.txt` and `.dat` columns. Fields are
//! split by `,`, `;` or whitespace (tabs and runs of spaces), detected from the first data
//! line; CRLF endings, a UTF-8 BOM, blank lines and `#`/`%` comment lines are tolerated.
//! Only the columns that are needed are parsed (no per-cell allocation); every row's width is
//! still checked. Also the `.csv` writer.

use std::fmt::Write as _;
use std::path::Path;

use super::RecordError;

/// Which columns to take.
#[derive(Debug, Clone, Default)]
pub(crate) struct TextSpec {
    pub column: Option<usize>,
    pub tach_column: Option<usize>,
}

/// What a text record holds.
#[derive(Debug, Clone, Default)]
pub(crate) struct TextData {
    pub signal: Vec<f64>,
    pub tach: Option<Vec<f64>>,
    pub time: Option<Vec<f64>>,
    /// Header name of the signal column, lower-cased (None without a header).
    pub signal_name: Option<String>,
    /// Largest rounding step of the time cells as written (`0.000049` → 1e-6): the
    /// uniformity check allows steps to differ by this much.
    pub time_quantum: f64,
}

/// A cell without the quotes a spreadsheet may put around it (`"1.5"` → `1.5`).
#[inline]
fn unquote(c: &str) -> &str {
    let b = c.as_bytes();
    if b.len() >= 2 && (b[0] == b'"' || b[0] == b'\'') && b[b.len() - 1] == b[0] {
        c[1..c.len() - 1].trim()
    } else {
        c
    }
}

/// The unit in the last place of a decimal cell: 10^(exponent − digits after the point)
/// (`0.000049` → 1e-6, `4.8828125e-05` → 1e-12, `12` → 1).
fn last_place(c: &str) -> f64 {
    let (mant, exp) = match c.find(['e', 'E']) {
        Some(i) => (&c[..i], c[i + 1..].parse::<i32>().unwrap_or(0)),
        None => (c, 0),
    };
    let decimals = mant.find('.').map(|i| mant.len() - i - 1).unwrap_or(0) as i32;
    10f64.powi(exp.saturating_sub(decimals).clamp(-300, 300))
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Delim {
    Whitespace,
    Char(char),
}

fn col_err(path: &Path, msg: impl Into<String>) -> RecordError {
    RecordError::Column {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

/// Call `f(index, cell)` for each field of `line`; returns the number of fields.
#[inline]
fn for_each_field<'a>(
    line: &'a str,
    delim: Delim,
    mut f: impl FnMut(usize, &'a str) -> Result<(), RecordError>,
) -> Result<usize, RecordError> {
    let mut n = 0;
    match delim {
        Delim::Whitespace => {
            for c in line.split_ascii_whitespace() {
                f(n, c)?;
                n += 1;
            }
        }
        Delim::Char(d) => {
            for c in line.split(d) {
                f(n, c.trim())?;
                n += 1;
            }
        }
    }
    Ok(n)
}

fn is_skipped(line: &str) -> bool {
    line.is_empty() || line.starts_with('#') || line.starts_with('%')
}

/// The signal column: the one asked for, else the header's `pressure_pa`/`pressure`, the
/// only column, or the one beside `time_s`.
fn signal_column(
    path: &Path,
    spec: &TextSpec,
    names: &Option<Vec<String>>,
    ncols: usize,
    time_idx: Option<usize>,
) -> Result<usize, RecordError> {
    let find = |name: &str| {
        names
            .as_ref()
            .and_then(|n| n.iter().position(|x| x == name))
    };
    Ok(match spec.column {
        Some(c) => c,
        None => {
            if let Some(i) = find("pressure_pa").or_else(|| find("pressure")) {
                i
            } else if ncols == 1 {
                0
            } else if ncols == 2 && time_idx.is_some() {
                1 - time_idx.unwrap()
            } else if let Some(n) = names {
                return Err(col_err(
                    path,
                    format!(
                        "no pressure_pa or pressure column (header: {}): pass --column N (0-based)",
                        n.join(", ")
                    ),
                ));
            } else {
                return Err(col_err(
                    path,
                    format!("{ncols} columns and no header: pass --column N (0-based) to choose the signal"),
                ));
            }
        }
    })
}

/// The columns being read, row by row: every row's width checked against the first's.
struct Columns<'p> {
    path: &'p Path,
    delim: Delim,
    ncols: usize,
    first_no: usize,
    signal: usize,
    tach_idx: Option<usize>,
    time_idx: Option<usize>,
    rows: usize,
    quantum: f64,
    sig: Vec<f64>,
    tach: Option<Vec<f64>>,
    time: Option<Vec<f64>>,
}

impl Columns<'_> {
    /// Line `no`: its wanted cells parsed and kept (the time cells' last place noted).
    fn row(&mut self, no: usize, line: &str) -> Result<(), RecordError> {
        let path = self.path;
        let (signal, tach_idx, time_idx) = (self.signal, self.tach_idx, self.time_idx);
        let (sig, tach, time, quantum) = (
            &mut self.sig,
            &mut self.tach,
            &mut self.time,
            &mut self.quantum,
        );
        let n = for_each_field(line, self.delim, |i, c| {
            let want_sig = i == signal;
            let want_tach = Some(i) == tach_idx;
            let want_time = Some(i) == time_idx;
            if want_sig || want_tach || want_time {
                let c = unquote(c);
                let v: f64 = c.parse().map_err(|_| RecordError::NonNumeric {
                    path: path.to_path_buf(),
                    line: no,
                    column: i,
                    cell: c.chars().take(40).collect(),
                })?;
                if want_sig {
                    sig.push(v);
                }
                if want_tach {
                    tach.as_mut().unwrap().push(v);
                }
                if want_time {
                    time.as_mut().unwrap().push(v);
                    *quantum = quantum.max(last_place(c));
                }
            }
            Ok(())
        })?;
        if n != self.ncols {
            return Err(col_err(
                path,
                format!(
                    "ragged rows: line {no} has {n} column(s), line {} has {}",
                    self.first_no, self.ncols
                ),
            ));
        }
        self.rows += 1;
        if self.rows > super::validate::MAX_SAMPLES {
            return Err(RecordError::TooLarge {
                path: path.to_path_buf(),
                msg: format!(
                    "more than {} rows (the limit of samples per record)",
                    super::validate::MAX_SAMPLES
                ),
            });
        }
        Ok(())
    }
}

/// Parse delimited text already in memory.
pub(crate) fn parse(path: &Path, bytes: &[u8], spec: &TextSpec) -> Result<TextData, RecordError> {
    let text = std::str::from_utf8(bytes).map_err(|e| RecordError::Invalid {
        path: path.to_path_buf(),
        what: "text",
        msg: format!("not UTF-8 text (byte {})", e.valid_up_to()),
    })?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);

    let mut lines = text.split('\n').enumerate().map(|(i, l)| (i + 1, l.trim()));

    // First content line: delimiter, width, header or data.
    let (first_no, first) = loop {
        match lines.next() {
            None => {
                return Err(RecordError::TooShort {
                    path: path.to_path_buf(),
                    n: 0,
                })
            }
            Some((_, l)) if is_skipped(l) => continue,
            Some(x) => break x,
        }
    };
    let delim = if first.contains(',') {
        Delim::Char(',')
    } else if first.contains(';') {
        Delim::Char(';')
    } else {
        Delim::Whitespace
    };
    let mut first_cells: Vec<&str> = Vec::new();
    for_each_field(first, delim, |_, c| {
        first_cells.push(c);
        Ok(())
    })?;
    let ncols = first_cells.len();
    let is_header = first_cells
        .iter()
        .all(|c| unquote(c).parse::<f64>().is_err());
    let names: Option<Vec<String>> = is_header.then(|| {
        first_cells
            .iter()
            .map(|c| {
                c.trim_matches(|ch| ch == '"' || ch == '\'')
                    .trim()
                    .to_ascii_lowercase()
            })
            .collect()
    });

    let time_idx = names
        .as_ref()
        .and_then(|n| n.iter().position(|x| x == "time_s"));
    let signal = signal_column(path, spec, &names, ncols, time_idx)?;
    for (what, idx) in [("signal", Some(signal)), ("tach", spec.tach_column)] {
        if let Some(i) = idx {
            if i >= ncols {
                return Err(col_err(
                    path,
                    format!("{what} column {i} requested but line {first_no} has only {ncols} column(s) (0-based)"),
                ));
            }
        }
    }
    let time_idx = time_idx.filter(|&t| t != signal);
    let tach_idx = spec.tach_column;

    // a guess from the first line's length, capped: a file of short rows grows the vectors
    let est = (text.len() / first.len().max(1) + 1).min(1 << 20);
    let mut cols = Columns {
        path,
        delim,
        ncols,
        first_no,
        signal,
        tach_idx,
        time_idx,
        rows: 0,
        quantum: 0.0,
        sig: Vec::with_capacity(est),
        tach: tach_idx.map(|_| Vec::with_capacity(est)),
        time: time_idx.map(|_| Vec::with_capacity(est)),
    };
    if !is_header {
        cols.row(first_no, first)?;
    }
    for (no, line) in lines {
        if is_skipped(line) {
            continue;
        }
        cols.row(no, line)?;
    }
    Ok(TextData {
        signal: cols.sig,
        tach: cols.tach,
        time: cols.time,
        signal_name: names.map(|n| n[signal].clone()),
        time_quantum: cols.quantum,
    })
}

/// `.csv` text: header `time_s,pressure_pa` (unit Pa) or `time_s,pressure` (any other unit),
/// values printed with the shortest representation that reads back exactly.
pub(crate) fn encode_csv(samples: &[f64], fs: f64, pa: bool) -> Vec<u8> {
    let mut s = String::with_capacity(samples.len() * 28 + 32);
    s.push_str(if pa {
        "time_s,pressure_pa\n"
    } else {
        "time_s,pressure\n"
    });
    for (i, &x) in samples.iter().enumerate() {
        let _ = writeln!(s, "{},{}", i as f64 / fs, x);
    }
    s.into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str, spec: TextSpec) -> Result<TextData, RecordError> {
        parse(Path::new("t.txt"), s.as_bytes(), &spec)
    }

    #[test]
    fn delimiters_and_columns() {
        let spec = TextSpec {
            column: Some(1),
            tach_column: Some(2),
        };
        for s in [
            "1,2,3\n4,5,6\n",
            "1;2;3\r\n4;5;6\r\n",
            "1\t2\t3\n4\t5\t6",
            "  1  2   3\r\n 4 5 6 \r\n\r\n",
        ] {
            let d = p(s, spec.clone()).unwrap();
            assert_eq!(d.signal, vec![2.0, 5.0], "{s:?}");
            assert_eq!(d.tach, Some(vec![3.0, 6.0]));
            assert!(d.time.is_none() && d.signal_name.is_none());
        }
        let d = p(
            "\u{feff}time_s,Pressure_Pa\n0,1\n1,2\n",
            TextSpec::default(),
        )
        .unwrap();
        assert_eq!(d.signal, vec![1.0, 2.0]);
        assert_eq!(d.time, Some(vec![0.0, 1.0]));
        assert_eq!(d.signal_name.as_deref(), Some("pressure_pa"));
        // time_s and one other column: that one is the signal
        let d = p("time_s,p_bar\n0,1\n1,2\n", TextSpec::default()).unwrap();
        assert_eq!(d.signal, vec![1.0, 2.0]);
    }

    #[test]
    fn csv_encoding_reads_back() {
        let b = encode_csv(&[1.0, 0.1, -3e-9], 3.0, true);
        let d = parse(Path::new("c.csv"), &b, &TextSpec::default()).unwrap();
        assert_eq!(d.signal, vec![1.0, 0.1, -3e-9]);
        assert_eq!(d.time.unwrap()[1], 1.0 / 3.0);
    }
}
