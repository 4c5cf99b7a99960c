//! How a periodic real-time thread waits for its next deadline: sleep, spin, or sleep to
//! shortly before the deadline and spin the rest (hybrid), and how that choice is made
//! from the period and this machine's measured timer.
//!
//! A timer wake-up on a VM or an untuned PC comes tens of microseconds late, and its tail
//! is longer still, so at a 20 µs period sleeping alone cannot hold the deadline. Spinning
//! holds it to within a clock read, but a SCHED_FIFO thread that spins all the time is
//! throttled by the kernel (`sched_rt_runtime_us`). The hybrid sleeps for most of the
//! period and spins only for a margin that covers the timer's measured lateness.

use serde::{Deserialize, Serialize};

use crate::clock::{monotonic_ns, sleep_until};
use crate::setup::RtThrottle;
use crate::wakeup::{measure_wakeups, WakeupConfig};
use hil_latency::LatencyHistogram;

/// What the configuration asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum WakeMode {
    /// Choose from the period and a timer calibration made at start-up.
    #[default]
    Auto,
    /// Sleep to each deadline (`clock_nanosleep(TIMER_ABSTIME)`), never spin.
    Sleep,
    /// Sleep to `deadline − spin_us`, then busy-wait; `spin_us` at or above the period
    /// spins all the time.
    Spin,
}

/// The timer's lateness measured on the calling thread, as it is set up (priority, core).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TimerCalibration {
    /// Wake-ups measured.
    pub samples: u64,
    /// Period they were measured at, ns.
    pub period_ns: u64,
    /// Median lateness, ns.
    pub p50_ns: u64,
    /// 99th percentile lateness, ns.
    pub p99_ns: u64,
    /// 99.9th percentile lateness, ns.
    pub p999_ns: u64,
    /// Largest lateness seen, ns.
    pub max_ns: u64,
}

/// Measures `samples` plain sleeps of `period_ns` on the calling thread. Allocates (the
/// histogram), so call it before the first cycle, after the real-time setup.
pub fn calibrate_timer(period_ns: u64, samples: u64) -> TimerCalibration {
    let mut h = LatencyHistogram::new();
    measure_wakeups(
        &WakeupConfig {
            period_ns,
            cycles: samples,
            spin_ns: None,
        },
        &mut h,
    );
    let p = h.percentiles();
    TimerCalibration {
        samples: p.count,
        period_ns,
        p50_ns: p.p50,
        p99_ns: p.p99,
        p999_ns: p.p999,
        max_ns: p.max,
    }
}

/// The wait a run uses, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WakePlan {
    /// What was asked for.
    pub mode: WakeMode,
    /// Busy-wait this long before each deadline (0: sleep only; at or above the period:
    /// spin all the time).
    pub spin_ns: u64,
    /// The calibration `auto` chose from, if one was made.
    pub calibration: Option<TimerCalibration>,
    /// Share of each period spent spinning, 0..=1.
    pub spin_duty: f64,
    /// One line for people: what was chosen and why.
    pub reason: String,
}

/// Spin margin over the timer's measured 99.9th percentile lateness: covers most of the
/// tail without spinning through a whole millisecond-long host pause.
const SPIN_OVER_P999: f64 = 1.25;
/// The margin is at most this many times the timer's 99th percentile lateness.
const P999_CAP_OVER_P99: u64 = 4;
/// Never spin less than this, even on a timer that measured better: a single calibration
/// is short and the tail varies from minute to minute.
const MIN_SPIN_NS: u64 = 20_000;

