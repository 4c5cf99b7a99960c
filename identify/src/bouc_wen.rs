//! Bouc–Wen hysteresis of Chen et al.'s (1)–(2) from a quasi-static loop.
//!
//! Slow enough that the mechanics follow the force, (1) gives `x = d u − h`, and (2) is
//! rate-independent: `dh/du = α d − β s h − γ |h|` with `s = sgn(u̇)`. So along the
//! record `x'(u) = d(1 − α) + β s h + γ |h|`, `h = d u − x`: for a fixed `d` this is linear
//! in `(d(1 − α), β, γ)`. A scan over `d` of that regression gives the start; the four
//! parameters are then refined on the output error itself (the model's loop against the
//! measured one), by Nelder–Mead, which needs no derivative of the noisy record.
use nalgebra::{Matrix3, Vector3};

use crate::pi::{check_columns, check_plateaus, turning_points};
use crate::IdentifyError;

/// Identified Bouc–Wen parameters and how well they fit.
#[derive(Clone, Debug, PartialEq)]
pub struct BoucWenFit {
    /// Piezoelectric coefficient `d` (output per input unit).
    pub d: f64,
    /// `α`.
    pub alpha: f64,
    /// `β`, per input unit.
    pub beta: f64,
    /// `γ`, per input unit.
    pub gamma: f64,
    /// Output offset.
    pub offset: f64,
    /// RMS of measured − model.
    pub rms_residual: f64,
    /// The input samples fitted.
    pub input: Vec<f64>,
    /// The measured output at those samples.
    pub measured: Vec<f64>,
    /// The model's output.
    pub model: Vec<f64>,
}

/// `x = d u − h` along `u` from `h = 0`, (2) integrated in `u` by RK4 (4 steps per sample).
pub fn simulate(u: &[f64], d: f64, alpha: f64, beta: f64, gamma: f64) -> Vec<f64> {
    let mut h = 0.0f64;
    // From rest at 0, so the first sample's step counts too.
    let mut prev = 0.0;
    let mut out = Vec::with_capacity(u.len());
    for &v in u {
        let du = v - prev;
        if du != 0.0 {
            let s = du.signum();
            let f = |h: f64| alpha * d - beta * s * h - gamma * h.abs();
            let steps = 4;
            let step = du / steps as f64;
            for _ in 0..steps {
                let k1 = f(h);
                let k2 = f(h + 0.5 * step * k1);
                let k3 = f(h + 0.5 * step * k2);
                let k4 = f(h + step * k3);
                h += step / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            }
        }
        out.push(d * v - h);
        prev = v;
    }
    out
}

fn cost(u: &[f64], y: &[f64], p: &[f64; 4]) -> (f64, f64) {
    let [d, alpha, beta, gamma] = *p;
    if !(beta > 0.0 && gamma.abs() <= beta && d.is_finite() && alpha.is_finite()) {
        return (f64::INFINITY, 0.0);
    }
    let x = simulate(u, d, alpha, beta, gamma);
    let offset = y.iter().zip(&x).map(|(a, b)| a - b).sum::<f64>() / y.len() as f64;
    let j = y
        .iter()
        .zip(&x)
        .map(|(a, b)| (a - b - offset).powi(2))
        .sum::<f64>();
    (j, offset)
}

fn nelder_mead(f: impl Fn(&[f64; 4]) -> f64, start: [f64; 4], scale: [f64; 4]) -> [f64; 4] {
    let mut pts: Vec<([f64; 4], f64)> = Vec::with_capacity(5);
    pts.push((start, f(&start)));
    for i in 0..4 {
        let mut p = start;
        p[i] += scale[i];
        pts.push((p, f(&p)));
    }
    for _ in 0..600 {
        pts.sort_by(|a, b| a.1.total_cmp(&b.1));
        let spread = (pts[4].1 - pts[0].1).abs();
        if spread <= 1e-9 * pts[0].1.abs().max(1e-300) {
            break;
        }
        let mut c = [0.0; 4];
        for p in &pts[..4] {
            for (ci, pi) in c.iter_mut().zip(p.0) {
                *ci += pi / 4.0;
            }
        }
        let at = |t: f64| {
            let mut p = [0.0; 4];
            for i in 0..4 {
                p[i] = c[i] + t * (pts[4].0[i] - c[i]);
            }
            p
        };
        let r = at(-1.0);
        let fr = f(&r);
        if fr < pts[0].1 {
            let e = at(-2.0);
            let fe = f(&e);
            pts[4] = if fe < fr { (e, fe) } else { (r, fr) };
        } else if fr < pts[3].1 {
            pts[4] = (r, fr);
        } else {
            let k = at(0.5);
            let fk = f(&k);
            if fk < pts[4].1 {
                pts[4] = (k, fk);
            } else {
                let best = pts[0].0;
                for p in pts.iter_mut().skip(1) {
                    for (pi, bi) in p.0.iter_mut().zip(best) {
                        *pi = bi + 0.5 * (*pi - bi);
                    }
                    p.1 = f(&p.0);
                }
            }
        }
    }
    pts.sort_by(|a, b| a.1.total_cmp(&b.1));
    pts[0].0
}

