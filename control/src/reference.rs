//! Reference trajectories with analytic first and second derivatives.

use std::f64::consts::{PI, TAU};

use crate::error::{finite, non_negative, ParamError};
use crate::tuning::Tunable;

/// A reference value and its analytic derivatives.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefSample {
    /// r(t).
    pub r: f64,
    /// dr/dt, per second.
    pub r_dot: f64,
    /// d²r/dt², per second squared.
    pub r_ddot: f64,
}

/// One sine of a [`Waveform::SumOfSines`]: `amplitude · sin(2π·frequency·t + phase)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SineComponent {
    /// Amplitude (peak), output units.
    pub amplitude: f64,
    /// Frequency, Hz.
    pub frequency: f64,
    /// Phase, rad.
    pub phase: f64,
}

/// The shape of a periodic reference.
#[derive(Clone, Debug, PartialEq)]
pub enum Waveform {
    /// `sin θ`.
    Sine,
    /// A sum of sines, each with its own amplitude, frequency and phase (the reference's
    /// own amplitude, frequency and phase are ignored).
    SumOfSines(Vec<SineComponent>),
    /// The triangle with the sine's peaks and zero crossings: `(2/π) asin(sin θ)`.
    Triangle,
    /// Rising ramp from −1 to 1 per period, 0 at `θ = 0`, dropping at `θ = π`.
    Sawtooth,
    /// Constant `offset` (amplitude ignored).
    Constant,
    /// An identification signal, precomputed; the reference's amplitude, frequency and
    /// phase are ignored, its offset is added.
    Excitation(crate::excitation::Excitation),
}

static PERIODIC_TUNABLES: [Tunable; 3] = [
    Tunable::non_negative("amplitude"),
    Tunable::non_negative("frequency"),
    Tunable::finite("offset"),
];

/// `r(t) = offset + amplitude · shape(2π·frequency·t + phase)`.
///
/// Derivatives are analytic; at the kinks of triangle and sawtooth the one-sided value
/// is returned and `r_ddot` is 0.
#[derive(Clone, Debug, PartialEq)]
pub struct Reference {
    waveform: Waveform,
    amplitude: f64,
    frequency: f64,
    offset: f64,
    phase: f64,
}

impl Reference {
    /// A validated reference: finite values, amplitude and frequency `>= 0`.
    pub fn new(
        waveform: Waveform,
        amplitude: f64,
        frequency: f64,
        offset: f64,
        phase: f64,
    ) -> Result<Self, ParamError> {
        non_negative("amplitude", amplitude)?;
        non_negative("frequency", frequency)?;
        finite("offset", offset)?;
        finite("phase", phase)?;
        if let Waveform::SumOfSines(cs) = &waveform {
            if cs.is_empty() {
                return Err(ParamError::new("components", "must not be empty"));
            }
            for (i, c) in cs.iter().enumerate() {
                let p = format!("components[{i}]");
                non_negative("amplitude", c.amplitude).map_err(|e| e.within(&p))?;
                non_negative("frequency", c.frequency).map_err(|e| e.within(&p))?;
                finite("phase", c.phase).map_err(|e| e.within(&p))?;
            }
        }
        Ok(Self {
            waveform,
            amplitude,
            frequency,
            offset,
            phase,
        })
    }

    /// `amplitude · sin(2π f t + phase) + offset`.
    pub fn sine(
        amplitude: f64,
        frequency: f64,
        offset: f64,
        phase: f64,
    ) -> Result<Self, ParamError> {
        Self::new(Waveform::Sine, amplitude, frequency, offset, phase)
    }

    /// A constant.
    pub fn constant(value: f64) -> Result<Self, ParamError> {
        Self::new(Waveform::Constant, 0.0, 0.0, value, 0.0)
    }

    /// An excitation signal around `offset`.
    pub fn excitation(e: crate::excitation::Excitation, offset: f64) -> Result<Self, ParamError> {
        Self::new(Waveform::Excitation(e), 0.0, 0.0, offset, 0.0)
    }

