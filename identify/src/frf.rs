//! Frequency responses from records: one sine fit per stepped-sine frequency (with a
//! confidence band from the spread over periods), or Welch-averaged spectra for broadband
//! excitation (H1 with coherence); and what a Bode plot is read for, the resonance and
//! the −3 dB bandwidth.
use std::f64::consts::{PI, TAU};

use nalgebra::{Complex, Matrix3, Vector3};

use crate::fft::fft;
use crate::pi::check_columns;
use crate::IdentifyError;

/// One point of a frequency response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrfPoint {
    /// Hz.
    pub frequency: f64,
    /// Output over input.
    pub h: Complex<f64>,
    /// Half-width of the 95 % band on the magnitude, dB (NaN: not estimated).
    pub magnitude_ci_db: f64,
    /// Half-width of the 95 % band on the phase, degrees.
    pub phase_ci_deg: f64,
    /// Coherence in [0, 1]: for a stepped sine, the share of the output's variance at
    /// the excitation frequency; for Welch, the magnitude-squared coherence.
    pub coherence: f64,
}

impl FrfPoint {
    /// `20 log10 |H|`.
    pub fn magnitude_db(&self) -> f64 {
        20.0 * self.h.norm().log10()
    }
    /// `arg H`, degrees in (−180, 180].
    pub fn phase_deg(&self) -> f64 {
        self.h.arg().to_degrees()
    }
}

/// Unwrapped phases of `points`, degrees, starting within (−180, 180].
pub fn unwrapped_phase_deg(points: &[FrfPoint]) -> Vec<f64> {
    let mut out = Vec::with_capacity(points.len());
    let mut prev: Option<f64> = None;
    for p in points {
        let mut ph = p.phase_deg();
        if let Some(q) = prev {
            while ph - q > 180.0 {
                ph -= 360.0;
            }
            while ph - q < -180.0 {
                ph += 360.0;
            }
        }
        out.push(ph);
        prev = Some(ph);
    }
    out
}

/// The samples `[from, to)` of one stepped-sine frequency.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SineWindow {
    /// Hz.
    pub frequency: f64,
    /// First sample.
    pub from: usize,
    /// One past the last sample.
    pub to: usize,
}

/// Least-squares phasor of `x[from..to]` at `w` rad/sample (`x ≈ Re{X e^{j w k}} + c`),
/// and the residual variance.
fn phasor(x: &[f64], w: f64, from: usize, to: usize) -> (Complex<f64>, f64, f64) {
    let mut m = Matrix3::zeros();
    let mut r = Vector3::zeros();
    for (k, &xk) in x.iter().enumerate().take(to).skip(from) {
        let (s, c) = (w * k as f64).sin_cos();
        let v = Vector3::new(c, s, 1.0);
        m += v * v.transpose();
        r += v * xk;
    }
    let sol = m.lu().solve(&r).unwrap_or_else(Vector3::zeros);
    let n = (to - from) as f64;
    let mean = x[from..to].iter().sum::<f64>() / n;
    let var = x[from..to].iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    // x = a cos + b sin = Re{(a − j b) e^{jwk}}.
    (Complex::new(sol[0], -sol[1]), var, sol[2])
}

