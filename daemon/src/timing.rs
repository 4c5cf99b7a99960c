//! The histograms a run records, all preallocated, all in nanoseconds.
use std::io::Write;
use std::path::Path;

use hil_latency::{LatencyHistogram, Percentiles};
use serde::{Deserialize, Serialize};

/// One histogram per measured interval. Recording never allocates.
pub struct Timing {
    /// Actual − scheduled start of each cycle (realtime mode only).
    pub wake_latency: LatencyHistogram,
    /// Sample request sent → its sample received.
    pub exchange: LatencyHistogram,
    /// Controller step (reference evaluation, step, limits).
    pub compute: LatencyHistogram,
    /// Sample taken by the I/O process → actuation sent.
    pub sample_to_actuation: LatencyHistogram,
    /// Start of one cycle → start of the next.
    pub period: LatencyHistogram,
}

/// Percentiles of every histogram, as written to the summary.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TimingSummary {
    /// See [`Timing::wake_latency`].
    pub wake_latency: Percentiles,
    /// See [`Timing::exchange`].
    pub exchange: Percentiles,
    /// See [`Timing::compute`].
    pub compute: Percentiles,
    /// See [`Timing::sample_to_actuation`].
    pub sample_to_actuation: Percentiles,
    /// See [`Timing::period`].
    pub period: Percentiles,
}

impl Default for Timing {
    fn default() -> Self {
        Self::new()
    }
}

impl Timing {
    /// Empty histograms (1 ns .. 10 s, 3 significant digits).
    pub fn new() -> Self {
        Self {
            wake_latency: LatencyHistogram::new(),
            exchange: LatencyHistogram::new(),
            compute: LatencyHistogram::new(),
            sample_to_actuation: LatencyHistogram::new(),
            period: LatencyHistogram::new(),
        }
    }

    fn named(&self) -> [(&'static str, &LatencyHistogram); 5] {
        [
            ("wake_latency", &self.wake_latency),
            ("exchange", &self.exchange),
            ("compute", &self.compute),
            ("sample_to_actuation", &self.sample_to_actuation),
            ("period", &self.period),
        ]
    }

    /// Percentiles of all histograms.
    pub fn summary(&self) -> TimingSummary {
        TimingSummary {
            wake_latency: self.wake_latency.percentiles(),
            exchange: self.exchange.percentiles(),
            compute: self.compute.percentiles(),
            sample_to_actuation: self.sample_to_actuation.percentiles(),
            period: self.period.percentiles(),
        }
    }

    /// Writes `<name>.hgrm` (HdrHistogram percentile distribution, µs) and
    /// `<name>.cyclictest` (cyclictest's `-h` layout, 1 µs buckets) for each non-empty
    /// histogram; returns the file names written.
    pub fn write_files(&self, dir: &Path) -> std::io::Result<Vec<String>> {
        let mut written = Vec::new();
        for (name, h) in self.named() {
            if h.is_empty() {
                continue;
            }
            let hgrm = format!("{name}.hgrm");
            let mut f = std::io::BufWriter::new(std::fs::File::create(dir.join(&hgrm))?);
            h.write_hgrm(&mut f, 1000.0)?;
            f.flush()?;
            written.push(hgrm);
            // Buckets up to the max seen (capped): cyclictest plots stop where data stops.
            let buckets = ((h.percentiles().max / 1000) as usize + 2).clamp(100, 100_000);
            let ct = format!("{name}.cyclictest");
            let mut f = std::io::BufWriter::new(std::fs::File::create(dir.join(&ct))?);
            h.write_cyclictest(&mut f, buckets)?;
            f.flush()?;
            written.push(ct);
        }
        Ok(written)
    }
}

impl TimingSummary {
    /// The latency table printed at exit: one row per interval, µs.
    pub fn table(&self) -> String {
        let mut s = String::from(
            "interval                    count       min       p50       p99     p99.9    p99.99       max  (µs)\n",
        );
        let rows: [(&str, &Percentiles); 5] = [
            ("wake-up latency", &self.wake_latency),
            ("exchange round trip", &self.exchange),
            ("controller compute", &self.compute),
            ("sample-to-actuation", &self.sample_to_actuation),
            ("cycle period", &self.period),
        ];
        for (name, p) in rows {
            if p.count == 0 {
                s.push_str(&format!(
                    "{name:<22} {:>10}  (not measured in this mode)\n",
                    0
                ));
                continue;
            }
            let us = |v: u64| v as f64 / 1000.0;
            s.push_str(&format!(
                "{name:<22} {:>10} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2}\n",
                p.count,
                us(p.min),
                us(p.p50),
                us(p.p99),
                us(p.p999),
                us(p.p9999),
                us(p.max)
            ));
        }
        s
    }
}
