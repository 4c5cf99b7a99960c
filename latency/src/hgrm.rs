//! HdrHistogram "percentile distribution" text, byte-compatible with Java's
//! `Histogram.outputPercentileDistribution` so HdrHistogram's plotter can read it.

use std::io::{self, Write};

use serde::{Deserialize, Serialize};

use super::{HistError, LatencyHistogram, Percentiles};

pub(super) fn write<W: Write>(
    h: &LatencyHistogram,
    out: &mut W,
    unit_ns: f64,
    ticks: u32,
) -> io::Result<()> {
    let hist = h.inner();
    let d = usize::from(hist.sigfig());
    writeln!(
        out,
        "{:>12} {:>14} {:>10} {:>14}\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    )?;
    if !hist.is_empty() {
        let mut total = 0u64;
        for v in hist.iter_quantiles(ticks) {
            total += v.count_since_last_iteration();
            let value = v.value_iterated_to() as f64 / unit_ns;
            let q = v.quantile_iterated_to();
            if q < 1.0 {
                writeln!(
                    out,
                    "{value:12.d$} {q:2.12} {total:10} {:14.2}",
                    1.0 / (1.0 - q)
                )?;
            } else {
                writeln!(out, "{value:12.d$} {q:2.12} {total:10}")?;
            }
        }
    }
    let (mean, stdev, max) = if hist.is_empty() {
        (0.0, 0.0, 0.0)
    } else {
        (hist.mean(), hist.stdev(), hist.max() as f64)
    };
    writeln!(
        out,
        "#[Mean    = {:12.d$}, StdDeviation   = {:12.d$}]",
        mean / unit_ns,
        stdev / unit_ns
    )?;
    writeln!(
        out,
        "#[Max     = {:12.d$}, Total count    = {:12}]",
        max / unit_ns,
        hist.len()
    )?;
    writeln!(
        out,
        "#[Buckets = {:12}, SubBuckets     = {:12}]",
        hist.buckets(),
        sub_bucket_count(hist.sigfig())
    )?;
    // Not in Java's output; written only when needed so ordinary files stay identical.
    if h.saturated() > 0 {
        writeln!(out, "#[Saturated = {:12}]", h.saturated())?;
    }
    Ok(())
}

/// Java's sub-bucket count: the power of two covering 2 * 10^sigfig (unit magnitude 0).
fn sub_bucket_count(sigfig: u8) -> u64 {
    let single_unit = 2 * 10u64.pow(u32::from(sigfig));
    single_unit.next_power_of_two()
}

/// One percentile line of an `.hgrm` file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HgrmLine {
    /// Value in the file's unit.
    pub value: f64,
    /// Percentile level as a fraction 0..=1.
    pub quantile: f64,
    /// Samples at or below `value`.
    pub total_count: u64,
}

/// A parsed `.hgrm` file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HgrmDistribution {
    /// Nanoseconds per unit of the file's values.
    pub unit_ns: f64,
    /// Percentile lines in file order.
    pub lines: Vec<HgrmLine>,
    /// `#[Mean = ...]`, file unit.
    pub mean: f64,
    /// `StdDeviation`, file unit.
    pub stddev: f64,
    /// `#[Max = ...]`, file unit.
    pub max: f64,
    /// `Total count`.
    pub total_count: u64,
    /// `#[Saturated = ...]` (our extension; 0 when absent).
    pub saturated: u64,
}

