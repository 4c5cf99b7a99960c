//! Absolute-deadline time keeping on `CLOCK_MONOTONIC`.
//!
//! Everything here is allocation-free and lock-free so it may run inside the cycle.

const NS_PER_S: u64 = 1_000_000_000;

/// Nanoseconds on `CLOCK_MONOTONIC` (arbitrary epoch, never jumps).
#[inline]
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0, "clock_gettime(CLOCK_MONOTONIC) cannot fail");
    ts.tv_sec as u64 * NS_PER_S + ts.tv_nsec as u64
}

fn to_timespec(ns: u64) -> libc::timespec {
    libc::timespec {
        tv_sec: (ns / NS_PER_S) as libc::time_t,
        tv_nsec: (ns % NS_PER_S) as libc::c_long,
    }
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns` (returns at once if it already has).
///
/// Uses `clock_nanosleep(TIMER_ABSTIME)`: because the deadline is absolute, a retry after
/// `EINTR` is idempotent and the period does not drift by the time spent in the cycle.
pub fn sleep_until(deadline_ns: u64) {
    let ts = to_timespec(deadline_ns);
    loop {
        // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        match rc {
            0 => return,
            libc::EINTR => continue,
            // EINVAL/EFAULT are impossible: tv_nsec < 1e9 by construction and `ts` is live.
            _ => {
                debug_assert!(false, "clock_nanosleep failed: {rc}");
                return;
            }
        }
    }
}

/// Sleeps until `deadline_ns - spin_ns`, then busy-waits until `deadline_ns`.
///
/// The busy-wait trades a core for lower wake-up jitter. Under SCHED_FIFO a thread that
/// spins for long stretches is subject to RT throttling (see
/// [`crate::setup::rt_throttle`]); keep `spin_ns` to the last few microseconds.
pub fn sleep_until_spin(deadline_ns: u64, spin_ns: u64) {
    let wake = deadline_ns.saturating_sub(spin_ns);
    if monotonic_ns() < wake {
        sleep_until(wake);
    }
    while monotonic_ns() < deadline_ns {
        std::hint::spin_loop();
    }
}

/// A periodic schedule of absolute deadlines `start_ns + k * period_ns`.
///
/// Deadlines advance by whole periods from the start, never from "now", so lateness in
/// one cycle does not shift later ones. Being late is visible through
/// [`PeriodicClock::periods_behind`]; whether to skip the missed deadlines (and count an
/// overrun) or to run them back-to-back is the caller's decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeriodicClock {
    start_ns: u64,
    period_ns: u64,
    index: u64,
}

impl PeriodicClock {
    /// A schedule whose first deadline is `start_ns`. Panics if `period_ns` is 0.
    pub fn new(start_ns: u64, period_ns: u64) -> Self {
        assert!(period_ns > 0, "period must be positive");
        Self {
            start_ns,
            period_ns,
            index: 0,
        }
    }

    /// A schedule whose first deadline is one period from now.
    pub fn starting_now(period_ns: u64) -> Self {
        Self::new(monotonic_ns() + period_ns, period_ns)
    }

    /// First deadline of the schedule.
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }

    /// Period in nanoseconds.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Number of periods advanced since the start (the index of the current deadline).
    pub fn index(&self) -> u64 {
        self.index
    }

    /// The current (next to wait for) deadline.
    pub fn deadline(&self) -> u64 {
        self.start_ns + self.index * self.period_ns
    }

    /// Moves to the following deadline and returns it.
    pub fn advance(&mut self) -> u64 {
        self.index += 1;
        self.deadline()
    }

    /// How many deadlines, starting with the current one, are already strictly in the past
    /// at `now_ns`. 0 means we are on time.
    pub fn periods_behind(&self, now_ns: u64) -> u64 {
        let d = self.deadline();
        if now_ns <= d {
            0
        } else {
            (now_ns - d - 1) / self.period_ns + 1
        }
    }

    /// Skips every deadline already in the past at `now_ns` and returns how many were skipped,
    /// so the caller can add them to its overrun counter.
    pub fn skip_missed(&mut self, now_ns: u64) -> u64 {
        let n = self.periods_behind(now_ns);
        self.index += n;
        n
    }

    /// Sleeps until the current deadline and returns its value.
    pub fn sleep(&self) -> u64 {
        let d = self.deadline();
        sleep_until(d);
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_does_not_go_backwards() {
        let mut last = monotonic_ns();
        for _ in 0..10_000 {
            let now = monotonic_ns();
            assert!(now >= last);
            last = now;
        }
    }

    #[test]
    fn sleep_until_reaches_the_deadline() {
        let deadline = monotonic_ns() + 2_000_000;
        sleep_until(deadline);
        assert!(monotonic_ns() >= deadline);
    }

    #[test]
    fn sleep_until_past_returns() {
        sleep_until(0);
        sleep_until(monotonic_ns() - 1);
    }

    #[test]
    fn spin_reaches_the_deadline() {
        let deadline = monotonic_ns() + 1_000_000;
        sleep_until_spin(deadline, 50_000);
        assert!(monotonic_ns() >= deadline);
        // spin longer than the whole wait: pure busy-wait path
        let deadline = monotonic_ns() + 100_000;
        sleep_until_spin(deadline, u64::MAX);
        assert!(monotonic_ns() >= deadline);
    }

    #[test]
    fn periodic_clock_counts_whole_periods() {
        let mut c = PeriodicClock::new(1_000, 100);
        assert_eq!(c.deadline(), 1_000);
        assert_eq!(c.periods_behind(999), 0);
        assert_eq!(c.periods_behind(1_000), 0);
        assert_eq!(c.periods_behind(1_001), 1);
        assert_eq!(c.periods_behind(1_100), 1);
        assert_eq!(c.periods_behind(1_101), 2);
        assert_eq!(c.advance(), 1_100);
        assert_eq!(c.skip_missed(1_350), 3);
        assert_eq!(c.deadline(), 1_400);
        assert_eq!(c.index(), 4);
        assert_eq!(c.skip_missed(1_400), 0);
    }
}
