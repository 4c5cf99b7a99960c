//! The forward control (13)–(15): the linear part inverted by (15), then the branch
//! inverse (11)/(12) of the neural nonlinearity with the reinforcement `ρ_f` (14) that
//! blends the two branch inverses for `n_ρ` samples after each change of direction.
//!
//! Readings of the printed text (see docs/hwang.md):
//! - (15) `σ(k) = q^d B₋(q) A(q⁻¹) r(k) / [B²(1) B₊(q⁻¹)]` is the zero-phase-error
//!   tracking form; Remark 2 (unit DC gain) needs `B₋(1)²` in the denominator. The zeros
//!   of the printed `B` (modulus 0.873) are inside the unit circle, so `B₊ = B`, `B₋ = 1`
//!   and (15) is the exact inverse `σ(k) = A(q⁻¹) r(k+1) / B(q⁻¹)`.
//! - `r(k+1)` is one cycle ahead; the controller sees `r, ṙ, r̈` at `t_k` only and
//!   predicts `r(k+1) ≈ r + T ṙ + T² r̈ / 2` (for a 36 µm, 40 Hz sine the error is below
//!   0.05 µm).
//! - `n_ρ` is not printed ("a large integer").
//! - Where `σ` lies outside the branch's range (the printed domain condition under (12))
//!   it is clipped to the range shrunk by [`DOMAIN_MARGIN`] of its width, and counted.

use super::model::{Branch, ModelParams};
use crate::error::ParamError;

/// Fraction of a branch's `σ` range kept clear of its ends when clipping, so the inverse
/// stays finite (for the Appendix B falling branch it bounds `|u|` near 63 µm).
pub const DOMAIN_MARGIN: f64 = 1e-6;

/// Default `n_ρ` of the forward control: not printed ("a large integer"); ours.
pub const N_RHO: u32 = 20;

/// `r(t + h)` from the value and the analytic derivatives at `t`.
#[inline]
pub fn preview(r: f64, r_dot: f64, r_ddot: f64, h: f64) -> f64 {
    r + h * r_dot + 0.5 * h * h * r_ddot
}

/// (15) with `B₋ = 1`: `b0 σ(k) = r(k+1) + a1 r(k) + a2 r(k−1) + a3 r(k−2) − b1 σ(k−1) − b2 σ(k−2)`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinearInverse {
    /// `r(k−1), r(k−2)`.
    r: [f64; 2],
    /// `σ(k−1), σ(k−2)`.
    sigma: [f64; 2],
}

impl LinearInverse {
    /// Next `σ(k)` from `r(k)` and the predicted `r(k+1)`.
    #[inline]
    pub fn step(&mut self, m: &ModelParams, r: f64, r_next: f64) -> f64 {
        let [a1, a2, a3] = m.a();
        let [b0, b1, b2] = m.b();
        let s = (r_next + a1 * r + a2 * self.r[0] + a3 * self.r[1]
            - b1 * self.sigma[0]
            - b2 * self.sigma[1])
            / b0;
        self.r = [r, self.r[0]];
        self.sigma = [s, self.sigma[0]];
        s
    }
}

/// Validated parameters of the forward control.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForwardParams {
    n_rho: u32,
}

impl ForwardParams {
    /// `n_ρ >= 1` samples of blending after each change of direction.
    pub fn new(n_rho: u32) -> Result<Self, ParamError> {
        if n_rho == 0 {
            return Err(ParamError::new("n_rho", "must be >= 1"));
        }
        Ok(Self { n_rho })
    }
    /// `n_ρ`.
    pub fn n_rho(&self) -> u32 {
        self.n_rho
    }
}

/// The branch inverse with reinforcement, (13)–(14): state is the command history and
/// the blend weight `1 − (k − k_f)/n_ρ`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BranchInverse {
    /// `u(k−1), u(k−2)`.
    u: [f64; 2],
    /// Branch used at the previous sample.
    last: Branch,
    /// `1 − (k − k_f)/n_ρ`, counted down so a new `n_ρ` changes only the rate (bumpless).
    weight: f64,
    clipped: u64,
}

impl Default for BranchInverse {
    fn default() -> Self {
        Self {
            u: [0.0; 2],
            last: Branch::Rising,
            weight: 0.0,
            clipped: 0,
        }
    }
}

