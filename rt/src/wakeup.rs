//! The wake-up latency loop shared by the daemon's self-check and `hil-jitter`:
//! sleep to each absolute deadline, record `actual - scheduled`.

use serde::{Deserialize, Serialize};

use crate::clock::{monotonic_ns, sleep_until, sleep_until_spin, PeriodicClock};
use hil_latency::LatencyHistogram;

/// What to measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct WakeupConfig {
    /// Period in ns.
    pub period_ns: u64,
    /// Number of wake-ups to record.
    pub cycles: u64,
    /// Busy-wait the last `spin_ns` before each deadline (`None`: sleep only).
    pub spin_ns: Option<u64>,
}

/// Counters from one run (the latencies themselves go into the histogram).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct WakeupReport {
    /// Wake-ups recorded.
    pub cycles: u64,
    /// Deadlines skipped because a wake-up came later than the following deadline.
    pub missed_deadlines: u64,
}

/// Runs the loop on the calling thread (apply [`crate::setup`] first for RT numbers).
/// Allocation-free; lateness is recorded, and deadlines overtaken by a late wake-up are
/// skipped and counted rather than run back-to-back.
pub fn measure_wakeups(cfg: &WakeupConfig, hist: &mut LatencyHistogram) -> WakeupReport {
    let mut clock = PeriodicClock::starting_now(cfg.period_ns);
    let mut report = WakeupReport::default();
    for _ in 0..cfg.cycles {
        let deadline = clock.deadline();
        match cfg.spin_ns {
            Some(spin) => sleep_until_spin(deadline, spin),
            None => sleep_until(deadline),
        }
        let now = monotonic_ns();
        hist.record(now.saturating_sub(deadline));
        report.cycles += 1;
        clock.advance();
        report.missed_deadlines += clock.skip_missed(now);
    }
    report
}
