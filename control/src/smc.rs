//! Sliding-mode control of Edardar chapter 4 for a second-order plant preceded by
//! hysteresis, `ẍ = −a1 ẋ − a0 x + a0 (u_d + d)` (4.1), `d` the inversion error:
//!
//! - error `e1 = y − y_r`, `e2 = ẏ − ẏ_r`, integral state `ė0 = e1` (4.4);
//! - integral sliding surface `s = e2 + σ1 e1 + σ0 e0` (4.5);
//! - equivalent control (4.7), `u_eq = [(a1 − σ1) e2 + (a0 − σ0) e1 + a1 ẏ_r + a0 y_r + ÿ_r] / a0`;
//! - switching control `u_s = −β sat(s/μ)` (4.18) with the self-adjusting gain of (4.17),
//!   `β = (k1 + k0 |u_eq|)/(1 − k0) + b0`, `k0`, `k1` the inversion-error bound
//!   `|d| <= k1 + k0 |u_d|` of chapter 2 (see [`crate::hysteresis::bounds`]);
//! - `u_d = u_eq + u_s`, then the nominal inverse `v = Γ_m^{-1}[u_d]`.
//!
//! Only the position is measured (section 4.6), so `ẏ` comes from a linear observer of
//! the nominal linear dynamics driven by `u_d` (the inverse makes the hysteresis output
//! ≈ `u_d`), with the remaining input disturbance as a third state: a discrete current
//! estimator, exact ZOH model, all error poles at `exp(−p T)` for the configured
//! `observer_pole` p (rad/s). With
//! [`VelocitySource::Plant`] the controller instead uses the velocity offered each cycle
//! through [`Controller::velocity`] (the simulator's true plant velocity, sent as a second
//! input channel); on a cycle without one it falls back to the observer, which always runs,
//! and counts the fallback.
//!
//! Time is discretised at the loop's sample period: `e0` by the trapezoidal rule. The
//! inner loop `ṡ = −a0 β s / μ` is fast (≈ 1.5e5 rad/s with the chapter 4 numbers), so the
//! sample period must satisfy `a0 β T / μ < 2`; run it at 200 kHz or faster.

use serde::{Deserialize, Serialize};

use crate::error::{finite, non_negative, positive, sample_period, ParamError};
use crate::hysteresis::PiInverse;
use crate::tuning::Tunable;
use crate::{Controller, CycleInput};

/// Where the controller takes `ẏ` from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VelocitySource {
    /// The built-in linear observer (the experiment of section 4.6).
    #[default]
    Observer,
    /// The velocity offered each cycle by the I/O side (simulation only), observer as
    /// fallback.
    Plant,
}

/// What a running experiment may change: the checks of [`SmcParams::new`].
static SMC_TUNABLES: [Tunable; 3] = [
    Tunable::closed("k0", 0.0, 1.0)
        .below(1.0)
        .because("eq. 4.17 divides by 1 − k0"),
    Tunable::non_negative("k1"),
    Tunable::positive("mu"),
];

/// Validated parameters of [`Smc`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SmcParams {
    a0: f64,
    a1: f64,
    sigma0: f64,
    sigma1: f64,
    mu: f64,
    k0: f64,
    k1: f64,
    b0: f64,
    equivalent_control: bool,
    velocity: VelocitySource,
    observer_pole: f64,
}

impl SmcParams {
    /// The section 4.5 sinusoid simulations on the Nano-OP65: `a1 = 5.743e3`,
    /// `a0 = 1.717e8`, `σ1 = 3e4`, `σ0 = 3e5`, `μ = 1e4`, slope–intercept bound
    /// `k0 = 0.09`, `k1 = 3.6`, `b0 = 0`, observer poles at 5 ω_n.
    pub fn edardar_4_5() -> Self {
        Self {
            a0: crate::plant::NANO_OP65_A0,
            a1: crate::plant::NANO_OP65_A1,
            sigma0: 3e5,
            sigma1: 3e4,
            mu: 1e4,
            k0: 0.09,
            k1: 3.6,
            b0: 0.0,
            equivalent_control: true,
            velocity: VelocitySource::Observer,
            observer_pole: 5.0 * crate::plant::NANO_OP65_A0.sqrt(),
        }
    }

