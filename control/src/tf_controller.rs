//! A generic linear controller from a user's transfer function or state-space matrices:
//! `u_d = g·r + K(e)`, `e = r − y`, optionally followed by a hysteresis inverse
//! `v = Γ_m^{-1}[u_d]` as in [`crate::pi_ff`].
//!
//! `K` is given either in continuous time, then discretised by Tustin (optionally
//! prewarped at one frequency) or by zero-order hold, or already in discrete time with
//! the sample period it was designed for, which must equal the experiment's.

use nalgebra::{DMatrix, DVector, RowDVector};
use serde::{Deserialize, Serialize};

use crate::error::{finite, positive, sample_period, ParamError};
use crate::hysteresis::PiInverse;
use crate::linear::{ContinuousSs, DiscreteSs};
use crate::tuning::Tunable;
use crate::{Controller, CycleInput};

/// How a continuous-time `K(s)` becomes a difference equation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Discretisation {
    /// Bilinear `s = (2/T)(z − 1)/(z + 1)`, or with prewarping at `ω_p`,
    /// `s = ω_p/tan(ω_p T/2) · (z − 1)/(z + 1)` (exact response at `ω_p`).
    #[default]
    Tustin,
    /// Exact discretisation for an input held constant over each period.
    Zoh,
}

/// Where the user's `K` lives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Domain {
    /// `K(s)`, to be discretised.
    Continuous {
        /// The method.
        discretisation: Discretisation,
        /// Tustin prewarping frequency, Hz; only with [`Discretisation::Tustin`].
        prewarp_hz: Option<f64>,
    },
    /// `K(z)`, already discrete, designed for this sample period (s).
    Discrete {
        /// The design sample period, s.
        sample_period: f64,
    },
}

/// A SISO linear system as the user wrote it (not yet validated).
#[derive(Clone, Debug, PartialEq)]
pub enum LinearSystem<'a> {
    /// `num/den` in descending powers of `s` (or `z`); `deg num <= deg den`, `deg den >= 1`.
    TransferFunction {
        /// Numerator.
        num: &'a [f64],
        /// Denominator.
        den: &'a [f64],
    },
    /// `x' = A x + B e` (or `x[k+1] = …`), `u = C x + D e`; `a` given row by row.
    StateSpace {
        /// Rows of `A`.
        a: &'a [Vec<f64>],
        /// `B`, one entry per state.
        b: &'a [f64],
        /// `C`, one entry per state.
        c: &'a [f64],
        /// `D`.
        d: f64,
    },
}

impl LinearSystem<'_> {
    fn realise(&self) -> Result<ContinuousSs, ParamError> {
        match self {
            Self::TransferFunction { num, den } => ContinuousSs::from_tf(num, den),
            Self::StateSpace { a, b, c, d } => {
                let n = a.len();
                if let Some(i) = a.iter().position(|row| row.len() != n) {
                    return Err(ParamError::new(
                        format!("a[{i}]"),
                        format!("must have {n} entries (A is square)"),
                    ));
                }
                let am = DMatrix::from_fn(n, n, |i, j| a[i][j]);
                ContinuousSs::new(
                    am,
                    DVector::from_column_slice(b),
                    RowDVector::from_row_slice(c),
                    *d,
                )
            }
        }
    }
}

/// Validated, discretised coefficients of a [`LinearController`] (its state is zero).
#[derive(Clone, Debug, PartialEq)]
pub struct LinearParams {
    sys: DiscreteSs,
    feedforward_gain: f64,
}

