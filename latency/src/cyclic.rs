//! cyclictest's `-h` histogram layout (rt-tests `print_hist`), written and read back.
//!
//! ```text
//! # Histogram
//! 000000 000000
//! 000014 000002      one line per 1 us bucket, one tab-separated column per thread
//! # Total: 000000051
//! # Min Latencies: 00014
//! # Avg Latencies: 00029
//! # Max Latencies: 03313
//! # Histogram Overflows: 01949
//! # Histogram Overflow at cycle number:
//! # Thread 0: 00000 00001 ... # 01929 others
//! ```
//! `Total` counts only samples inside the buckets; overflows are the rest.

use std::io::{self, Write};

use serde::{Deserialize, Serialize};

use super::{HistError, LatencyHistogram, Percentiles};

pub(super) fn write<W: Write>(
    h: &LatencyHistogram,
    out: &mut W,
    buckets_us: usize,
) -> io::Result<()> {
    let hist = h.inner();
    let mut buckets = vec![0u64; buckets_us];
    let mut overflows = 0u64;
    for v in hist.iter_recorded() {
        // cyclictest truncates ns to us; the bucket's lowest value truncates the same way.
        let us = (hist.lowest_equivalent(v.value_iterated_to()) / 1000) as usize;
        match buckets.get_mut(us) {
            Some(b) => *b += v.count_at_value(),
            None => overflows += v.count_at_value(),
        }
    }
    writeln!(out, "# Histogram")?;
    for (i, c) in buckets.iter().enumerate() {
        writeln!(out, "{i:06} {c:06}")?;
    }
    let total: u64 = buckets.iter().sum();
    let (min, avg, max) = if hist.is_empty() {
        (0, 0, 0)
    } else {
        (
            hist.min() / 1000,
            (hist.mean() / 1000.0) as u64,
            hist.max() / 1000,
        )
    };
    writeln!(out, "# Total: {total:09}")?;
    writeln!(out, "# Min Latencies: {min:05}")?;
    writeln!(out, "# Avg Latencies: {avg:05}")?;
    writeln!(out, "# Max Latencies: {max:05}")?;
    writeln!(out, "# Histogram Overflows: {overflows:05}")?;
    writeln!(out, "# Histogram Overflow at cycle number:")?;
    // We do not keep cycle numbers, so every overflow is one of the "others".
    if overflows > 0 {
        writeln!(out, "# Thread 0: # {overflows:05} others")?;
    } else {
        writeln!(out, "# Thread 0:")?;
    }
    Ok(())
}

/// One thread's column of a cyclictest histogram; latencies in µs as cyclictest prints them.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CyclictestThread {
    /// Count per 1 µs bucket, index = latency in µs.
    pub buckets: Vec<u64>,
    /// `# Total:` (samples inside the buckets).
    pub total: u64,
    /// `# Min Latencies:` µs.
    pub min_us: u64,
    /// `# Avg Latencies:` µs (over all samples, truncated).
    pub avg_us: u64,
    /// `# Max Latencies:` µs.
    pub max_us: u64,
    /// `# Histogram Overflows:` samples at or above the last bucket.
    pub overflows: u64,
}

impl CyclictestThread {
    /// All samples, inside the buckets or not.
    pub fn samples(&self) -> u64 {
        self.total + self.overflows
    }

    /// Summary in nanoseconds. Overflowed samples are placed at `max_us` (an upper bound)
    /// and reported in `saturated`; min, max and mean are cyclictest's own (µs resolution).
    pub fn percentiles(&self) -> Percentiles {
        let mut h = LatencyHistogram::new();
        for (us, &c) in self.buckets.iter().enumerate() {
            if c > 0 {
                h.record_n(us as u64 * 1000, c);
            }
        }
        if self.overflows > 0 {
            h.record_n(self.max_us * 1000, self.overflows);
        }
        let mut p = h.percentiles();
        if p.count > 0 {
            p.min = self.min_us * 1000;
            p.max = self.max_us * 1000;
            p.mean = self.avg_us as f64 * 1000.0;
        }
        p.saturated = self.overflows;
        p
    }
}

/// A parsed cyclictest `-h` histogram, one entry per measurement thread.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CyclictestHistogram {
    /// Threads in column order.
    pub threads: Vec<CyclictestThread>,
}

fn numbers(rest: &str, line: usize) -> Result<Vec<u64>, HistError> {
    rest.split_whitespace()
        .map(|t| {
            t.parse().map_err(|e| HistError::Syntax {
                line,
                msg: format!("{t:?}: {e}"),
            })
        })
        .collect()
}

