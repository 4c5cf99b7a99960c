//! Serde specifications of controllers, plants and references, as written in the
//! daemon's experiment file and the plant simulator's configuration. Every struct rejects
//! unknown keys; enums are internally tagged by `kind` with kebab-case names.
//!
//! Building validates everything and names the offending field in the error, e.g.
//! `controller.kp: must be finite and >= 0, got NaN`.

use serde::{Deserialize, Serialize};

use crate::error::ParamError;
use crate::hysteresis::{nano_op65 as op65, PiInverse, PiOperator, ThresholdConvention};
use crate::pi_ff::{Integrator, PiFf, PiFfParams};
use crate::plant::{nano_op65, Adc, LinearPlant, NanoOp65Options, Sensor};
use crate::reference::{Reference, SineComponent, Waveform};
use crate::safety::{Limits, SafetyWrapper};
use crate::{Controller, Plant};

fn one() -> f64 {
    1.0
}

/// A controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum ControllerSpec {
    /// PI + feedforward + hysteresis inverse (Edardar chapter 3).
    PiFf(PiFfSpec),
}

/// Parameters of the `pi-ff` controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PiFfSpec {
    /// Proportional gain.
    pub kp: f64,
    /// Integral gain, 1/s.
    pub ki: f64,
    /// Feedforward gain, `1/h` for a plant of DC gain `h`.
    #[serde(default = "one")]
    pub g: f64,
    /// Integrator discretisation (default trapezoidal).
    #[serde(default)]
    pub integrator: Integrator,
    /// Hysteresis inverse applied to the PI output; none: output `u_d` directly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inverse: Option<InverseSpec>,
    /// Lower output limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_min: Option<f64>,
    /// Upper output limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_max: Option<f64>,
    /// Largest output change per second.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slew_limit: Option<f64>,
}

/// The hysteresis model a controller inverts: a named preset or explicit parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum InverseSpec {
    /// `inverse = "nano-op65"`: the nominal (unperturbed) Nano-OP65 model, full-width
    /// thresholds.
    Preset(HysteresisPreset),
    /// `inverse = { thresholds = [...], weights = [...], convention = "full-width" }`.
    Custom(PiOperatorSpec),
}

/// Named hysteresis models.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HysteresisPreset {
    /// Edardar's identified Nano-OP65 model (thresholds V, weights µm/V).
    #[serde(rename = "nano-op65")]
    NanoOp65,
}

/// Explicit PI operator parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PiOperatorSpec {
    /// Thresholds, strictly increasing from 0.
    pub thresholds: Vec<f64>,
    /// Weights, `w0 > 0`, others `>= 0`.
    pub weights: Vec<f64>,
    /// Threshold reading (default full width, see [`ThresholdConvention`]).
    #[serde(default)]
    pub convention: ThresholdConvention,
}

impl InverseSpec {
    /// The forward model that is inverted.
    pub fn model(&self) -> Result<PiOperator, ParamError> {
        match self {
            Self::Preset(HysteresisPreset::NanoOp65) => PiOperator::new(
                &op65::THRESHOLDS,
                &op65::WEIGHTS,
                ThresholdConvention::FullWidth,
            ),
            Self::Custom(s) => PiOperator::new(&s.thresholds, &s.weights, s.convention),
        }
    }
}

impl ControllerSpec {
    /// Builds the controller for sample period `ts`, wrapped in output limits if any.
    pub fn build(&self, ts: f64) -> Result<Box<dyn Controller>, ParamError> {
        self.build_inner(ts).map_err(|e| e.within("controller"))
    }

    fn build_inner(&self, ts: f64) -> Result<Box<dyn Controller>, ParamError> {
        match self {
            Self::PiFf(s) => {
                let params = PiFfParams::new(s.kp, s.ki, s.g, s.integrator)?;
                let inverse = match &s.inverse {
                    Some(i) => Some(PiInverse::new(&i.model().map_err(|e| e.within("inverse"))?)),
                    None => None,
                };
                let limits = Limits::new(s.output_min, s.output_max, s.slew_limit)?;
                let c = PiFf::new(params, ts, inverse)?;
                Ok(if limits.is_unlimited() {
                    Box::new(c)
                } else {
                    Box::new(SafetyWrapper::new(c, limits))
                })
            }
        }
    }
}

/// A simulated plant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum PlantSpec {
    /// Nano-OP65 hysteresis plus second-order dynamics.
    #[serde(rename = "nano-op65")]
    NanoOp65(NanoOp65Spec),
    /// A linear transfer function only.
    LinearTf(LinearTfSpec),
}

