//! Reference specifications: the `[reference]` table of an experiment file.
use serde::{Deserialize, Serialize};

use std::path::PathBuf;

use crate::error::ParamError;
use crate::excitation::{log_spaced, read_signal, Excitation, Sweep};
use crate::reference::{Reference, SineComponent, Waveform};

fn default_periods() -> u32 {
    20
}
fn default_settle_periods() -> u32 {
    10
}
fn default_order() -> u32 {
    12
}
fn one() -> f64 {
    1.0
}

/// One component of a `sum-of-sines` reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SineComponentSpec {
    /// Amplitude (peak).
    pub amplitude: f64,
    /// Frequency, Hz.
    pub frequency: f64,
    /// Phase, rad.
    #[serde(default)]
    pub phase: f64,
}

/// A reference trajectory. Phases are in radians of the waveform's period.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ReferenceSpec {
    /// `offset + amplitude sin(2π f t + phase)`.
    Sine {
        /// Amplitude (peak).
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
        /// Phase, rad.
        #[serde(default)]
        phase: f64,
    },
    /// `offset + Σ a_i sin(2π f_i t + φ_i)`.
    SumOfSines {
        /// The sines.
        components: Vec<SineComponentSpec>,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
    /// Triangle with the sine's peaks and zero crossings.
    Triangle {
        /// Amplitude (peak).
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
        /// Phase, rad.
        #[serde(default)]
        phase: f64,
    },
    /// Rising ramp from `offset - amplitude` to `offset + amplitude`.
    Sawtooth {
        /// Amplitude (peak).
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
        /// Phase, rad.
        #[serde(default)]
        phase: f64,
    },
    /// A constant.
    Constant {
        /// The value.
        value: f64,
    },
    /// `offset` until `delay`, then `offset + amplitude`; with `settle` the level is held
    /// that long, then returns, and the pair repeats (step responses to average).
    Step {
        /// Height of the step.
        amplitude: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
        /// Time of the first step, s (default 0).
        #[serde(default)]
        delay: f64,
        /// Hold time of each level, s; absent: the step is held to the end.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        settle: Option<f64>,
    },
    /// A sine swept from `start_frequency` to `end_frequency` over `duration`, then 0.
    Chirp {
        /// Peak.
        amplitude: f64,
        /// Hz.
        start_frequency: f64,
        /// Hz.
        end_frequency: f64,
        /// Sweep time, s.
        duration: f64,
        /// `linear` (default) or `logarithmic`.
        #[serde(default)]
        sweep: Sweep,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
    /// A maximum-length binary sequence of ±amplitude; flat spectrum from
    /// `clock_frequency / (2^order − 1)` to about `0.4 clock_frequency`.
    Prbs {
        /// Level.
        amplitude: f64,
        /// Bit rate, Hz.
        clock_frequency: f64,
        /// Register length, 2..=20 (default 12: 4095 bits).
        #[serde(default = "default_order")]
        order: u32,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
    /// Equal sines at every multiple of `resolution` in `band`, Schroeder phases, peak
    /// `amplitude`.
    Multisine {
        /// Peak of the sum.
        amplitude: f64,
        /// `[low, high]`, Hz.
        band: [f64; 2],
        /// Line spacing, Hz (the signal's period is `1/resolution`).
        resolution: f64,
        /// Refuse the signal if its crest factor (peak / RMS) is above this.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        max_crest_factor: Option<f64>,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
    /// One sine after another: each frequency for `settle_periods` (discarded by the
    /// analysis) plus `periods` whole periods. Give `frequencies`, or `start_frequency`,
    /// `end_frequency` and `steps` (log-spaced).
    SteppedSine {
        /// Peak.
        amplitude: f64,
        /// The frequencies, Hz, in order.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        frequencies: Option<Vec<f64>>,
        /// First of the log-spaced frequencies, Hz.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        start_frequency: Option<f64>,
        /// Last of the log-spaced frequencies, Hz.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        end_frequency: Option<f64>,
        /// How many log-spaced frequencies.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        steps: Option<usize>,
        /// Analysed periods per frequency (default 20).
        #[serde(default = "default_periods")]
        periods: u32,
        /// Periods discarded per frequency while the transient dies (default 10).
        #[serde(default = "default_settle_periods")]
        settle_periods: u32,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
    /// One triangle period of each amplitude in turn (a decaying or growing sequence, for
    /// first-order reversal curves and hysteresis identification), then `offset`.
    Triangles {
        /// Peak of each period.
        amplitudes: Vec<f64>,
        /// Frequency of each period, Hz.
        frequency: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
    /// A recorded signal: one column of a `.npy` or CSV file sampled at `rate_hz`,
    /// linearly interpolated to the experiment's instants; the last value is held after
    /// its end. Read when the experiment is loaded.
    File {
        /// The file, as the daemon sees it.
        path: PathBuf,
        /// The file's sample rate, Hz.
        rate_hz: f64,
        /// Column (0 first; default 0).
        #[serde(default)]
        column: usize,
        /// Multiplies every sample (default 1).
        #[serde(default = "one")]
        scale: f64,
        /// Offset.
        #[serde(default)]
        offset: f64,
    },
}

impl ReferenceSpec {
    /// Builds the validated reference.
    pub fn build(&self) -> Result<Reference, ParamError> {
        self.build_inner().map_err(|e| e.within("reference"))
    }

    fn build_inner(&self) -> Result<Reference, ParamError> {
        match self {
            Self::Sine {
                amplitude,
                frequency,
                offset,
                phase,
            } => Reference::new(Waveform::Sine, *amplitude, *frequency, *offset, *phase),
            Self::Triangle {
                amplitude,
                frequency,
                offset,
                phase,
            } => Reference::new(Waveform::Triangle, *amplitude, *frequency, *offset, *phase),
            Self::Sawtooth {
                amplitude,
                frequency,
                offset,
                phase,
            } => Reference::new(Waveform::Sawtooth, *amplitude, *frequency, *offset, *phase),
            Self::SumOfSines { components, offset } => {
                let cs = components
                    .iter()
                    .map(|c| SineComponent {
                        amplitude: c.amplitude,
                        frequency: c.frequency,
                        phase: c.phase,
                    })
                    .collect();
                Reference::new(Waveform::SumOfSines(cs), 0.0, 0.0, *offset, 0.0)
            }
            Self::Constant { value } => {
                crate::error::finite("value", *value)?;
                Reference::constant(*value)
            }
            Self::Step {
                amplitude,
                offset,
                delay,
                settle,
            } => Reference::excitation(Excitation::step(*amplitude, *delay, *settle)?, *offset),
            Self::Chirp {
                amplitude,
                start_frequency,
                end_frequency,
                duration,
                sweep,
                offset,
            } => Reference::excitation(
                Excitation::chirp(
                    *amplitude,
                    *start_frequency,
                    *end_frequency,
                    *duration,
                    *sweep,
                )?,
                *offset,
            ),
            Self::Prbs {
                amplitude,
                clock_frequency,
                order,
                offset,
            } => Reference::excitation(
                Excitation::prbs(*amplitude, *clock_frequency, *order)?,
                *offset,
            ),
            Self::Multisine {
                amplitude,
                band,
                resolution,
                max_crest_factor,
                offset,
            } => {
                let (e, crest) = Excitation::multisine(*amplitude, band[0], band[1], *resolution)?;
                if let Some(max) = max_crest_factor {
                    crate::error::positive("max_crest_factor", *max)?;
                    if crest > *max {
                        return Err(ParamError::new(
                            "max_crest_factor",
                            format!(
                                "the Schroeder multisine's crest factor is {crest:.3}, above {max}"
                            ),
                        ));
                    }
                }
                Reference::excitation(e, *offset)
            }
            Self::SteppedSine {
                amplitude,
                frequencies,
                start_frequency,
                end_frequency,
                steps,
                periods,
                settle_periods,
                offset,
            } => {
                let fs = match (frequencies, start_frequency, end_frequency, steps) {
                    (Some(f), None, None, None) => f.clone(),
                    (None, Some(a), Some(b), Some(n)) => log_spaced(*a, *b, *n)?,
                    (Some(_), _, _, _) => return Err(ParamError::new(
                        "frequencies",
                        "give frequencies, or start_frequency, end_frequency and steps, not both",
                    )),
                    _ => {
                        return Err(ParamError::new(
                            "frequencies",
                            "required (or start_frequency, end_frequency and steps)",
                        ))
                    }
                };
                Reference::excitation(
                    Excitation::stepped_sine(*amplitude, &fs, *periods, *settle_periods)?,
                    *offset,
                )
            }
            Self::Triangles {
                amplitudes,
                frequency,
                offset,
            } => Reference::excitation(Excitation::triangles(amplitudes, *frequency)?, *offset),
            Self::File {
                path,
                rate_hz,
                column,
                scale,
                offset,
            } => {
                crate::error::finite("scale", *scale)?;
                let values = read_signal(path, *column)?
                    .into_iter()
                    .map(|v| v * scale)
                    .collect();
                Reference::excitation(Excitation::samples(values, *rate_hz)?, *offset)
            }
        }
    }

    /// Builds the reference for a run at `rate_hz` lasting `duration_s`, refusing what the
    /// rate cannot carry (a frequency at or beyond Nyquist) and a recorded signal shorter
    /// than the run.
    pub fn build_for(&self, rate_hz: f64, duration_s: f64) -> Result<Reference, ParamError> {
        let r = self.build()?;
        let nyquist = 0.5 * rate_hz;
        let at = if rate_hz >= 1e3 {
            format!("{} kHz", rate_hz / 1e3)
        } else {
            format!("{rate_hz} Hz")
        };
        let beyond = |field: &str, f: f64| {
            Err(ParamError::new(
                format!("reference.{field}"),
                format!("{f} Hz is beyond Nyquist ({nyquist} Hz at {at})"),
            ))
        };
        match r.waveform() {
            Waveform::Excitation(e) => {
                if let Some((field, f)) = e.highest_frequency() {
                    if matches!(e, Excitation::Samples { .. }) {
                        // A file recorded faster than the run loses what lies above the
                        // run's Nyquist frequency; slower is only interpolated.
                        if rate_hz < 2.0 * f {
                            return Err(ParamError::new(
                                "reference.rate_hz",
                                format!(
                                    "the file is sampled at {} Hz, faster than the run ({at}): resample it first, or run at its rate",
                                    2.0 * f
                                ),
                            ));
                        }
                    } else if f >= nyquist {
                        return beyond(field, f);
                    }
                }
                if let (Excitation::Samples { .. }, Some(len)) = (e, e.length()) {
                    if len + 1.0 / rate_hz < duration_s {
                        return Err(ParamError::new(
                            "reference.path",
                            format!("the signal lasts {len} s, the run {duration_s} s"),
                        ));
                    }
                }
            }
            Waveform::SumOfSines(cs) => {
                for (i, c) in cs.iter().enumerate() {
                    if c.frequency >= nyquist {
                        return beyond(&format!("components[{i}].frequency"), c.frequency);
                    }
                }
            }
            Waveform::Constant => {}
            _ => {
                if r.frequency() >= nyquist {
                    return beyond("frequency", r.frequency());
                }
            }
        }
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> ReferenceSpec {
        toml::from_str(text).expect(text)
    }

    #[test]
    fn the_excitation_kinds_parse_and_build() {
        for text in [
            "kind = \"step\"\namplitude = 2.0\ndelay = 0.01\nsettle = 0.05",
            "kind = \"chirp\"\namplitude = 0.2\nstart_frequency = 10.0\nend_frequency = 3000.0\nduration = 2.0\nsweep = \"logarithmic\"",
            "kind = \"prbs\"\namplitude = 0.2\nclock_frequency = 10000.0\norder = 10",
            "kind = \"multisine\"\namplitude = 0.2\nband = [10.0, 2000.0]\nresolution = 10.0\nmax_crest_factor = 2.0",
            "kind = \"stepped-sine\"\namplitude = 0.2\nstart_frequency = 10.0\nend_frequency = 2000.0\nsteps = 12",
            "kind = \"stepped-sine\"\namplitude = 0.2\nfrequencies = [10.0, 20.0]\nperiods = 5\nsettle_periods = 1",
            "kind = \"triangles\"\namplitudes = [5.0, 4.0, 3.0]\nfrequency = 1.0\noffset = 0.5",
        ] {
            let r = spec(text).build_for(50e3, 2.0).expect(text);
            assert!(r.eval(0.0137).r.is_finite(), "{text}");
        }
        let t =
            spec("kind = \"triangles\"\namplitudes = [5.0, 4.0]\nfrequency = 1.0\noffset = 0.5")
                .build()
                .unwrap();
        assert!((t.eval(0.25).r - 5.5).abs() < 1e-12);
        assert!((t.eval(1.75).r - (0.5 - 4.0)).abs() < 1e-12);
    }

    #[test]
    fn beyond_nyquist_is_refused_naming_the_field() {
        let e = spec("kind = \"chirp\"\namplitude = 1.0\nstart_frequency = 10.0\nend_frequency = 60000.0\nduration = 1.0")
            .build_for(50e3, 1.0)
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "reference.end_frequency: 60000 Hz is beyond Nyquist (25000 Hz at 50 kHz)"
        );
        let e = spec("kind = \"sine\"\namplitude = 1.0\nfrequency = 600.0")
            .build_for(1000.0, 1.0)
            .unwrap_err();
        assert_eq!(e.field, "reference.frequency");
        let e = spec("kind = \"prbs\"\namplitude = 1.0\nclock_frequency = 60000.0")
            .build_for(50e3, 1.0)
            .unwrap_err();
        assert_eq!(e.field, "reference.clock_frequency");
        let e = spec("kind = \"multisine\"\namplitude = 1.0\nband = [10.0, 2000.0]\nresolution = 10.0\nmax_crest_factor = 1.1")
            .build()
            .unwrap_err();
        assert_eq!(e.field, "reference.max_crest_factor");
        let e = spec("kind = \"stepped-sine\"\namplitude = 1.0\nfrequencies = [1.0]\nsteps = 3")
            .build()
            .unwrap_err();
        assert_eq!(e.field, "reference.frequencies");
        let e = spec("kind = \"chirp\"\namplitude = 1.0\nstart_frequency = 0.0\nend_frequency = 10.0\nduration = 1.0\nsweep = \"logarithmic\"")
            .build()
            .unwrap_err();
        assert_eq!(e.field, "reference.start_frequency");
    }

    #[test]
    fn a_file_signal_must_cover_the_run() {
        let dir = std::env::temp_dir().join(format!("hil-ref-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("sig.csv");
        let text: String = (0..101).map(|k| format!("{}\n", k as f64 * 0.01)).collect();
        std::fs::write(&p, text).unwrap();
        let s = spec(&format!(
            "kind = \"file\"\npath = {:?}\nrate_hz = 100.0\nscale = 2.0",
            p.display().to_string()
        ));
        let r = s.build_for(1000.0, 1.0).unwrap();
        assert!((r.eval(0.505).r - 1.01).abs() < 1e-9);
        let e = s.build_for(1000.0, 2.0).unwrap_err();
        assert_eq!(e.field, "reference.path");
        assert!(e.reason.contains("lasts 1 s"), "{e}");
        let e = s.build_for(50.0, 1.0).unwrap_err();
        assert_eq!(e.field, "reference.rate_hz");
        let missing = spec("kind = \"file\"\npath = \"/nonexistent/sig.npy\"\nrate_hz = 100.0");
        assert_eq!(missing.build().unwrap_err().field, "reference.path");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
