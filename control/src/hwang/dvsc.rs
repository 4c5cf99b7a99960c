//! The discrete variable-structure control (29), (41)–(51) for the error model (19) with
//! the nominal `A, B` in the observable canonical form (24), `d = 1`, `n = 3`.
//!
//! Per sample, with `e(k) = r(k) − y(k)`:
//! - `s(k) = Σ_{i=0}^{n_s} d_i e(k−i)`, `d_0 = 1` (29);
//! - `H̄F̄JY(k) = −a1 e(k) − a2 e(k−1) − a3 e(k−2) + b1 u_s(k−1) + b2 u_s(k−2)` (26)–(27);
//! - `u_eq = −(H̄Ḡ)⁻¹ [H̄F̄JY(k) + Σ_{i=0}^{n_s} (d_{i+1} − d_i) e(k−i)]` (42), `H̄Ḡ = b0`;
//! - `φ = [e(k) … e(k−n_s), u_eq, r(k+n_b), 1, s(k)]` (40), (43), `n_b = 2`;
//! - `γ` in `(max(k_max, γ1), γ2)` (46)–(50): the midpoint, which for `γ1 > k_max` is
//!   the vertex `f2/f1` of the quadratic (D7) (the paper does not say which);
//! - `ψ_i = −γ sat((s φ_i − ξ_i)/λ)/(1 − β)` where `|s φ_i| >= ξ_i`, else 0, (44), (45), (51);
//! - `u_sw = +(H̄Ḡ)⁻¹ Σ ψ_i φ_i`, `u_s = u_eq + u_sw` (41).
//!
//! Two signs differ from the print: (43) has `u_sw = −(H̄Ḡ)⁻¹ Σ ψ_i φ_i`, which with
//! (44) drives `|s|` up; the proof (D3) uses `H̄Ḡ u_sw = Σ ψ_i φ_i`, which drives it to
//! zero, and that is what is implemented. And (51) as printed saturates only above +1;
//! the usual symmetric `sat` is used.

use crate::error::{non_negative, positive, ParamError};

use super::model::ModelParams;

/// Most sliding-surface coefficients after `d_0` (the paper: `n_s <= n_a = 3`).
pub const MAX_NS: usize = 3;
/// `φ` entries: `n_s + 1` errors, `u_eq`, `r(k+n_b)`, 1, `s`.
const MAX_PHI: usize = MAX_NS + 5;

/// Validated DVSC parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DvscParams {
    d: [f64; MAX_NS],
    ns: usize,
    beta: f64,
    k_max: f64,
    lambda: f64,
}

impl DvscParams {
    /// Section V: `s(k) = e(k) − 0.4 e(k−1) + 0.04 e(k−2)` (printed
    /// `e(k) − 0.4e(k) + 0.04e(k − 2)`; the repeated `e(k)` is read as `e(k−1)`),
    /// `β = 0.01`, `k_max = 0.001`, `λ_i = 0.1`.
    pub fn section_v() -> Self {
        Self::new(&[-0.4, 0.04], 0.01, 0.001, 0.1).expect("printed parameters are valid")
    }

    /// `surface = [d_1 … d_{n_s}]`, `1 <= n_s <= 3`, each `|d_i| < 1/n_s` (the
    /// paper's sufficient condition for a stable surface); `0 <= β < 1`; `k_max >= 0`;
    /// `λ > 0`.
    pub fn new(surface: &[f64], beta: f64, k_max: f64, lambda: f64) -> Result<Self, ParamError> {
        let ns = surface.len();
        if !(1..=MAX_NS).contains(&ns) {
            return Err(ParamError::new(
                "surface",
                format!("needs 1 to {MAX_NS} coefficients d_1.., got {ns}"),
            ));
        }
        let mut d = [0.0; MAX_NS];
        for (i, &di) in surface.iter().enumerate() {
            if !(di.is_finite() && di.abs() < 1.0 / ns as f64) {
                return Err(ParamError::new(
                    format!("surface[{i}]"),
                    format!("must satisfy |d_i| < 1/n_s = {}, got {di}", 1.0 / ns as f64),
                ));
            }
            d[i] = di;
        }
        let beta = non_negative("beta", beta)?;
        if beta >= 1.0 {
            return Err(ParamError::new("beta", format!("must be < 1, got {beta}")));
        }
        Ok(Self {
            d,
            ns,
            beta,
            k_max: non_negative("k_max", k_max)?,
            lambda: positive("lambda", lambda)?,
        })
    }