    /// Checks `a0, σ1, σ0, μ, observer_pole > 0` (so `λ² + σ1 λ + σ0` is Hurwitz),
    /// `a1, k1, b0 >= 0`, `0 <= k0 < 1`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        a0: f64,
        a1: f64,
        sigma0: f64,
        sigma1: f64,
        mu: f64,
        k0: f64,
        k1: f64,
        b0: f64,
        equivalent_control: bool,
        velocity: VelocitySource,
        observer_pole: f64,
    ) -> Result<Self, ParamError> {
        if !(k0.is_finite() && (0.0..1.0).contains(&k0)) {
            return Err(ParamError::new(
                "k0",
                format!("must be in [0, 1) (eq. 4.17 divides by 1 − k0), got {k0}"),
            ));
        }
        Ok(Self {
            a0: positive("a0", a0)?,
            a1: non_negative("a1", a1)?,
            sigma0: positive("sigma0", sigma0)?,
            sigma1: positive("sigma1", sigma1)?,
            mu: positive("mu", mu)?,
            k0,
            k1: non_negative("k1", k1)?,
            b0: non_negative("b0", b0)?,
            equivalent_control,
            velocity,
            observer_pole: positive("observer_pole", observer_pole)?,
        })
    }

    /// `(σ0, σ1, μ)`.
    pub fn surface(&self) -> (f64, f64, f64) {
        (self.sigma0, self.sigma1, self.mu)
    }

    /// `β` of eq. (4.17) for the equivalent control `u_eq`.
    #[inline]
    fn switching_gain(&self, u_eq: f64) -> f64 {
        (self.k1 + self.k0 * u_eq.abs()) / (1.0 - self.k0) + self.b0
    }

    /// `(k0, k1)` of the inversion-error bound.
    pub fn bound(&self) -> (f64, f64) {
        (self.k0, self.k1)
    }

    /// Where `ẏ` comes from.
    pub fn velocity_source(&self) -> VelocitySource {
        self.velocity
    }
}

/// A discrete current estimator of `(x, ẋ)` for `ẍ = −a1 ẋ − a0 x + a0 (u + d)`, with
/// the input-side disturbance `d` (mostly the inversion error) estimated as a third,
/// slowly varying state (`ḋ = 0`): without it, `d` of a few µm would bias `ẋ`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VelocityObserver {
    ad: [[f64; 3]; 3],
    bd: [f64; 3],
    l: [f64; 3],
    x: [f64; 3],
}

impl VelocityObserver {
    /// Exact ZOH model at `ts`, the three estimation-error poles at `exp(−pole·ts)`.
    pub fn new(a0: f64, a1: f64, pole: f64, ts: f64) -> Result<Self, ParamError> {
        use nalgebra::{Matrix3, Matrix4, RowVector3, Vector3};
        // States (x, ẋ, d), input u.
        let mut m = Matrix4::zeros();
        m[(0, 1)] = ts;
        m[(1, 0)] = -a0 * ts;
        m[(1, 1)] = -a1 * ts;
        m[(1, 2)] = a0 * ts;
        m[(1, 3)] = a0 * ts;
        let e = m.exp();
        let ad = e.fixed_view::<3, 3>(0, 0).into_owned();
        let bd = [e[(0, 3)], e[(1, 3)], e[(2, 3)]];
        // Error dynamics (I − L C) Ad: Ackermann on the pair (Ad, C Ad).
        let c = RowVector3::new(1.0, 0.0, 0.0) * ad;
        let obs = Matrix3::from_rows(&[c, c * ad, c * ad * ad]);
        let zp = (-pole * ts).exp();
        let id = Matrix3::identity();
        let phi = (ad - id * zp) * (ad - id * zp) * (ad - id * zp);
        let l = obs
            .try_inverse()
            .map(|oi| phi * oi * Vector3::new(0.0, 0.0, 1.0))
            .ok_or_else(|| ParamError::new("observer_pole", "model is not observable"))?;
        let out = Self {
            ad: std::array::from_fn(|i| std::array::from_fn(|j| ad[(i, j)])),
            bd,
            l: [l[0], l[1], l[2]],
            x: [0.0; 3],
        };
        for v in out.ad.iter().flatten().chain(&out.bd).chain(&out.l) {
            finite("observer_pole", *v)?;
        }
        Ok(out)
    }

    /// Propagates with the input `u` applied over the last period and corrects with `y`;
    /// returns the estimate `(x, ẋ)`.
    #[inline]
    pub fn update(&mut self, u_prev: f64, y: f64) -> [f64; 2] {
        let mut p = [0.0; 3];
        for (i, pi) in p.iter_mut().enumerate() {
            let row = &self.ad[i];
            *pi =
                row[0] * self.x[0] + row[1] * self.x[1] + row[2] * self.x[2] + self.bd[i] * u_prev;
        }
        let innov = y - p[0];
        for (i, xi) in self.x.iter_mut().enumerate() {
            *xi = p[i] + self.l[i] * innov;
        }
        [self.x[0], self.x[1]]
    }

