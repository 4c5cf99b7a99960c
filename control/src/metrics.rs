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
}
