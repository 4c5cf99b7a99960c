//! The PID of Hwang, Jan & Chen eq. (52), Åström–Wittenmark's two-degree-of-freedom
//! form with set-point weight `b` and derivative filter `N`:
//!
//! `R(q) u = T(q) r − S(q) y`, `R(q) = (q − 1)(q − a_d)`,
//! `u(k) = (1 + a_d) u(k−1) − a_d u(k−2) + t0 r(k) + t1 r(k−1) + t2 r(k−2)
//!        − s0 y(k) − s1 y(k−1) − s2 y(k−2)` (52a), with (52b)–(52d):
//! `a_d = (2T_d − N T)/(2T_d + N T)`, `b_d = 2 N T_d/(2T_d + N T)`, `b_i = T/(2T_i)`,
//! `t0 = k_p (b + b_i)`, `t1 = −k_p [b (1 + a_d) − b_i (1 − a_d)]`, `t2 = k_p a_d (b − b_i)`,
//! `s1 = −k_p [1 + a_d + 2 b_d − b_i (1 − a_d)]`, `s2 = k_p (a_d + b_d − b_i a_d)`.
//!
//! **Correction.** The paper prints `s0 = k_p (a_d + b_d + b_i a_d)`, which gives
//! `S(1) = k_p (1 − a_d)(b_i − 1) ≠ T(1) = 2 k_p b_i (1 − a_d)`: a constant reference
//! then leaves a steady-state error, i.e. no integral action. We use
//! `s0 = k_p (1 + b_i + b_d)`, for which `S(1) = T(1)`.
//!
//! With `T_d = 0`, (52b) gives `a_d = −1`, a pole at `z = −1` that cancels only on
//! paper; we then use `a_d = b_d = 0` (the same transfer function, a PI).

use crate::error::{finite, non_negative, positive, sample_period, ParamError};
use crate::hysteresis::PiInverse;
use crate::{Controller, CycleInput};

/// Validated PID parameters (times in seconds).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PidParams {
    kp: f64,
    ti: f64,
    td: f64,
    n: f64,
    b: f64,
}

impl PidParams {
    /// `kp >= 0`, `ti > 0`, `td >= 0`, `n > 0`, `b` finite.
    pub fn new(kp: f64, ti: f64, td: f64, n: f64, b: f64) -> Result<Self, ParamError> {
        Ok(Self {
            kp: non_negative("kp", kp)?,
            ti: positive("ti", ti)?,
            td: non_negative("td", td)?,
            n: positive("n", n)?,
            b: finite("b", b)?,
        })
    }

    /// The values printed in (52e): `T_i = 3, T_d = 20, k_p = 0.1, N = 3, b = 15`. The
    /// paper gives no units; they are read here as seconds. The paper also notes that
    /// Åström–Wittenmark require `b <= 1` and that it chose 15 regardless.
    pub fn hwang_52e() -> Self {
        Self {
            kp: 0.1,
            ti: 3.0,
            td: 20.0,
            n: 3.0,
            b: 15.0,
        }
    }

    /// Proportional gain.
    pub fn kp(&self) -> f64 {
        self.kp
    }
    /// Integral time, s.
    pub fn ti(&self) -> f64 {
        self.ti
    }
    /// Derivative time, s.
    pub fn td(&self) -> f64 {
        self.td
    }
    /// Derivative filter: the derivative's gain is limited to `N` at high frequency.
    pub fn n(&self) -> f64 {
        self.n
    }
    /// Set-point weight of the proportional term.
    pub fn b(&self) -> f64 {
        self.b
    }
}

/// The coefficients of (52a) for one sample period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PidCoefficients {
    /// `a_d`.
    pub ad: f64,
    /// `[t0, t1, t2]`.
    pub t: [f64; 3],
    /// `[s0, s1, s2]` with the corrected `s0`.
    pub s: [f64; 3],
}

