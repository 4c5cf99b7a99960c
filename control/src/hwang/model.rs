//! The identified model of Hwang, Jan & Chen (8)–(10): the two-branch neural nonlinearity
//! `v = N̄(u)` of (2)–(3), (10) followed by `A(q⁻¹) y(k) = q⁻¹ B(q⁻¹) v(k)`, with the
//! Appendix B coefficients (the model learned from the 15 Hz input of Remark 1).
//!
//! Units: the paper expresses the command `u` in µm (its open-loop "tracking error" is
//! `u − y`, and every input in Figs. 2 and 4 and Remark 1 is written in µm), so `u`, the
//! intermediate `v` and the output `y` are all µm. The scale from `u` to the driver's
//! volts is not printed.

use crate::error::{finite, ParamError};

/// `ā1, ā2, ā3` of Appendix B: `A(q⁻¹) = 1 + ā1 q⁻¹ + ā2 q⁻² + ā3 q⁻³`.
pub const A: [f64; 3] = [0.303147, 0.283635, 0.175854];
/// `b̄1, b̄2, b̄3` of Appendix B: `B(q⁻¹) = b̄1 + b̄2 q⁻¹ + b̄3 q⁻²` (eq. (8) with `d = 1`).
pub const B: [f64; 3] = [1.225019, -0.498813, 0.933584];
/// `c̄1p, c̄2p, c̄3p`: the branch used while the command rises (`Δu(k−1) >= 0`).
pub const C_P: [f64; 3] = [-0.015012, 0.775711, 1.491532];
/// `c̄1n, c̄2n, c̄3n`: the branch used while the command falls (`Δu(k−1) < 0`).
pub const C_N: [f64; 3] = [-0.110386, -0.258880, -0.482705];
/// The control cycle time of section V, s.
pub const TC: f64 = 0.0008;

/// Rejects any period but the model's `T_c`: the identified model and every
/// coefficient derived from it are discrete at 0.8 ms.
pub(crate) fn model_period(ts: f64) -> Result<f64, ParamError> {
    if ts.is_finite() && ((ts - TC) / TC).abs() <= 1e-9 {
        Ok(ts)
    } else {
        Err(ParamError::new(
            "ts",
            format!("Hwang et al.'s model is identified at T_c = {TC} s only, got {ts}"),
        ))
    }
}
/// ADC resolution of section II (14-bit PCL-814): 0.007 µm per code.
pub const ADC_LSB: f64 = 0.007;
/// ADC resolution, bits.
pub const ADC_BITS: u32 = 14;

/// Which branch of (5)/(10) is active.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Branch {
    /// `Δu(k−1) >= 0`: `c̄p`.
    Rising,
    /// `Δu(k−1) < 0`: `c̄n`.
    Falling,
}

impl Branch {
    /// The branch (5) selects for the command change `du = u(k−1) − u(k−2)`.
    #[inline]
    pub fn of(du: f64) -> Self {
        if du >= 0.0 {
            Self::Rising
        } else {
            Self::Falling
        }
    }
}

/// One branch of (2)–(3): `v = (1 + c1 c3 − z)/(c1 (1 + z))`, `z = exp(−2 c1 (u − c2))`,
/// which equals `tanh(c1 w)/c1 + c3 (1 + tanh(c1 w))/2` with `w = u − c2`: a tanh of
/// half-width `1/|c1|` plus a step of height `c3`. So `v` stays within
/// `(−1/|c1| + min(0, c3), 1/|c1| + max(0, c3))` whatever `u` is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neuron {
    c1: f64,
    c2: f64,
    c3: f64,
}

impl Neuron {
    /// `c1 != 0`, all finite.
    pub fn new(c: [f64; 3]) -> Result<Self, ParamError> {
        let c1 = finite("c1", c[0])?;
        if c1 == 0.0 {
            return Err(ParamError::new("c1", "must be non-zero"));
        }
        Ok(Self {
            c1,
            c2: finite("c2", c[1])?,
            c3: finite("c3", c[2])?,
        })
    }

    /// `[c1, c2, c3]`.
    pub fn coefficients(&self) -> [f64; 3] {
        [self.c1, self.c2, self.c3]
    }

