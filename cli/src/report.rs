//! `hil report RUN_DIR [RUN_DIR ...]`: the plots an engineer would otherwise make by hand
//! from recorded runs — reference and output, tracking error, control input, the
//! hysteresis loop (y against u) and the latency histograms — as PNG and SVG, and a
//! one-page Markdown and HTML report with the metrics table. Several runs are overlaid
//! (e.g. PI, SMC and H∞ at one frequency, as in the dissertation's Table 5.1).
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use hil_daemon::experiment::Experiment;
use hil_daemon::summary::{value, RunSummary};
use hil_plot::{decimate_min_max, Axis, Chart, Series};
use hil_recorder::{read_npy, Record, NPY_FILE};

/// Arguments of `hil report`.
#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// Run directories (each holds summary.json, and telemetry.npy if it was recorded).
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// Where to write the report: default `<RUN_DIR>/report` for one run, `./report`
    /// for several.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Start of the time plots, s (default: the run's start).
    #[arg(long)]
    pub from: Option<f64>,
    /// End of the time plots, s (default: the run's end).
    #[arg(long)]
    pub to: Option<f64>,
    /// Points per series in time plots: long runs are reduced to the minimum and
    /// maximum of each of this many columns, so spikes stay visible.
    #[arg(long, default_value_t = 1000)]
    pub columns: usize,
}

/// One run as the report sees it.
struct Run {
    dir: PathBuf,
    label: String,
    controller: String,
    summary: RunSummary,
    records: Vec<Record>,
}

fn load(dir: &Path) -> Result<Run> {
    let sp = dir.join("summary.json");
    let text = std::fs::read_to_string(&sp)
        .with_context(|| format!("{}: not a run directory", dir.display()))?;
    let summary: RunSummary =
        serde_json::from_str(&text).with_context(|| format!("reading {}", sp.display()))?;
    let controller = Experiment::parse(&summary.experiment_text, &sp.display().to_string())
        .ok()
        .and_then(|e| serde_json::to_value(&e.file.controller).ok())
        .and_then(|v| v["kind"].as_str().map(str::to_owned))
        .unwrap_or_else(|| "?".into());
    let npy = dir.join(NPY_FILE);
    let records = if npy.exists() {
        read_npy(&npy)?
    } else {
        eprintln!(
            "hil report: {} has no {NPY_FILE} (recording was off): no time plots for it",
            dir.display()
        );
        Vec::new()
    };
    Ok(Run {
        dir: dir.to_owned(),
        label: String::new(),
        controller,
        summary,
        records,
    })
}

/// Labels that tell runs apart: the controller kind, plus the experiment name when
/// kinds repeat.
fn label_runs(runs: &mut [Run]) {
    let kinds: Vec<String> = runs.iter().map(|r| r.controller.clone()).collect();
    for (i, r) in runs.iter_mut().enumerate() {
        let repeated = kinds.iter().filter(|k| **k == kinds[i]).count() > 1;
        r.label = if kinds.len() == 1 {
            r.summary.experiment.clone()
        } else if repeated {
            format!("{} ({})", r.controller, r.summary.experiment)
        } else {
            r.controller.clone()
        };
    }
    // Same controller and experiment twice (e.g. recording on and off): the directory.
    let labels: Vec<String> = runs.iter().map(|r| r.label.clone()).collect();
    for (i, r) in runs.iter_mut().enumerate() {
        if labels.iter().filter(|l| **l == labels[i]).count() > 1 {
            let name = r.dir.file_name().map(|n| n.to_string_lossy().into_owned());
            r.label = format!("{} [{}]", r.controller, name.unwrap_or_default());
        }
    }
}

/// The time window is a range, or the plots would be empty or nonsense.
fn check_window(args: &ReportArgs) -> Result<()> {
    for (flag, v) in [("--from", args.from), ("--to", args.to)] {
        if let Some(v) = v {
            if !v.is_finite() || v < 0.0 {
                bail!("{flag} {v}: must be a time in seconds, >= 0");
            }
        }
    }
    if let (Some(a), Some(b)) = (args.from, args.to) {
        if a >= b {
            bail!("--from {a} is not before --to {b}");
        }
    }
    if args.columns == 0 {
        bail!("--columns must be at least 1");
    }
    Ok(())
}

