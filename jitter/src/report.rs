//! `hil-jitter report`: reads latency distributions from the files piezo-hil and
//! cyclictest write, and prints them side by side.
//!
//! Accepted inputs, recognised by content (not name): an HdrHistogram `.hgrm`
//! percentile distribution (µs, as the daemon and `timer` write it), a cyclictest `-h`
//! histogram (cyclictest's stdout, the daemon's `.cyclictest` files, `timer`'s), a
//! daemon `summary.json` or a `timer` JSON record, or a daemon run directory.

use std::path::{Path, PathBuf};

use hil_latency::{parse_cyclictest, parse_hgrm, CyclictestThread, HistError};
use hil_latency::{LatencyHistogram, Percentiles};

/// One distribution to report.
#[derive(Debug, Clone)]
pub struct Dist {
    /// Column title.
    pub label: String,
    /// Where it came from.
    pub source: PathBuf,
    /// Summary as the file states it, ns.
    pub percentiles: Percentiles,
    /// The samples, when the file carries the distribution (not just a summary): rebuilt
    /// from 1 µs buckets (cyclictest) or from the percentile lines (`.hgrm`).
    pub hist: Option<LatencyHistogram>,
}

/// Why an input could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Reading failed.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// A histogram file that does not parse.
    #[error("{path}: {source}")]
    Parse {
        /// File.
        path: PathBuf,
        /// Parser's message (with line number).
        source: HistError,
    },
    /// JSON that is neither a daemon summary nor a `timer` record.
    #[error("{path}: {detail}")]
    Json {
        /// File.
        path: PathBuf,
        /// What is missing.
        detail: String,
    },
    /// Nothing recognisable.
    #[error(
        "{path}: not an .hgrm distribution, a cyclictest -h histogram, a summary.json or a run \
         directory (cyclictest must be run with -h N to print a histogram)"
    )]
    Unknown {
        /// File.
        path: PathBuf,
    },
}

fn read(path: &Path) -> Result<String, ReportError> {
    std::fs::read_to_string(path).map_err(|source| ReportError::Io {
        path: path.to_owned(),
        source,
    })
}

fn default_label(path: &Path) -> String {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string());
    match path.parent().and_then(|p| p.file_name()) {
        Some(parent) => format!("{}/{name}", parent.to_string_lossy()),
        None => name,
    }
}

/// Loads `path`; for a run directory or a daemon summary, `metric` picks the interval
/// (`wake_latency`, `exchange`, `compute`, `sample_to_actuation`, `period`).
pub fn load(path: &Path, metric: &str) -> Result<Vec<Dist>, ReportError> {
    if path.is_dir() {
        let hgrm = path.join(format!("{metric}.hgrm"));
        if hgrm.is_file() {
            return load(&hgrm, metric);
        }
        let summary = path.join("summary.json");
        if summary.is_file() {
            return load(&summary, metric);
        }
        return Err(ReportError::Unknown {
            path: path.to_owned(),
        });
    }
    let text = read(path)?;
    let label = default_label(path);
    let trimmed = text.trim_start();
    if trimmed.starts_with('{') {
        return load_json(path, &text, metric, label);
    }
    if text.contains("# Histogram") {
        let h = parse_cyclictest(&text).map_err(|source| ReportError::Parse {
            path: path.to_owned(),
            source,
        })?;
        let many = h.threads.len() > 1;
        return Ok(h
            .threads
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let l = if many {
                    format!("{label}#T{i}")
                } else {
                    label.clone()
                };
                from_cyclictest(l, path, t)
            })
            .collect());
    }
    if text.lines().any(|l| l.trim_start().starts_with("Value")) || text.contains("#[Mean") {
        let d = parse_hgrm(&text, 1000.0).map_err(|source| ReportError::Parse {
            path: path.to_owned(),
            source,
        })?;
        // The 1 µs buckets written beside it (daemon, timer) are the exact distribution;
        // the percentile lines only bound it.
        let sibling = path.with_extension("cyclictest");
        let exact = sibling
            .is_file()
            .then(|| load(&sibling, metric).ok())
            .flatten()
            .and_then(|mut v| v.pop())
            .and_then(|d| d.hist)
            .filter(|h| h.len() == d.total_count);
        let hist = exact.unwrap_or_else(|| {
            let mut hist = LatencyHistogram::new();
            let mut below = 0u64;
            for l in &d.lines {
                let n = l.total_count.saturating_sub(below);
                if n > 0 {
                    hist.record_n((l.value * d.unit_ns).round() as u64, n);
                }
                below = below.max(l.total_count);
            }
            hist
        });
        return Ok(vec![Dist {
            label,
            source: path.to_owned(),
            percentiles: exact_percentiles(path).unwrap_or_else(|| d.percentiles()),
            hist: Some(hist),
        }]);
    }
    Err(ReportError::Unknown {
        path: path.to_owned(),
    })
}

