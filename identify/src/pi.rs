//! Prandtl–Ishlinskii identification from a quasi-static loop (Edardar section 2.7,
//! after Kuhnen): with the thresholds fixed, the output is linear in the play weights,
//! `y ≈ c + Σ w_i H_{r_i}[v]`, so the weights are a least-squares problem. The
//! constraints `w_0 > 0`, `w_i >= 0` keep every segment's slope positive, which is what
//! makes the model invertible by the analytic inverse the controllers use.
use hil_control::hysteresis::{PiOperator, Play, ThresholdConvention};
use nalgebra::{DMatrix, DVector};

use crate::nnls::nnls_normal;
use crate::IdentifyError;

/// Where the plays' thresholds come from.
#[derive(Clone, Debug, PartialEq)]
pub enum Thresholds {
    /// Exactly these (strictly increasing from 0), in the fit's convention.
    Given(Vec<f64>),
    /// `n` thresholds spread evenly over 90 % of the input's largest swing, from 0.
    Spread(usize),
}

/// How to fit.
#[derive(Clone, Debug, PartialEq)]
pub struct PiFitOptions {
    /// The plays' thresholds.
    pub thresholds: Thresholds,
    /// How a threshold maps to a play's half-width.
    pub convention: ThresholdConvention,
    /// Samples by which the output lags the input: 1 for the daemon's cycle, which
    /// measures `y[k]` before it computes and applies `u[k]`.
    pub delay: usize,
    /// Fit a constant sensor offset as well (unconstrained).
    pub fit_offset: bool,
}

impl Default for PiFitOptions {
    fn default() -> Self {
        Self {
            thresholds: Thresholds::Spread(5),
            convention: ThresholdConvention::FullWidth,
            delay: 1,
            fit_offset: true,
        }
    }
}

/// An identified PI model and how well it fits.
#[derive(Clone, Debug, PartialEq)]
pub struct PiFit {
    /// Thresholds, in `convention`.
    pub thresholds: Vec<f64>,
    /// Weights, `w_0 > 0`, the others `>= 0`.
    pub weights: Vec<f64>,
    /// The threshold convention.
    pub convention: ThresholdConvention,
    /// Constant output offset (0 unless fitted).
    pub offset: f64,
    /// RMS of `y − model` over the fitted samples.
    pub rms_residual: f64,
    /// Largest `|y − model|`.
    pub max_abs_residual: f64,
    /// Largest swing of the input between reversals.
    pub swing: f64,
    /// Input reversals found.
    pub reversals: usize,
    /// Indices of the weights the constraints held at zero.
    pub clamped: Vec<usize>,
    /// The input samples fitted (aligned with `measured` and `model`).
    pub input: Vec<f64>,
    /// The measured output at those samples (shifted by the delay).
    pub measured: Vec<f64>,
    /// The model's output at those samples.
    pub model: Vec<f64>,
}

impl PiFit {
    /// The identified operator, zero initial state.
    pub fn operator(&self) -> Result<PiOperator, IdentifyError> {
        PiOperator::new(&self.thresholds, &self.weights, self.convention).map_err(|e| {
            IdentifyError::Invalid {
                field: "weights",
                reason: e.to_string(),
            }
        })
    }
}

/// Fewest samples per play for a fit worth having.
const SAMPLES_PER_PLAY: usize = 50;

pub(crate) fn check_columns(input: &[f64], output: &[f64]) -> Result<(), IdentifyError> {
    if input.len() != output.len() {
        return Err(IdentifyError::Mismatch {
            input: input.len(),
            output: output.len(),
        });
    }
    for (column, xs) in [("input", input), ("output", output)] {
        if let Some(i) = xs.iter().position(|v| !v.is_finite()) {
            return Err(IdentifyError::NotFinite {
                column,
                index: i,
                value: xs[i],
            });
        }
    }
    Ok(())
}

