//! `manifest.json`: everything needed to know what a recording is without the software
//! that made it — configs, versions, seeds, start time, columns, counts and the summary.
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

use crate::npy::{descr, NPY_HEADER_BYTES};
use crate::record::{COLUMNS, RECORD_BYTES};
use crate::session::{RecordingStats, NPY_FILE};
use crate::RecorderError;

/// The manifest's file name.
pub const MANIFEST_FILE: &str = "manifest.json";

/// The software that wrote a recording.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Software {
    /// Package name.
    pub name: String,
    /// Crate version.
    pub version: String,
    /// `git describe` of the source at build time ("unknown" outside a checkout).
    pub git_describe: String,
}

impl Software {
    /// This build.
    pub fn this_build() -> Self {
        Self {
            name: "piezo-hil".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            git_describe: env!("HIL_GIT_DESCRIBE").into(),
        }
    }
}

/// The machine a run ran on, as far as it bears on timing: read at the end of the run
/// from /proc and /sys (a fact that cannot be read is absent, not guessed).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct HostFacts {
    /// `hostname`.
    pub hostname: Option<String>,
    /// Kernel release (`uname -r`).
    pub kernel: Option<String>,
    /// Kernel build string (`uname -v`): names PREEMPT, PREEMPT_DYNAMIC or PREEMPT_RT.
    pub kernel_build: Option<String>,
    /// The preemption model in force, where the kernel tells (`full`, `voluntary`, ...).
    pub preempt: Option<String>,
    /// CPU model name.
    pub cpu_model: Option<String>,
    /// CPUs online (`0-1`).
    pub cpus_online: Option<String>,
    /// Scheduling-relevant kernel parameters: isolcpus, nohz_full, rcu_nocbs, irqaffinity.
    pub cmdline_isolation: Vec<String>,
    /// `kernel.sched_rt_runtime_us` (-1: RT throttling off).
    pub sched_rt_runtime_us: Option<i64>,
    /// `kernel.sched_rt_period_us`.
    pub sched_rt_period_us: Option<i64>,
    /// CPU frequency governor of CPU 0.
    pub cpufreq_governor: Option<String>,
}

impl HostFacts {
    /// This machine, now.
    pub fn this_machine() -> Self {
        let read = |p: &str| {
            std::fs::read_to_string(p)
                .ok()
                .map(|s| s.trim().to_owned())
                .filter(|s| !s.is_empty())
        };
        let number = |p: &str| read(p).and_then(|s| s.parse().ok());
        let preempt = read("/sys/kernel/debug/sched/preempt").and_then(|s| {
            // "none voluntary (full) lazy": the one in parentheses is in force.
            let a = s.find('(')?;
            let b = s[a..].find(')')? + a;
            Some(s[a + 1..b].to_owned())
        });
        let cpu_model = read("/proc/cpuinfo").and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_owned())
        });
        let cmdline_isolation = read("/proc/cmdline")
            .map(|s| {
                s.split_whitespace()
                    .filter(|w| {
                        [
                            "isolcpus=",
                            "nohz_full=",
                            "rcu_nocbs=",
                            "irqaffinity=",
                            "nohz=",
                        ]
                        .iter()
                        .any(|k| w.starts_with(k))
                    })
                    .map(str::to_owned)
                    .collect()
            })
            .unwrap_or_default();
        Self {
            hostname: read("/proc/sys/kernel/hostname"),
            kernel: read("/proc/sys/kernel/osrelease"),
            kernel_build: read("/proc/sys/kernel/version"),
            preempt,
            cpu_model,
            cpus_online: read("/sys/devices/system/cpu/online"),
            cmdline_isolation,
            sched_rt_runtime_us: number("/proc/sys/kernel/sched_rt_runtime_us"),
            sched_rt_period_us: number("/proc/sys/kernel/sched_rt_period_us"),
            cpufreq_governor: read("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor"),
        }
    }
}

/// Layout of the binary file, for readers that do not parse .npy headers (MATLAB's
/// `memmapfile`, C).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BinaryLayout {
    /// File name.
    pub file: String,
    /// Bytes before the first record.
    pub header_bytes: usize,
    /// Bytes per record (packed, little-endian).
    pub record_bytes: usize,
    /// The NumPy dtype.
    pub dtype: String,
}

