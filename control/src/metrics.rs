//! Tracking metrics over an evaluation window.

use crate::sim::Sample;

/// Error and effort statistics over a window of samples.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Metrics {
    /// Samples in the window.
    pub n: usize,
    /// `max |e|`.
    pub max_abs_error: f64,
    /// `mean |e|`.
    pub mean_abs_error: f64,
    /// `sqrt(mean e²)`.
    pub rms_error: f64,
    /// `max |u|`.
    pub peak_abs_u: f64,
}

/// Accumulates [`Metrics`] one sample at a time, without storing the trace.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MetricsAccumulator {
    n: usize,
    max_e: f64,
    sum_abs_e: f64,
    sum_sq_e: f64,
    max_u: f64,
}

impl MetricsAccumulator {
    /// Adds one sample's error and command.
    pub fn push(&mut self, e: f64, u: f64) {
        self.n += 1;
        self.max_e = self.max_e.max(e.abs());
        self.sum_abs_e += e.abs();
        self.sum_sq_e += e * e;
        self.max_u = self.max_u.max(u.abs());
    }

    /// The statistics so far (all zero for an empty window).
    pub fn finish(&self) -> Metrics {
        let n = self.n.max(1) as f64;
        Metrics {
            n: self.n,
            max_abs_error: self.max_e,
            mean_abs_error: self.sum_abs_e / n,
            rms_error: (self.sum_sq_e / n).sqrt(),
            peak_abs_u: self.max_u,
        }
    }
}

/// Settling into a band: the time after which `|e|` stays within `band` for the rest of
/// the run. Fed every sample from the start (not only the evaluation window).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SettlingTracker {
    band: f64,
    /// Time of the sample after the last one outside the band.
    settled_at: f64,
    last_outside: bool,
    any: bool,
}

impl SettlingTracker {
    /// Tracks settling into `|e| <= band`.
    pub fn new(band: f64) -> Self {
        Self {
            band,
            settled_at: 0.0,
            last_outside: false,
            any: false,
        }
    }

    /// Adds the error `e` of the sample at time `t`; `ts` is the sample period.
    #[inline]
    pub fn push(&mut self, t: f64, ts: f64, e: f64) {
        self.any = true;
        // NaN counts as outside: an unknown error has not settled.
        self.last_outside = e.is_nan() || e.abs() > self.band;
        if self.last_outside {
            self.settled_at = t + ts;
        }
    }

    /// The band.
    pub fn band(&self) -> f64 {
        self.band
    }

    /// The settling time, or `None` if the last sample (or no sample) was in the band.
    pub fn settling_time(&self) -> Option<f64> {
        (self.any && !self.last_outside).then_some(self.settled_at)
    }
}

/// Metrics over the samples with `k >= start`, error against the noise-free output.
pub fn evaluate(trace: &[Sample], start: usize) -> Metrics {
    let mut acc = MetricsAccumulator::default();
    for s in trace.iter().skip(start) {
        acc.push(s.error(), s.u);
    }
    acc.finish()
}

/// The first sample index of the last `periods` whole periods of `frequency` (Hz) within
/// `n_samples` samples of period `ts`; 0 if the run is shorter or `frequency` is 0.
pub fn last_periods_start(ts: f64, n_samples: usize, frequency: f64, periods: f64) -> usize {
    if frequency <= 0.0 {
        return 0;
    }
    let window = (periods / frequency / ts).round() as usize;
    n_samples.saturating_sub(window)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_of_a_known_window() {
        let mut acc = MetricsAccumulator::default();
        for (e, u) in [(1.0, 0.5), (-3.0, -2.0)] {
            acc.push(e, u);
        }
        let m = acc.finish();
        assert_eq!(m.n, 2);
        assert_eq!(m.max_abs_error, 3.0);
        assert_eq!(m.mean_abs_error, 2.0);
        assert!((m.rms_error - 5f64.sqrt()).abs() < 1e-12);
        assert_eq!(m.peak_abs_u, 2.0);
        assert_eq!(last_periods_start(1e-3, 5000, 10.0, 2.0), 4800);
    }

    #[test]
    fn settling_time_is_after_the_last_excursion() {
        let mut s = SettlingTracker::new(0.1);
        for (k, e) in [1.0, 0.5, 0.05, 0.2, 0.01, 0.0].iter().enumerate() {
            s.push(k as f64 * 1e-3, 1e-3, *e);
        }
        assert!((s.settling_time().unwrap() - 4e-3).abs() < 1e-12);
        s.push(6e-3, 1e-3, f64::NAN);
        assert_eq!(s.settling_time(), None);
        assert_eq!(SettlingTracker::new(1.0).settling_time(), None);
    }
}
