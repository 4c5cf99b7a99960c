//! One record per cycle from the daemon, for recorders and live views, sent in batches of
//! [`TELEMETRY_BATCH`] so a 100 kHz loop costs its subscribers a thousand receives a
//! second, not a hundred thousand. The daemon publishes without waiting for anyone: a
//! subscriber that falls behind loses batches, and the gaps in [`Header::seq`] make every
//! lost record visible.
use iceoryx2::prelude::ZeroCopySend;

use crate::Header;

/// Telemetry flag: the sample of this cycle did not arrive in time (fallback applied).
pub const TELEMETRY_MISSED_SAMPLE: u32 = 1 << 0;
/// Telemetry flag: this cycle started after its deadline had passed by a whole period.
pub const TELEMETRY_OVERRUN: u32 = 1 << 1;
/// Telemetry flag: the controller output was limited (saturation or rate limit).
pub const TELEMETRY_LIMITED: u32 = 1 << 2;
/// Telemetry flag: the loop is in its safe state.
pub const TELEMETRY_SAFE: u32 = 1 << 3;
/// Telemetry flag: a change of a controller or reference parameter took effect at this
/// cycle (the run's summary and manifest say which).
pub const TELEMETRY_RETUNED: u32 = 1 << 4;

/// One control cycle.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("piezo_hil::Telemetry.v4")]
#[repr(C)]
pub struct Telemetry {
    /// `seq` is the cycle number, `t_ref_ns` its deadline.
    pub header: Header,
    /// Experiment time of the cycle, s.
    pub t: f64,
    /// Reference.
    pub r: f64,
    /// Measured output.
    pub y: f64,
    /// Actuator command sent.
    pub u: f64,
    /// Tracking error r − y.
    pub e: f64,
    /// Wake-up latency: actual − scheduled start of the cycle, ns.
    pub wake_latency_ns: u64,
    /// Exchange round trip: sample request sent → sample received, ns.
    pub exchange_ns: u64,
    /// Controller compute time, ns.
    pub compute_ns: u64,
    /// Sample-to-actuation latency: sample taken by the I/O process → actuation sent, ns.
    pub sample_to_actuation_ns: u64,
    /// Overruns so far in this experiment.
    pub overruns: u64,
    /// Missed samples so far in this experiment.
    pub missed_samples: u64,
    /// `TELEMETRY_*` bits.
    pub flags: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The experiment's `[recording] signals`, in their order (the rest NaN).
    pub signals: [f64; MAX_SIGNALS],
}

/// How many extra signals a run may record per cycle.
pub const MAX_SIGNALS: usize = 4;

impl Telemetry {
    /// A record with `header` and every value zero.
    pub const fn new(header: Header) -> Self {
        Self {
            header,
            t: 0.0,
            r: 0.0,
            y: 0.0,
            u: 0.0,
            e: 0.0,
            wake_latency_ns: 0,
            exchange_ns: 0,
            compute_ns: 0,
            sample_to_actuation_ns: 0,
            overruns: 0,
            missed_samples: 0,
            flags: 0,
            reserved: 0,
            signals: [f64::NAN; MAX_SIGNALS],
        }
    }
}

/// Records per [`TelemetryBatch`].
pub const TELEMETRY_BATCH: usize = 128;

/// Consecutive cycles' records, oldest first; only the first `len` are valid.
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[type_name("piezo_hil::TelemetryBatch.v4")]
#[repr(C)]
pub struct TelemetryBatch {
    /// Valid records, 1..=[`TELEMETRY_BATCH`].
    pub len: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The records.
    pub records: [Telemetry; TELEMETRY_BATCH],
}

impl TelemetryBatch {
    /// An empty batch.
    pub const fn new() -> Self {
        Self {
            len: 0,
            reserved: 0,
            records: [Telemetry::new(Header::new(0, 0, 0)); TELEMETRY_BATCH],
        }
    }

    /// The valid records (a corrupt `len` is cut to the array).
    pub fn records(&self) -> &[Telemetry] {
        &self.records[..(self.len as usize).min(TELEMETRY_BATCH)]
    }
}

impl Default for TelemetryBatch {
    fn default() -> Self {
        Self::new()
    }
}