/// `manifest.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Manifest {
    /// Manifest format version.
    pub format: u32,
    /// Who wrote it.
    pub software: Software,
    /// When the run started, UTC, ISO 8601.
    pub start_time_utc: String,
    /// The same, ms since the Unix epoch.
    pub start_unix_ms: u64,
    /// Rig.
    pub rig: String,
    /// Seeds in force (experiment `seed`; 0: the I/O process kept its own).
    pub seeds: serde_json::Value,
    /// The experiment, parsed (defaults filled in).
    pub experiment: serde_json::Value,
    /// The experiment file as submitted.
    pub experiment_text: String,
    /// The daemon's configuration.
    pub daemon_config: serde_json::Value,
    /// Columns of the CSV and the .npy file.
    pub columns: serde_json::Value,
    /// Binary layout.
    pub binary: BinaryLayout,
    /// Record counts, losses, recorder CPU.
    pub recording: RecordingStats,
    /// The run's summary (as in `summary.json`).
    pub summary: serde_json::Value,
    /// The machine it ran on.
    #[serde(default)]
    pub host: HostFacts,
}

/// A wall-clock instant for [`Manifest::start_time_utc`].
#[derive(Clone, Copy, Debug)]
pub struct StartTime(pub SystemTime);

impl StartTime {
    /// Now.
    pub fn now() -> Self {
        Self(SystemTime::now())
    }

    /// ms since the epoch.
    pub fn unix_ms(&self) -> u64 {
        self.0
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64)
    }

    /// ISO 8601 basic format, UTC, ms resolution, e.g. `20261217T091203.123Z`: sorts by
    /// time and has no `:` (which some file systems and tools refuse in names).
    pub fn compact(&self) -> String {
        self.iso8601().replace(['-', ':'], "")
    }

    /// ISO 8601, UTC, ms resolution.
    pub fn iso8601(&self) -> String {
        let ms = self.unix_ms();
        let (secs, milli) = (ms / 1000, ms % 1000);
        let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
        let (y, m, d) = civil_from_days(days);
        format!(
            "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{milli:03}Z",
            rem / 3600,
            rem % 3600 / 60,
            rem % 60
        )
    }
}

/// Days since 1970-01-01 to (year, month, day), proleptic Gregorian (H. Hinnant's
/// algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

impl Manifest {
    /// A manifest with this build's software, column and layout descriptions.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        start: StartTime,
        rig: &str,
        seed: u64,
        experiment: serde_json::Value,
        experiment_text: &str,
        daemon_config: serde_json::Value,
        recording: RecordingStats,
        summary: serde_json::Value,
    ) -> Self {
        Self {
            format: 1,
            software: Software::this_build(),
            start_time_utc: start.iso8601(),
            start_unix_ms: start.unix_ms(),
            rig: rig.into(),
            seeds: serde_json::json!({ "experiment": seed }),
            experiment,
            experiment_text: experiment_text.into(),
            daemon_config,
            columns: serde_json::to_value(COLUMNS).unwrap_or_default(),
            binary: BinaryLayout {
                file: NPY_FILE.into(),
                header_bytes: NPY_HEADER_BYTES,
                record_bytes: RECORD_BYTES,
                dtype: descr(),
            },
            recording,
            summary,
            host: HostFacts::this_machine(),
        }
    }

    /// Writes `manifest.json` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<(), RecorderError> {
        let p = dir.join(MANIFEST_FILE);
        let json = serde_json::to_string_pretty(self).map_err(|e| RecorderError::Format {
            path: p.display().to_string(),
            why: e.to_string(),
        })?;
        std::fs::write(&p, json + "\n").map_err(|e| RecorderError::io(&p, e))
    }

    /// Reads `manifest.json` from `dir`.
    pub fn read(dir: &Path) -> Result<Self, RecorderError> {
        let p = dir.join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&p).map_err(|e| RecorderError::io(&p, e))?;
        serde_json::from_str(&text).map_err(|e| RecorderError::Format {
            path: p.display().to_string(),
            why: e.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn host_facts_are_this_linux_machine_s() {
        let h = HostFacts::this_machine();
        let release = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap();
        assert_eq!(h.kernel.as_deref(), Some(release.trim()));
        assert!(h.kernel_build.is_some() && h.cpus_online.is_some(), "{h:?}");
        let rt = std::fs::read_to_string("/proc/sys/kernel/sched_rt_runtime_us").unwrap();
        assert_eq!(h.sched_rt_runtime_us, rt.trim().parse().ok());
        // Round trip, and an older manifest without the section still reads.
        let back: HostFacts = serde_json::from_value(serde_json::to_value(&h).unwrap()).unwrap();
        assert_eq!(back, h);
    }

    #[test]
    fn iso_dates() {
        let t = |s: u64| StartTime(UNIX_EPOCH + Duration::from_millis(s)).iso8601();
        assert_eq!(t(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(t(951_782_400_000), "2000-02-29T00:00:00.000Z");
        assert_eq!(t(1_798_761_599_123), "2026-12-31T23:59:59.123Z");
    }
}