impl HgrmDistribution {
    /// Summary in nanoseconds.
    ///
    /// Exact (within print precision) at percentile levels the file has a line for (0.5 and
    /// 0.9 with Java's default 5 ticks); otherwise the next line's value, an upper bound.
    pub fn percentiles(&self) -> Percentiles {
        let ns = |v: f64| (v * self.unit_ns).round() as u64;
        let n = self.total_count;
        let at = |q: f64| -> u64 {
            let target = ((q * n as f64).ceil() as u64).max(1);
            self.lines
                .iter()
                .find(|l| l.total_count >= target)
                .map_or(ns(self.max), |l| ns(l.value))
        };
        if n == 0 {
            return Percentiles {
                saturated: self.saturated,
                ..Percentiles::default()
            };
        }
        Percentiles {
            count: n,
            min: self.lines.first().map_or(0, |l| ns(l.value)),
            mean: self.mean * self.unit_ns,
            p50: at(0.50),
            p90: at(0.90),
            p99: at(0.99),
            p999: at(0.999),
            p9999: at(0.9999),
            max: ns(self.max),
            saturated: self.saturated,
        }
    }
}

fn trailer_field(text: &str, key: &str) -> Option<String> {
    let start = text.find(key)? + key.len();
    let rest = text[start..].trim_start().strip_prefix('=')?;
    let end = rest.find([',', ']']).unwrap_or(rest.len());
    Some(rest[..end].trim().to_string())
}

