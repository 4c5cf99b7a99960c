//! An in-process closed loop, in the same cycle order as the hardware loop:
//! at sample k, `t = k·T`, `y_k = plant.measure()`, `u_k = controller.step(r(t_k), y_k)`,
//! `plant.step(u_k)`. A plant's true velocity, when it has one, is offered to the
//! controller before `step` ([`Controller::velocity`]), as the simulator does over its
//! second input channel.

use crate::error::ParamError;
use crate::reference::{RefSample, Reference};
use crate::{Controller, CycleInput, Plant};

/// What happened at one sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    /// Sample index.
    pub k: usize,
    /// `k·T`, s.
    pub t: f64,
    /// Reference.
    pub r: f64,
    /// Measured output (noise and ADC included).
    pub y: f64,
    /// Noise-free output.
    pub y_true: f64,
    /// Command sent to the plant.
    pub u: f64,
}

impl Sample {
    /// Tracking error against the noise-free output, `r − y_true`.
    pub fn error(&self) -> f64 {
        self.r - self.y_true
    }
}

/// One sample of the loop: measure y, offer the plant's true velocity if it has one, step
/// the controller at `t` with reference `rs`, hold u on the plant for one period. Returns
/// `(y, u)`. Allocation-free, so tests of the real-time rules can run it.
#[inline]
pub fn loop_step<P: Plant + ?Sized, C: Controller + ?Sized>(
    plant: &mut P,
    controller: &mut C,
    rs: &RefSample,
    t: f64,
) -> (f64, f64) {
    let y = plant.measure();
    if let Some(v) = plant.true_velocity() {
        controller.velocity(v);
    }
    let u = controller.step(&CycleInput {
        t,
        r: rs.r,
        r_dot: rs.r_dot,
        r_ddot: rs.r_ddot,
        y,
    });
    plant.step(u);
    (y, u)
}

/// Runs `n_samples` cycles, calling `on_sample` after each. Fails without running if the
/// plant or controller was discretised for another period than `ts`.
pub fn run(
    plant: &mut dyn Plant,
    controller: &mut dyn Controller,
    reference: &Reference,
    ts: f64,
    n_samples: usize,
    mut on_sample: impl FnMut(&Sample),
) -> Result<(), ParamError> {
    crate::error::sample_period("ts", ts)?;
    for (name, p) in [
        ("plant", plant.sample_period()),
        ("controller", controller.sample_period()),
    ] {
        if ((p - ts) / ts).abs() > 1e-9 {
            return Err(ParamError::new(
                format!("{name}.sample_period"),
                format!("is {p}, the loop runs at {ts}"),
            ));
        }
    }
    for k in 0..n_samples {
        let t = k as f64 * ts;
        let rs = reference.eval(t);
        let y_true = plant.true_output();
        let (y, u) = loop_step(plant, controller, &rs, t);
        on_sample(&Sample {
            k,
            t,
            r: rs.r,
            y,
            y_true,
            u,
        });
    }
    Ok(())
}

/// Runs and records every sample.
pub fn run_trace(
    plant: &mut dyn Plant,
    controller: &mut dyn Controller,
    reference: &Reference,
    ts: f64,
    n_samples: usize,
) -> Result<Vec<Sample>, ParamError> {
    let mut trace = Vec::with_capacity(n_samples);
    run(plant, controller, reference, ts, n_samples, |s| {
        trace.push(*s)
    })?;
    Ok(trace)
}