/// Refuses a column that stays at its maximum or minimum: a clamp or a clipped sensor.
/// A triangle touches an extreme for a few samples, a slow sine for a fraction of a
/// percent of its period within one ADC code; a saturated record sits there.
pub(crate) fn check_plateaus(input: &[f64], output: &[f64]) -> Result<(), IdentifyError> {
    let n = input.len();
    let allowed = (n / 50).max(10);
    for (is_input, xs) in [(true, input), (false, output)] {
        let max = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let min = xs.iter().copied().fold(f64::INFINITY, f64::min);
        if max == min {
            continue; // constant: caught as "no reversals" / no excitation
        }
        for (which, value) in [("maximum", max), ("minimum", min)] {
            let samples = xs.iter().filter(|&&v| v == value).count();
            if samples > allowed {
                return Err(if is_input {
                    IdentifyError::SaturatedInput {
                        limit: value,
                        samples,
                    }
                } else {
                    IdentifyError::SaturatedOutput {
                        which,
                        value,
                        samples,
                    }
                });
            }
        }
    }
    Ok(())
}

/// Turning points of `v` (start, every reversal, end), ignoring wiggles below `band`.
pub fn turning_points(v: &[f64], band: f64) -> Vec<f64> {
    let mut pts = vec![v[0]];
    let mut dir = 0.0f64;
    let mut ext = v[0];
    for &x in &v[1..] {
        if dir >= 0.0 && x > ext {
            ext = x;
            if dir == 0.0 && x - v[0] > band {
                dir = 1.0;
            }
        } else if dir <= 0.0 && x < ext {
            ext = x;
            if dir == 0.0 && v[0] - x > band {
                dir = -1.0;
            }
        } else if dir > 0.0 && ext - x > band {
            pts.push(ext);
            dir = -1.0;
            ext = x;
        } else if dir < 0.0 && x - ext > band {
            pts.push(ext);
            dir = 1.0;
            ext = x;
        }
    }
    pts.push(ext);
    pts
}

