//! The almost-disturbance-decoupling controller of Chen et al. for the piezoelectric
//! bimorph, the final overall controller (55)–(59), explicitly parameterised by `ε1`, `ε2`:
//!
//! `ẋ_oc = A_oc x_oc + B_oc x1 + G_oc r`, `u = C_oc x_oc + D_oc x1`,
//!
//! two inputs (displacement `x1` and reference `r`, both m), output `u` in V. States 3 and
//! 4 are the two integrators of the tracking error `x1 − r`; states 1 and 2 are the reduced
//! order observer of `ẋ1` and `v` (18). At `ε1 = ε2 = 1/3000`, `D_oc = −8.304e8` (63).
//!
//! The coefficients are those printed in (56)–(59) (rounded to 4–7 digits in the paper).
//! Discretised at the loop's period by Tustin (default) or ZOH of both inputs. The
//! linearised plant (16)–(28) is [`linearised_plant`], for analysis.

use nalgebra::{DMatrix, SMatrix};
use serde::{Deserialize, Serialize};

use crate::error::{positive, sample_period, ParamError};
use crate::{Controller, CycleInput};

/// How the continuous controller is discretised.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ChenDiscretisation {
    /// Bilinear, both inputs.
    #[default]
    Tustin,
    /// Exact for inputs held over each period.
    Zoh,
}

/// The continuous matrices of (56)–(59) at `(ε1, ε2)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChenAddMatrices {
    /// `A_oc`, 4×4.
    pub a: [[f64; 4]; 4],
    /// `B_oc` (input `x1`).
    pub b: [f64; 4],
    /// `G_oc` (input `r`).
    pub g: [f64; 4],
    /// `C_oc`.
    pub c: [f64; 4],
    /// `D_oc`.
    pub d: f64,
}

impl ChenAddMatrices {
    /// (56)–(59) with `ψ1`, `ψ2` of (53)–(54). `ε1, ε2 > 0`.
    pub fn new(eps1: f64, eps2: f64) -> Result<Self, ParamError> {
        let e1 = positive("eps1", eps1)?;
        let e2 = positive("eps2", eps2)?;
        let psi1 = -5731.6533 - 8.0 / (e1 * e1) + 293.1661 / e1 - 1.0 / (e2 * e2) + 146.5831 / e2
            - 4.0 / (e1 * e2);
        let psi2 = -0.7128 + 2.1155e-5 / (e1 * e1) - 7.7523e-4 / e1 - 1.9381e-4 / e2
            + 1.0577e-5 / (e1 * e2);
        let a = [
            [
                73.2915 - 4.0 / e1 - 1.0 / e2,
                0.0,
                -8.0 / e1.powi(3),
                -4.0 / e1.powi(4),
            ],
            [
                -1.9381e-4 + 1.0577e-5 / e1,
                -1.6867,
                2.1155e-5 / e1.powi(3),
                1.0577e-5 / e1.powi(4),
            ],
            [0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ];
        let d = 2_099_135.4 - 62.3 / (e1 * e1) + 2283.0476 / e1 + 570.7619 / e2 - 31.15 / (e1 * e2);
        Ok(Self {
            a,
            b: [psi1, psi2, 1.0, 0.0],
            g: [0.0, 0.0, -1.0, 0.0],
            c: [
                570.7619 - 31.15 / e1,
                2_140_967.0,
                -62.3 / e1.powi(3),
                -31.15 / e1.powi(4),
            ],
            d,
        })
    }

    /// `A_oc` as a matrix.
    pub fn a_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_fn(4, 4, |i, j| self.a[i][j])
    }
}

/// The linearised plant (24)–(28) without the augmented integrators: state
/// `(x1, ẋ1, v)`, input `u`, output `x1`; `(A, B)` as printed in (25)–(26), with
/// `B` to the digits of (40).
pub fn linearised_plant() -> (DMatrix<f64>, [f64; 3]) {
    let a = DMatrix::from_row_slice(
        3,
        3,
        &[
            0.0,
            1.0,
            0.0,
            -274_921.63,
            -73.2915,
            -274_921.63,
            0.0,
            0.0,
            -0.9597,
        ],
    );
    (a, [0.0, 0.128_41, -3.395_61e-7])
}

