//! Plant models: a Prandtl–Ishlinskii hysteresis followed by linear dynamics (the
//! Nano-OP65 preset), and a purely linear plant, both with an optional sensor model.

use crate::error::{non_negative, ParamError};
use crate::hysteresis::{nano_op65 as op65, PiOperator, ThresholdConvention};
use crate::linear::{ContinuousSs, DiscreteSs};
use crate::rng::Rng;
use crate::Plant;

/// An ideal ADC: `2^bits` codes over `[min, max]`, rounding to the nearest code and
/// clipping outside the range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Adc {
    bits: u32,
    min: f64,
    lsb: f64,
    top: f64,
}

impl Adc {
    /// `bits` in 1..=32, `min < max`, both finite.
    pub fn new(bits: u32, min: f64, max: f64) -> Result<Self, ParamError> {
        if !(1..=32).contains(&bits) {
            return Err(ParamError::new(
                "adc_bits",
                format!("must be in 1..=32, got {bits}"),
            ));
        }
        if !(min.is_finite() && max.is_finite() && min < max) {
            return Err(ParamError::new(
                "adc_range",
                format!("must be finite [min, max] with min < max, got [{min}, {max}]"),
            ));
        }
        let codes = (1u64 << bits) as f64;
        Ok(Self {
            bits,
            min,
            lsb: (max - min) / codes,
            top: codes - 1.0,
        })
    }

    /// Resolution in bits.
    pub fn bits(&self) -> u32 {
        self.bits
    }

    /// One code step, output units.
    pub fn lsb(&self) -> f64 {
        self.lsb
    }

    /// The value the ADC reports for `y`.
    #[inline]
    pub fn quantise(&self, y: f64) -> f64 {
        let code = ((y - self.min) / self.lsb).round().clamp(0.0, self.top);
        self.min + code * self.lsb
    }
}

/// Sensor model shared by the plants: additive Gaussian noise, then ADC quantisation.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensor {
    noise_std: f64,
    adc: Option<Adc>,
    seed: u64,
    rng: Rng,
}

impl Sensor {
    /// A sensor with noise standard deviation `noise_std` (output units), optional ADC,
    /// and noise seed.
    pub fn new(noise_std: f64, adc: Option<Adc>, seed: u64) -> Result<Self, ParamError> {
        non_negative("noise_std", noise_std)?;
        Ok(Self {
            noise_std,
            adc,
            seed,
            rng: Rng::new(seed),
        })
    }

    /// A noise-free, unquantised sensor.
    pub fn ideal() -> Self {
        Self {
            noise_std: 0.0,
            adc: None,
            seed: 0,
            rng: Rng::new(0),
        }
    }

    /// What the sensor reports for the true output `y`.
    #[inline]
    pub fn measure(&mut self, y: f64) -> f64 {
        let noisy = if self.noise_std > 0.0 {
            y + self.noise_std * self.rng.gaussian()
        } else {
            y
        };
        match &self.adc {
            Some(adc) => adc.quantise(noisy),
            None => noisy,
        }
    }

    /// Restarts the noise sequence from the seed.
    pub fn reset(&mut self) {
        self.rng = Rng::new(self.seed);
    }
}

/// `ẏ = C A x` when `C B = 0` (relative degree >= 2, so `ẏ` does not jump with the held
/// input); the ZOH keeps the continuous state coordinates, so the row applies to the
/// discrete state too.
fn velocity_row(sys: &ContinuousSs) -> Option<Vec<f64>> {
    let cb = (sys.c() * sys.b())[0];
    (cb == 0.0).then(|| (sys.c() * sys.a()).iter().copied().collect())
}

#[inline]
fn dot(row: &[f64], x: &[f64]) -> f64 {
    row.iter().zip(x).map(|(a, b)| a * b).sum()
}

fn strictly_proper(lin: DiscreteSs, field: &str) -> Result<DiscreteSs, ParamError> {
    // A feedthrough would make y[k] depend on u[k], which the cycle order (measure, then
    // compute, then step) cannot provide.
    if lin.is_strictly_proper() {
        Ok(lin)
    } else {
        Err(ParamError::new(
            field,
            "plant dynamics must be strictly proper (deg num < deg den)",
        ))
    }
}

