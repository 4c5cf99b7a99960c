//! Serde specifications of controllers, plants and references, as written in the
//! daemon's experiment file and the plant simulator's configuration. Every struct rejects
//! unknown keys; enums are internally tagged by `kind` with kebab-case names.
//!
//! Building validates everything and names the offending field in the error, e.g.
//! `controller.kp: must be finite and >= 0, got NaN`.

use serde::{Deserialize, Serialize};

use crate::bouc_wen::{Bimorph, BimorphParams};
use crate::error::ParamError;
pub use crate::hwang::spec::{HwangForwardSpec, IvscSpec, P246Spec};
use crate::hysteresis::{nano_op65 as op65, PiInverse, PiOperator, ThresholdConvention};
use crate::pi_ff::{Integrator, PiFf, PiFfParams};
use crate::pid::{Pid, PidParams};
use crate::plant::{nano_op65, Adc, LinearPlant, NanoOp65Options, Sensor};
use crate::reference::{Reference, SineComponent, Waveform};
use crate::safety::{Limits, SafetyWrapper};
use crate::tf_controller::{Discretisation, Domain, LinearController, LinearParams, LinearSystem};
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
    /// Any linear controller from a transfer function or state-space matrices.
    Linear(LinearSpec),
    /// Edardar chapter 5: the H∞ feedback controller (5.10) with `K_ff = 1` and the
    /// nominal inverse, a preset of `linear`.
    HInfinity(HInfinitySpec),
    /// The Åström–Wittenmark PID of Hwang, Jan & Chen (52), with the corrected `s0`.
    Pid(PidSpec),
    /// Hwang et al.'s forward control (13)–(15) on their identified model.
    HwangForward(HwangForwardSpec),
    /// Hwang et al.'s intelligent VSC: forward control plus the DVSC (41)–(51).
    Ivsc(IvscSpec),
    /// Edardar chapter 4: sliding-mode control with the nominal inverse.
    Smc(SmcSpec),
    /// Chen et al. (55)–(59): almost-disturbance-decoupling controller, SI units.
    ChenAdd(ChenAddSpec),
}

fn pid_default() -> PidParams {
    PidParams::hwang_52e()
}

/// Parameters of the `pid` controller; defaults are Hwang et al. (52e), times read as
/// seconds. `u = kp [b r − y + (1/T_i)∫e + T_d d/dt(−y) filtered by N]`, then the optional
/// inverse.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidSpec {
    /// Proportional gain (default 0.1).
    #[serde(default = "pid_kp")]
    pub kp: f64,
    /// Integral time `T_i`, s (default 3).
    #[serde(default = "pid_ti")]
    pub ti: f64,
    /// Derivative time `T_d`, s (default 20); 0 gives a PI.
    #[serde(default = "pid_td")]
    pub td: f64,
    /// Derivative filter `N` (default 3).
    #[serde(default = "pid_n")]
    pub n: f64,
    /// Set-point weight `b` (default 15, as printed; Åström–Wittenmark advise `b <= 1`).
    #[serde(default = "pid_b")]
    pub b: f64,
    /// Hysteresis inverse applied to the PID output; none: output `u` directly.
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

fn pid_kp() -> f64 {
    pid_default().kp()
}
fn pid_ti() -> f64 {
    pid_default().ti()
}
fn pid_td() -> f64 {
    pid_default().td()
}
fn pid_n() -> f64 {
    pid_default().n()
}
fn pid_b() -> f64 {
    pid_default().b()
}

/// Where a `linear` controller's coefficients live.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DomainSpec {
    /// Powers of `s`; discretised by `discretisation`.
    #[default]
    Continuous,
    /// Powers of `z` (or discrete matrices), designed for `sample_period`.
    Discrete,
}

