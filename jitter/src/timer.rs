//! `hil-jitter timer`: cyclictest's measurement made with the daemon's own primitives
//! (the same `RtRequest`, `measure_wakeups` and `/dev/cpu_dma_latency` request), so a
//! number from here says what the daemon's cycle thread can expect on that core.
//!
//! The measuring thread runs `measure_wakeups` in chunks of about 100 ms and only
//! publishes counters to atomics between chunks; the main thread prints progress and
//! watches for Ctrl-C. The measuring thread itself never prints, allocates or locks.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use hil_latency::LatencyHistogram;
use hil_rt::setup::{hold_cpu_latency, CpuLatencyGuard};
use hil_rt::wakeup::{measure_wakeups, WakeupConfig};
use hil_rt::{apply_current_thread, monotonic_ns, RtApplied, RtRequest};
use serde::{Deserialize, Serialize};

/// Wall time of one chunk of `measure_wakeups`: short enough for a prompt Ctrl-C and a
/// once-a-second progress line, long enough that the restart between chunks (one extra
/// period, not measured) is negligible.
const CHUNK_NS: u64 = 100_000_000;

/// What to measure and how the measuring thread is set up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimerOptions {
    /// Period in ns.
    pub period_ns: u64,
    /// Stop after this many wake-ups (`None`: after `duration_ns`).
    pub loops: Option<u64>,
    /// Stop after this long (used when `loops` is `None`).
    pub duration_ns: u64,
    /// SCHED_FIFO priority; `None` measures SCHED_OTHER.
    pub priority: Option<i32>,
    /// Core to pin to.
    pub cpu: Option<usize>,
    /// Busy-wait the last `spin_ns` before each deadline.
    pub spin_ns: Option<u64>,
    /// mlockall and prefault, as the daemon does.
    pub lock_memory: bool,
    /// Hold `/dev/cpu_dma_latency` at this many µs while measuring (cyclictest holds 0).
    pub cpu_dma_latency_us: Option<i32>,
}

impl TimerOptions {
    /// Number of wake-ups this run aims for.
    pub fn planned_loops(&self) -> u64 {
        self.loops
            .unwrap_or_else(|| (self.duration_ns / self.period_ns.max(1)).max(1))
    }

    /// The real-time request the measuring thread applies (the daemon's defaults).
    pub fn rt_request(&self) -> RtRequest {
        RtRequest {
            lock_memory: self.lock_memory,
            prefault_stack_bytes: if self.lock_memory { 256 * 1024 } else { 0 },
            prefault_heap_bytes: 0,
            priority: self.priority,
            cpu: self.cpu,
        }
    }
}

/// Counters the measuring thread publishes after each chunk.
#[derive(Debug, Default)]
pub struct Progress {
    /// Wake-ups recorded so far.
    pub done: AtomicU64,
    /// Deadlines skipped so far.
    pub missed: AtomicU64,
    /// Largest latency so far, ns.
    pub max_ns: AtomicU64,
    /// The measuring thread has ended.
    pub finished: AtomicBool,
}

/// The outcome of one `timer` run.
#[derive(Debug, Clone)]
pub struct TimerRun {
    /// The options it ran with.
    pub options: TimerOptions,
    /// Wake-up latencies (actual − scheduled), ns.
    pub hist: LatencyHistogram,
    /// Deadlines skipped because a wake-up came after the following one.
    pub missed_deadlines: u64,
    /// Stopped by Ctrl-C/SIGTERM before the planned end (results are partial).
    pub interrupted: bool,
    /// What the real-time setup achieved.
    pub applied: RtApplied,
    /// `/dev/cpu_dma_latency` request actually held, µs.
    pub cpu_dma_latency_held: Option<i32>,
    /// Why the latency request could not be held, if it was asked for and refused.
    pub cpu_dma_latency_error: Option<String>,
    /// Wall time measured, ns.
    pub elapsed_ns: u64,
}

/// The machine-readable record written beside the histograms.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TimerRecord {
    /// Always `"hil-jitter timer"`.
    pub tool: String,
    /// Options of the run.
    pub options: TimerOptions,
    /// Summary in ns.
    pub percentiles: hil_latency::Percentiles,
    /// Deadlines skipped.
    pub missed_deadlines: u64,
    /// Partial results (Ctrl-C).
    pub interrupted: bool,
    /// Real-time setup achieved.
    pub applied: RtApplied,
    /// `/dev/cpu_dma_latency` held, µs.
    pub cpu_dma_latency_held: Option<i32>,
    /// Wall time, s.
    pub elapsed_s: f64,
}

impl TimerRun {
    /// The record for `timer.json`.
    pub fn record(&self) -> TimerRecord {
        TimerRecord {
            tool: "hil-jitter timer".into(),
            options: self.options.clone(),
            percentiles: self.hist.percentiles(),
            missed_deadlines: self.missed_deadlines,
            interrupted: self.interrupted,
            applied: self.applied.clone(),
            cpu_dma_latency_held: self.cpu_dma_latency_held,
            elapsed_s: self.elapsed_ns as f64 * 1e-9,
        }
    }
}

