//! The play (backlash) operator, eq. (2.14).

use serde::{Deserialize, Serialize};

/// How a printed threshold `r` maps to the play's half-width.
///
/// Eq. (2.14) literally reads `max(v - r, min(v + r, z))`, i.e. `r` is the half-width.
/// The slopes and intercepts quoted in chapter 3 of the dissertation are only matched when
/// `r` is the play's full width, so both readings are supported.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ThresholdConvention {
    /// `r` is the half-width: `H = max(v - r, min(v + r, z))` (eq. 2.14 as printed).
    HalfWidth,
    /// `r` is the full width: `H = max(v - r/2, min(v + r/2, z))`.
    #[default]
    FullWidth,
}

impl ThresholdConvention {
    /// Half-width of the play for the printed threshold `r`.
    pub fn half_width(self, r: f64) -> f64 {
        match self {
            Self::HalfWidth => r,
            Self::FullWidth => 0.5 * r,
        }
    }
}

/// One play operator with its state (its last output).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Play {
    half_width: f64,
    state: f64,
}

impl Play {
    /// A play of the given half-width and initial output `z0`.
    pub fn new(half_width: f64, z0: f64) -> Self {
        Self {
            half_width,
            state: z0,
        }
    }

    /// Applies input `v`, advancing and returning the output.
    #[inline]
    pub fn apply(&mut self, v: f64) -> f64 {
        self.state = play(self.half_width, v, self.state);
        self.state
    }

    /// The current output.
    pub fn output(&self) -> f64 {
        self.state
    }

    /// The half-width.
    pub fn half_width(&self) -> f64 {
        self.half_width
    }
}

/// The play update `max(v - h, min(v + h, z))` for half-width `h`.
#[inline]
pub(crate) fn play(h: f64, v: f64, z: f64) -> f64 {
    (v - h).max((v + h).min(z))
}
