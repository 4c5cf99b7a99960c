//! The open-loop "controller": the stage is driven by the reference itself (optionally
//! through a hysteresis inverse), so an identification run sees the input it asked for.

use crate::error::{sample_period, ParamError};
use crate::hysteresis::PiInverse;
use crate::{Controller, CycleInput};

/// `u = r`, or `u = Γ⁻¹[r]` with an inverse; the measurement is ignored.
#[derive(Clone, Debug, PartialEq)]
pub struct OpenLoop {
    ts: f64,
    inverse: Option<PiInverse>,
    initial: Option<PiInverse>,
}

impl OpenLoop {
    /// An open loop at sample period `ts`.
    pub fn new(ts: f64, inverse: Option<PiInverse>) -> Result<Self, ParamError> {
        sample_period("ts", ts)?;
        Ok(Self {
            ts,
            initial: inverse.clone(),
            inverse,
        })
    }
}

impl Controller for OpenLoop {
    fn name(&self) -> &'static str {
        "open-loop"
    }
    fn sample_period(&self) -> f64 {
        self.ts
    }
    fn step(&mut self, input: &CycleInput) -> f64 {
        match &mut self.inverse {
            Some(inv) => inv.apply(input.r),
            None => input.r,
        }
    }
    fn reset(&mut self) {
        self.inverse.clone_from(&self.initial);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passes_the_reference_through() {
        let mut c = OpenLoop::new(1e-4, None).unwrap();
        let u = c.step(&CycleInput {
            r: 2.5,
            y: 100.0,
            ..Default::default()
        });
        assert_eq!(u, 2.5);
        assert!(OpenLoop::new(0.0, None).is_err());
    }
}