/// Runs `hil report`.
/// One chart of a report as written.
#[derive(Clone, Debug)]
pub struct Drawn {
    /// File stem (`tracking`, `error-zoom`).
    pub stem: String,
    /// Its title.
    pub title: String,
    /// The PNG.
    pub png: PathBuf,
    /// Where its plot sits in the PNG: nothing a series draws is outside.
    pub area: hil_plot::PlotArea,
}

/// Draws every chart of `runs` into `out` (PNG and SVG); a chart that cannot be drawn is
/// reported on stderr and left out.
fn draw(runs: &[Run], args: &ReportArgs, out: &Path) -> Vec<Drawn> {
    let mut drawn = Vec::new();
    for (stem, chart) in charts(runs, args) {
        let png = out.join(format!("{stem}.png"));
        let both = chart.write_png(&png).and_then(|area| {
            chart
                .write_svg(&out.join(format!("{stem}.svg")))
                .map(|_| area)
        });
        match both {
            Ok(area) => drawn.push(Drawn {
                title: chart.title.clone(),
                stem,
                png,
                area,
            }),
            Err(e) => eprintln!("hil report: {stem}: {e}"),
        }
    }
    drawn
}

/// The charts of the runs in `args.runs`, written into `out`: for tests that look at
/// the pixels.
pub fn render(args: &ReportArgs, out: &Path) -> Result<Vec<Drawn>> {
    let runs = load_all(args)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    Ok(draw(&runs, args, out))
}

/// The runs of `args`, checked and labelled.
fn load_all(args: &ReportArgs) -> Result<Vec<Run>> {
    check_window(args)?;
    let mut runs = args
        .runs
        .iter()
        .map(|d| load(d))
        .collect::<Result<Vec<_>>>()?;
    label_runs(&mut runs);
    Ok(runs)
}

/// `hil report`.
pub fn report(args: ReportArgs) -> Result<i32> {
    let runs = load_all(&args)?;
    let out = args.out.clone().unwrap_or_else(|| {
        if runs.len() == 1 {
            runs[0].dir.join("report")
        } else {
            PathBuf::from("report")
        }
    });
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let drawn = draw(&runs, &args, &out);
    let written: Vec<(String, String)> = drawn
        .iter()
        .map(|d| (d.stem.clone(), d.title.clone()))
        .collect();
    if written.is_empty() {
        bail!("no chart could be drawn from {} run(s)", runs.len());
    }
    let md = markdown(&runs, &written);
    std::fs::write(out.join("report.md"), md)?;
    std::fs::write(out.join("report.html"), html(&runs, &written))?;
    println!(
        "report of {} run(s): {} charts, {}, {}",
        runs.len(),
        written.len(),
        out.join("report.md").display(),
        out.join("report.html").display()
    );
    Ok(0)
}

/// The window of the time plots.
fn in_window(args: &ReportArgs, t: f64) -> bool {
    args.from.is_none_or(|a| t >= a) && args.to.is_none_or(|b| t <= b)
}

fn time_series(run: &Run, args: &ReportArgs, f: impl Fn(&Record) -> f64) -> (Vec<f64>, Vec<f64>) {
    let (t, v): (Vec<f64>, Vec<f64>) = run
        .records
        .iter()
        .filter(|r| in_window(args, r.t))
        .map(|r| (r.t, f(r)))
        .unzip();
    decimate_min_max(&t, &v, args.columns)
}

/// The last few periods of the run's reference (3 of its fundamental; a tenth of the
/// run without one), where r and y are both seen, not a solid band.
fn zoom_span(run: &Run) -> f64 {
    let f = hil_daemon::experiment::Experiment::parse(&run.summary.experiment_text, "summary")
        .ok()
        .and_then(|e| e.prepare().ok())
        .map_or(0.0, |p| p.reference.frequency());
    let length = run.records.last().map_or(0.0, |r| r.t);
    if f > 0.0 {
        (3.0 / f).min(length)
    } else {
        0.1 * length
    }
}

