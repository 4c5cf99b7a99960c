//! `hil-jitter live`: a subscriber to a running daemon's telemetry that prints, once per
//! interval, what the loop's timing looked like during it. It only reads: the daemon
//! publishes without waiting for subscribers, so a slow or stopped live view loses
//! records (counted) but never delays a cycle.

use hil_latency::LatencyHistogram;
use shm_schema::{Telemetry, TELEMETRY_SAFE};

/// Largest latency tracked per window: a cycle 1 s late is off the scale anyway.
const WINDOW_MAX_NS: u64 = 1_000_000_000;

/// What one interval of telemetry showed.
pub struct Window {
    /// Wake-up latency of the cycles seen, ns.
    pub wake: LatencyHistogram,
    /// Exchange round trip, ns.
    pub exchange: LatencyHistogram,
    /// Controller compute time, ns.
    pub compute: LatencyHistogram,
    /// Records received.
    pub records: u64,
    first: Option<Telemetry>,
    last: Option<Telemetry>,
}

impl Default for Window {
    fn default() -> Self {
        Self::new()
    }
}

impl Window {
    /// An empty window (allocates its histograms once).
    pub fn new() -> Self {
        let h = || LatencyHistogram::with_bounds(WINDOW_MAX_NS, 3).expect("valid bounds");
        Self {
            wake: h(),
            exchange: h(),
            compute: h(),
            records: 0,
            first: None,
            last: None,
        }
    }

    /// Adds one record.
    pub fn add(&mut self, t: &Telemetry) {
        if let Some(last) = &self.last {
            // A new experiment numbers its cycles from 0 again: count from there.
            if t.header.seq < last.header.seq {
                self.first = None;
            }
        }
        if self.first.is_none() {
            self.first = Some(*t);
        }
        self.last = Some(*t);
        self.records += 1;
        self.wake.record(t.wake_latency_ns);
        self.exchange.record(t.exchange_ns);
        self.compute.record(t.compute_ns);
    }

    /// Overruns and missed samples during the window (the records carry running totals).
    pub fn deltas(&self) -> (u64, u64) {
        match (&self.first, &self.last) {
            (Some(f), Some(l)) => (
                // The first record's own events happened in this window too.
                l.overruns.saturating_sub(f.overruns)
                    + u64::from(f.flags & shm_schema::TELEMETRY_OVERRUN != 0),
                l.missed_samples.saturating_sub(f.missed_samples)
                    + u64::from(f.flags & shm_schema::TELEMETRY_MISSED_SAMPLE != 0),
            ),
            _ => (0, 0),
        }
    }

    /// One status line; `lost` is the subscriber's running count of lost records. Its
    /// columns are [`Window::header`]'s, by construction: cyclictest's Act (the latest
    /// cycle), Avg and Max, with p99 beside them, in µs.
    pub fn line(&self, elapsed_s: f64, lost: u64) -> String {
        let Some(last) = &self.last else {
            return format!(
                "{elapsed_s:>7.1} no telemetry (is an experiment running on this rig?)  lost {lost}"
            );
        };
        let us = |v: f64| format!("{:>7.1}", v / 1000.0);
        let four = |h: &LatencyHistogram, act: u64| {
            let p = h.percentiles();
            format!(
                "{}{}{}{}",
                us(act as f64),
                us(p.mean),
                us(p.p99 as f64),
                us(p.max as f64)
            )
        };
        let (over, missed) = self.deltas();
        format!(
            "{elapsed_s:>7.1} {:>8} |{} |{} |{} | +{over} ({}) +{missed} ({}) {lost}{}",
            self.records,
            four(&self.wake, last.wake_latency_ns),
            four(&self.exchange, last.exchange_ns),
            four(&self.compute, last.compute_ns),
            last.overruns,
            last.missed_samples,
            if last.flags & TELEMETRY_SAFE != 0 {
                " SAFE"
            } else {
                ""
            },
        )
    }

    /// The header matching [`Window::line`], two lines.
    pub fn header() -> String {
        let group = |name: &str| format!("{name:^28}");
        let cols = format!("{:>7}{:>7}{:>7}{:>7}", "Act", "Avg", "p99", "Max");
        format!(
            "{:>7} {:>8} |{} |{} |{} | overruns (total) missed (total) lost\n{:>7} {:>8} |{cols} |{cols} |{cols} |",
            "",
            "",
            group("wake-up (µs)"),
            group("exchange (µs)"),
            group("compute (µs)"),
            "time s",
            "cycles",
        )
    }

    /// Empties the window, keeping the last record for the next window's deltas.
    pub fn reset(&mut self) {
        self.wake.reset();
        self.exchange.reset();
        self.compute.reset();
        self.records = 0;
        self.first = None;
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_schema::{Header, TELEMETRY_OVERRUN};

    fn rec(seq: u64, wake: u64, overruns: u64, missed: u64) -> Telemetry {
        let mut t = Telemetry::new(Header::new(seq, 0, 0));
        t.wake_latency_ns = wake;
        t.exchange_ns = 2 * wake;
        t.compute_ns = 1000;
        t.overruns = overruns;
        t.missed_samples = missed;
        t
    }

    #[test]
    fn the_header_s_columns_are_the_line_s() {
        let mut w = Window::new();
        w.add(&rec(10, 5_000, 3, 1));
        let line = w.line(1.0, 0);
        let header = Window::header();
        let bars = |s: &str| {
            s.chars()
                .enumerate()
                .filter(|(_, c)| *c == '|')
                .map(|(i, _)| i)
                .collect::<Vec<_>>()
        };
        for h in header.lines() {
            assert_eq!(bars(h), bars(&line), "\n{header}\n{line}");
        }
        assert!(header.contains("Act") && header.contains("Avg"));
    }

    #[test]
    fn window_summarises_and_counts_new_events() {
        let mut w = Window::new();
        w.add(&rec(10, 5_000, 3, 1));
        let mut t = rec(11, 50_000, 4, 1);
        t.flags = TELEMETRY_OVERRUN;
        w.add(&t);
        w.add(&rec(12, 6_000, 4, 3));
        assert_eq!(w.records, 3);
        assert_eq!(w.deltas(), (1, 2));
        let line = w.line(1.0, 7);
        assert!(line.ends_with("| +1 (4) +2 (3) 7"), "{line}");
        // Act is the latest cycle's: 6 µs wake-up, 12 µs exchange.
        assert!(
            line.contains("|    6.0") && line.contains("|   12.0"),
            "{line}"
        );
        assert!(w.wake.percentiles().max >= 49_000);
        w.reset();
        assert!(w.line(2.0, 7).contains("no telemetry"));
    }

    #[test]
    fn a_new_experiment_restarts_the_counts() {
        let mut w = Window::new();
        w.add(&rec(100, 1, 50, 50));
        w.add(&rec(0, 1, 0, 0));
        w.add(&rec(1, 1, 2, 0));
        assert_eq!(w.deltas(), (2, 0));
    }
}
