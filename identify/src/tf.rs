//! A continuous transfer function fitted to a frequency response: Levy's linearised
//! least squares, then Sanathanan–Koerner iterations, which reweight each point by the
//! previous denominator so the error minimised becomes the true one, relative to `|H|`.
use nalgebra::{Complex, DMatrix, DVector};

use crate::frf::FrfPoint;
use crate::IdentifyError;

/// A fitted `num(s)/den(s)`, descending powers, `den` monic.
#[derive(Clone, Debug, PartialEq)]
pub struct TfFit {
    /// Numerator, descending powers of s.
    pub num: Vec<f64>,
    /// Denominator, descending powers of s, leading 1.
    pub den: Vec<f64>,
    /// RMS of the magnitude error over the fitted points, dB.
    pub rms_error_db: f64,
    /// Largest magnitude error, dB.
    pub max_error_db: f64,
    /// Largest phase error, degrees.
    pub max_error_deg: f64,
    /// Points used.
    pub points: usize,
}

impl TfFit {
    /// `num(jω)/den(jω)` at `f` Hz.
    pub fn response(&self, f: f64) -> Complex<f64> {
        let s = Complex::new(0.0, std::f64::consts::TAU * f);
        poly(&self.num, s) / poly(&self.den, s)
    }

    /// The DC gain `num(0)/den(0)`.
    pub fn dc_gain(&self) -> f64 {
        self.num.last().copied().unwrap_or(0.0) / self.den.last().copied().unwrap_or(f64::NAN)
    }
}

fn poly(c: &[f64], s: Complex<f64>) -> Complex<f64> {
    c.iter().fold(Complex::new(0.0, 0.0), |acc, &a| acc * s + a)
}

/// Fits `(b_m s^m + … + b_0) / (s^n + a_{n−1} s^{n−1} + … + a_0)` to `points`, `zeros = m
/// < poles = n`, minimising the error relative to `|H|` at every point.
pub fn fit_tf(points: &[FrfPoint], poles: usize, zeros: usize) -> Result<TfFit, IdentifyError> {
    if poles == 0 || zeros >= poles {
        return Err(IdentifyError::Invalid {
            field: "order",
            reason: format!(
                "need 1 <= poles and zeros < poles (a strictly proper stage), got {poles} poles, {zeros} zeros"
            ),
        });
    }
    let unknowns = poles + zeros + 1;
    // Each point gives two equations; ask for some redundancy.
    let need = unknowns.div_ceil(2) + 2;
    if points.len() < need {
        return Err(IdentifyError::TooFewPoints {
            what: "a transfer function of this order",
            have: points.len(),
            need,
            why: String::new(),
        });
    }
    // Normalised frequency keeps the powers of s near 1.
    let w0 = (points
        .iter()
        .map(|p| (std::f64::consts::TAU * p.frequency).ln())
        .sum::<f64>()
        / points.len() as f64)
        .exp();
    let mut a_prev: Vec<Complex<f64>> = vec![Complex::new(1.0, 0.0); points.len()];
    let mut theta = DVector::zeros(unknowns);
    for _ in 0..30 {
        let mut m = DMatrix::zeros(2 * points.len(), unknowns);
        let mut rhs = DVector::zeros(2 * points.len());
        for (k, p) in points.iter().enumerate() {
            let s = Complex::new(0.0, std::f64::consts::TAU * p.frequency / w0);
            let h = p.h;
            let weight = 1.0 / (a_prev[k].norm() * h.norm()).max(1e-300);
            // H A − B = 0 with A = s^n + Σ a_i s^i: unknowns a_0..a_{n−1}, b_0..b_m.
            let mut row = vec![Complex::new(0.0, 0.0); unknowns];
            let mut si = Complex::new(1.0, 0.0);
            for slot in row.iter_mut().take(poles) {
                *slot = h * si;
                si *= s;
            }
            let sn = si;
            let mut sj = Complex::new(1.0, 0.0);
            for j in 0..=zeros {
                row[poles + j] = -sj;
                sj *= s;
            }
            let r = -h * sn;
            for (col, v) in row.iter().enumerate() {
                m[(2 * k, col)] = v.re * weight;
                m[(2 * k + 1, col)] = v.im * weight;
            }
            rhs[2 * k] = r.re * weight;
            rhs[2 * k + 1] = r.im * weight;
        }
        let svd = m.svd(true, true);
        let sol = svd
            .solve(&rhs, 1e-12)
            .map_err(|e| IdentifyError::Singular(format!("transfer-function fit: {e}")))?;
        let change = (&sol - &theta).amax() / sol.amax().max(1e-300);
        theta = sol;
        for (k, p) in points.iter().enumerate() {
            let s = Complex::new(0.0, std::f64::consts::TAU * p.frequency / w0);
            let mut acc = Complex::new(0.0, 0.0);
            let mut si = Complex::new(1.0, 0.0);
            for i in 0..poles {
                acc += si * theta[i];
                si *= s;
            }
            a_prev[k] = si + acc;
        }
        if change < 1e-12 {
            break;
        }
    }
    // Back to s: a coefficient of s^i scales by w0^{n−i}.
    let mut den = vec![1.0];
    for i in (0..poles).rev() {
        den.push(theta[i] * w0.powi((poles - i) as i32));
    }
    let num: Vec<f64> = (0..=zeros)
        .rev()
        .map(|j| theta[poles + j] * w0.powi((poles - j) as i32))
        .collect();
    let mut fit = TfFit {
        num,
        den,
        rms_error_db: 0.0,
        max_error_db: 0.0,
        max_error_deg: 0.0,
        points: points.len(),
    };
    let (mut s2, mut mx, mut mp) = (0.0, 0.0f64, 0.0f64);
    for p in points {
        let r = p.h / fit.response(p.frequency);
        let db = 20.0 * r.norm().log10();
        s2 += db * db;
        mx = mx.max(db.abs());
        mp = mp.max(r.arg().to_degrees().abs());
    }
    fit.rms_error_db = (s2 / points.len() as f64).sqrt();
    fit.max_error_db = mx;
    fit.max_error_deg = mp;
    Ok(fit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_the_nano_op65_dynamics_from_exact_points() {
        let (a1, a0, k) = (5.743e3, 1.717e8, 5.88);
        let pts: Vec<FrfPoint> = (0..40)
            .map(|i| {
                let f = 10.0 * 1.15f64.powi(i);
                let s = Complex::new(0.0, std::f64::consts::TAU * f);
                FrfPoint {
                    frequency: f,
                    h: k * a0 / (s * s + a1 * s + a0),
                    magnitude_ci_db: 0.0,
                    phase_ci_deg: 0.0,
                    coherence: 1.0,
                }
            })
            .collect();
        let fit = fit_tf(&pts, 2, 0).unwrap();
        assert!((fit.den[1] / a1 - 1.0).abs() < 1e-8, "{fit:?}");
        assert!((fit.den[2] / a0 - 1.0).abs() < 1e-8, "{fit:?}");
        assert!((fit.dc_gain() / k - 1.0).abs() < 1e-8);
        assert!(fit.max_error_db < 1e-6);
        assert!(fit_tf(&pts[..2], 2, 0).is_err());
        assert!(fit_tf(&pts, 2, 2).is_err());
    }
}
