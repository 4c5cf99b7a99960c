//! `hil reproduce`: runs the papers' experiments and writes the comparison.
//!
//! Each closed-loop case is an ordinary experiment file and simulator configuration
//! (from [`crate::cases`]) run by the daemon's own cycle
//! ([`hil_daemon::cycle::run`], lockstep) against the simulator's own I/O handler through
//! the in-process [`Loopback`] port: the code path of `hil run` minus the iceoryx2
//! transport. Computed sections (bounds) call the library directly.
//!
//! Writes `<out>/reproduce.md` (Markdown table), `<out>/reproduce.csv` (the same rows),
//! and, for the cases marked for plotting, `<out>/traces/<case>.csv` with the decimated
//! tracking trace.
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use hil_daemon::cycle::{run, EndReason, Monotonic, RunControl, RunOutcome};
use hil_daemon::experiment::Experiment;
use hil_exchange::Loopback;
use hil_plant_sim::{SimConfig, Simulator};

use crate::cases::{sections, Case, Metric, Row, SectionKind, Stated};
use crate::trace::Trace;
use crate::ReproduceError;
use hil_recorder::StartTime;

type Result<T> = std::result::Result<T, ReproduceError>;

/// What a reproduction wrote.
#[derive(Debug)]
pub struct Report {
    /// Every compared number.
    pub rows: Vec<Row>,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Runs one case through the daemon's cycle against an in-process simulator.
pub fn run_case(case: &Case) -> Result<(RunOutcome, Trace)> {
    let experiment = |source| ReproduceError::Experiment {
        case: case.name.clone(),
        source,
    };
    let exp = Experiment::parse(&case.experiment, &case.name).map_err(experiment)?;
    let sim = SimConfig::parse(&case.simulator, &case.name).map_err(|source| {
        ReproduceError::Simulator {
            case: case.name.clone(),
            source,
        }
    })?;
    let mut port = Loopback::new(Simulator::new(sim), hil_rt::monotonic_ns);
    let mut prep = exp.prepare().map_err(experiment)?;
    let mut trace = Trace::new(if case.plot { exp.cycles } else { 0 });
    let ctl = RunControl::default();
    let shutdown = AtomicBool::new(false);
    let out = run(
        &mut port, &mut prep, &mut trace, &ctl, &shutdown, &Monotonic,
    );
    if out.end != EndReason::Completed {
        return Err(ReproduceError::RunEnded {
            case: case.name.clone(),
            end: out.end.clone(),
        });
    }
    Ok((out, trace))
}

fn value(metric: Metric, out: &RunOutcome) -> f64 {
    match metric {
        Metric::MaxAbsError => out.metrics.max_abs_error,
        Metric::MaxAbsErrorPercent(a) => 100.0 * out.metrics.max_abs_error / a,
        Metric::PeakAbsURun => out.peak_abs_u_run,
        Metric::SettlingTime => out.settling_time_s.unwrap_or(f64::NAN),
    }
}

/// Runs the sections (all, or the one named `only`), `quick` for the reduced sets, and
/// writes the files into `out`.
pub fn reproduce(out: &Path, only: Option<&str>, quick: bool) -> Result<Report> {
    let names: Vec<&str> = match only {
        Some(name) => vec![name],
        None => sections().iter().map(|s| s.name).collect(),
    };
    create_dir(out)?;
    let mut files = Vec::new();
    let rows = run_sections(&names, quick, |case, trace| {
        files.extend(write_trace(out, case, trace)?);
        Ok(())
    })?;
    let md = out.join("reproduce.md");
    let mut command = format!("hil reproduce --out {}", out.display());
    if let Some(name) = only {
        let _ = write!(command, " --only {name}");
    }
    if quick {
        command.push_str(" --quick");
    }
    write(
        &md,
        header(&command, &StartTime::now().iso8601()) + &markdown(&rows),
    )?;
    let csv = out.join("reproduce.csv");
    write(&csv, csv_text(&rows))?;
    files.insert(0, csv);
    files.insert(0, md);
    Ok(Report { rows, files })
}

/// Every row of the sections named in `names`, in report order; `plotted` sees the trace
/// of each case marked for plotting. Progress goes to stderr.
pub fn run_sections(
    names: &[&str],
    quick: bool,
    mut plotted: impl FnMut(&Case, &Trace) -> Result<()>,
) -> Result<Vec<Row>> {
    let all = sections();
    if let Some(name) = names.iter().find(|n| !all.iter().any(|s| s.name == **n)) {
        let have: Vec<_> = all.iter().map(|s| s.name).collect();
        return Err(ReproduceError::NoSuchSection {
            name: (*name).to_owned(),
            have: have.join(", "),
        });
    }
    let mut rows = Vec::new();
    for section in all.iter().filter(|s| names.contains(&s.name)) {
        eprintln!("== {}", section.title);
        match section.kind {
            SectionKind::Computed(f) => rows.extend(f()),
            SectionKind::Experiments(f) => {
                for case in f(quick) {
                    let started = std::time::Instant::now();
                    let (outcome, trace) = run_case(&case)?;
                    for q in &case.quantities {
                        rows.push(Row {
                            experiment: case.name.clone(),
                            quantity: q.label.into(),
                            paper: q.paper,
                            ours: value(q.metric, &outcome),
                            note: q.note.clone(),
                            stated: q.stated,
                        });
                    }
                    eprintln!(
                        "   {:<44} max|e| {:.4e}  ({:.1} s)",
                        case.name,
                        outcome.metrics.max_abs_error,
                        started.elapsed().as_secs_f64()
                    );
                    if case.plot {
                        plotted(&case, &trace)?;
                    }
                }
            }
        }
    }
    Ok(rows)
}

fn write_trace(out: &Path, case: &Case, trace: &Trace) -> Result<Vec<PathBuf>> {
    let dir = out.join("traces");
    create_dir(&dir)?;
    let path = dir.join(format!("{}.csv", case.stem));
    let mut text = format!(
        "t_s,r_{u},y_{u},e_{u},u\n",
        u = if case.unit == "µm" { "um" } else { case.unit }
    );
    for i in 0..trace.t.len() {
        let _ = writeln!(
            text,
            "{},{},{},{},{}",
            trace.t[i], trace.r[i], trace.y[i], trace.e[i], trace.u[i]
        );
    }
    write(&path, text)?;
    let mut files = vec![path];
    files.extend(crate::plots::plot(&dir, case, trace)?);
    Ok(files)
}

fn create_dir(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).map_err(|source| ReproduceError::Io {
        path: path.to_owned(),
        source,
    })
}

