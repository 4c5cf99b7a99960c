//! Edardar chapter 5: the two-degree-of-freedom H∞ controller of Fig. 5.4,
//! `u_d = K_ff y_r + K_fb (y_r − y)` (5.6), with `K_fb` of (5.10) and `K_ff = 1`
//! (section 5.3), followed by the nominal hysteresis inverse (section 5.4: the loop with
//! the inverse tracks better). A preset of [`crate::tf_controller`].
//!
//! `K_fb(0) = 1.62e6/4.1e4 ≈ 39.5`: despite section 5.7's wording, (5.10) has no pole
//! at or near 0 (its poles are −188 ± 75.2j rad/s), so a constant reference leaves an error
//! of about `1/(1 + 39.5)` of its size after the inverse; low-frequency tracking is weak.

use crate::error::ParamError;
use crate::hysteresis::PiInverse;
use crate::linear::ContinuousSs;
use crate::tf_controller::{Discretisation, Domain, LinearController, LinearParams, LinearSystem};

/// Numerator of `K_fb(s)` (5.10), descending powers of `s`.
pub const K_FB_NUM: [f64; 2] = [2700.0, 1.62e6];
/// Denominator of `K_fb(s)` (5.10).
pub const K_FB_DEN: [f64; 3] = [1.0, 376.0, 4.1e4];
/// The feedforward gain of section 5.3.
pub const K_FF: f64 = 1.0;

/// `K_fb(s)` in continuous time.
pub fn k_fb() -> ContinuousSs {
    ContinuousSs::from_tf(&K_FB_NUM, &K_FB_DEN).expect("preset coefficients are valid")
}

/// The paper's controller at sample period `ts`, Tustin-discretised, with `inverse`.
pub fn controller(ts: f64, inverse: Option<PiInverse>) -> Result<LinearController, ParamError> {
    let system = LinearSystem::TransferFunction {
        num: &K_FB_NUM,
        den: &K_FB_DEN,
    };
    let domain = Domain::Continuous {
        discretisation: Discretisation::Tustin,
        prewarp_hz: None,
    };
    let params = LinearParams::new(&system, domain, K_FF, ts)?;
    Ok(LinearController::new("h-infinity", params, inverse))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{nano_op65, nano_op65_hysteresis, NanoOp65Options};
    use crate::{Controller, CycleInput, Plant};
    use std::f64::consts::PI;

    #[test]
    fn dc_gain_is_only_about_forty() {
        let dc = k_fb().dc_gain().unwrap();
        assert!((dc - 1.62e6 / 4.1e4).abs() < 1e-12);
        assert!((dc - 39.512).abs() < 1e-3, "{dc}");
        let c = controller(2e-5, None).unwrap();
        let dd = c.params().discrete().dc_gain().unwrap();
        assert!((dd / dc - 1.0).abs() < 1e-9, "{dd}");
    }

    #[test]
    fn discrete_matches_continuous_far_below_nyquist() {
        let cont = k_fb();
        for ts in [2e-5, 1e-4] {
            let c = controller(ts, None).unwrap();
            let nyquist = 0.5 / ts;
            for f in [1.0, 10.0, 50.0, 100.0, 250.0] {
                assert!(f < nyquist / 10.0);
                let w = 2.0 * PI * f;
                let hc = cont.frequency_response(w).unwrap();
                let hd = c.params().discrete().frequency_response(w).unwrap();
                let err = (hd - hc).norm() / hc.norm();
                println!("ts={ts} f={f} Hz: relative error {err:.2e}");
                assert!(err < 0.01, "ts={ts} f={f}: {hd} vs {hc} ({err:e})");
            }
        }
    }

    #[test]
    fn constant_reference_leaves_the_predicted_error() {
        // Nominal plant and inverse: Γ∘Γ^{-1} is the identity, G(0) = 1, so the loop
        // settles at y = (K_ff + K_fb(0))/(1 + K_fb(0)) r = r: with K_ff = 1 the error
        // vanishes; with K_ff = 0 it is r/(1 + 39.5).
        let ts = 2e-5;
        for (kff, want) in [(1.0, 0.0), (0.0, 1.0 / (1.0 + 1.62e6 / 4.1e4))] {
            let mut plant = nano_op65(&NanoOp65Options::default(), ts).unwrap();
            let inv = PiInverse::new(&nano_op65_hysteresis(Default::default()));
            let mut c = controller(ts, Some(inv)).unwrap();
            c.retune(c.params().with_feedforward_gain(kff).unwrap())
                .unwrap();
            let r = 10.0;
            for _ in 0..50_000 {
                let y = plant.measure();
                let u = c.step(&CycleInput {
                    r,
                    y,
                    ..Default::default()
                });
                plant.step(u);
            }
            let e = (r - plant.true_output()) / r;
            assert!((e - want).abs() < 1e-4, "K_ff={kff}: {e} vs {want}");
        }
    }
}
