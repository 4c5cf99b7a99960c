//! NumPy `.npy` (format 1.0) with the record's structured dtype, written as a stream.
//!
//! The header has a fixed size ([`NPY_HEADER_BYTES`]) so the row count in it can be
//! rewritten in place: the writer does so at every flush, so the file on disk is a valid
//! array of every row flushed so far even if the process dies without closing it.
use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::os::unix::fs::FileExt;
use std::path::Path;

use crate::record::{Record, COLUMNS, RECORD_BYTES};
use crate::RecorderError;

/// Bytes before the first row: magic, version, header length and the padded dict. A
/// multiple of 64 as the format asks; MATLAB's `memmapfile` users need it as `Offset`.
pub const NPY_HEADER_BYTES: usize = 512;

const MAGIC: &[u8; 6] = b"\x93NUMPY";

/// The dtype as NumPy writes it: `[('seq', '<u8'), ...]`.
pub fn descr() -> String {
    let fields: Vec<String> = COLUMNS
        .iter()
        .map(|c| format!("('{}', '{}')", c.name, c.dtype))
        .collect();
    format!("[{}]", fields.join(", "))
}

/// The dtype of `signals.npy`: the cycle number, then one double per signal.
pub fn signals_descr(names: &[String]) -> String {
    let mut fields = vec!["('seq', '<u8')".to_owned()];
    fields.extend(names.iter().map(|n| format!("('{n}', '<f8')")));
    format!("[{}]", fields.join(", "))
}

fn header(rows: u64) -> [u8; NPY_HEADER_BYTES] {
    header_of(&descr(), rows)
}

fn header_of(descr: &str, rows: u64) -> [u8; NPY_HEADER_BYTES] {
    let dict = format!("{{'descr': {descr}, 'fortran_order': False, 'shape': ({rows},), }}");
    let mut h = [b' '; NPY_HEADER_BYTES];
    h[..6].copy_from_slice(MAGIC);
    h[6] = 1;
    h[7] = 0;
    h[8..10].copy_from_slice(&((NPY_HEADER_BYTES - 10) as u16).to_le_bytes());
    assert!(
        10 + dict.len() < NPY_HEADER_BYTES,
        "npy dict does not fit the header"
    );
    h[10..10 + dict.len()].copy_from_slice(dict.as_bytes());
    h[NPY_HEADER_BYTES - 1] = b'\n';
    h
}

/// Appends records to a `.npy` file.
pub struct NpyWriter {
    out: BufWriter<File>,
    rows: u64,
    rows_in_header: u64,
    descr: String,
    row_bytes: usize,
}

impl NpyWriter {
    /// Creates `path` holding an empty array of telemetry records.
    pub fn create(path: &Path) -> Result<Self, RecorderError> {
        Self::create_with(path, descr(), RECORD_BYTES)
    }

    /// Creates `path` holding an empty array of rows of `row_bytes` with dtype `descr`
    /// (written with [`NpyWriter::push_row`]).
    pub fn create_with(
        path: &Path,
        descr: String,
        row_bytes: usize,
    ) -> Result<Self, RecorderError> {
        let io = |e| RecorderError::io(path, e);
        let file = File::create(path).map_err(io)?;
        file.write_all_at(&header_of(&descr, 0), 0).map_err(io)?;
        let mut out = BufWriter::with_capacity(1 << 20, file);
        // The BufWriter writes after the header; position the file there.
        use std::io::Seek;
        out.seek(std::io::SeekFrom::Start(NPY_HEADER_BYTES as u64))
            .map_err(io)?;
        Ok(Self {
            out,
            rows: 0,
            rows_in_header: 0,
            descr,
            row_bytes,
        })
    }

    /// Appends one record (buffered).
    #[inline]
    pub fn push(&mut self, r: &Record) -> std::io::Result<()> {
        self.push_row(&r.to_bytes())
    }

    /// Appends one row of the writer's dtype, as little-endian bytes (buffered).
    #[inline]
    pub fn push_row(&mut self, row: &[u8]) -> std::io::Result<()> {
        debug_assert_eq!(row.len(), self.row_bytes);
        self.out.write_all(row)?;
        self.rows += 1;
        Ok(())
    }

    /// Rows pushed.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Writes the buffered rows out and then the header with their count, in that order,
    /// so the header never claims rows the file does not hold.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()?;
        if self.rows != self.rows_in_header {
            self.out
                .get_ref()
                .write_all_at(&header_of(&self.descr, self.rows), 0)?;
            self.rows_in_header = self.rows;
        }
        Ok(())
    }

    /// Flushes and syncs to disk.
    pub fn finish(mut self) -> std::io::Result<u64> {
        self.flush()?;
        self.out.get_ref().sync_all()?;
        Ok(self.rows)
    }

    /// After a failed write: drops what is still buffered (it cannot be written) and
    /// returns the file with the number of whole rows it holds on disk.
    pub fn abandon(self) -> std::io::Result<Abandoned> {
        let (file, _unwritten) = self.out.into_parts();
        let len = file.metadata()?.len();
        Ok(Abandoned {
            rows: len.saturating_sub(NPY_HEADER_BYTES as u64) / self.row_bytes as u64,
            file,
            descr: self.descr,
            row_bytes: self.row_bytes,
        })
    }
}