/// Parameters of the `linear` controller: `u_d = feedforward_gain·r + K e`, `e = r − y`,
/// then the optional inverse. Give `K` either as `num`/`den` (descending powers) or as
/// `a` (rows), `b`, `c`, `d`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearSpec {
    /// Numerator of `K`, descending powers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num: Option<Vec<f64>>,
    /// Denominator of `K`, descending powers; `deg num <= deg den`, `deg den >= 1`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub den: Option<Vec<f64>>,
    /// `A`, row by row.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a: Option<Vec<Vec<f64>>>,
    /// `B`, one entry per state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b: Option<Vec<f64>>,
    /// `C`, one entry per state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c: Option<Vec<f64>>,
    /// `D` (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d: Option<f64>,
    /// `continuous` (default) or `discrete`.
    #[serde(default)]
    pub domain: DomainSpec,
    /// Continuous only: `tustin` (default) or `zoh`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub discretisation: Option<Discretisation>,
    /// Continuous Tustin only: prewarping frequency, Hz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prewarp_frequency: Option<f64>,
    /// Discrete only, required: the period `K(z)` was designed for, s; must equal the
    /// experiment's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_period: Option<f64>,
    /// Feedforward gain on `r` (default 0).
    #[serde(default)]
    pub feedforward_gain: f64,
    /// Hysteresis inverse applied to `u_d`; none: output `u_d` directly.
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

impl LinearSpec {
    fn system(&self) -> Result<LinearSystem<'_>, ParamError> {
        let tf = self.num.is_some() || self.den.is_some();
        let ss = self.a.is_some() || self.b.is_some() || self.c.is_some() || self.d.is_some();
        match (tf, ss) {
            (true, true) => Err(ParamError::new(
                "num",
                "give either num/den or a/b/c/d, not both",
            )),
            (false, false) => Err(ParamError::new("num", "required (or a/b/c/d)")),
            (true, false) => match (&self.num, &self.den) {
                (Some(num), Some(den)) => Ok(LinearSystem::TransferFunction { num, den }),
                (None, _) => Err(ParamError::new("num", "required with den")),
                (_, None) => Err(ParamError::new("den", "required with num")),
            },
            (false, true) => match (&self.a, &self.b, &self.c) {
                (Some(a), Some(b), Some(c)) => Ok(LinearSystem::StateSpace {
                    a,
                    b,
                    c,
                    d: self.d.unwrap_or(0.0),
                }),
                (None, _, _) => Err(ParamError::new("a", "required with b, c, d")),
                (_, None, _) => Err(ParamError::new("b", "required with a, c, d")),
                (_, _, None) => Err(ParamError::new("c", "required with a, b, d")),
            },
        }
    }

    fn domain(&self) -> Result<Domain, ParamError> {
        match self.domain {
            DomainSpec::Continuous => {
                if self.sample_period.is_some() {
                    return Err(ParamError::new(
                        "sample_period",
                        "only for domain = \"discrete\" (a continuous K is discretised at the experiment's period)",
                    ));
                }
                Ok(Domain::Continuous {
                    discretisation: self.discretisation.unwrap_or_default(),
                    prewarp_hz: self.prewarp_frequency,
                })
            }
            DomainSpec::Discrete => {
                if self.discretisation.is_some() {
                    return Err(ParamError::new(
                        "discretisation",
                        "only for domain = \"continuous\"",
                    ));
                }
                if self.prewarp_frequency.is_some() {
                    return Err(ParamError::new(
                        "prewarp_frequency",
                        "only for domain = \"continuous\"",
                    ));
                }
                let sample_period = self.sample_period.ok_or_else(|| {
                    ParamError::new("sample_period", "required for domain = \"discrete\"")
                })?;
                Ok(Domain::Discrete { sample_period })
            }
        }
    }
}

fn default_hinf_num() -> Vec<f64> {
    crate::h_infinity::K_FB_NUM.to_vec()
}

fn default_hinf_den() -> Vec<f64> {
    crate::h_infinity::K_FB_DEN.to_vec()
}

fn default_hinf_inverse() -> InverseChoice {
    InverseChoice::On(InverseSpec::Preset(HysteresisPreset::NanoOp65))
}

