//! The machine-readable summary of one run, written as JSON beside the histograms, and
//! the human-readable report printed at exit.
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::cycle::{EndReason, RunOutcome};
use crate::experiment::{Experiment, Mode};
use crate::timing::TimingSummary;

/// Tracking metrics over the evaluation window. A metric that could not be measured (no
/// sample in the window) or is not finite is NaN here and `null` in JSON, and the report
/// says "not measured": never a 0 that reads as perfect tracking.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Tracking {
    /// Window start, s.
    #[serde(with = "hil_recorder::finite_or_null")]
    pub window_start_s: f64,
    /// Samples in the window.
    pub samples: usize,
    /// max |e|.
    #[serde(with = "hil_recorder::finite_or_null")]
    pub max_abs_error: f64,
    /// mean |e|.
    #[serde(with = "hil_recorder::finite_or_null")]
    pub mean_abs_error: f64,
    /// RMS e.
    #[serde(with = "hil_recorder::finite_or_null")]
    pub rms_error: f64,
    /// max |u| in the window.
    #[serde(with = "hil_recorder::finite_or_null")]
    pub peak_abs_u: f64,
    /// max |u| over the whole run.
    #[serde(with = "hil_recorder::finite_or_null")]
    pub peak_abs_u_run: f64,
    /// `[evaluation] settling_band`, output units.
    pub settling_band: Option<f64>,
    /// Time after which |e| stayed within the band to the end, s; `None` without a band or
    /// if the run ended outside it.
    pub settling_time_s: Option<f64>,
    /// The reference is the drive itself (an open loop without an inverse) and the
    /// channels give r and y different units: the error figures are left out (null).
    #[serde(default)]
    pub reference_is_drive: bool,
}

/// Everything a run is summarised by.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunSummary {
    /// Summary format version.
    pub format: u32,
    /// piezo-hil version that wrote it.
    pub version: String,
    /// Experiment name.
    pub experiment: String,
    /// Pacing.
    pub mode: Mode,
    /// Sample rate, Hz.
    #[serde(with = "hil_recorder::finite_or_null")]
    pub rate_hz: f64,
    /// Period, ns.
    pub period_ns: u64,
    /// Cycles planned.
    pub cycles_planned: u64,
    /// Cycles done.
    pub cycles_done: u64,
    /// Why the run ended.
    pub end: EndReason,
    /// Whether that is a fault.
    pub fault: bool,
    /// Who answered the daemon (for the record only).
    pub io_source: String,
    /// The channels it declared: what each input and output is.
    #[serde(default)]
    pub io_channels: Vec<ChannelEntry>,
    /// Parameter changes made while it ran (`hil set`, the console, `[[tuning]]`), each
    /// with the cycle k it took effect at: give them back as `[[tuning]]` (at_cycle = k)
    /// to run the same again.
    #[serde(default)]
    pub changes: Vec<crate::tuning::ChangeRecord>,
    /// Changes sent for cycles the run never reached.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub changes_unapplied: usize,
    /// Samples that did not arrive in time.
    pub missed_samples: u64,
    /// Deadlines passed before their cycle could start.
    pub overruns: u64,
    /// Answers after their cycle had given up on them.
    pub late_replies: u64,
    /// Answers refused by validation.
    pub refused_replies: u64,
    /// OR of all I/O status words seen.
    pub io_status_seen: u32,
    /// Telemetry records that could not be published.
    pub telemetry_dropped: u64,
    /// Cycles from the start of the final outage to the safe output.
    pub cycles_to_safe: Option<u64>,
    /// Wall time of the cycles, s (realtime: the run's length plus its 1 ms lead-in;
    /// lockstep: how long virtual time took).
    #[serde(default)]
    pub elapsed_s: f64,
    /// Cycles per second of wall time (lockstep throughput).
    #[serde(default)]
    pub cycles_per_s: f64,
    /// Tracking metrics.
    pub tracking: Tracking,
    /// Timing percentiles, ns.
    pub timing: TimingSummary,
    /// Real-time setup in force during the run.
    pub realtime: RtState,
    /// Files written beside the summary.
    pub files: Vec<String>,
    /// The per-cycle recording (`telemetry.npy`/`.csv`): counts, losses, recorder CPU;
    /// absent when recording is off.
    #[serde(default)]
    pub recording: Option<hil_recorder::RecordingStats>,
    /// The experiment file as submitted.
    pub experiment_text: String,
}