/// Fits (1)–(2) to a quasi-static loop: `output` driven by `input` from rest, `delay`
/// samples behind it.
pub fn fit_bouc_wen(
    input: &[f64],
    output: &[f64],
    delay: usize,
) -> Result<BoucWenFit, IdentifyError> {
    check_columns(input, output)?;
    let need = 500 + delay;
    if input.len() < need {
        return Err(IdentifyError::TooShort {
            samples: input.len(),
            need,
            what: "a Bouc–Wen fit",
        });
    }
    check_plateaus(input, output)?;
    let (lo, hi) = input
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if turning_points(input, 1e-3 * (hi - lo)).len() < 3 {
        return Err(IdentifyError::NoReversals);
    }
    let n = input.len() - delay;
    let u = &input[..n];
    let y = &output[delay..];
    // Slopes over a few samples either side, where the input moves.
    let w = (n / 2000).max(2);
    let (ylo, yhi) = y
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let gain = (yhi - ylo) / (hi - lo);
    let mut rows = Vec::new();
    for k in w..n - w {
        let du = u[k + w] - u[k - w];
        let same_direction = (u[k] - u[k - w]) * (u[k + w] - u[k]) > 0.0;
        if du.abs() > 1e-6 * (hi - lo) && same_direction {
            rows.push((k, du.signum(), (y[k + w] - y[k - w]) / du));
        }
    }
    if rows.len() < 50 {
        return Err(IdentifyError::TooShort {
            samples: rows.len(),
            need: 50,
            what: "the moving part of a Bouc–Wen loop",
        });
    }
    // The offset is unknown here: take the output relative to its value at the start
    // (the stage at rest near u = 0, h = 0); the refinement fits the offset itself.
    let y0 = y[0];
    let regress = |d: f64| -> (f64, [f64; 3]) {
        let mut m = Matrix3::zeros();
        let mut r = Vector3::zeros();
        for &(k, s, slope) in &rows {
            let h = d * u[k] - (y[k] - y0);
            let v = Vector3::new(1.0, s * h, h.abs());
            m += v * v.transpose();
            r += v * slope;
        }
        match m.lu().solve(&r) {
            Some(c) => {
                let res: f64 = rows
                    .iter()
                    .map(|&(k, s, slope)| {
                        let h = d * u[k] - (y[k] - y0);
                        (slope - c[0] - c[1] * s * h - c[2] * h.abs()).powi(2)
                    })
                    .sum();
                (res, [c[0], c[1], c[2]])
            }
            None => (f64::INFINITY, [0.0; 3]),
        }
    };
    let mut best = (f64::INFINITY, gain, [0.0; 3]);
    for i in 0..=200 {
        // d from a fifth to five times the loop's mean slope.
        let d = gain * (0.2f64).powf(1.0 - i as f64 / 100.0);
        let (res, c) = regress(d);
        if res < best.0 {
            best = (res, d, c);
        }
    }
    let (_, d0, [c0, b0, g0]) = best;
    let alpha0 = 1.0 - c0 / d0;
    let b0 = b0.max(1e-6 / (hi - lo));
    let g0 = g0.clamp(-b0, b0);
    let start = [d0, alpha0, b0, g0];
    let scale = [0.05 * d0, 0.05, 0.1 * b0, 0.1 * b0];
    // (2) is rate-independent, so the refinement may integrate over every m-th sample:
    // a few thousand keep each reversal's peak to within a fraction of a percent.
    let m = (n / 5000).max(1);
    let us: Vec<f64> = u.iter().step_by(m).copied().collect();
    let ys: Vec<f64> = y.iter().step_by(m).copied().collect();
    let p = nelder_mead(|p| cost(&us, &ys, p).0, start, scale);
    let (j, offset) = cost(u, y, &p);
    if !j.is_finite() {
        return Err(IdentifyError::Singular(
            "the Bouc–Wen fit found no parameters with beta > 0 and |gamma| <= beta".into(),
        ));
    }
    let model: Vec<f64> = simulate(u, p[0], p[1], p[2], p[3])
        .into_iter()
        .map(|x| x + offset)
        .collect();
    Ok(BoucWenFit {
        d: p[0],
        alpha: p[1],
        beta: p[2],
        gamma: p[3],
        offset,
        rms_residual: (j / n as f64).sqrt(),
        input: u.to_vec(),
        measured: y.to_vec(),
        model,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_chens_parameters_from_an_exact_loop() {
        let (d, a, b, g) = (8.209e-7, 0.4297, 0.03438, -0.002865);
        let u: Vec<f64> = (0..8_000)
            .map(|k| {
                let p = (k % 4_000) as f64 / 4_000.0;
                let amp = if k < 4_000 { 100.0 } else { 50.0 };
                amp * if p < 0.25 {
                    4.0 * p
                } else if p < 0.75 {
                    2.0 - 4.0 * p
                } else {
                    4.0 * p - 4.0
                }
            })
            .collect();
        let x = simulate(&u, d, a, b, g);
        let fit = fit_bouc_wen(&u, &x, 0).unwrap();
        assert!((fit.d / d - 1.0).abs() < 1e-3, "{fit:?}");
        assert!((fit.alpha / a - 1.0).abs() < 1e-3);
        assert!((fit.beta / b - 1.0).abs() < 1e-2);
        assert!((fit.gamma - g).abs() < 0.02 * b);
    }
}