    /// Sets the `(x, ẋ)` estimate and zeroes the disturbance estimate.
    pub fn set(&mut self, x: [f64; 2]) {
        self.x = [x[0], x[1], 0.0];
    }

    /// The current `(x, ẋ)` estimate.
    pub fn estimate(&self) -> [f64; 2] {
        [self.x[0], self.x[1]]
    }

    /// The current estimate of the input disturbance `d`.
    pub fn disturbance(&self) -> f64 {
        self.x[2]
    }
}

/// The chapter 4 sliding-mode controller. Output: `v` with an inverse, else `u_d`.
#[derive(Clone, Debug)]
pub struct Smc {
    params: SmcParams,
    ts: f64,
    inverse: Option<PiInverse>,
    observer: VelocityObserver,
    initial_observer: VelocityObserver,
    state: State,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct State {
    e0: f64,
    e1_prev: f64,
    increment: f64,
    u_d: f64,
    out: f64,
    s: f64,
    beta: f64,
    u_eq: f64,
    offered: Option<f64>,
    fallbacks: u64,
    started: bool,
}

impl Smc {
    /// A controller stepped every `ts` seconds.
    pub fn new(params: SmcParams, ts: f64, inverse: Option<PiInverse>) -> Result<Self, ParamError> {
        let ts = sample_period("ts", ts)?;
        let observer = VelocityObserver::new(params.a0, params.a1, params.observer_pole, ts)?;
        Ok(Self {
            params,
            ts,
            inverse,
            observer,
            initial_observer: observer,
            state: State::default(),
        })
    }

    /// The active parameters.
    pub fn params(&self) -> &SmcParams {
        &self.params
    }

    /// The sliding variable `s` at the last sample.
    pub fn sliding_variable(&self) -> f64 {
        self.state.s
    }

    /// The switching gain `β` at the last sample.
    pub fn switching_gain(&self) -> f64 {
        self.state.beta
    }

    /// The last `u_d`.
    pub fn last_u_d(&self) -> f64 {
        self.state.u_d
    }

    /// The observer's `(y, ẏ)` estimate.
    pub fn observer_estimate(&self) -> [f64; 2] {
        self.observer.estimate()
    }

    /// Cycles in [`VelocitySource::Plant`] mode that had no velocity and used the observer.
    pub fn velocity_fallbacks(&self) -> u64 {
        self.state.fallbacks
    }

    /// Changes the surface, bound or boundary layer without a jump in `s`: the integral
    /// state is rewritten so the new surface has the old value at the last sample. The
    /// model (`a0`, `a1`) and the observer stay as they are.
    pub fn retune(&mut self, mut params: SmcParams) {
        params.a0 = self.params.a0;
        params.a1 = self.params.a1;
        params.observer_pole = self.params.observer_pole;
        let s = &mut self.state;
        if s.started {
            let e2 = s.s - self.params.sigma1 * s.e1_prev - self.params.sigma0 * s.e0;
            s.e0 = (s.s - e2 - params.sigma1 * s.e1_prev) / params.sigma0;
        }
        s.increment = 0.0;
        self.params = params;
    }
}

#[inline]
fn sat(x: f64) -> f64 {
    x.clamp(-1.0, 1.0)
}

impl Controller for Smc {
    fn name(&self) -> &'static str {
        "smc"
    }

    fn sample_period(&self) -> f64 {
        self.ts
    }

    fn velocity(&mut self, y_dot: f64) {
        if y_dot.is_finite() {
            self.state.offered = Some(y_dot);
        }
    }

