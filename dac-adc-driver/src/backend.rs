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
    /// A serial reply could not be opened (framing, CRC, layout). Kept apart from
    /// [`BackendError::Protocol`] so the loop builds no message string.
    #[error("bad reply from the board: {0}")]
    Frame(crate::protocol::DecodeError),
    /// The board answered but refused the command (`BOARD_*` status bits).
    #[error("the board refused the command (status 0x{status:04x})")]
    Refused {
        /// The board's status word.
        status: u16,
    },
    /// The device went away (hung up, unplugged) now or earlier; it is reopened at the
    /// next experiment. A static text, so the loop allocates nothing.
    #[error("device lost: {0}; reopened at the next experiment")]
    Gone(&'static str),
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

    /// Reads `inputs` with the outputs held at `held` (what the last [`Backend::cycle`]
    /// wrote). The daemon samples at the deadline and actuates after its controller step,
    /// so the driver needs a read that applies nothing new; a card without the distinction
    /// rewrites the held values, which a DAC ignores.
    fn sample(&mut self, held: &[f64], inputs: &mut [f64]) -> Result<CycleStamp, BackendError> {
        self.cycle(held, inputs)
    }

    /// Prepares an experiment of `period_ns` (`seed` is for emulated cards); reopens a
    /// device lost by an earlier fault. Not called inside the loop.
    fn begin(&mut self, _period_ns: u64, _seed: u64) -> Result<(), BackendError> {
        Ok(())
    }

    /// Events the card reported since the last call that are not errors of a call: `STATUS_*`
    /// bits of the contract (a board's own clamp or watchdog) and faults it counted on its
    /// own (a discarded stale or duplicate reply).
    fn take_events(&mut self) -> BackendEvents {
        BackendEvents::default()
    }
}

/// See [`Backend::take_events`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BackendEvents {
    /// `shm_schema::STATUS_*` bits to report.
    pub status: u32,
    /// Faults to add to the driver's count.
    pub faults: u64,
}
