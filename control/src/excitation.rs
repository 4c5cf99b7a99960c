//! Excitation signals for identifying a stage: steps, chirps, PRBS, Schroeder
//! multisines, stepped sines, triangles of several amplitudes, and recorded signals.
//!
//! Everything a waveform needs is computed when it is built (the PRBS period, the
//! multisine's phases, the stepped sine's segment times, a file's samples), so
//! [`Excitation::eval`] only indexes and evaluates: it runs in the real-time cycle.
//! Values are unit-amplitude shapes scaled by the caller's amplitude unless said otherwise;
//! offsets are added by [`crate::reference::Reference`].

use std::f64::consts::{PI, TAU};
use std::path::Path;

use crate::error::{finite, non_negative, positive, ParamError};
use crate::reference::{RefSample, SineComponent};

/// How a chirp's instantaneous frequency moves from start to end.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Sweep {
    /// `f(t) = f0 + (f1 − f0) t / T`.
    #[default]
    Linear,
    /// `f(t) = f0 (f1/f0)^(t/T)`: equal time per decade, as a Bode plot is read.
    Logarithmic,
}

/// One frequency of a [`Excitation::SteppedSine`]: the sine starts at zero phase at
/// `start`, the analysis window is `[measure_from, end)`, a whole number of periods.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Frequency, Hz.
    pub frequency: f64,
    /// When the segment starts, s.
    pub start: f64,
    /// Where the transient is over and the analysis window starts, s.
    pub measure_from: f64,
    /// When the segment ends, s.
    pub end: f64,
}

/// An excitation waveform, already precomputed.
#[derive(Clone, Debug, PartialEq)]
pub enum Excitation {
    /// `0` before `delay`, then `amplitude`; with a settle time the step returns to 0
    /// after it and repeats every `2·settle`, so step responses can be averaged.
    Step {
        /// Height of the step.
        amplitude: f64,
        /// Time of the first step, s.
        delay: f64,
        /// How long each level is held, s; none: held to the end.
        settle: Option<f64>,
    },
    /// `amplitude · sin φ(t)` with the frequency swept from `f0` to `f1` over `duration`;
    /// 0 afterwards.
    Chirp {
        /// Peak value.
        amplitude: f64,
        /// Start frequency, Hz.
        f0: f64,
        /// End frequency, Hz.
        f1: f64,
        /// Sweep time, s.
        duration: f64,
        /// Linear or logarithmic.
        sweep: Sweep,
    },
    /// A maximum-length sequence of ±`amplitude`, one bit per `1/clock` s, repeating.
    Prbs {
        /// Level.
        amplitude: f64,
        /// Bit rate, Hz.
        clock: f64,
        /// One period of the sequence, ±1.
        bits: Vec<i8>,
    },
    /// A sum of sines (a multisine or a user's list).
    Sines(Vec<SineComponent>),
    /// Sines at one frequency after another, each for a whole number of periods.
    SteppedSine {
        /// Peak value.
        amplitude: f64,
        /// The frequencies in time order.
        segments: Vec<Segment>,
    },
    /// One triangle period per amplitude: 0 → +a → −a → 0, then 0 after the last.
    Triangles {
        /// Peak of each period, in order.
        amplitudes: Vec<f64>,
        /// Frequency of each period, Hz.
        frequency: f64,
    },
    /// Recorded samples, linearly interpolated; the last value is held after the end.
    Samples {
        /// Sample rate of `values`, Hz.
        rate: f64,
        /// The samples, already scaled.
        values: Vec<f64>,
    },
}

/// The longest PRBS register: 2^20 − 1 bits (8 MB would be a lot to hold per run).
pub const MAX_PRBS_ORDER: u32 = 20;
/// The most sines a multisine may have: each is evaluated every cycle.
pub const MAX_SINES: usize = 256;
/// The most samples a file signal may hold (8 M: 64 MB of f64).
pub const MAX_FILE_SAMPLES: usize = 1 << 23;