/// The evaluation window shaded, missed samples and overruns marked: what a reader of
/// any time plot must know about the stretch they look at.
fn annotate(c: Chart, run: &Run, args: &ReportArgs) -> Chart {
    let ws = run.summary.tracking.window_start_s;
    let end = run.records.last().map_or(ws, |r| r.t);
    let at = |bit: u32| -> Vec<f64> {
        run.records
            .iter()
            .filter(|r| r.flags & bit != 0 && in_window(args, r.t))
            .map(|r| r.t)
            .collect()
    };
    c.shade(ws, end, "evaluation window")
        .mark("missed samples", at(shm_schema::TELEMETRY_MISSED_SAMPLE))
        .mark("overruns", at(shm_schema::TELEMETRY_OVERRUN))
        .mark("parameter changes", at(shm_schema::TELEMETRY_RETUNED))
}

/// A whole-run time chart: min and max of each column, filled.
fn envelope_of(run: &Run, args: &ReportArgs, label: &str, f: fn(&Record) -> f64) -> Series {
    let (t, v): (Vec<f64>, Vec<f64>) = run
        .records
        .iter()
        .filter(|r| in_window(args, r.t))
        .map(|r| (r.t, f(r)))
        .unzip();
    let (x, lo, hi) = hil_plot::envelope(&t, &v, args.columns);
    Series::envelope(label, x, lo, hi)
}

fn unit(run: &Run, role: &str, fallback: &str) -> String {
    let u = run.summary.unit_of(role);
    let u = u.trim();
    if u.is_empty() {
        fallback.to_owned()
    } else {
        u.to_owned()
    }
}