/// Parses an `.hgrm` file whose values are in units of `unit_ns` nanoseconds
/// (1000.0 for microseconds).
pub fn parse_hgrm(text: &str, unit_ns: f64) -> Result<HgrmDistribution, HistError> {
    let mut lines = Vec::new();
    let mut mean = None;
    let mut stddev = 0.0;
    let mut max = None;
    let mut total_count = None;
    let mut saturated = 0;
    let syntax = |line: usize, msg: String| HistError::Syntax { line, msg };
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        let no = i + 1;
        if line.is_empty() || line.starts_with("Value") {
            continue;
        }
        if line.starts_with('#') {
            let num = |key: &str| -> Result<Option<f64>, HistError> {
                trailer_field(line, key)
                    .map(|s| {
                        s.parse::<f64>()
                            .map_err(|e| syntax(no, format!("{key}: {e}")))
                    })
                    .transpose()
            };
            if let Some(v) = num("Mean")? {
                mean = Some(v);
            }
            if let Some(v) = num("StdDeviation")? {
                stddev = v;
            }
            if let Some(v) = num("Max")? {
                max = Some(v);
            }
            if let Some(v) = num("Total count")? {
                total_count = Some(v as u64);
            }
            if let Some(v) = num("Saturated")? {
                saturated = v as u64;
            }
            continue;
        }
        let mut f = line.split_whitespace();
        let mut next = |what: &str| {
            f.next()
                .ok_or_else(|| syntax(no, format!("missing {what}")))
        };
        let value = next("value")?;
        let quantile = next("percentile")?;
        let count = next("total count")?;
        lines.push(HgrmLine {
            value: value
                .parse()
                .map_err(|e| syntax(no, format!("value {value:?}: {e}")))?,
            quantile: quantile
                .parse()
                .map_err(|e| syntax(no, format!("percentile {quantile:?}: {e}")))?,
            total_count: count
                .parse()
                .map_err(|e| syntax(no, format!("total count {count:?}: {e}")))?,
        });
    }
    let total_count = total_count
        .or_else(|| lines.last().map(|l| l.total_count))
        .ok_or(HistError::Missing("#[Total count = ...] trailer"))?;
    Ok(HgrmDistribution {
        unit_ns,
        mean: mean.ok_or(HistError::Missing("#[Mean = ...] trailer"))?,
        stddev,
        max: max.ok_or(HistError::Missing("#[Max = ...] trailer"))?,
        total_count,
        saturated,
        lines,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> LatencyHistogram {
        let mut h = LatencyHistogram::new();
        // A latency-like spread: 10..60 us, a tail to 2 ms.
        for i in 0..10_000u64 {
            h.record(10_000 + (i * 7919) % 50_000);
        }
        for i in 0..20u64 {
            h.record(100_000 + i * 95_000);
        }
        h
    }

    #[test]
    fn layout_matches_java() {
        let mut h = LatencyHistogram::new();
        // Below 2048 ns the histogram is exact, so the printed values are too.
        for v in [1_000u64, 1_500, 2_000, 2_040] {
            h.record(v);
        }
        let mut out = Vec::new();
        h.write_hgrm(&mut out, 1000.0).unwrap();
        let text = String::from_utf8(out).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next().unwrap(),
            "       Value     Percentile TotalCount 1/(1-Percentile)"
        );
        assert_eq!(lines.next().unwrap(), "");
        assert_eq!(
            lines.next().unwrap(),
            "       1.000 0.000000000000          1           1.00"
        );
        assert!(
            text.contains("       2.040 1.000000000000          4\n"),
            "{text}"
        );
        assert!(
            text.contains("#[Mean    =        1.635, StdDeviation   =        0.424]\n"),
            "{text}"
        );
        assert!(
            text.contains("#[Max     =        2.040, Total count    =            4]\n"),
            "{text}"
        );
        assert!(text.contains("#[Buckets = "), "{text}");
        assert!(text.contains("SubBuckets     =         2048]\n"), "{text}");
        assert!(!text.contains("Saturated"));
    }

    #[test]
    fn round_trip_write_parse() {
        let h = sample();
        let mut out = Vec::new();
        h.write_hgrm(&mut out, 1000.0).unwrap();
        let parsed = parse_hgrm(std::str::from_utf8(&out).unwrap(), 1000.0).unwrap();
        let want = h.percentiles();
        let got = parsed.percentiles();
        assert_eq!(got.count, want.count);
        assert_eq!(got.max, h.inner().highest_equivalent(want.max));
        assert_eq!(got.min, h.inner().highest_equivalent(want.min));
        // 0.5 and 0.9 are tick levels: exact. Others: conservative, never below the truth.
        assert_eq!(got.p50, want.p50);
        assert_eq!(got.p90, want.p90);
        for (g, w) in [
            (got.p99, want.p99),
            (got.p999, want.p999),
            (got.p9999, want.p9999),
        ] {
            assert!(g >= w && g <= want.max, "{g} vs {w}");
        }
        assert!((got.mean - want.mean).abs() <= 0.5 + want.mean * 1e-9);
        assert_eq!(got.saturated, 0);
    }

    #[test]
    fn fine_ticks_make_tail_percentiles_exact() {
        let h = sample();
        let mut out = Vec::new();
        h.write_hgrm_with_ticks(&mut out, 1.0, 10_000).unwrap();
        let got = parse_hgrm(std::str::from_utf8(&out).unwrap(), 1.0)
            .unwrap()
            .percentiles();
        let want = h.percentiles();
        assert_eq!(got.p99, want.p99);
        assert_eq!(got.p999, want.p999);
    }

    #[test]
    fn saturation_survives_round_trip() {
        let mut h = LatencyHistogram::with_bounds(1_000_000, 3).unwrap();
        h.record(500);
        h.record(7_000_000);
        let mut out = Vec::new();
        h.write_hgrm(&mut out, 1000.0).unwrap();
        let got = parse_hgrm(std::str::from_utf8(&out).unwrap(), 1000.0)
            .unwrap()
            .percentiles();
        assert_eq!(got.saturated, 1);
        assert_eq!(got.count, 2);
    }

    #[test]
    fn empty_histogram_round_trips() {
        let mut out = Vec::new();
        LatencyHistogram::new()
            .write_hgrm(&mut out, 1000.0)
            .unwrap();
        let p = parse_hgrm(std::str::from_utf8(&out).unwrap(), 1000.0)
            .unwrap()
            .percentiles();
        assert_eq!(p, Percentiles::default());
    }

    #[test]
    fn garbage_is_an_error() {
        assert!(parse_hgrm("1.0 abc 3\n", 1.0).is_err());
        assert!(matches!(
            parse_hgrm("1.0 0.5 3\n", 1.0),
            Err(HistError::Missing(_))
        ));
    }
}
