//! Rate-independent hysteresis: the play operator, the Prandtl–Ishlinskii (PI) operator
//! built from weighted plays, its analytic inverse, and the loop segments and
//! inversion-error bounds of Edardar chapter 2 ([`bounds`]).

pub mod bounds;
mod play;
mod prandtl_ishlinskii;

pub use play::{Play, ThresholdConvention};
pub use prandtl_ishlinskii::{PiInverse, PiOperator};

/// Identified PI model of the Nano-OP65 nanopositioner (Edardar, sections 3.4 and 4.5).
pub mod nano_op65 {
    /// Play thresholds, V (input side).
    pub const THRESHOLDS: [f64; 5] = [0.0, 0.63, 1.27, 2.54, 4.45];
    /// Play weights, µm/V.
    pub const WEIGHTS: [f64; 5] = [5.88, 1.58, 0.47, 0.98, 0.4];
    /// The weight perturbation of the dissertation's robustness simulations, µm/V,
    /// added to every plant weight.
    pub const WEIGHT_PERTURBATION: f64 = 0.15;
}