/// `inverse = "none"`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoInverse {
    /// No inverse: the controller outputs `u_d`.
    None,
}

/// An inverse that is on by default: a model as in [`InverseSpec`], or `"none"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum InverseChoice {
    /// Invert this model.
    On(InverseSpec),
    /// `"none"`.
    Off(NoInverse),
}

/// Parameters of the `h-infinity` controller (Edardar section 5.3): Fig. 5.4's
/// `u_d = K_ff y_r + K_fb (y_r − y)`, (5.6), followed by the nominal inverse (section 5.4
/// shows the loop with the inverse, which is the better one). Defaults are the paper's:
/// `K_fb(s) = (2700 s + 1.62e6)/(s² + 376 s + 4.1e4)` (5.10), `K_ff = 1`, inverse
/// `nano-op65`. Note `K_fb(0) ≈ 39.5`: no integrator, so a constant error remains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HInfinitySpec {
    /// Numerator of `K_fb(s)`.
    #[serde(default = "default_hinf_num")]
    pub num: Vec<f64>,
    /// Denominator of `K_fb(s)`.
    #[serde(default = "default_hinf_den")]
    pub den: Vec<f64>,
    /// `K_ff` (default 1).
    #[serde(default = "one")]
    pub feedforward_gain: f64,
    /// `tustin` (default) or `zoh`.
    #[serde(default)]
    pub discretisation: Discretisation,
    /// Tustin prewarping frequency, Hz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prewarp_frequency: Option<f64>,
    /// Inverse (default `"nano-op65"`); `"none"` outputs `u_d`.
    #[serde(default = "default_hinf_inverse")]
    pub inverse: InverseChoice,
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

impl Default for HInfinitySpec {
    fn default() -> Self {
        Self {
            num: default_hinf_num(),
            den: default_hinf_den(),
            feedforward_gain: crate::h_infinity::K_FF,
            discretisation: Discretisation::Tustin,
            prewarp_frequency: None,
            inverse: default_hinf_inverse(),
            output_min: None,
            output_max: None,
            slew_limit: None,
        }
    }
}

fn build_inverse(spec: Option<&InverseSpec>) -> Result<Option<PiInverse>, ParamError> {
    match spec {
        Some(i) => Ok(Some(PiInverse::new(
            &i.model().map_err(|e| e.within("inverse"))?,
        ))),
        None => Ok(None),
    }
}

fn limited<C: Controller + 'static>(c: C, limits: Limits) -> Box<dyn Controller> {
    if limits.is_unlimited() {
        Box::new(c)
    } else {
        Box::new(SafetyWrapper::new(c, limits))
    }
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

// Specs of the chapter 4 SMC and Chen's controller.

fn smc_default() -> crate::smc::SmcParams {
    crate::smc::SmcParams::edardar_4_5()
}
fn smc_a0() -> f64 {
    crate::plant::NANO_OP65_A0
}
fn smc_a1() -> f64 {
    crate::plant::NANO_OP65_A1
}
fn smc_sigma0() -> f64 {
    smc_default().surface().0
}
fn smc_sigma1() -> f64 {
    smc_default().surface().1
}
fn smc_mu() -> f64 {
    smc_default().surface().2
}
fn smc_k0() -> f64 {
    smc_default().bound().0
}
fn smc_k1() -> f64 {
    smc_default().bound().1
}
fn smc_observer_pole() -> f64 {
    5.0 * crate::plant::NANO_OP65_A0.sqrt()
}
fn yes() -> bool {
    true
}
fn chen_eps() -> f64 {
    1.0 / 3000.0
}

