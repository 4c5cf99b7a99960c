//! CSV for spreadsheets and quick looks: one header line whose names carry the unit
//! (`t_s`, `y_um`, `exchange_ns`), then one row per cycle. Floats are written in their
//! shortest exact form, so the CSV holds the same values as the `.npy` file; a missed
//! sample's NaN is an empty field, which spreadsheets and pandas both read as missing.
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::record::{Record, COLUMNS};
use crate::RecorderError;

/// The header line (without newline).
pub fn header() -> String {
    COLUMNS
        .iter()
        .map(|c| {
            if c.unit.is_empty() {
                c.name.to_owned()
            } else {
                format!("{}_{}", c.name, c.unit)
            }
        })
        .collect::<Vec<_>>()
        .join(",")
}

/// Appends records to a CSV file.
pub struct CsvWriter {
    out: BufWriter<File>,
    line: String,
}

fn float(s: &mut String, v: f64) {
    use std::fmt::Write;
    if v.is_finite() {
        let _ = write!(s, "{v}");
    }
}

impl CsvWriter {
    /// Creates `path` with the header line.
    pub fn create(path: &Path) -> Result<Self, RecorderError> {
        let io = |e| RecorderError::io(path, e);
        // Readable too: after a failed write the file is read back to cut a torn row.
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)
            .map_err(io)?;
        let mut out = BufWriter::with_capacity(1 << 20, file);
        writeln!(out, "{}", header()).map_err(io)?;
        Ok(Self {
            out,
            line: String::with_capacity(256),
        })
    }

    /// Appends one row (buffered).
    pub fn push(&mut self, r: &Record) -> std::io::Result<()> {
        use std::fmt::Write as _;
        let s = &mut self.line;
        s.clear();
        let _ = write!(s, "{},", r.seq);
        for v in [r.t, r.r, r.y, r.u, r.e] {
            float(s, v);
            s.push(',');
        }
        let _ = writeln!(
            s,
            "{},{},{},{},{}",
            r.wake_latency, r.exchange, r.compute, r.sample_to_actuation, r.flags
        );
        self.out.write_all(s.as_bytes())
    }

    /// Writes the buffered rows out.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    /// Flushes and syncs to disk.
    pub fn finish(mut self) -> std::io::Result<()> {
        self.out.flush()?;
        self.out.get_ref().sync_all()
    }

    /// After a failed write: drops what is still buffered (it cannot be written) and
    /// returns the file.
    pub fn abandon(self) -> File {
        self.out.into_parts().0
    }
}

/// Cuts a CSV file to its header and at most `rows` whole rows (a torn last row goes);
/// returns the rows kept. Reads the file once; needs no new disk space.
pub fn cut(file: &File, rows: u64) -> std::io::Result<u64> {
    use std::io::{Read, Seek};
    let mut f = file;
    f.seek(std::io::SeekFrom::Start(0))?;
    let mut r = std::io::BufReader::with_capacity(1 << 20, f);
    let mut buf = [0u8; 64 * 1024];
    // Lines ended so far (the header is the first), and where the last one ended.
    let (mut lines, mut pos, mut end) = (0u64, 0u64, 0u64);
    'scan: loop {
        let n = r.read(&mut buf)?;
        if n == 0 {
            break;
        }
        for (i, b) in buf[..n].iter().enumerate() {
            if *b == b'\n' {
                lines += 1;
                end = pos + i as u64 + 1;
                if lines == rows + 1 {
                    break 'scan;
                }
            }
        }
        pos += n as u64;
    }
    file.set_len(end)?;
    file.sync_all()?;
    Ok(lines.saturating_sub(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_torn_last_row_is_cut() {
        let p = std::env::temp_dir().join(format!("csv-cut-{}.csv", std::process::id()));
        std::fs::write(&p, "h\n1\n2\n3\n4,5").unwrap();
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&p)
            .unwrap();
        assert_eq!(cut(&f, 10).unwrap(), 3);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "h\n1\n2\n3\n");
        assert_eq!(cut(&f, 2).unwrap(), 2);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "h\n1\n2\n");
        std::fs::remove_file(&p).unwrap();
    }

    #[test]
    fn header_names_carry_units() {
        assert_eq!(
            header(),
            "seq,t_s,r_um,y_um,u_V,e_um,wake_latency_ns,exchange_ns,compute_ns,\
             sample_to_actuation_ns,flags"
        );
    }

    #[test]
    fn nan_is_an_empty_field_and_floats_are_exact() {
        let p = std::env::temp_dir().join(format!("csv-test-{}.csv", std::process::id()));
        let mut w = CsvWriter::create(&p).unwrap();
        w.push(&Record {
            seq: 3,
            t: 0.1 + 0.2,
            y: f64::NAN,
            flags: 1,
            ..Default::default()
        })
        .unwrap();
        w.finish().unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let row = text.lines().nth(1).unwrap();
        assert_eq!(row, "3,0.30000000000000004,0,,0,0,0,0,0,0,1");
        let t: f64 = row.split(',').nth(1).unwrap().parse().unwrap();
        assert_eq!(t, 0.1 + 0.2);
        std::fs::remove_file(&p).unwrap();
    }
}