fn write(path: &Path, text: impl AsRef<[u8]>) -> Result<()> {
    std::fs::write(path, text).map_err(|source| ReproduceError::Io {
        path: path.to_owned(),
        source,
    })
}

fn num(x: f64) -> String {
    if x.is_nan() {
        "—".into()
    } else if x != 0.0 && (x.abs() < 1e-3 || x.abs() >= 1e5) {
        format!("{x:.3e}")
    } else {
        format!("{x:.4}")
    }
}

fn cell(s: &str) -> String {
    s.replace('|', "\\|")
}

/// The title and the line that says what made the table, when, with which version.
pub fn header(command: &str, utc: &str) -> String {
    format!(
        "# Reproducing the papers\n\npiezo-hil {}, {utc}: `{command}`\n\n\
         A ratio is ours ÷ the paper's. Where the paper states an upper bound (`< 90`), the \
         last column says whether ours is below it.\n\n",
        env!("CARGO_PKG_VERSION")
    )
}

/// The paper's number as it states it.
fn paper_cell(r: &Row) -> String {
    match r.stated {
        Stated::Value => num(r.paper),
        Stated::Below => format!("< {}", num(r.paper)),
    }
}

/// Ours against the paper: a ratio for a value, met or not for a bound.
fn verdict_cell(r: &Row) -> String {
    match r.stated {
        Stated::Value => num(r.ratio()),
        Stated::Below if r.ours.is_nan() => "— (not reached)".into(),
        Stated::Below if r.ours < r.paper => "✓ below".into(),
        Stated::Below => "✗ not below".into(),
    }
}

/// The Markdown table.
pub fn markdown(rows: &[Row]) -> String {
    let mut s = String::from(
        "| experiment | quantity | paper | ours | ratio or bound met | note |\n|---|---|---:|---:|---:|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} |",
            cell(&r.experiment),
            cell(&r.quantity),
            paper_cell(r),
            num(r.ours),
            verdict_cell(r),
            cell(&r.note)
        );
    }
    s
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

/// The same rows as CSV.
pub fn csv_text(rows: &[Row]) -> String {
    let mut s = String::from("experiment,quantity,stated,paper,ours,ratio,note\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{}",
            csv_field(&r.experiment),
            csv_field(&r.quantity),
            match r.stated {
                Stated::Value => "value",
                Stated::Below => "upper-bound",
            },
            r.paper,
            r.ours,
            r.ratio(),
            csv_field(&r.note)
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(stated: Stated, paper: f64, ours: f64) -> Row {
        Row {
            experiment: "Chen 34 Hz sine".into(),
            quantity: "peak |u| (V)".into(),
            paper,
            ours,
            note: String::new(),
            stated,
        }
    }

    #[test]
    fn an_upper_bound_reads_as_met_or_not_never_as_a_ratio() {
        let md = markdown(&[
            row(Stated::Below, 90.0, 5.12),
            row(Stated::Below, 90.0, 90.7),
            row(Stated::Below, 0.003, f64::NAN),
            row(Stated::Value, 0.8, 0.84),
        ]);
        let lines: Vec<&str> = md.lines().skip(2).collect();
        assert!(
            lines[0].contains("| < 90.0000 | 5.1200 | ✓ below |"),
            "{}",
            lines[0]
        );
        assert!(
            lines[1].contains("| 90.7000 | ✗ not below |"),
            "{}",
            lines[1]
        );
        assert!(lines[2].contains("— (not reached)"), "{}", lines[2]);
        assert!(
            lines[3].contains("| 0.8000 | 0.8400 | 1.0500 |"),
            "{}",
            lines[3]
        );
        assert!(!md.contains("0.0569"), "no ratio for a bound: {md}");
        let csv = csv_text(&[row(Stated::Below, 90.0, 5.12)]);
        assert!(
            csv.lines().nth(1).unwrap().contains(",upper-bound,90,"),
            "{csv}"
        );
    }

    #[test]
    fn the_header_names_version_date_and_command() {
        let h = header("hil reproduce --out r --quick", "2026-12-19T20:00:00.000Z");
        assert!(h.starts_with("# Reproducing the papers\n"), "{h}");
        assert!(h.contains(env!("CARGO_PKG_VERSION")), "{h}");
        assert!(h.contains("2026-12-19T20:00:00.000Z"), "{h}");
        assert!(h.contains("`hil reproduce --out r --quick`"), "{h}");
    }
}
