//! The piezoelectric bimorph actuator of Chen et al. (after Low and Guo): second-order
//! mechanics with Bouc–Wen hysteresis, eqs. (1)–(3), SI units (input V, output m):
//!
//! `m ẍ₁ + b ẋ₁ + k x₁ = k (d u − h)` (1), `ḣ = α d u̇ − β |u̇| h − γ u̇ |h|` (2).
//!
//! The plant contract holds `u` constant over each sample period (zero-order hold), so
//! `u̇` is zero inside a period and a jump at its start. (2) is rate-independent:
//! `dh/du = α d − β sgn(u̇) h − γ |h|`, so the jump moves `h` by integrating that ODE in
//! `u` from the previous to the new input; then (1) is integrated in time over the period
//! with `u` and `h` constant. Both use classical RK4 with `substeps` steps (per jump, per
//! period). The input is clipped to `±input_limit` (112.5 V in the paper); a NaN input
//! holds the previous one.

use crate::error::{finite, positive, sample_period, ParamError};
use crate::plant::Sensor;
use crate::Plant;

/// Validated physical parameters of the bimorph.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BimorphParams {
    /// Mass, kg.
    pub m: f64,
    /// Damping, N·s/m.
    pub b: f64,
    /// Stiffness, N/m.
    pub k: f64,
    /// Piezoelectric coefficient, m/V.
    pub d: f64,
    /// Bouc–Wen α.
    pub alpha: f64,
    /// Bouc–Wen β, 1/V.
    pub beta: f64,
    /// Bouc–Wen γ, 1/V.
    pub gamma: f64,
    /// Input clipped to `±input_limit`, V.
    pub input_limit: f64,
}

impl BimorphParams {
    /// Eq. (3) of Chen et al. and the ±112.5 V input limit.
    pub const CHEN: Self = Self {
        m: 0.01595,
        b: 1.169,
        k: 4385.0,
        d: 8.209e-7,
        alpha: 0.4297,
        beta: 0.03438,
        gamma: -0.002865,
        input_limit: 112.5,
    };

    /// Checks `m, k, input_limit > 0`, `b >= 0`, all finite, and `β > 0`, `|γ| <= β`
    /// (bounded hysteresis state).
    pub fn validate(self) -> Result<Self, ParamError> {
        positive("m", self.m)?;
        positive("k", self.k)?;
        positive("input_limit", self.input_limit)?;
        crate::error::non_negative("b", self.b)?;
        finite("d", self.d)?;
        finite("alpha", self.alpha)?;
        positive("beta", self.beta)?;
        finite("gamma", self.gamma)?;
        if self.gamma.abs() > self.beta {
            return Err(ParamError::new(
                "gamma",
                format!(
                    "|gamma| must be <= beta = {}, got {}",
                    self.beta, self.gamma
                ),
            ));
        }
        Ok(self)
    }

    /// `dh/du` for a rising (`dir = 1`) or falling (`dir = −1`) input.
    #[inline]
    fn dh_du(&self, h: f64, dir: f64) -> f64 {
        self.alpha * self.d - self.beta * dir * h - self.gamma * h.abs()
    }

    /// The value `h` approaches on a long monotone sweep: `α d / (β + γ)` rising from
    /// `h >= 0`.
    pub fn h_saturation(&self) -> f64 {
        self.alpha * self.d / (self.beta + self.gamma)
    }
}

/// The bimorph plant. State `(x₁, ẋ₁, h)` and the last applied input.
#[derive(Clone, Debug, PartialEq)]
pub struct Bimorph {
    p: BimorphParams,
    ts: f64,
    substeps: u32,
    sensor: Sensor,
    x: [f64; 2],
    h: f64,
    u: f64,
}