/// Feedback taps of maximum-length Fibonacci LFSRs (x^n + x^t + 1, or four taps), by order.
fn lfsr_taps(order: u32) -> &'static [u32] {
    match order {
        2 => &[2, 1],
        3 => &[3, 2],
        4 => &[4, 3],
        5 => &[5, 3],
        6 => &[6, 5],
        7 => &[7, 6],
        8 => &[8, 6, 5, 4],
        9 => &[9, 5],
        10 => &[10, 7],
        11 => &[11, 9],
        12 => &[12, 11, 10, 4],
        13 => &[13, 12, 11, 8],
        14 => &[14, 13, 12, 2],
        15 => &[15, 14],
        16 => &[16, 15, 13, 4],
        17 => &[17, 14],
        18 => &[18, 11],
        19 => &[19, 18, 17, 14],
        _ => &[20, 17],
    }
}

impl Excitation {
    /// A step of `amplitude` at `delay`, optionally returning every `settle` seconds.
    pub fn step(amplitude: f64, delay: f64, settle: Option<f64>) -> Result<Self, ParamError> {
        finite("amplitude", amplitude)?;
        non_negative("delay", delay)?;
        if let Some(s) = settle {
            positive("settle", s)?;
        }
        Ok(Self::Step {
            amplitude,
            delay,
            settle,
        })
    }

    /// A chirp from `f0` to `f1` Hz over `duration` s.
    pub fn chirp(
        amplitude: f64,
        f0: f64,
        f1: f64,
        duration: f64,
        sweep: Sweep,
    ) -> Result<Self, ParamError> {
        non_negative("amplitude", amplitude)?;
        positive("duration", duration)?;
        match sweep {
            Sweep::Linear => {
                non_negative("start_frequency", f0)?;
                non_negative("end_frequency", f1)?;
            }
            Sweep::Logarithmic => {
                positive("start_frequency", f0)?;
                positive("end_frequency", f1)?;
            }
        }
        if f0 == f1 {
            return Err(ParamError::new(
                "end_frequency",
                format!("equals start_frequency ({f0} Hz): that is a sine, not a sweep"),
            ));
        }
        Ok(Self::Chirp {
            amplitude,
            f0,
            f1,
            duration,
            sweep,
        })
    }

    /// A maximum-length sequence from an `order`-bit register, `clock` bits per second.
    pub fn prbs(amplitude: f64, clock: f64, order: u32) -> Result<Self, ParamError> {
        non_negative("amplitude", amplitude)?;
        positive("clock_frequency", clock)?;
        if !(2..=MAX_PRBS_ORDER).contains(&order) {
            return Err(ParamError::new(
                "order",
                format!("must be in 2..={MAX_PRBS_ORDER}, got {order}"),
            ));
        }
        let taps = lfsr_taps(order);
        let len = (1usize << order) - 1;
        let mut state: u32 = 1;
        let mut bits = Vec::with_capacity(len);
        for _ in 0..len {
            let fb = taps
                .iter()
                .fold(0u32, |acc, &t| acc ^ (state >> (order - t)) & 1);
            bits.push(if state & 1 == 1 { 1 } else { -1 });
            state = (state >> 1) | (fb << (order - 1));
        }
        Ok(Self::Prbs {
            amplitude,
            clock,
            bits,
        })
    }