/// The response at each stepped-sine window: output phasor over input phasor, from
/// least-squares sine fits (exact for a window of any length). The band comes from the
/// scatter of the per-period estimates.
pub fn stepped_sine(
    input: &[f64],
    output: &[f64],
    rate: f64,
    windows: &[SineWindow],
) -> Result<Vec<FrfPoint>, IdentifyError> {
    check_columns(input, output)?;
    let mut out = Vec::with_capacity(windows.len());
    for win in windows {
        let per = rate / win.frequency;
        if win.to > input.len() || win.to <= win.from || ((win.to - win.from) as f64) < per {
            return Err(IdentifyError::TooShort {
                samples: input.len().min(win.to).saturating_sub(win.from),
                need: per.ceil() as usize,
                what: "one period of the stepped sine",
            });
        }
        if per < 2.0 {
            return Err(IdentifyError::Invalid {
                field: "frequency",
                reason: format!(
                    "{} Hz is beyond Nyquist ({} Hz at {rate} Hz)",
                    win.frequency,
                    rate / 2.0
                ),
            });
        }
        let w = TAU * win.frequency / rate;
        let (u, _, _) = phasor(input, w, win.from, win.to);
        let (y, y_var, _) = phasor(output, w, win.from, win.to);
        let u_amp = u.norm();
        let in_range = input[win.from..win.to]
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        if u_amp <= 1e-9 * in_range.max(1e-300) || u_amp == 0.0 {
            return Err(IdentifyError::NoExcitation {
                frequency: win.frequency,
                amplitude: u_amp,
            });
        }
        let h = y / u;
        let periods = ((win.to - win.from) as f64 / per).floor() as usize;
        let (mut ci_db, mut ci_deg) = (f64::NAN, f64::NAN);
        if periods >= 3 {
            let (mut s_db, mut s2_db, mut s_ph, mut s2_ph) = (0.0, 0.0, 0.0, 0.0);
            for p in 0..periods {
                let a = win.from + (p as f64 * per).round() as usize;
                let b = (win.from + ((p + 1) as f64 * per).round() as usize).min(win.to);
                let (up, _, _) = phasor(input, w, a, b);
                let (yp, _, _) = phasor(output, w, a, b);
                let hp = yp / up / h;
                let db = 20.0 * hp.norm().log10();
                let ph = hp.arg().to_degrees();
                s_db += db;
                s2_db += db * db;
                s_ph += ph;
                s2_ph += ph * ph;
            }
            let n = periods as f64;
            let sd = |s: f64, s2: f64| ((s2 - s * s / n) / (n - 1.0)).max(0.0).sqrt();
            ci_db = 1.96 * sd(s_db, s2_db) / n.sqrt();
            ci_deg = 1.96 * sd(s_ph, s2_ph) / n.sqrt();
        }
        let coherence = if y_var > 0.0 {
            (0.5 * y.norm_sqr() / y_var).min(1.0)
        } else {
            0.0
        };
        out.push(FrfPoint {
            frequency: win.frequency,
            h,
            magnitude_ci_db: ci_db,
            phase_ci_deg: ci_deg,
            coherence,
        });
    }
    Ok(out)
}

/// Welch's estimate: Hann-windowed segments of `segment` samples (a power of two), half
/// overlapping; `H1 = S_uy / S_uu` and the coherence at every bin from `rate/segment` up
/// to Nyquist. Bins where the input has less than `1e-10` of its peak power are left out.
pub fn welch(
    input: &[f64],
    output: &[f64],
    rate: f64,
    segment: usize,
) -> Result<Vec<FrfPoint>, IdentifyError> {
    check_columns(input, output)?;
    if !segment.is_power_of_two() || segment < 16 {
        return Err(IdentifyError::Invalid {
            field: "segment",
            reason: format!("must be a power of two of at least 16, got {segment}"),
        });
    }
    if input.len() < 2 * segment {
        return Err(IdentifyError::TooShort {
            samples: input.len(),
            need: 2 * segment,
            what: "a Welch estimate with this segment length",
        });
    }
    let win: Vec<f64> = (0..segment)
        .map(|k| 0.5 - 0.5 * (TAU * k as f64 / segment as f64).cos())
        .collect();
    let half = segment / 2;
    let (mut suu, mut syy) = (vec![0.0; half + 1], vec![0.0; half + 1]);
    let mut suy = vec![Complex::new(0.0, 0.0); half + 1];
    let mut count = 0usize;
    let mut start = 0;
    let mut bu = vec![Complex::new(0.0, 0.0); segment];
    let mut by = bu.clone();
    while start + segment <= input.len() {
        let mu = input[start..start + segment].iter().sum::<f64>() / segment as f64;
        let my = output[start..start + segment].iter().sum::<f64>() / segment as f64;
        for k in 0..segment {
            bu[k] = Complex::new((input[start + k] - mu) * win[k], 0.0);
            by[k] = Complex::new((output[start + k] - my) * win[k], 0.0);
        }
        fft(&mut bu);
        fft(&mut by);
        for k in 0..=half {
            suu[k] += bu[k].norm_sqr();
            syy[k] += by[k].norm_sqr();
            suy[k] += bu[k].conj() * by[k];
        }
        count += 1;
        start += half;
    }
    let peak = suu.iter().copied().fold(0.0, f64::max);
    let mut out = Vec::new();
    for k in 1..half {
        if suu[k] <= 1e-10 * peak || syy[k] == 0.0 {
            continue;
        }
        let h = suy[k] / suu[k];
        let coh = (suy[k].norm_sqr() / (suu[k] * syy[k])).min(1.0);
        // Bendat & Piersol: the relative random error of |H1| is
        // sqrt((1 − γ²) / (2 n γ²)).
        let rel = ((1.0 - coh) / (2.0 * count as f64 * coh.max(1e-12))).sqrt();
        let ci_db = 1.96 * 20.0 / std::f64::consts::LN_10 * rel;
        out.push(FrfPoint {
            frequency: k as f64 * rate / segment as f64,
            h,
            magnitude_ci_db: ci_db,
            phase_ci_deg: (1.96 * rel).min(PI).to_degrees(),
            coherence: coh,
        });
    }
    Ok(out)
}