/// The exact summary written beside an `.hgrm`: `<stem>.json` of `timer`, or the daemon's
/// `summary.json` (`timing.<stem>`). The `.hgrm` alone only bounds percentiles that fall
/// between its lines.
fn exact_percentiles(hgrm: &Path) -> Option<Percentiles> {
    let stem = hgrm.file_stem()?.to_str()?;
    let own = hgrm.with_extension("json");
    let (file, pointer) = if own.is_file() {
        (own, "/percentiles".to_owned())
    } else {
        (
            hgrm.with_file_name("summary.json"),
            format!("/timing/{stem}"),
        )
    };
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(file).ok()?).ok()?;
    let p: Percentiles = serde_json::from_value(v.pointer(&pointer)?.clone()).ok()?;
    // Only if it describes the same samples.
    let counted = hgrm_count(hgrm)?;
    (p.count == counted).then_some(p)
}

fn hgrm_count(hgrm: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(hgrm).ok()?;
    parse_hgrm(&text, 1000.0).ok().map(|d| d.total_count)
}

/// A cyclictest thread's column as a distribution (overflows placed at its max).
pub fn from_cyclictest(label: String, source: &Path, t: &CyclictestThread) -> Dist {
    let mut hist = LatencyHistogram::new();
    for (us, &c) in t.buckets.iter().enumerate() {
        if c > 0 {
            hist.record_n(us as u64 * 1000, c);
        }
    }
    if t.overflows > 0 {
        hist.record_n(t.max_us * 1000, t.overflows);
    }
    Dist {
        label,
        source: source.to_owned(),
        percentiles: t.percentiles(),
        hist: Some(hist),
    }
}

fn load_json(
    path: &Path,
    text: &str,
    metric: &str,
    label: String,
) -> Result<Vec<Dist>, ReportError> {
    let bad = |detail: String| ReportError::Json {
        path: path.to_owned(),
        detail,
    };
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| bad(format!("not JSON: {e}")))?;
    let (p, sibling) = if let Some(t) = v.get("timing") {
        let p = t.get(metric).ok_or_else(|| {
            bad(format!(
                "daemon summary without timing.{metric} (metrics: wake_latency, exchange, \
                 compute, sample_to_actuation, period)"
            ))
        })?;
        (p.clone(), path.with_file_name(format!("{metric}.hgrm")))
    } else if let Some(p) = v.get("percentiles") {
        (p.clone(), path.with_extension("hgrm"))
    } else {
        return Err(bad(
            "neither a daemon summary (timing) nor a hil-jitter record (percentiles)".into(),
        ));
    };
    // The distribution beside the summary is better than the summary alone.
    if sibling.is_file() {
        let mut d = load(&sibling, metric)?;
        for x in &mut d {
            x.label = label.clone();
        }
        return Ok(d);
    }
    let percentiles: Percentiles =
        serde_json::from_value(p).map_err(|e| bad(format!("percentiles: {e}")))?;
    Ok(vec![Dist {
        label,
        source: path.to_owned(),
        percentiles,
        hist: None,
    }])
}