    /// `[d_1 … d_{n_s}]`.
    pub fn surface(&self) -> &[f64] {
        &self.d[..self.ns]
    }
    /// `β`.
    pub fn beta(&self) -> f64 {
        self.beta
    }
    /// `k_max`.
    pub fn k_max(&self) -> f64 {
        self.k_max
    }
    /// `λ`.
    pub fn lambda(&self) -> f64 {
        self.lambda
    }
    /// `d_i` with `d_0 = 1` and zero beyond `n_s`.
    #[inline]
    fn di(&self, i: usize) -> f64 {
        match i {
            0 => 1.0,
            i if i <= self.ns => self.d[i - 1],
            _ => 0.0,
        }
    }
}

/// What one DVSC step computed (for diagnostics and tests).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DvscStep {
    /// `s(k)`.
    pub s: f64,
    /// `u_eq(k)`.
    pub u_eq: f64,
    /// `u_sw(k)`.
    pub u_sw: f64,
    /// `γ(k)`, 0 when (46) has no admissible value.
    pub gamma: f64,
}

/// DVSC state: past errors and past outputs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Dvsc {
    /// `e(k−1) … e(k−3)`.
    e: [f64; MAX_NS],
    /// `u_s(k−1), u_s(k−2)`.
    us: [f64; 2],
}

impl Dvsc {
    /// `u_s(k)` from `e(k)` and the predicted `r(k + n_b)`.
    #[inline]
    pub fn step(&mut self, m: &ModelParams, p: &DvscParams, e: f64, r_ahead: f64) -> DvscStep {
        let [a1, a2, a3] = m.a();
        let [b0, b1, b2] = m.b();
        let err = |i: usize| if i == 0 { e } else { self.e[i - 1] };
        let mut s = 0.0;
        let mut drift = 0.0;
        for i in 0..=p.ns {
            s += p.di(i) * err(i);
            drift += (p.di(i + 1) - p.di(i)) * err(i);
        }
        let hfjy = -a1 * e - a2 * self.e[0] - a3 * self.e[1] + b1 * self.us[0] + b2 * self.us[1];
        let u_eq = -(hfjy + drift) / b0;

        let mut phi = [0.0; MAX_PHI];
        for (i, x) in phi.iter_mut().enumerate().take(p.ns + 1) {
            *x = err(i);
        }
        let n = p.ns + 5;
        phi[p.ns + 1] = u_eq;
        phi[p.ns + 2] = r_ahead;
        phi[p.ns + 3] = 1.0;
        phi[p.ns + 4] = s;
        let sum: f64 = phi[..n].iter().map(|x| x.abs()).sum();

        let (beta, km) = (p.beta, p.k_max);
        let f1 = sum / ((1.0 - beta) * (1.0 - beta));
        let f2 = s.abs() - km * sum / (1.0 - beta);
        let f3 = 2.0 * km * s.abs() + km * km * sum;
        let disc = f2 * f2 - f1 * f3;
        let mut gamma = 0.0;
        let mut acc = 0.0;
        if f2 > 0.0 && disc > 0.0 {
            let root = disc.sqrt();
            let (g1, g2) = ((f2 - root) / f1, (f2 + root) / f1);
            let lo = g1.max(km);
            if g2 > lo {
                gamma = 0.5 * (lo + g2);
                let scale = (gamma / (1.0 - beta) + km).powi(2) * sum / (2.0 * (gamma - km));
                for &x in &phi[..n] {
                    let xi = scale * x.abs();
                    let sx = s * x;
                    if sx.abs() >= xi {
                        let psi = -gamma * ((sx - xi) / p.lambda).clamp(-1.0, 1.0) / (1.0 - beta);
                        acc += psi * x;
                    }
                }
            }
        }
        let u_sw = acc / b0;
        let us = u_eq + u_sw;
        self.e = [e, self.e[0], self.e[1]];
        self.us = [us, self.us[0]];
        DvscStep {
            s,
            u_eq,
            u_sw,
            gamma,
        }
    }

