//! The output limits every controller accepts, written once.
use serde::{Deserialize, Serialize};

use crate::error::ParamError;
use crate::safety::Limits;

/// `output_min`, `output_max` and `slew_limit`, written beside a controller's own keys.
/// A controller spec embeds it flattened, so an experiment file keeps the keys at the
/// `[controller]` level.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OutputLimits {
    /// Lower output limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_min: Option<f64>,
    /// Upper output limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_max: Option<f64>,
    /// Largest output change per second.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slew_limit: Option<f64>,
}

impl OutputLimits {
    /// No limit at all.
    pub const NONE: Self = Self {
        output_min: None,
        output_max: None,
        slew_limit: None,
    };

    /// The validated limits.
    pub fn build(&self) -> Result<Limits, ParamError> {
        Limits::new(self.output_min, self.output_max, self.slew_limit)
    }
}