    fn step(&mut self, input: &CycleInput) -> f64 {
        let p = &self.params;
        let s = &mut self.state;
        if !s.started {
            // Start the estimate at the first measurement, at rest.
            self.observer.set([input.y, 0.0]);
        }
        let est = self.observer.update(s.u_d, input.y);
        let y_dot = match (p.velocity, s.offered.take()) {
            (VelocitySource::Plant, Some(v)) => v,
            (VelocitySource::Plant, None) => {
                s.fallbacks += 1;
                est[1]
            }
            (VelocitySource::Observer, _) => est[1],
        };
        let e1 = input.y - input.r;
        let e2 = y_dot - input.r_dot;
        s.increment = if s.started {
            0.5 * self.ts * (s.e1_prev + e1)
        } else {
            0.0
        };
        s.e0 += s.increment;
        s.e1_prev = e1;
        s.started = true;
        s.s = e2 + p.sigma1 * e1 + p.sigma0 * s.e0;
        let u_eq = if p.equivalent_control {
            ((p.a1 - p.sigma1) * e2
                + (p.a0 - p.sigma0) * e1
                + p.a1 * input.r_dot
                + p.a0 * input.r
                + input.r_ddot)
                / p.a0
        } else {
            0.0
        };
        s.u_eq = u_eq;
        s.beta = p.switching_gain(u_eq);
        s.u_d = u_eq - s.beta * sat(s.s / p.mu);
        s.out = match &mut self.inverse {
            Some(inv) => inv.apply(s.u_d),
            None => s.u_d,
        };
        s.out
    }