impl Bimorph {
    /// At rest with `u = 0`, `h = 0`; `substeps >= 1` RK4 steps per jump and per period.
    pub fn new(
        params: BimorphParams,
        ts: f64,
        substeps: u32,
        sensor: Sensor,
    ) -> Result<Self, ParamError> {
        let p = params.validate()?;
        if substeps == 0 {
            return Err(ParamError::new("substeps", "must be >= 1, got 0"));
        }
        Ok(Self {
            p,
            ts: sample_period("ts", ts)?,
            substeps,
            sensor,
            x: [0.0; 2],
            h: 0.0,
            u: 0.0,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &BimorphParams {
        &self.p
    }

    /// The hysteresis state `h`, m.
    pub fn hysteresis_state(&self) -> f64 {
        self.h
    }

    /// The velocity `ẋ₁`, m/s.
    pub fn velocity(&self) -> f64 {
        self.x[1]
    }

    /// The last applied (clipped) input, V.
    pub fn applied_input(&self) -> f64 {
        self.u
    }

    /// Moves `h` along the input path from `self.u` to `u`.
    fn sweep(&mut self, u: f64) {
        let du = u - self.u;
        if du == 0.0 {
            return;
        }
        let dir = du.signum();
        let step = du / f64::from(self.substeps);
        let p = self.p;
        let mut h = self.h;
        for _ in 0..self.substeps {
            let k1 = p.dh_du(h, dir);
            let k2 = p.dh_du(h + 0.5 * step * k1, dir);
            let k3 = p.dh_du(h + 0.5 * step * k2, dir);
            let k4 = p.dh_du(h + step * k3, dir);
            h += step / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        self.h = h;
        self.u = u;
    }

    /// Integrates (1) over one period with `u`, `h` constant.
    fn mechanics(&mut self) {
        let p = self.p;
        let force = p.k * (p.d * self.u - self.h);
        let f = |x: [f64; 2]| [x[1], (force - p.b * x[1] - p.k * x[0]) / p.m];
        let dt = self.ts / f64::from(self.substeps);
        let mut x = self.x;
        for _ in 0..self.substeps {
            let k1 = f(x);
            let k2 = f([x[0] + 0.5 * dt * k1[0], x[1] + 0.5 * dt * k1[1]]);
            let k3 = f([x[0] + 0.5 * dt * k2[0], x[1] + 0.5 * dt * k2[1]]);
            let k4 = f([x[0] + dt * k3[0], x[1] + dt * k3[1]]);
            for i in 0..2 {
                x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        self.x = x;
    }
}

impl Plant for Bimorph {
    fn name(&self) -> &'static str {
        "bimorph"
    }
    fn sample_period(&self) -> f64 {
        self.ts
    }
    fn measure(&mut self) -> f64 {
        self.sensor.measure(self.x[0])
    }
    fn true_output(&self) -> f64 {
        self.x[0]
    }
    fn step(&mut self, u: f64) {
        let lim = self.p.input_limit;
        let u = if u.is_nan() {
            self.u
        } else {
            u.clamp(-lim, lim)
        };
        self.sweep(u);
        self.mechanics();
    }
    fn true_velocity(&self) -> Option<f64> {
        Some(self.x[1])
    }
    fn reset(&mut self) {
        self.x = [0.0; 2];
        self.h = 0.0;
        self.u = 0.0;
        self.sensor.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linear::ContinuousSs;
    use std::f64::consts::PI;

    fn plant(ts: f64, substeps: u32) -> Bimorph {
        Bimorph::new(BimorphParams::CHEN, ts, substeps, Sensor::ideal()).unwrap()
    }

    /// Sine sweeps, a full-scale jump each way and clipping, at period `ts`.
    fn drive(p: &mut Bimorph, ts: f64) -> Vec<f64> {
        let mut out = Vec::new();
        for k in 0..4000 {
            let t = k as f64 * ts;
            let u = match k {
                0..=1999 => 100.0 * (2.0 * PI * 50.0 * t).sin() * (1.0 - (-t / 0.01).exp()),
                2000..=2499 => 112.5,
                2500..=2999 => -200.0,
                _ => 30.0 * (2.0 * PI * 20.0 * t).sin(),
            };
            p.step(u);
            out.push(p.true_output());
        }
        out
    }

    #[test]
    fn halving_the_substep_changes_the_output_by_less_than_1e_6_of_its_peak() {
        let ts = 1e-4;
        // Full-scale jumps at a coarse period are the worst case; at the default N = 16
        // the change is 1.3e-10 m against a 2.1e-4 m peak (6e-7 relative).
        for n in [4, 8, 16, 32] {
            let a = drive(&mut plant(ts, n), ts);
            let b = drive(&mut plant(ts, 2 * n), ts);
            let peak = a.iter().fold(0.0f64, |m, y| m.max(y.abs()));
            let diff = a
                .iter()
                .zip(&b)
                .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
            println!(
                "N={n} vs {}: max |Δx₁| = {diff:.3e} m, peak {peak:.3e} m",
                2 * n
            );
            if n >= 16 {
                assert!(diff < 1e-6 * peak, "N={n}: {diff} vs peak {peak}");
            }
        }
    }

    #[test]
    fn hysteresis_follows_the_closed_form_on_a_monotone_sweep() {
        // Rising from h = 0: dh/du = α d − (β + γ) h, h(u) = h_s (1 − e^{−(β+γ) u}).
        let p = BimorphParams::CHEN;
        let mut pl = plant(1e-4, 16);
        for k in 1..=100 {
            pl.step(k as f64);
        }
        let want = p.h_saturation() * (1.0 - (-(p.beta + p.gamma) * 100.0).exp());
        let got = pl.hysteresis_state();
        assert!((got / want - 1.0).abs() < 1e-9, "{got} vs {want}");
        // Rate independence: one jump to the same input gives the same h.
        let mut jump = plant(1e-4, 64);
        jump.step(100.0);
        let err = jump.hysteresis_state() / want - 1.0;
        assert!(err.abs() < 1e-6, "{err}");
    }

    #[test]
    fn mechanics_match_the_exact_zoh_of_the_linear_part() {
        // α = 0 keeps h = 0: x₁ = k d/(m s² + b s + k) u exactly, ZOH.
        let p = BimorphParams {
            alpha: 0.0,
            ..BimorphParams::CHEN
        };
        let ts = 1e-4;
        let mut pl = Bimorph::new(p, ts, 16, Sensor::ideal()).unwrap();
        let lin = ContinuousSs::from_tf(&[p.k * p.d], &[p.m, p.b, p.k]).unwrap();
        let mut z = lin.zoh(ts).unwrap();
        let mut worst: f64 = 0.0;
        for k in 0..5000 {
            let u = 80.0 * (2.0 * PI * 30.0 * k as f64 * ts).sin();
            pl.step(u);
            z.advance(u);
            worst = worst.max((pl.true_output() - z.output(0.0)).abs());
        }
        assert!(worst < 1e-12, "{worst}");
    }

    #[test]
    fn loops_are_hysteretic_and_input_is_clipped() {
        let ts = 1e-4;
        let mut pl = plant(ts, 16);
        // Slow triangle 0 → 100 → 0 V: settled outputs at 50 V differ on the two branches.
        let settle = |pl: &mut Bimorph, u: f64| {
            for _ in 0..3000 {
                pl.step(u);
            }
            pl.true_output()
        };
        let mut up = 0.0;
        for i in 0..=100 {
            let y = settle(&mut pl, i as f64);
            if i == 50 {
                up = y;
            }
        }
        let mut down = 0.0;
        for i in (0..=100).rev() {
            let y = settle(&mut pl, i as f64);
            if i == 50 {
                down = y;
            }
        }
        assert!((down - up).abs() > 1e-7, "{up} {down}");
        pl.step(500.0);
        assert_eq!(pl.applied_input(), 112.5);
        pl.step(f64::NAN);
        assert_eq!(pl.applied_input(), 112.5);
    }

    #[test]
    fn rejects_bad_parameters() {
        let bad = BimorphParams {
            gamma: 0.1,
            ..BimorphParams::CHEN
        };
        assert_eq!(bad.validate().unwrap_err().field, "gamma");
        assert!(Bimorph::new(BimorphParams::CHEN, 1e-4, 0, Sensor::ideal()).is_err());
    }
}