fn charts(runs: &[Run], args: &ReportArgs) -> Vec<(String, Chart)> {
    let recorded: Vec<&Run> = runs.iter().filter(|r| !r.records.is_empty()).collect();
    let mut out = Vec::new();
    if !recorded.is_empty() {
        let time = || Axis::linear("time (s)");
        let first = recorded[0];
        let (pu, du) = (unit(first, "position", "µm"), unit(first, "drive", "V"));
        let one = recorded.len() == 1;
        let whole = |c: Chart| if one { annotate(c, first, args) } else { c };
        // An open loop whose reference is the drive has no r on the position axis and no
        // tracking error to draw; its u and the u–y loop say what there is to say.
        let drive_ref = recorded
            .iter()
            .all(|r| r.summary.tracking.reference_is_drive);
        let c = Chart::new(
            if drive_ref {
                "Output, whole run (min and max per column)"
            } else {
                "Reference and output, whole run (min and max per column)"
            },
            time(),
            Axis::linear(&format!("position ({pu})")),
        );
        let c = if drive_ref {
            c
        } else {
            c.with(envelope_of(first, args, "reference r", |r| r.r))
        };
        let c = recorded.iter().fold(c, |c, run| {
            c.with(envelope_of(run, args, &format!("y: {}", run.label), |r| {
                r.y
            }))
        });
        out.push(("tracking".to_owned(), whole(c)));
        // The last periods, every sample: r over y so both show.
        let span = zoom_span(first);
        let to = args
            .to
            .unwrap_or_else(|| first.records.last().map_or(0.0, |r| r.t));
        let zoom = ReportArgs {
            runs: Vec::new(),
            out: None,
            from: Some(args.from.map_or(to - span, |a| a.max(to - span))),
            to: Some(to),
            columns: args.columns,
        };
        let mut c = Chart::new(
            &if drive_ref {
                format!("Output, the last {}", seconds(span))
            } else {
                format!("Reference and output, the last {}", seconds(span))
            },
            time(),
            Axis::linear(&format!("position ({pu})")),
        );
        if !drive_ref {
            let (t, r) = time_series(first, &zoom, |r| r.r);
            c = c.with(Series::line("reference r", t, r));
        }
        for run in &recorded {
            let (t, y) = time_series(run, &zoom, |r| r.y);
            c = c.with(Series::line(&format!("y: {}", run.label), t, y));
        }
        out.push((
            "tracking-zoom".to_owned(),
            if one { annotate(c, first, &zoom) } else { c },
        ));
        for (stem, title, axis, f) in [
            (
                "error",
                "Tracking error e = r − y",
                format!("error ({pu})"),
                (|r: &Record| r.e) as fn(&Record) -> f64,
            ),
            (
                "control",
                "Control input",
                format!("u ({du})"),
                |r: &Record| r.u,
            ),
        ] {
            if drive_ref && stem == "error" {
                continue;
            }
            let mut c = Chart::new(
                &format!("{title}, whole run (min and max per column)"),
                time(),
                Axis::linear(&axis),
            );
            for run in &recorded {
                c = c.with(envelope_of(run, args, &run.label, f));
            }
            out.push((stem.to_owned(), whole(c)));
        }
        if !drive_ref {
            let mut c = Chart::new(
                &format!("Tracking error e = r − y, the last {}", seconds(span)),
                time(),
                Axis::linear(&format!("error ({pu})")),
            );
            for run in &recorded {
                let (t, e) = time_series(run, &zoom, |r| r.e);
                c = c.with(Series::line(&run.label, t, e));
            }
            out.push((
                "error-zoom".to_owned(),
                if one { annotate(c, first, &zoom) } else { c },
            ));
        }
        // The loop over the evaluation window: the steady state, not the transient.
        let mut c = Chart::new(
            "Hysteresis loop over the evaluation window",
            Axis::linear(&format!("u ({du})")),
            Axis::linear(&format!("y ({pu})")),
        );
        for run in &recorded {
            let ws = run.summary.tracking.window_start_s;
            let (u, y): (Vec<f64>, Vec<f64>) = run
                .records
                .iter()
                .filter(|r| r.t >= ws && in_window(args, r.t) && !r.y.is_nan())
                .map(|r| (r.u, r.y))
                .unzip();
            let (u, y) = thin(&u, &y, 20 * args.columns);
            c = c.with(Series::line(&run.label, u, y));
        }
        out.push(("hysteresis".to_owned(), c));
    }
    for (stem, title, f) in [
        (
            "latency-wake",
            "Wake-up latency",
            (|r: &Record| r.wake_latency) as fn(&Record) -> u32,
        ),
        ("latency-exchange", "Exchange round trip", |r: &Record| {
            r.exchange
        }),
        ("latency-compute", "Controller compute", |r: &Record| {
            r.compute
        }),
        (
            "latency-sample-to-actuation",
            "Sample-to-actuation",
            |r: &Record| r.sample_to_actuation,
        ),
    ] {
        let mut series = Vec::new();
        for run in &recorded {
            let v: Vec<u32> = run.records.iter().map(f).filter(|&v| v > 0).collect();
            if v.is_empty() {
                continue; // not measured in this mode (lockstep has no wake-up latency)
            }
            let (x, n) = log_histogram(&v);
            series.push(Series::steps(&run.label, x, n));
        }
        if series.is_empty() {
            continue;
        }
        // From 0.5 so that bins of a single cycle (the worst cases) stand off the axis.
        let top = series
            .iter()
            .flat_map(|s| s.y.iter().copied())
            .fold(1.0, f64::max);
        let mut c = Chart::new(
            &format!("{title} (per cycle, 20 bins per decade)"),
            Axis::log10(&format!("{} (µs)", title.to_lowercase())),
            Axis::log10("cycles").range(0.5, top * 2.0),
        );
        c.series = series;
        out.push((stem.to_owned(), c));
    }
    out
}