/// Hysteresis `u = Γ[v]` (input v in volts, u in µm) followed by linear dynamics
/// `y = G(s) u`, discretised by exact zero-order hold.
#[derive(Clone, Debug, PartialEq)]
pub struct HysteresisPlant {
    name: &'static str,
    hysteresis: PiOperator,
    dynamics: DiscreteSs,
    velocity: Option<Vec<f64>>,
    sensor: Sensor,
}

impl HysteresisPlant {
    /// Cascades `hysteresis` and `dynamics` (ZOH-discretised at `ts`).
    pub fn new(
        name: &'static str,
        hysteresis: PiOperator,
        dynamics: &ContinuousSs,
        ts: f64,
        sensor: Sensor,
    ) -> Result<Self, ParamError> {
        let velocity = velocity_row(dynamics);
        let dynamics = strictly_proper(dynamics.zoh(ts)?, "dynamics")?;
        Ok(Self {
            name,
            hysteresis,
            dynamics,
            velocity,
            sensor,
        })
    }

    /// The plant's hysteresis operator (its current state included).
    pub fn hysteresis(&self) -> &PiOperator {
        &self.hysteresis
    }
}

impl Plant for HysteresisPlant {
    fn name(&self) -> &'static str {
        self.name
    }
    fn sample_period(&self) -> f64 {
        self.dynamics.sample_period()
    }
    fn measure(&mut self) -> f64 {
        let y = self.dynamics.output(0.0);
        self.sensor.measure(y)
    }
    fn true_output(&self) -> f64 {
        self.dynamics.output(0.0)
    }
    fn step(&mut self, u: f64) {
        let displacement = self.hysteresis.apply(u);
        self.dynamics.advance(displacement);
    }
    fn true_velocity(&self) -> Option<f64> {
        self.velocity
            .as_deref()
            .map(|row| dot(row, self.dynamics.state()))
    }
    fn reset(&mut self) {
        self.hysteresis.reset();
        self.dynamics.reset();
        self.sensor.reset();
    }
}

/// Linear dynamics only, from a transfer function, ZOH-discretised.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearPlant {
    dynamics: DiscreteSs,
    velocity: Option<Vec<f64>>,
    sensor: Sensor,
}

impl LinearPlant {
    /// `num(s)/den(s)` (descending powers), strictly proper.
    pub fn from_tf(num: &[f64], den: &[f64], ts: f64, sensor: Sensor) -> Result<Self, ParamError> {
        let sys = ContinuousSs::from_tf(num, den)?;
        Ok(Self {
            dynamics: strictly_proper(sys.zoh(ts)?, "num")?,
            velocity: velocity_row(&sys),
            sensor,
        })
    }
}

impl Plant for LinearPlant {
    fn name(&self) -> &'static str {
        "linear-tf"
    }
    fn sample_period(&self) -> f64 {
        self.dynamics.sample_period()
    }
    fn measure(&mut self) -> f64 {
        let y = self.dynamics.output(0.0);
        self.sensor.measure(y)
    }
    fn true_output(&self) -> f64 {
        self.dynamics.output(0.0)
    }
    fn step(&mut self, u: f64) {
        self.dynamics.advance(u);
    }
    fn true_velocity(&self) -> Option<f64> {
        self.velocity
            .as_deref()
            .map(|row| dot(row, self.dynamics.state()))
    }
    fn reset(&mut self) {
        self.dynamics.reset();
        self.sensor.reset();
    }
}

/// Options of the [`nano_op65`] preset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NanoOp65Options {
    /// Added to every plant weight, µm/V (the dissertation uses +0.15 against a nominal
    /// inverse).
    pub weight_perturbation: f64,
    /// How the printed thresholds are read; see [`ThresholdConvention`].
    pub convention: ThresholdConvention,
    /// Sensor noise standard deviation, µm.
    pub noise_std: f64,
    /// Optional ADC on the sensor.
    pub adc: Option<Adc>,
    /// Noise seed.
    pub seed: u64,
}

