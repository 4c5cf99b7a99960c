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
pub mod mat;
pub mod npy;
#[cfg(feature = "parquet")]
pub mod parquet;
pub mod record;
pub mod session;

pub use error::RecorderError;

/// Serde for an `f64` that may be non-finite (a metric that was not measured, a CPU time
/// the kernel would not give): written as JSON `null`, read back from `null` as NaN.
/// JSON has no NaN or infinity, and a field written as `null` must still read back, so
/// a summary always parses.
pub mod finite_or_null {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Writes a finite value as a number, any other as `null`.
    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    /// Reads a number, or `null` as NaN.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}
pub use manifest::{HostFacts, Manifest, StartTime, MANIFEST_FILE};
pub use npy::{read_npy, read_signals, NpyWriter, Signals, NPY_HEADER_BYTES};
pub use record::{Record, COLUMNS, RECORD_BYTES};
pub use session::{
    FailureHook, Pacer, Recording, RecordingOptions, RecordingStats, CSV_FILE, NPY_FILE,
    SIGNALS_FILE,
};
