//! Edardar Table 5.1: max |e| (µm) of PI (`k_i = 2500`, `k_p = 3`, `g = 1`), SMC (bound
//! `k0 = 0.05`, `k1 = 7`) and H∞ ((5.10), `K_ff = 1`) for a "50 µm" sine, plant weights
//! +0.15 against the nominal inverse (section 5.6).
//!
//! "50 µm" is the range (peak to peak), as in chapter 2's `u_d = 25(1 + sin ωt)`: above the
//! resonance the error is the reference itself, and the printed 26 µm (PI) and 47 µm (H∞)
//! at 3000 Hz match a 25 µm amplitude (ours 26.0 and 47.5), not a 50 µm one (52, 95).
//!
//! The PI column is matched within 15 % only with the thresholds read as half-widths
//! (eq. 2.14 as printed); with the full-width reading that Table 3.1 needs it is 19–33 %
//! high at 1–400 Hz. Both are reported.
//!
//! Not printed for this table, so taken from elsewhere in the dissertation: the SMC surface
//! and boundary layer of the section 4.5 sinusoid runs (`σ1 = 3e4`, `σ0 = 3e5`, `μ = 1e4`),
//! the velocity (the true plant velocity: section 5.6 is a simulation), zero offset and the
//! sample rate (the paper simulated in continuous time; 200 kHz here, as for Table 3.1).

use hil_control::error::ParamError;
use hil_control::h_infinity;
use hil_control::hysteresis::{nano_op65::WEIGHT_PERTURBATION, PiInverse, ThresholdConvention};
use hil_control::metrics::{last_periods_start, Metrics, MetricsAccumulator};
use hil_control::pi_ff::{Integrator, PiFf, PiFfParams};
use hil_control::plant::{nano_op65, nano_op65_hysteresis, NanoOp65Options};
use hil_control::reference::Reference;
use hil_control::sim::{run, Sample};
use hil_control::smc::{Smc, SmcParams, VelocitySource};
use hil_control::Controller;

/// Rows: (frequency Hz, PI, SMC, H∞ max |e| µm) as printed.
pub const TABLE_5_1: [(f64, f64, f64, f64); 10] = [
    (1.0, 0.003, 0.006, 0.006),
    (10.0, 0.03, 0.05, 0.006),
    (20.0, 0.065, 0.07, 0.006),
    (50.0, 0.15, 0.08, 0.07),
    (80.0, 0.22, 0.09, 0.17),
    (100.0, 0.265, 0.09, 0.25),
    (200.0, 0.4, 0.085, 1.1),
    (400.0, 0.7, 0.08, 2.3),
    (1000.0, 2.3, 0.072, 11.3),
    (3000.0, 26.0, 0.14, 47.0),
];

/// Reference amplitude, µm (half the printed 50 µm range).
pub const AMPLITUDE: f64 = 25.0;
/// Reference offset, µm.
pub const OFFSET: f64 = 0.0;
/// Sample rate of the reproduction, Hz.
pub const FS: f64 = 200e3;
/// Transient skipped before the evaluation window, s (the SMC's slow surface mode is
/// `−σ0/σ1 = −10 rad/s`).
pub const SETTLE: f64 = 0.6;

/// The three columns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Column {
    /// PI + feedforward + inverse.
    Pi,
    /// Sliding-mode control.
    Smc,
    /// H∞.
    HInfinity,
}

impl Column {
    /// All, in the table's order.
    pub const ALL: [Column; 3] = [Column::Pi, Column::Smc, Column::HInfinity];

    /// Short name.
    pub fn name(self) -> &'static str {
        match self {
            Column::Pi => "PI",
            Column::Smc => "SMC",
            Column::HInfinity => "H-infinity",
        }
    }

    /// The printed value at row `i` of [`TABLE_5_1`].
    pub fn printed(self, i: usize) -> f64 {
        let r = TABLE_5_1[i];
        match self {
            Column::Pi => r.1,
            Column::Smc => r.2,
            Column::HInfinity => r.3,
        }
    }

    /// The controller of this column at period `ts`, with the nominal inverse.
    pub fn controller(
        self,
        ts: f64,
        convention: ThresholdConvention,
    ) -> Result<Box<dyn Controller>, ParamError> {
        let inv = PiInverse::new(&nano_op65_hysteresis(convention));
        Ok(match self {
            Column::Pi => Box::new(PiFf::new(
                PiFfParams::new(3.0, 2500.0, 1.0, Integrator::Trapezoidal)?,
                ts,
                Some(inv),
            )?),
            Column::Smc => {
                let p = SmcParams::edardar_4_5();
                let (s0, s1, mu) = p.surface();
                let p = SmcParams::new(
                    hil_control::plant::NANO_OP65_A0,
                    hil_control::plant::NANO_OP65_A1,
                    s0,
                    s1,
                    mu,
                    0.05,
                    7.0,
                    0.0,
                    true,
                    VelocitySource::Plant,
                    5.0 * hil_control::plant::NANO_OP65_A0.sqrt(),
                )?;
                Box::new(Smc::new(p, ts, Some(inv))?)
            }
            Column::HInfinity => Box::new(h_infinity::controller(ts, Some(inv))?),
        })
    }
}