    fn tunables(&self) -> &'static [Tunable] {
        &SMC_TUNABLES
    }

    /// `s`: the sliding variable; `u_eq`: the equivalent control; `command`: the command
    /// before the inverse.
    fn signals(&self) -> &'static [&'static str] {
        &["s", "u_eq", "command"]
    }

    fn signal(&self, index: usize) -> f64 {
        match index {
            0 => self.state.s,
            1 => self.state.u_eq,
            2 => self.state.u_d,
            _ => f64::NAN,
        }
    }

    fn tunable_value(&self, index: usize) -> f64 {
        let p = &self.params;
        [p.k0, p.k1, p.mu].get(index).copied().unwrap_or(f64::NAN)
    }

    /// Inside the boundary layer the switching term `β s/μ` is kept across the change by
    /// re-seeding the surface's integral; saturated (`|s| >= μ`) the term is `±β` and a
    /// change of `β` shows in the command at once, as it must.
    fn retune_one(&mut self, index: usize, value: f64) {
        let mut p = self.params;
        match index {
            0 => p.k0 = value,
            1 => p.k1 = value,
            2 => p.mu = value,
            _ => return,
        }
        let old = self.params;
        let s = &mut self.state;
        let x = s.s / old.mu;
        let beta = p.switching_gain(s.u_eq);
        if s.started && x.abs() < 1.0 && beta > 0.0 {
            let term = s.beta * x;
            let s_new = (term / beta).clamp(-1.0, 1.0) * p.mu;
            let e2 = s.s - old.sigma1 * s.e1_prev - old.sigma0 * s.e0;
            s.e0 = (s_new - e2 - old.sigma1 * s.e1_prev) / old.sigma0;
            s.s = s_new;
            s.increment = 0.0;
        }
        s.beta = beta;
        self.params = p;
    }

    fn applied(&mut self, u: f64) {
        let s = &mut self.state;
        if u != s.out {
            // Conditional integration: a limited command keeps the integral from growing.
            s.e0 -= s.increment;
        }
        s.increment = 0.0;
    }

    fn reset(&mut self) {
        self.state = State::default();
        self.observer = self.initial_observer;
        if let Some(inv) = &mut self.inverse {
            inv.reset();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hysteresis::PiInverse;
    use crate::plant::{nano_op65, nano_op65_hysteresis, NanoOp65Options};
    use crate::reference::Reference;
    use crate::Plant;

    #[test]
    fn observer_tracks_the_velocity_of_the_linear_model() {
        let ts = 5e-6;
        let (a0, a1) = (crate::plant::NANO_OP65_A0, crate::plant::NANO_OP65_A1);
        let mut obs = VelocityObserver::new(a0, a1, 5.0 * a0.sqrt(), ts).unwrap();
        // Truth: the same ZOH model with a constant input disturbance d = 2, started
        // elsewhere, driven by a sine.
        let mut x = [3.0, -1e4, 2.0];
        let mut worst_late: f64 = 0.0;
        let mut u_prev = 0.0;
        for k in 0..20_000 {
            let u = 20.0 * (2.0 * std::f64::consts::PI * 50.0 * k as f64 * ts).sin();
            let est = obs.update(u_prev, x[0]);
            if k > 2_000 {
                worst_late = worst_late.max((est[1] - x[1]).abs());
            }
            let (ad, bd) = (obs.ad, obs.bd);
            x = std::array::from_fn(|i| {
                ad[i][0] * x[0] + ad[i][1] * x[1] + ad[i][2] * x[2] + bd[i] * u
            });
            u_prev = u;
        }
        assert!(
            (obs.disturbance() - 2.0).abs() < 1e-6,
            "{}",
            obs.disturbance()
        );
        assert!(worst_late < 1e-6, "{worst_late}");
    }

    fn closed_loop(velocity: VelocitySource, f: f64) -> (f64, u64) {
        let ts = 5e-6;
        let mut plant = nano_op65(
            &NanoOp65Options {
                weight_perturbation: 0.15,
                ..Default::default()
            },
            ts,
        )
        .unwrap();
        let params = SmcParams {
            velocity,
            ..SmcParams::edardar_4_5()
        };
        let inv = PiInverse::new(&nano_op65_hysteresis(Default::default()));
        let mut c = Smc::new(params, ts, Some(inv)).unwrap();
        let r = Reference::sine(25.0, f, 25.0, 0.0).unwrap();
        let n = (0.1 / ts) as usize;
        let mut worst: f64 = 0.0;
        let mut k = 0;
        let mut ctrl_plant = |plant: &mut dyn Plant, c: &mut Smc| {
            let rs = r.eval(k as f64 * ts);
            let (y, _) = crate::sim::loop_step(plant, c, &rs, k as f64 * ts);
            k += 1;
            rs.r - y
        };
        for i in 0..n {
            let e = ctrl_plant(&mut plant, &mut c);
            if i > n / 2 {
                worst = worst.max(e.abs());
            }
        }
        (worst, c.velocity_fallbacks())
    }

    #[test]
    fn tracks_a_sine_within_a_fraction_of_a_micrometre_with_either_velocity() {
        let (obs, _) = closed_loop(VelocitySource::Observer, 50.0);
        let (plant, fallbacks) = closed_loop(VelocitySource::Plant, 50.0);
        println!("50 Hz, 25 µm: max |e| observer {obs:.4} µm, true velocity {plant:.4} µm");
        assert!(obs < 0.3 && plant < 0.3, "{obs} {plant}");
        assert_eq!(fallbacks, 0);
    }

    #[test]
    fn k0_k1_and_mu_change_in_a_running_loop_without_a_jump_in_u() {
        let ts = 5e-6;
        let mut plant = nano_op65(&NanoOp65Options::default(), ts).unwrap();
        let inv = PiInverse::new(&nano_op65_hysteresis(Default::default()));
        let mut c = Smc::new(SmcParams::edardar_4_5(), ts, Some(inv)).unwrap();
        let r = Reference::sine(25.0, 50.0, 25.0, 0.0).unwrap();
        let names: Vec<_> = c.tunables().iter().map(|t| t.name).collect();
        assert_eq!(names, ["k0", "k1", "mu"]);
        let changes = [(4_000, 2, 2e4), (6_000, 1, 5.0), (8_000, 0, 0.05)];
        let mut u_prev = f64::NAN;
        let mut largest: f64 = 0.0;
        for k in 0..10_000 {
            if let Some(&(_, i, v)) = changes.iter().find(|c| c.0 == k) {
                c.retune_one(i, v);
                assert_eq!(c.tunable_value(i), v);
            }
            let t = k as f64 * ts;
            let (_, u) = crate::sim::loop_step(&mut plant, &mut c, &r.eval(t), t);
            let du = (u - u_prev).abs();
            if changes.iter().any(|c| c.0 == k) {
                assert!(
                    du <= largest,
                    "cycle {k}: |Δu| {du} V, largest before {largest} V"
                );
            } else if k > 2_000 {
                largest = largest.max(du);
            }
            u_prev = u;
        }
        assert_eq!(c.params().bound(), (0.05, 5.0));
        assert_eq!(c.params().surface().2, 2e4);
    }

    #[test]
    fn rejects_bad_parameters() {
        let p = SmcParams::edardar_4_5();
        let e = SmcParams::new(
            p.a0,
            p.a1,
            p.sigma0,
            p.sigma1,
            p.mu,
            1.0,
            p.k1,
            0.0,
            true,
            VelocitySource::Observer,
            1e4,
        )
        .unwrap_err();
        assert_eq!(e.field, "k0");
        let e = SmcParams::new(
            p.a0,
            p.a1,
            p.sigma0,
            0.0,
            p.mu,
            0.1,
            p.k1,
            0.0,
            true,
            VelocitySource::Observer,
            1e4,
        )
        .unwrap_err();
        assert_eq!(e.field, "sigma1");
    }
}
