//! The decimated tracking trace of one run, kept for the plots and trace CSVs.

use hil_daemon::cycle::Observer;
use shm_schema::Telemetry;

/// Points kept per plotted trace.
const TRACE_POINTS: usize = 4000;

/// A decimated trace, preallocated so the cycle never reallocates.
pub struct Trace {
    every: u64,
    /// Time, s.
    pub t: Vec<f64>,
    /// Reference.
    pub r: Vec<f64>,
    /// Measured output.
    pub y: Vec<f64>,
    /// Error `r − y`.
    pub e: Vec<f64>,
    /// Command.
    pub u: Vec<f64>,
}

impl Trace {
    /// Room for every `cycles / TRACE_POINTS`-th record of a run of `cycles` (none for 0).
    pub fn new(cycles: u64) -> Self {
        let every = (cycles / TRACE_POINTS as u64).max(1);
        let cap = (cycles / every + 1) as usize;
        Self {
            every,
            t: Vec::with_capacity(cap),
            r: Vec::with_capacity(cap),
            y: Vec::with_capacity(cap),
            e: Vec::with_capacity(cap),
            u: Vec::with_capacity(cap),
        }
    }
}

impl Observer for Trace {
    #[inline]
    fn record(&mut self, rec: &Telemetry) {
        if rec.header.seq.is_multiple_of(self.every) && self.t.len() < self.t.capacity() {
            self.t.push(rec.t);
            self.r.push(rec.r);
            self.y.push(rec.y);
            self.e.push(rec.e);
            self.u.push(rec.u);
        }
    }
}
