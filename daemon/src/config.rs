//! The daemon's own configuration (one file per rig): where it runs, how it is real-time,
//! what it does between experiments. Experiments come separately, over the control service.
use serde::{Deserialize, Serialize};

use crate::error::{invalid, parse, ConfigError};

/// The configuration used when no file is given.
pub const DEFAULT_DAEMON_CONFIG: &str = include_str!("../default-daemon.toml");

/// What to do when the I/O process is lost during a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnPeerLost {
    /// End the run in the safe state, stay up and wait for the peer (the default).
    Idle,
    /// End the run in the safe state and exit with status 3 (systemd may restart us).
    Exit,
}

/// `hil-daemon`'s configuration file.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DaemonConfig {
    /// Rig whose services to use.
    #[serde(default = "default_rig")]
    pub rig: String,
    /// Directory for run outputs (summary, histograms); relative to the working directory.
    #[serde(default = "default_output_dir")]
    pub output_dir: String,
    /// Behaviour when the I/O process stops answering during a run.
    #[serde(default = "default_on_peer_lost")]
    pub on_peer_lost: OnPeerLost,
    /// Real-time setup of the cycle thread.
    #[serde(default)]
    pub realtime: RealtimeSection,
    /// Between experiments.
    #[serde(default)]
    pub idle: IdleSection,
    /// Per-cycle recording of every run.
    #[serde(default)]
    pub recording: RecordingSection,
    /// The outputs this rig may ever be driven to.
    #[serde(default)]
    pub output: OutputSection,
}

/// `[output]`: the rig's own output envelope (actuator units, V). An experiment's
/// `[limits]` must lie inside it, so no experiment file can widen what the amplifier is
/// driven to; the daemon's safe value (`idle.safe_output`) lies inside it too.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSection {
    /// Lowest output any experiment may ask for.
    pub min: f64,
    /// Highest output any experiment may ask for.
    pub max: f64,
}

impl Default for OutputSection {
    fn default() -> Self {
        // Wide enough for every shipped example; a deployment sets its amplifier's range.
        Self {
            min: -150.0,
            max: 150.0,
        }
    }
}

impl OutputSection {
    /// Whether an experiment's limits lie inside the envelope; the error names the key.
    pub fn admits(&self, l: &crate::experiment::LimitsFile) -> Result<(), ConfigError> {
        let out = |key: &str, v: f64| {
            invalid(
                "experiment",
                key,
                format!(
                    "{v} is outside the rig's output envelope [{}, {}] (daemon config [output])",
                    self.min, self.max
                ),
            )
        };
        for (key, v) in [
            ("limits.output_min", l.output_min),
            ("limits.output_max", l.output_max),
            ("limits.safe_output", l.safe_output),
        ] {
            if !(self.min..=self.max).contains(&v) {
                return Err(out(key, v));
            }
        }
        Ok(())
    }
}

/// Largest stack prefault accepted, KiB: the cycle's frames need far less, and the
/// thread's stack is this plus 4 MiB.
pub const MAX_PREFAULT_STACK_KIB: usize = 64 * 1024;
/// Shortest progress interval, s: more often floods the log for nothing.
pub const MIN_PROGRESS_S: f64 = 0.1;

/// `[recording]`: every cycle of every run to `telemetry.npy` (and `.csv`) in the run's
/// output directory, by a normal-priority thread off the real-time core.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingSection {
    /// Record at all.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Also write CSV (about 3 times the size of the .npy file, and most of the
    /// recorder's CPU) for runs of up to `csv_max_cycles` cycles.
    #[serde(default = "yes")]
    pub csv: bool,
    /// Longer runs write only `telemetry.npy` (NumPy, MATLAB and pandas read it): a 1.5 s demo at
    /// 200 kHz would otherwise write 55 MB of text.
    #[serde(default = "default_csv_max")]
    pub csv_max_cycles: u64,
    /// Progress line on the daemon's stderr every this many seconds (0: none).
    #[serde(default = "default_progress")]
    pub progress_s: f64,
}

fn yes() -> bool {
    true
}
fn default_csv_max() -> u64 {
    100_000
}
fn default_progress() -> f64 {
    10.0
}

