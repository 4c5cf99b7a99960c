//! `hil-jitter`: how good is this machine, and how good is the loop running on it?
//!
//! - [`bench`]: the whole benchmark in one run, as ratios against cyclictest and iceoryx2;
//! - [`timer`]: cyclictest's measurement, made with the daemon's own real-time primitives;
//! - [`compare`]: `timer` and cyclictest back to back on one core and priority;
//! - [`ipc`]: round trips of the real payloads over iceoryx2 between two pinned processes;
//! - [`live`]: a running daemon's timing, from its telemetry, once a second;
//! - [`report`]: percentile tables (and [`plots`]) from any of the files these and the
//!   daemon and cyclictest write.
#![deny(missing_docs)]

pub mod app;
pub mod bench;
pub mod compare;
pub mod ipc;
pub mod live;
pub mod output;
pub mod plots;
pub mod report;
pub mod timer;