    /// `N(u)` of (2) in the overflow-safe tanh form (the printed quotient overflows for
    /// `|c1 (u − c2)| > 354`).
    #[inline]
    pub fn apply(&self, u: f64) -> f64 {
        let t = (self.c1 * (u - self.c2)).tanh();
        t / self.c1 + 0.5 * self.c3 * (1.0 + t)
    }

    /// The open interval of `v` the branch can reach, `(lo, hi)`: where
    /// `(1 + c1 c3 − c1 σ)/(1 + c1 σ) > 0`, the condition printed under (12).
    pub fn range(&self) -> (f64, f64) {
        // The quotient's zero and pole are σ = (1 + c1 c3)/c1 and σ = −1/c1.
        let a = (1.0 + self.c1 * self.c3) / self.c1;
        let b = -1.0 / self.c1;
        (a.min(b), a.max(b))
    }

    /// `N⁻¹(σ)` of (11)/(12) for `σ` inside [`Neuron::range`]; outside it the printed
    /// logarithm has no real value and this returns NaN.
    #[inline]
    pub fn inverse_exact(&self, sigma: f64) -> f64 {
        let q = (1.0 + self.c1 * self.c3 - self.c1 * sigma) / (1.0 + self.c1 * sigma);
        self.c2 - q.ln() / (2.0 * self.c1)
    }

    /// `N⁻¹(σ)` with `σ` first clipped to the range shrunk by `margin` of its width at
    /// each end (0 < margin < 0.5). Returns the value and whether `σ` was clipped.
    #[inline]
    pub fn inverse_clipped(&self, sigma: f64, margin: f64) -> (f64, bool) {
        let (lo, hi) = self.range();
        let m = margin * (hi - lo);
        let s = sigma.clamp(lo + m, hi - m);
        (self.inverse_exact(s), s != sigma)
    }
}

/// Validated model parameters: the linear part and both branches.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModelParams {
    a: [f64; 3],
    b: [f64; 3],
    rising: Neuron,
    falling: Neuron,
}

impl ModelParams {
    /// The Appendix B model.
    pub fn appendix_b() -> Self {
        Self::new(A, B, C_P, C_N).expect("printed coefficients are valid")
    }

    /// A model with these coefficients: `A(q⁻¹)` stable (checked by the Jury test),
    /// `B(1) != 0`, and `c1 != 0` on both branches.
    pub fn new(a: [f64; 3], b: [f64; 3], c_p: [f64; 3], c_n: [f64; 3]) -> Result<Self, ParamError> {
        for (i, x) in a.iter().enumerate() {
            finite(&format!("a[{i}]"), *x)?;
        }
        for (i, x) in b.iter().enumerate() {
            finite(&format!("b[{i}]"), *x)?;
        }
        if !cubic_is_schur(a) {
            return Err(ParamError::new(
                "a",
                format!("A(q^-1) = 1 + {} q^-1 + {} q^-2 + {} q^-3 has a root on or outside the unit circle", a[0], a[1], a[2]),
            ));
        }
        if b.iter().sum::<f64>() == 0.0 {
            return Err(ParamError::new("b", "B(1) must be non-zero"));
        }
        if b[0] == 0.0 {
            return Err(ParamError::new(
                "b[0]",
                "must be non-zero (the controllers divide by it)",
            ));
        }
        Ok(Self {
            a,
            b,
            rising: Neuron::new(c_p).map_err(|e| e.within("c_p"))?,
            falling: Neuron::new(c_n).map_err(|e| e.within("c_n"))?,
        })
    }

    /// `[a1, a2, a3]`.
    pub fn a(&self) -> [f64; 3] {
        self.a
    }
    /// `[b0, b1, b2]` (the paper's `b̄1, b̄2, b̄3`).
    pub fn b(&self) -> [f64; 3] {
        self.b
    }
    /// The branch in use for `branch`.
    pub fn neuron(&self, branch: Branch) -> &Neuron {
        match branch {
            Branch::Rising => &self.rising,
            Branch::Falling => &self.falling,
        }
    }
    /// DC gain of the linear part, `B(1)/A(1)`.
    pub fn dc_gain(&self) -> f64 {
        self.b.iter().sum::<f64>() / (1.0 + self.a.iter().sum::<f64>())
    }
    /// The same model with `B` scaled by `gain` (a stiffer or softer stage).
    pub fn with_gain(mut self, gain: f64) -> Result<Self, ParamError> {
        if !(gain.is_finite() && gain > 0.0) {
            return Err(ParamError::new(
                "gain",
                format!("must be finite and > 0, got {gain}"),
            ));
        }
        for b in &mut self.b {
            *b *= gain;
        }
        Ok(self)
    }
}

