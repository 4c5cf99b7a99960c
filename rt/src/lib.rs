//! Real-time setup and clocks shared by `hil-daemon`, the I/O peers and `hil-jitter`:
//! memory locking, SCHED_FIFO and pinning, absolute-deadline sleeps, and the wait plan
//! (sleep, then spin) chosen from a short measurement of this machine's timer.
//!
//! The cycle-side pieces ([`clock`], [`wait_until`]) never allocate, lock or do I/O; the
//! setup-side pieces ([`setup`], [`wake::calibrate_timer`]) may. Latency histograms live in
//! `hil-latency`.
#![deny(missing_docs)]

pub mod clock;
pub mod setup;
pub mod shutdown;
pub mod wake;
pub mod wakeup;

pub use clock::{monotonic_ns, sleep_until, sleep_until_spin, PeriodicClock};
pub use setup::{
    apply_current_thread, leave_rt_core, probe, set_current_thread_fifo, MissingPrivilege,
    RtApplied, RtRequest, RtSetupError,
};
pub use wake::{calibrate_timer, wait_until, TimerCalibration, WakeMode, WakePlan};