impl Default for NanoOp65Options {
    fn default() -> Self {
        Self {
            weight_perturbation: 0.0,
            convention: ThresholdConvention::default(),
            noise_std: 0.0,
            adc: None,
            seed: 0,
        }
    }
}

/// Linear dynamics of the Nano-OP65 (section 4.5): `a0 / (s² + a1 s + a0)`, unity DC gain.
pub fn nano_op65_dynamics() -> ContinuousSs {
    ContinuousSs::from_tf(&[NANO_OP65_A0], &[1.0, NANO_OP65_A1, NANO_OP65_A0])
        .expect("preset coefficients are valid")
}

/// `a1` of the Nano-OP65 dynamics, 1/s.
pub const NANO_OP65_A1: f64 = 5.743e3;
/// `a0` of the Nano-OP65 dynamics, 1/s².
pub const NANO_OP65_A0: f64 = 1.717e8;

/// The nominal Nano-OP65 hysteresis in the given convention.
pub fn nano_op65_hysteresis(convention: ThresholdConvention) -> PiOperator {
    PiOperator::new(&op65::THRESHOLDS, &op65::WEIGHTS, convention)
        .expect("preset parameters are valid")
}

/// The Nano-OP65 plant of the dissertation: identified PI hysteresis (optionally with
/// perturbed weights) followed by the identified second-order dynamics, input V, output µm.
pub fn nano_op65(opts: &NanoOp65Options, ts: f64) -> Result<HysteresisPlant, ParamError> {
    crate::error::finite("weight_perturbation", opts.weight_perturbation)?;
    let hysteresis = nano_op65_hysteresis(opts.convention)
        .perturbed(opts.weight_perturbation)
        .map_err(|e| e.within("weight_perturbation"))?;
    let sensor = Sensor::new(opts.noise_std, opts.adc, opts.seed)?;
    HysteresisPlant::new("nano-op65", hysteresis, &nano_op65_dynamics(), ts, sensor)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adc_rounds_and_clips() {
        let adc = Adc::new(4, 0.0, 16.0).unwrap();
        assert_eq!(adc.lsb(), 1.0);
        assert_eq!(adc.quantise(3.4), 3.0);
        assert_eq!(adc.quantise(3.6), 4.0);
        assert_eq!(adc.quantise(100.0), 15.0);
        assert_eq!(adc.quantise(-1.0), 0.0);
        assert!(Adc::new(0, 0.0, 1.0).is_err());
        assert!(Adc::new(8, 1.0, 1.0).is_err());
    }

    #[test]
    fn nano_op65_settles_to_the_hysteresis_output() {
        let mut p = nano_op65(&NanoOp65Options::default(), 2e-5).unwrap();
        for _ in 0..5_000 {
            p.step(2.0);
        }
        let u = p.hysteresis().output();
        assert!((p.true_output() - u).abs() < 1e-9);
        // Initial loading, full width: plays with half-width below 2 V contribute w (2 − r/2).
        let want = 5.88 * 2.0 + 1.58 * (2.0 - 0.315) + 0.47 * (2.0 - 0.635) + 0.98 * (2.0 - 1.27);
        assert!((u - want).abs() < 1e-12, "{u} vs {want}");
    }

    #[test]
    fn noise_is_seeded_and_reset_restarts_it() {
        let opts = NanoOp65Options {
            noise_std: 0.01,
            seed: 9,
            ..Default::default()
        };
        let mut p = nano_op65(&opts, 2e-5).unwrap();
        let a: Vec<f64> = (0..10).map(|_| p.measure()).collect();
        p.reset();
        let b: Vec<f64> = (0..10).map(|_| p.measure()).collect();
        assert_eq!(a, b);
        assert!(a.iter().any(|&y| y != 0.0));
    }

    #[test]
    fn linear_plant_rejects_feedthrough() {
        assert!(LinearPlant::from_tf(&[1.0, 1.0], &[1.0, 2.0], 1e-3, Sensor::ideal()).is_err());
        assert!(LinearPlant::from_tf(&[2.0], &[1.0, 2.0], 1e-3, Sensor::ideal()).is_ok());
    }
}
