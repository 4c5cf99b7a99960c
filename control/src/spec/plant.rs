//! Plant specifications: the `[plant]` table of the simulator's configuration.
use serde::{Deserialize, Serialize};

use super::controller::{InverseSpec, P246Spec};
use crate::bouc_wen::{Bimorph, BimorphParams};
use crate::error::ParamError;
use crate::hysteresis::ThresholdConvention;
use crate::linear::ContinuousSs;
use crate::plant::{nano_op65, Adc, HysteresisPlant, LinearPlant, NanoOp65Options, Sensor};
use crate::Plant;

/// A simulated plant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum PlantSpec {
    /// Nano-OP65 hysteresis plus second-order dynamics.
    #[serde(rename = "nano-op65")]
    NanoOp65(NanoOp65Spec),
    /// A linear transfer function only.
    LinearTf(LinearTfSpec),
    /// Chen et al.'s piezoelectric bimorph with Bouc–Wen hysteresis, input V, output m.
    Bimorph(BimorphSpec),
    /// Hwang et al.'s identified P-246.70 model, input and output µm, `T_c = 0.8 ms` only.
    #[serde(rename = "p246")]
    P246(P246Spec),
}

fn chen() -> BimorphParams {
    BimorphParams::CHEN
}
fn bw_m() -> f64 {
    chen().m
}
fn bw_b() -> f64 {
    chen().b
}
fn bw_k() -> f64 {
    chen().k
}
fn bw_d() -> f64 {
    chen().d
}
fn bw_alpha() -> f64 {
    chen().alpha
}
fn bw_beta() -> f64 {
    chen().beta
}
fn bw_gamma() -> f64 {
    chen().gamma
}
fn bw_limit() -> f64 {
    chen().input_limit
}
fn bw_substeps() -> u32 {
    16
}

/// Parameters of the `bimorph` plant; defaults are Chen et al. eq. (3), SI units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BimorphSpec {
    /// Mass, kg.
    #[serde(default = "bw_m")]
    pub m: f64,
    /// Damping, N·s/m.
    #[serde(default = "bw_b")]
    pub b: f64,
    /// Stiffness, N/m.
    #[serde(default = "bw_k")]
    pub k: f64,
    /// Piezoelectric coefficient, m/V.
    #[serde(default = "bw_d")]
    pub d: f64,
    /// Bouc–Wen α.
    #[serde(default = "bw_alpha")]
    pub alpha: f64,
    /// Bouc–Wen β, 1/V.
    #[serde(default = "bw_beta")]
    pub beta: f64,
    /// Bouc–Wen γ, 1/V.
    #[serde(default = "bw_gamma")]
    pub gamma: f64,
    /// Input clipped to ±this, V (default 112.5).
    #[serde(default = "bw_limit")]
    pub input_limit: f64,
    /// RK4 steps per input jump and per sample period (default 16).
    #[serde(default = "bw_substeps")]
    pub substeps: u32,
    /// Sensor noise standard deviation, m.
    #[serde(default)]
    pub noise_std: f64,
    /// ADC resolution; requires `adc_range`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adc_bits: Option<u32>,
    /// ADC full scale `[min, max]`, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adc_range: Option<[f64; 2]>,
    /// Noise seed.
    #[serde(default)]
    pub seed: u64,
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
    /// A Prandtl–Ishlinskii operator in front of the dynamics, `y = G(s)·Γ[u]` as in the
    /// Nano-OP65 model: a preset name or `{ thresholds, weights }`, as `hil identify`
    /// writes it for a stage it identified. None: the dynamics alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hysteresis: Option<InverseSpec>,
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

    /// The `kind` as written in files, e.g. `"nano-op65"`.
    pub fn kind_name(&self) -> &'static str {
        match self {
            Self::NanoOp65(_) => "nano-op65",
            Self::LinearTf(_) => "linear-tf",
            Self::Bimorph(_) => "bimorph",
            Self::P246(_) => "p246",
        }
    }

    /// The only sample period the plant exists at, for models identified in discrete
    /// time (`p246`: 0.8 ms); `None` for continuous models, which take any period.
    pub fn native_sample_period(&self) -> Option<f64> {
        match self {
            Self::P246(_) => Some(crate::hwang::model::TC),
            _ => None,
        }
    }

    /// Sets the noise seed, whatever the kind.
    pub fn set_seed(&mut self, seed: u64) {
        match self {
            Self::NanoOp65(s) => s.seed = seed,
            Self::LinearTf(s) => s.seed = seed,
            Self::Bimorph(s) => s.seed = seed,
            Self::P246(s) => s.seed = seed,
        }
    }

    fn build_inner(&self, ts: f64) -> Result<Box<dyn Plant>, ParamError> {
        match self {
            Self::P246(s) => s.build(ts),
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
                match &s.hysteresis {
                    None => Ok(Box::new(LinearPlant::from_tf(&s.num, &s.den, ts, sensor)?)),
                    Some(h) => {
                        let op = h.model().map_err(|e| e.within("hysteresis"))?;
                        let dynamics = ContinuousSs::from_tf(&s.num, &s.den)?;
                        Ok(Box::new(HysteresisPlant::new(
                            "linear-tf",
                            op,
                            &dynamics,
                            ts,
                            sensor,
                        )?))
                    }
                }
            }
            Self::Bimorph(s) => {
                let params = BimorphParams {
                    m: s.m,
                    b: s.b,
                    k: s.k,
                    d: s.d,
                    alpha: s.alpha,
                    beta: s.beta,
                    gamma: s.gamma,
                    input_limit: s.input_limit,
                };
                let sensor = Sensor::new(s.noise_std, adc(s.adc_bits, s.adc_range)?, s.seed)?;
                Ok(Box::new(Bimorph::new(params, ts, s.substeps, sensor)?))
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
