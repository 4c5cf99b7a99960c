//! The experiment file: what to run (controller, reference), how fast, for how long, in
//! which mode and within which limits. Parsed from TOML, validated into [`Experiment`],
//! then [`Experiment::prepare`]d into the preallocated state the cycle runs on.
use hil_control::reference::Reference;
use hil_control::spec::{ControllerSpec, ReferenceSpec};
use hil_control::Controller;
use serde::{Deserialize, Serialize};

use crate::error::{invalid, parse, ConfigError};

/// The experiment `hil demo` and the README's first command run: the dissertation's
/// PI + feedforward + inverse loop (Table 3.1 gains) tracking a 10 Hz, 25 µm sine.
pub const DEFAULT_EXPERIMENT: &str = include_str!("../default-experiment.toml");

/// How cycles are paced.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Each cycle starts at its absolute deadline on CLOCK_MONOTONIC.
    Realtime,
    /// Virtual time: the next cycle starts as soon as the previous one is done, so a
    /// simulation can run at sample rates this machine cannot keep in real time.
    Lockstep,
}

/// What the cycle does when a sample does not arrive in time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MissedSample {
    /// Keep the last output; the controller is not stepped (its state is frozen).
    Hold,
    /// Put the output at the safe value for this cycle.
    Safe,
}

/// The experiment file as written.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentFile {
    /// Name, used for the output directory.
    pub name: String,
    /// Pacing.
    pub mode: Mode,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Length of the run, s.
    pub duration_s: f64,
    /// Seed handed to the I/O process (simulated noise); 0 keeps the simulator's own.
    #[serde(default)]
    pub seed: u64,
    /// Fallback on a missed sample.
    #[serde(default = "default_missed")]
    pub on_missed_sample: MissedSample,
    /// Consecutive missed samples after which the peer counts as lost and the run ends in
    /// the safe state.
    #[serde(default = "default_peer_lost_after")]
    pub peer_lost_after: u32,
    /// Reply timeout in realtime mode, as a fraction of the period.
    #[serde(default = "default_reply_fraction")]
    pub reply_timeout_fraction: f64,
    /// Lockstep: how long the I/O process may leave a sample request unanswered before it
    /// counts as lost and the run ends in the safe state, ms of wall time. Lockstep never
    /// falls back on a late reply, so its trace does not depend on the machine's load.
    #[serde(default = "default_lockstep_timeout")]
    pub lockstep_timeout_ms: f64,
    /// Where tracking metrics are evaluated.
    #[serde(default)]
    pub evaluation: EvaluationFile,
    /// Output limits.
    pub limits: LimitsFile,
    /// The reference trajectory.
    pub reference: ReferenceSpec,
    /// The controller.
    pub controller: ControllerSpec,
}

/// `[evaluation]`: the window of the tracking metrics (`skip_s` or `last_periods`, or
/// neither: the whole run) and an optional settling band.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationFile {
    /// Skip this many seconds of transient.
    pub skip_s: Option<f64>,
    /// Evaluate over the last N periods of the reference's fundamental.
    pub last_periods: Option<f64>,
    /// Report the time after which |e| stays within this band (output units, from the
    /// start of the run, not only the window).
    pub settling_band: Option<f64>,
}

/// `[limits]`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsFile {
    /// Output when idle, at start, at the end and on faults (actuator units, V).
    #[serde(default)]
    pub safe_output: f64,
    /// Lowest output the daemon ever sends.
    pub output_min: f64,
    /// Highest output the daemon ever sends.
    pub output_max: f64,
    /// End the run in the safe state if |e| exceeds this (after the evaluation window
    /// starts); absent: never.
    pub abort_error: Option<f64>,
}

fn default_missed() -> MissedSample {
    MissedSample::Hold
}
fn default_peer_lost_after() -> u32 {
    5
}
fn default_reply_fraction() -> f64 {
    0.5
}
fn default_lockstep_timeout() -> f64 {
    5000.0
}

/// A validated experiment.
#[derive(Clone, Debug)]
pub struct Experiment {
    /// The file's content.
    pub file: ExperimentFile,
    /// Its text, kept for the record.
    pub text: String,
    /// Period, ns (the rate rounded to whole nanoseconds).
    pub period_ns: u64,
    /// Cycles in the run.
    pub cycles: u64,
    /// First cycle of the evaluation window.
    pub eval_start: u64,
}

/// What the cycle runs on: everything allocated before the first cycle.
pub struct Prepared {
    /// The validated experiment.
    pub experiment: Experiment,
    /// The controller, built for the experiment's period.
    pub controller: Box<dyn Controller>,
    /// The reference.
    pub reference: Reference,
    /// Realtime: busy-wait this long before each deadline (0: sleep only). The daemon
    /// sets it from its wake-up plan; lockstep ignores it.
    pub wake_spin_ns: u64,
}