impl BranchInverse {
    /// `u(k)` for the input `σ(k)` of `N̄⁻¹`.
    #[inline]
    pub fn step(&mut self, m: &ModelParams, p: &ForwardParams, sigma: f64) -> f64 {
        let branch = Branch::of(self.u[0] - self.u[1]);
        if branch != self.last {
            // k = k_f: sgn Δu(k−2) ≠ sgn Δu(k−1).
            self.weight = 1.0;
        }
        self.last = branch;
        let (active, clipped) = m.neuron(branch).inverse_clipped(sigma, DOMAIN_MARGIN);
        self.clipped += u64::from(clipped);
        let u = if self.weight > 0.0 {
            // ρ_f of (14) needs the other branch's inverse too, only while blending.
            let other = match branch {
                Branch::Rising => Branch::Falling,
                Branch::Falling => Branch::Rising,
            };
            let (inactive, _) = m.neuron(other).inverse_clipped(sigma, DOMAIN_MARGIN);
            // Rising: N̄p⁻¹ − ρ_f; falling: N̄n⁻¹ + ρ_f; ρ_f = (N̄p⁻¹ − N̄n⁻¹)·weight.
            active + (inactive - active) * self.weight
        } else {
            active
        };
        self.weight = (self.weight - 1.0 / f64::from(p.n_rho)).max(0.0);
        self.u = [u, self.u[0]];
        u
    }

    /// Samples at which the active branch's `σ` had to be clipped into its range.
    pub fn clipped(&self) -> u64 {
        self.clipped
    }

    /// Replaces `u(k)` in the history by the command the actuator really got.
    pub fn applied(&mut self, u: f64) {
        if u.is_finite() {
            self.u[0] = u;
        }
    }
}

/// The forward control alone as a [`Controller`](crate::Controller), name `hwang-forward`.
#[derive(Clone, Debug)]
pub struct HwangForward {
    model: ModelParams,
    params: ForwardParams,
    ts: f64,
    linear: LinearInverse,
    inverse: BranchInverse,
}