/// Parses cyclictest's stdout (or `--histfile`) containing a `-h`/`-H` histogram.
/// Lines it does not know (status lines, `# /dev/cpu_dma_latency ...`) are skipped.
pub fn parse_cyclictest(text: &str) -> Result<CyclictestHistogram, HistError> {
    let mut rows: Vec<Vec<u64>> = Vec::new();
    let mut total = None;
    let mut min = None;
    let mut avg = None;
    let mut max = None;
    let mut overflows = None;
    let mut in_hist = false;
    for (i, raw) in text.lines().enumerate() {
        let no = i + 1;
        let line = raw.trim();
        if line == "# Histogram" {
            in_hist = true;
            continue;
        }
        if let Some(rest) = line.strip_prefix("# Total:") {
            total = Some(numbers(rest, no)?);
        } else if let Some(rest) = line.strip_prefix("# Min Latencies:") {
            min = Some(numbers(rest, no)?);
        } else if let Some(rest) = line.strip_prefix("# Avg Latencies:") {
            avg = Some(numbers(rest, no)?);
        } else if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            max = Some(numbers(rest, no)?);
        } else if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
            overflows = Some(numbers(rest, no)?);
        } else if in_hist && line.starts_with(|c: char| c.is_ascii_digit()) {
            let mut v = numbers(line, no)?;
            let idx = v.remove(0) as usize;
            if idx != rows.len() {
                return Err(HistError::Syntax {
                    line: no,
                    msg: format!("bucket {idx} out of order (expected {})", rows.len()),
                });
            }
            rows.push(v);
        } else if line.starts_with('#') && total.is_some() {
            // The overflow cycle list ends the histogram section.
            in_hist = false;
        }
    }
    let total = total.ok_or(HistError::Missing("# Total: line"))?;
    let min = min.ok_or(HistError::Missing("# Min Latencies: line"))?;
    let avg = avg.ok_or(HistError::Missing("# Avg Latencies: line"))?;
    let max = max.ok_or(HistError::Missing("# Max Latencies: line"))?;
    let overflows = overflows.unwrap_or_else(|| vec![0; total.len()]);
    let n = total.len();
    if [min.len(), avg.len(), max.len(), overflows.len()] != [n; 4] {
        return Err(HistError::Syntax {
            line: 0,
            msg: "summary lines disagree on the number of threads".into(),
        });
    }
    let threads = (0..n)
        .map(|t| CyclictestThread {
            // A `-H` file has one extra "all threads" column; it is ignored.
            buckets: rows
                .iter()
                .map(|r| r.get(t).copied().unwrap_or(0))
                .collect(),
            total: total[t],
            min_us: min[t],
            avg_us: avg[t],
            max_us: max[t],
            overflows: overflows[t],
        })
        .collect();
    Ok(CyclictestHistogram { threads })
}

#[cfg(test)]
mod tests {
    use super::*;

    // Captured from `cyclictest -m -p 80 -a 1 -i 1000 -l 2000 -h 20 -q` (rt-tests 2.40).
    const REAL: &str = "# /dev/cpu_dma_latency set to 0us
# Histogram
000000 000000
000001 000000
000002 000000
000003 000000
000004 000000
000005 000000
000006 000000
000007 000000
000008 000000
000009 000000
000010 000000
000011 000000
000012 000000
000013 000000
000014 000002
000015 000000
000016 000000
000017 000003
000018 000008
000019 000038
# Total: 000000051
# Min Latencies: 00014
# Avg Latencies: 00029
# Max Latencies: 03313
# Histogram Overflows: 01949
# Histogram Overflow at cycle number:
# Thread 0: 00000 00001 00002 00003 00004 00005 00006 00007 00008 00009 00010 00011 00013 00014 00015 00016 00017 00018 00019 00020 # 01929 others
";

    #[test]
    fn parses_real_cyclictest_output() {
        let h = parse_cyclictest(REAL).unwrap();
        assert_eq!(h.threads.len(), 1);
        let t = &h.threads[0];
        assert_eq!(t.buckets.len(), 20);
        assert_eq!(t.buckets[14], 2);
        assert_eq!(t.buckets[19], 38);
        assert_eq!(t.total, 51);
        assert_eq!(t.buckets.iter().sum::<u64>(), t.total);
        assert_eq!(
            (t.min_us, t.avg_us, t.max_us, t.overflows),
            (14, 29, 3313, 1949)
        );
        let p = t.percentiles();
        assert_eq!(p.count, 2000);
        assert_eq!(p.saturated, 1949);
        assert_eq!(p.min, 14_000);
        assert_eq!(p.max, 3_313_000);
        // The median is among the overflows: reported at max, an upper bound.
        assert!(p.p50 >= 3_313_000);
    }

    #[test]
    fn parses_two_threads() {
        let text = "# Histogram\n000000 000001\t000002\n000001 000003\t000004\n\
                    # Total: 000000004 000000006\n# Min Latencies: 00000 00000\n\
                    # Avg Latencies: 00000 00000\n# Max Latencies: 00001 00001\n\
                    # Histogram Overflows: 00000 00000\n";
        let h = parse_cyclictest(text).unwrap();
        assert_eq!(h.threads[0].buckets, vec![1, 3]);
        assert_eq!(h.threads[1].buckets, vec![2, 4]);
    }

    #[test]
    fn round_trip_write_parse() {
        let mut h = LatencyHistogram::new();
        for i in 0..1000u64 {
            h.record(3_000 + i * 37); // 3.0 .. 40 us
        }
        h.record(250_000); // overflows a 100-bucket histogram
        let mut out = Vec::new();
        h.write_cyclictest(&mut out, 100).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.starts_with("# Histogram\n000000 000000\n"));
        let t = &parse_cyclictest(&text).unwrap().threads[0];
        assert_eq!(t.buckets.len(), 100);
        assert_eq!(t.total, 1000);
        assert_eq!(t.overflows, 1);
        assert_eq!(t.min_us, 3);
        assert_eq!(t.max_us, 250);
        let p = t.percentiles();
        let want = h.percentiles();
        assert_eq!(p.count, want.count);
        // 1 us buckets: within a microsecond of the ns histogram.
        assert!(p.p50.abs_diff(want.p50) < 1000, "{} {}", p.p50, want.p50);
        assert!(p.p90.abs_diff(want.p90) < 1000, "{} {}", p.p90, want.p90);
    }

    #[test]
    fn missing_summary_is_an_error() {
        assert!(matches!(
            parse_cyclictest("# Histogram\n000000 000001\n"),
            Err(HistError::Missing(_))
        ));
    }
}