/// Parameters of the `nano-op65` plant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NanoOp65Spec {
    /// Added to every hysteresis weight, µm/V (the dissertation's robustness runs: 0.15).
    #[serde(default)]
    pub weight_perturbation: f64,
    /// Threshold reading; the default, full width, reproduces the dissertation's Table 3.1.
    #[serde(default)]
    pub convention: ThresholdConvention,
    /// Sensor noise standard deviation, µm.
    #[serde(default)]
    pub noise_std: f64,
    /// ADC resolution; requires `adc_range`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adc_bits: Option<u32>,
    /// ADC full scale `[min, max]`, µm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adc_range: Option<[f64; 2]>,
    /// Noise seed.
    #[serde(default)]
    pub seed: u64,
}

/// Parameters of the `linear-tf` plant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearTfSpec {
    /// Numerator, descending powers of s.
    pub num: Vec<f64>,
    /// Denominator, descending powers of s; strictly proper overall.
    pub den: Vec<f64>,
    /// Sensor noise standard deviation.
    #[serde(default)]
    pub noise_std: f64,
    /// ADC resolution; requires `adc_range`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adc_bits: Option<u32>,
    /// ADC full scale `[min, max]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adc_range: Option<[f64; 2]>,
    /// Noise seed.
    #[serde(default)]
    pub seed: u64,
}

impl PlantSpec {
    /// Builds the plant for sample period `ts`.
    pub fn build(&self, ts: f64) -> Result<Box<dyn Plant>, ParamError> {
        self.build_inner(ts).map_err(|e| e.within("plant"))
    }

    fn build_inner(&self, ts: f64) -> Result<Box<dyn Plant>, ParamError> {
        match self {
            Self::NanoOp65(s) => {
                let opts = NanoOp65Options {
                    weight_perturbation: s.weight_perturbation,
                    convention: s.convention,
                    noise_std: s.noise_std,
                    adc: adc(s.adc_bits, s.adc_range)?,
                    seed: s.seed,
                };
                Ok(Box::new(nano_op65(&opts, ts)?))
            }
            Self::LinearTf(s) => {
                let sensor = Sensor::new(s.noise_std, adc(s.adc_bits, s.adc_range)?, s.seed)?;
                Ok(Box::new(LinearPlant::from_tf(&s.num, &s.den, ts, sensor)?))
            }
        }
    }
}

fn adc(bits: Option<u32>, range: Option<[f64; 2]>) -> Result<Option<Adc>, ParamError> {
    match (bits, range) {
        (Some(b), Some([lo, hi])) => Adc::new(b, lo, hi).map(Some),
        (Some(_), None) => Err(ParamError::new(
            "adc_range",
            "required when adc_bits is set",
        )),
        (None, Some(_)) => Err(ParamError::new(
            "adc_bits",
            "required when adc_range is set",
        )),
        (None, None) => Ok(None),
    }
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
}