/// Creates a fresh run directory under `root`: `<root>/<experiment>-<UTC start>`, e.g.
/// `runs/pi-10hz-20261217T091203.123Z`.
pub fn create_run_dir(root: &Path, experiment: &str) -> std::io::Result<PathBuf> {
    let stamp = hil_recorder::StartTime::now().compact();
    std::fs::create_dir_all(root)?;
    // Two runs of one experiment within a millisecond get -2, -3, … rather than one dir.
    for n in 1..1000 {
        let name = if n == 1 {
            format!("{experiment}-{stamp}")
        } else {
            format!("{experiment}-{stamp}-{n}")
        };
        let dir = root.join(name);
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::other(format!(
        "1000 run directories of {experiment} at {stamp} already exist"
    )))
}

/// Where a summary goes when its run directory cannot take it (disk full, read-only):
/// `$XDG_STATE_HOME/piezo-hil/` if that is set, else `/tmp/piezo-hil-<uid>/`. Both are
/// the daemon user's own: a service unit may write /tmp, a home directory it often may
/// not.
pub fn fallback_dir() -> PathBuf {
    match std::env::var_os("XDG_STATE_HOME").map(PathBuf::from) {
        Some(p) if p.is_absolute() => p.join("piezo-hil"),
        // SAFETY: getuid cannot fail.
        _ => PathBuf::from(format!("/tmp/piezo-hil-{}", unsafe { libc::getuid() })),
    }
}

/// Creates `dir` (mode 0700), or accepts it if it exists as a directory of this user's
/// and nobody else's: in /tmp another user could have made it first to read or swap the
/// summaries.
fn make_private_dir(dir: &Path) -> std::io::Result<()> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    match std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
    {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(e),
    }
    let m = std::fs::symlink_metadata(dir)?;
    // SAFETY: getuid cannot fail.
    let me = unsafe { libc::getuid() };
    if !m.is_dir() || m.uid() != me || m.permissions().mode() & 0o022 != 0 {
        return Err(std::io::Error::other(format!(
            "{} is not a private directory of uid {me} (owner uid {}, mode {:o})",
            dir.display(),
            m.uid(),
            m.permissions().mode() & 0o7777
        )));
    }
    Ok(())
}

/// Real-time setup of the cycle thread.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct RtState {
    /// SCHED_FIFO priority, if any.
    pub priority: Option<i32>,
    /// Core the cycle thread was pinned to.
    pub cpu: Option<usize>,
    /// Whether memory was locked.
    pub memory_locked: bool,
    /// The `/dev/cpu_dma_latency` bound held during the run, µs.
    pub cpu_dma_latency_us: Option<i32>,
    /// Set when started with `--no-rt`.
    pub no_rt: bool,
    /// How the cycle waited for its deadlines, and why (realtime runs).
    #[serde(default)]
    pub wake: Option<hil_rt::WakePlan>,
    /// The kernel's RT throttling in force (`sched_rt_runtime_us` / `_period_us`).
    #[serde(default)]
    pub rt_throttle: Option<hil_rt::setup::RtThrottle>,
    /// Set when that throttling was expected to stall this run's cycle thread.
    #[serde(default)]
    pub throttle_warning: Option<String>,
}