fn seconds(s: f64) -> String {
    let short = |v: f64| {
        let t = format!("{v:.3}");
        t.trim_end_matches('0').trim_end_matches('.').to_owned()
    };
    if s >= 1.0 {
        format!("{} s", short(s))
    } else {
        format!("{} ms", short(s * 1e3))
    }
}

/// Every n-th point, for the loop plot: y against u is not a function of time, so min/max
/// columns do not apply; steady-state loops repeat, so thinning loses nothing visible.
fn thin(x: &[f64], y: &[f64], max: usize) -> (Vec<f64>, Vec<f64>) {
    let step = x.len().div_ceil(max.max(1)).max(1);
    (
        x.iter().step_by(step).copied().collect(),
        y.iter().step_by(step).copied().collect(),
    )
}

/// Counts in log-spaced bins (20 per decade), x at each bin's lower edge in µs; the last
/// point closes the staircase.
fn log_histogram(ns: &[u32]) -> (Vec<f64>, Vec<f64>) {
    const PER_DECADE: f64 = 20.0;
    let bin = |v: u32| ((v as f64).log10() * PER_DECADE).floor() as i64;
    let lo = ns.iter().map(|&v| bin(v)).min().unwrap_or(0);
    let hi = ns.iter().map(|&v| bin(v)).max().unwrap_or(0);
    let mut counts = vec![0u64; (hi - lo + 1) as usize];
    for &v in ns {
        counts[(bin(v) - lo) as usize] += 1;
    }
    let edge = |b: i64| 10f64.powf(b as f64 / PER_DECADE) / 1000.0;
    let mut x: Vec<f64> = (lo..=hi).map(edge).collect();
    let mut y: Vec<f64> = counts.iter().map(|&c| c as f64).collect();
    x.push(edge(hi + 1));
    y.push(*y.last().unwrap_or(&0.0));
    (x, y)
}

struct Row {
    cells: Vec<String>,
}

const HEADER: [&str; 14] = [
    "run",
    "experiment",
    "mode",
    "rate (Hz)",
    "cycles",
    "end",
    "max |e| (µm)",
    "mean |e| (µm)",
    "RMS e (µm)",
    "peak |u| (V)",
    "missed / overruns",
    "recorded / lost",
    "wake-up p99.9 (µs)",
    "exchange p99.9 (µs)",
];

fn rows(runs: &[Run]) -> Vec<Row> {
    runs.iter()
        .map(|r| {
            let s = &r.summary;
            let t = &s.tracking;
            let p999 = |p: &hil_latency::Percentiles| {
                if p.count == 0 {
                    "–".to_owned()
                } else {
                    format!("{:.2}", p.p999 as f64 / 1e3)
                }
            };
            let end = serde_json::to_value(&s.end)
                .ok()
                .and_then(|v| v["reason"].as_str().map(str::to_owned))
                .unwrap_or_default();
            let rec = s.recording.as_ref().map_or("off".to_owned(), |x| {
                format!("{} / {}", x.records_written, x.records_lost)
            });
            // An open loop driven by its reference has no tracking error: said once.
            let error = |v: f64, first: bool| match (t.reference_is_drive, first) {
                (true, true) => "– (open loop: r is the drive)".to_owned(),
                (true, false) => "–".to_owned(),
                _ => value(v, 4),
            };
            Row {
                cells: vec![
                    r.label.clone(),
                    s.experiment.clone(),
                    format!("{:?}", s.mode).to_lowercase(),
                    format!("{}", s.rate_hz),
                    format!("{}/{}", s.cycles_done, s.cycles_planned),
                    end,
                    error(t.max_abs_error, true),
                    error(t.mean_abs_error, false),
                    error(t.rms_error, false),
                    value(t.peak_abs_u, 3),
                    format!("{} / {}", s.missed_samples, s.overruns),
                    rec,
                    p999(&s.timing.wake_latency),
                    p999(&s.timing.exchange),
                ],
            }
        })
        .collect()
}