impl Experiment {
    /// Parses and validates `text`; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let file: ExperimentFile = parse(text, origin)?;
        let bad = |key: &str, reason: String| invalid(origin, key, reason);
        if file.name.is_empty()
            || !file
                .name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b))
        {
            return Err(bad(
                "name",
                format!("{:?}: use letters, digits, '-', '_' and '.'", file.name),
            ));
        }
        if !(file.rate_hz.is_finite() && file.rate_hz > 0.0 && file.rate_hz <= 10e6) {
            return Err(bad(
                "rate_hz",
                format!("must be in (0, 1e7], got {}", file.rate_hz),
            ));
        }
        if !(file.duration_s.is_finite() && file.duration_s > 0.0) {
            return Err(bad(
                "duration_s",
                format!("must be positive, got {}", file.duration_s),
            ));
        }
        if file.peer_lost_after == 0 {
            return Err(bad("peer_lost_after", "must be at least 1".into()));
        }
        if !(file.reply_timeout_fraction > 0.0 && file.reply_timeout_fraction < 1.0) {
            return Err(bad(
                "reply_timeout_fraction",
                format!("must be in (0, 1), got {}", file.reply_timeout_fraction),
            ));
        }
        if !(file.lockstep_timeout_ms.is_finite() && file.lockstep_timeout_ms > 0.0) {
            return Err(bad(
                "lockstep_timeout_ms",
                format!("must be positive, got {}", file.lockstep_timeout_ms),
            ));
        }
        let l = &file.limits;
        if !(l.output_min.is_finite() && l.output_max.is_finite() && l.output_min < l.output_max) {
            return Err(bad(
                "limits.output_min",
                format!(
                    "must be finite and below limits.output_max ({} vs {})",
                    l.output_min, l.output_max
                ),
            ));
        }
        if !(l.output_min..=l.output_max).contains(&l.safe_output) {
            return Err(bad(
                "limits.safe_output",
                format!(
                    "{} is outside [limits.output_min, limits.output_max] = [{}, {}]",
                    l.safe_output, l.output_min, l.output_max
                ),
            ));
        }
        if let Some(a) = l.abort_error {
            if !(a.is_finite() && a > 0.0) {
                return Err(bad(
                    "limits.abort_error",
                    format!("must be positive, got {a}"),
                ));
            }
        }
        let period_ns = (1e9 / file.rate_hz).round() as u64;
        if period_ns == 0 {
            return Err(bad("rate_hz", "period below 1 ns".into()));
        }
        let ts = period_ns as f64 * 1e-9;
        let cycles = (file.duration_s / ts).round() as u64;
        if cycles == 0 {
            return Err(bad("duration_s", "shorter than one period".into()));
        }
        // Build once now so a bad controller or reference is refused at load time.
        let reference = file
            .reference
            .build()
            .map_err(|e| bad(&e.field, e.reason.clone()))?;
        file.controller
            .build(ts)
            .map_err(|e| bad(&e.field, e.reason.clone()))?;
        if let Some(b) = file.evaluation.settling_band {
            if !(b.is_finite() && b > 0.0) {
                return Err(bad(
                    "evaluation.settling_band",
                    format!("must be positive, got {b}"),
                ));
            }
        }
        let eval_start = match (file.evaluation.skip_s, file.evaluation.last_periods) {
            (Some(_), Some(_)) => {
                return Err(bad(
                    "evaluation",
                    "give skip_s or last_periods, not both".into(),
                ))
            }
            (Some(s), None) => {
                if !(s.is_finite() && s >= 0.0 && s < file.duration_s) {
                    return Err(bad(
                        "evaluation.skip_s",
                        format!("must be in [0, duration_s), got {s}"),
                    ));
                }
                (s / ts).round() as u64
            }
            (None, Some(p)) => {
                let f = reference.frequency();
                if f <= 0.0 {
                    return Err(bad(
                        "evaluation.last_periods",
                        "the reference has no period; use skip_s".into(),
                    ));
                }
                if !(p.is_finite() && p > 0.0 && p / f <= file.duration_s) {
                    return Err(bad(
                        "evaluation.last_periods",
                        format!("{p} periods of {f} Hz do not fit in duration_s"),
                    ));
                }
                hil_control::metrics::last_periods_start(ts, cycles as usize, f, p) as u64
            }
            (None, None) => 0,
        };
        Ok(Self {
            file,
            text: text.to_owned(),
            period_ns,
            cycles,
            eval_start,
        })
    }

    /// Sample period, s.
    pub fn ts(&self) -> f64 {
        self.period_ns as f64 * 1e-9
    }

    /// Builds the controller and reference for a run.
    pub fn prepare(&self) -> Result<Prepared, ConfigError> {
        let bad = |e: hil_control::ParamError| invalid("experiment", &e.field, e.reason);
        Ok(Prepared {
            experiment: self.clone(),
            controller: self.file.controller.build(self.ts()).map_err(bad)?,
            reference: self.file.reference.build().map_err(bad)?,
            wake_spin_ns: 0,
        })
    }
}