impl PidCoefficients {
    /// (52b)–(52d) at sample period `ts`, with `s0 = kp (1 + b_i + b_d)`.
    pub fn new(p: &PidParams, ts: f64) -> Result<Self, ParamError> {
        let (ad, bd, bi) = ad_bd_bi(p, sample_period("ts", ts)?);
        let (kp, b) = (p.kp, p.b);
        Ok(Self {
            ad,
            t: [
                kp * (b + bi),
                -kp * (b * (1.0 + ad) - bi * (1.0 - ad)),
                kp * ad * (b - bi),
            ],
            s: [
                kp * (1.0 + bi + bd),
                -kp * (1.0 + ad + 2.0 * bd - bi * (1.0 - ad)),
                kp * (ad + bd - bi * ad),
            ],
        })
    }

    /// `s0` as printed in Hwang et al. (52d), `kp (a_d + b_d + b_i a_d)`, for comparison
    /// only.
    pub fn printed_s0(p: &PidParams, ts: f64) -> f64 {
        let (ad, bd, bi) = ad_bd_bi(p, ts);
        p.kp * (ad + bd + bi * ad)
    }

    /// `T(1) = t0 + t1 + t2`.
    pub fn t_at_1(&self) -> f64 {
        self.t.iter().sum()
    }

    /// `S(1) = s0 + s1 + s2`.
    pub fn s_at_1(&self) -> f64 {
        self.s.iter().sum()
    }
}

/// (52b), with `a_d = b_d = 0` for `T_d = 0`.
fn ad_bd_bi(p: &PidParams, ts: f64) -> (f64, f64, f64) {
    let bi = ts / (2.0 * p.ti);
    if p.td == 0.0 {
        (0.0, 0.0, bi)
    } else {
        let den = 2.0 * p.td + p.n * ts;
        ((2.0 * p.td - p.n * ts) / den, 2.0 * p.n * p.td / den, bi)
    }
}

