//! The experiment file: what to run (controller, reference), how fast, for how long, in
//! which mode and within which limits. Parsed from TOML, validated into [`Experiment`],
//! then [`Experiment::prepare`]d into the preallocated state the cycle runs on.
use hil_control::reference::Reference;

use crate::tuning::{mailbox, Inbox, Knobs, Mailbox, ScheduledChange, MAX_CHANGES};
use hil_control::spec::{ControllerSpec, ReferenceSpec};
use hil_control::Controller;
use serde::{Deserialize, Serialize};
use shm_schema::{MAX_CHANNELS, MAX_SIGNALS};

use crate::error::{invalid, parse, ConfigError};

/// The experiment `hil demo` and the README's first command run: the dissertation's
/// PI + feedforward + inverse loop (Table 3.1 gains) tracking a 10 Hz, 25 µm sine.
pub const DEFAULT_EXPERIMENT: &str = include_str!("../default-experiment.toml");

/// Longest experiment name, bytes: it names the run directory, with a time stamp after it.
pub const MAX_NAME_BYTES: usize = 100;
/// Longest run, s (30 days). Keeps every count derived from it (cycles, bytes) far from
/// overflow: 30 days at the highest rate is 2.6e13 cycles.
pub const MAX_DURATION_S: f64 = 30.0 * 86_400.0;
/// Largest magnitude of a reference amplitude or offset and of a limit, output or
/// actuator units. Beyond this the error's square overflows in the metrics.
pub const MAX_SIGNAL: f64 = 1e6;
/// Largest magnitude of any other number in an experiment file (gains, coefficients).
pub const MAX_NUMBER: f64 = 1e15;
/// Largest experiment file, bytes: what the control service carries, so a file that
/// `hil check` accepts is one `hil run` can submit.
pub const MAX_EXPERIMENT_BYTES: usize = shm_schema::MAX_EXPERIMENT_BYTES;

/// Reads an experiment file for `check`, `run`, `demo` and `--once` alike: a regular file
/// of at most [`MAX_EXPERIMENT_BYTES`], never read beyond that (a device or a pipe is
/// refused before it is opened).
pub fn read_experiment_file(path: &std::path::Path) -> Result<String, ConfigError> {
    use std::io::Read;
    let origin = path.display().to_string();
    let fail = |detail: String| ConfigError::Read {
        origin: origin.clone(),
        detail,
    };
    let meta = std::fs::metadata(path).map_err(|e| fail(e.to_string()))?;
    if !meta.is_file() {
        return Err(fail(format!(
            "not a regular file ({:?}); an experiment is a TOML file",
            meta.file_type()
        )));
    }
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .map_err(|e| fail(e.to_string()))?
        .take(MAX_EXPERIMENT_BYTES as u64 + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| fail(e.to_string()))?;
    if bytes.len() > MAX_EXPERIMENT_BYTES {
        return Err(fail(too_long(meta.len().max(bytes.len() as u64))));
    }
    String::from_utf8(bytes).map_err(|_| fail("not UTF-8 text".into()))
}

fn too_long(len: u64) -> String {
    format!("{len} bytes; an experiment file may have at most {MAX_EXPERIMENT_BYTES}")
}

/// Why an experiment name cannot name a run directory, if it cannot.
fn bad_name(name: &str) -> Option<String> {
    if name.is_empty() {
        return Some("must not be empty".into());
    }
    if name.len() > MAX_NAME_BYTES {
        return Some(format!(
            "{} bytes long; at most {MAX_NAME_BYTES}",
            name.len()
        ));
    }
    if !name
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b))
    {
        return Some(format!("{name:?}: use letters, digits, '-', '_' and '.'"));
    }
    // "." and ".." would be the output directory or its parent; any leading dot hides it.
    if name.starts_with('.') {
        return Some(format!("{name:?}: must not start with '.'"));
    }
    None
}

/// The bound on a number at `key` (dotted), by what it is.
fn bound_of(key: &str) -> f64 {
    let last = key.rsplit('.').next().unwrap_or(key);
    let signal = key.starts_with("limits.")
        || key == "evaluation.settling_band"
        || (key.starts_with("reference.") && matches!(last, "amplitude" | "offset"));
    if signal {
        MAX_SIGNAL
    } else {
        MAX_NUMBER
    }
}

