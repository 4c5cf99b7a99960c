//! Lossless recording of piezo-hil telemetry, off the real-time thread.
//!
//! The daemon's cycle publishes one `Telemetry` record per cycle over iceoryx2 and never
//! waits; a [`Recording`] (a normal-priority thread on another core) drains the
//! subscriber's queue into `telemetry.npy` (NumPy, structured dtype) and
//! `telemetry.csv`, counts every lost record by its sequence number, and at the end the
//! daemon writes [`Manifest`] beside `summary.json`. [`read_npy`] serves
//! the report.
#![deny(missing_docs)]

pub mod csv;
pub mod disk;
mod error;
pub mod manifest;
pub mod npy;
pub mod record;
pub mod session;

pub use error::RecorderError;
pub use manifest::{Manifest, StartTime, MANIFEST_FILE};
pub use npy::{read_npy, NpyWriter, NPY_HEADER_BYTES};
pub use record::{Record, COLUMNS, RECORD_BYTES};
pub use session::{Pacer, Recording, RecordingOptions, RecordingStats, CSV_FILE, NPY_FILE};
