//! The Prandtl–Ishlinskii operator, eq. (2.13), and its analytic inverse, eq. (2.29).

use super::play::{play, ThresholdConvention};
use crate::error::{finite, ParamError};

/// A PI operator `u = Σ w_i H_{r_i}[v]` with its play states.
///
/// Thresholds are kept as printed; the convention decides the play half-widths. Storage is
/// allocated at construction, so [`PiOperator::apply`] never allocates.
#[derive(Clone, Debug, PartialEq)]
pub struct PiOperator {
    thresholds: Vec<f64>,
    weights: Vec<f64>,
    half_widths: Vec<f64>,
    convention: ThresholdConvention,
    initial: Vec<f64>,
    state: Vec<f64>,
}

impl PiOperator {
    /// A PI operator with zero initial play states.
    ///
    /// Thresholds must be finite, start at 0 and strictly increase; `w0 > 0`, the other
    /// weights `>= 0` (so the operator is invertible, section 2.4).
    pub fn new(
        thresholds: &[f64],
        weights: &[f64],
        convention: ThresholdConvention,
    ) -> Result<Self, ParamError> {
        validate_thresholds(thresholds)?;
        if weights.len() != thresholds.len() {
            return Err(ParamError::new(
                "weights",
                format!(
                    "must have one weight per threshold ({}), got {}",
                    thresholds.len(),
                    weights.len()
                ),
            ));
        }
        for (i, &w) in weights.iter().enumerate() {
            let ok = w.is_finite() && if i == 0 { w > 0.0 } else { w >= 0.0 };
            if !ok {
                let bound = if i == 0 { "> 0" } else { ">= 0" };
                return Err(ParamError::new(
                    format!("weights[{i}]"),
                    format!("must be finite and {bound}, got {w}"),
                ));
            }
        }
        Ok(Self::unchecked(thresholds, weights, convention))
    }

    /// Builds without checking weight signs (the inverse has negative weights).
    fn unchecked(thresholds: &[f64], weights: &[f64], convention: ThresholdConvention) -> Self {
        let n = thresholds.len();
        Self {
            thresholds: thresholds.to_vec(),
            weights: weights.to_vec(),
            half_widths: thresholds
                .iter()
                .map(|&r| convention.half_width(r))
                .collect(),
            convention,
            initial: vec![0.0; n],
            state: vec![0.0; n],
        }
    }

    /// Sets the initial play states (also the current ones).
    pub fn with_initial_state(mut self, z0: &[f64]) -> Result<Self, ParamError> {
        if z0.len() != self.state.len() {
            return Err(ParamError::new(
                "initial_state",
                format!("must have {} entries, got {}", self.state.len(), z0.len()),
            ));
        }
        for (i, &z) in z0.iter().enumerate() {
            finite(&format!("initial_state[{i}]"), z)?;
        }
        self.initial.copy_from_slice(z0);
        self.state.copy_from_slice(z0);
        Ok(self)
    }

    /// Applies input `v`, advancing the play states, and returns the output `u`.
    #[inline]
    pub fn apply(&mut self, v: f64) -> f64 {
        let mut u = 0.0;
        for ((z, &h), &w) in self
            .state
            .iter_mut()
            .zip(&self.half_widths)
            .zip(&self.weights)
        {
            *z = play(h, v, *z);
            u += w * *z;
        }
        u
    }

    /// The output for the current play states.
    pub fn output(&self) -> f64 {
        self.state
            .iter()
            .zip(&self.weights)
            .map(|(z, w)| z * w)
            .sum()
    }

    /// Returns the play states to their initial values.
    pub fn reset(&mut self) {
        self.state.copy_from_slice(&self.initial);
    }

    /// The current play states.
    pub fn state(&self) -> &[f64] {
        &self.state
    }

    /// Thresholds as given (interpreted through [`PiOperator::convention`]).
    pub fn thresholds(&self) -> &[f64] {
        &self.thresholds
    }

    /// Play weights.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// Play half-widths actually used.
    pub fn half_widths(&self) -> &[f64] {
        &self.half_widths
    }

