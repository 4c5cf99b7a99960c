//! The P-246.70 stage as a [`Plant`]: the identified model (8)–(10) driven in parallel
//! (its own past outputs fed back, as a simulator must), with the Appendix B coefficients.

use super::model::{Branch, ModelParams, ADC_BITS, ADC_LSB, TC};
use crate::error::{finite, ParamError};
use crate::plant::{Adc, Sensor};
use crate::Plant;

/// Options of the [`p246`] plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct P246Options {
    /// Scales `B(q⁻¹)` (1 = as identified): a softer or stiffer stage than the model the
    /// controllers invert.
    pub gain: f64,
    /// Added to the output, µm: the thermal expansion the paper names as a drawback
    /// (2 µm/K for the P-246.70).
    pub offset: f64,
    /// Sensor noise standard deviation, µm.
    pub noise_std: f64,
    /// Optional ADC; [`p246_adc`] is the paper's 14-bit, 0.007 µm card.
    pub adc: Option<Adc>,
    /// Noise seed.
    pub seed: u64,
}

impl Default for P246Options {
    fn default() -> Self {
        Self {
            gain: 1.0,
            offset: 0.0,
            noise_std: 0.0,
            adc: None,
            seed: 0,
        }
    }
}

/// The paper's A/D card: 14 bits of 0.007 µm centred on zero (±57.344 µm).
pub fn p246_adc() -> Adc {
    let half = ADC_LSB * f64::from(1u32 << (ADC_BITS - 1));
    Adc::new(ADC_BITS, -half, half).expect("constant range")
}

/// Hwang et al.'s identified P-246.70 model, input `u` and output `y` in µm.
///
/// At `step(u(k))`: the branch is chosen by `Δu(k−1) = u(k−1) − u(k−2)` as (5) and (10a)
/// print it, `v(k) = N̄(u(k))`, and `y(k+1) = −Σ a_i y(k+1−i) + Σ b̄_i v(k+1−i)` (8) with `d = 1`.
#[derive(Clone, Debug, PartialEq)]
pub struct P246 {
    model: ModelParams,
    offset: f64,
    ts: f64,
    sensor: Sensor,
    state: State,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct State {
    /// `y(k), y(k−1), y(k−2)` of the model (offset excluded).
    y: [f64; 3],
    /// `v(k−1), v(k−2)`.
    v: [f64; 2],
    /// `u(k−1), u(k−2)`.
    u: [f64; 2],
}

impl P246 {
    /// The plant with an explicit model; `ts` must be the model's cycle time (a
    /// discrete identified model has no other).
    pub fn new(
        model: ModelParams,
        ts: f64,
        offset: f64,
        sensor: Sensor,
    ) -> Result<Self, ParamError> {
        if ((ts - TC) / TC).abs() > 1e-9 {
            return Err(ParamError::new(
                "ts",
                format!("the identified P-246.70 model exists only at T_c = {TC} s, got {ts}"),
            ));
        }
        Ok(Self {
            model,
            offset: finite("offset", offset)?,
            ts,
            sensor,
            state: State::default(),
        })
    }

    /// The model in use.
    pub fn model(&self) -> &ModelParams {
        &self.model
    }