/// Removes the sample-and-hold from a response measured as `u[k] → y[k]` in a loop at
/// `rate`: the zero-order hold's `e^{−jωT/2} sinc(ωT/2)`, so the result compares with the
/// continuous-time stage (the aliased terms are neglected; they are small well below
/// Nyquist).
pub fn remove_zero_order_hold(points: &[FrfPoint], rate: f64) -> Vec<FrfPoint> {
    points
        .iter()
        .map(|p| {
            let x = PI * p.frequency / rate;
            let hold = Complex::from_polar(x.sin() / x, -x);
            FrfPoint {
                h: p.h / hold,
                ..*p
            }
        })
        .collect()
}

/// Where the magnitude peaks, if it peaks inside the measured band by more than 0.5 dB
/// over the lowest frequency: `(frequency Hz, magnitude dB)`. Refined by fitting
/// `1/|H|²` as a quadratic in `ω²` through the peak and its neighbours, which is exact for
/// a second-order resonance and so does not need a dense sweep.
pub fn resonance(points: &[FrfPoint]) -> Option<(f64, f64)> {
    if points.len() < 3 {
        return None;
    }
    let db: Vec<f64> = points.iter().map(FrfPoint::magnitude_db).collect();
    let i = (0..db.len()).max_by(|&a, &b| db[a].total_cmp(&db[b]))?;
    if i == 0 || i + 1 == db.len() || db[i] < db[0] + 0.5 {
        return None;
    }
    let x: Vec<f64> = (i - 1..=i + 1)
        .map(|j| points[j].frequency.powi(2))
        .collect();
    let y: Vec<f64> = (i - 1..=i + 1)
        .map(|j| 1.0 / points[j].h.norm_sqr())
        .collect();
    let d1 = (y[1] - y[0]) / (x[1] - x[0]);
    let d2 = (y[2] - y[1]) / (x[2] - x[1]);
    let a = (d2 - d1) / (x[2] - x[0]);
    let b = d1 - a * (x[0] + x[1]);
    let c = y[0] - a * x[0] * x[0] - b * x[0];
    let xv = -b / (2.0 * a);
    let yv = c - b * b / (4.0 * a);
    if a <= 0.0 || yv <= 0.0 || !(x[0]..=x[2]).contains(&xv) {
        return Some((points[i].frequency, db[i]));
    }
    Some((xv.sqrt(), -10.0 * yv.log10()))
}