impl Default for RecordingSection {
    fn default() -> Self {
        Self {
            enabled: true,
            csv: true,
            csv_max_cycles: default_csv_max(),
            progress_s: default_progress(),
        }
    }
}

/// `[realtime]`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RealtimeSection {
    /// SCHED_FIFO priority of the cycle thread, 1..=99.
    pub priority: i32,
    /// Core the cycle thread is pinned to.
    pub cpu: usize,
    /// mlockall before the first cycle.
    pub lock_memory: bool,
    /// Stack prefaulted before the first cycle, KiB.
    pub prefault_stack_kib: usize,
    /// Held in `/dev/cpu_dma_latency` while the daemon runs, µs (0: keep the CPUs out of
    /// idle states, as cyclictest does); absent: leave it. Measured here at 100 µs
    /// periods: wake-up p99 158 µs without, 46 µs with (cyclictest 41 µs).
    #[serde(default = "default_cpu_latency")]
    pub cpu_dma_latency_us: Option<i32>,
    /// How the cycle waits for each deadline: `auto` (default) measures the timer at
    /// start-up and spins the last stretch that covers its lateness; `sleep` never spins;
    /// `spin` spins the last `spin_us` (all of each period without it).
    #[serde(default)]
    pub wake: hil_rt::WakeMode,
    /// With `wake = "spin"`: busy-wait this many µs before each deadline.
    #[serde(default)]
    pub spin_us: Option<u64>,
}

fn default_cpu_latency() -> Option<i32> {
    Some(0)
}

impl Default for RealtimeSection {
    fn default() -> Self {
        Self {
            priority: 80,
            cpu: 1,
            lock_memory: true,
            prefault_stack_kib: 256,
            cpu_dma_latency_us: default_cpu_latency(),
            wake: hil_rt::WakeMode::Auto,
            spin_us: None,
        }
    }
}

/// `[idle]`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct IdleSection {
    /// Safe-output heartbeat to the I/O process while idle, ms.
    pub heartbeat_ms: u64,
    /// Output while idle (actuator units).
    pub safe_output: f64,
}

impl Default for IdleSection {
    fn default() -> Self {
        Self {
            heartbeat_ms: 100,
            safe_output: 0.0,
        }
    }
}

fn default_rig() -> String {
    shm_schema::DEFAULT_RIG.to_owned()
}
fn default_output_dir() -> String {
    "runs".to_owned()
}
fn default_on_peer_lost() -> OnPeerLost {
    OnPeerLost::Idle
}