impl LinearParams {
    /// Discretises `system` from `domain` for sample period `ts`. A discrete system whose
    /// design period differs from `ts` by more than 1e-9 relative is refused.
    pub fn new(
        system: &LinearSystem<'_>,
        domain: Domain,
        feedforward_gain: f64,
        ts: f64,
    ) -> Result<Self, ParamError> {
        sample_period("ts", ts)?;
        let feedforward_gain = finite("feedforward_gain", feedforward_gain)?;
        let realised = system.realise()?;
        let sys = match domain {
            Domain::Continuous {
                discretisation: Discretisation::Zoh,
                prewarp_hz: Some(_),
            } => {
                return Err(ParamError::new(
                    "prewarp_frequency",
                    "only applies to tustin discretisation",
                ))
            }
            Domain::Continuous {
                discretisation: Discretisation::Zoh,
                prewarp_hz: None,
            } => realised.zoh(ts)?,
            Domain::Continuous {
                discretisation: Discretisation::Tustin,
                prewarp_hz: None,
            } => realised.tustin(ts)?,
            Domain::Continuous {
                discretisation: Discretisation::Tustin,
                prewarp_hz: Some(f),
            } => {
                let f = positive("prewarp_frequency", f)?;
                let nyquist = 0.5 / ts;
                if f >= nyquist {
                    return Err(ParamError::new(
                        "prewarp_frequency",
                        format!("must be below the Nyquist frequency {nyquist} Hz, got {f}"),
                    ));
                }
                let w = 2.0 * std::f64::consts::PI * f;
                // Tustin with period T' = 2 tan(ωT/2)/ω has s = (2/T')(z−1)/(z+1), the
                // prewarped map; the resulting difference equation then runs at T.
                let t_eff = 2.0 * (0.5 * w * ts).tan() / w;
                let warped = realised.tustin(t_eff)?;
                let (a, b, c, d) = warped.matrices();
                DiscreteSs::from_parts(&a, b.as_slice(), c.as_slice(), d, ts)?
            }
            Domain::Discrete { sample_period: tk } => {
                let tk = positive("sample_period", tk)?;
                if ((tk - ts) / ts).abs() > 1e-9 {
                    return Err(ParamError::new(
                        "sample_period",
                        format!("the controller was designed for {tk} s but the experiment samples every {ts} s"),
                    ));
                }
                DiscreteSs::from_parts(
                    realised.a(),
                    realised.b().as_slice(),
                    realised.c().as_slice(),
                    realised.d(),
                    ts,
                )?
            }
        };
        Ok(Self {
            sys,
            feedforward_gain,
        })
    }

    /// The discretised `K(z)` (zero state).
    pub fn discrete(&self) -> &DiscreteSs {
        &self.sys
    }

    /// The feedforward gain `g`.
    pub fn feedforward_gain(&self) -> f64 {
        self.feedforward_gain
    }

    /// The same `K` with another feedforward gain.
    pub fn with_feedforward_gain(&self, g: f64) -> Result<Self, ParamError> {
        Ok(Self {
            sys: self.sys.clone(),
            feedforward_gain: finite("feedforward_gain", g)?,
        })
    }
}

/// `u_d = g·r + K(z) e`, then the optional inverse. Output: `v` with an inverse, else `u_d`.
///
/// There is no anti-windup: a general `K` has no integrator to freeze. Put output limits
/// around it ([`crate::safety`]) and keep `K` stable if saturation is expected.
#[derive(Clone, Debug)]
pub struct LinearController {
    name: &'static str,
    params: LinearParams,
    /// `params.sys` carries the controller state.
    ts: f64,
    inverse: Option<PiInverse>,
    /// Loop gain on the feedback path, 1 unless changed while running.
    gain: f64,
    state: State,
}

/// What a running experiment may change: the loop gain `k` of `u_d = g r + k K(z) e`.
static LINEAR_TUNABLES: [Tunable; 1] = [Tunable::finite("gain")];

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct State {
    e_prev: f64,
    r_prev: f64,
    u_d: f64,
    out: f64,
}

impl LinearController {
    /// A controller named `name` (as reported by [`Controller::name`]).
    pub fn new(name: &'static str, params: LinearParams, inverse: Option<PiInverse>) -> Self {
        let ts = params.sys.sample_period();
        let mut params = params;
        params.sys.reset();
        Self {
            name,
            params,
            ts,
            inverse,
            gain: 1.0,
            state: State::default(),
        }
    }

    /// The active parameters (their `discrete()` state is the controller's state).
    pub fn params(&self) -> &LinearParams {
        &self.params
    }

    /// The last desired hysteresis output `u_d`.
    pub fn last_u_d(&self) -> f64 {
        self.state.u_d
    }

