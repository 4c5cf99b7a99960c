//! Reference specifications: the `[reference]` table of an experiment file.
use serde::{Deserialize, Serialize};

use crate::error::ParamError;
use crate::reference::{Reference, SineComponent, Waveform};

/// One component of a `sum-of-sines` reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SineComponentSpec {
    /// Amplitude (peak).
    pub amplitude: f64,
    /// Frequency, Hz.
    pub frequency: f64,
    /// Phase, rad.
    #[serde(default)]
    pub phase: f64,
}

/// A reference trajectory. Phases are in radians of the waveform's period.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ReferenceSpec {
    /// `offset + amplitude sin(2π f t + phase)`.
    Sine {
        /// Amplitude (peak).
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
        /// Phase, rad.
        #[serde(default)]
        phase: f64,
    },
    /// `offset + Σ a_i sin(2π f_i t + φ_i)`.
    SumOfSines {
        /// The sines.
        components: Vec<SineComponentSpec>,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
    /// Triangle with the sine's peaks and zero crossings.
    Triangle {
        /// Amplitude (peak).
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
        /// Phase, rad.
        #[serde(default)]
        phase: f64,
    },
    /// Rising ramp from `offset - amplitude` to `offset + amplitude`.
    Sawtooth {
        /// Amplitude (peak).
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
        /// Phase, rad.
        #[serde(default)]
        phase: f64,
    },
    /// A constant.
    Constant {
        /// The value.
        value: f64,
    },
}

impl ReferenceSpec {
    /// Builds the validated reference.
    pub fn build(&self) -> Result<Reference, ParamError> {
        let r = match self {
            Self::Sine {
                amplitude,
                frequency,
                offset,
                phase,
            } => Reference::new(Waveform::Sine, *amplitude, *frequency, *offset, *phase),
            Self::Triangle {
                amplitude,
                frequency,
                offset,
                phase,
            } => Reference::new(Waveform::Triangle, *amplitude, *frequency, *offset, *phase),
            Self::Sawtooth {
                amplitude,
                frequency,
                offset,
                phase,
            } => Reference::new(Waveform::Sawtooth, *amplitude, *frequency, *offset, *phase),
            Self::SumOfSines { components, offset } => {
                let cs = components
                    .iter()
                    .map(|c| SineComponent {
                        amplitude: c.amplitude,
                        frequency: c.frequency,
                        phase: c.phase,
                    })
                    .collect();
                Reference::new(Waveform::SumOfSines(cs), 0.0, 0.0, *offset, 0.0)
            }
            Self::Constant { value } => {
                crate::error::finite("value", *value)?;
                Reference::constant(*value)
            }
        };
        r.map_err(|e| e.within("reference"))
    }
}
