//! The two pictures engineers know from cyclictest and HdrHistogram: a latency histogram
//! with log-scaled counts, and the percentile curve (latency against 1/(1−q), so p99,
//! p99.9 and p99.99 are evenly spaced decades).

use std::path::{Path, PathBuf};

use hil_latency::Percentiles;
use hil_plot::{Axis, Chart, PlotError, Series};

use crate::report::Dist;

/// A histogram's x range stops at this many times the largest p99, so one outlier of
/// milliseconds does not squash the body into one column; samples beyond are counted in
/// the legend.
const TAIL_CUT: f64 = 5.0;
/// Buckets across the histogram's x range (1 µs each while the range is below this).
const MAX_BUCKETS: f64 = 1000.0;

/// Writes `<stem>-histogram.{png,svg}` and `<stem>-percentiles.{png,svg}`.
pub fn write(stem: &Path, title: &str, dists: &[Dist]) -> Result<Vec<PathBuf>, PlotError> {
    if let Some(dir) = stem.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| PlotError::Write {
            path: dir.to_owned(),
            reason: e.to_string(),
        })?;
    }
    let mut files = Vec::new();
    if let Some(c) = histogram_chart(title, dists) {
        files.extend(c.write(&suffixed(stem, "histogram"))?);
    }
    files.extend(percentile_chart(title, dists).write(&suffixed(stem, "percentiles"))?);
    Ok(files)
}

fn suffixed(stem: &Path, what: &str) -> PathBuf {
    let name = stem
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "report".into());
    stem.with_file_name(format!("{name}-{what}"))
}

/// Counts per bucket; `None` when no input carries a distribution (summaries only).
pub fn histogram_chart(title: &str, dists: &[Dist]) -> Option<Chart> {
    let with: Vec<&Dist> = dists.iter().filter(|d| d.hist.is_some()).collect();
    if with.is_empty() {
        return None;
    }
    let max_us = with
        .iter()
        .map(|d| d.percentiles.max as f64 / 1000.0)
        .fold(0.0, f64::max);
    let p99_us = with
        .iter()
        .map(|d| d.percentiles.p99 as f64 / 1000.0)
        .fold(0.0, f64::max);
    let hi_us = max_us.min(TAIL_CUT * p99_us).max(10.0).ceil();
    let top = with
        .iter()
        .filter_map(|d| d.hist.as_ref())
        .map(|h| h.len())
        .max()
        .unwrap_or(1) as f64;
    let width_us = (hi_us / MAX_BUCKETS).ceil().max(1.0);
    let n_buckets = (hi_us / width_us).ceil() as usize + 1;
    let mut chart = Chart::new(
        &format!("{title}: latency histogram ({width_us:.0} µs buckets)"),
        Axis::linear("latency (µs)").range(0.0, n_buckets as f64 * width_us),
        // From 0.5 so a bucket of one sample stands clear of the axis.
        Axis::log10("samples per bucket (log scale)").range(0.5, top * 2.0),
    );
    for d in with {
        let h = d.hist.as_ref().expect("filtered").inner();
        let mut counts = vec![0u64; n_buckets];
        let mut beyond = 0u64;
        for v in h.iter_recorded() {
            let us = h.lowest_equivalent(v.value_iterated_to()) as f64 / 1000.0;
            match counts.get_mut((us / width_us) as usize) {
                Some(c) => *c += v.count_at_value(),
                None => beyond += v.count_at_value(),
            }
        }
        let x: Vec<f64> = (0..n_buckets).map(|i| i as f64 * width_us).collect();
        // Empty buckets are left out of a log axis; a step series then bridges them at
        // the last level, so each bucket is drawn as a point on its count instead.
        let y: Vec<f64> = counts.iter().map(|&c| c as f64).collect();
        let label = if beyond > 0 {
            format!(
                "{} ({beyond} beyond {hi_us:.0} µs, max {:.0})",
                d.label,
                d.percentiles.max as f64 / 1000.0
            )
        } else {
            d.label.clone()
        };
        chart = chart.with(Series::steps(&label, x, y));
    }
    Some(chart)
}

