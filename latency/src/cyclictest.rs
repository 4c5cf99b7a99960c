//! Runs rt-tests' `cyclictest` as a child process and reads its `-h` histogram, so a bench
//! can put our wake-up latency beside cyclictest's, measured in the same run.

use std::io::ErrorKind;
use std::path::PathBuf;
use std::process::Command;

use serde::{Deserialize, Serialize};

use crate::{parse_cyclictest, CyclictestHistogram, HistError, Percentiles};

/// How to run cyclictest (one measurement thread).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CyclictestConfig {
    /// Program to run; looked up in `PATH` unless it contains a `/`.
    pub binary: String,
    /// `-p`: SCHED_FIFO priority; `None` runs it SCHED_OTHER.
    pub priority: Option<i32>,
    /// `-a`: core to pin the measurement thread to.
    pub cpu: Option<usize>,
    /// `-i`: period in µs.
    pub interval_us: u32,
    /// `-l`: number of periods (`None`: until `duration_s`).
    pub loops: Option<u64>,
    /// `-D`: run time in seconds.
    pub duration_s: Option<u64>,
    /// `-h`: number of 1 µs histogram buckets.
    pub histogram_us: u32,
    /// `-m`: mlockall.
    pub mlock: bool,
    /// Appended verbatim (e.g. `--default-system`).
    pub extra_args: Vec<String>,
}

impl Default for CyclictestConfig {
    /// 1 ms period, 2000 loops, 1000 µs histogram, memory locked, no RT priority.
    fn default() -> Self {
        Self {
            binary: "cyclictest".into(),
            priority: None,
            cpu: None,
            interval_us: 1000,
            loops: Some(2000),
            duration_s: None,
            histogram_us: 1000,
            mlock: true,
            extra_args: Vec::new(),
        }
    }
}

impl CyclictestConfig {
    /// Command-line arguments (without the program).
    pub fn args(&self) -> Vec<String> {
        let mut a = Vec::new();
        if self.mlock {
            a.push("-m".to_string());
        }
        if let Some(p) = self.priority {
            a.push(format!("-p{p}"));
        }
        if let Some(c) = self.cpu {
            a.push(format!("-a{c}"));
        }
        a.push(format!("-i{}", self.interval_us));
        if let Some(l) = self.loops {
            a.push(format!("-l{l}"));
        }
        if let Some(d) = self.duration_s {
            a.push(format!("-D{d}"));
        }
        a.push(format!("-h{}", self.histogram_us));
        a.push("-q".to_string());
        a.extend(self.extra_args.iter().cloned());
        a
    }
}

/// Result of one cyclictest run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CyclictestRun {
    /// Arguments it was run with.
    pub args: Vec<String>,
    /// The parsed histogram, per thread.
    pub histogram: CyclictestHistogram,
    /// Summary of the first (only) thread, in ns.
    pub percentiles: Percentiles,
    /// Raw stdout, for archiving beside our own files.
    pub stdout: String,
}

/// Why cyclictest could not be run or read.
#[derive(Debug, thiserror::Error)]
pub enum CyclictestError {
    /// The program is not installed.
    #[error("{binary} not found: install rt-tests (package rt-tests) or skip the comparison")]
    NotFound {
        /// Program that was looked for.
        binary: String,
    },
    /// Spawning failed for another reason.
    #[error("could not start {binary}: {source}")]
    Spawn {
        /// Program.
        binary: String,
        /// OS error.
        source: std::io::Error,
    },
    /// It ran and failed (often missing privileges for `-p`/`-m`).
    #[error("{binary} exited with {status}: {stderr}")]
    Failed {
        /// Program.
        binary: String,
        /// Exit status as text.
        status: String,
        /// Its stderr, trimmed.
        stderr: String,
    },
    /// Its output was not a histogram.
    #[error("could not parse cyclictest output: {0}")]
    Parse(#[from] HistError),
    /// The histogram had no thread column.
    #[error("cyclictest reported no measurement thread")]
    NoThread,
}

/// Finds `binary` like `execvp` would, or `None` if it is nowhere.
///
/// Done by hand because `execvp` reports EACCES, not ENOENT, when some `PATH` directory is
/// unreadable, which would turn "not installed" into a confusing permission error.
pub fn resolve(binary: &str) -> Option<PathBuf> {
    if binary.contains('/') {
        let p = PathBuf::from(binary);
        return p.is_file().then_some(p);
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(binary))
        .find(|p| p.is_file())
}

/// Whether `binary` is installed.
pub fn available(binary: &str) -> bool {
    resolve(binary).is_some()
}

/// Runs cyclictest to completion (blocking for `loops * interval` or `duration`).
pub fn run(cfg: &CyclictestConfig) -> Result<CyclictestRun, CyclictestError> {
    let args = cfg.args();
    let program = resolve(&cfg.binary).ok_or_else(|| CyclictestError::NotFound {
        binary: cfg.binary.clone(),
    })?;
    let out = Command::new(program)
        .args(&args)
        .output()
        .map_err(|source| match source.kind() {
            ErrorKind::NotFound => CyclictestError::NotFound {
                binary: cfg.binary.clone(),
            },
            _ => CyclictestError::Spawn {
                binary: cfg.binary.clone(),
                source,
            },
        })?;
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    if !out.status.success() {
        return Err(CyclictestError::Failed {
            binary: cfg.binary.clone(),
            status: out.status.to_string(),
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    let histogram = parse_cyclictest(&stdout)?;
    let percentiles = histogram
        .threads
        .first()
        .ok_or(CyclictestError::NoThread)?
        .percentiles();
    Ok(CyclictestRun {
        args,
        histogram,
        percentiles,
        stdout,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn args_follow_the_config() {
        let cfg = CyclictestConfig {
            priority: Some(80),
            cpu: Some(1),
            loops: Some(2000),
            histogram_us: 200,
            ..CyclictestConfig::default()
        };
        assert_eq!(
            cfg.args(),
            ["-m", "-p80", "-a1", "-i1000", "-l2000", "-h200", "-q"]
        );
    }

    #[test]
    fn missing_binary_is_a_clear_error() {
        let cfg = CyclictestConfig {
            binary: "cyclictest-that-does-not-exist".into(),
            ..CyclictestConfig::default()
        };
        let err = run(&cfg).unwrap_err();
        assert!(matches!(err, CyclictestError::NotFound { .. }), "{err}");
        assert!(!available(&cfg.binary));
    }

    #[test]
    fn short_run_when_installed() {
        let cfg = CyclictestConfig {
            loops: Some(200),
            histogram_us: 500,
            mlock: false,
            ..CyclictestConfig::default()
        };
        if !available(&cfg.binary) {
            return hil_test_support::skip("cyclictest is not installed (Debian package rt-tests)");
        }
        let r = match run(&cfg) {
            Ok(r) => r,
            // cyclictest sets a scheduling policy even for -p0 and refuses without privilege.
            Err(CyclictestError::Failed { stderr, .. })
                if stderr.contains("capabilities") || stderr.contains("ermission") =>
            {
                return hil_test_support::skip(format!(
                    "cyclictest lacks privileges here: {stderr}"
                ));
            }
            Err(e) => panic!("{e}"),
        };
        assert_eq!(r.percentiles.count, 200);
        assert!(r.percentiles.min <= r.percentiles.p50);
        assert!(r.percentiles.p50 <= r.percentiles.max || r.percentiles.saturated > 0);
    }
}
