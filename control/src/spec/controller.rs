//! Controller specifications: the `[controller]` table of an experiment file.
use serde::{Deserialize, Serialize};

use super::limits::OutputLimits;
use crate::error::ParamError;
pub use crate::hwang::spec::{HwangForwardSpec, IvscSpec, P246Spec};
use crate::hysteresis::{nano_op65 as op65, PiInverse, PiOperator, ThresholdConvention};
use crate::pi_ff::{Integrator, PiFf, PiFfParams};
use crate::pid::{Pid, PidParams};
use crate::safety::{Limits, SafetyWrapper};
use crate::tf_controller::{Discretisation, Domain, LinearController, LinearParams, LinearSystem};
use crate::Controller;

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
    /// No feedback: `u` is the reference (through an optional inverse), for driving and
    /// identifying a stage.
    OpenLoop(OpenLoopSpec),
}

/// Parameters of the `open-loop` controller: `u = r`, or `u = Γ⁻¹[r]` with `inverse`,
/// through the optional output limits.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpenLoopSpec {
    /// Hysteresis inverse applied to the reference; none: `u = r`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inverse: Option<InverseSpec>,
    /// Output limits: `output_min`, `output_max`, `slew_limit`.
    #[serde(flatten)]
    pub limits: OutputLimits,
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
    /// Output limits: `output_min`, `output_max`, `slew_limit`.
    #[serde(flatten)]
    pub limits: OutputLimits,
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
    /// Output limits: `output_min`, `output_max`, `slew_limit`.
    #[serde(flatten)]
    pub limits: OutputLimits,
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
    /// Output limits: `output_min`, `output_max`, `slew_limit`.
    #[serde(flatten)]
    pub limits: OutputLimits,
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
            limits: OutputLimits::NONE,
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
    /// Output limits: `output_min`, `output_max`, `slew_limit`.
    #[serde(flatten)]
    pub limits: OutputLimits,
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
    /// Output limits: `output_min`, `output_max`, `slew_limit`.
    #[serde(flatten)]
    pub limits: OutputLimits,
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
    /// Output limits: `output_min`, `output_max`, `slew_limit`.
    #[serde(flatten)]
    pub limits: OutputLimits,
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
        let limits = s.limits.build()?;
        Ok(limited(crate::smc::Smc::new(params, ts, inverse)?, limits))
    }
}

impl ChenAddSpec {
    fn build(&self, ts: f64) -> Result<Box<dyn Controller>, ParamError> {
        let params =
            crate::chen_add::ChenAddParams::new(self.eps1, self.eps2, self.discretisation)?;
        let limits = self.limits.build()?;
        Ok(limited(crate::chen_add::ChenAdd::new(params, ts)?, limits))
    }
}

impl ControllerSpec {
    /// Whether `r` is a position that `y` is to follow, so that `e = r − y` means
    /// something: not for an open loop without an inverse, whose reference is the drive
    /// itself (volts against a position in µm or m).
    pub fn tracks_reference(&self) -> bool {
        !matches!(self, Self::OpenLoop(OpenLoopSpec { inverse: None, .. }))
    }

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
                let limits = s.limits.build()?;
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
                let limits = s.limits.build()?;
                Ok(limited(
                    LinearController::new("linear", params, inverse),
                    limits,
                ))
            }
            Self::Pid(s) => {
                let params = PidParams::new(s.kp, s.ti, s.td, s.n, s.b)?;
                let inverse = build_inverse(s.inverse.as_ref())?;
                let limits = s.limits.build()?;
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
                let limits = s.limits.build()?;
                Ok(limited(
                    LinearController::new("h-infinity", params, inverse),
                    limits,
                ))
            }
            Self::Smc(s) => s.build(ts),
            Self::ChenAdd(s) => s.build(ts),
            Self::OpenLoop(s) => {
                let inverse = build_inverse(s.inverse.as_ref())?;
                let limits = s.limits.build()?;
                Ok(limited(
                    crate::open_loop::OpenLoop::new(ts, inverse)?,
                    limits,
                ))
            }
        }
    }
}