/// Reads one value of a summary, ns.
pub type Getter = fn(&Percentiles) -> f64;

/// The rows of every percentile table: name and accessor.
pub const ROWS: [(&str, Getter); 7] = [
    ("min", |p| p.min as f64),
    ("avg", |p| p.mean),
    ("p50", |p| p.p50 as f64),
    ("p99", |p| p.p99 as f64),
    ("p99.9", |p| p.p999 as f64),
    ("p99.99", |p| p.p9999 as f64),
    ("max", |p| p.max as f64),
];

/// Three significant digits, the precision HdrHistogram keeps (so 7710, 18.0, 0.0800):
/// whole µs as cyclictest prints would show a spinning wait's 0.08 µs as 0.
pub fn sig3(us: f64) -> String {
    if us == 0.0 || !us.is_finite() {
        return format!("{us}");
    }
    let digits = (2 - us.abs().log10().floor() as i32).clamp(0, 6) as usize;
    format!("{us:.digits$}")
}

/// Percentiles side by side, µs, one column per distribution, with a ratio column
/// (this ÷ the first, headed "vs <first>") after every column but the first.
pub fn side_by_side(cols: &[(String, Percentiles)]) -> String {
    let width = cols
        .iter()
        .map(|(l, _)| l.chars().count())
        .max()
        .unwrap_or(0)
        .clamp(10, 40);
    let vs = format!("vs {}", cols.first().map_or("", |c| c.0.as_str()));
    let rw = vs.chars().count().max(7);
    let mut s = format!("{:<8}", "(µs)");
    for (i, (label, _)) in cols.iter().enumerate() {
        s.push_str(&format!(" {label:>width$}"));
        if i > 0 {
            s.push_str(&format!(" {vs:>rw$}"));
        }
    }
    s.push('\n');
    for (name, get) in ROWS {
        s.push_str(&format!("{name:<8}"));
        let first = cols.first().map(|(_, p)| get(p));
        for (i, (_, p)) in cols.iter().enumerate() {
            let v = get(p);
            s.push_str(&format!(" {:>width$}", sig3(v / 1000.0)));
            if i > 0 {
                s.push_str(&format!(" {:>rw$}", ratio(v, first.unwrap_or(0.0))));
            }
        }
        s.push('\n');
    }
    s.push_str(&format!("{:<8}", "samples"));
    for (i, (_, p)) in cols.iter().enumerate() {
        s.push_str(&format!(" {:>width$}", p.count));
        if i > 0 {
            s.push_str(&format!(" {:>rw$}", ""));
        }
    }
    s.push('\n');
    if cols.iter().any(|(_, p)| p.saturated > 0) {
        s.push_str(&format!("{:<8}", "over"));
        for (i, (_, p)) in cols.iter().enumerate() {
            s.push_str(&format!(" {:>width$}", p.saturated));
            if i > 0 {
                s.push_str(&format!(" {:>rw$}", ""));
            }
        }
        s.push_str("\n(over: samples beyond the histogram's range, counted at its max)\n");
    }
    s
}

