//! What a card must do for the driver: one combined write-then-read per cycle, and a way to
//! force the outputs safe. Physical scaling (V → µm) and clamping live above this trait, so
//! a backend only ever sees volts at its connector.

/// How many channels a backend drives and reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChannelCounts {
    /// Analog outputs (to the amplifier).
    pub outputs: usize,
    /// Analog inputs (from the position sensor).
    pub inputs: usize,
}

/// When the card saw the cycle, as far as it can tell.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CycleStamp {
    /// CLOCK_MONOTONIC nanoseconds at which the inputs were sampled (the driver's best
    /// estimate: a comedi GTOD instruction, or the time the serial reply arrived).
    pub sampled_ns: u64,
    /// The card's own cycle counter, where it has one (serial boards); 0 otherwise.
    pub card_cycle: u64,
}

/// Why a backend call failed. Every variant ends with the driver driving outputs safe.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// The device could not be opened or configured.
    #[error("cannot open {device}: {reason}")]
    Open {
        /// Device path or name.
        device: String,
        /// What went wrong, for the operator.
        reason: String,
    },
    /// A reading was outside the input range (the card saturated or returned NaN).
    #[error("input channel {channel} out of range")]
    OutOfRange {
        /// Index into the backend's input list.
        channel: usize,
    },
    /// No reply within the cycle's budget (a missed sample, never retried in the loop).
    #[error("no reply from the card within {budget_us} µs")]
    Timeout {
        /// The budget that passed.
        budget_us: u64,
    },
    /// A reply arrived but was malformed (bad CRC, framing, sequence).
    #[error("bad reply from the card: {0}")]
    Protocol(String),
    /// The device failed (I/O error, unplugged).
    #[error("device error: {0}")]
    Device(String),
}

/// One kind of card. `cycle` must not allocate: it runs once per sample period.
pub trait Backend {
    /// A short name for status and logs, e.g. `comedi:/dev/comedi0` or `serial:/dev/ttyACM0`.
    fn name(&self) -> &str;

    /// The channels this backend was configured with.
    fn channels(&self) -> ChannelCounts;

    /// Writes `outputs` (volts, already clamped to the configured range) and then reads
    /// `inputs` (volts), as one operation where the card allows it.
    fn cycle(&mut self, outputs: &[f64], inputs: &mut [f64]) -> Result<CycleStamp, BackendError>;

    /// Writes the configured safe values to every output, bypassing any cycle state. Called
    /// at start, on exit, on signals, on watchdog expiry and after any fault.
    fn write_safe(&mut self) -> Result<(), BackendError>;
}
