//! The intelligent variable-structure control (Fig. 6): forward control plus DVSC.
//!
//! The DVSC output enters where (16) and (19) put it: the linear part sees
//! `σ − u_s − Δ(u)`, so the branch inverse is fed `σ(k) − u_s(k)` (with this sign the
//! error model (19), `A(e − e_f) = q⁻¹ B (u_s + Δ)`, holds).

use super::dvsc::{Dvsc, DvscParams, DvscStep};
use super::forward::{preview, BranchInverse, ForwardParams, LinearInverse};
use super::model::{model_period, ModelParams};
use crate::error::ParamError;
use crate::{Controller, CycleInput};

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hwang::forward::HwangForward;
    use crate::hwang::model::TC;
    use crate::hwang::plant::{p246, P246Options};
    use crate::Plant;

    fn steady_error(c: &mut dyn Controller) -> f64 {
        let mut p = p246(
            &P246Options {
                offset: -0.5,
                ..Default::default()
            },
            TC,
        )
        .unwrap();
        let mut e = 0.0;
        for k in 0..3000 {
            let y = p.measure();
            let u = c.step(&CycleInput {
                t: k as f64 * TC,
                r: 2.0,
                y,
                ..Default::default()
            });
            p.step(u);
            e = 2.0 - y;
        }
        e
    }

    #[test]
    fn dvsc_does_not_remove_a_constant_offset_and_enlarges_it() {
        // Pinned behaviour: u_eq (42) rebuilds the state from measured errors, so a
        // constant e_f gives s(k+1) ≈ β s(k) + A(q⁻¹) e_f(k+1): no integral action,
        // and the error settles above the forward control's.
        let m = ModelParams::appendix_b();
        let f = ForwardParams::new(20).unwrap();
        let fwd = steady_error(&mut HwangForward::new(m, f, TC).unwrap());
        let ivsc = steady_error(&mut Ivsc::new(m, f, DvscParams::section_v(), TC).unwrap());
        assert!(fwd > 0.5 && fwd < 0.8, "{fwd}");
        assert!(ivsc > 1.5 * fwd && ivsc < 2.0, "{ivsc} vs {fwd}");
    }

    #[test]
    fn tracks_a_small_sine_on_the_nominal_model() {
        let m = ModelParams::appendix_b();
        let mut c = Ivsc::new(
            m,
            ForwardParams::new(20).unwrap(),
            DvscParams::section_v(),
            TC,
        )
        .unwrap();
        let mut p = p246(&P246Options::default(), TC).unwrap();
        let r = crate::reference::Reference::sine(4.0, 15.0, 0.0, 0.0).unwrap();
        let mut worst: f64 = 0.0;
        for k in 0..2000 {
            let rs = r.eval(k as f64 * TC);
            let (y, _) = crate::sim::loop_step(&mut p, &mut c, &rs, k as f64 * TC);
            if k > 1000 {
                worst = worst.max((rs.r - y).abs());
            }
        }
        assert!(worst < 1.0, "{worst}");
        assert_eq!(c.clipped(), 0);
    }
}
