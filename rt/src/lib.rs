//! Real-time primitives shared by `hil-daemon` and `hil-jitter`.
//!
//! The cycle-side pieces ([`clock`], [`hist::LatencyHistogram::record`]) never allocate,
//! lock or do I/O; the setup-side pieces ([`setup`], writers/parsers, [`cyclictest`]) may.
#![deny(missing_docs)]

pub mod clock;
pub mod cyclictest;
pub mod hist;
pub mod setup;
pub mod shutdown;
pub mod wake;
pub mod wakeup;

pub use clock::{monotonic_ns, sleep_until, sleep_until_spin, PeriodicClock};
pub use hist::{LatencyHistogram, Percentiles};
pub use setup::{
    apply_current_thread, leave_rt_core, probe, set_current_thread_fifo, MissingPrivilege,
    RtApplied, RtRequest, RtSetupError,
};
pub use wake::{calibrate_timer, wait_until, TimerCalibration, WakeMode, WakePlan};