/// Parameters of the `smc` controller (Edardar chapter 4). Defaults: the Nano-OP65 model
/// (`a0 = 1.717e8`, `a1 = 5.743e3`) and the section 4.5 sinusoid runs (`σ1 = 3e4`,
/// `σ0 = 3e5`, `μ = 1e4`, slope–intercept bound `k0 = 0.09`, `k1 = 3.6`), velocity from
/// the observer, inverse `nano-op65`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmcSpec {
    /// Model `a0` (`ω_n²`), 1/s².
    #[serde(default = "smc_a0")]
    pub a0: f64,
    /// Model `a1` (`2ζω_n`), 1/s.
    #[serde(default = "smc_a1")]
    pub a1: f64,
    /// Surface coefficient of the error integral, 1/s².
    #[serde(default = "smc_sigma0")]
    pub sigma0: f64,
    /// Surface coefficient of the error, 1/s.
    #[serde(default = "smc_sigma1")]
    pub sigma1: f64,
    /// Boundary layer `μ` (units of `s`: output per second).
    #[serde(default = "smc_mu")]
    pub mu: f64,
    /// Inversion-error bound gain `k0` in [0, 1).
    #[serde(default = "smc_k0")]
    pub k0: f64,
    /// Inversion-error bound constant `k1` (output units).
    #[serde(default = "smc_k1")]
    pub k1: f64,
    /// Margin `b0` added to `β` (default 0).
    #[serde(default)]
    pub b0: f64,
    /// Include the equivalent control (4.7) (default true; false: switching only).
    #[serde(default = "yes")]
    pub equivalent_control: bool,
    /// `observer` (default) or `plant` (the simulator's true velocity, second input
    /// channel; observer as fallback).
    #[serde(default)]
    pub velocity: crate::smc::VelocitySource,
    /// Observer error poles, rad/s (default 5 ω_n).
    #[serde(default = "smc_observer_pole")]
    pub observer_pole: f64,
    /// Inverse (default `"nano-op65"`); `"none"` outputs `u_d`.
    #[serde(default = "default_hinf_inverse")]
    pub inverse: InverseChoice,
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

/// Parameters of the `chen-add` controller; defaults `ε1 = ε2 = 1/3000`, Tustin.
/// Inputs and reference in metres, output in volts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChenAddSpec {
    /// `ε1 > 0`.
    #[serde(default = "chen_eps")]
    pub eps1: f64,
    /// `ε2 > 0`.
    #[serde(default = "chen_eps")]
    pub eps2: f64,
    /// `tustin` (default) or `zoh`.
    #[serde(default)]
    pub discretisation: crate::chen_add::ChenDiscretisation,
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

impl SmcSpec {
    fn build(&self, ts: f64) -> Result<Box<dyn Controller>, ParamError> {
        let s = self;
        let params = crate::smc::SmcParams::new(
            s.a0,
            s.a1,
            s.sigma0,
            s.sigma1,
            s.mu,
            s.k0,
            s.k1,
            s.b0,
            s.equivalent_control,
            s.velocity,
            s.observer_pole,
        )?;
        let inverse = match &s.inverse {
            InverseChoice::On(i) => build_inverse(Some(i))?,
            InverseChoice::Off(NoInverse::None) => None,
        };
        let limits = Limits::new(s.output_min, s.output_max, s.slew_limit)?;
        Ok(limited(crate::smc::Smc::new(params, ts, inverse)?, limits))
    }
}

impl ChenAddSpec {
    fn build(&self, ts: f64) -> Result<Box<dyn Controller>, ParamError> {
        let params =
            crate::chen_add::ChenAddParams::new(self.eps1, self.eps2, self.discretisation)?;
        let limits = Limits::new(self.output_min, self.output_max, self.slew_limit)?;
        Ok(limited(crate::chen_add::ChenAdd::new(params, ts)?, limits))
    }
}

impl ControllerSpec {
    /// Builds the controller for sample period `ts`, wrapped in output limits if any.
    pub fn build(&self, ts: f64) -> Result<Box<dyn Controller>, ParamError> {
        self.build_inner(ts).map_err(|e| e.within("controller"))
    }