/// The first frequency where the magnitude falls 3 dB below its value at the lowest
/// measured frequency, interpolated in log frequency; `None` if it never does.
pub fn bandwidth_3db(points: &[FrfPoint]) -> Option<f64> {
    let db: Vec<f64> = points.iter().map(FrfPoint::magnitude_db).collect();
    let level = db.first()? - 3.0;
    for i in 1..db.len() {
        if db[i] < level {
            let (f0, f1) = (points[i - 1].frequency.ln(), points[i].frequency.ln());
            let t = (db[i - 1] - level) / (db[i - 1] - db[i]);
            return Some((f0 + t * (f1 - f0)).exp());
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stepped_sine_through_a_known_gain_and_delay() {
        let rate = 10_000.0;
        let f = 123.0;
        let n = 10_000;
        let u: Vec<f64> = (0..n).map(|k| (TAU * f * k as f64 / rate).sin()).collect();
        // y[k] = 2 u[k − 3] + 0.1
        let y: Vec<f64> = (0..n)
            .map(|k| if k >= 3 { 2.0 * u[k - 3] + 0.1 } else { 0.1 })
            .collect();
        let pts = stepped_sine(
            &u,
            &y,
            rate,
            &[SineWindow {
                frequency: f,
                from: 100,
                to: n,
            }],
        )
        .unwrap();
        let want = Complex::from_polar(2.0, -TAU * f * 3.0 / rate);
        assert!((pts[0].h - want).norm() < 1e-9, "{:?}", pts[0]);
        assert!(pts[0].magnitude_ci_db < 1e-6 && pts[0].coherence > 0.999);
        let e = stepped_sine(
            &vec![0.0; n],
            &y,
            rate,
            &[SineWindow {
                frequency: f,
                from: 0,
                to: n,
            }],
        )
        .unwrap_err();
        assert!(matches!(e, IdentifyError::NoExcitation { .. }), "{e}");
    }

    #[test]
    fn welch_recovers_a_first_order_filter() {
        // y[k] = 0.9 y[k−1] + 0.1 u[k−1], driven by a deterministic pseudo-random input.
        let n = 1 << 16;
        let mut s: u64 = 12345;
        let u: Vec<f64> = (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                if s >> 63 == 1 {
                    1.0
                } else {
                    -1.0
                }
            })
            .collect();
        let mut y = vec![0.0; n];
        for k in 1..n {
            y[k] = 0.9 * y[k - 1] + 0.1 * u[k - 1];
        }
        let pts = welch(&u, &y, 1000.0, 1024).unwrap();
        for p in pts.iter().filter(|p| p.frequency < 300.0) {
            let z = Complex::from_polar(1.0, TAU * p.frequency / 1000.0);
            let want = 0.1 / (z - 0.9);
            assert!((p.h - want).norm() / want.norm() < 0.02, "{p:?} vs {want}");
            assert!(p.coherence > 0.97);
        }
    }

    #[test]
    fn resonance_and_bandwidth_of_a_second_order_system() {
        let (wn, zeta) = (TAU * 100.0, 0.1);
        let pts: Vec<FrfPoint> = (0..700)
            .map(|i| {
                let f = 1.01f64.powi(i);
                let s = Complex::new(0.0, TAU * f);
                FrfPoint {
                    frequency: f,
                    h: wn * wn / (s * s + 2.0 * zeta * wn * s + wn * wn),
                    magnitude_ci_db: 0.0,
                    phase_ci_deg: 0.0,
                    coherence: 1.0,
                }
            })
            .collect();
        let (fr, peak) = resonance(&pts).unwrap();
        let want = 100.0 * (1.0 - 2.0 * zeta * zeta).sqrt();
        assert!((fr - want).abs() < 0.05, "{fr} vs {want}");
        let want_db = -20.0 * (2.0 * zeta * (1.0 - zeta * zeta).sqrt()).log10();
        assert!((peak - want_db).abs() < 0.01);
        let bw = bandwidth_3db(&pts).unwrap();
        // The −3 dB frequency of this system, from |H|² = 1/2 solved for ω/ωn.
        let x2 = 1.0 - 2.0 * zeta * zeta + ((1.0 - 2.0 * zeta * zeta).powi(2) + 1.0).sqrt();
        assert!((bw - 100.0 * x2.sqrt()).abs() < 0.2, "{bw}");
    }
}
