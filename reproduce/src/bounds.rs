//! Edardar section 2.6's example: the two inversion-error bounds for the Nano-OP65 model
//! with every weight perturbed by `Δw_max = 0.15`, the desired output
//! `u_d = 25(1 + sin ωt)` µm, against the printed numbers.

use hil_control::hysteresis::bounds::{
    slope_intercept_bound, weight_threshold_bound, InversionBound, SegmentUncertainty,
};
use hil_control::hysteresis::nano_op65::WEIGHT_PERTURBATION;
use hil_control::hysteresis::{PiInverse, ThresholdConvention};
use hil_control::plant::nano_op65_hysteresis;

/// Largest `|u_d|` of the example, µm.
pub const UD_MAX: f64 = 50.0;
/// The input scale of section 2.6 (slopes quoted per µm of input): `1.057/9.31`.
pub const INPUT_SCALE: f64 = 1.057 / 9.31;

/// Our numbers for the example in one threshold reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundsExample {
    /// Segment statistics of the slope–intercept method (slopes in µm/µm).
    pub segments: SegmentUncertainty,
    /// (2.12) with (2.11).
    pub slope_intercept: InversionBound,
    /// (2.26).
    pub weight_threshold: InversionBound,
    /// max |d| of the perturbed cascade, µm (printed 3.7, Fig. 2.13).
    pub max_inversion_error: f64,
}

/// Runs the example.
pub fn example(convention: ThresholdConvention) -> BoundsExample {
    let nominal = nano_op65_hysteresis(convention);
    let plant = nominal
        .perturbed(WEIGHT_PERTURBATION)
        .expect("perturbed weights stay valid");
    let mut inv = PiInverse::new(&nominal);
    let mut p = plant.clone();
    let (mut v_min, mut v_max, mut d_max) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
    let n = 4000;
    for k in 0..3 * n {
        let ud = 25.0 * (1.0 + (2.0 * std::f64::consts::PI * k as f64 / n as f64).sin());
        let v = inv.apply(ud);
        let u = p.apply(v);
        if k >= n {
            v_min = v_min.min(v);
            v_max = v_max.max(v);
            d_max = d_max.max((ud - u).abs());
        }
    }
    let (segments, slope_intercept) =
        slope_intercept_bound(&nominal, &plant, v_min, v_max, INPUT_SCALE);
    BoundsExample {
        segments,
        slope_intercept,
        weight_threshold: weight_threshold_bound(&nominal, WEIGHT_PERTURBATION),
        max_inversion_error: d_max,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_hold_and_slope_intercept_is_the_tighter() {
        for conv in [
            ThresholdConvention::FullWidth,
            ThresholdConvention::HalfWidth,
        ] {
            let e = example(conv);
            println!("{conv:?}: {e:#?}");
            let si = e.slope_intercept.at(UD_MAX);
            let wt = e.weight_threshold.at(UD_MAX);
            assert!(e.max_inversion_error < si && si < wt, "{e:?}");
            assert!((e.segments.m_min - 0.668).abs() < 1e-3);
        }
        // Printed: Δm_max = 0.08 (ours 5 · 0.15 · 1.057/9.31 = 0.085), |e|max = 3.7 µm.
        let e = example(ThresholdConvention::FullWidth);
        assert!((e.segments.dm_max - 0.085).abs() < 1e-3);
        assert!((e.max_inversion_error / 3.7 - 1.0).abs() < 0.05);
    }
}