/// A `.npy` file whose writer failed, to be cut to whole rows.
pub struct Abandoned {
    /// The file.
    pub file: File,
    /// Whole rows on disk.
    pub rows: u64,
    descr: String,
    row_bytes: usize,
}

impl Abandoned {
    /// Cuts it to its first `rows` rows and makes the header say so (see [`cut`]).
    pub fn cut(&self, rows: u64) -> std::io::Result<()> {
        self.file
            .set_len(NPY_HEADER_BYTES as u64 + rows * self.row_bytes as u64)?;
        self.file.write_all_at(&header_of(&self.descr, rows), 0)?;
        self.file.sync_all()
    }
}

/// Cuts a `.npy` file written by [`NpyWriter`] to its first `rows` rows (a torn last row
/// goes) and makes the header say so. Rewriting the header in place and shrinking the
/// file need no new disk space, so this works on a full disk.
pub fn cut(file: &File, rows: u64) -> std::io::Result<()> {
    file.set_len(NPY_HEADER_BYTES as u64 + rows * RECORD_BYTES as u64)?;
    file.write_all_at(&header(rows), 0)?;
    file.sync_all()
}

/// The row count in a header's `'shape': (N,)`.
fn header_rows(dict: &str) -> Option<u64> {
    dict.split("'shape': (")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .and_then(|s| s.trim().parse().ok())
}

/// A run's `signals.npy`: the names of its signals and one column of each, row for row
/// with telemetry.npy (`seq` first).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Signals {
    /// Cycle numbers.
    pub seq: Vec<u64>,
    /// Names, in column order.
    pub names: Vec<String>,
    /// One column per name.
    pub columns: Vec<Vec<f64>>,
}

/// Reads a `signals.npy` written by the recorder (`seq`, then float64 columns).
pub fn read_signals(path: &Path) -> Result<Signals, RecorderError> {
    let io = |e| RecorderError::io(path, e);
    let bytes = std::fs::read(path).map_err(io)?;
    let bad = |why: String| RecorderError::Format {
        path: path.display().to_string(),
        why,
    };
    if bytes.len() < NPY_HEADER_BYTES || &bytes[..6] != MAGIC {
        return Err(bad("not a .npy file of format 1.0".into()));
    }
    let dict = std::str::from_utf8(&bytes[10..NPY_HEADER_BYTES])
        .map_err(|_| bad("header is not text".into()))?;
    let descr = dict
        .split("'descr': [")
        .nth(1)
        .and_then(|d| d.split(']').next())
        .ok_or_else(|| bad("no dtype in the header".into()))?;
    let mut names = Vec::new();
    for (i, field) in descr.split("), (").enumerate() {
        let parts: Vec<&str> = field
            .trim_matches(|c| c == '(' || c == ')')
            .split(", ")
            .map(|p| p.trim_matches('\''))
            .collect();
        match (i, parts.as_slice()) {
            (0, ["seq", "<u8"]) => {}
            (i, [name, "<f8"]) if i > 0 => names.push((*name).to_owned()),
            _ => return Err(bad(format!("unexpected field {field:?} in the dtype"))),
        }
    }
    let rows = header_rows(dict).ok_or_else(|| bad("no shape in the header".into()))? as usize;
    let row = 8 * (1 + names.len());
    let body = &bytes[NPY_HEADER_BYTES..];
    if body.len() < rows * row {
        return Err(bad(format!(
            "header says {rows} rows, the file holds {}",
            body.len() / row
        )));
    }
    let mut out = Signals {
        seq: Vec::with_capacity(rows),
        columns: vec![Vec::with_capacity(rows); names.len()],
        names,
    };
    let word = |b: &[u8]| <[u8; 8]>::try_from(b).expect("8 bytes");
    for r in body[..rows * row].chunks_exact(row) {
        out.seq.push(u64::from_le_bytes(word(&r[..8])));
        for (i, c) in out.columns.iter_mut().enumerate() {
            c.push(f64::from_le_bytes(word(&r[8 + 8 * i..16 + 8 * i])));
        }
    }
    Ok(out)
}