    /// A Schroeder-phased multisine: equal sines at every multiple of `resolution` in
    /// `[low, high]`, scaled so the peak over one period is `amplitude`. Returns it with
    /// its crest factor (peak over RMS).
    pub fn multisine(
        amplitude: f64,
        low: f64,
        high: f64,
        resolution: f64,
    ) -> Result<(Self, f64), ParamError> {
        non_negative("amplitude", amplitude)?;
        positive("resolution", resolution)?;
        positive("band[0]", low)?;
        positive("band[1]", high)?;
        if high < low {
            return Err(ParamError::new(
                "band",
                format!("[{low}, {high}] Hz: the upper edge is below the lower"),
            ));
        }
        let k0 = (low / resolution).ceil().max(1.0) as usize;
        let k1 = (high / resolution).floor() as usize;
        if k1 < k0 {
            return Err(ParamError::new(
                "resolution",
                format!("{resolution} Hz puts no line in the band [{low}, {high}] Hz"),
            ));
        }
        let n = k1 - k0 + 1;
        if n > MAX_SINES {
            return Err(ParamError::new(
                "resolution",
                format!(
                    "{resolution} Hz gives {n} lines in [{low}, {high}] Hz; at most {MAX_SINES} (each is evaluated every cycle)"
                ),
            ));
        }
        // Schroeder's phases keep the peak low for a flat amplitude spectrum.
        let mut cs: Vec<SineComponent> = (0..n)
            .map(|i| SineComponent {
                amplitude: 1.0,
                frequency: (k0 + i) as f64 * resolution,
                phase: -PI * (i * (i + 1)) as f64 / n as f64,
            })
            .collect();
        // The peak over one period, from a grid fine enough for the highest line.
        let period = 1.0 / resolution;
        let m = (40 * (k1 + 1)).max(2000);
        let mut peak: f64 = 0.0;
        for j in 0..m {
            let t = period * j as f64 / m as f64;
            let v: f64 = cs
                .iter()
                .map(|c| (TAU * c.frequency * t + c.phase).sin())
                .sum();
            peak = peak.max(v.abs());
        }
        let rms = (n as f64 / 2.0).sqrt();
        let scale = if peak > 0.0 { amplitude / peak } else { 0.0 };
        for c in &mut cs {
            c.amplitude = scale;
        }
        Ok((Self::Sines(cs), peak / rms))
    }

    /// Sines of `amplitude` at `frequencies`, each for `settle_periods + periods` whole
    /// periods (the analysis uses the last `periods`), one after another from t = 0.
    pub fn stepped_sine(
        amplitude: f64,
        frequencies: &[f64],
        periods: u32,
        settle_periods: u32,
    ) -> Result<Self, ParamError> {
        non_negative("amplitude", amplitude)?;
        if frequencies.is_empty() {
            return Err(ParamError::new("frequencies", "must not be empty"));
        }
        if periods == 0 {
            return Err(ParamError::new("periods", "must be at least 1"));
        }
        let mut t = 0.0;
        let mut segments = Vec::with_capacity(frequencies.len());
        for (i, &f) in frequencies.iter().enumerate() {
            positive(&format!("frequencies[{i}]"), f)?;
            let measure_from = t + settle_periods as f64 / f;
            let end = measure_from + periods as f64 / f;
            segments.push(Segment {
                frequency: f,
                start: t,
                measure_from,
                end,
            });
            t = end;
        }
        Ok(Self::SteppedSine {
            amplitude,
            segments,
        })
    }

    /// One triangle period of each amplitude at `frequency`.
    pub fn triangles(amplitudes: &[f64], frequency: f64) -> Result<Self, ParamError> {
        positive("frequency", frequency)?;
        if amplitudes.is_empty() {
            return Err(ParamError::new("amplitudes", "must not be empty"));
        }
        for (i, &a) in amplitudes.iter().enumerate() {
            non_negative(&format!("amplitudes[{i}]"), a)?;
        }
        Ok(Self::Triangles {
            amplitudes: amplitudes.to_vec(),
            frequency,
        })
    }

    /// Recorded `values` at `rate` Hz.
    pub fn samples(values: Vec<f64>, rate: f64) -> Result<Self, ParamError> {
        positive("rate_hz", rate)?;
        if values.len() < 2 {
            return Err(ParamError::new(
                "path",
                format!("holds {} samples; a signal needs at least 2", values.len()),
            ));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(ParamError::new(
                "path",
                format!("sample {i} is {}, not a finite number", values[i]),
            ));
        }
        Ok(Self::Samples { rate, values })
    }

    /// The lowest frequency of interest (a period the evaluation window can be cut
    /// into), Hz; 0 when there is none.
    pub fn frequency(&self) -> f64 {
        match self {
            Self::Step { settle, .. } => settle.map_or(0.0, |s| 0.5 / s),
            Self::Chirp { f0, f1, .. } => f0.min(*f1),
            Self::Prbs { clock, bits, .. } => clock / bits.len() as f64,
            Self::Sines(cs) => cs
                .iter()
                .map(|c| c.frequency)
                .filter(|&f| f > 0.0)
                .reduce(f64::min)
                .unwrap_or(0.0),
            Self::SteppedSine { segments, .. } => segments
                .iter()
                .map(|s| s.frequency)
                .reduce(f64::min)
                .unwrap_or(0.0),
            Self::Triangles { frequency, .. } => *frequency,
            Self::Samples { .. } => 0.0,
        }
    }

