//! The controller of Edardar chapter 3 (Figs. 3.2/3.3): PI feedback plus a constant
//! feedforward gain, optionally followed by the inverse of the nominal hysteresis model:
//! `u_d = g·r + k_i·x + k_p·e`, `x' = e = r − y`, `v = Γ_m^{-1}[u_d]`.

use serde::{Deserialize, Serialize};

use crate::error::{finite, non_negative, sample_period, ParamError};
use crate::hysteresis::PiInverse;
use crate::tuning::Tunable;
use crate::{Controller, CycleInput};

/// How the integrator `x' = e` is discretised. At sample k the controller uses
/// `x_k = x_{k-1} + T (α e_{k-1} + β e_k)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Integrator {
    /// `α = 1, β = 0`: `x_k` uses errors up to `e_{k-1}` only.
    ForwardEuler,
    /// `α = 0, β = 1`: `x_k` includes `T e_k`.
    BackwardEuler,
    /// `α = β = 1/2`: the trapezoidal integral of the sampled error, the closest to the
    /// continuous-time integrator of the paper for a smooth error.
    #[default]
    Trapezoidal,
}

impl Integrator {
    fn weights(self) -> (f64, f64) {
        match self {
            Self::ForwardEuler => (1.0, 0.0),
            Self::BackwardEuler => (0.0, 1.0),
            Self::Trapezoidal => (0.5, 0.5),
        }
    }
}

/// Validated gains of [`PiFf`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PiFfParams {
    kp: f64,
    ki: f64,
    g: f64,
    integrator: Integrator,
}

impl PiFfParams {
    /// `kp, ki >= 0`, `g` finite (the paper uses `g = 1/h`, `h` the plant DC gain).
    pub fn new(kp: f64, ki: f64, g: f64, integrator: Integrator) -> Result<Self, ParamError> {
        Ok(Self {
            kp: non_negative("kp", kp)?,
            ki: non_negative("ki", ki)?,
            g: finite("g", g)?,
            integrator,
        })
    }

    /// Proportional gain.
    pub fn kp(&self) -> f64 {
        self.kp
    }
    /// Integral gain, 1/s.
    pub fn ki(&self) -> f64 {
        self.ki
    }
    /// Feedforward gain.
    pub fn g(&self) -> f64 {
        self.g
    }
    /// Integrator discretisation.
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }
}

/// What a running experiment may change: the checks of [`PiFfParams::new`].
static PI_FF_TUNABLES: [Tunable; 3] = [
    Tunable::non_negative("kp"),
    Tunable::non_negative("ki"),
    Tunable::finite("g"),
];

/// PI + feedforward + optional hysteresis inverse. Output: `v` (volts) with an inverse,
/// else `u_d`.
///
/// Anti-windup is conditional integration: if [`Controller::applied`] reports a value
/// different from the command and this sample's integrator increment pushed the command
/// further that way, the increment is undone. The inverse keeps the state it reached for
/// the commanded `u_d` (its plays resynchronise once the command is back within limits and
/// passes an extremum).
#[derive(Clone, Debug)]
pub struct PiFf {
    params: PiFfParams,
    ts: f64,
    inverse: Option<PiInverse>,
    state: State,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct State {
    /// Integral up to the last sample.
    x: f64,
    /// Error at the last sample.
    e_prev: f64,
    /// Reference at the last sample.
    r_prev: f64,
    /// The last `u_d`.
    u_d: f64,
    /// The last output.
    out: f64,
    /// The integrator increment made at the last sample, still undoable.
    increment: f64,
}

impl PiFf {
    /// A controller stepped every `ts` seconds.
    pub fn new(
        params: PiFfParams,
        ts: f64,
        inverse: Option<PiInverse>,
    ) -> Result<Self, ParamError> {
        Ok(Self {
            params,
            ts: sample_period("ts", ts)?,
            inverse,
            state: State::default(),
        })
    }

    /// The active gains.
    pub fn params(&self) -> &PiFfParams {
        &self.params
    }

    /// The integrator state `x`.
    pub fn integrator_state(&self) -> f64 {
        self.state.x
    }

    /// The last desired hysteresis output `u_d`.
    pub fn last_u_d(&self) -> f64 {
        self.state.u_d
    }

    /// Switches gains bumplessly: the integrator is rewritten so that the new gains give
    /// the same `u_d` for the last sample's `r` and `e`. If the new `ki` is 0 the integrator
    /// cannot absorb the difference and the switch bumps by the change in `g r + kp e`.
    pub fn retune(&mut self, params: PiFfParams) {
        let s = &mut self.state;
        if params.ki > 0.0 {
            let rest = params.g * s.r_prev + params.kp * s.e_prev;
            s.x = (s.u_d - rest) / params.ki;
        }
        s.increment = 0.0;
        self.params = params;
    }
}

impl Controller for PiFf {
    fn name(&self) -> &'static str {
        "pi-ff"
    }

    fn sample_period(&self) -> f64 {
        self.ts
    }

    fn step(&mut self, input: &CycleInput) -> f64 {
        let p = &self.params;
        let s = &mut self.state;
        let e = input.r - input.y;
        let (alpha, beta) = p.integrator.weights();
        s.increment = self.ts * (alpha * s.e_prev + beta * e);
        s.x += s.increment;
        s.u_d = p.g * input.r + p.ki * s.x + p.kp * e;
        s.e_prev = e;
        s.r_prev = input.r;
        s.out = match &mut self.inverse {
            Some(inv) => inv.apply(s.u_d),
            None => s.u_d,
        };
        s.out
    }