impl DaemonConfig {
    /// Parses and validates `text`; `origin` names it in errors, with the line of the
    /// refused key where the text has it.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Self::parse_unlocated(text, origin).map_err(|e| e.locate(text))
    }

    fn parse_unlocated(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: DaemonConfig = parse(text, origin)?;
        shm_schema::ServiceNames::new(&cfg.rig)
            .map_err(|e| invalid(origin, "rig", e.to_string()))?;
        let rt = &cfg.realtime;
        if !(1..=99).contains(&rt.priority) {
            return Err(invalid(
                origin,
                "realtime.priority",
                format!("must be 1..=99, got {}", rt.priority),
            ));
        }
        if let Some(us) = rt.cpu_dma_latency_us {
            if us < 0 {
                return Err(invalid(
                    origin,
                    "realtime.cpu_dma_latency_us",
                    format!("must be >= 0, got {us}"),
                ));
            }
        }
        if let Some(us) = rt.spin_us {
            if rt.wake != hil_rt::WakeMode::Spin {
                return Err(invalid(
                    origin,
                    "realtime.spin_us",
                    "applies only with realtime.wake = \"spin\"",
                ));
            }
            if us > 1_000_000 {
                return Err(invalid(
                    origin,
                    "realtime.spin_us",
                    format!("must be at most 1000000 µs, got {us}"),
                ));
            }
        }
        if cfg.idle.heartbeat_ms == 0 || cfg.idle.heartbeat_ms > 10_000 {
            return Err(invalid(
                origin,
                "idle.heartbeat_ms",
                format!("must be 1..=10000, got {}", cfg.idle.heartbeat_ms),
            ));
        }
        if rt.prefault_stack_kib > MAX_PREFAULT_STACK_KIB {
            return Err(invalid(
                origin,
                "realtime.prefault_stack_kib",
                format!(
                    "must be at most {MAX_PREFAULT_STACK_KIB} (64 MiB), got {}",
                    rt.prefault_stack_kib
                ),
            ));
        }
        let o = &cfg.output;
        if !(o.min.is_finite() && o.max.is_finite() && o.min < o.max) {
            return Err(invalid(
                origin,
                "output.min",
                format!(
                    "must be finite and below output.max ({} vs {})",
                    o.min, o.max
                ),
            ));
        }
        let safe = cfg.idle.safe_output;
        if !(o.min..=o.max).contains(&safe) {
            return Err(invalid(
                origin,
                "idle.safe_output",
                format!(
                    "{safe} is outside [output.min, output.max] = [{}, {}]",
                    o.min, o.max
                ),
            ));
        }
        let p = cfg.recording.progress_s;
        if !(p == 0.0 || (p.is_finite() && p >= MIN_PROGRESS_S)) {
            return Err(invalid(
                origin,
                "recording.progress_s",
                format!("must be 0 (off) or at least {MIN_PROGRESS_S} s, got {p}"),
            ));
        }
        if cfg.output_dir.is_empty() {
            return Err(invalid(origin, "output_dir", "must not be empty"));
        }
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn envelope(min: f64, max: f64) -> Result<DaemonConfig, ConfigError> {
        let text = DEFAULT_DAEMON_CONFIG.replace(
            "min = -150.0\nmax = 150.0",
            &format!("min = {min:?}\nmax = {max:?}"),
        );
        assert_ne!(text, DEFAULT_DAEMON_CONFIG);
        DaemonConfig::parse(&text, "test.toml")
    }

    fn key_of(r: Result<DaemonConfig, ConfigError>) -> String {
        match r {
            Err(ConfigError::Invalid { key, .. }) => key,
            other => panic!("expected a refusal naming a key, got {other:?}"),
        }
    }

    #[test]
    fn the_default_parses() {
        DaemonConfig::parse(DEFAULT_DAEMON_CONFIG, "default").unwrap();
    }

    #[test]
    fn a_log_flooding_progress_interval_is_refused_by_name() {
        let text = DEFAULT_DAEMON_CONFIG.replace("progress_s = 10.0", "progress_s = 1e-300");
        assert_eq!(
            key_of(DaemonConfig::parse(&text, "t")),
            "recording.progress_s"
        );
        let off = DEFAULT_DAEMON_CONFIG.replace("progress_s = 10.0", "progress_s = 0.0");
        DaemonConfig::parse(&off, "t").unwrap();
    }

    #[test]
    fn a_100_gb_stack_prefault_is_refused_by_name() {
        let text = DEFAULT_DAEMON_CONFIG
            .replace("prefault_stack_kib = 256", "prefault_stack_kib = 104857600");
        assert_eq!(
            key_of(DaemonConfig::parse(&text, "t")),
            "realtime.prefault_stack_kib"
        );
    }

    #[test]
    fn experiments_must_lie_in_the_rigs_envelope() {
        let env = OutputSection {
            min: -10.0,
            max: 100.0,
        };
        let limits = |lo: f64, hi: f64, safe: f64| crate::experiment::LimitsFile {
            safe_output: safe,
            output_min: lo,
            output_max: hi,
            abort_error: None,
        };
        env.admits(&limits(-10.0, 100.0, 0.0)).unwrap();
        let key = |r: Result<(), ConfigError>| match r {
            Err(ConfigError::Invalid { key, .. }) => key,
            other => panic!("{other:?}"),
        };
        assert_eq!(
            key(env.admits(&limits(-20.0, 100.0, 0.0))),
            "limits.output_min"
        );
        assert_eq!(
            key(env.admits(&limits(-10.0, 150.0, 0.0))),
            "limits.output_max"
        );
        assert_eq!(
            key(env.admits(&limits(-10.0, 100.0, 101.0))),
            "limits.safe_output"
        );
    }

    #[test]
    fn the_idle_safe_value_lies_in_the_envelope() {
        assert_eq!(key_of(envelope(1.0, 2.0)), "idle.safe_output");
        assert_eq!(key_of(envelope(3.0, 2.0)), "output.min");
    }
}
