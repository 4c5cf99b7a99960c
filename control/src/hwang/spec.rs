//! Experiment-file specifications of the `p246` plant and the `hwang-forward` and `ivsc`
//! controllers; [`crate::spec`] lists them as variants. Defaults are the paper's values
//! where it prints them.

use crate::spec::OutputLimits;
use serde::{Deserialize, Serialize};

use super::dvsc::DvscParams;
use super::forward::{ForwardParams, HwangForward};
use super::ivsc::Ivsc;
use super::model::ModelParams;
use super::plant::{p246, P246Options};
use crate::error::ParamError;
use crate::plant::Adc;
use crate::safety::{Limits, SafetyWrapper};
use crate::{Controller, Plant};

fn one() -> f64 {
    1.0
}
fn n_rho() -> u32 {
    super::forward::N_RHO
}
fn surface() -> Vec<f64> {
    DvscParams::section_v().surface().to_vec()
}
fn beta() -> f64 {
    DvscParams::section_v().beta()
}
fn k_max() -> f64 {
    DvscParams::section_v().k_max()
}
fn lambda() -> f64 {
    DvscParams::section_v().lambda()
}

/// Parameters of the `p246` plant: Hwang et al.'s identified P-246.70 model (Appendix B),
/// input and output in µm, only at `T_c = 0.8 ms`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct P246Spec {
    /// Scales `B(q⁻¹)` against the model the controllers invert (default 1).
    #[serde(default = "one")]
    pub gain: f64,
    /// Output offset, µm (thermal expansion, 2 µm/K for this stage).
    #[serde(default)]
    pub offset: f64,
    /// Sensor noise standard deviation, µm.
    #[serde(default)]
    pub noise_std: f64,
    /// ADC resolution; requires `adc_range`. The paper's card: 14 bits over
    /// `[-57.344, 57.344]` µm (0.007 µm per code).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adc_bits: Option<u32>,
    /// ADC full scale `[min, max]`, µm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adc_range: Option<[f64; 2]>,
    /// Noise seed.
    #[serde(default)]
    pub seed: u64,
}

impl Default for P246Spec {
    fn default() -> Self {
        Self {
            gain: 1.0,
            offset: 0.0,
            noise_std: 0.0,
            adc_bits: None,
            adc_range: None,
            seed: 0,
        }
    }
}

impl P246Spec {
    /// Builds the plant (`ts` must be 0.8 ms).
    pub fn build(&self, ts: f64) -> Result<Box<dyn Plant>, ParamError> {
        let adc = match (self.adc_bits, self.adc_range) {
            (Some(b), Some([lo, hi])) => Some(Adc::new(b, lo, hi)?),
            (Some(_), None) => {
                return Err(ParamError::new(
                    "adc_range",
                    "required when adc_bits is set",
                ))
            }
            (None, Some(_)) => {
                return Err(ParamError::new(
                    "adc_bits",
                    "required when adc_range is set",
                ))
            }
            (None, None) => None,
        };
        let opts = P246Options {
            gain: self.gain,
            offset: self.offset,
            noise_std: self.noise_std,
            adc,
            seed: self.seed,
        };
        Ok(Box::new(p246(&opts, ts)?))
    }
}

/// Parameters of the `hwang-forward` controller, (13)–(15) on the Appendix B model;
/// output `u` in µm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HwangForwardSpec {
    /// Samples of blending between the branch inverses after a change of direction
    /// (default 20; the paper prints no value).
    #[serde(default = "n_rho")]
    pub n_rho: u32,
    /// Output limits: `output_min`, `output_max`, `slew_limit`.
    #[serde(flatten)]
    pub limits: OutputLimits,
}

impl Default for HwangForwardSpec {
    fn default() -> Self {
        Self {
            n_rho: n_rho(),
            limits: OutputLimits::NONE,
        }
    }
}

/// Parameters of the `ivsc` controller: forward control plus the DVSC of section V.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IvscSpec {
    /// As for `hwang-forward` (default 20, not printed).
    #[serde(default = "n_rho")]
    pub n_rho: u32,
    /// Sliding surface `[d_1 … d_{n_s}]` (default `[-0.4, 0.04]`, section V).
    #[serde(default = "surface")]
    pub surface: Vec<f64>,
    /// `β` of (36) (default 0.01).
    #[serde(default = "beta")]
    pub beta: f64,
    /// `k_max` of (39) (default 0.001).
    #[serde(default = "k_max")]
    pub k_max: f64,
    /// Boundary layer `λ_i` of (51) (default 0.1).
    #[serde(default = "lambda")]
    pub lambda: f64,
    /// Output limits: `output_min`, `output_max`, `slew_limit`.
    #[serde(flatten)]
    pub limits: OutputLimits,
}