/// The continuous closed loop of [`linearised_plant`] with the controller, state
/// `(x1, ẋ1, v, x_oc)`: 7×7.
pub fn closed_loop_matrix(m: &ChenAddMatrices) -> DMatrix<f64> {
    let (ap, bp) = linearised_plant();
    let mut a = DMatrix::zeros(7, 7);
    a.view_mut((0, 0), (3, 3)).copy_from(&ap);
    for i in 0..3 {
        // u = C_oc x_oc + D_oc x1
        a[(i, 0)] += bp[i] * m.d;
        for j in 0..4 {
            a[(i, 3 + j)] += bp[i] * m.c[j];
        }
    }
    for i in 0..4 {
        a[(3 + i, 0)] = m.b[i];
        for j in 0..4 {
            a[(3 + i, 3 + j)] = m.a[i][j];
        }
    }
    a
}

/// Validated parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChenAddParams {
    eps1: f64,
    eps2: f64,
    discretisation: ChenDiscretisation,
}

impl ChenAddParams {
    /// `ε1, ε2 > 0`.
    pub fn new(
        eps1: f64,
        eps2: f64,
        discretisation: ChenDiscretisation,
    ) -> Result<Self, ParamError> {
        ChenAddMatrices::new(eps1, eps2)?;
        Ok(Self {
            eps1,
            eps2,
            discretisation,
        })
    }

    /// The paper's choice `ε1 = ε2 = 1/3000`, Tustin.
    pub fn chen_3000() -> Self {
        Self {
            eps1: 1.0 / 3000.0,
            eps2: 1.0 / 3000.0,
            discretisation: ChenDiscretisation::Tustin,
        }
    }

    /// `(ε1, ε2)`.
    pub fn eps(&self) -> (f64, f64) {
        (self.eps1, self.eps2)
    }
}

type M4 = SMatrix<f64, 4, 4>;

/// The discretised controller: `x⁺ = Ad x + Bd [x1; r]`, `u = Cd x + Dd [x1; r]`.
#[derive(Clone, Debug, PartialEq)]
pub struct ChenAdd {
    params: ChenAddParams,
    ts: f64,
    ad: [[f64; 4]; 4],
    bd: [[f64; 2]; 4],
    cd: [f64; 4],
    dd: [f64; 2],
    x: [f64; 4],
}

