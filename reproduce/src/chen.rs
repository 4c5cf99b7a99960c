//! Chen et al., section IV: the final controller at `ε1 = ε2 = 1/3000` on the nonlinear
//! Bouc–Wen bimorph, for the 30 Hz cosine and the 34 Hz sine of 1 µm. The paper claims a
//! steady-state error of about 0.8 % for the cosine, a peak `|u|` below 90 V, and settling
//! into 1 % of the amplitude within 3 ms for both.

use hil_control::bouc_wen::{Bimorph, BimorphParams};
use hil_control::chen_add::{ChenAdd, ChenAddParams, ChenDiscretisation};
use hil_control::error::ParamError;
use hil_control::metrics::{last_periods_start, MetricsAccumulator, SettlingTracker};
use hil_control::plant::Sensor;
use hil_control::reference::Reference;
use hil_control::sim::{run, Sample};

/// Reference amplitude, m.
pub const AMPLITUDE: f64 = 1e-6;
/// Run length, s (the paper's figures show 0.1 s).
pub const DURATION: f64 = 0.1;

/// What one case gives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChenResult {
    /// max |e| over the last two reference periods, % of the amplitude.
    pub steady_error_percent: f64,
    /// max |u| over the whole run, V.
    pub peak_u: f64,
    /// Time after which |e| stays within 1 % of the amplitude, s.
    pub settling_1_percent: Option<f64>,
}

/// One case: `cosine` selects `cos(2π f t)` (else `sin`), at sample rate `fs`, RK4 with
/// `substeps` per period in the plant. `on_sample` sees every sample (for plots).
pub fn chen_case(
    discretisation: ChenDiscretisation,
    fs: f64,
    frequency: f64,
    cosine: bool,
    substeps: u32,
    mut on_sample: impl FnMut(&Sample),
) -> Result<ChenResult, ParamError> {
    let ts = 1.0 / hil_control::error::positive("fs", fs)?;
    let mut plant = Bimorph::new(BimorphParams::CHEN, ts, substeps, Sensor::ideal())?;
    let mut controller = ChenAdd::new(
        ChenAddParams::new(1.0 / 3000.0, 1.0 / 3000.0, discretisation)?,
        ts,
    )?;
    let phase = if cosine {
        std::f64::consts::FRAC_PI_2
    } else {
        0.0
    };
    let reference = Reference::sine(AMPLITUDE, frequency, 0.0, phase)?;
    let n = (DURATION * fs).round() as usize;
    let start = last_periods_start(ts, n, frequency, 2.0);
    let mut acc = MetricsAccumulator::default();
    let mut settle = SettlingTracker::new(0.01 * AMPLITUDE);
    let mut peak_u: f64 = 0.0;
    run(&mut plant, &mut controller, &reference, ts, n, |s| {
        peak_u = peak_u.max(s.u.abs());
        settle.push(s.t, ts, s.error());
        if s.k >= start {
            acc.push(s.error(), s.u);
        }
        on_sample(s);
    })?;
    Ok(ChenResult {
        steady_error_percent: 100.0 * acc.finish().max_abs_error / AMPLITUDE,
        peak_u,
        settling_1_percent: settle.settling_time(),
    })
}

/// The rate the reproduction runs at: the sampled loop's peak `|u|` (at the start of the
/// cosine) converges on the continuous-time value from above — 105 V at 20 kHz, 92 V at
/// 100 kHz, 90.7 V at 200 kHz, 89.5 V at 1 MHz (Tustin) — while the error is converged
/// already at 20 kHz.
pub const FS: f64 = 1e6;

#[cfg(test)]
mod tests {
    use super::*;

    fn case(f: f64, cos: bool, substeps: u32) -> ChenResult {
        chen_case(ChenDiscretisation::Tustin, FS, f, cos, substeps, |_| {}).unwrap()
    }

    #[test]
    fn cosine_30_hz_meets_the_papers_claims() {
        let r = case(30.0, true, 4);
        println!("{r:?}");
        assert!(
            (0.75..=0.85).contains(&r.steady_error_percent),
            "{}",
            r.steady_error_percent
        );
        assert!(r.peak_u < 90.0, "{}", r.peak_u);
        assert!(r.settling_1_percent.unwrap() < 3e-3, "{r:?}");
        // The plant integration is converged: twice the RK4 steps, same answer.
        let fine = case(30.0, true, 8);
        assert!((fine.steady_error_percent / r.steady_error_percent - 1.0).abs() < 1e-4);
        assert!((fine.peak_u / r.peak_u - 1.0).abs() < 1e-6);
    }

    #[test]
    fn sine_34_hz_sits_just_above_the_1_percent_band() {
        // The paper says both cases settle into 1 % within 3 ms; its own Fig. 7 puts the
        // 1 % frequency limit of 1/ε = 3000 near 33.6 Hz, and we find 1.014 %.
        let r = case(34.0, false, 4);
        println!("{r:?}");
        assert!(
            (1.0..1.03).contains(&r.steady_error_percent),
            "{}",
            r.steady_error_percent
        );
        assert!(r.peak_u < 90.0);
    }
}