    /// The last `u_s`.
    pub fn last_output(&self) -> f64 {
        self.us[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn printed_surface_is_a_double_root_at_0_2() {
        let p = DvscParams::section_v();
        let d = p.surface();
        // z² + d1 z + d2 = (z − 0.2)².
        assert_eq!(d, [-0.4, 0.04]);
        assert!((d[0] * d[0] - 4.0 * d[1]).abs() < 1e-15);
        assert_eq!(
            DvscParams::new(&[0.6, 0.1], 0.01, 0.001, 0.1)
                .unwrap_err()
                .field,
            "surface[0]"
        );
        assert_eq!(
            DvscParams::new(&[-0.4], 1.0, 0.001, 0.1).unwrap_err().field,
            "beta"
        );
        assert_eq!(
            DvscParams::new(&[-0.4], 0.0, 0.001, 0.0).unwrap_err().field,
            "lambda"
        );
        assert!(DvscParams::new(&[], 0.0, 0.0, 1.0).is_err());
    }

    #[test]
    fn equivalent_control_holds_s_on_the_nominal_error_model() {
        // With u_sw removed (k_max so large that (49) fails), u_eq keeps s(k+1) = s(k)
        // on A e(k+1) = B u_s(k): the defining property of (42).
        let m = ModelParams::appendix_b();
        let p = DvscParams::new(&[-0.4, 0.04], 0.01, 1e6, 0.1).unwrap();
        let mut c = Dvsc::default();
        let (mut e, mut u) = ([0.3, -0.1, 0.2], [0.05, -0.02]);
        let [a1, a2, a3] = m.a();
        let [b0, b1, b2] = m.b();
        c.e = [e[1], e[2], 0.0];
        c.us = u;
        let mut s_prev: Option<f64> = None;
        for _ in 0..20 {
            let st = c.step(&m, &p, e[0], 0.0);
            assert_eq!(st.u_sw, 0.0);
            if let Some(sp) = s_prev {
                assert!((st.s - sp).abs() < 1e-12, "{} {sp}", st.s);
            }
            s_prev = Some(st.s);
            let us = st.u_eq;
            let en = -a1 * e[0] - a2 * e[1] - a3 * e[2] + b0 * us + b1 * u[0] + b2 * u[1];
            (e, u) = ([en, e[0], e[1]], [us, u[0]]);
        }
    }

    #[test]
    fn switching_drives_s_towards_zero_on_the_nominal_model() {
        let m = ModelParams::appendix_b();
        let p = DvscParams::section_v();
        let mut c = Dvsc::default();
        let (mut e, mut u) = ([2.0, 0.0, 0.0], [0.0, 0.0]);
        let [a1, a2, a3] = m.a();
        let [b0, b1, b2] = m.b();
        let mut s0 = 0.0;
        let mut last = 0.0;
        for k in 0..40 {
            let st = c.step(&m, &p, e[0], 0.0);
            if k == 0 {
                s0 = st.s;
            }
            last = st.s;
            let us = st.u_eq + st.u_sw;
            let en = -a1 * e[0] - a2 * e[1] - a3 * e[2] + b0 * us + b1 * u[0] + b2 * u[1];
            (e, u) = ([en, e[0], e[1]], [us, u[0]]);
        }
        assert!(last.abs() < 0.05 * s0.abs(), "{last} vs {s0}");
        assert!(e[0].abs() < 0.1, "{}", e[0]);
    }
}