    /// The threshold convention.
    pub fn convention(&self) -> ThresholdConvention {
        self.convention
    }

    /// Number of plays.
    pub fn len(&self) -> usize {
        self.state.len()
    }

    /// Always false: construction rejects empty operators.
    pub fn is_empty(&self) -> bool {
        self.state.is_empty()
    }

    /// The same operator with `delta` added to every weight (a model error).
    pub fn perturbed(&self, delta: f64) -> Result<Self, ParamError> {
        let w: Vec<f64> = self.weights.iter().map(|w| w + delta).collect();
        Self::new(&self.thresholds, &w, self.convention)?.with_initial_state(&self.initial)
    }
}

/// The analytic inverse of a [`PiOperator`]: another PI operator with weights from
/// eq. (2.29) and thresholds `r_inv,i = Σ_{j<=i} w_j (r_i - r_j)`, in the same convention.
///
/// Its play states are set consistently with the forward operator's current states, so
/// `forward.apply(inverse.apply(u)) == u` from the first sample on.
#[derive(Clone, Debug, PartialEq)]
pub struct PiInverse {
    op: PiOperator,
}

impl PiInverse {
    /// The inverse of `forward` in its current state.
    pub fn new(forward: &PiOperator) -> Self {
        let w = &forward.weights;
        let r = &forward.thresholds;
        let n = w.len();
        let mut w_inv = vec![0.0; n];
        let mut r_inv = vec![0.0; n];
        w_inv[0] = 1.0 / w[0];
        let mut slope_prev = w[0];
        for i in 1..n {
            let slope = slope_prev + w[i];
            w_inv[i] = -w[i] / (slope * slope_prev);
            slope_prev = slope;
        }
        for i in 0..n {
            r_inv[i] = (0..=i).map(|j| w[j] * (r[i] - r[j])).sum();
        }
        // Inverse play i tracks Σ_{j<=i} w_j z_i + Σ_{j>i} w_j z_j, with z the forward
        // play states; this is what makes the cascade an identity from any state.
        let z = &forward.state;
        let p: Vec<f64> = (0..n)
            .map(|i| {
                let below: f64 = w[..=i].iter().sum::<f64>() * z[i];
                let above: f64 = (i + 1..n).map(|j| w[j] * z[j]).sum();
                below + above
            })
            .collect();
        let mut op = PiOperator::unchecked(&r_inv, &w_inv, forward.convention);
        op.initial.copy_from_slice(&p);
        op.state.copy_from_slice(&p);
        Self { op }
    }

    /// Applies the desired output `u_d`, advancing the state, and returns the input `v`.
    #[inline]
    pub fn apply(&mut self, u_d: f64) -> f64 {
        self.op.apply(u_d)
    }

    /// Returns to the state it was constructed with.
    pub fn reset(&mut self) {
        self.op.reset();
    }

    /// Inverse weights (eq. 2.29).
    pub fn weights(&self) -> &[f64] {
        self.op.weights()
    }

    /// Inverse thresholds, in the forward operator's convention.
    pub fn thresholds(&self) -> &[f64] {
        self.op.thresholds()
    }

    /// The inverse viewed as a PI operator.
    pub fn as_operator(&self) -> &PiOperator {
        &self.op
    }
}