    /// Switches to new coefficients without a bump (off the real-time path: may
    /// allocate when the order changes).
    ///
    /// The state carries over when the order is unchanged (else starts at zero) and is
    /// then corrected by the minimum-norm `δ` with `C_new δ` equal to the difference the
    /// switch would make to the next output at the last sample's `e` and `r`:
    /// `C_old x + D_old e + g_old r − (C_new x + D_new e + g_new r)`. So the next output
    /// differs from what the old controller would have produced only through this sample's
    /// own change of `e` and `r` (times the change of `D` and `g`), and the correction then
    /// decays with the new controller's own dynamics. When only `g` changes, the matrices
    /// and the state stay as they are apart from `δ`. If `C_new = 0` no correction is
    /// possible and the switch bumps.
    pub fn retune(&mut self, new: LinearParams) -> Result<(), ParamError> {
        if (new.sys.sample_period() - self.ts).abs() > 1e-9 * self.ts {
            return Err(ParamError::new("ts", "retune must keep the sample period"));
        }
        let s = self.state;
        let old = &self.params;
        let k = self.gain;
        let old_next = k * old.sys.output(s.e_prev) + old.feedforward_gain * s.r_prev;
        let mut sys = new.sys.clone();
        if sys.order() == old.sys.order() {
            sys.set_state(old.sys.state());
        } else {
            sys.reset();
        }
        let gap = old_next - (k * sys.output(s.e_prev) + new.feedforward_gain * s.r_prev);
        let (_, _, c, _) = sys.matrices();
        let cc = c.norm_squared();
        if cc > 0.0 && gap != 0.0 && k != 0.0 {
            let mut x = sys.state().to_vec();
            for (xi, ci) in x.iter_mut().zip(c.iter()) {
                *xi += gap * ci / (cc * k);
            }
            sys.set_state(&x);
        }
        self.params = LinearParams {
            sys,
            feedforward_gain: new.feedforward_gain,
        };
        Ok(())
    }
}

