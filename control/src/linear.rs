//! Single-input single-output linear dynamics: continuous state space, built from matrices
//! or a transfer function, and its discretisation (exact zero-order hold for plants,
//! Tustin for controllers) into a [`DiscreteSs`] whose `step` never allocates.

use nalgebra::{Complex, DMatrix, DVector, RowDVector};

use crate::error::{finite, sample_period, ParamError};

/// `x' = A x + B u`, `y = C x + D u`.
#[derive(Clone, Debug, PartialEq)]
pub struct ContinuousSs {
    a: DMatrix<f64>,
    b: DVector<f64>,
    c: RowDVector<f64>,
    d: f64,
}

impl ContinuousSs {
    /// From matrices; `a` must be square with `b`, `c` of matching size, all finite.
    pub fn new(
        a: DMatrix<f64>,
        b: DVector<f64>,
        c: RowDVector<f64>,
        d: f64,
    ) -> Result<Self, ParamError> {
        let n = a.nrows();
        if n == 0 || a.ncols() != n {
            return Err(ParamError::new(
                "a",
                format!("must be square and non-empty, got {}x{}", n, a.ncols()),
            ));
        }
        if b.len() != n {
            return Err(ParamError::new("b", format!("must have {n} rows")));
        }
        if c.len() != n {
            return Err(ParamError::new("c", format!("must have {n} columns")));
        }
        for (name, m) in [
            ("a", a.as_slice()),
            ("b", b.as_slice()),
            ("c", c.as_slice()),
        ] {
            if let Some(x) = m.iter().find(|x| !x.is_finite()) {
                return Err(ParamError::new(name, format!("must be finite, got {x}")));
            }
        }
        finite("d", d)?;
        Ok(Self { a, b, c, d })
    }

    /// From a transfer function `num(s)/den(s)`, coefficients in descending powers of `s`,
    /// realised in controllable canonical form. Requires `deg num <= deg den`, `deg den >= 1`.
    pub fn from_tf(num: &[f64], den: &[f64]) -> Result<Self, ParamError> {
        for (name, p) in [("num", num), ("den", den)] {
            if let Some((i, x)) = p.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return Err(ParamError::new(
                    format!("{name}[{i}]"),
                    format!("must be finite, got {x}"),
                ));
            }
        }
        let den = strip_leading_zeros(den);
        let num = strip_leading_zeros(num);
        if den.len() < 2 {
            return Err(ParamError::new("den", "must have degree >= 1"));
        }
        if num.is_empty() {
            return Err(ParamError::new("num", "must not be all zero"));
        }
        let n = den.len() - 1;
        if num.len() > den.len() {
            return Err(ParamError::new(
                "num",
                format!("degree {} exceeds the denominator's {n}", num.len() - 1),
            ));
        }
        let lead = den[0];
        // Monic denominator a_i (descending, a[0] = 1); numerator padded to n+1 terms.
        let a_coef: Vec<f64> = den.iter().map(|x| x / lead).collect();
        let mut b_coef = vec![0.0; n + 1 - num.len()];
        b_coef.extend(num.iter().map(|x| x / lead));
        let d = b_coef[0];
        let mut a = DMatrix::zeros(n, n);
        for i in 0..n - 1 {
            a[(i, i + 1)] = 1.0;
        }
        let mut c = RowDVector::zeros(n);
        for j in 0..n {
            // State j multiplies s^j; the last row holds -a_{n-j} (ascending order).
            a[(n - 1, j)] = -a_coef[n - j];
            c[j] = b_coef[n - j] - d * a_coef[n - j];
        }
        let mut b = DVector::zeros(n);
        b[n - 1] = 1.0;
        Self::new(a, b, c, d)
    }

    /// Number of states.
    pub fn order(&self) -> usize {
        self.a.nrows()
    }

    /// `D - C A^{-1} B`, or `None` if `A` is singular (a pure integrator).
    pub fn dc_gain(&self) -> Option<f64> {
        let x = self.a.clone().lu().solve(&self.b)?;
        Some(self.d - (&self.c * x)[0])
    }

    /// The `A` matrix.
    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }

    /// The `B` matrix.
    pub fn b(&self) -> &DVector<f64> {
        &self.b
    }

    /// The `C` matrix.
    pub fn c(&self) -> &RowDVector<f64> {
        &self.c
    }

    /// The feedthrough `D`.
    pub fn d(&self) -> f64 {
        self.d
    }

    /// `C (jω I − A)^{-1} B + D` at `omega` rad/s, or `None` at a pole. For analysis off
    /// the real-time path (allocates).
    pub fn frequency_response(&self, omega: f64) -> Option<Complex<f64>> {
        response(&self.a, &self.b, &self.c, self.d, Complex::new(0.0, omega))
    }

    /// Exact zero-order-hold discretisation: `exp([[A, B], [0, 0]] T)`.
    pub fn zoh(&self, ts: f64) -> Result<DiscreteSs, ParamError> {
        sample_period("ts", ts)?;
        let n = self.order();
        let mut m = DMatrix::zeros(n + 1, n + 1);
        m.view_mut((0, 0), (n, n)).copy_from(&(&self.a * ts));
        m.view_mut((0, n), (n, 1)).copy_from(&(&self.b * ts));
        let e = m.exp();
        let ad = e.view((0, 0), (n, n)).into_owned();
        let bd = e.view((0, n), (n, 1)).into_owned();
        DiscreteSs::from_parts(&ad, bd.as_slice(), self.c.as_slice(), self.d, ts)
    }

    /// Tustin (bilinear) discretisation, for controllers designed in continuous time:
    /// `Ad = M (I + A T/2)`, `Bd = T M B`, `Cd = C M`, `Dd = D + C M B T/2`,
    /// `M = (I - A T/2)^{-1}`.
    pub fn tustin(&self, ts: f64) -> Result<DiscreteSs, ParamError> {
        sample_period("ts", ts)?;
        let n = self.order();
        let id = DMatrix::<f64>::identity(n, n);
        let half = &self.a * (0.5 * ts);
        let m = (&id - &half).try_inverse().ok_or_else(|| {
            ParamError::new(
                "ts",
                format!("Tustin is singular at T = {ts} (pole at 2/T)"),
            )
        })?;
        let ad = &m * (&id + &half);
        let bd = (&m * &self.b) * ts;
        let cd = &self.c * &m;
        let dd = self.d + (&cd * &self.b)[0] * 0.5 * ts;
        DiscreteSs::from_parts(&ad, bd.as_slice(), cd.as_slice(), dd, ts)
    }
}

