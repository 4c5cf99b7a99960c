//! Why a record could not be identified.
use thiserror::Error;

/// A record or request that cannot give the model asked for. Each message says what is
/// missing, so the experiment can be changed rather than the fit trusted.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum IdentifyError {
    /// Fewer samples than the fit needs.
    #[error("identify: the record has {samples} samples; {what} needs at least {need}")]
    TooShort {
        /// Samples given.
        samples: usize,
        /// Samples needed.
        need: usize,
        /// What needs them.
        what: &'static str,
    },
    /// Input and output columns differ in length.
    #[error("identify: input has {input} samples, output {output}")]
    Mismatch {
        /// Input samples.
        input: usize,
        /// Output samples.
        output: usize,
    },
    /// A sample is NaN or infinite.
    #[error("identify: {column}[{index}] is {value}, not a finite number")]
    NotFinite {
        /// `input` or `output`.
        column: &'static str,
        /// Where.
        index: usize,
        /// What.
        value: f64,
    },
    /// The input reached its limit, so the record shows the clamp, not the stage.
    #[error("identify: the input sits at its limit {limit} for {samples} samples; the record is saturated (lower the amplitude or widen the limits)")]
    SaturatedInput {
        /// The limit hit.
        limit: f64,
        /// Samples at it.
        samples: usize,
    },
    /// The output stays at one extreme value: the sensor or ADC clipped.
    #[error("identify: the output is flat at its {which} {value} for {samples} samples; the sensor or ADC is saturated")]
    SaturatedOutput {
        /// `maximum` or `minimum`.
        which: &'static str,
        /// The value.
        value: f64,
        /// Samples at it.
        samples: usize,
    },
    /// A monotonic input shows no loop.
    #[error("identify: the record has no input reversals; a quasi-static loop needs at least one")]
    NoReversals,
    /// A play wider than every swing of the input never moves, so its weight is unknown.
    #[error("identify: thresholds[{index}] = {threshold} is wider than the largest input swing ({swing}); its weight cannot be identified: give narrower thresholds or a larger excitation")]
    ThresholdNotExcited {
        /// Which play.
        index: usize,
        /// Its threshold.
        threshold: f64,
        /// The largest swing between reversals.
        swing: f64,
    },
    /// Bad thresholds or options.
    #[error("identify: {field}: {reason}")]
    Invalid {
        /// The option.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The fit's first weight came out zero: the model would not be invertible.
    #[error("identify: the fitted initial slope w0 is {w0}; the model is not invertible (is the output connected, and rising with the input?)")]
    NotInvertible {
        /// The fitted first weight.
        w0: f64,
    },
    /// The frequency response has too few usable points.
    #[error("identify: {what}: {have} usable frequency points, at least {need} needed{why}")]
    TooFewPoints {
        /// What needs them.
        what: &'static str,
        /// Points usable.
        have: usize,
        /// Needed.
        need: usize,
        /// Why points were dropped, if any were.
        why: String,
    },
    /// The excitation has no energy where it was to be measured.
    #[error("identify: the input has no energy at {frequency} Hz (amplitude {amplitude}); nothing to measure there")]
    NoExcitation {
        /// Frequency, Hz.
        frequency: f64,
        /// The input's amplitude there.
        amplitude: f64,
    },
    /// The least-squares problem is singular.
    #[error("identify: {0}")]
    Singular(String),
}