impl RunSummary {
    /// Builds the summary of `outcome`.
    pub fn new(
        exp: &Experiment,
        outcome: &RunOutcome,
        rt: RtState,
        telemetry_dropped: u64,
    ) -> Self {
        let m = &outcome.metrics;
        // Without a sample in the window nothing was measured: not a perfect 0.
        let measured = |v: f64| if m.n > 0 { v } else { f64::NAN };
        let io_channels = ChannelEntry::list(outcome.io_channels.as_ref());
        // Only where the channels say r and y differ in unit: a plant driven in µm (Hwang
        // et al.'s) tracks in open loop as well as closed.
        let unit = |role: &str| {
            io_channels
                .iter()
                .find(|c| c.role == role && !c.unit.is_empty())
                .map(|c| c.unit.clone())
        };
        let reference_is_drive = !exp.file.controller.tracks_reference()
            && matches!((unit("position"), unit("drive")), (Some(p), Some(d)) if p != d);
        let error = |v: f64| {
            if reference_is_drive {
                f64::NAN
            } else {
                measured(v)
            }
        };
        Self {
            format: 1,
            version: env!("CARGO_PKG_VERSION").to_owned(),
            experiment: exp.file.name.clone(),
            mode: exp.file.mode,
            rate_hz: exp.file.rate_hz,
            period_ns: exp.period_ns,
            cycles_planned: exp.cycles,
            cycles_done: outcome.cycles_done,
            end: outcome.end.clone(),
            fault: outcome.end.is_fault(),
            io_source: outcome.io_source.clone(),
            io_channels,
            changes: outcome.changes.clone(),
            changes_unapplied: outcome.changes_unapplied,
            missed_samples: outcome.missed_samples,
            overruns: outcome.overruns,
            late_replies: outcome.late_replies,
            refused_replies: outcome.refused_replies,
            io_status_seen: outcome.io_status_seen,
            telemetry_dropped,
            cycles_to_safe: outcome.cycles_to_safe,
            elapsed_s: outcome.elapsed_ns as f64 * 1e-9,
            cycles_per_s: if outcome.elapsed_ns > 0 {
                outcome.cycles_done as f64 / (outcome.elapsed_ns as f64 * 1e-9)
            } else {
                0.0
            },
            tracking: Tracking {
                window_start_s: outcome.eval_start_s,
                samples: m.n,
                max_abs_error: error(m.max_abs_error),
                mean_abs_error: error(m.mean_abs_error),
                rms_error: error(m.rms_error),
                peak_abs_u: measured(m.peak_abs_u),
                peak_abs_u_run: outcome.peak_abs_u_run,
                settling_band: outcome.settling_band,
                settling_time_s: outcome.settling_time_s,
                reference_is_drive,
            },
            timing: outcome.timing.summary(),
            realtime: rt,
            files: Vec::new(),
            recording: None,
            experiment_text: exp.text.clone(),
        }
    }

    /// Writes `summary.json` and the histograms into a fresh directory under `root`
    /// (see [`create_run_dir`]); returns the directory.
    pub fn write(&mut self, outcome: &RunOutcome, root: &Path) -> std::io::Result<PathBuf> {
        let dir = create_run_dir(root, &self.experiment)?;
        self.write_in(outcome, &dir)?;
        Ok(dir)
    }

    /// Writes `summary.json` and the histograms into `dir`, which exists (the recorder
    /// has been writing there since the run started); files already listed are kept.
    pub fn write_in(&mut self, outcome: &RunOutcome, dir: &Path) -> std::io::Result<()> {
        let mut files = outcome.timing.write_files(dir)?;
        files.push("summary.json".into());
        self.files.extend(files);
        let json = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(dir.join("summary.json"), json + "\n")
    }

    /// A recording that failed makes the run a fault, with the recorder's reason; a
    /// fault that came first (the peer lost, say) stays the reason the run ended.
    pub fn apply_recording_failure(&mut self) {
        let Some(why) = self.recording.as_ref().and_then(|r| r.write_error.clone()) else {
            return;
        };
        if matches!(self.end, EndReason::RecordingFailed(_)) || !self.end.is_fault() {
            self.end = EndReason::RecordingFailed(why);
            self.fault = true;
        }
    }

    /// Saves `summary.json` where it can go when the run directory cannot take it (see
    /// [`fallback_dir`]); returns the file.
    pub fn write_fallback(&self) -> std::io::Result<PathBuf> {
        let dir = fallback_dir();
        make_private_dir(&dir)?;
        let stamp = hil_recorder::StartTime::now().compact();
        let path = dir.join(format!("{}-{stamp}.summary.json", self.experiment));
        let json = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(&path, json + "\n")?;
        Ok(path)
    }

