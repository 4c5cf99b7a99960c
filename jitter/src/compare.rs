//! `hil-jitter compare`: `timer` and cyclictest, back to back, on the same core and at
//! the same priority and period, for each period asked for; one table per period with
//! the ratio timer ÷ cyclictest per percentile.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result};
use hil_latency::cyclictest::{self, CyclictestConfig, CyclictestRun};
use hil_latency::Percentiles;

use crate::report::side_by_side;
use crate::timer::{self, TimerOptions, TimerRun};

/// One period's pair of measurements.
pub struct Pair {
    /// Period, µs.
    pub period_us: u32,
    /// Ours.
    pub timer: TimerRun,
    /// cyclictest's.
    pub cyclictest: CyclictestRun,
}

impl Pair {
    /// The side-by-side table (cyclictest first, so the ratio column is timer ÷ cyclictest).
    pub fn table(&self) -> String {
        side_by_side(&[
            ("cyclictest".to_owned(), self.cyclictest.percentiles),
            ("hil-jitter timer".to_owned(), self.timer.hist.percentiles()),
        ])
    }
}

/// 1 µs buckets cyclictest keeps: 20 ms, far beyond any tail we expect; samples above
/// are overflows, placed at cyclictest's max.
pub const CYCLICTEST_BUCKETS_US: u32 = 20_000;

/// cyclictest's arguments matching `opts` (same core, priority, period, loop count,
/// mlockall; cyclictest holds `/dev/cpu_dma_latency` at 0 by itself).
pub fn cyclictest_config(binary: &str, opts: &TimerOptions) -> CyclictestConfig {
    CyclictestConfig {
        binary: binary.to_owned(),
        priority: opts.priority,
        cpu: opts.cpu,
        interval_us: (opts.period_ns / 1000) as u32,
        loops: Some(opts.planned_loops()),
        duration_s: None,
        histogram_us: CYCLICTEST_BUCKETS_US,
        mlock: opts.lock_memory,
        extra_args: Vec::new(),
    }
}

/// Runs `timer` then cyclictest with `opts`; `tick` gets `timer`'s progress.
pub fn run_pair(
    binary: &str,
    opts: &TimerOptions,
    stop: &'static AtomicBool,
    tick: impl FnMut(&timer::Progress, u64),
) -> Result<Pair> {
    let t = timer::run(opts, stop, tick)?;
    let cfg = cyclictest_config(binary, opts);
    eprintln!(
        "hil-jitter compare: cyclictest {} ({:.0} s)",
        cfg.args().join(" "),
        opts.planned_loops() as f64 * opts.period_ns as f64 * 1e-9
    );
    let c = cyclictest::run(&cfg).context("running cyclictest")?;
    Ok(Pair {
        period_us: (opts.period_ns / 1000) as u32,
        timer: t,
        cyclictest: c,
    })
}

/// Saves a pair: `timer-<P>us.{hgrm,cyclictest,json}` and `cyclictest-<P>us.txt`
/// (cyclictest's own stdout, untouched).
pub fn save(dir: &Path, pair: &Pair) -> Result<()> {
    let stem = format!("timer-{}us", pair.period_us);
    crate::output::write_hist(dir, &stem, &pair.timer.hist)?;
    crate::output::write_json(dir, &stem, &pair.timer.record())?;
    std::fs::write(
        dir.join(format!("cyclictest-{}us.txt", pair.period_us)),
        &pair.cyclictest.stdout,
    )?;
    Ok(())
}

/// Writes `compare-<P>us-histogram.{png,svg}` and `compare-<P>us-percentiles.{png,svg}`.
pub fn plot(dir: &Path, pair: &Pair) -> Result<Vec<std::path::PathBuf>> {
    let mut dists = Vec::new();
    if let Some(t) = pair.cyclictest.histogram.threads.first() {
        dists.push(crate::report::from_cyclictest(
            "cyclictest".into(),
            &dir.join(format!("cyclictest-{}us.txt", pair.period_us)),
            t,
        ));
    }
    dists.push(crate::report::Dist {
        label: "hil-jitter timer".into(),
        source: dir.join(format!("timer-{}us.hgrm", pair.period_us)),
        percentiles: pair.timer.hist.percentiles(),
        hist: Some(pair.timer.hist.clone()),
    });
    let o = &pair.timer.options;
    let title = format!(
        "{} µs period, core {}, SCHED_FIFO {}",
        pair.period_us,
        o.cpu.map_or("any".into(), |c| c.to_string()),
        o.priority.map_or("off".into(), |p| p.to_string())
    );
    Ok(crate::plots::write(
        &dir.join(format!("compare-{}us", pair.period_us)),
        &title,
        &dists,
    )?)
}

/// Percentiles of a pair, for a summary across periods.
pub fn summary_row(pair: &Pair) -> (u32, Percentiles, Percentiles) {
    (
        pair.period_us,
        pair.cyclictest.percentiles,
        pair.timer.hist.percentiles(),
    )
}
