//! The files a measurement leaves behind: the same pair the daemon writes per interval
//! (`.hgrm` in µs and cyclictest's `-h` layout), so `report` reads both alike.

use std::io::Write;
use std::path::{Path, PathBuf};

use hil_latency::LatencyHistogram;

/// Buckets for the cyclictest layout: up to the largest sample, as the daemon does, so a
/// plot stops where the data stops.
pub fn buckets_for(h: &LatencyHistogram) -> usize {
    ((h.percentiles().max / 1000) as usize + 2).clamp(100, 100_000)
}

/// Writes `<dir>/<stem>.hgrm` and `<dir>/<stem>.cyclictest`; returns both paths.
pub fn write_hist(dir: &Path, stem: &str, h: &LatencyHistogram) -> std::io::Result<[PathBuf; 2]> {
    std::fs::create_dir_all(dir)?;
    let hgrm = dir.join(format!("{stem}.hgrm"));
    let mut f = std::io::BufWriter::new(std::fs::File::create(&hgrm)?);
    h.write_hgrm(&mut f, 1000.0)?;
    f.flush()?;
    let ct = dir.join(format!("{stem}.cyclictest"));
    let mut f = std::io::BufWriter::new(std::fs::File::create(&ct)?);
    h.write_cyclictest(&mut f, buckets_for(h))?;
    f.flush()?;
    Ok([hgrm, ct])
}

/// Writes `value` as pretty JSON to `<dir>/<stem>.json`.
pub fn write_json(
    dir: &Path,
    stem: &str,
    value: &impl serde::Serialize,
) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let p = dir.join(format!("{stem}.json"));
    let text = serde_json::to_string_pretty(value).map_err(std::io::Error::other)?;
    std::fs::write(&p, text + "\n")?;
    Ok(p)
}
