//! Latency histograms in nanoseconds, their summary, the two text formats we exchange
//! (HdrHistogram's percentile distribution, `.hgrm`, and cyclictest's `-h` histogram), and
//! a runner for cyclictest, the anchor every timing figure is compared with.
//!
//! [`LatencyHistogram::record`] runs inside real-time cycles: it never allocates, locks or
//! does I/O. Everything else here (writers, parsers, [`cyclictest`]) is setup-side.
#![deny(missing_docs)]

mod cyclic;
pub mod cyclictest;
mod hgrm;

pub use cyclic::{parse_cyclictest, CyclictestHistogram, CyclictestThread};
pub use hgrm::{parse_hgrm, HgrmDistribution, HgrmLine};

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Largest value [`LatencyHistogram::new`] tracks: 10 s in nanoseconds.
pub const DEFAULT_MAX_NS: u64 = 10_000_000_000;
/// Significant decimal digits kept by [`LatencyHistogram::new`].
pub const DEFAULT_SIGFIG: u8 = 3;

/// Why a histogram could not be built or a file could not be parsed.
#[derive(Debug, thiserror::Error)]
pub enum HistError {
    /// Bounds or precision the histogram cannot represent.
    #[error("invalid histogram bounds: {0}")]
    Creation(#[from] hdrhistogram::CreationError),
    /// A malformed line in a parsed file.
    #[error("line {line}: {msg}")]
    Syntax {
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        msg: String,
    },
    /// A required line never appeared.
    #[error("missing {0}")]
    Missing(&'static str),
}

/// A fixed-range latency histogram in nanoseconds.
///
/// The counts array is allocated once in the constructor and never resized, so
/// [`record`](Self::record) is allocation-free and may run in the cycle. Values above the
/// range are clamped to it and counted in [`saturated`](Self::saturated), never dropped.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    hist: Histogram<u64>,
    saturated: u64,
    /// The exact extremes recorded: the histogram only knows their buckets, whose top can
    /// lie above the largest value (a max of 7712.77 µs for 7709 recorded).
    lo: u64,
    hi: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// 1 ns .. 10 s at 3 significant digits (about 200 KiB of counts).
    pub fn new() -> Self {
        Self::with_bounds(DEFAULT_MAX_NS, DEFAULT_SIGFIG).expect("default bounds are valid")
    }

    /// 1 ns .. `max_ns` at `sigfig` significant digits (0..=5).
    pub fn with_bounds(max_ns: u64, sigfig: u8) -> Result<Self, HistError> {
        let mut hist = Histogram::new_with_bounds(1, max_ns.max(2), sigfig)?;
        // Resizing would allocate inside the cycle.
        hist.auto(false);
        Ok(Self {
            hist,
            saturated: 0,
            lo: u64::MAX,
            hi: 0,
        })
    }

    /// Records one latency. Allocation-free; clamps and counts values above the range.
    #[inline]
    pub fn record(&mut self, value_ns: u64) {
        self.record_n(value_ns, 1);
    }

    /// Records `count` occurrences of one latency (same clamping as [`record`](Self::record)).
    #[inline]
    pub fn record_n(&mut self, value_ns: u64, count: u64) {
        let high = self.hist.high();
        let v = if value_ns > high {
            self.saturated += count;
            high
        } else {
            value_ns
        };
        if count > 0 {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
        // Cannot fail: 0 <= v <= high and the range is fixed.
        let _ = self.hist.record_n(v, count);
    }

    /// Samples that were above the range and recorded as its maximum.
    pub fn saturated(&self) -> u64 {
        self.saturated
    }

    /// Number of samples.
    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    /// No samples yet.
    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    /// Largest value tracked without saturating, in ns.
    pub fn max_trackable_ns(&self) -> u64 {
        self.hist.high()
    }

    /// Forgets all samples (keeps the allocation).
    pub fn reset(&mut self) {
        self.hist.reset();
        self.saturated = 0;
        self.lo = u64::MAX;
        self.hi = 0;
    }

    /// Adds another histogram's samples; fails if its range exceeds ours.
    pub fn merge(&mut self, other: &LatencyHistogram) -> Result<(), hdrhistogram::AdditionError> {
        self.hist.add(&other.hist)?;
        self.saturated += other.saturated;
        self.lo = self.lo.min(other.lo);
        self.hi = self.hi.max(other.hi);
        Ok(())
    }

    /// The underlying HdrHistogram (for serialisation or custom iteration).
    pub fn inner(&self) -> &Histogram<u64> {
        &self.hist
    }

    /// Summary statistics in nanoseconds.
    pub fn percentiles(&self) -> Percentiles {
        let h = &self.hist;
        if h.is_empty() {
            return Percentiles {
                saturated: self.saturated,
                ..Percentiles::default()
            };
        }
        // HdrHistogram answers a quantile with the top of its bucket, which may lie
        // beyond the largest value recorded: a p99.99 above max reads as an error.
        let (lo, hi) = (self.lo.min(self.hi), self.hi);
        let q = |p: f64| h.value_at_quantile(p).clamp(lo, hi);
        Percentiles {
            count: h.len(),
            min: lo,
            mean: h.mean(),
            p50: q(0.50),
            p90: q(0.90),
            p99: q(0.99),
            p999: q(0.999),
            p9999: q(0.9999),
            max: hi,
            saturated: self.saturated,
        }
    }

    /// Writes the HdrHistogram percentile distribution (`.hgrm`), values divided by
    /// `output_unit_ns` (1000.0 writes microseconds), 5 ticks per half distance like Java.
    pub fn write_hgrm<W: std::io::Write>(
        &self,
        out: &mut W,
        output_unit_ns: f64,
    ) -> std::io::Result<()> {
        hgrm::write(self, out, output_unit_ns, 5)
    }

    /// As [`write_hgrm`](Self::write_hgrm) with a chosen number of ticks per half distance
    /// (more ticks: finer percentile lines).
    pub fn write_hgrm_with_ticks<W: std::io::Write>(
        &self,
        out: &mut W,
        output_unit_ns: f64,
        ticks_per_half_distance: u32,
    ) -> std::io::Result<()> {
        hgrm::write(self, out, output_unit_ns, ticks_per_half_distance.max(1))
    }

    /// Writes cyclictest's `-h` layout: 1 µs buckets `0..buckets_us`, then the summary lines.
    /// Values at or above `buckets_us` µs count as overflows, as in cyclictest.
    pub fn write_cyclictest<W: std::io::Write>(
        &self,
        out: &mut W,
        buckets_us: usize,
    ) -> std::io::Result<()> {
        cyclic::write(self, out, buckets_us)
    }
}

/// Summary of a latency distribution; all values in nanoseconds.
///
/// Quantiles are HdrHistogram's "value at quantile" (highest value equivalent to the bucket
/// reached), so they are upper bounds within the histogram's precision.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Number of samples.
    pub count: u64,
    /// Smallest sample.
    pub min: u64,
    /// Mean.
    pub mean: f64,
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// 99.99th percentile.
    pub p9999: u64,
    /// Largest sample (or the range's top if any saturated).
    pub max: u64,
    /// Samples above the tracked range (or cyclictest's histogram overflows).
    pub saturated: u64,
}

impl std::fmt::Display for Percentiles {
    /// One line in microseconds, for logs and reports.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let us = |v: u64| v as f64 / 1000.0;
        write!(
            f,
            "n={} min={:.1} mean={:.1} p50={:.1} p90={:.1} p99={:.1} p99.9={:.1} p99.99={:.1} max={:.1} us",
            self.count,
            us(self.min),
            self.mean / 1000.0,
            us(self.p50),
            us(self.p90),
            us(self.p99),
            us(self.p999),
            us(self.p9999),
            us(self.max)
        )?;
        if self.saturated > 0 {
            write!(f, " ({} saturated)", self.saturated)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_percentile_lies_beyond_the_largest_or_smallest_value() {
        let mut h = LatencyHistogram::new();
        for v in [7_709_000u64, 18_020, 18_020, 18_020] {
            h.record(v);
        }
        let p = h.percentiles();
        for q in [p.p50, p.p90, p.p99, p.p999, p.p9999] {
            assert!(q >= p.min && q <= p.max, "{p:?}");
        }
        assert_eq!(p.p9999, 7_709_000);
    }

    #[test]
    fn percentiles_of_known_data() {
        let mut h = LatencyHistogram::new();
        for v in 1..=1000u64 {
            h.record(v);
        }
        let p = h.percentiles();
        assert_eq!(p.count, 1000);
        assert_eq!(p.min, 1);
        assert_eq!(p.max, 1000);
        assert_eq!(p.p50, 500);
        assert_eq!(p.p90, 900);
        assert_eq!(p.p99, 990);
        assert_eq!(p.p999, 999);
        assert_eq!(p.p9999, 1000);
        assert!((p.mean - 500.5).abs() < 1e-9);
        assert_eq!(p.saturated, 0);
    }

    #[test]
    fn empty_histogram_is_all_zero() {
        let p = LatencyHistogram::new().percentiles();
        assert_eq!(p, Percentiles::default());
    }

    #[test]
    fn saturation_is_counted_not_dropped() {
        let mut h = LatencyHistogram::with_bounds(1_000_000, 3).unwrap();
        h.record(10);
        h.record(5_000_000);
        h.record_n(u64::MAX, 3);
        let p = h.percentiles();
        assert_eq!(p.count, 5);
        assert_eq!(p.saturated, 4);
        assert!(p.max >= 1_000_000);
        h.reset();
        assert_eq!(h.saturated(), 0);
        assert!(h.is_empty());
    }

    #[test]
    fn percentiles_serde_round_trip() {
        let mut h = LatencyHistogram::new();
        h.record_n(12_345, 7);
        let p = h.percentiles();
        let json = serde_json::to_string(&p).unwrap();
        let back: Percentiles = serde_json::from_str(&json).unwrap();
        assert_eq!(p, back);
    }

    #[test]
    fn merge_adds_counts_and_saturation() {
        let mut a = LatencyHistogram::with_bounds(1_000, 3).unwrap();
        let mut b = LatencyHistogram::with_bounds(1_000, 3).unwrap();
        a.record(5);
        b.record(2_000);
        a.merge(&b).unwrap();
        assert_eq!(a.len(), 2);
        assert_eq!(a.saturated(), 1);
    }
}