/// `c (p I − a)^{-1} b + d` at the complex point `p`.
fn response(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    c: &RowDVector<f64>,
    d: f64,
    p: Complex<f64>,
) -> Option<Complex<f64>> {
    let n = a.nrows();
    let m = DMatrix::from_fn(n, n, |i, j| {
        let diag = if i == j { p } else { Complex::new(0.0, 0.0) };
        diag - Complex::new(a[(i, j)], 0.0)
    });
    let rhs = DVector::from_fn(n, |i, _| Complex::new(b[i], 0.0));
    let x = m.lu().solve(&rhs)?;
    let mut y = Complex::new(d, 0.0);
    for i in 0..n {
        y += x[i] * c[i];
    }
    y.is_finite().then_some(y)
}

fn strip_leading_zeros(p: &[f64]) -> &[f64] {
    let first = p.iter().position(|&x| x != 0.0).unwrap_or(p.len());
    &p[first..]
}

/// `x[k+1] = Ad x[k] + Bd u[k]`, `y[k] = Cd x[k] + Dd u[k]`, with its sample period.
///
/// Coefficients and state live in buffers allocated at construction; stepping is plain
/// loops over them (nalgebra arithmetic on dynamic matrices would allocate).
#[derive(Clone, Debug, PartialEq)]
pub struct DiscreteSs {
    n: usize,
    /// Row-major `n x n`.
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: f64,
    ts: f64,
    x: Vec<f64>,
    scratch: Vec<f64>,
}

