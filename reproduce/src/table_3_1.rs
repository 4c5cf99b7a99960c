//! Edardar Table 3.1 (PI + feedforward + inverse, 25 µm sine, "Simulation" column) as a
//! function, and the sampled loop's stability boundary that limits its sample rate.

use hil_control::error::ParamError;
use hil_control::hysteresis::{nano_op65::WEIGHT_PERTURBATION, PiInverse, ThresholdConvention};
use hil_control::metrics::{last_periods_start, Metrics, MetricsAccumulator};
use hil_control::pi_ff::{Integrator, PiFf, PiFfParams};
use hil_control::plant::{nano_op65, nano_op65_hysteresis, NanoOp65Options};
use hil_control::reference::Reference;
use hil_control::sim::run;

/// Edardar Table 3.1, "Simulation" column: (reference frequency Hz, max |e| µm) for a
/// 25 µm sine, `k_i = 50`, `k_p = 3`, `g = 1`, plant weights +0.15 against the nominal inverse.
pub const TABLE_3_1: [(f64, f64); 9] = [
    (1.0, 0.177),
    (10.0, 0.375),
    (20.0, 0.38),
    (50.0, 0.39),
    (80.0, 0.41),
    (100.0, 0.42),
    (150.0, 0.475),
    (200.0, 0.53),
    (400.0, 0.82),
];

/// One Table 3.1 case at sample rate `fs` (Hz) and reference frequency `frequency` (Hz).
///
/// Runs `max(1 s, 3 periods)` to let the integrator mode (time constant
/// `(1 + k_p h)/(k_i h) = 80 ms`) die out, then evaluates over 2 further whole periods.
/// The plant and the inverse use the same threshold `convention`.
pub fn table_3_1_case(
    fs: f64,
    frequency: f64,
    convention: ThresholdConvention,
    integrator: Integrator,
) -> Result<Metrics, ParamError> {
    let ts = hil_control::error::positive("fs", fs).map(|fs| 1.0 / fs)?;
    hil_control::error::positive("frequency", frequency)?;
    let mut plant = nano_op65(
        &NanoOp65Options {
            weight_perturbation: WEIGHT_PERTURBATION,
            convention,
            ..Default::default()
        },
        ts,
    )?;
    let inverse = PiInverse::new(&nano_op65_hysteresis(convention));
    let params = PiFfParams::new(3.0, 50.0, 1.0, integrator)?;
    let mut controller = PiFf::new(params, ts, Some(inverse))?;
    let reference = Reference::sine(25.0, frequency, 0.0, 0.0)?;
    let settle = f64::max(1.0, 3.0 / frequency);
    let n = ((settle + 2.0 / frequency) * fs).round() as usize;
    let start = last_periods_start(ts, n, frequency, 2.0);
    let mut acc = MetricsAccumulator::default();
    run(&mut plant, &mut controller, &reference, ts, n, |s| {
        if s.k >= start {
            acc.push(s.error(), s.u);
        }
    })?;
    Ok(acc.finish())
}

/// Spectral radius of the sampled Nano-OP65 loop at sample rate `fs`, linearised on a
/// hysteresis segment where the plant's slope is `slope_ratio` times the inverted model's:
/// `u = ρ (k_i I + k_p (r − y))`, forward-Euler integrator. Below 1: locally stable.
pub fn linearised_spectral_radius(fs: f64, kp: f64, ki: f64, slope_ratio: f64) -> f64 {
    use nalgebra::DMatrix;
    let ts = 1.0 / fs;
    let (ad, bd, c, _) = hil_control::plant::nano_op65_dynamics()
        .zoh(ts)
        .expect("positive sample period")
        .matrices();
    let n = ad.nrows();
    let rho = slope_ratio;
    let mut a = DMatrix::zeros(n + 1, n + 1);
    a.view_mut((0, 0), (n, n))
        .copy_from(&(&ad - (&bd * &c) * (rho * kp)));
    a.view_mut((0, n), (n, 1)).copy_from(&(&bd * (rho * ki)));
    a.view_mut((n, 0), (1, n)).copy_from(&(&c * -ts));
    a[(n, n)] = 1.0;
    a.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// The lowest sample rate (Hz, to 1 Hz, searched in 1 kHz..10 MHz) at which
/// [`linearised_spectral_radius`] is below 1.
pub fn linearised_stability_boundary(kp: f64, ki: f64, slope_ratio: f64) -> f64 {
    let (mut lo, mut hi) = (1e3, 1e7);
    while hi - lo > 1.0 {
        let mid = 0.5 * (lo + hi);
        if linearised_spectral_radius(mid, kp, ki, slope_ratio) < 1.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

/// Plant-to-model slope ratios of the Nano-OP65 segments under the +0.15 perturbation,
/// `Σ_{j<=i} (w_j + 0.15) / Σ_{j<=i} w_j`: the loop gain on each segment is `k_p` times this.
pub fn nano_op65_slope_ratios() -> [f64; 5] {
    let w = hil_control::hysteresis::nano_op65::WEIGHTS;
    let mut out = [0.0; 5];
    let mut m = 0.0;
    for i in 0..5 {
        m += w[i];
        out[i] = (m + WEIGHT_PERTURBATION * (i + 1) as f64) / m;
    }
    out
}