impl WakePlan {
    /// Chooses the wait for `period_ns`. `spin_us` is the configured margin (used by
    /// `spin`; `auto` computes its own from `calibration`).
    ///
    /// Under RT throttling `auto` keeps the thread's duty below the budget: it sleeps part
    /// of every period where that still leaves a useful spin, and spins through whole
    /// periods (the kernel will stall it, [`WakePlan::throttle_warning`] says so) only
    /// where the period is too short for any sleep.
    pub fn choose(
        mode: WakeMode,
        spin_us: Option<u64>,
        period_ns: u64,
        calibration: Option<TimerCalibration>,
        throttle: Option<RtThrottle>,
    ) -> Self {
        let (spin_ns, reason) = match mode {
            WakeMode::Sleep => (0, "sleep to each deadline (wake = \"sleep\")".to_owned()),
            WakeMode::Spin => {
                let s = spin_us.unwrap_or(u64::MAX / 1000).saturating_mul(1000);
                (
                    s,
                    format!("spin the last {} (wake = \"spin\")", fmt_spin(s, period_ns)),
                )
            }
            WakeMode::Auto => match calibration {
                Some(c) => {
                    // The 99.9th percentile of a short calibration is one of its few
                    // worst wake-ups; a host pause there would make the thread spin
                    // through every period for good, so the 99th caps it.
                    let cap = (c.p99_ns * P999_CAP_OVER_P99).max(MIN_SPIN_NS);
                    let mut want =
                        ((c.p999_ns as f64 * SPIN_OVER_P999) as u64).clamp(MIN_SPIN_NS, cap);
                    if let Some(t) = throttle.filter(|t| !t.is_unlimited()) {
                        // Leave the rest of the cycle (exchange, compute) and a margin.
                        let budget = (period_ns as f64 * (t.budget_fraction() * 0.9 - 0.05)) as u64;
                        // A sleep shorter than the timer's median lateness is no sleep.
                        let room = period_ns.saturating_sub(budget);
                        if want > budget && room > c.p50_ns && budget >= MIN_SPIN_NS {
                            want = budget;
                        }
                    }
                    (
                        want,
                        format!(
                            "timer late by p50 {:.1} / p99 {:.1} / p99.9 {:.1} µs here: spin the \
                             last {}",
                            c.p50_ns as f64 / 1e3,
                            c.p99_ns as f64 / 1e3,
                            c.p999_ns as f64 / 1e3,
                            fmt_spin(want, period_ns)
                        ),
                    )
                }
                None => (0, "no calibration: sleep to each deadline".to_owned()),
            },
        };
        let spin_duty = if period_ns == 0 {
            1.0
        } else {
            (spin_ns as f64 / period_ns as f64).min(1.0)
        };
        Self {
            mode,
            spin_ns,
            calibration,
            spin_duty,
            reason,
        }
    }

    /// Whether the thread spins through whole periods (never sleeps).
    pub fn spins_always(&self, period_ns: u64) -> bool {
        self.spin_ns >= period_ns
    }

    /// A warning when the kernel's RT throttling will stall a thread that waits like this
    /// at `period_ns` (`busy_ns`: the rest of each cycle, e.g. the exchange), else `None`.
    pub fn throttle_warning(
        &self,
        period_ns: u64,
        busy_ns: u64,
        throttle: Option<RtThrottle>,
    ) -> Option<String> {
        let t = throttle?;
        if t.is_unlimited() || period_ns == 0 {
            return None;
        }
        let duty = ((self.spin_ns.min(period_ns) + busy_ns) as f64 / period_ns as f64).min(1.0);
        if duty < t.budget_fraction() * 0.95 {
            return None;
        }
        Some(format!(
            "the cycle thread will be busy {:.0} % of each period, and the kernel lets real-time \
             threads run only {:.0} % (sched_rt_runtime_us = {} of sched_rt_period_us = {}): \
             expect a stall of up to {} ms every {} ms, counted as overruns. On a lab PC give \
             the loop an isolated core and set kernel.sched_rt_runtime_us = -1 (docs/lab-pc.md)",
            duty * 100.0,
            t.budget_fraction() * 100.0,
            t.runtime_us,
            t.period_us,
            t.stall_us_per_period() / 1000,
            t.period_us / 1000
        ))
    }
}

fn fmt_spin(spin_ns: u64, period_ns: u64) -> String {
    if spin_ns >= period_ns {
        format!(
            "whole period ({:.1} µs ≥ period {:.1} µs: never sleeps)",
            spin_ns.min(u64::MAX / 2) as f64 / 1e3,
            period_ns as f64 / 1e3
        )
    } else {
        format!(
            "{:.1} µs of each {:.1} µs period",
            spin_ns as f64 / 1e3,
            period_ns as f64 / 1e3
        )
    }
}