/// The PID of (52a), optionally followed by a hysteresis inverse; output `v` with an
/// inverse, else `u`.
///
/// Anti-windup: [`Controller::applied`] replaces `u(k)` in the recursion's history by
/// the value the actuator really received (Åström–Wittenmark's remedy for this
/// incremental form), so the integrator does not run away while the output is clipped.
/// With an inverse the history holds `u` before the inverse and is not corrected.
#[derive(Clone, Debug)]
pub struct Pid {
    params: PidParams,
    coef: PidCoefficients,
    ts: f64,
    inverse: Option<PiInverse>,
    state: State,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct State {
    /// `u(k−1), u(k−2)`.
    u: [f64; 2],
    /// `r(k−1), r(k−2)`.
    r: [f64; 2],
    /// `y(k−1), y(k−2)`.
    y: [f64; 2],
}

impl Pid {
    /// A PID stepped every `ts` seconds.
    pub fn new(params: PidParams, ts: f64, inverse: Option<PiInverse>) -> Result<Self, ParamError> {
        Ok(Self {
            params,
            coef: PidCoefficients::new(&params, ts)?,
            ts,
            inverse,
            state: State::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &PidParams {
        &self.params
    }

    /// The coefficients in use.
    pub fn coefficients(&self) -> &PidCoefficients {
        &self.coef
    }
}

impl Controller for Pid {
    fn name(&self) -> &'static str {
        "pid"
    }

    fn sample_period(&self) -> f64 {
        self.ts
    }

    fn step(&mut self, input: &CycleInput) -> f64 {
        let c = &self.coef;
        let s = &mut self.state;
        let u = (1.0 + c.ad) * s.u[0] - c.ad * s.u[1]
            + c.t[0] * input.r
            + c.t[1] * s.r[0]
            + c.t[2] * s.r[1]
            - c.s[0] * input.y
            - c.s[1] * s.y[0]
            - c.s[2] * s.y[1];
        s.u = [u, s.u[0]];
        s.r = [input.r, s.r[0]];
        s.y = [input.y, s.y[0]];
        match &mut self.inverse {
            Some(inv) => inv.apply(u),
            None => u,
        }
    }

    fn applied(&mut self, u: f64) {
        if self.inverse.is_none() && u.is_finite() {
            self.state.u[0] = u;
        }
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
    use crate::linear::ContinuousSs;

    #[test]
    fn corrected_s0_gives_integral_action_and_the_printed_one_does_not() {
        let ts = 8e-4; // the paper's T_c
        for p in [
            PidParams::hwang_52e(),
            PidParams::new(1.0, 0.01, 0.002, 10.0, 1.0).unwrap(),
            PidParams::new(2.0, 0.05, 0.0, 5.0, 0.5).unwrap(),
        ] {
            let c = PidCoefficients::new(&p, ts).unwrap();
            assert!(
                (c.s_at_1() - c.t_at_1()).abs() < 1e-12 * c.s[0].abs(),
                "{p:?}"
            );
            let printed = PidCoefficients::printed_s0(&p, ts);
            let s1_printed = printed + c.s[1] + c.s[2];
            // Off by more than T(1) itself (for (52e) the printed S(1) even has the
            // opposite sign).
            assert!((s1_printed - c.t_at_1()).abs() > c.t_at_1().abs(), "{p:?}");
        }
    }

    /// Closed loop with `G(s) = 1/(τ s + 1)`, ZOH, constant reference.
    fn settle(p: PidParams, ts: f64, samples: usize) -> f64 {
        let plant = ContinuousSs::from_tf(&[1.0], &[0.01, 1.0]).unwrap();
        let mut g = plant.zoh(ts).unwrap();
        let mut c = Pid::new(p, ts, None).unwrap();
        let r = 2.0;
        for _ in 0..samples {
            let y = g.output(0.0);
            let u = c.step(&CycleInput {
                r,
                y,
                ..Default::default()
            });
            g.advance(u);
        }
        r - g.output(0.0)
    }

    #[test]
    fn zero_steady_state_error_on_a_constant_reference() {
        let ts = 1e-4;
        let p = PidParams::new(2.0, 0.02, 0.002, 10.0, 1.0).unwrap();
        let e = settle(p, ts, 20_000);
        assert!(e.abs() < 1e-9, "{e}");
        let pi = PidParams::new(2.0, 0.02, 0.0, 10.0, 0.3).unwrap();
        let e = settle(pi, ts, 20_000);
        assert!(e.abs() < 1e-9, "{e}");
    }

    #[test]
    fn matches_the_difference_equation() {
        let ts = 8e-4;
        let p = PidParams::hwang_52e();
        let c = PidCoefficients::new(&p, ts).unwrap();
        let mut pid = Pid::new(p, ts, None).unwrap();
        let (mut u, mut r, mut y) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        for k in 0..50 {
            let rk = (k as f64 * 0.1).sin();
            let yk = 0.5 * (k as f64 * 0.07).cos();
            let want =
                (1.0 + c.ad) * u[0] - c.ad * u[1] + c.t[0] * rk + c.t[1] * r[0] + c.t[2] * r[1]
                    - c.s[0] * yk
                    - c.s[1] * y[0]
                    - c.s[2] * y[1];
            let got = pid.step(&CycleInput {
                r: rk,
                y: yk,
                ..Default::default()
            });
            assert!((got - want).abs() < 1e-12);
            (u, r, y) = ([want, u[0]], [rk, r[0]], [yk, y[0]]);
        }
    }

    #[test]
    fn applied_stops_windup() {
        let ts = 1e-3;
        let p = PidParams::new(1.0, 0.01, 0.0, 10.0, 1.0).unwrap();
        let mut c = Pid::new(p, ts, None).unwrap();
        let inp = CycleInput {
            r: 1.0,
            y: 0.0,
            ..Default::default()
        };
        for _ in 0..1000 {
            let u = c.step(&inp);
            c.applied(u.min(1.5));
        }
        // The command stays near the limit instead of integrating e = 1 for 1 s.
        assert!(c.step(&inp) < 1.7);
    }

    #[test]
    fn rejects_bad_parameters() {
        assert_eq!(
            PidParams::new(1.0, 0.0, 0.0, 1.0, 1.0).unwrap_err().field,
            "ti"
        );
        assert_eq!(
            PidParams::new(1.0, 1.0, -1.0, 1.0, 1.0).unwrap_err().field,
            "td"
        );
        assert_eq!(
            PidParams::new(1.0, 1.0, 1.0, 1.0, f64::NAN)
                .unwrap_err()
                .field,
            "b"
        );
    }
}