impl ReferenceSpec {
    /// Builds the validated reference.
    pub fn build(&self) -> Result<Reference, ParamError> {
        let r = match self {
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
        };
        r.map_err(|e| e.within("reference"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Experiment {
        controller: ControllerSpec,
        plant: PlantSpec,
        reference: ReferenceSpec,
    }

    const EXPERIMENT: &str = r#"
        [controller]
        kind = "pi-ff"
        kp = 3.0
        ki = 50.0
        inverse = "nano-op65"
        output_min = -10.0
        output_max = 10.0

        [plant]
        kind = "nano-op65"
        weight_perturbation = 0.15
        noise_std = 0.001
        adc_bits = 16
        adc_range = [-50.0, 50.0]
        seed = 3

        [reference]
        kind = "sine"
        amplitude = 25.0
        frequency = 10.0
    "#;

    #[test]
    fn parses_and_builds_an_experiment() {
        let e: Experiment = toml::from_str(EXPERIMENT).unwrap();
        let ControllerSpec::PiFf(c) = &e.controller;
        assert_eq!(c.g, 1.0);
        assert_eq!(c.integrator, Integrator::Trapezoidal);
        assert_eq!(
            c.inverse,
            Some(InverseSpec::Preset(HysteresisPreset::NanoOp65))
        );
        let PlantSpec::NanoOp65(p) = &e.plant else {
            panic!("{:?}", e.plant)
        };
        assert_eq!(p.convention, ThresholdConvention::FullWidth);
        let ctrl = e.controller.build(2e-5).unwrap();
        assert_eq!(ctrl.name(), "pi-ff");
        assert_eq!(e.plant.build(2e-5).unwrap().name(), "nano-op65");
        assert_eq!(e.reference.build().unwrap().frequency(), 10.0);
    }

    #[test]
    fn parses_the_other_variants() {
        let c: ControllerSpec = toml::from_str(
            r#"
            kind = "pi-ff"
            kp = 1.0
            ki = 2.0
            integrator = "forward-euler"
            inverse = { thresholds = [0.0, 1.0], weights = [2.0, 0.5], convention = "half-width" }
            "#,
        )
        .unwrap();
        c.build(1e-4).unwrap();
        let p: PlantSpec =
            toml::from_str("kind = \"linear-tf\"\nnum = [1.717e8]\nden = [1.0, 5.743e3, 1.717e8]")
                .unwrap();
        assert_eq!(p.build(1e-5).unwrap().name(), "linear-tf");
        for r in [
            "kind = \"sum-of-sines\"\ncomponents = [{ amplitude = 1.0, frequency = 25.0 }, { amplitude = 2.0, frequency = 50.0, phase = 0.5 }]",
            "kind = \"triangle\"\namplitude = 1.0\nfrequency = 5.0",
            "kind = \"sawtooth\"\namplitude = 1.0\nfrequency = 5.0\noffset = 2.0\nphase = 1.0",
            "kind = \"constant\"\nvalue = 3.0",
        ] {
            let spec: ReferenceSpec = toml::from_str(r).unwrap();
            spec.build().unwrap();
        }
    }

    #[test]
    fn rejects_unknown_keys() {
        for bad in [
            "kind = \"pi-ff\"\nkp = 1.0\nki = 1.0\nkd = 1.0",
            "kind = \"pi-ff\"\nkp = 1.0\nki = 1.0\ninverse = { thresholds = [0.0], weights = [1.0], extra = 1 }",
            "kind = \"pid\"\nkp = 1.0\nki = 1.0",
        ] {
            assert!(toml::from_str::<ControllerSpec>(bad).is_err(), "{bad}");
        }
        assert!(
            toml::from_str::<PlantSpec>("kind = \"nano-op65\"\nweight_perturbaton = 0.1").is_err()
        );
        assert!(toml::from_str::<ReferenceSpec>(
            "kind = \"sine\"\namplitude = 1.0\nfrequency = 1.0\nfreq = 2.0"
        )
        .is_err());
    }

    #[test]
    fn errors_name_the_field() {
        let spec = ControllerSpec::PiFf(PiFfSpec {
            kp: f64::NAN,
            ki: 1.0,
            g: 1.0,
            integrator: Integrator::default(),
            inverse: None,
            output_min: None,
            output_max: None,
            slew_limit: None,
        });
        let err = spec.build(1e-4).err().unwrap();
        assert_eq!(
            err.to_string(),
            "controller.kp: must be finite and >= 0, got NaN"
        );
        let spec: ControllerSpec = toml::from_str(
            "kind = \"pi-ff\"\nkp = 1.0\nki = 1.0\ninverse = { thresholds = [0.0, 0.5, 0.4], weights = [1.0, 1.0, 1.0] }",
        )
        .unwrap();
        let err = spec.build(1e-4).err().unwrap();
        assert_eq!(err.field, "controller.inverse.thresholds[2]");
        let p: PlantSpec = toml::from_str("kind = \"nano-op65\"\nadc_bits = 12").unwrap();
        assert_eq!(p.build(1e-4).err().unwrap().field, "plant.adc_range");
        let p: PlantSpec =
            toml::from_str("kind = \"nano-op65\"\nweight_perturbation = -6.0").unwrap();
        assert_eq!(
            p.build(1e-4).err().unwrap().field,
            "plant.weight_perturbation.weights[0]"
        );
        let r: ReferenceSpec =
            toml::from_str("kind = \"sine\"\namplitude = -1.0\nfrequency = 1.0").unwrap();
        assert_eq!(r.build().unwrap_err().field, "reference.amplitude");
        let err = PlantSpec::LinearTf(LinearTfSpec {
            num: vec![1.0],
            den: vec![1.0, 1.0],
            noise_std: 0.0,
            adc_bits: None,
            adc_range: None,
            seed: 0,
        })
        .build(0.0)
        .err()
        .unwrap();
        assert_eq!(err.field, "plant.ts");
    }
}