/// One cell: `column` at `frequency`, sample rate `fs`; evaluation over the last 2
/// periods after [`SETTLE`]. `on_sample` sees every sample.
pub fn case(
    column: Column,
    convention: ThresholdConvention,
    fs: f64,
    frequency: f64,
    on_sample: impl FnMut(&Sample),
) -> Result<Metrics, ParamError> {
    case_with(
        column, convention, fs, frequency, AMPLITUDE, OFFSET, on_sample,
    )
}

/// [`case`] with another reference amplitude and offset (µm).
pub fn case_with(
    column: Column,
    convention: ThresholdConvention,
    fs: f64,
    frequency: f64,
    amplitude: f64,
    offset: f64,
    mut on_sample: impl FnMut(&Sample),
) -> Result<Metrics, ParamError> {
    let ts = 1.0 / hil_control::error::positive("fs", fs)?;
    let mut plant = nano_op65(
        &NanoOp65Options {
            weight_perturbation: WEIGHT_PERTURBATION,
            convention,
            ..Default::default()
        },
        ts,
    )?;
    let mut controller = column.controller(ts, convention)?;
    let reference = Reference::sine(amplitude, frequency, offset, 0.0)?;
    let n = ((SETTLE + 2.0 / frequency) * fs).round() as usize;
    let start = last_periods_start(ts, n, frequency, 2.0);
    let mut acc = MetricsAccumulator::default();
    run(&mut plant, controller.as_mut(), &reference, ts, n, |s| {
        if s.k >= start {
            acc.push(s.error(), s.u);
        }
        on_sample(s);
    })?;
    Ok(acc.finish())
}

#[cfg(test)]
mod tests {
    use super::*;

    const LOW: [f64; 8] = [1.0, 10.0, 20.0, 50.0, 80.0, 100.0, 200.0, 400.0];

    fn ratio(column: Column, convention: ThresholdConvention, i: usize) -> f64 {
        let f = TABLE_5_1[i].0;
        let m = case(column, convention, FS, f, |_| {}).unwrap();
        let r = m.max_abs_error / column.printed(i);
        println!(
            "{f:>6} Hz {:>10} {convention:?}: {:.4} µm vs {} ({r:.2})",
            column.name(),
            m.max_abs_error,
            column.printed(i)
        );
        r
    }

    #[test]
    fn pi_column_within_15_percent_at_1_to_400_hz_with_half_width_thresholds() {
        for (i, f) in LOW.iter().enumerate() {
            let r = ratio(Column::Pi, ThresholdConvention::HalfWidth, i);
            assert!((r - 1.0).abs() < 0.15, "{f} Hz: ratio {r}");
        }
    }

    #[test]
    fn pi_column_with_full_width_thresholds_is_high_by_a_fifth_to_a_third() {
        for i in [1, 3, 6] {
            let r = ratio(Column::Pi, ThresholdConvention::FullWidth, i);
            assert!((1.15..1.40).contains(&r), "{} Hz: ratio {r}", LOW[i]);
        }
    }

    #[test]
    fn h_infinity_matches_only_above_the_band_its_dc_gain_spoils() {
        // K_fb(0) ≈ 39.5: at 10 Hz the error is >4x the printed 0.006 µm; at 1–3 kHz,
        // where the error is set by the plant and the amplitude, it matches.
        let r = ratio(Column::HInfinity, ThresholdConvention::HalfWidth, 1);
        assert!(r > 4.0, "{r}");
        for i in [8, 9] {
            let r = ratio(Column::HInfinity, ThresholdConvention::HalfWidth, i);
            assert!((r - 1.0).abs() < 0.15, "{r}");
        }
    }
}
