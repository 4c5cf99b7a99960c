//! Pure maths for piezo-hil: hysteresis operators, linear dynamics, plant models and
//! controllers. Nothing here does I/O, so the daemon (controllers, hysteresis inverses)
//! and the plant simulator (plant models) share one implementation.
//!
//! Every controller implements [`Controller`], every plant [`Plant`]. Parameters are
//! validated once, outside the real-time path; `step` never allocates, locks or blocks.
//!
//! - [`hysteresis`]: play and Prandtl–Ishlinskii operators, analytic inverse.
//! - [`linear`]: SISO state space, exact ZOH and Tustin discretisation.
//! - [`plant`], [`pi_ff`], [`safety`]: plant models, the chapter 3 controller, limits.
//! - [`pid`]: the Åström–Wittenmark PID of Hwang et al. (52), integral action restored.
//! - [`tf_controller`]: any linear controller from a transfer function or matrices
//!   and its preset [`h_infinity`], the chapter 5 H∞ controller.
//! - [`bouc_wen`]: Chen et al.'s bimorph plant with Bouc–Wen hysteresis (SI units), and
//!   [`chen_add`], their almost-disturbance-decoupling controller (55)–(59).
//! - [`smc`]: the sliding-mode controller of Edardar chapter 4, with a velocity observer.
//! - [`reference`](mod@reference), [`sim`], [`metrics`]: trajectories, the closed loop, statistics.
//! - [`hwang`]: Hwang, Jan & Chen's P-246.70 model, forward control and IVSC.
//! - [`spec`]: serde specifications used by experiment files.
//! - [`tuning`]: the numbers a running experiment may change, with their ranges.
//!
//! The published results these reproduce live in the `hil-reproduce` crate.
#![deny(missing_docs)]

pub mod bouc_wen;
pub mod chen_add;
pub mod error;
pub mod excitation;
pub mod h_infinity;
pub mod hwang;
pub mod hysteresis;
pub mod linear;
pub mod metrics;
pub mod open_loop;
pub mod pi_ff;
pub mod pid;
pub mod plant;
pub mod reference;
pub mod rng;
pub mod safety;
pub mod sim;
pub mod smc;
pub mod spec;
pub mod tf_controller;
pub mod tuning;

pub use error::ParamError;

/// What a controller sees at one sample instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CycleInput {
    /// Time since the start of the experiment at this sample instant, s.
    pub t: f64,
    /// Reference value r(t).
    pub r: f64,
    /// Analytic first derivative of the reference, per second.
    pub r_dot: f64,
    /// Analytic second derivative of the reference, per second squared.
    pub r_ddot: f64,
    /// Measured plant output y(t).
    pub y: f64,
}

/// One discrete-time controller, stepped once per sample period.
///
/// Implementations keep validated parameters apart from state, precompute their
/// coefficients at construction, and never allocate, lock or block in [`Controller::step`].
pub trait Controller: Send {
    /// Short stable name, as used in experiment files.
    fn name(&self) -> &'static str;
    /// The sample period this controller was discretised for, s.
    fn sample_period(&self) -> f64;
    /// Computes the actuator command for this sample and advances the internal state.
    fn step(&mut self, input: &CycleInput) -> f64;
    /// Tells the controller that the actuator really received `u` instead of what
    /// [`Controller::step`] returned (saturation, rate limiting, a non-finite output), so
    /// integrators can avoid wind-up. The cycle calls it right after the `step` whose
    /// output it changed, and only then: a missed-sample fallback steps nothing and calls
    /// nothing, so the controller's state stays frozen. The default ignores it.
    fn applied(&mut self, _u: f64) {}
    /// Offers this cycle's measured output velocity `ẏ` (a second input channel, e.g. the
    /// simulator's true plant velocity), called before [`Controller::step`] on cycles that
    /// have one. Controllers that estimate the velocity themselves ignore it (the default).
    fn velocity(&mut self, _y_dot: f64) {}
    /// Returns to the initial state (as after construction).
    fn reset(&mut self);
    /// The numbers of this controller a running experiment may change. Default: none.
    fn tunables(&self) -> &'static [tuning::Tunable] {
        &[]
    }
    /// The value of tunable `index` (NaN for an index it does not have).
    fn tunable_value(&self, _index: usize) -> f64 {
        f64::NAN
    }
    /// Sets tunable `index` to `value`, already checked with [`tuning::Tunable::check`],
    /// between two steps. Where the controller has an integrator it is re-seeded so the
    /// command does not jump. Never allocates; an index it does not have is ignored.
    fn retune_one(&mut self, _index: usize, _value: f64) {}
    /// Names of internal signals an experiment may have recorded every cycle
    /// (`[recording] signals`), e.g. an integrator's state. Default: none.
    fn signals(&self) -> &'static [&'static str] {
        &[]
    }
    /// The value of signal `index` after the last step (NaN for an index it does not
    /// have). Never allocates.
    fn signal(&self, _index: usize) -> f64 {
        f64::NAN
    }
}

/// One plant model advanced in discrete time by exactly one sample period per step,
/// its input held constant over the period (zero-order hold).
pub trait Plant: Send {
    /// Short stable name of the model or preset.
    fn name(&self) -> &'static str;
    /// The sample period the model was discretised for, s.
    fn sample_period(&self) -> f64;
    /// The measured output at the current sample instant, with sensor noise and ADC
    /// quantisation if configured. Each call draws new noise, so call it once per sample.
    fn measure(&mut self) -> f64;
    /// The noise-free output at the current sample instant.
    fn true_output(&self) -> f64;
    /// Advances by one sample period with input `u` held constant.
    fn step(&mut self, u: f64);
    /// Returns to the initial state (as after construction), including the noise seed.
    fn reset(&mut self);
    /// The noise-free output velocity `ẏ` at the current sample instant, if the model has
    /// one (a simulator may send it as a second input channel). Default: none.
    fn true_velocity(&self) -> Option<f64> {
        None
    }
}