/// Latency at each percentile level, log-log.
pub fn percentile_chart(title: &str, dists: &[Dist]) -> Chart {
    let mut chart = Chart::new(
        &format!("{title}: latency by percentile"),
        Axis::log10("percentile as 1/(1−q): 10 = p90, 100 = p99, 1000 = p99.9, 10⁴ = p99.99"),
        Axis::log10("latency (µs)"),
    );
    for d in dists {
        let (x, y) = match &d.hist {
            Some(h) => curve(h.inner(), d.percentiles.count),
            None => summary_points(&d.percentiles),
        };
        chart = chart.with(match d.hist {
            Some(_) => Series::line(&d.label, x, y),
            None => Series::points(&format!("{} (summary only)", d.label), x, y),
        });
    }
    chart
}

fn curve(h: &hdrhistogram::Histogram<u64>, n: u64) -> (Vec<f64>, Vec<f64>) {
    // 20 points per decade up to the last level the sample count supports.
    let decades = (n.max(2) as f64).log10();
    let steps = (decades * 20.0).floor() as usize;
    let mut x = Vec::with_capacity(steps + 1);
    let mut y = Vec::with_capacity(steps + 1);
    for k in 0..=steps {
        let inv = 10f64.powf(k as f64 / 20.0);
        let q = 1.0 - 1.0 / inv;
        x.push(inv);
        y.push(h.value_at_quantile(q) as f64 / 1000.0);
    }
    x.push(n as f64);
    y.push(h.max() as f64 / 1000.0);
    (x, y)
}

fn summary_points(p: &Percentiles) -> (Vec<f64>, Vec<f64>) {
    let pts = [
        (2.0, p.p50),
        (10.0, p.p90),
        (100.0, p.p99),
        (1000.0, p.p999),
        (10_000.0, p.p9999),
    ];
    (
        pts.iter().map(|(x, _)| *x).collect(),
        pts.iter().map(|(_, v)| *v as f64 / 1000.0).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use hil_latency::LatencyHistogram;

    fn dist(label: &str, scale: u64, with_hist: bool) -> Dist {
        let mut h = LatencyHistogram::new();
        for us in 1..=300u64 {
            h.record_n(us * 1000 * scale, 1 + (300 - us) * 10);
        }
        h.record(50_000_000); // one 50 ms outlier
        Dist {
            label: label.into(),
            source: PathBuf::from(label),
            percentiles: h.percentiles(),
            hist: with_hist.then_some(h),
        }
    }

    #[test]
    fn histogram_cuts_the_tail_and_says_so() {
        let c = histogram_chart("t", &[dist("a", 1, true), dist("b", 2, true)]).unwrap();
        let hi = c.x.range.unwrap().1;
        assert!(hi < 50_000.0, "x range {hi} µs includes the outlier");
        assert!(
            c.series[0].label.contains("1 beyond"),
            "{}",
            c.series[0].label
        );
        // Every sample inside the range is in some bucket.
        let inside: f64 = c.series[0].y.iter().sum();
        assert_eq!(inside as u64 + 1, dist("a", 1, true).percentiles.count);
    }

    #[test]
    fn summaries_alone_give_percentile_points_only() {
        let d = [dist("s", 1, false)];
        assert!(histogram_chart("t", &d).is_none());
        let c = percentile_chart("t", &d);
        assert_eq!(c.series[0].x, vec![2.0, 10.0, 100.0, 1000.0, 10_000.0]);
    }

    #[test]
    fn files_are_written() {
        let dir = std::env::temp_dir().join(format!("hil-jitter-plots-{}", std::process::id()));
        let files = write(&dir.join("r"), "test", &[dist("a", 1, true)]).unwrap();
        assert_eq!(files.len(), 4);
        for f in files {
            assert!(
                std::fs::metadata(&f).unwrap().len() > 1000,
                "{}",
                f.display()
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