impl Controller for LinearController {
    fn name(&self) -> &'static str {
        self.name
    }

    fn sample_period(&self) -> f64 {
        self.ts
    }

    fn step(&mut self, input: &CycleInput) -> f64 {
        let e = input.r - input.y;
        let s = &mut self.state;
        let fb = self.gain * self.params.sys.step(e);
        s.u_d = self.params.feedforward_gain * input.r + fb;
        s.e_prev = e;
        s.r_prev = input.r;
        s.out = match &mut self.inverse {
            Some(inv) => inv.apply(s.u_d),
            None => s.u_d,
        };
        s.out
    }

    fn tunables(&self) -> &'static [Tunable] {
        &LINEAR_TUNABLES
    }

    fn tunable_value(&self, index: usize) -> f64 {
        if index == 0 {
            self.gain
        } else {
            f64::NAN
        }
    }

    /// The state is scaled by `old/new`, so what it carries of past errors reaches the
    /// output as before and only new errors see the new gain; a gain of 0 keeps it.
    fn retune_one(&mut self, index: usize, value: f64) {
        if index != 0 {
            return;
        }
        if value != 0.0 {
            self.params.sys.scale_state(self.gain / value);
        }
        self.gain = value;
    }

    fn reset(&mut self) {
        self.params.sys.reset();
        self.gain = 1.0;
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

    fn continuous(d: Discretisation) -> Domain {
        Domain::Continuous {
            discretisation: d,
            prewarp_hz: None,
        }
    }

    #[test]
    fn tustin_pi_is_the_trapezoidal_difference_equation() {
        // K(s) = kp + ki/s = (kp s + ki)/s. Tustin: u_k = u_{k-1} + kp (e_k − e_{k-1})
        // + ki T/2 (e_k + e_{k-1}).
        let (kp, ki, ts) = (3.0, 50.0, 1e-3);
        let sys = LinearSystem::TransferFunction {
            num: &[kp, ki],
            den: &[1.0, 0.0],
        };
        let p = LinearParams::new(&sys, continuous(Discretisation::Tustin), 0.0, ts).unwrap();
        let mut c = LinearController::new("linear", p, None);
        let (mut u_prev, mut e_prev) = (0.0, 0.0);
        for k in 0..200 {
            let e = (0.05 * k as f64).sin() + 0.3;
            let want = u_prev + kp * (e - e_prev) + ki * ts / 2.0 * (e + e_prev);
            let got = c.step(&input(e, 0.0));
            assert!((got - want).abs() < 1e-12, "k={k}: {got} vs {want}");
            (u_prev, e_prev) = (want, e);
        }
    }

    #[test]
    fn dc_gain_is_preserved_by_both_methods() {
        let sys = LinearSystem::TransferFunction {
            num: &[2700.0, 1.62e6],
            den: &[1.0, 376.0, 4.1e4],
        };
        for d in [Discretisation::Tustin, Discretisation::Zoh] {
            let p = LinearParams::new(&sys, continuous(d), 0.0, 2e-5).unwrap();
            let dc = p.discrete().dc_gain().unwrap();
            assert!((dc - 1.62e6 / 4.1e4).abs() < 1e-9, "{d:?}: {dc}");
        }
    }

    #[test]
    fn prewarped_tustin_is_exact_at_the_prewarp_frequency() {
        let (num, den) = ([2700.0, 1.62e6], [1.0, 376.0, 4.1e4]);
        let cont = ContinuousSs::from_tf(&num, &den).unwrap();
        let sys = LinearSystem::TransferFunction {
            num: &num,
            den: &den,
        };
        let (ts, f) = (1e-3, 200.0);
        let dom = Domain::Continuous {
            discretisation: Discretisation::Tustin,
            prewarp_hz: Some(f),
        };
        let p = LinearParams::new(&sys, dom, 0.0, ts).unwrap();
        let w = 2.0 * std::f64::consts::PI * f;
        let hd = p.discrete().frequency_response(w).unwrap();
        let hc = cont.frequency_response(w).unwrap();
        assert!((hd - hc).norm() / hc.norm() < 1e-9, "{hd} vs {hc}");
        // Plain Tustin is visibly off there at this coarse period.
        let plain = LinearParams::new(&sys, continuous(Discretisation::Tustin), 0.0, ts).unwrap();
        let hp = plain.discrete().frequency_response(w).unwrap();
        assert!((hp - hc).norm() / hc.norm() > 1e-3);
        let bad = Domain::Continuous {
            discretisation: Discretisation::Zoh,
            prewarp_hz: Some(f),
        };
        assert!(LinearParams::new(&sys, bad, 0.0, ts).is_err());
    }

    #[test]
    fn discrete_input_round_trips() {
        // K(z) = (0.5 z − 0.2)/(z − 0.9): u_k = 0.9 u_{k-1} + 0.5 e_k − 0.2 e_{k-1}.
        let sys = LinearSystem::TransferFunction {
            num: &[0.5, -0.2],
            den: &[1.0, -0.9],
        };
        let ts = 1e-4;
        let dom = Domain::Discrete { sample_period: ts };
        let p = LinearParams::new(&sys, dom, 0.0, ts).unwrap();
        let mut c = LinearController::new("linear", p, None);
        let (mut u_prev, mut e_prev) = (0.0, 0.0);
        for k in 0..100 {
            let e = if k % 7 < 3 { 1.0 } else { -0.5 };
            let want = 0.9 * u_prev + 0.5 * e - 0.2 * e_prev;
            let got = c.step(&input(e, 0.0));
            assert!((got - want).abs() < 1e-12, "k={k}");
            (u_prev, e_prev) = (want, e);
        }
        // The same system as matrices gives the same output.
        let a = vec![vec![0.9]];
        let ss = LinearSystem::StateSpace {
            a: &a,
            b: &[1.0],
            c: &[0.9 * 0.5 - 0.2],
            d: 0.5,
        };
        let mut c2 = LinearController::new(
            "linear",
            LinearParams::new(&ss, dom, 0.0, ts).unwrap(),
            None,
        );
        c.reset();
        for k in 0..50 {
            let e = (k as f64 * 0.3).cos();
            assert!((c.step(&input(e, 0.0)) - c2.step(&input(e, 0.0))).abs() < 1e-12);
        }
        let other = Domain::Discrete {
            sample_period: 2e-4,
        };
        let err = LinearParams::new(&sys, other, 0.0, ts).unwrap_err();
        assert_eq!(err.field, "sample_period");
    }

    #[test]
    fn feedforward_acts_on_the_reference() {
        let sys = LinearSystem::TransferFunction {
            num: &[1.0],
            den: &[1.0, 1.0],
        };
        let p = LinearParams::new(&sys, continuous(Discretisation::Zoh), 2.0, 0.01).unwrap();
        let mut c = LinearController::new("linear", p, None);
        // Zero error: K contributes nothing; output is g r.
        assert_eq!(c.step(&input(1.5, 1.5)), 3.0);
    }

    fn driven(c: &mut LinearController, k: usize) -> f64 {
        let t = k as f64 * 1e-4;
        c.step(&input((30.0 * t).sin(), 0.2 * (30.0 * t).sin() + 0.1))
    }

    #[test]
    fn feedforward_retune_keeps_state_and_output() {
        let sys = LinearSystem::TransferFunction {
            num: &[2700.0, 1.62e6],
            den: &[1.0, 376.0, 4.1e4],
        };
        let p = LinearParams::new(&sys, continuous(Discretisation::Tustin), 1.0, 1e-4).unwrap();
        let mut c = LinearController::new("linear", p.clone(), None);
        let mut reference = LinearController::new("linear", p.clone(), None);
        for k in 0..2000 {
            driven(&mut c, k);
            driven(&mut reference, k);
        }
        c.retune(p.with_feedforward_gain(0.3).unwrap()).unwrap();
        let after = driven(&mut c, 2000);
        let want = driven(&mut reference, 2000);
        // Only this sample's change of r (≈ 30·T·cos) times Δg = 0.7.
        assert!(
            (after - want).abs() < 0.7 * 30.0 * 1e-4 * 1.01,
            "{want} -> {after}"
        );
    }

    #[test]
    fn matrix_retune_is_bumpless() {
        let sys = LinearSystem::TransferFunction {
            num: &[2700.0, 1.62e6],
            den: &[1.0, 376.0, 4.1e4],
        };
        let other = LinearSystem::TransferFunction {
            num: &[1.0, 3000.0],
            den: &[1.0, 0.0],
        };
        let dom = continuous(Discretisation::Tustin);
        let p = LinearParams::new(&sys, dom, 1.0, 1e-4).unwrap();
        let q = LinearParams::new(&other, dom, 0.5, 1e-4).unwrap();
        let d_gap = q.discrete().matrices().3 - p.discrete().matrices().3;
        let mut c = LinearController::new("linear", p.clone(), None);
        let mut reference = LinearController::new("linear", p, None);
        for k in 0..2000 {
            driven(&mut c, k);
            driven(&mut reference, k);
        }
        c.retune(q).unwrap();
        let after = driven(&mut c, 2000);
        let want = driven(&mut reference, 2000);
        // Only this sample's change: ΔD·Δe + Δg·Δr, |Δe| <= 0.8·30·T, |Δr| <= 30·T.
        let bound = d_gap.abs() * 0.8 * 30.0 * 1e-4 + 0.5 * 30.0 * 1e-4;
        assert!(
            (after - want).abs() < bound,
            "{want} -> {after} (bound {bound})"
        );
        assert_eq!(c.params().discrete().order(), 1);
    }

    #[test]
    fn a_gain_change_reaches_new_errors_only() {
        // Strictly proper K: the state alone makes the next output, so scaling it keeps
        // the output where it was and the new gain acts from the next error on.
        let sys = LinearSystem::TransferFunction {
            num: &[2700.0, 1.62e6],
            den: &[1.0, 376.0, 4.1e4],
        };
        let p = LinearParams::new(&sys, continuous(Discretisation::Zoh), 0.0, 1e-4).unwrap();
        let mut c = LinearController::new("linear", p.clone(), None);
        let mut reference = LinearController::new("linear", p, None);
        assert_eq!(c.tunables()[0].name, "gain");
        for k in 0..2000 {
            driven(&mut c, k);
            driven(&mut reference, k);
        }
        c.retune_one(0, 2.5);
        assert_eq!(c.tunable_value(0), 2.5);
        let (a, b) = (driven(&mut c, 2000), driven(&mut reference, 2000));
        assert!((a - b).abs() <= 1e-12 * b.abs(), "{b} -> {a}");
        // Then the difference grows from the new errors, 1.5 times the old gain's share.
        let (a, b) = (driven(&mut c, 2001), driven(&mut reference, 2001));
        assert!(a != b);
        c.reset();
        assert_eq!(c.tunable_value(0), 1.0);
    }

    #[test]
    fn rejects_bad_systems() {
        let a = vec![vec![1.0, 0.0]];
        let ss = LinearSystem::StateSpace {
            a: &a,
            b: &[1.0],
            c: &[1.0],
            d: 0.0,
        };
        let e = LinearParams::new(&ss, continuous(Discretisation::Tustin), 0.0, 1e-3).unwrap_err();
        assert_eq!(e.field, "a[0]");
        let tf = LinearSystem::TransferFunction {
            num: &[1.0, 0.0, 0.0],
            den: &[1.0, 1.0],
        };
        assert!(LinearParams::new(&tf, continuous(Discretisation::Tustin), 0.0, 1e-3).is_err());
        let tf = LinearSystem::TransferFunction {
            num: &[1.0],
            den: &[1.0, 1.0],
        };
        let e = LinearParams::new(&tf, continuous(Discretisation::Tustin), f64::NAN, 1e-3);
        assert_eq!(e.unwrap_err().field, "feedforward_gain");
    }
}