/// Fits a PI model to `output` driven by `input` (both per sample, from a stage at rest:
/// every play starts at 0).
pub fn fit_pi(input: &[f64], output: &[f64], opts: &PiFitOptions) -> Result<PiFit, IdentifyError> {
    check_columns(input, output)?;
    let n_plays = match &opts.thresholds {
        Thresholds::Given(r) => r.len(),
        Thresholds::Spread(n) => *n,
    };
    if n_plays == 0 {
        return Err(IdentifyError::Invalid {
            field: "plays",
            reason: "at least one play is needed".into(),
        });
    }
    let need = (SAMPLES_PER_PLAY * n_plays).max(200) + opts.delay;
    if input.len() < need {
        return Err(IdentifyError::TooShort {
            samples: input.len(),
            need,
            what: "a PI fit of this many plays",
        });
    }
    check_plateaus(input, output)?;
    let max = input.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = input.iter().copied().fold(f64::INFINITY, f64::min);
    let band = 1e-3 * (max - min);
    let pts = turning_points(input, band.max(f64::MIN_POSITIVE));
    let reversals = pts.len().saturating_sub(2);
    if reversals == 0 {
        return Err(IdentifyError::NoReversals);
    }
    let swing = pts
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max);
    let width = |r: f64| 2.0 * opts.convention.half_width(r);
    let thresholds = match &opts.thresholds {
        Thresholds::Given(r) => {
            PiOperator::new(r, &vec![1.0; r.len()], opts.convention).map_err(|e| {
                IdentifyError::Invalid {
                    field: "thresholds",
                    reason: e.to_string(),
                }
            })?;
            r.clone()
        }
        Thresholds::Spread(n) => {
            // Full widths evenly over 90 % of the swing, so even the widest play moves by
            // enough to be weighed; the convention turns them into thresholds.
            let scale = width(1.0);
            (0..*n)
                .map(|i| 0.9 * swing * i as f64 / *n as f64 / scale)
                .collect()
        }
    };
    for (index, &r) in thresholds.iter().enumerate() {
        // A play moves once a swing exceeds its full width; one that moves over under 5 %
        // of the swing leaves its weight to the noise.
        if width(r) > 0.95 * swing {
            return Err(IdentifyError::ThresholdNotExcited {
                index,
                threshold: r,
                swing,
            });
        }
    }
    // Regressors: each play's output, from rest.
    let mut plays: Vec<Play> = thresholds
        .iter()
        .map(|&r| Play::new(opts.convention.half_width(r), 0.0))
        .collect();
    let cols = n_plays + usize::from(opts.fit_offset);
    let rows = input.len() - opts.delay;
    let mut z = DMatrix::zeros(rows, cols);
    for k in 0..rows {
        for (i, p) in plays.iter_mut().enumerate() {
            z[(k, i)] = p.apply(input[k]);
        }
        if opts.fit_offset {
            z[(k, n_plays)] = 1.0;
        }
    }
    let y = DVector::from_iterator(rows, output[opts.delay..].iter().copied());
    let g = z.transpose() * &z;
    let c = z.transpose() * &y;
    let constrained: Vec<bool> = (0..cols).map(|i| i < n_plays).collect();
    let x = nnls_normal(&g, &c, &constrained)?;
    let weights: Vec<f64> = x.iter().take(n_plays).copied().collect();
    let offset = if opts.fit_offset { x[n_plays] } else { 0.0 };
    if weights[0] <= 0.0 {
        return Err(IdentifyError::NotInvertible { w0: weights[0] });
    }
    let model = &z * &x;
    let resid = &y - &model;
    let rms_residual = (resid.norm_squared() / rows as f64).sqrt();
    let max_abs_residual = resid.amax();
    let clamped = (0..n_plays).filter(|&i| weights[i] == 0.0).collect();
    Ok(PiFit {
        thresholds,
        weights,
        convention: opts.convention,
        offset,
        rms_residual,
        max_abs_residual,
        swing,
        reversals,
        clamped,
        input: input[..rows].to_vec(),
        measured: y.iter().copied().collect(),
        model: model.iter().copied().collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn triangle(amps: &[f64], per: usize) -> Vec<f64> {
        let mut v = Vec::new();
        for &a in amps {
            for k in 0..per {
                let p = k as f64 / per as f64;
                v.push(if p < 0.25 {
                    4.0 * a * p
                } else if p < 0.75 {
                    a * (2.0 - 4.0 * p)
                } else {
                    a * (4.0 * p - 4.0)
                });
            }
        }
        v
    }

    #[test]
    fn recovers_the_weights_of_a_noise_free_operator() {
        let r = [0.0, 0.63, 1.27, 2.54, 4.45];
        let w = [5.88, 1.58, 0.47, 0.98, 0.4];
        let mut op = PiOperator::new(&r, &w, ThresholdConvention::FullWidth).unwrap();
        let v = triangle(&[5.0, 4.0, 3.0, 2.0, 1.0], 2000);
        let mut y = vec![0.0];
        y.extend(v.iter().map(|&x| op.apply(x) + 0.5));
        y.pop();
        let fit = fit_pi(
            &v,
            &y,
            &PiFitOptions {
                thresholds: Thresholds::Given(r.to_vec()),
                ..Default::default()
            },
        )
        .unwrap();
        for (got, want) in fit.weights.iter().zip(w) {
            assert!((got - want).abs() < 1e-9, "{:?}", fit.weights);
        }
        assert!((fit.offset - 0.5).abs() < 1e-9);
        assert!(fit.rms_residual < 1e-9);
    }

    #[test]
    fn refuses_what_it_cannot_fit() {
        let v: Vec<f64> = (0..5000).map(|k| k as f64 * 1e-3).collect();
        let y = v.clone();
        let opts = PiFitOptions::default();
        assert_eq!(fit_pi(&v, &y, &opts), Err(IdentifyError::NoReversals));
        assert!(matches!(
            fit_pi(&v[..100], &y[..100], &opts),
            Err(IdentifyError::TooShort { .. })
        ));
        let v = triangle(&[2.0], 4000);
        let y = v.clone();
        let opts = PiFitOptions {
            thresholds: Thresholds::Given(vec![0.0, 1.0, 4.45]),
            ..Default::default()
        };
        let e = fit_pi(&v, &y, &opts).unwrap_err();
        assert!(
            matches!(e, IdentifyError::ThresholdNotExcited { index: 2, .. }),
            "{e}"
        );
        let clipped: Vec<f64> = v.iter().map(|x| x.min(1.5)).collect();
        let e = fit_pi(&clipped, &y, &PiFitOptions::default()).unwrap_err();
        assert!(matches!(e, IdentifyError::SaturatedInput { .. }), "{e}");
        let e = fit_pi(&v, &clipped, &PiFitOptions::default()).unwrap_err();
        assert!(e.to_string().contains("sensor or ADC is saturated"), "{e}");
    }
}