    /// The highest frequency the waveform is meant to carry, Hz, with the name of the
    /// field that sets it (checked against Nyquist once the sample rate is known).
    pub fn highest_frequency(&self) -> Option<(&'static str, f64)> {
        match self {
            Self::Chirp { f0, f1, .. } => Some(if f1 >= f0 {
                ("end_frequency", *f1)
            } else {
                ("start_frequency", *f0)
            }),
            Self::Prbs { clock, .. } => Some(("clock_frequency", 0.5 * clock)),
            Self::Sines(cs) => cs
                .iter()
                .map(|c| c.frequency)
                .reduce(f64::max)
                .map(|f| ("band", f)),
            Self::SteppedSine { segments, .. } => segments
                .iter()
                .map(|s| s.frequency)
                .reduce(f64::max)
                .map(|f| ("frequencies", f)),
            Self::Triangles { frequency, .. } => Some(("frequency", *frequency)),
            Self::Samples { rate, .. } => Some(("rate_hz", 0.5 * rate)),
            Self::Step { .. } => None,
        }
    }

    /// How long the waveform has something to say, s (`None`: forever).
    pub fn length(&self) -> Option<f64> {
        match self {
            Self::Chirp { duration, .. } => Some(*duration),
            Self::SteppedSine { segments, .. } => segments.last().map(|s| s.end),
            Self::Triangles {
                amplitudes,
                frequency,
            } => Some(amplitudes.len() as f64 / frequency),
            Self::Samples { rate, values } => Some((values.len() - 1) as f64 / rate),
            _ => None,
        }
    }

    /// The value and derivatives at `t` (before any offset). Never allocates.
    pub fn eval(&self, t: f64) -> RefSample {
        let (r, r_dot, r_ddot) = match self {
            Self::Step {
                amplitude,
                delay,
                settle,
            } => {
                let on = if t < *delay {
                    false
                } else {
                    match settle {
                        None => true,
                        Some(s) => (((t - delay) / s).floor() as u64).is_multiple_of(2),
                    }
                };
                (if on { *amplitude } else { 0.0 }, 0.0, 0.0)
            }
            Self::Chirp {
                amplitude: a,
                f0,
                f1,
                duration: d,
                sweep,
            } => {
                if !(0.0..*d).contains(&t) {
                    (0.0, 0.0, 0.0)
                } else {
                    // Phase φ, its rate 2πf and acceleration 2πf', in closed form.
                    let (phi, f, fdot) = match sweep {
                        Sweep::Linear => {
                            let k = (f1 - f0) / d;
                            (TAU * (f0 * t + 0.5 * k * t * t), f0 + k * t, k)
                        }
                        Sweep::Logarithmic => {
                            let l = (f1 / f0).ln() / d;
                            let g = (l * t).exp();
                            (TAU * f0 * (g - 1.0) / l, f0 * g, f0 * l * g)
                        }
                    };
                    let (s, c) = phi.sin_cos();
                    let w = TAU * f;
                    (a * s, a * w * c, a * (TAU * fdot * c - w * w * s))
                }
            }
            Self::Prbs {
                amplitude,
                clock,
                bits,
            } => {
                let k = (t.max(0.0) * clock) as usize % bits.len();
                (amplitude * bits[k] as f64, 0.0, 0.0)
            }
            Self::Sines(cs) => {
                let mut out = (0.0, 0.0, 0.0);
                for c in cs {
                    let wc = TAU * c.frequency;
                    let (s, co) = (wc * t + c.phase).sin_cos();
                    out.0 += c.amplitude * s;
                    out.1 += c.amplitude * wc * co;
                    out.2 -= c.amplitude * wc * wc * s;
                }
                out
            }
            Self::SteppedSine {
                amplitude: a,
                segments,
            } => {
                let i = segments.partition_point(|s| s.end <= t);
                match segments.get(i) {
                    Some(seg) if t >= 0.0 => {
                        let w = TAU * seg.frequency;
                        let (s, c) = (w * (t - seg.start)).sin_cos();
                        (a * s, a * w * c, -a * w * w * s)
                    }
                    _ => (0.0, 0.0, 0.0),
                }
            }
            Self::Triangles {
                amplitudes,
                frequency,
            } => {
                let x = t * frequency;
                if x < 0.0 || x >= amplitudes.len() as f64 {
                    (0.0, 0.0, 0.0)
                } else {
                    let i = x as usize;
                    let a = amplitudes[i];
                    let p = x - i as f64;
                    let slope = 4.0 * a * frequency;
                    if p < 0.25 {
                        (4.0 * a * p, slope, 0.0)
                    } else if p < 0.75 {
                        (a * (2.0 - 4.0 * p), -slope, 0.0)
                    } else {
                        (a * (4.0 * p - 4.0), slope, 0.0)
                    }
                }
            }
            Self::Samples { rate, values } => {
                let x = t.max(0.0) * rate;
                let last = values.len() - 1;
                if x >= last as f64 {
                    (values[last], 0.0, 0.0)
                } else {
                    let i = x as usize;
                    let p = x - i as f64;
                    let (v0, v1) = (values[i], values[i + 1]);
                    (v0 + p * (v1 - v0), (v1 - v0) * rate, 0.0)
                }
            }
        };
        RefSample { r, r_dot, r_ddot }
    }
}