    /// The report printed at the end of a run.
    pub fn report(&self) -> String {
        let t = &self.tracking;
        let end = self.end.describe();
        let (eu, uu) = (self.unit_of("position"), self.unit_of("drive"));
        let errors = if t.reference_is_drive {
            "open loop, u = r: no tracking error (r is the drive)".to_owned()
        } else {
            format!(
                "max |e| = {}{eu}, mean |e| = {}{eu}, RMS e = {}{eu}",
                significant(t.max_abs_error),
                significant(t.mean_abs_error),
                significant(t.rms_error)
            )
        };
        format!(
            "experiment {name} ({mode:?}, {rate} Hz, {done}/{planned} cycles) against {src}: {end}\n\
             tracking over t >= {ws:.4} s ({n} samples): {errors}, \
             peak |u| = {pu}{uu} (whole run {pur}{uu}){settle}\n\
             missed samples {missed}, overruns {over}, late replies {late}, refused replies {refused}, \
             telemetry dropped {td}\n{rec}{table}",
            name = self.experiment,
            mode = self.mode,
            rate = self.rate_hz,
            done = self.cycles_done,
            planned = self.cycles_planned,
            src = if self.io_source.is_empty() { "?" } else { &self.io_source },
            ws = t.window_start_s,
            n = t.samples,
            pu = significant(t.peak_abs_u),
            pur = significant(t.peak_abs_u_run),
            settle = match (t.settling_band, t.settling_time_s) {
                (Some(b), Some(s)) => format!(", settled into ±{b} at {s:.6} s"),
                (Some(b), None) => format!(", not settled into ±{b}"),
                _ => String::new(),
            },
            missed = self.missed_samples,
            over = self.overruns,
            late = self.late_replies,
            refused = self.refused_replies,
            td = self.telemetry_dropped,
            rec = self.recording.as_ref().map_or(String::new(), recording_line),
            table = self.timing.table(),
        )
    }
}

/// Six significant digits, so a metre-unit error of 3e-7 does not print as 0.000000.
pub fn significant(v: f64) -> String {
    if !v.is_finite() || v == 0.0 {
        return value(v, 0);
    }
    let digits = 5 - v.abs().log10().floor() as i32;
    if (0..=9).contains(&digits) {
        format!("{v:.*}", digits as usize)
    } else {
        format!("{v:.5e}")
    }
}

/// `v` with `decimals`, or "not measured" for NaN (see [`Tracking`]).
pub fn value(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else if v.is_nan() {
        "not measured".into()
    } else {
        format!("{v}")
    }
}

