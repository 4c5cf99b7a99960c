//! Output limits for any controller: saturation and slew-rate limiting, reported back to
//! the wrapped controller through [`Controller::applied`] so it can avoid wind-up.

use crate::error::{finite, positive, ParamError};
use crate::{Controller, CycleInput};

/// Validated limits of a [`SafetyWrapper`]. Absent limits are not applied.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    min: f64,
    max: f64,
    max_slew: f64,
}

impl Limits {
    /// `min <= max` when both are given; `max_slew` (units per second) `> 0`.
    pub fn new(
        min: Option<f64>,
        max: Option<f64>,
        max_slew: Option<f64>,
    ) -> Result<Self, ParamError> {
        let min = match min {
            Some(v) => finite("output_min", v)?,
            None => f64::NEG_INFINITY,
        };
        let max = match max {
            Some(v) => finite("output_max", v)?,
            None => f64::INFINITY,
        };
        if min > max {
            return Err(ParamError::new(
                "output_max",
                format!("must be >= output_min = {min}, got {max}"),
            ));
        }
        let max_slew = match max_slew {
            Some(v) => positive("slew_limit", v)?,
            None => f64::INFINITY,
        };
        Ok(Self { min, max, max_slew })
    }

    /// True if no limit is set.
    pub fn is_unlimited(&self) -> bool {
        self.min == f64::NEG_INFINITY && self.max == f64::INFINITY && self.max_slew == f64::INFINITY
    }
}

/// Wraps a controller (also `Box<dyn Controller>`), clipping its output to `[min, max]`
/// and its change per sample to `max_slew · T`.
///
/// The actuator is assumed to start at 0 clipped into the range, so the slew limit also
/// governs the first sample.
#[derive(Clone, Debug)]
pub struct SafetyWrapper<C> {
    inner: C,
    limits: Limits,
    max_step: f64,
    last: f64,
}

impl<C: Controller> SafetyWrapper<C> {
    /// Wraps `inner`.
    pub fn new(inner: C, limits: Limits) -> Self {
        let max_step = limits.max_slew * inner.sample_period();
        Self {
            inner,
            limits,
            max_step,
            last: Self::rest(&limits),
        }
    }

    fn rest(limits: &Limits) -> f64 {
        0.0f64.clamp(limits.min, limits.max)
    }

    /// The wrapped controller.
    pub fn inner(&self) -> &C {
        &self.inner
    }

    /// The wrapped controller, mutably (e.g. to retune it).
    pub fn inner_mut(&mut self) -> &mut C {
        &mut self.inner
    }
}

impl<C: Controller> Controller for SafetyWrapper<C> {
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    fn sample_period(&self) -> f64 {
        self.inner.sample_period()
    }

    fn step(&mut self, input: &CycleInput) -> f64 {
        let raw = self.inner.step(input);
        let lo = (self.last - self.max_step).max(self.limits.min);
        let hi = (self.last + self.max_step).min(self.limits.max);
        // A NaN command holds the last output rather than reaching the actuator.
        let out = if raw.is_nan() {
            self.last
        } else {
            raw.clamp(lo, hi)
        };
        self.inner.applied(out);
        self.last = out;
        out
    }

    fn applied(&mut self, u: f64) {
        self.last = u;
        self.inner.applied(u);
    }

    fn velocity(&mut self, y_dot: f64) {
        self.inner.velocity(y_dot);
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.last = Self::rest(&self.limits);
    }

    fn tunables(&self) -> &'static [crate::tuning::Tunable] {
        self.inner.tunables()
    }

    fn tunable_value(&self, index: usize) -> f64 {
        self.inner.tunable_value(index)
    }

    fn retune_one(&mut self, index: usize, value: f64) {
        self.inner.retune_one(index, value)
    }

    fn signals(&self) -> &'static [&'static str] {
        self.inner.signals()
    }

    fn signal(&self, index: usize) -> f64 {
        self.inner.signal(index)
    }
}

impl Controller for Box<dyn Controller> {
    fn name(&self) -> &'static str {
        (**self).name()
    }
    fn sample_period(&self) -> f64 {
        (**self).sample_period()
    }
    fn step(&mut self, input: &CycleInput) -> f64 {
        (**self).step(input)
    }
    fn applied(&mut self, u: f64) {
        (**self).applied(u)
    }
    fn velocity(&mut self, y_dot: f64) {
        (**self).velocity(y_dot)
    }
    fn reset(&mut self) {
        (**self).reset()
    }
    fn tunables(&self) -> &'static [crate::tuning::Tunable] {
        (**self).tunables()
    }
    fn tunable_value(&self, index: usize) -> f64 {
        (**self).tunable_value(index)
    }
    fn retune_one(&mut self, index: usize, value: f64) {
        (**self).retune_one(index, value)
    }
    fn signals(&self) -> &'static [&'static str] {
        (**self).signals()
    }
    fn signal(&self, index: usize) -> f64 {
        (**self).signal(index)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Echo(f64);
    impl Controller for Echo {
        fn name(&self) -> &'static str {
            "echo"
        }
        fn sample_period(&self) -> f64 {
            0.01
        }
        fn step(&mut self, input: &CycleInput) -> f64 {
            input.r
        }
        fn applied(&mut self, u: f64) {
            self.0 = u;
        }
        fn reset(&mut self) {}
    }

    fn r(r: f64) -> CycleInput {
        CycleInput {
            r,
            ..Default::default()
        }
    }

    #[test]
    fn clips_and_rate_limits_and_reports() {
        let limits = Limits::new(Some(-1.0), Some(2.0), Some(50.0)).unwrap();
        let mut c = SafetyWrapper::new(Echo(0.0), limits);
        assert_eq!(c.step(&r(10.0)), 0.5);
        assert_eq!(c.inner().0, 0.5);
        assert_eq!(c.step(&r(10.0)), 1.0);
        for _ in 0..5 {
            c.step(&r(10.0));
        }
        assert_eq!(c.step(&r(10.0)), 2.0);
        assert_eq!(c.step(&r(f64::NAN)), 2.0);
        let boxed: Box<dyn Controller> = Box::new(Echo(0.0));
        let mut c = SafetyWrapper::new(boxed, Limits::new(None, Some(1.0), None).unwrap());
        assert_eq!(c.step(&r(3.0)), 1.0);
        assert!(Limits::new(Some(1.0), Some(0.0), None).is_err());
    }
}