/// Every floating-point number in the file is finite and within its bound; the error
/// names the key. Run before any arithmetic, so no sum or square downstream can overflow
/// into a metric that does not serialise.
fn check_magnitudes(v: &toml::Value, key: &str, origin: &str) -> Result<(), ConfigError> {
    match v {
        toml::Value::Float(x) => {
            let bound = bound_of(key);
            if !(x.is_finite() && x.abs() <= bound) {
                return Err(invalid(
                    origin,
                    key,
                    format!("{x} is out of range: |value| must be at most {bound:e}"),
                ));
            }
        }
        toml::Value::Integer(i) => {
            let bound = bound_of(key);
            if key != "seed" && (*i as f64).abs() > bound {
                return Err(invalid(
                    origin,
                    key,
                    format!("{i} is out of range: |value| must be at most {bound:e}"),
                ));
            }
        }
        toml::Value::Table(t) => {
            for (k, v) in t {
                let sub = if key.is_empty() {
                    k.clone()
                } else {
                    format!("{key}.{k}")
                };
                check_magnitudes(v, &sub, origin)?;
            }
        }
        toml::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                check_magnitudes(v, &format!("{key}[{i}]"), origin)?;
            }
        }
        _ => {}
    }
    Ok(())
}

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
    /// Changes at given cycles (`[[tuning]]`: `at_cycle`, `name`, `value`), as a run's
    /// manifest lists the changes made while it ran.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tuning: Vec<ScheduledChange>,
    /// What is recorded beyond the fixed columns.
    #[serde(default, skip_serializing_if = "RecordingFile::is_empty")]
    pub recording: RecordingFile,
}

/// `[recording]` of an experiment: `signals`, up to [`MAX_SIGNALS`] extra values recorded
/// every cycle into `signals.npy`: `"velocity"` (the channel the I/O process declares as
/// the velocity; NaN on cycles without a sample) and the controller's own signals
/// (`Controller::signals`, e.g. pi-ff's `integral` and `command`), and any input channel as
/// it arrived, `input0` to `input3` (a monitor channel of the DAQ).
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingFile {
    /// Their names, in the order of the columns.
    #[serde(default)]
    pub signals: Vec<String>,
}

impl RecordingFile {
    fn is_empty(&self) -> bool {
        self.signals.is_empty()
    }
}

/// Where a recorded signal comes from, resolved once before the run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SignalSource {
    /// The declared velocity input.
    Velocity,
    /// Input channel `index` of the I/O process as it arrived (`input0`, `input1`, …:
    /// a monitor channel, say), NaN on cycles without a sample.
    Input(usize),
    /// `Controller::signal(index)`.
    Controller(usize),
}

/// The sources of `signals` for `controller`, or what is wrong with the list.
pub fn signal_sources(
    signals: &[String],
    controller: &dyn Controller,
) -> Result<Vec<SignalSource>, (String, String)> {
    if signals.len() > MAX_SIGNALS {
        return Err((
            "recording.signals".into(),
            format!(
                "{} signals; a run records at most {MAX_SIGNALS}",
                signals.len()
            ),
        ));
    }
    let own = controller.signals();
    let mut out = Vec::with_capacity(signals.len());
    for (i, name) in signals.iter().enumerate() {
        if signals[..i].contains(name) {
            return Err((
                format!("recording.signals[{i}]"),
                format!("{name:?} is listed twice"),
            ));
        }
        let input = name
            .strip_prefix("input")
            .and_then(|n| n.parse::<usize>().ok())
            .filter(|&n| n < MAX_CHANNELS);
        let src = if name == "velocity" {
            SignalSource::Velocity
        } else if let Some(n) = input {
            SignalSource::Input(n)
        } else if let Some(j) = own.iter().position(|s| s == name) {
            SignalSource::Controller(j)
        } else {
            let mut names: Vec<String> = own.iter().map(|s| (*s).to_owned()).collect();
            names.push("velocity".into());
            names.push(format!("input0 to input{}", MAX_CHANNELS - 1));
            return Err((
                format!("recording.signals[{i}]"),
                format!(
                    "{name:?} is not a signal of {}: give one of {}",
                    controller.name(),
                    names.join(", ")
                ),
            ));
        };
        out.push(src);
    }
    Ok(out)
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
    // The reply may come late in the period and still leave time to compute and actuate
    // before the next deadline; a tighter budget only turns a peer's late wake-up into a
    // missed sample.
    0.8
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
    /// Where each of `[recording] signals` comes from, in order.
    pub signals: Vec<SignalSource>,
    /// The reference.
    pub reference: Reference,
    /// Realtime: busy-wait this long before each deadline (0: sleep only). The daemon
    /// sets it from its wake-up plan; lockstep ignores it.
    pub wake_spin_ns: u64,
    /// What a client may change while it runs, with the values at the start.
    pub knobs: Knobs,
    /// The control thread's end of the changes' mailbox, for whoever serves clients
    /// (taken before the run is handed to the cycle).
    pub mailbox: Option<Mailbox>,
    /// The cycle's end.
    pub inbox: Inbox,
}