    /// The branch the next `step` will use.
    pub fn next_branch(&self) -> Branch {
        Branch::of(self.state.u[0] - self.state.u[1])
    }
}

/// The Appendix B model at `T_c = 0.8 ms` with `opts`.
pub fn p246(opts: &P246Options, ts: f64) -> Result<P246, ParamError> {
    let model = ModelParams::appendix_b().with_gain(opts.gain)?;
    let sensor = Sensor::new(opts.noise_std, opts.adc, opts.seed)?;
    P246::new(model, ts, opts.offset, sensor)
}

impl Plant for P246 {
    fn name(&self) -> &'static str {
        "p246"
    }
    fn sample_period(&self) -> f64 {
        self.ts
    }
    fn measure(&mut self) -> f64 {
        let y = self.true_output();
        self.sensor.measure(y)
    }
    fn true_output(&self) -> f64 {
        self.state.y[0] + self.offset
    }
    fn step(&mut self, u: f64) {
        let s = &mut self.state;
        // A non-finite command would poison the recursion for good; hold the last one.
        let u = if u.is_finite() { u } else { s.u[0] };
        let v = self.model.neuron(Branch::of(s.u[0] - s.u[1])).apply(u);
        let [a1, a2, a3] = self.model.a();
        let [b0, b1, b2] = self.model.b();
        let y = -a1 * s.y[0] - a2 * s.y[1] - a3 * s.y[2] + b0 * v + b1 * s.v[0] + b2 * s.v[1];
        s.y = [y, s.y[0], s.y[1]];
        s.v = [v, s.v[0]];
        s.u = [u, s.u[0]];
    }
    fn reset(&mut self) {
        self.state = State::default();
        self.sensor.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hwang::model::{A, B, C_N, C_P};

    fn run(p: &mut P246, u: impl Fn(usize) -> f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|k| {
                let y = p.true_output();
                p.step(u(k));
                y
            })
            .collect()
    }

    #[test]
    fn follows_the_difference_equation() {
        let mut p = p246(&P246Options::default(), TC).unwrap();
        let u = |k: usize| 20.0 * (k as f64 * 0.05).sin() + 3.0 * (k as f64 * 0.31).cos();
        let ys = run(&mut p, u, 300);
        let (np, nn) = (
            super::super::model::Neuron::new(C_P).unwrap(),
            super::super::model::Neuron::new(C_N).unwrap(),
        );
        let (mut y, mut v, mut uh) = ([0.0; 3], [0.0; 2], [0.0; 2]);
        for (k, got) in ys.iter().enumerate() {
            assert!((got - y[0]).abs() < 1e-12, "{k}");
            let uk = u(k);
            let vk = if uh[0] - uh[1] >= 0.0 {
                np.apply(uk)
            } else {
                nn.apply(uk)
            };
            let yk =
                -A[0] * y[0] - A[1] * y[1] - A[2] * y[2] + B[0] * vk + B[1] * v[0] + B[2] * v[1];
            (y, v, uh) = ([yk, y[0], y[1]], [vk, v[0]], [uk, uh[0]]);
        }
    }

    #[test]
    fn rising_constant_input_settles_to_dc_gain_times_n() {
        let mut p = p246(&P246Options::default(), TC).unwrap();
        let ys = run(&mut p, |_| 10.0, 400);
        let want = ModelParams::appendix_b().dc_gain()
            * super::super::model::Neuron::new(C_P).unwrap().apply(10.0);
        assert!((ys[399] - want).abs() < 1e-9, "{} {want}", ys[399]);
    }

    #[test]
    fn rejects_other_sample_periods_and_bad_options() {
        assert_eq!(p246(&P246Options::default(), 1e-4).unwrap_err().field, "ts");
        let bad = P246Options {
            gain: 0.0,
            ..Default::default()
        };
        assert_eq!(p246(&bad, TC).unwrap_err().field, "gain");
    }

    #[test]
    fn adc_is_the_papers_card() {
        let adc = p246_adc();
        assert_eq!(adc.bits(), 14);
        assert!((adc.lsb() - 0.007).abs() < 1e-15);
        let opts = P246Options {
            adc: Some(adc),
            noise_std: 0.01,
            seed: 3,
            offset: 2.0,
            ..Default::default()
        };
        let mut p = p246(&opts, TC).unwrap();
        let m = p.measure();
        assert!((m - 2.0).abs() < 0.1, "{m}");
        let code = (m + 57.344) / 0.007;
        assert!(
            (code - code.round()).abs() < 1e-6,
            "{m} is not on the 0.007 µm grid"
        );
    }
}