fn ratio(v: f64, first: f64) -> String {
    if first > 0.0 {
        format!("{:.2}", v / first)
    } else {
        "-".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hil-jitter-report-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn sample() -> LatencyHistogram {
        let mut h = LatencyHistogram::new();
        for us in 1..=200u64 {
            h.record_n(us * 1000 + 300, 201 - us);
        }
        h
    }

    #[test]
    fn hgrm_and_cyclictest_of_one_run_agree() {
        let h = sample();
        let mut hgrm = Vec::new();
        h.write_hgrm(&mut hgrm, 1000.0).unwrap();
        let mut ct = Vec::new();
        h.write_cyclictest(&mut ct, 1000).unwrap();
        let a = load(&tmp("a.hgrm", std::str::from_utf8(&hgrm).unwrap()), "x").unwrap();
        let b = load(&tmp("b.txt", std::str::from_utf8(&ct).unwrap()), "x").unwrap();
        let (pa, pb) = (a[0].percentiles, b[0].percentiles);
        assert_eq!(pa.count, h.len());
        assert_eq!(pb.count, h.len());
        // cyclictest truncates to whole µs; the .hgrm keeps 3 digits.
        for (name, get) in ROWS {
            let (x, y) = (get(&pa), get(&pb));
            assert!((x - y).abs() <= 1000.0 + 0.002 * x, "{name}: {x} vs {y}");
        }
        assert_eq!(a[0].hist.as_ref().unwrap().len(), h.len());
    }

    #[test]
    fn an_hgrm_takes_exact_percentiles_and_buckets_from_its_siblings() {
        let h = sample();
        let dir = std::env::temp_dir().join(format!("hil-jitter-sib-{}", std::process::id()));
        crate::output::write_hist(&dir, "timer", &h).unwrap();
        let exact = h.percentiles();
        crate::output::write_json(&dir, "timer", &serde_json::json!({ "percentiles": exact }))
            .unwrap();
        let d = load(&dir.join("timer.hgrm"), "x").unwrap();
        assert_eq!(d[0].percentiles, exact);
        // The 1 µs buckets, not the coarser percentile lines.
        let rebuilt = d[0].hist.as_ref().unwrap();
        assert_eq!(rebuilt.len(), h.len());
        assert_eq!(rebuilt.inner().iter_recorded().count(), 200);
        // A summary of other samples is not taken.
        crate::output::write_json(
            &dir,
            "timer",
            &serde_json::json!({ "percentiles": Percentiles { count: 1, ..exact } }),
        )
        .unwrap();
        assert_ne!(
            load(&dir.join("timer.hgrm"), "x").unwrap()[0].percentiles,
            exact
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn daemon_summary_reads_the_chosen_metric() {
        let p = Percentiles {
            count: 5,
            p50: 7000,
            max: 9000,
            ..Default::default()
        };
        let json = serde_json::json!({ "timing": { "exchange": p } }).to_string();
        let d = load(&tmp("summary.json", &json), "exchange").unwrap();
        assert_eq!(d[0].percentiles, p);
        assert!(d[0].hist.is_none());
        let err = load(&tmp("summary2.json", &json), "compute").unwrap_err();
        assert!(err.to_string().contains("timing.compute"), "{err}");
    }

    #[test]
    fn unknown_content_is_named() {
        let err = load(&tmp("junk.txt", "hello\n"), "x").unwrap_err();
        assert!(err.to_string().contains("junk.txt"), "{err}");
        assert!(err.to_string().contains("-h"), "{err}");
    }

    #[test]
    fn table_has_ratios_against_the_first_column() {
        let a = Percentiles {
            count: 1,
            p50: 10_000,
            p99: 20_000,
            max: 40_000,
            ..Default::default()
        };
        let b = Percentiles {
            p50: 15_000,
            p99: 10_000,
            max: 40_000,
            ..a
        };
        let t = side_by_side(&[("cyclictest".into(), a), ("timer".into(), b)]);
        assert!(t.lines().next().unwrap().ends_with("vs cyclictest"), "{t}");
        let p50 = t.lines().find(|l| l.starts_with("p50")).unwrap();
        assert!(
            p50.contains("10.0") && p50.contains("15.0") && p50.ends_with("1.50"),
            "{t}"
        );
        assert!(t.lines().any(|l| l.starts_with("avg")), "{t}");
        assert_eq!(
            (sig3(7709.0), sig3(18.02), sig3(0.0812)),
            ("7709".into(), "18.0".into(), "0.0812".into())
        );
        let p99 = t.lines().find(|l| l.starts_with("p99 ")).unwrap();
        assert!(p99.ends_with("0.50"), "{t}");
    }
}