fn recording_line(r: &hil_recorder::RecordingStats) -> String {
    format!(
        "recorded {} of {} records ({} lost, {:.1} MB, recorder CPU {:.1} % of a core){}\n",
        r.records_written,
        r.records_expected,
        r.records_lost,
        r.bytes as f64 / 1e6,
        100.0 * r.cpu_share,
        r.write_error
            .as_ref()
            .map_or(String::new(), |e| format!("; RECORDING FAILED: {e}"))
    )
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::experiment::DEFAULT_EXPERIMENT;
    use hil_control::metrics::Metrics;

    fn outcome(metrics: Metrics) -> RunOutcome {
        RunOutcome {
            end: EndReason::Completed,
            cycles_done: 10,
            missed_samples: 0,
            overruns: 0,
            late_replies: 0,
            refused_replies: 0,
            io_status_seen: 0,
            io_source: "test".into(),
            io_channels: None,
            changes: Vec::new(),
            changes_unapplied: 0,
            metrics,
            eval_start_s: 0.0,
            peak_abs_u_run: f64::INFINITY,
            settling_band: None,
            settling_time_s: None,
            timing: crate::timing::Timing::new(),
            cycles_to_safe: None,
            elapsed_ns: 1_000_000,
        }
    }

    pub(crate) fn summary(metrics: Metrics) -> RunSummary {
        let exp = Experiment::parse(DEFAULT_EXPERIMENT, "default").unwrap();
        RunSummary::new(&exp, &outcome(metrics), RtState::default(), 0)
    }

    #[test]
    fn a_non_finite_metric_still_round_trips_through_json() {
        let s = summary(Metrics {
            n: 5,
            max_abs_error: f64::INFINITY,
            mean_abs_error: f64::NAN,
            rms_error: f64::INFINITY,
            peak_abs_u: 1.0,
        });
        let json = serde_json::to_string(&s).unwrap();
        let back: RunSummary = serde_json::from_str(&json).unwrap();
        assert!(back.tracking.rms_error.is_nan());
        assert!(back.tracking.peak_abs_u_run.is_nan());
        assert_eq!(back.tracking.peak_abs_u, 1.0);
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert!(v["tracking"]["max_abs_error"].is_null());
    }

    #[test]
    fn an_open_loop_without_an_inverse_reports_no_tracking_error() {
        let text = DEFAULT_EXPERIMENT
            .lines()
            .take_while(|l| !l.starts_with("[controller]"))
            .collect::<Vec<_>>()
            .join("\n")
            + "\n[controller]\nkind = \"open-loop\"\n";
        let exp = Experiment::parse(&text, "open").unwrap();
        let m = Metrics {
            n: 5,
            max_abs_error: 99.9,
            mean_abs_error: 50.0,
            rms_error: 60.0,
            peak_abs_u: 100.0,
        };
        use shm_schema::*;
        let channels = |position_unit| {
            ChannelMap::check(
                "READY",
                &[ChannelInfo::new(ROLE_POSITION, position_unit, "y")],
                &[ChannelInfo::new(ROLE_DRIVE, UNIT_VOLT, "u")],
            )
            .unwrap()
        };
        let mut o = outcome(m);
        // A plant driven in volts and measured in metres: r is the drive.
        o.io_channels = Some(channels(UNIT_METRE));
        let s = RunSummary::new(&exp, &o, RtState::default(), 0);
        assert!(s.tracking.reference_is_drive);
        assert!(s.tracking.max_abs_error.is_nan());
        assert_eq!(s.tracking.peak_abs_u, 100.0);
        let r = s.report();
        assert!(r.contains("no tracking error (r is the drive)"), "{r}");
        assert!(!r.contains("max |e|"), "{r}");
        let v: serde_json::Value = serde_json::to_value(&s).unwrap();
        assert!(v["tracking"]["max_abs_error"].is_null());
        // Without the channels' units nothing says r is not a position: the figures stay.
        let s = RunSummary::new(&exp, &outcome(m), RtState::default(), 0);
        assert!(!s.tracking.reference_is_drive);
        assert_eq!(s.tracking.max_abs_error, 99.9);
        // A closed loop keeps its figures.
        let s = summary(m);
        assert!(!s.tracking.reference_is_drive);
        assert_eq!(s.tracking.max_abs_error, 99.9);
        assert!(s.report().contains("max |e| = 99.9000"), "{}", s.report());
    }

    #[test]
    fn a_run_without_samples_reports_its_error_as_not_measured() {
        let s = summary(Metrics::default());
        assert!(s.tracking.max_abs_error.is_nan());
        let r = s.report();
        assert!(r.contains("max |e| = not measured"), "{r}");
        assert!(!r.contains("max |e| = 0.000000"), "{r}");
    }
}

/// One declared channel, as the summary and the manifest list it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChannelEntry {
    /// `input` or `output`.
    pub direction: String,
    /// Index in the exchange's frames.
    pub index: usize,
    /// The I/O process's name for it.
    pub name: String,
    /// `position`, `velocity`, `monitor` or `drive`.
    pub role: String,
    /// Unit symbol (empty for a pure number).
    pub unit: String,
}

impl RunSummary {
    /// ` µm`-style suffix: the unit of the declared channel with `role`, or nothing.
    pub fn unit_of(&self, role: &str) -> String {
        self.io_channels
            .iter()
            .find(|c| c.role == role && !c.unit.is_empty())
            .map_or(String::new(), |c| format!(" {}", c.unit))
    }
}

impl ChannelEntry {
    fn list(map: Option<&shm_schema::ChannelMap>) -> Vec<Self> {
        let Some(m) = map else { return Vec::new() };
        let entry = |direction: &str, index: usize, c: &shm_schema::ChannelInfo| Self {
            direction: direction.into(),
            index,
            name: c.name().into(),
            role: c.role_name().into(),
            unit: c.unit_symbol().into(),
        };
        let ins = m.inputs[..m.n_inputs]
            .iter()
            .enumerate()
            .map(|(i, c)| entry("input", i, c));
        let outs = m.outputs[..m.n_outputs]
            .iter()
            .enumerate()
            .map(|(i, c)| entry("output", i, c));
        ins.chain(outs).collect()
    }
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}