/// Jury's test for `z³ + a1 z² + a2 z + a3`: all roots strictly inside the unit circle.
fn cubic_is_schur(a: [f64; 3]) -> bool {
    let [a1, a2, a3] = a;
    let p1 = 1.0 + a1 + a2 + a3;
    let pm1 = -1.0 + a1 - a2 + a3;
    p1 > 0.0 && pm1 < 0.0 && a3.abs() < 1.0 && (1.0 - a3 * a3) > (a2 - a1 * a3).abs()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tanh_form_equals_the_printed_quotient() {
        for c in [C_P, C_N] {
            let n = Neuron::new(c).unwrap();
            for k in -80..=80 {
                let u = k as f64 * 0.5;
                let z = (-2.0 * c[0] * (u - c[1])).exp();
                let printed = (1.0 + c[0] * c[2] - z) / (c[0] * (1.0 + z));
                assert!((n.apply(u) - printed).abs() < 1e-12, "{u}");
            }
        }
    }

    #[test]
    fn inverse_is_exact_inside_the_printed_domain() {
        for c in [C_P, C_N] {
            let n = Neuron::new(c).unwrap();
            let (lo, hi) = n.range();
            for k in 1..200 {
                let s = lo + (hi - lo) * k as f64 / 200.0;
                let u = n.inverse_exact(s);
                assert!((n.apply(u) - s).abs() < 1e-9 * (1.0 + s.abs()), "{s}");
            }
            for k in -40..=40 {
                let u = k as f64;
                let v = n.apply(u);
                assert!((n.inverse_exact(v) - u).abs() < 1e-9, "{u}");
            }
            assert!(n.inverse_exact(hi + 0.1).is_nan());
        }
    }

    #[test]
    fn the_falling_branch_cannot_leave_about_nine_micrometres() {
        // 1/|c̄1n| = 9.059: the bound that keeps the 36 µm runs of Table I from tracking.
        let n = Neuron::new(C_N).unwrap();
        let (lo, hi) = n.range();
        assert!((hi - 1.0 / 0.110386).abs() < 1e-12);
        assert!((lo - (-1.0 / 0.110386 - 0.482705)).abs() < 1e-9);
        assert!(
            (hi - 9.0591).abs() < 1e-4 && (lo + 9.5418).abs() < 1e-4,
            "{lo} {hi}"
        );
        for u in [-1e6, -36.0, 36.0, 1e6] {
            let v = n.apply(u);
            assert!(v > lo - 1e-12 && v < hi + 1e-12, "{u}: {v}");
        }
        // The rising branch reaches ±66.6.
        let p = Neuron::new(C_P).unwrap();
        assert!((p.apply(36.0) - 32.66).abs() < 0.01, "{}", p.apply(36.0));
        assert!((n.apply(36.0) - 9.05).abs() < 0.01, "{}", n.apply(36.0));
    }

    #[test]
    fn printed_linear_part_is_stable_with_stable_zeros() {
        let m = ModelParams::appendix_b();
        assert!((m.dc_gain() - 1.659790 / 1.762636).abs() < 1e-12);
        // B(z) = b0 z² + b1 z + b2: complex zeros of modulus sqrt(b2/b0) = 0.873 < 1.
        let [b0, b1, b2] = m.b();
        assert!(b1 * b1 < 4.0 * b0 * b2);
        assert!(((b2 / b0).sqrt() - 0.8730).abs() < 1e-3);
        assert!(ModelParams::new([0.0, 0.0, 1.0], B, C_P, C_N).is_err());
        assert!(ModelParams::new([-2.5, 2.0, -0.5], B, C_P, C_N).is_err());
        assert_eq!(
            ModelParams::new(A, B, [0.0, 1.0, 1.0], C_N)
                .unwrap_err()
                .field,
            "c_p.c1"
        );
    }
}