fn validate_thresholds(r: &[f64]) -> Result<(), ParamError> {
    if r.is_empty() {
        return Err(ParamError::new("thresholds", "must not be empty"));
    }
    if r[0] != 0.0 {
        return Err(ParamError::new(
            "thresholds[0]",
            format!("must be 0, got {}", r[0]),
        ));
    }
    for i in 1..r.len() {
        if !(r[i].is_finite() && r[i] > r[i - 1]) {
            return Err(ParamError::new(
                format!("thresholds[{i}]"),
                format!(
                    "must be finite and strictly greater than thresholds[{}] = {}, got {}",
                    i - 1,
                    r[i - 1],
                    r[i]
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hysteresis::nano_op65::{THRESHOLDS, WEIGHTS};
    use crate::rng::Rng;

    #[test]
    fn inverse_weights_match_the_dissertation() {
        let op = PiOperator::new(&THRESHOLDS, &WEIGHTS, ThresholdConvention::HalfWidth).unwrap();
        let inv = PiInverse::new(&op);
        let printed = [0.170068, -0.036020, -0.007945, -0.013870, -0.004822];
        for (got, want) in inv.weights().iter().zip(printed) {
            assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        }
    }

    #[test]
    fn inverse_thresholds_are_the_loading_curve_at_the_forward_thresholds() {
        let op = PiOperator::new(&THRESHOLDS, &WEIGHTS, ThresholdConvention::FullWidth).unwrap();
        let inv = PiInverse::new(&op);
        let r = inv.thresholds();
        assert_eq!(r[0], 0.0);
        assert!((r[1] - 5.88 * 0.63).abs() < 1e-12);
        assert!((r[2] - (5.88 * 1.27 + 1.58 * (1.27 - 0.63))).abs() < 1e-12);
        assert_eq!(
            inv.as_operator().convention(),
            ThresholdConvention::FullWidth
        );
    }

    /// Sines of decreasing amplitude, a second sine, then a random walk: exercises minor
    /// loops, wiping out and the largest thresholds.
    fn varied_input(n: usize) -> Vec<f64> {
        let mut rng = Rng::new(7);
        let mut out = Vec::with_capacity(3 * n);
        for k in 0..n {
            let t = k as f64 / n as f64;
            out.push(40.0 * (1.0 - 0.9 * t) * (2.0 * std::f64::consts::PI * 12.0 * t).sin());
        }
        for k in 0..n {
            let t = k as f64 / n as f64;
            out.push(
                20.0 * (2.0 * std::f64::consts::PI * 5.0 * t).sin()
                    + 7.0 * (2.0 * std::f64::consts::PI * 37.0 * t + 1.0).sin(),
            );
        }
        let mut x = *out.last().unwrap();
        for _ in 0..n {
            x += rng.gaussian();
            out.push(x);
        }
        out
    }

    #[test]
    fn operator_after_inverse_is_identity_for_both_conventions() {
        let input = varied_input(20_000);
        for conv in [
            ThresholdConvention::HalfWidth,
            ThresholdConvention::FullWidth,
        ] {
            let mut op = PiOperator::new(&THRESHOLDS, &WEIGHTS, conv).unwrap();
            let mut inv = PiInverse::new(&op);
            let worst = input
                .iter()
                .map(|&u| (op.apply(inv.apply(u)) - u).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-9, "{conv:?}: {worst}");
        }
    }

    #[test]
    fn inverse_built_mid_history_is_consistent() {
        let input = varied_input(5_000);
        let mut op =
            PiOperator::new(&THRESHOLDS, &WEIGHTS, ThresholdConvention::FullWidth).unwrap();
        for &v in &input[..7_000] {
            op.apply(v / 8.0);
        }
        let mut inv = PiInverse::new(&op);
        // Continue from the current output so the cascade has no jump to make.
        let u0 = op.output();
        let worst = input
            .iter()
            .map(|&u| {
                let u = u0 + 0.5 * u;
                (op.apply(inv.apply(u)) - u).abs()
            })
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "{worst}");
    }

    #[test]
    fn rejects_bad_parameters() {
        let c = ThresholdConvention::HalfWidth;
        let e = PiOperator::new(&[0.0, 1.0, 1.0], &[1.0, 1.0, 1.0], c).unwrap_err();
        assert_eq!(e.field, "thresholds[2]");
        let e = PiOperator::new(&[0.1, 1.0], &[1.0, 1.0], c).unwrap_err();
        assert_eq!(e.field, "thresholds[0]");
        let e = PiOperator::new(&[0.0, 1.0], &[0.0, 1.0], c).unwrap_err();
        assert_eq!(e.field, "weights[0]");
        let e = PiOperator::new(&[0.0, 1.0], &[1.0, f64::NAN], c).unwrap_err();
        assert_eq!(
            e.to_string(),
            "weights[1]: must be finite and >= 0, got NaN"
        );
    }
}