/// Waits until `deadline_ns`: sleeps to `deadline_ns − spin_ns` if that is still ahead,
/// then busy-waits. Allocation-free.
#[inline]
pub fn wait_until(deadline_ns: u64, spin_ns: u64) {
    let wake = deadline_ns.saturating_sub(spin_ns);
    if spin_ns == 0 {
        sleep_until(deadline_ns);
        return;
    }
    if monotonic_ns() < wake {
        sleep_until(wake);
    }
    while monotonic_ns() < deadline_ns {
        core::hint::spin_loop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cal(p999_us: u64) -> TimerCalibration {
        TimerCalibration {
            samples: 1000,
            period_ns: 100_000,
            p50_ns: 15_000,
            p99_ns: 25_000,
            p999_ns: p999_us * 1000,
            max_ns: 200_000,
        }
    }

    #[test]
    fn auto_spins_over_the_measured_tail() {
        let p = WakePlan::choose(WakeMode::Auto, None, 100_000, Some(cal(40)), None);
        assert_eq!(p.spin_ns, 50_000);
        assert!(!p.spins_always(100_000));
        assert!((p.spin_duty - 0.5).abs() < 1e-12);
        // A tail far beyond the 99th percentile (a host pause) is capped at 4 × p99.
        let p = WakePlan::choose(WakeMode::Auto, None, 1_000_000, Some(cal(1200)), None);
        assert_eq!(p.spin_ns, 100_000);
        // A quiet timer still gets the floor.
        let p = WakePlan::choose(WakeMode::Auto, None, 100_000, Some(cal(4)), None);
        assert_eq!(p.spin_ns, MIN_SPIN_NS);
        // At 50 kHz the margin exceeds the period: spin always.
        let p = WakePlan::choose(WakeMode::Auto, None, 20_000, Some(cal(40)), None);
        assert!(p.spins_always(20_000));
        assert_eq!(p.spin_duty, 1.0);
        assert!(p.reason.contains("never sleeps"), "{}", p.reason);
    }

    #[test]
    fn auto_sleeps_part_of_each_period_under_throttling() {
        let t = Some(RtThrottle {
            runtime_us: 950_000,
            period_us: 1_000_000,
        });
        // 10 kHz with a bad tail: spin at most ~80 % of the period, never all of it.
        let p = WakePlan::choose(WakeMode::Auto, None, 100_000, Some(cal(200)), t);
        assert!(p.spin_ns < 85_000 && p.spin_ns > 50_000, "{}", p.spin_ns);
        assert!(p.throttle_warning(100_000, 3_000, t).is_none());
        // 50 kHz: no sleep fits; spin and be warned.
        let p = WakePlan::choose(WakeMode::Auto, None, 20_000, Some(cal(40)), t);
        assert!(p.spins_always(20_000));
        assert!(p.throttle_warning(20_000, 3_000, t).is_some());
        // Throttling off: spin through whole periods at 10 kHz too if the tail says so.
        let off = Some(RtThrottle {
            runtime_us: -1,
            period_us: 1_000_000,
        });
        let p = WakePlan::choose(WakeMode::Auto, None, 100_000, Some(cal(200)), off);
        assert!(p.spins_always(100_000));
    }

    #[test]
    fn explicit_modes_are_kept() {
        let p = WakePlan::choose(WakeMode::Sleep, Some(30), 100_000, Some(cal(40)), None);
        assert_eq!(p.spin_ns, 0);
        let p = WakePlan::choose(WakeMode::Spin, Some(30), 100_000, None, None);
        assert_eq!(p.spin_ns, 30_000);
        let p = WakePlan::choose(WakeMode::Spin, None, 100_000, None, None);
        assert!(p.spins_always(100_000));
        let p = WakePlan::choose(WakeMode::Auto, None, 100_000, None, None);
        assert_eq!(p.spin_ns, 0, "no calibration: sleep");
    }

    #[test]
    fn throttling_is_warned_about_only_when_it_bites() {
        let default = Some(RtThrottle {
            runtime_us: 950_000,
            period_us: 1_000_000,
        });
        let off = Some(RtThrottle {
            runtime_us: -1,
            period_us: 1_000_000,
        });
        let always = WakePlan::choose(WakeMode::Spin, None, 20_000, None, None);
        let w = always.throttle_warning(20_000, 2_000, default).unwrap();
        assert!(w.contains("sched_rt_runtime_us = 950000"), "{w}");
        assert!(w.contains("50 ms every 1000 ms"), "{w}");
        assert!(always.throttle_warning(20_000, 2_000, off).is_none());
        assert!(always.throttle_warning(20_000, 2_000, None).is_none());
        let hybrid = WakePlan::choose(WakeMode::Spin, Some(30), 100_000, None, None);
        assert!(hybrid.throttle_warning(100_000, 3_000, default).is_none());
    }

    #[test]
    fn wait_until_reaches_the_deadline() {
        for spin in [0, 50_000, u64::MAX] {
            let d = monotonic_ns() + 200_000;
            wait_until(d, spin);
            assert!(monotonic_ns() >= d);
        }
    }

    #[test]
    fn calibration_counts_its_samples() {
        let c = calibrate_timer(50_000, 20);
        assert_eq!(c.samples, 20);
        assert!(c.p50_ns <= c.p99_ns && c.p99_ns <= c.p999_ns && c.p999_ns <= c.max_ns);
    }
}