impl ChenAdd {
    /// The controller at sample period `ts`.
    pub fn new(params: ChenAddParams, ts: f64) -> Result<Self, ParamError> {
        let ts = sample_period("ts", ts)?;
        let m = ChenAddMatrices::new(params.eps1, params.eps2)?;
        let a = M4::from_fn(|i, j| m.a[i][j]);
        let b = SMatrix::<f64, 4, 2>::from_fn(|i, j| if j == 0 { m.b[i] } else { m.g[i] });
        let c = SMatrix::<f64, 1, 4>::from_fn(|_, j| m.c[j]);
        let d = SMatrix::<f64, 1, 2>::new(m.d, 0.0);
        let (ad, bd, cd, dd) = match params.discretisation {
            ChenDiscretisation::Tustin => {
                let half = a * (0.5 * ts);
                let inv = (M4::identity() - half).try_inverse().ok_or_else(|| {
                    ParamError::new("ts", format!("Tustin is singular at T = {ts}"))
                })?;
                let ad = inv * (M4::identity() + half);
                let bd = inv * b * ts;
                let cd = c * inv;
                let dd = d + cd * b * (0.5 * ts);
                (ad, bd, cd, dd)
            }
            ChenDiscretisation::Zoh => {
                let mut aug = SMatrix::<f64, 6, 6>::zeros();
                aug.fixed_view_mut::<4, 4>(0, 0).copy_from(&(a * ts));
                aug.fixed_view_mut::<4, 2>(0, 4).copy_from(&(b * ts));
                let e = aug.exp();
                (
                    e.fixed_view::<4, 4>(0, 0).into_owned(),
                    e.fixed_view::<4, 2>(0, 4).into_owned(),
                    c,
                    d,
                )
            }
        };
        let all = ad.iter().chain(bd.iter()).chain(cd.iter()).chain(dd.iter());
        if let Some(x) = all.into_iter().find(|x| !x.is_finite()) {
            return Err(ParamError::new(
                "ts",
                format!("discretisation is not finite ({x})"),
            ));
        }
        Ok(Self {
            params,
            ts,
            ad: std::array::from_fn(|i| std::array::from_fn(|j| ad[(i, j)])),
            bd: std::array::from_fn(|i| [bd[(i, 0)], bd[(i, 1)]]),
            cd: std::array::from_fn(|j| cd[(0, j)]),
            dd: [dd[(0, 0)], dd[(0, 1)]],
            x: [0.0; 4],
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ChenAddParams {
        &self.params
    }

    /// The controller state.
    pub fn state(&self) -> &[f64; 4] {
        &self.x
    }
}

impl Controller for ChenAdd {
    fn name(&self) -> &'static str {
        "chen-add"
    }

    fn sample_period(&self) -> f64 {
        self.ts
    }

    #[inline]
    fn step(&mut self, input: &CycleInput) -> f64 {
        let w = [input.y, input.r];
        let mut u = self.dd[0] * w[0] + self.dd[1] * w[1];
        for (c, x) in self.cd.iter().zip(&self.x) {
            u += c * x;
        }
        let mut next = [0.0; 4];
        for (i, n) in next.iter_mut().enumerate() {
            let mut acc = self.bd[i][0] * w[0] + self.bd[i][1] * w[1];
            for (a, x) in self.ad[i].iter().zip(&self.x) {
                acc += a * x;
            }
            *n = acc;
        }
        self.x = next;
        u
    }

    fn reset(&mut self) {
        self.x = [0.0; 4];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn d_oc_at_1_over_3000_is_the_printed_value() {
        let m = ChenAddMatrices::new(1.0 / 3000.0, 1.0 / 3000.0).unwrap();
        assert!((m.d / -8.304e8 - 1.0).abs() < 1e-3, "{}", m.d);
    }

    #[test]
    fn closed_loop_poles_are_where_the_paper_puts_them() {
        let m = ChenAddMatrices::new(1.0 / 3000.0, 1.0 / 3000.0).unwrap();
        let mut poles: Vec<_> = closed_loop_matrix(&m)
            .complex_eigenvalues()
            .iter()
            .copied()
            .collect();
        poles.sort_by(|a, b| b.re.partial_cmp(&a.re).unwrap());
        for p in &poles {
            println!("{:.4} {:+.4}j", p.re, p.im);
        }
        assert!((poles[0].re + 0.9597).abs() < 1e-3 && poles[0].im == 0.0);
        assert!((poles[1].re + 1.6867).abs() < 1e-3 && poles[1].im == 0.0);
        // The five fast poles: one real near −1/ε2, two pairs near −1/ε1 ± j/ε1. The
        // double pair is sensitive to the 5-digit rounding of the printed coefficients.
        let fast = &poles[2..];
        let real: Vec<_> = fast.iter().filter(|p| p.im.abs() < 300.0).collect();
        let cplx: Vec<_> = fast.iter().filter(|p| p.im.abs() >= 300.0).collect();
        assert_eq!((real.len(), cplx.len()), (1, 4), "{poles:?}");
        assert!((real[0].re / -3000.0 - 1.0).abs() < 0.05, "{:?}", real[0]);
        for p in cplx {
            let z = (p.re + 3000.0).hypot(p.im.abs() - 3000.0);
            assert!(z < 0.1 * 3000.0, "{p:?}");
        }
    }

    #[test]
    fn discretisations_agree_at_a_fast_rate() {
        let p = ChenAddParams::chen_3000();
        let mut t = ChenAdd::new(p, 1e-5).unwrap();
        let mut z = ChenAdd::new(
            ChenAddParams::new(1.0 / 3000.0, 1.0 / 3000.0, ChenDiscretisation::Zoh).unwrap(),
            1e-5,
        )
        .unwrap();
        let mut worst: f64 = 0.0;
        let mut peak: f64 = 0.0;
        for k in 0..2000 {
            let tt = k as f64 * 1e-5;
            let inp = CycleInput {
                t: tt,
                r: 1e-6 * (2.0 * std::f64::consts::PI * 30.0 * tt).cos(),
                y: 1e-7 * (2.0 * std::f64::consts::PI * 200.0 * tt).sin(),
                ..Default::default()
            };
            let (a, b) = (t.step(&inp), z.step(&inp));
            worst = worst.max((a - b).abs());
            peak = peak.max(a.abs());
        }
        assert!(worst < 0.05 * peak, "{worst} vs {peak}");
    }
}