/// Log-spaced frequencies from `f0` to `f1`, `n` of them (both ends included).
pub fn log_spaced(f0: f64, f1: f64, n: usize) -> Result<Vec<f64>, ParamError> {
    positive("start_frequency", f0)?;
    positive("end_frequency", f1)?;
    if n < 2 {
        return Err(ParamError::new("steps", "must be at least 2"));
    }
    let r = (f1 / f0).ln();
    Ok((0..n)
        .map(|i| f0 * (r * i as f64 / (n - 1) as f64).exp())
        .collect())
}

/// Reads one column of a signal file: `.npy` (little-endian f64 or f32, 1-D, or 2-D
/// C-order with `column` picking the column) or text (CSV, one row per sample, a header
/// line allowed, `column` counted from 0). This is the one place the maths crate reads a
/// file: the experiment's reference must be complete before the first cycle.
pub fn read_signal(path: &Path, column: usize) -> Result<Vec<f64>, ParamError> {
    let bytes = std::fs::read(path)
        .map_err(|e| ParamError::new("path", format!("{}: {e}", path.display())))?;
    let values = if bytes.starts_with(b"\x93NUMPY") {
        parse_npy(&bytes, column)
    } else {
        parse_csv(&bytes, column)
    }
    .map_err(|why| ParamError::new("path", format!("{}: {why}", path.display())))?;
    if values.len() > MAX_FILE_SAMPLES {
        return Err(ParamError::new(
            "path",
            format!(
                "{}: {} samples, at most {MAX_FILE_SAMPLES}",
                path.display(),
                values.len()
            ),
        ));
    }
    Ok(values)
}

fn parse_csv(bytes: &[u8], column: usize) -> Result<Vec<f64>, String> {
    let text = std::str::from_utf8(bytes).map_err(|_| "not UTF-8 text nor .npy".to_string())?;
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let field = line
            .split([',', ';', '\t'])
            .nth(column)
            .ok_or_else(|| format!("line {}: has no column {column}", n + 1))?
            .trim();
        match field.parse::<f64>() {
            Ok(v) => out.push(v),
            // A header line may only come first.
            Err(_) if out.is_empty() && n == 0 => continue,
            Err(_) => return Err(format!("line {}: {field:?} is not a number", n + 1)),
        }
    }
    Ok(out)
}

