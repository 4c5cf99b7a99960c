//! The real-time setup every I/O process shares: a SCHED_FIFO priority below the daemon's,
//! a core off the daemon's, and a wake guard measured on this machine, all from the
//! process's own configuration file (`[realtime]`), so the systemd units and a by-hand
//! start behave the same.
use std::time::Duration;

use hil_rt::{RtRequest, TimerCalibration, WakeMode, WakePlan};
use serde::{Deserialize, Serialize};

use crate::PollPolicy;

/// `[realtime]` of an I/O process's configuration.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PeerRealtime {
    /// SCHED_FIFO priority; keep it below the daemon's (80 by default). 0: normal
    /// priority (SCHED_OTHER).
    #[serde(default = "default_priority")]
    pub priority: Option<i32>,
    /// Core to pin to; keep it off the daemon's (1 by default). Absent: not pinned.
    #[serde(default = "default_cpu")]
    pub cpu: Option<usize>,
    /// Wake this many µs before each deadline and spin for the request; absent (the
    /// default): measured at start-up, as the daemon does. At or above the period the
    /// process spins through whole periods.
    #[serde(default)]
    pub wake_guard_us: Option<u64>,
    /// Spin through every period (no pacing at all).
    #[serde(default)]
    pub no_pacing: bool,
}

fn default_priority() -> Option<i32> {
    Some(70)
}
fn default_cpu() -> Option<usize> {
    Some(0)
}

impl Default for PeerRealtime {
    fn default() -> Self {
        Self {
            priority: default_priority(),
            cpu: default_cpu(),
            wake_guard_us: None,
            no_pacing: false,
        }
    }
}

/// What [`PeerRealtime::apply`] set up.
#[derive(Clone, Debug)]
pub struct PeerRealtimeApplied {
    /// SCHED_FIFO priority in force.
    pub priority: Option<i32>,
    /// Core pinned to.
    pub cpu: Option<usize>,
    /// The timer measured for the wake guard, if it was measured.
    pub calibration: Option<TimerCalibration>,
    /// How [`crate::serve`] should wait.
    pub policy: PollPolicy,
}

impl PeerRealtime {
    /// Checks the values; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        if let Some(p) = self.priority {
            if !(0..=98).contains(&p) {
                return Err(format!(
                    "realtime.priority must be 0 (normal) or 1..=98 (below the daemon's), got {p}"
                ));
            }
        }
        if let Some(g) = self.wake_guard_us {
            if g > 1_000_000 {
                return Err(format!(
                    "realtime.wake_guard_us must be at most 1000000, got {g}"
                ));
            }
        }
        Ok(())
    }

    /// Applies the setup to the calling thread (pin, lock memory, SCHED_FIFO), then
    /// measures the timer for the wake guard unless one is configured.
    pub fn apply(&self) -> Result<PeerRealtimeApplied, hil_rt::RtSetupError> {
        let priority = self.priority.filter(|&p| p > 0);
        let fifo = priority.is_some();
        let applied = hil_rt::apply_current_thread(&RtRequest {
            cpu: self.cpu,
            priority,
            lock_memory: fifo,
            prefault_stack_bytes: if fifo { 256 * 1024 } else { 0 },
            ..Default::default()
        })?;
        let mut policy = PollPolicy {
            fifo_priority: applied.priority,
            ..PollPolicy::default()
        };
        let mut calibration = None;
        if self.no_pacing {
            policy.wake_guard = None;
        } else if let Some(us) = self.wake_guard_us {
            policy.wake_guard = Some(Duration::from_micros(us));
        } else {
            let c = hil_rt::calibrate_timer(100_000, 3000);
            let plan = WakePlan::choose(WakeMode::Auto, None, 100_000, Some(c), None);
            policy.wake_guard = Some(Duration::from_nanos(plan.spin_ns));
            calibration = Some(c);
        }
        Ok(PeerRealtimeApplied {
            priority: applied.priority,
            cpu: applied.cpu,
            calibration,
            policy,
        })
    }
}

impl PeerRealtimeApplied {
    /// One line for the log.
    pub fn describe(&self) -> String {
        let sched = match (self.priority, self.cpu) {
            (Some(p), Some(c)) => format!("SCHED_FIFO {p} on core {c}"),
            (Some(p), None) => format!("SCHED_FIFO {p}"),
            (None, Some(c)) => format!("normal priority on core {c}"),
            (None, None) => "normal priority".to_owned(),
        };
        let pacing = match (self.policy.wake_guard, &self.calibration) {
            (None, _) => "spins through every period".to_owned(),
            (Some(g), Some(c)) => format!(
                "wakes {:.0} µs before each deadline (timer measured here: p99 {:.1}, p99.9 \
                 {:.1} µs)",
                g.as_secs_f64() * 1e6,
                c.p99_ns as f64 / 1e3,
                c.p999_ns as f64 / 1e3
            ),
            (Some(g), None) => format!(
                "wakes {:.0} µs before each deadline (configured)",
                g.as_secs_f64() * 1e6
            ),
        };
        format!("{sched}; {pacing}; sleeps between heartbeats when idle")
    }
}