/// Reads a `.npy` file written by [`NpyWriter`] (checks the dtype; rows beyond the
/// header's count, e.g. a partial row after a crash, are ignored).
pub fn read_npy(path: &Path) -> Result<Vec<Record>, RecorderError> {
    let io = |e| RecorderError::io(path, e);
    let mut f = File::open(path).map_err(io)?;
    let mut h = [0u8; NPY_HEADER_BYTES];
    f.read_exact(&mut h).map_err(io)?;
    let bad = |why: String| RecorderError::Format {
        path: path.display().to_string(),
        why,
    };
    if &h[..6] != MAGIC || h[6] != 1 {
        return Err(bad("not a .npy file of format 1.0".into()));
    }
    let len = u16::from_le_bytes([h[8], h[9]]) as usize;
    if 10 + len != NPY_HEADER_BYTES {
        return Err(bad(format!(
            "header length {len}, expected {}",
            NPY_HEADER_BYTES - 10
        )));
    }
    let dict = std::str::from_utf8(&h[10..]).map_err(|_| bad("header is not text".into()))?;
    if !dict.contains(&descr()) {
        return Err(bad("dtype is not the piezo-hil telemetry record".into()));
    }
    let rows = header_rows(dict).ok_or_else(|| bad("no shape in the header".into()))?;
    let len = f.metadata().map_err(io)?.len();
    let have = len.saturating_sub(NPY_HEADER_BYTES as u64) / RECORD_BYTES as u64;
    if have < rows {
        return Err(bad(format!(
            "header says {rows} rows, the file holds {have}"
        )));
    }
    // Row by row through a buffer: a 10-minute run is 0.8 GB, read it once, not twice.
    let mut r = std::io::BufReader::with_capacity(1 << 20, f);
    let mut out = Vec::with_capacity(rows as usize);
    let mut b = [0u8; RECORD_BYTES];
    for _ in 0..rows {
        r.read_exact(&mut b).map_err(io)?;
        out.push(Record::from_bytes(&b));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_abandoned_file_is_cut_to_whole_rows_and_its_header_agrees() {
        let dir = std::env::temp_dir().join(format!("npy-cut-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.npy");
        let mut w = NpyWriter::create(&p).unwrap();
        for k in 0..10u64 {
            w.push(&Record {
                seq: k,
                ..Default::default()
            })
            .unwrap();
        }
        w.flush().unwrap();
        // A torn eleventh row, as a full disk leaves it; the header still says 10.
        let a = w.abandon().unwrap();
        a.file
            .write_all_at(&[1u8; 30], (NPY_HEADER_BYTES + 10 * RECORD_BYTES) as u64)
            .unwrap();
        assert_eq!(a.rows, 10);
        a.cut(7).unwrap();
        let back = read_npy(&p).unwrap();
        assert_eq!(back.len(), 7);
        assert_eq!(
            std::fs::metadata(&p).unwrap().len(),
            (NPY_HEADER_BYTES + 7 * RECORD_BYTES) as u64
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn signals_round_trip_with_their_names() {
        let dir = std::env::temp_dir().join(format!("npy-sig-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("signals.npy");
        let names = vec!["integral".to_owned(), "velocity".to_owned()];
        let mut w = NpyWriter::create_with(&p, signals_descr(&names), 24).unwrap();
        for k in 0..5u64 {
            let mut row = [0u8; 24];
            row[..8].copy_from_slice(&k.to_le_bytes());
            row[8..16].copy_from_slice(&(k as f64).to_le_bytes());
            row[16..].copy_from_slice(&f64::NAN.to_le_bytes());
            w.push_row(&row).unwrap();
        }
        w.finish().unwrap();
        let s = read_signals(&p).unwrap();
        assert_eq!(s.names, names);
        assert_eq!(s.seq, [0, 1, 2, 3, 4]);
        assert_eq!(s.columns[0], [0.0, 1.0, 2.0, 3.0, 4.0]);
        assert!(s.columns[1].iter().all(|v| v.is_nan()));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn header_is_fixed_size_and_parses_back() {
        let dir = std::env::temp_dir().join(format!("npy-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.npy");
        let mut w = NpyWriter::create(&p).unwrap();
        for k in 0..1000u64 {
            w.push(&Record {
                seq: k,
                t: k as f64,
                ..Default::default()
            })
            .unwrap();
            if k == 499 {
                w.flush().unwrap();
                // Valid mid-run: a reader sees the 500 rows flushed.
                assert_eq!(read_npy(&p).unwrap().len(), 500);
            }
        }
        assert_eq!(w.finish().unwrap(), 1000);
        let back = read_npy(&p).unwrap();
        assert_eq!(back.len(), 1000);
        assert_eq!(back[999].seq, 999);
        assert_eq!(
            std::fs::metadata(&p).unwrap().len(),
            (NPY_HEADER_BYTES + 1000 * RECORD_BYTES) as u64
        );
        let h = std::fs::read(&p).unwrap();
        assert_eq!(h[NPY_HEADER_BYTES - 1], b'\n');
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