    fn tunables(&self) -> &'static [Tunable] {
        &PI_FF_TUNABLES
    }

    /// `integral`: ki·x, the integral action; `command`: g·r + ki·x + kp·e, the command
    /// before the inverse (in the plant's output units when there is one).
    fn signals(&self) -> &'static [&'static str] {
        &["integral", "command"]
    }

    fn signal(&self, index: usize) -> f64 {
        match index {
            0 => self.params.ki * self.state.x,
            1 => self.state.u_d,
            _ => f64::NAN,
        }
    }

    fn tunable_value(&self, index: usize) -> f64 {
        let p = &self.params;
        [p.kp, p.ki, p.g].get(index).copied().unwrap_or(f64::NAN)
    }

    fn retune_one(&mut self, index: usize, value: f64) {
        let mut p = self.params;
        match index {
            0 => p.kp = value,
            1 => p.ki = value,
            2 => p.g = value,
            _ => return,
        }
        self.retune(p);
    }

    fn applied(&mut self, u: f64) {
        let s = &mut self.state;
        let clipped_down = u < s.out && s.increment > 0.0;
        let clipped_up = u > s.out && s.increment < 0.0;
        if clipped_down || clipped_up {
            s.x -= s.increment;
        }
        s.increment = 0.0;
    }

    fn reset(&mut self) {
        self.state = State::default();
        if let Some(inv) = &mut self.inverse {
            inv.reset();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(r: f64, y: f64) -> CycleInput {
        CycleInput {
            r,
            y,
            ..Default::default()
        }
    }

    #[test]
    fn proportional_feedforward_and_integral_terms() {
        let p = PiFfParams::new(3.0, 50.0, 1.0, Integrator::ForwardEuler).unwrap();
        let mut c = PiFf::new(p, 1e-3, None).unwrap();
        // First sample: x = 0, u = g r + kp e.
        assert!((c.step(&input(2.0, 1.0)) - (2.0 + 3.0)).abs() < 1e-12);
        // Second: x = T e_prev.
        let u = c.step(&input(2.0, 1.0));
        assert!((u - (2.0 + 50.0 * 1e-3 + 3.0)).abs() < 1e-12);
    }

    #[test]
    fn retune_is_bumpless() {
        let p = PiFfParams::new(3.0, 50.0, 1.0, Integrator::Trapezoidal).unwrap();
        let mut c = PiFf::new(p, 1e-4, None).unwrap();
        for k in 0..500 {
            c.step(&input(1.0, 0.5 + 1e-3 * k as f64));
        }
        let before = c.last_u_d();
        c.retune(PiFfParams::new(1.0, 200.0, 0.5, Integrator::Trapezoidal).unwrap());
        let after = c.step(&input(1.0, 0.5 + 1e-3 * 500.0));
        // Only this sample's own change (e moved by 1e-3, one integrator increment).
        assert!((after - before).abs() < 5e-3, "{before} -> {after}");
    }

    #[test]
    fn each_named_gain_changes_alone_and_without_a_bump() {
        let p = PiFfParams::new(3.0, 50.0, 1.0, Integrator::Trapezoidal).unwrap();
        let mut c = PiFf::new(p, 1e-4, None).unwrap();
        let names: Vec<_> = c.tunables().iter().map(|t| t.name).collect();
        assert_eq!(names, ["kp", "ki", "g"]);
        let mut k = 0;
        let mut y = || {
            k += 1;
            0.5 + 1e-4 * k as f64
        };
        for _ in 0..200 {
            c.step(&input(1.0, y()));
        }
        for (i, value) in [(0, 0.5), (1, 120.0), (2, 0.8)] {
            let before = c.step(&input(1.0, y()));
            c.retune_one(i, value);
            assert_eq!(c.tunable_value(i), value);
            let after = c.step(&input(1.0, y()));
            let next = c.step(&input(1.0, y()));
            // The step across the change is an ordinary step of the new gains (this
            // sample's own change of e and one integrator increment), not a jump.
            let ordinary = (next - after).abs();
            assert!(
                (after - before).abs() <= 1.5 * ordinary,
                "{i}: {before} -> {after} -> {next}"
            );
        }
        assert_eq!(c.params().kp(), 0.5);
        assert_eq!(c.params().ki(), 120.0);
        assert_eq!(c.params().g(), 0.8);
        assert!(c.tunable_value(3).is_nan());
    }

    #[test]
    fn anti_windup_undoes_the_increment_once() {
        let p = PiFfParams::new(0.0, 10.0, 0.0, Integrator::BackwardEuler).unwrap();
        let mut c = PiFf::new(p, 0.1, None).unwrap();
        c.step(&input(1.0, 0.0));
        assert!((c.integrator_state() - 0.1).abs() < 1e-12);
        c.applied(0.5);
        c.applied(0.5);
        assert_eq!(c.integrator_state(), 0.0);
        // Not clipped: kept.
        c.step(&input(1.0, 0.0));
        c.applied(1.0);
        assert!((c.integrator_state() - 0.1).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_gains() {
        let e = PiFfParams::new(f64::NAN, 1.0, 1.0, Integrator::default()).unwrap_err();
        assert_eq!(e.to_string(), "kp: must be finite and >= 0, got NaN");
    }
}