    /// The waveform.
    pub fn waveform(&self) -> &Waveform {
        &self.waveform
    }

    /// The fundamental frequency, Hz (the lowest component of a sum of sines; 0 for a
    /// constant), used to choose evaluation windows.
    pub fn frequency(&self) -> f64 {
        match &self.waveform {
            Waveform::SumOfSines(cs) => cs
                .iter()
                .map(|c| c.frequency)
                .filter(|&f| f > 0.0)
                .reduce(f64::min)
                .unwrap_or(0.0),
            Waveform::Constant => 0.0,
            Waveform::Excitation(e) => e.frequency(),
            _ => self.frequency,
        }
    }

    /// The numbers a running experiment may change: amplitude, frequency and offset of a
    /// periodic shape, the offset alone of any other.
    pub fn tunables(&self) -> &'static [Tunable] {
        match self.waveform {
            Waveform::Sine | Waveform::Triangle | Waveform::Sawtooth => &PERIODIC_TUNABLES,
            _ => &PERIODIC_TUNABLES[2..],
        }
    }

    /// The value of tunable `index` of [`Reference::tunables`] (NaN if none).
    pub fn tunable_value(&self, index: usize) -> f64 {
        match self.tunables().get(index).map(|t| t.name) {
            Some("amplitude") => self.amplitude,
            Some("frequency") => self.frequency,
            Some("offset") => self.offset,
            _ => f64::NAN,
        }
    }

    /// Sets tunable `index` to `value` (checked) from time `t` on. A new frequency keeps
    /// the phase the old one had reached at `t`, so `r` does not jump; a new amplitude or
    /// offset moves `r` at once, as asked. Never allocates.
    pub fn retune_one(&mut self, index: usize, value: f64, t: f64) {
        match self.tunables().get(index).map(|t| t.name) {
            Some("amplitude") => self.amplitude = value,
            Some("frequency") => {
                // θ = 2π f t + φ continues at t: φ' = φ + 2π (f − f') t, kept in [0, 2π).
                self.phase = (self.phase + TAU * (self.frequency - value) * t).rem_euclid(TAU);
                self.frequency = value;
            }
            Some("offset") => self.offset = value,
            _ => {}
        }
    }

    /// The reference and its derivatives at time `t`. Never allocates.
    pub fn eval(&self, t: f64) -> RefSample {
        let w = TAU * self.frequency;
        let theta = w * t + self.phase;
        let a = self.amplitude;
        let (r, r_dot, r_ddot) = match &self.waveform {
            Waveform::Sine => {
                let (s, c) = theta.sin_cos();
                (a * s, a * w * c, -a * w * w * s)
            }
            Waveform::SumOfSines(cs) => {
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
            Waveform::Triangle => {
                // Position within the period, in [0, 1), 0 at the rising zero crossing.
                let p = (theta / TAU).rem_euclid(1.0);
                let slope = 4.0 * a * self.frequency;
                if p < 0.25 {
                    (4.0 * a * p, slope, 0.0)
                } else if p < 0.75 {
                    (a * (2.0 - 4.0 * p), -slope, 0.0)
                } else {
                    (a * (4.0 * p - 4.0), slope, 0.0)
                }
            }
            Waveform::Sawtooth => {
                let p = ((theta + PI) / TAU).rem_euclid(1.0);
                (a * (2.0 * p - 1.0), 2.0 * a * self.frequency, 0.0)
            }
            Waveform::Constant => (0.0, 0.0, 0.0),
            Waveform::Excitation(e) => {
                let s = e.eval(t);
                (s.r, s.r_dot, s.r_ddot)
            }
        };
        RefSample {
            r: r + self.offset,
            r_dot,
            r_ddot,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_new_frequency_continues_the_phase_and_offset_alone_is_tunable_elsewhere() {
        let mut r = Reference::sine(10.0, 50.0, 5.0, 0.3).unwrap();
        let names: Vec<_> = r.tunables().iter().map(|t| t.name).collect();
        assert_eq!(names, ["amplitude", "frequency", "offset"]);
        let t = 0.123_456;
        let before = r.eval(t).r;
        r.retune_one(1, 80.0, t);
        assert!(
            (r.eval(t).r - before).abs() < 1e-9,
            "{before} {}",
            r.eval(t).r
        );
        assert_eq!(r.tunable_value(1), 80.0);
        // A period later at the new frequency, the same value again.
        assert!((r.eval(t + 1.0 / 80.0).r - before).abs() < 1e-9);
        r.retune_one(0, 20.0, t);
        r.retune_one(2, -1.0, t);
        assert_eq!((r.tunable_value(0), r.tunable_value(2)), (20.0, -1.0));
        let c = Reference::constant(3.0).unwrap();
        assert_eq!(c.tunables().len(), 1);
        assert_eq!(c.tunables()[0].name, "offset");
        assert!(c.tunable_value(1).is_nan());
    }

    fn numeric_check(r: &Reference, t0: f64, t1: f64) {
        let h = 1e-7;
        let n = 997;
        for k in 0..n {
            let t = t0 + (t1 - t0) * k as f64 / n as f64;
            let s = r.eval(t);
            let (lo, hi) = (r.eval(t - h), r.eval(t + h));
            let fd = (hi.r - lo.r) / (2.0 * h);
            // Skip kinks, where the central difference straddles two slopes.
            if (hi.r_dot - lo.r_dot).abs() > 1e-6 * (1.0 + s.r_dot.abs()) && s.r_ddot == 0.0 {
                continue;
            }
            if (hi.r - lo.r).abs() > 1.0 {
                continue; // sawtooth drop
            }
            assert!((fd - s.r_dot).abs() < 1e-4 * (1.0 + s.r_dot.abs()), "t={t}");
            let fdd = (hi.r_dot - lo.r_dot) / (2.0 * h);
            assert!(
                (fdd - s.r_ddot).abs() < 1e-3 * (1.0 + s.r_ddot.abs()),
                "t={t}"
            );
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        numeric_check(&Reference::sine(25.0, 10.0, 1.0, 0.3).unwrap(), 0.0, 0.3);
        let sos = Waveform::SumOfSines(vec![
            SineComponent {
                amplitude: 10.0,
                frequency: 25.0,
                phase: 0.0,
            },
            SineComponent {
                amplitude: 5.0,
                frequency: 50.0,
                phase: 1.0,
            },
        ]);
        numeric_check(&Reference::new(sos, 0.0, 0.0, 2.0, 0.0).unwrap(), 0.0, 0.1);
        for w in [Waveform::Triangle, Waveform::Sawtooth] {
            numeric_check(&Reference::new(w, 3.0, 5.0, -1.0, 0.2).unwrap(), 0.0, 0.5);
        }
    }

    #[test]
    fn triangle_and_sawtooth_shapes() {
        let tri = Reference::new(Waveform::Triangle, 2.0, 1.0, 0.0, 0.0).unwrap();
        assert!(tri.eval(0.0).r.abs() < 1e-12);
        assert!((tri.eval(0.25).r - 2.0).abs() < 1e-12);
        assert!((tri.eval(0.75).r + 2.0).abs() < 1e-12);
        let saw = Reference::new(Waveform::Sawtooth, 2.0, 1.0, 0.0, 0.0).unwrap();
        assert!(saw.eval(0.0).r.abs() < 1e-12);
        assert!((saw.eval(0.49).r - 1.96).abs() < 1e-9);
        assert!((saw.eval(0.51).r + 1.96).abs() < 1e-9);
        assert_eq!(Reference::constant(4.0).unwrap().eval(3.0).r, 4.0);
        assert!(Reference::sine(-1.0, 1.0, 0.0, 0.0).is_err());
    }
}