impl Default for IvscSpec {
    fn default() -> Self {
        Self {
            n_rho: n_rho(),
            surface: surface(),
            beta: beta(),
            k_max: k_max(),
            lambda: lambda(),
            limits: OutputLimits::NONE,
        }
    }
}

fn limited<C: Controller + 'static>(c: C, limits: Limits) -> Box<dyn Controller> {
    if limits.is_unlimited() {
        Box::new(c)
    } else {
        Box::new(SafetyWrapper::new(c, limits))
    }
}

impl HwangForwardSpec {
    /// Builds the controller (`ts` must be 0.8 ms).
    pub fn build(&self, ts: f64) -> Result<Box<dyn Controller>, ParamError> {
        let limits = self.limits.build()?;
        let c = HwangForward::new(
            ModelParams::appendix_b(),
            ForwardParams::new(self.n_rho)?,
            ts,
        )?;
        Ok(limited(c, limits))
    }
}

impl IvscSpec {
    /// The validated DVSC parameters.
    pub fn dvsc(&self) -> Result<DvscParams, ParamError> {
        DvscParams::new(&self.surface, self.beta, self.k_max, self.lambda)
    }

    /// Builds the controller (`ts` must be 0.8 ms).
    pub fn build(&self, ts: f64) -> Result<Box<dyn Controller>, ParamError> {
        let limits = self.limits.build()?;
        let c = Ivsc::new(
            ModelParams::appendix_b(),
            ForwardParams::new(self.n_rho)?,
            self.dvsc()?,
            ts,
        )?;
        Ok(limited(c, limits))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_and_errors_name_fields() {
        let s = IvscSpec::default();
        assert_eq!(s.surface, [-0.4, 0.04]);
        assert_eq!((s.beta, s.k_max, s.lambda), (0.01, 0.001, 0.1));
        assert_eq!(s.build(8e-4).unwrap().name(), "ivsc");
        assert_eq!(s.build(1e-4).err().unwrap().field, "ts");
        let bad = IvscSpec {
            surface: vec![-0.6, 0.04],
            ..Default::default()
        };
        assert_eq!(bad.build(8e-4).err().unwrap().field, "surface[0]");
        let f = HwangForwardSpec {
            n_rho: 0,
            ..Default::default()
        };
        assert_eq!(f.build(8e-4).err().unwrap().field, "n_rho");
        let p = P246Spec {
            adc_bits: Some(14),
            ..Default::default()
        };
        assert_eq!(p.build(8e-4).err().unwrap().field, "adc_range");
        assert_eq!(P246Spec::default().build(8e-4).unwrap().name(), "p246");
    }

    #[test]
    fn selectable_from_toml() {
        use crate::spec::{ControllerSpec, PlantSpec};
        for (text, name) in [
            ("kind = \"hwang-forward\"", "hwang-forward"),
            ("kind = \"hwang-forward\"\nn_rho = 50\noutput_min = -60.0\noutput_max = 60.0", "hwang-forward"),
            ("kind = \"ivsc\"", "ivsc"),
            ("kind = \"ivsc\"\nsurface = [-0.3]\nbeta = 0.05\nk_max = 0.0\nlambda = 1.0\nn_rho = 5", "ivsc"),
        ] {
            let spec: ControllerSpec = toml::from_str(text).expect(text);
            assert_eq!(spec.build(8e-4).expect(text).name(), name);
        }
        let ControllerSpec::Ivsc(s) = toml::from_str("kind = \"ivsc\"").unwrap() else {
            panic!()
        };
        assert_eq!(s, IvscSpec::default());
        assert_eq!(
            toml::from_str::<ControllerSpec>("kind = \"ivsc\"\nbeta = 2.0")
                .unwrap()
                .build(8e-4)
                .err()
                .unwrap()
                .field,
            "controller.beta"
        );
        assert!(toml::from_str::<ControllerSpec>("kind = \"ivsc\"\nkmax = 0.1").is_err());
        let mut p: PlantSpec = toml::from_str(
            "kind = \"p246\"\ngain = 1.1\noffset = 2.0\nnoise_std = 0.005\nadc_bits = 14\nadc_range = [-57.344, 57.344]",
        )
        .unwrap();
        assert_eq!(p.kind_name(), "p246");
        p.set_seed(4);
        assert_eq!(p.build(8e-4).unwrap().name(), "p246");
        assert_eq!(p.build(2e-5).err().unwrap().field, "plant.ts");
    }
}