fn markdown(runs: &[Run], charts: &[(String, String)]) -> String {
    let mut s = String::from("# Experiment report\n\n");
    let _ = writeln!(
        s,
        "Runs: {}. Tracking metrics over each run's evaluation window (t ≥ window start).\n",
        runs.iter()
            .map(|r| format!("`{}`", r.dir.display()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    // `|e|` would end a Markdown table cell.
    let cell = |c: &str| c.replace('|', "\\|");
    let head: Vec<String> = HEADER.iter().map(|h| cell(h)).collect();
    let _ = writeln!(s, "| {} |", head.join(" | "));
    let _ = writeln!(s, "|{}|", vec!["---"; HEADER.len()].join("|"));
    for r in rows(runs) {
        let cells: Vec<String> = r.cells.iter().map(|c| cell(c)).collect();
        let _ = writeln!(s, "| {} |", cells.join(" | "));
    }
    s.push('\n');
    for (stem, title) in charts {
        let _ = writeln!(s, "![{title}]({stem}.png)\n");
    }
    s
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn html(runs: &[Run], charts: &[(String, String)]) -> String {
    let mut s = String::from(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>Experiment report</title>\n\
         <style>body{font-family:sans-serif;max-width:1100px;margin:2em auto}\
         table{border-collapse:collapse;font-size:0.85em}td,th{border:1px solid #bbb;\
         padding:3px 6px;text-align:right}th{background:#eee}td:first-child{text-align:left}\
         img{width:100%;max-width:1000px}</style></head><body>\n<h1>Experiment report</h1>\n",
    );
    let _ = writeln!(
        s,
        "<p>Tracking metrics over each run's evaluation window. Runs: {}</p>",
        esc(&runs
            .iter()
            .map(|r| r.dir.display().to_string())
            .collect::<Vec<_>>()
            .join(", "))
    );
    s.push_str("<table><tr>");
    for h in HEADER {
        let _ = write!(s, "<th>{}</th>", esc(h));
    }
    s.push_str("</tr>\n");
    for r in rows(runs) {
        s.push_str("<tr>");
        for c in &r.cells {
            let _ = write!(s, "<td>{}</td>", esc(c));
        }
        s.push_str("</tr>\n");
    }
    s.push_str("</table>\n");
    for (stem, title) in charts {
        let _ = writeln!(
            s,
            "<h2>{t}</h2>\n<a href=\"{stem}.svg\"><img src=\"{stem}.svg\" alt=\"{t}\"></a>",
            t = esc(title)
        );
    }
    s.push_str("</body></html>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_or_unreadable_time_window_is_refused() {
        let args = |from: Option<f64>, to: Option<f64>| ReportArgs {
            runs: vec![PathBuf::from("x")],
            out: None,
            from,
            to,
            columns: 1000,
        };
        assert!(check_window(&args(Some(2.0), Some(1.0))).is_err());
        assert!(check_window(&args(Some(1.0), Some(1.0))).is_err());
        assert!(check_window(&args(Some(f64::NAN), None)).is_err());
        assert!(check_window(&args(None, Some(f64::INFINITY))).is_err());
        assert!(check_window(&args(Some(-1.0), None)).is_err());
        check_window(&args(Some(0.5), Some(1.0))).unwrap();
        check_window(&args(None, None)).unwrap();
    }

    #[test]
    fn log_histogram_counts_everything_in_20_bins_per_decade() {
        let v: Vec<u32> = (1..=10_000).collect();
        let (x, y) = log_histogram(&v);
        let total: f64 = y[..y.len() - 1].iter().sum();
        assert_eq!(total, 10_000.0);
        // 1 ns .. 10 µs: four decades plus the closing edge.
        assert_eq!(x.len(), 4 * 20 + 2);
        assert!((x[0] - 0.001).abs() < 1e-12);
    }

    #[test]
    fn thinning_keeps_the_limit() {
        let x: Vec<f64> = (0..100_001).map(f64::from).collect();
        let (a, b) = thin(&x, &x, 1000);
        assert!(a.len() <= 1000 && a.len() == b.len());
        assert_eq!(a[0], 0.0);
    }
}