impl Experiment {
    /// Parses and validates `text`; `origin` names it in errors, with the line of the
    /// refused key where the text has it.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Self::parse_unlocated(text, origin).map_err(|e| e.locate(text))
    }

    fn parse_unlocated(text: &str, origin: &str) -> Result<Self, ConfigError> {
        if text.len() > MAX_EXPERIMENT_BYTES {
            return Err(ConfigError::Read {
                origin: origin.to_owned(),
                detail: too_long(text.len() as u64),
            });
        }
        let file: ExperimentFile = parse(text, origin)?;
        let bad = |key: &str, reason: String| invalid(origin, key, reason);
        if let Some(why) = bad_name(&file.name) {
            return Err(bad("name", why));
        }
        let tree: toml::Value = parse(text, origin)?;
        check_magnitudes(&tree, "", origin)?;
        if !(file.rate_hz.is_finite() && file.rate_hz > 0.0 && file.rate_hz <= 10e6) {
            return Err(bad(
                "rate_hz",
                format!("must be in (0, 1e7], got {}", file.rate_hz),
            ));
        }
        if !(file.duration_s.is_finite()
            && file.duration_s > 0.0
            && file.duration_s <= MAX_DURATION_S)
        {
            return Err(bad(
                "duration_s",
                format!(
                    "must be in (0, {MAX_DURATION_S}] s (30 days), got {}",
                    file.duration_s
                ),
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
        // For this run's rate and length: a chirp beyond Nyquist, or a recorded signal
        // shorter than the run, is refused whoever submits the file.
        let reference = file
            .reference
            .build_for(file.rate_hz, file.duration_s)
            .map_err(|e| bad(&e.field, e.reason.clone()))?;
        let controller = file
            .controller
            .build(ts)
            .map_err(|e| bad(&e.field, e.reason.clone()))?;
        if file.tuning.len() > MAX_CHANGES {
            return Err(bad(
                "tuning",
                format!(
                    "{} changes; a run takes at most {MAX_CHANGES}",
                    file.tuning.len()
                ),
            ));
        }
        signal_sources(&file.recording.signals, &*controller).map_err(|(k, why)| bad(&k, why))?;
        let knobs = Knobs::of_rate(file.rate_hz, &*controller, &reference);
        let mut last = 0;
        for (i, c) in file.tuning.iter().enumerate() {
            let at = |what: String| bad(&format!("tuning[{i}]"), what);
            knobs.check(&c.name, c.value).map_err(at)?;
            if c.at_cycle >= cycles || c.at_cycle < last {
                return Err(at(format!(
                    "at_cycle = {} must be in [{last}, {cycles}): after the change before it \
                     and within the run's {cycles} cycles",
                    c.at_cycle
                )));
            }
            last = c.at_cycle;
        }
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
    /// The changes of `[[tuning]]` are in the mailbox already, for their cycles.
    pub fn prepare(&self) -> Result<Prepared, ConfigError> {
        let bad = |e: hil_control::ParamError| invalid("experiment", &e.field, e.reason);
        let controller = self.file.controller.build(self.ts()).map_err(bad)?;
        let reference = self
            .file
            .reference
            .build_for(self.file.rate_hz, self.file.duration_s)
            .map_err(bad)?;
        let knobs = Knobs::of(self, &*controller, &reference);
        let (mut mailbox, inbox) = mailbox();
        for (i, c) in self.file.tuning.iter().enumerate() {
            let refused = |e: String| invalid("experiment", &format!("tuning[{i}]"), e);
            let change = knobs
                .change(&c.name, c.value, "experiment file", c.at_cycle)
                .map_err(refused)?;
            mailbox.send(change).map_err(refused)?;
        }
        let signals = signal_sources(&self.file.recording.signals, &*controller)
            .map_err(|(k, why)| invalid("experiment", &k, why))?;
        Ok(Prepared {
            experiment: self.clone(),
            signals,
            controller,
            reference,
            wake_spin_ns: 0,
            knobs,
            mailbox: Some(mailbox),
            inbox,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(from: &str, to: &str) -> Result<Experiment, ConfigError> {
        let text = DEFAULT_EXPERIMENT.replacen(from, to, 1);
        assert_ne!(text, DEFAULT_EXPERIMENT, "{from:?} is not in the default");
        Experiment::parse(&text, "t.toml")
    }

    fn key_of(r: Result<Experiment, ConfigError>) -> String {
        match r {
            Err(ConfigError::Invalid { key, .. }) => key,
            other => panic!(
                "expected a refusal naming a key, got {:?}",
                other.map(|_| ())
            ),
        }
    }

    #[test]
    fn a_reference_the_rate_cannot_carry_is_refused_at_parse_whoever_submits() {
        let e = with("frequency = 10.0", "frequency = 150000.0").unwrap_err();
        assert!(e.to_string().contains("beyond Nyquist"), "{e}");
        assert_eq!(key_of(Err(e)), "reference.frequency");
    }

    fn name_line() -> &'static str {
        DEFAULT_EXPERIMENT
            .lines()
            .find(|l| l.starts_with("name ="))
            .unwrap()
    }

    #[test]
    fn names_must_make_a_visible_file_name_of_sane_length() {
        for bad in [
            ".",
            "..",
            ".hidden",
            "",
            &"a".repeat(MAX_NAME_BYTES + 1),
            "a/b",
        ] {
            let r = with(name_line(), &format!("name = {bad:?}"));
            assert_eq!(key_of(r), "name", "{bad:?}");
        }
        with(
            name_line(),
            &format!("name = {:?}", "a".repeat(MAX_NAME_BYTES)),
        )
        .unwrap();
        with(name_line(), "name = \"v1.2-run_3\"").unwrap();
    }

    #[test]
    fn an_endless_duration_is_refused_before_any_count_is_derived() {
        let line = DEFAULT_EXPERIMENT
            .lines()
            .find(|l| l.starts_with("duration_s"))
            .unwrap();
        for d in ["1e300", "2592001.0", "inf"] {
            assert_eq!(
                key_of(with(line, &format!("duration_s = {d}"))),
                "duration_s",
                "{d}"
            );
        }
        let e = with(line, "duration_s = 2592000.0").unwrap();
        assert!(e.cycles > 0 && e.cycles < u64::MAX / 1024);
    }

    #[test]
    fn huge_numbers_are_refused_by_key() {
        let amp = DEFAULT_EXPERIMENT
            .lines()
            .find(|l| l.starts_with("amplitude"))
            .unwrap();
        assert_eq!(
            key_of(with(amp, "amplitude = 1e308")),
            "reference.amplitude"
        );
        assert_eq!(key_of(with(amp, "amplitude = 1e7")), "reference.amplitude");
        let kp = DEFAULT_EXPERIMENT
            .lines()
            .find(|l| l.starts_with("kp"))
            .unwrap();
        assert_eq!(key_of(with(kp, "kp = 1e300")), "controller.kp");
        assert_eq!(key_of(with(kp, "kp = nan")), "controller.kp");
        let max = DEFAULT_EXPERIMENT
            .lines()
            .find(|l| l.starts_with("output_max"))
            .unwrap();
        assert_eq!(key_of(with(max, "output_max = 1e300")), "limits.output_max");
    }

    #[test]
    fn a_file_too_big_to_submit_is_refused_by_check_too() {
        let text = format!("{DEFAULT_EXPERIMENT}\n#{}\n", "x".repeat(17 * 1024));
        let e = Experiment::parse(&text, "big.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("at most 16384"), "{e}");
        let p = std::env::temp_dir().join(format!("big-exp-{}.toml", std::process::id()));
        std::fs::write(&p, &text).unwrap();
        let e = read_experiment_file(&p).unwrap_err().to_string();
        std::fs::remove_file(&p).unwrap();
        assert!(e.contains("at most 16384"), "{e}");
    }

    #[test]
    fn a_device_is_refused_without_reading_it() {
        let e = read_experiment_file(std::path::Path::new("/dev/zero"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a regular file"), "{e}");
    }
}
