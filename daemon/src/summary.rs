//! The machine-readable summary of one run, written as JSON beside the histograms, and
//! the human-readable report printed at exit.
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::cycle::{EndReason, RunOutcome};
use crate::experiment::{Experiment, Mode};
use crate::timing::TimingSummary;

/// Tracking metrics over the evaluation window.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Tracking {
    /// Window start, s.
    pub window_start_s: f64,
    /// Samples in the window.
    pub samples: usize,
    /// max |e|.
    pub max_abs_error: f64,
    /// mean |e|.
    pub mean_abs_error: f64,
    /// RMS e.
    pub rms_error: f64,
    /// max |u| in the window.
    pub peak_abs_u: f64,
    /// max |u| over the whole run.
    pub peak_abs_u_run: f64,
    /// `[evaluation] settling_band`, output units.
    pub settling_band: Option<f64>,
    /// Time after which |e| stayed within the band to the end, s; `None` without a band or
    /// if the run ended outside it.
    pub settling_time_s: Option<f64>,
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

/// Creates a fresh run directory under `root`: `<root>/<experiment>-<unix ms>`.
pub fn create_run_dir(root: &Path, experiment: &str) -> std::io::Result<PathBuf> {
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis())
        .unwrap_or(0);
    let dir = root.join(format!("{experiment}-{stamp}"));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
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
                max_abs_error: m.max_abs_error,
                mean_abs_error: m.mean_abs_error,
                rms_error: m.rms_error,
                peak_abs_u: m.peak_abs_u,
                peak_abs_u_run: outcome.peak_abs_u_run,
                settling_band: outcome.settling_band,
                settling_time_s: outcome.settling_time_s,
            },
            timing: outcome.timing.summary(),
            realtime: rt,
            files: Vec::new(),
            recording: None,
            experiment_text: exp.text.clone(),
        }
    }

    /// Writes `summary.json` and the histograms into a fresh directory under `root`
    /// (`<root>/<experiment>-<unix seconds>`); returns the directory.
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

    /// The report printed at the end of a run.
    pub fn report(&self) -> String {
        let t = &self.tracking;
        let end = match &self.end {
            EndReason::Completed => "completed".to_owned(),
            EndReason::Stopped => "stopped on request".to_owned(),
            EndReason::Signal => "stopped by a signal".to_owned(),
            other => format!(
                "FAULT: {}",
                serde_json::to_string(other).unwrap_or_default()
            ),
        };
        format!(
            "experiment {name} ({mode:?}, {rate} Hz, {done}/{planned} cycles) against {src}: {end}\n\
             tracking over t >= {ws:.4} s ({n} samples): max |e| = {max:.6}, mean |e| = {mean:.6}, \
             RMS e = {rms:.6}, peak |u| = {pu:.4} (whole run {pur:.4}){settle}\n\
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
            max = t.max_abs_error,
            mean = t.mean_abs_error,
            rms = t.rms_error,
            pu = t.peak_abs_u,
            pur = t.peak_abs_u_run,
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