/// Why a `timer` run could not happen.
#[derive(Debug, thiserror::Error)]
pub enum TimerError {
    /// The period is zero.
    #[error("period must be at least 1 µs")]
    ZeroPeriod,
    /// Real-time setup refused (missing privilege, bad core...).
    #[error("real-time setup of the measuring thread: {0}")]
    Setup(#[from] hil_rt::RtSetupError),
    /// The measuring thread could not be started or died.
    #[error("measuring thread: {0}")]
    Thread(String),
}

/// Runs the measurement, calling `tick` about once a second from the calling thread
/// (progress) until done or until `stop` is set. Blocks for the whole run.
pub fn run(
    options: &TimerOptions,
    stop: &'static AtomicBool,
    mut tick: impl FnMut(&Progress, u64),
) -> Result<TimerRun, TimerError> {
    if options.period_ns < 1000 {
        return Err(TimerError::ZeroPeriod);
    }
    // Held by this (non-RT) thread for the whole run: the request is process-wide and ends
    // when the file closes.
    let (guard, guard_err): (Option<CpuLatencyGuard>, Option<String>) =
        match options.cpu_dma_latency_us {
            Some(us) => match hold_cpu_latency(us) {
                Ok(g) => (Some(g), None),
                Err(e) => (None, Some(e.to_string())),
            },
            None => (None, None),
        };
    let progress = Arc::new(Progress::default());
    let opts = options.clone();
    let shared = progress.clone();
    let started = monotonic_ns();
    let handle = std::thread::Builder::new()
        .name("hil-jitter-timer".into())
        .stack_size(2 << 20)
        .spawn(move || measure(&opts, stop, &shared))
        .map_err(|e| TimerError::Thread(e.to_string()))?;
    let mut next_tick = started + 1_000_000_000;
    while !progress.finished.load(Ordering::Acquire) {
        std::thread::sleep(Duration::from_millis(50));
        let now = monotonic_ns();
        if now >= next_tick {
            next_tick += 1_000_000_000;
            tick(&progress, now - started);
        }
    }
    let result = handle
        .join()
        .map_err(|_| TimerError::Thread("panicked".into()))?;
    let (hist, missed, interrupted, applied, elapsed_ns) = result?;
    Ok(TimerRun {
        options: options.clone(),
        hist,
        missed_deadlines: missed,
        interrupted,
        applied,
        cpu_dma_latency_held: guard.as_ref().map(|g| g.max_latency_us),
        cpu_dma_latency_error: guard_err,
        elapsed_ns,
    })
}

type Measured = (LatencyHistogram, u64, bool, RtApplied, u64);

fn measure(
    opts: &TimerOptions,
    stop: &AtomicBool,
    progress: &Progress,
) -> Result<Measured, TimerError> {
    // Allocated before mlockall so it is locked with everything else.
    let mut hist = LatencyHistogram::new();
    let done = |p: &Progress| p.finished.store(true, Ordering::Release);
    let applied = match apply_current_thread(&opts.rt_request()) {
        Ok(a) => a,
        Err(e) => {
            done(progress);
            return Err(e.into());
        }
    };
    let planned = opts.planned_loops();
    let chunk = (CHUNK_NS / opts.period_ns).max(1);
    let start = monotonic_ns();
    let mut cycles = 0u64;
    let mut missed = 0u64;
    let mut interrupted = false;
    while cycles < planned {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let cfg = WakeupConfig {
            period_ns: opts.period_ns,
            cycles: chunk.min(planned - cycles),
            spin_ns: opts.spin_ns,
        };
        let r = measure_wakeups(&cfg, &mut hist);
        cycles += r.cycles;
        missed += r.missed_deadlines;
        progress.done.store(cycles, Ordering::Relaxed);
        progress.missed.store(missed, Ordering::Relaxed);
        progress.max_ns.store(hist.inner().max(), Ordering::Relaxed);
    }
    let elapsed = monotonic_ns() - start;
    done(progress);
    Ok((hist, missed, interrupted, applied, elapsed))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(loops: u64) -> TimerOptions {
        TimerOptions {
            period_ns: 200_000,
            loops: Some(loops),
            duration_ns: 0,
            priority: None,
            cpu: None,
            spin_ns: None,
            lock_memory: false,
            cpu_dma_latency_us: None,
        }
    }

    #[test]
    fn records_every_planned_wakeup() {
        static STOP: AtomicBool = AtomicBool::new(false);
        let run = run(&opts(700), &STOP, |_, _| {}).unwrap();
        assert_eq!(run.hist.len(), 700);
        assert!(!run.interrupted);
        let p = run.hist.percentiles();
        assert!(p.min <= p.p50 && p.p50 <= p.max);
    }

    #[test]
    fn a_stop_request_keeps_partial_results() {
        static STOP: AtomicBool = AtomicBool::new(false);
        // Stop only once the measuring thread has recorded something.
        std::thread::spawn(|| {
            while PARTIAL.load(Ordering::Relaxed) == 0 {
                std::thread::sleep(Duration::from_millis(10));
            }
            STOP.store(true, Ordering::SeqCst);
        });
        static PARTIAL: AtomicU64 = AtomicU64::new(0);
        let planned = 10_000_000; // 2000 s: only a stop ends it
        let run = run(&opts(planned), &STOP, |p, _| {
            PARTIAL.store(p.done.load(Ordering::Relaxed), Ordering::Relaxed)
        })
        .unwrap();
        assert!(run.interrupted);
        assert!(!run.hist.is_empty() && run.hist.len() < planned);
        // Everything published before the stop is in the result.
        assert!(run.hist.len() >= PARTIAL.load(Ordering::Relaxed));
    }

    #[test]
    fn planned_loops_from_duration() {
        let mut o = opts(0);
        o.loops = None;
        o.duration_ns = 10_000_000_000;
        o.period_ns = 100_000;
        assert_eq!(o.planned_loops(), 100_000);
    }

    #[test]
    fn sub_microsecond_period_is_refused() {
        static STOP: AtomicBool = AtomicBool::new(false);
        let mut o = opts(1);
        o.period_ns = 10;
        assert!(matches!(
            run(&o, &STOP, |_, _| {}),
            Err(TimerError::ZeroPeriod)
        ));
    }
}