fn parse_npy(bytes: &[u8], column: usize) -> Result<Vec<f64>, String> {
    if bytes.len() < 10 {
        return Err("truncated .npy header".into());
    }
    let (hlen, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let header = bytes
        .get(start..start + hlen)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or("truncated .npy header")?;
    let width = if header.contains("'<f8'") {
        8
    } else if header.contains("'<f4'") {
        4
    } else {
        return Err(format!(
            "only little-endian float64/float32 arrays are read, header {header}"
        ));
    };
    if header.contains("'fortran_order': True") {
        return Err("Fortran-order arrays are not read; save with C order".into());
    }
    let shape_text = header
        .split("'shape':")
        .nth(1)
        .and_then(|s| s.split(['(', ')']).nth(1))
        .ok_or("no shape in the .npy header")?;
    let dims: Vec<usize> = shape_text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| format!("bad shape {shape_text}"))
        })
        .collect::<Result<_, _>>()?;
    let (rows, cols) = match dims.as_slice() {
        [n] => (*n, 1),
        [n, m] => (*n, *m),
        _ => return Err(format!("shape ({shape_text}): only 1-D or 2-D arrays")),
    };
    if column >= cols {
        return Err(format!("has {cols} columns, column {column} asked for"));
    }
    let data = &bytes[start + hlen..];
    if data.len() < rows * cols * width {
        return Err("fewer data bytes than the shape says".into());
    }
    Ok((0..rows)
        .map(|i| {
            let o = (i * cols + column) * width;
            if width == 8 {
                f64::from_le_bytes(data[o..o + 8].try_into().expect("8 bytes"))
            } else {
                f32::from_le_bytes(data[o..o + 4].try_into().expect("4 bytes")) as f64
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_derivatives(e: &Excitation, t0: f64, t1: f64) {
        let h = 1e-7;
        for k in 0..499 {
            let t = t0 + (t1 - t0) * (k as f64 + 0.37) / 499.0;
            let s = e.eval(t);
            let (lo, hi) = (e.eval(t - h), e.eval(t + h));
            if (hi.r_dot - lo.r_dot).abs() > 1e-3 * (1.0 + s.r_dot.abs()) && s.r_ddot == 0.0 {
                continue; // a kink between the two points
            }
            let fd = (hi.r - lo.r) / (2.0 * h);
            assert!(
                (fd - s.r_dot).abs() < 1e-4 * (1.0 + s.r_dot.abs()),
                "t={t}: {fd} vs {}",
                s.r_dot
            );
            let fdd = (hi.r_dot - lo.r_dot) / (2.0 * h);
            assert!(
                (fdd - s.r_ddot).abs() < 2e-3 * (1.0 + s.r_ddot.abs()),
                "t={t}: {fdd} vs {}",
                s.r_ddot
            );
        }
    }

    #[test]
    fn chirps_have_analytic_derivatives_and_the_right_frequency() {
        for sweep in [Sweep::Linear, Sweep::Logarithmic] {
            let c = Excitation::chirp(2.0, 10.0, 1000.0, 0.5, sweep).unwrap();
            check_derivatives(&c, 0.0, 0.49);
            assert_eq!(c.eval(0.6).r, 0.0);
        }
        // Half-way in time a log sweep is at the geometric mean, 100 Hz: zero crossings
        // there are 5 ms apart.
        let c = Excitation::chirp(1.0, 10.0, 1000.0, 1.0, Sweep::Logarithmic).unwrap();
        let crossings: Vec<f64> = (1..200_000)
            .map(|k| 0.45 + k as f64 * 5e-7)
            .filter(|&t| c.eval(t).r.signum() != c.eval(t - 5e-7).r.signum())
            .collect();
        let mid = crossings
            .windows(2)
            .find(|w| w[1] >= 0.5)
            .map(|w| w[1] - w[0])
            .unwrap();
        assert!((mid - 0.005).abs() < 1e-4, "{mid}");
        assert!(Excitation::chirp(1.0, 0.0, 10.0, 1.0, Sweep::Logarithmic).is_err());
        assert!(Excitation::chirp(1.0, 5.0, 5.0, 1.0, Sweep::Linear).is_err());
    }

    #[test]
    fn prbs_is_a_maximum_length_sequence() {
        for order in 2..=MAX_PRBS_ORDER.min(16) {
            let Excitation::Prbs { bits, .. } = Excitation::prbs(1.0, 1000.0, order).unwrap()
            else {
                panic!()
            };
            let n = bits.len();
            assert_eq!(n, (1 << order) - 1);
            // An m-sequence has one more +1 than −1, and a two-valued autocorrelation.
            assert_eq!(
                bits.iter().map(|&b| b as i64).sum::<i64>(),
                1,
                "order {order}"
            );
            for lag in [1, n / 3, n - 1] {
                let c: i64 = (0..n)
                    .map(|i| bits[i] as i64 * bits[(i + lag) % n] as i64)
                    .sum();
                assert_eq!(c, -1, "order {order} lag {lag}");
            }
        }
        assert!(Excitation::prbs(1.0, 1000.0, 1).is_err());
    }

    #[test]
    fn multisine_peak_is_the_amplitude_and_crest_factor_is_low() {
        let (m, crest) = Excitation::multisine(3.0, 10.0, 1000.0, 10.0).unwrap();
        // Zero phases would give sqrt(2·100) ≈ 14.
        assert!(crest < 2.0, "crest {crest}");
        let peak = (0..100_000)
            .map(|k| m.eval(k as f64 * 1e-6).r.abs())
            .fold(0.0, f64::max);
        assert!((peak - 3.0).abs() < 0.03, "peak {peak}");
        check_derivatives(&m, 0.0, 0.01);
        assert!(Excitation::multisine(1.0, 10.0, 1e5, 1.0).is_err());
    }

    #[test]
    fn stepped_sine_segments_are_whole_periods() {
        let e = Excitation::stepped_sine(1.0, &[10.0, 100.0], 4, 2).unwrap();
        let Excitation::SteppedSine { segments, .. } = &e else {
            panic!()
        };
        assert!((segments[0].end - 0.6).abs() < 1e-12);
        assert!((segments[1].measure_from - 0.62).abs() < 1e-12);
        assert_eq!(e.length(), Some(segments[1].end));
        check_derivatives(&e, 0.001, 0.63);
        assert!(e.eval(0.6 + 0.0025).r > 0.99);
    }

    #[test]
    fn triangles_and_samples_and_steps() {
        let e = Excitation::triangles(&[4.0, 2.0], 1.0).unwrap();
        assert!((e.eval(0.25).r - 4.0).abs() < 1e-12);
        assert!((e.eval(1.75).r + 2.0).abs() < 1e-12);
        assert_eq!(e.eval(2.5).r, 0.0);
        let s = Excitation::samples(vec![0.0, 1.0, 3.0], 10.0).unwrap();
        assert!((s.eval(0.15).r - 2.0).abs() < 1e-12);
        assert!((s.eval(0.15).r_dot - 20.0).abs() < 1e-9);
        assert_eq!(s.eval(9.0).r, 3.0);
        assert!(Excitation::samples(vec![1.0, f64::NAN], 1.0).is_err());
        let st = Excitation::step(2.0, 0.1, Some(0.2)).unwrap();
        assert_eq!(
            [0.05, 0.15, 0.35, 0.55].map(|t| st.eval(t).r),
            [0.0, 2.0, 0.0, 2.0]
        );
    }

    #[test]
    fn signal_files_are_read_as_npy_and_csv() {
        let dir = std::env::temp_dir().join(format!("hil-excitation-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let csv = dir.join("s.csv");
        std::fs::write(&csv, "t,v\n0,1.5\n1,2.5\n").unwrap();
        assert_eq!(read_signal(&csv, 1).unwrap(), vec![1.5, 2.5]);
        assert!(read_signal(&csv, 2)
            .unwrap_err()
            .reason
            .contains("no column 2"));
        let mut npy = b"\x93NUMPY\x01\x00".to_vec();
        let header = "{'descr': '<f8', 'fortran_order': False, 'shape': (3,), }";
        let mut h = header.to_string();
        while !(10 + h.len() + 1).is_multiple_of(64) {
            h.push(' ');
        }
        h.push('\n');
        npy.extend((h.len() as u16).to_le_bytes());
        npy.extend(h.as_bytes());
        for v in [1.0f64, -2.0, 3.0] {
            npy.extend(v.to_le_bytes());
        }
        let p = dir.join("s.npy");
        std::fs::write(&p, npy).unwrap();
        assert_eq!(read_signal(&p, 0).unwrap(), vec![1.0, -2.0, 3.0]);
        let e = read_signal(&dir.join("missing.csv"), 0).unwrap_err();
        assert_eq!(e.field, "path");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