impl DiscreteSs {
    /// From discrete matrices (`ad` is `n x n`), state starting at zero.
    pub fn from_parts(
        ad: &DMatrix<f64>,
        bd: &[f64],
        cd: &[f64],
        dd: f64,
        ts: f64,
    ) -> Result<Self, ParamError> {
        sample_period("ts", ts)?;
        let n = ad.nrows();
        if n == 0 || ad.ncols() != n || bd.len() != n || cd.len() != n {
            return Err(ParamError::new("a", "inconsistent state-space dimensions"));
        }
        let mut a = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                a.push(ad[(i, j)]);
            }
        }
        let all = a.iter().chain(bd).chain(cd).chain(std::iter::once(&dd));
        if let Some(x) = all.into_iter().find(|x| !x.is_finite()) {
            return Err(ParamError::new(
                "a",
                format!("discretisation is not finite ({x})"),
            ));
        }
        Ok(Self {
            n,
            a,
            b: bd.to_vec(),
            c: cd.to_vec(),
            d: dd,
            ts,
            x: vec![0.0; n],
            scratch: vec![0.0; n],
        })
    }

    /// The sample period, s.
    pub fn sample_period(&self) -> f64 {
        self.ts
    }

    /// Number of states.
    pub fn order(&self) -> usize {
        self.n
    }

    /// True if the output does not depend on the current input (`Dd == 0`).
    pub fn is_strictly_proper(&self) -> bool {
        self.d == 0.0
    }

    /// `Cd x + Dd u` for the current state.
    #[inline]
    pub fn output(&self, u: f64) -> f64 {
        let mut y = self.d * u;
        for (c, x) in self.c.iter().zip(&self.x) {
            y += c * x;
        }
        y
    }

    /// Advances the state by one sample with input `u`.
    #[inline]
    pub fn advance(&mut self, u: f64) {
        let n = self.n;
        for i in 0..n {
            let row = &self.a[i * n..(i + 1) * n];
            let mut acc = self.b[i] * u;
            for (a, x) in row.iter().zip(&self.x) {
                acc += a * x;
            }
            self.scratch[i] = acc;
        }
        self.x.copy_from_slice(&self.scratch);
    }

    /// Output for input `u` at this sample, then advance: one controller step.
    #[inline]
    pub fn step(&mut self, u: f64) -> f64 {
        let y = self.output(u);
        self.advance(u);
        y
    }

    /// The state vector.
    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// `(Ad, Bd, Cd, Dd)` as nalgebra values, for analysis off the real-time path.
    pub fn matrices(&self) -> (DMatrix<f64>, DVector<f64>, RowDVector<f64>, f64) {
        (
            DMatrix::from_row_slice(self.n, self.n, &self.a),
            DVector::from_column_slice(&self.b),
            RowDVector::from_row_slice(&self.c),
            self.d,
        )
    }

    /// Overwrites the state (e.g. to start from an operating point); `x` must have
    /// [`DiscreteSs::order`] entries.
    pub fn set_state(&mut self, x: &[f64]) {
        self.x.copy_from_slice(x);
    }

    /// Multiplies the state by `factor` (in place, no allocation).
    pub fn scale_state(&mut self, factor: f64) {
        self.x.iter_mut().for_each(|x| *x *= factor);
    }

    /// Zeroes the state.
    pub fn reset(&mut self) {
        self.x.fill(0.0);
    }

    /// `Cd (z I − Ad)^{-1} Bd + Dd` at `z = e^{jωT}`, `omega` in rad/s, or `None` at a
    /// pole. For analysis off the real-time path (allocates).
    pub fn frequency_response(&self, omega: f64) -> Option<Complex<f64>> {
        let (a, b, c, d) = self.matrices();
        let z = Complex::new(0.0, omega * self.ts).exp();
        response(&a, &b, &c, d, z)
    }

    /// Steady-state gain `Cd (I - Ad)^{-1} Bd + Dd`, or `None` with a pole at 1.
    pub fn dc_gain(&self) -> Option<f64> {
        let n = self.n;
        let m = DMatrix::from_fn(n, n, |i, j| f64::from(u8::from(i == j)) - self.a[i * n + j]);
        let x = m.lu().solve(&DVector::from_column_slice(&self.b))?;
        Some(self.d + self.c.iter().zip(x.iter()).map(|(c, x)| c * x).sum::<f64>())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zoh_first_order_matches_exponential() {
        let a = 300.0;
        let ts = 1e-3;
        let sys = ContinuousSs::from_tf(&[a], &[1.0, a]).unwrap();
        let mut d = sys.zoh(ts).unwrap();
        // Unit step: y[k] = 1 - e^{-a k T}, exactly at the samples.
        for k in 0..200 {
            let want = 1.0 - (-a * ts * k as f64).exp();
            let got = d.step(1.0);
            assert!((got - want).abs() < 1e-12, "k={k}: {got} vs {want}");
        }
    }

    #[test]
    fn dc_gain_is_preserved() {
        let sys = ContinuousSs::from_tf(&[2.0, 3.0], &[1.0, 5.743e3, 1.717e8]).unwrap();
        let dc = sys.dc_gain().unwrap();
        assert!((dc - 3.0 / 1.717e8).abs() < 1e-20);
        for ts in [1e-6, 2e-5, 1e-4] {
            let z = sys.zoh(ts).unwrap().dc_gain().unwrap();
            let t = sys.tustin(ts).unwrap().dc_gain().unwrap();
            assert!((z / dc - 1.0).abs() < 1e-9, "zoh {ts}: {z}");
            assert!((t / dc - 1.0).abs() < 1e-9, "tustin {ts}: {t}");
        }
    }

    #[test]
    fn second_order_step_matches_closed_form() {
        let (a1, a0) = (5.743e3, 1.717e8);
        let sys = ContinuousSs::from_tf(&[a0], &[1.0, a1, a0]).unwrap();
        let ts = 1e-5;
        let mut d = sys.zoh(ts).unwrap();
        let wn = f64::sqrt(a0);
        let zeta = a1 / (2.0 * wn);
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        let mut worst: f64 = 0.0;
        for k in 0..2000 {
            let t = k as f64 * ts;
            let want = 1.0
                - (-zeta * wn * t).exp()
                    * ((wd * t).cos() + zeta / (1.0 - zeta * zeta).sqrt() * (wd * t).sin());
            worst = worst.max((d.step(1.0) - want).abs());
        }
        assert!(worst < 1e-9, "{worst}");
    }

    #[test]
    fn biproper_tf_has_feedthrough() {
        // (s + 2)/(s + 1) = 1 + 1/(s + 1).
        let sys = ContinuousSs::from_tf(&[1.0, 2.0], &[1.0, 1.0]).unwrap();
        assert_eq!(sys.dc_gain(), Some(2.0));
        let d = sys.tustin(0.01).unwrap();
        assert!(!d.is_strictly_proper());
        assert!(ContinuousSs::from_tf(&[1.0, 0.0, 0.0], &[1.0, 1.0]).is_err());
        assert!(ContinuousSs::from_tf(&[1.0], &[f64::NAN, 1.0]).is_err());
    }
}