    fn build_inner(&self, ts: f64) -> Result<Box<dyn Controller>, ParamError> {
        match self {
            Self::HwangForward(s) => s.build(ts),
            Self::Ivsc(s) => s.build(ts),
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
            Self::Linear(s) => {
                let params = LinearParams::new(&s.system()?, s.domain()?, s.feedforward_gain, ts)?;
                let inverse = build_inverse(s.inverse.as_ref())?;
                let limits = Limits::new(s.output_min, s.output_max, s.slew_limit)?;
                Ok(limited(
                    LinearController::new("linear", params, inverse),
                    limits,
                ))
            }
            Self::Pid(s) => {
                let params = PidParams::new(s.kp, s.ti, s.td, s.n, s.b)?;
                let inverse = build_inverse(s.inverse.as_ref())?;
                let limits = Limits::new(s.output_min, s.output_max, s.slew_limit)?;
                Ok(limited(Pid::new(params, ts, inverse)?, limits))
            }
            Self::HInfinity(s) => {
                let system = LinearSystem::TransferFunction {
                    num: &s.num,
                    den: &s.den,
                };
                let domain = Domain::Continuous {
                    discretisation: s.discretisation,
                    prewarp_hz: s.prewarp_frequency,
                };
                let params = LinearParams::new(&system, domain, s.feedforward_gain, ts)?;
                let inverse = match &s.inverse {
                    InverseChoice::On(i) => build_inverse(Some(i))?,
                    InverseChoice::Off(NoInverse::None) => None,
                };
                let limits = Limits::new(s.output_min, s.output_max, s.slew_limit)?;
                Ok(limited(
                    LinearController::new("h-infinity", params, inverse),
                    limits,
                ))
            }
            Self::Smc(s) => s.build(ts),
            Self::ChenAdd(s) => s.build(ts),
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
                Ok(Box::new(LinearPlant::from_tf(&s.num, &s.den, ts, sensor)?))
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
        let ControllerSpec::PiFf(c) = &e.controller else {
            panic!("{:?}", e.controller)
        };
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
        let mut p: PlantSpec = toml::from_str(
            "kind = \"bimorph\"\nnoise_std = 1e-9\nadc_bits = 16\nadc_range = [-1e-4, 1e-4]",
        )
        .unwrap();
        assert_eq!(p.build(1e-4).unwrap().name(), "bimorph");
        assert_eq!(p.kind_name(), "bimorph");
        p.set_seed(7);
        let PlantSpec::Bimorph(b) = &p else { panic!() };
        assert_eq!((b.seed, b.k, b.substeps), (7, 4385.0, 16));
        let p: PlantSpec = toml::from_str("kind = \"bimorph\"\ngamma = 0.5").unwrap();
        assert_eq!(p.build(1e-4).err().unwrap().field, "plant.gamma");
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
    fn parses_linear_controllers() {
        for (text, name) in [
            ("kind = \"linear\"\nnum = [3.0, 50.0]\nden = [1.0, 0.0]", "linear"),
            ("kind = \"linear\"\nnum = [3.0, 50.0]\nden = [1.0, 0.0]\ndiscretisation = \"zoh\"\nfeedforward_gain = 1.0\ninverse = \"nano-op65\"\noutput_max = 5.0", "linear"),
            ("kind = \"linear\"\nnum = [1.0, 2.0]\nden = [1.0, 3.0, 4.0]\nprewarp_frequency = 100.0", "linear"),
            ("kind = \"linear\"\na = [[0.0, 1.0], [-4.0, -3.0]]\nb = [0.0, 1.0]\nc = [2.0, 1.0]", "linear"),
            ("kind = \"linear\"\ndomain = \"discrete\"\nsample_period = 1e-4\nnum = [0.5, -0.2]\nden = [1.0, -0.9]", "linear"),
            ("kind = \"h-infinity\"", "h-infinity"),
            ("kind = \"pid\"", "pid"),
            ("kind = \"pid\"\nkp = 2.0\nti = 0.01\ntd = 0.0\nb = 1.0\ninverse = \"nano-op65\"\noutput_min = -5.0", "pid"),
            ("kind = \"h-infinity\"\ninverse = \"none\"\nfeedforward_gain = 0.5\nprewarp_frequency = 250.0", "h-infinity"),
            ("kind = \"smc\"", "smc"),
            ("kind = \"smc\"\nk0 = 0.05\nk1 = 7.0\nvelocity = \"plant\"\ninverse = \"none\"\noutput_max = 10.0", "smc"),
            ("kind = \"chen-add\"", "chen-add"),
            ("kind = \"chen-add\"\neps1 = 0.001\ndiscretisation = \"zoh\"\noutput_min = -112.5\noutput_max = 112.5", "chen-add"),
        ] {
            let spec: ControllerSpec = toml::from_str(text).expect(text);
            assert_eq!(spec.build(1e-4).expect(text).name(), name);
        }
        let ControllerSpec::HInfinity(h) = toml::from_str("kind = \"h-infinity\"").unwrap() else {
            panic!()
        };
        assert_eq!(h, HInfinitySpec::default());
        assert_eq!(h.num, [2700.0, 1.62e6]);
        assert_eq!(
            h.inverse,
            InverseChoice::On(InverseSpec::Preset(HysteresisPreset::NanoOp65))
        );
        let h: ControllerSpec =
            toml::from_str("kind = \"h-infinity\"\ninverse = \"none\"").unwrap();
        let ControllerSpec::HInfinity(h) = h else {
            panic!()
        };
        assert_eq!(h.inverse, InverseChoice::Off(NoInverse::None));
    }

    #[test]
    fn linear_errors_name_the_field() {
        for (text, field) in [
            ("kind = \"linear\"\nnum = [1.0]", "controller.den"),
            ("kind = \"linear\"\nb = [1.0]\nc = [1.0]", "controller.a"),
            ("kind = \"linear\"\nnum = [1.0]\nden = [1.0, 1.0]\na = [[1.0]]", "controller.num"),
            ("kind = \"linear\"\ndomain = \"discrete\"\nnum = [1.0]\nden = [1.0, 0.5]", "controller.sample_period"),
            ("kind = \"linear\"\ndomain = \"discrete\"\nsample_period = 2e-4\nnum = [1.0]\nden = [1.0, 0.5]", "controller.sample_period"),
            ("kind = \"linear\"\ndomain = \"discrete\"\nsample_period = 1e-4\ndiscretisation = \"zoh\"\nnum = [1.0]\nden = [1.0, 0.5]", "controller.discretisation"),
            ("kind = \"linear\"\nsample_period = 1e-4\nnum = [1.0]\nden = [1.0, 0.5]", "controller.sample_period"),
            ("kind = \"linear\"\nnum = [1.0]\nden = [1.0, 0.5]\nprewarp_frequency = 6000.0", "controller.prewarp_frequency"),
            ("kind = \"linear\"\nnum = [1.0]\nden = [1.0, 0.5]\ndiscretisation = \"zoh\"\nprewarp_frequency = 60.0", "controller.prewarp_frequency"),
            ("kind = \"h-infinity\"\nden = [1.0, 2.0, 3.0, 4.0, 5.0]\nnum = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]", "controller.num"),
            ("kind = \"smc\"\nk0 = 1.5", "controller.k0"),
            ("kind = \"smc\"\nmu = 0.0", "controller.mu"),
            ("kind = \"chen-add\"\neps2 = -1.0", "controller.eps2"),
        ] {
            let spec: ControllerSpec = toml::from_str(text).expect(text);
            assert_eq!(spec.build(1e-4).err().expect(text).field, field, "{text}");
        }
        assert!(
            toml::from_str::<ControllerSpec>("kind = \"h-infinity\"\ninverse = \"off\"").is_err()
        );
        assert!(toml::from_str::<ControllerSpec>(
            "kind = \"linear\"\nnum = [1.0]\nden = [1.0, 1.0]\nki = 1.0"
        )
        .is_err());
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
