//! The intelligent variable-structure control (Fig. 6): forward control plus DVSC.
//!
//! The DVSC output enters where (16) and (19) put it: the linear part sees
//! `σ − u_s − Δ(u)`, so the branch inverse is fed `σ(k) − u_s(k)` (with this sign the
//! error model (19), `A(e − e_f) = q⁻¹ B (u_s + Δ)`, holds).

use super::dvsc::{Dvsc, DvscParams, DvscStep};
use super::forward::{preview, BranchInverse, ForwardParams, LinearInverse};
use super::model::{ModelParams, TC};
use crate::error::ParamError;
use crate::{Controller, CycleInput};

/// Rejects any period but the model's `T_c`: the identified model and every
/// coefficient derived from it are discrete at 0.8 ms.
pub(crate) fn model_period(ts: f64) -> Result<f64, ParamError> {
    if ts.is_finite() && ((ts - TC) / TC).abs() <= 1e-9 {
        Ok(ts)
    } else {
        Err(ParamError::new(
            "ts",
            format!("Hwang et al.'s model is identified at T_c = {TC} s only, got {ts}"),
        ))
    }
}

/// The combined controller, name `ivsc`.
#[derive(Clone, Debug)]
pub struct Ivsc {
    model: ModelParams,
    forward: ForwardParams,
    dvsc: DvscParams,
    ts: f64,
    linear: LinearInverse,
    inverse: BranchInverse,
    vsc: Dvsc,
    last: DvscStep,
}

impl Ivsc {
    /// IVSC for `model` at `ts` (which must be `T_c`).
    pub fn new(
        model: ModelParams,
        forward: ForwardParams,
        dvsc: DvscParams,
        ts: f64,
    ) -> Result<Self, ParamError> {
        Ok(Self {
            model,
            forward,
            dvsc,
            ts: model_period(ts)?,
            linear: LinearInverse::default(),
            inverse: BranchInverse::default(),
            vsc: Dvsc::default(),
            last: DvscStep::default(),
        })
    }

    /// The forward-control parameters.
    pub fn forward_params(&self) -> &ForwardParams {
        &self.forward
    }
    /// The DVSC parameters.
    pub fn dvsc_params(&self) -> &DvscParams {
        &self.dvsc
    }
    /// What the DVSC computed at the last step.
    pub fn last_dvsc(&self) -> &DvscStep {
        &self.last
    }
    /// Samples at which `σ − u_s` was outside the active branch's range.
    pub fn clipped(&self) -> u64 {
        self.inverse.clipped()
    }

    /// Switches parameters keeping every history, so the next output continues from the
    /// present state: `β`, `k_max` and `λ` act only through `u_sw`, a new `n_ρ` only
    /// changes the rate of a blend in progress.
    pub fn retune(&mut self, forward: ForwardParams, dvsc: DvscParams) {
        self.forward = forward;
        self.dvsc = dvsc;
    }
}

impl Controller for Ivsc {
    fn name(&self) -> &'static str {
        "ivsc"
    }
    fn sample_period(&self) -> f64 {
        self.ts
    }
    fn step(&mut self, input: &CycleInput) -> f64 {
        let r_next = preview(input.r, input.r_dot, input.r_ddot, self.ts);
        let r_ahead = preview(input.r, input.r_dot, input.r_ddot, 2.0 * self.ts);
        let sigma = self.linear.step(&self.model, input.r, r_next);
        let e = input.r - input.y;
        self.last = self.vsc.step(&self.model, &self.dvsc, e, r_ahead);
        let us = self.last.u_eq + self.last.u_sw;
        self.inverse.step(&self.model, &self.forward, sigma - us)
    }
    fn applied(&mut self, u: f64) {
        self.inverse.applied(u);
    }
    fn reset(&mut self) {
        self.linear = LinearInverse::default();
        self.inverse = BranchInverse::default();
        self.vsc = Dvsc::default();
        self.last = DvscStep::default();
    }
}