impl HwangForward {
    /// The forward control of `model` at sample period `ts`.
    pub fn new(model: ModelParams, params: ForwardParams, ts: f64) -> Result<Self, ParamError> {
        Ok(Self {
            model,
            params,
            ts: super::model::model_period(ts)?,
            linear: LinearInverse::default(),
            inverse: BranchInverse::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ForwardParams {
        &self.params
    }

    /// Switches `n_ρ` keeping all state; a blend in progress continues at the new rate.
    pub fn retune(&mut self, params: ForwardParams) {
        self.params = params;
    }

    /// Samples at which `σ` was outside the active branch's range.
    pub fn clipped(&self) -> u64 {
        self.inverse.clipped()
    }
}

impl crate::Controller for HwangForward {
    fn name(&self) -> &'static str {
        "hwang-forward"
    }
    fn sample_period(&self) -> f64 {
        self.ts
    }
    fn step(&mut self, input: &crate::CycleInput) -> f64 {
        let r_next = preview(input.r, input.r_dot, input.r_ddot, self.ts);
        let sigma = self.linear.step(&self.model, input.r, r_next);
        self.inverse.step(&self.model, &self.params, sigma)
    }
    fn applied(&mut self, u: f64) {
        self.inverse.applied(u);
    }
    fn reset(&mut self) {
        self.linear = LinearInverse::default();
        self.inverse = BranchInverse::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hwang::model::TC;

    #[test]
    fn linear_inverse_then_model_is_the_identity() {
        // y = q⁻¹ B/A σ must give y(k+1) = r(k+1) when r(k+1) is known exactly.
        let m = ModelParams::appendix_b();
        let mut inv = LinearInverse::default();
        let r = |k: usize| 5.0 * (k as f64 * 0.07).sin() + 2.0 * (k as f64 * 0.013).cos() - 2.0;
        let (mut y, mut s) = ([0.0; 3], [0.0; 2]);
        let [a1, a2, a3] = m.a();
        let [b0, b1, b2] = m.b();
        let mut worst: f64 = 0.0;
        for k in 0..2000 {
            let sk = inv.step(&m, r(k), r(k + 1));
            let yk = -a1 * y[0] - a2 * y[1] - a3 * y[2] + b0 * sk + b1 * s[0] + b2 * s[1];
            (y, s) = ([yk, y[0], y[1]], [sk, s[0]]);
            if k > 50 {
                worst = worst.max((yk - r(k + 1)).abs());
            }
        }
        assert!(worst < 1e-9, "{worst}");
    }

    /// Runs the branch inverse on `σ(k)` and returns the commands and the first falling sample.
    fn blend(sig: impl Fn(usize) -> f64, n_rho: u32) -> (Vec<f64>, usize, u64) {
        let m = ModelParams::appendix_b();
        let p = ForwardParams::new(n_rho).unwrap();
        let mut b = BranchInverse::default();
        let us: Vec<f64> = (0..120).map(|k| b.step(&m, &p, sig(k))).collect();
        let turn = (10..120).find(|&k| us[k - 1] - us[k - 2] < 0.0).unwrap();
        (us, turn, b.clipped())
    }

    #[test]
    fn reinforcement_makes_the_switch_continuous_and_decays_in_n_rho() {
        // A maximum at σ = −2: there the falling inverse lies below the rising one, so
        // the blend keeps u falling.
        let sig = |k: usize| -5.0 + 3.0 * (k as f64 * 0.05).sin();
        let (us, turn, clipped) = blend(sig, 10);
        let jump = (us[turn] - us[turn - 1]).abs();
        let typical = (us[turn - 2] - us[turn - 3]).abs();
        assert!(jump < 3.0 * typical + 1e-9, "{jump} {typical}");
        assert!((turn..turn + 11).all(|k| us[k] < us[k - 1]));
        // n_ρ samples after k_f the falling inverse is used alone.
        let m = ModelParams::appendix_b();
        for k in [turn + 10, turn + 20] {
            let want = m.neuron(Branch::Falling).inverse_exact(sig(k));
            assert!((us[k] - want).abs() < 1e-12, "{} {want}", us[k]);
        }
        assert_eq!(clipped, 0);
        assert!(ForwardParams::new(0).is_err());
    }

    #[test]
    fn at_a_positive_maximum_the_blend_reverses_the_command_and_the_branch() {
        // Pins a property of (13)–(14) on the printed model: for u > 0 the falling
        // branch lies below the rising one (N̄n(5) = 4.63 < N̄p(5) = 4.92), so
        // N̄n⁻¹(σ) > N̄p⁻¹(σ) and blending towards it raises u although σ falls. Δu
        // turns positive, the rising branch is selected again and the blend restarts:
        // the command bumps up by about 0.3 µm at a 5 µm peak before it falls.
        let m = ModelParams::appendix_b();
        assert!(m.neuron(Branch::Falling).apply(5.0) < m.neuron(Branch::Rising).apply(5.0));
        let sig = |k: usize| 5.0 * (k as f64 * 0.05).sin();
        let (us, turn, _) = blend(sig, 10);
        let peak_before = us[turn - 2];
        let bump = us[turn..turn + 6].iter().cloned().fold(f64::MIN, f64::max) - peak_before;
        assert!(bump > 0.2 && bump < 0.5, "{bump}");
    }

    #[test]
    fn n_rho_retune_mid_blend_is_bumpless() {
        use crate::Controller;
        let m = ModelParams::appendix_b();
        let make = || HwangForward::new(m, ForwardParams::new(40).unwrap(), TC).unwrap();
        let (mut a, mut b) = (make(), make());
        let input = |k: usize| {
            let w = std::f64::consts::TAU * 10.0;
            let t = k as f64 * TC;
            crate::CycleInput {
                t,
                r: -5.0 + 3.0 * (w * t).sin(),
                r_dot: 3.0 * w * (w * t).cos(),
                r_ddot: -3.0 * w * w * (w * t).sin(),
                y: 0.0,
            }
        };
        // The peak at t = 25 ms (k ≈ 31); switch 10 samples into the blend.
        let mut last = 0.0;
        for k in 0..41 {
            last = a.step(&input(k));
            b.step(&input(k));
        }
        b.retune(ForwardParams::new(5).unwrap());
        let (ua, ub) = (a.step(&input(41)), b.step(&input(41)));
        // Same weight this sample (only the rate changed), so the same output...
        assert!((ua - ub).abs() < 1e-12, "{ua} {ub}");
        assert!((ua - last).abs() < 0.2, "{ua} {last}");
        // ...and the faster blend has finished 5 samples later while the slow one has not.
        let (mut xa, mut xb) = (0.0, 0.0);
        for k in 42..48 {
            xa = a.step(&input(k));
            xb = b.step(&input(k));
        }
        let exact = m.neuron(Branch::Falling).inverse_exact(b.linear.sigma[0]);
        assert!(
            (xb - exact).abs() < 1e-12 && (xa - exact).abs() > 1e-6,
            "{xa} {xb} {exact}"
        );
        assert_eq!(b.params().n_rho(), 5);
    }

    #[test]
    fn out_of_range_sigma_is_clipped_and_counted_not_nan() {
        let m = ModelParams::appendix_b();
        let p = ForwardParams::new(5).unwrap();
        let mut b = BranchInverse::default();
        // A falling σ beyond the falling branch's 9.06 µm: the rising branch is used
        // first (Δu = 0 counts as rising), then the falling one, clipped.
        for k in 0..10 {
            let u = b.step(&m, &p, 30.0 - k as f64);
            assert!(u.is_finite(), "{k}: {u}");
        }
        assert!(b.clipped() >= 1, "{}", b.clipped());
        assert!(HwangForward::new(m, p, 1e-4).is_err());
        assert!(HwangForward::new(m, p, TC).is_ok());
    }
}
