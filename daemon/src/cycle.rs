//! The control cycle: **sample → compute → actuate**, ros2_control style, with the
//! hardware read and write kept apart from the controller update and each timed.
//!
//! Everything the loop touches is allocated before the first cycle; the loop itself does
//! no allocation, locking, file or terminal I/O, or logging. Progress leaves it through
//! atomics and one telemetry record per cycle (an [`Observer`]).
use core::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use hil_control::metrics::{Metrics, MetricsAccumulator, SettlingTracker};
use hil_control::CycleInput;
use hil_exchange::DaemonPort;
use shm_schema::*;

use crate::experiment::{MissedSample, Mode, Prepared};
use crate::timing::Timing;

/// Receives one record per cycle. Must not block or allocate.
pub trait Observer {
    /// Called once per cycle, after the actuation was sent.
    fn record(&mut self, rec: &Telemetry);
}

impl Observer for hil_exchange::TelemetryPublisher {
    #[inline]
    fn record(&mut self, rec: &Telemetry) {
        self.publish(rec);
    }
}

/// Keeps records in a vector whose capacity was reserved beforehand; records beyond the
/// capacity are counted, not stored, so the cycle never reallocates.
pub struct Recorder {
    /// The records.
    pub records: Vec<Telemetry>,
    /// Records that did not fit.
    pub dropped: u64,
}

impl Recorder {
    /// Room for `capacity` records.
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            records: Vec::with_capacity(capacity),
            dropped: 0,
        }
    }
}

impl Observer for Recorder {
    #[inline]
    fn record(&mut self, rec: &Telemetry) {
        if self.records.len() < self.records.capacity() {
            self.records.push(*rec);
        } else {
            self.dropped += 1;
        }
    }
}

/// Records nothing.
pub struct NoObserver;

impl Observer for NoObserver {
    #[inline]
    fn record(&mut self, _: &Telemetry) {}
}

impl<A: Observer, B: Observer> Observer for (A, B) {
    #[inline]
    fn record(&mut self, rec: &Telemetry) {
        self.0.record(rec);
        self.1.record(rec);
    }
}

/// Shared with the control thread: progress out, stop requests in. Plain atomics.
#[derive(Default)]
pub struct RunControl {
    /// Set by a stop request; the run ends at the next cycle boundary.
    pub stop: AtomicBool,
    /// Cycles done.
    pub cycles_done: AtomicU64,
    /// Missed samples so far.
    pub missed_samples: AtomicU64,
    /// Overruns so far.
    pub overruns: AtomicU64,
    /// Set by the recorder when it cannot write; the run ends at the next cycle boundary.
    pub recording_failed: AtomicBool,
}

/// Why a run ended.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case", tag = "reason", content = "detail")]
pub enum EndReason {
    /// All cycles ran.
    Completed,
    /// A stop request.
    Stopped,
    /// SIGINT/SIGTERM.
    Signal,
    /// The I/O process did not answer the experiment's start.
    NoPeer(String),
    /// The I/O process stopped answering during the run.
    PeerLost(String),
    /// The I/O process reported a fault.
    IoFault(String),
    /// The iceoryx2 transport failed.
    Transport(String),
    /// |e| exceeded `limits.abort_error`.
    ErrorLimit(String),
    /// The recording could not be written.
    RecordingFailed(String),
}

impl EndReason {
    /// Whether this is a fault (the run did not end as asked).
    pub fn is_fault(&self) -> bool {
        !matches!(self, Self::Completed | Self::Stopped | Self::Signal)
    }
}

/// What a run produced, apart from the per-cycle records.
pub struct RunOutcome {
    /// Why it ended.
    pub end: EndReason,
    /// Cycles executed (actuations sent).
    pub cycles_done: u64,
    /// Samples that did not arrive in time.
    pub missed_samples: u64,
    /// Deadlines that passed before their cycle could start (realtime mode), counted per
    /// period skipped.
    pub overruns: u64,
    /// Answers that arrived after their cycle had given up on them.
    pub late_replies: u64,
    /// Answers refused by validation (NaN inputs, bad header, wrong kind).
    pub refused_replies: u64,
    /// OR of every status word the I/O process sent.
    pub io_status_seen: u32,
    /// Who answered (from the READY frame).
    pub io_source: String,
    /// Tracking metrics over the evaluation window.
    pub metrics: Metrics,
    /// Evaluation window start, s.
    pub eval_start_s: f64,
    /// max |u| over the whole run (the window's is in `metrics`).
    pub peak_abs_u_run: f64,
    /// `[evaluation] settling_band`, if set.
    pub settling_band: Option<f64>,
    /// Time after which |e| stayed within the band to the end of the run; `None` if no
    /// band was set or the last sample was outside it.
    pub settling_time_s: Option<f64>,
    /// The timing histograms.
    pub timing: Timing,
    /// Cycles from the first missed sample of an outage still open at the end of the run to
    /// the first cycle that sent the safe output (0: the very cycle that missed its
    /// sample); `None` if the run did not end in an outage.
    pub cycles_to_safe: Option<u64>,
}

/// The clock the cycle reads and sleeps on. Real time uses CLOCK_MONOTONIC; tests may
/// substitute another.
pub trait CycleClock {
    /// Now, ns.
    fn now(&self) -> u64;
    /// Sleeps until the absolute time `deadline_ns`.
    fn sleep_until(&self, deadline_ns: u64);
}

/// CLOCK_MONOTONIC with `clock_nanosleep(TIMER_ABSTIME)`.
pub struct Monotonic;

impl CycleClock for Monotonic {
    #[inline]
    fn now(&self) -> u64 {
        hil_rt::monotonic_ns()
    }
    #[inline]
    fn sleep_until(&self, deadline_ns: u64) {
        hil_rt::sleep_until(deadline_ns)
    }
}

const BEGIN_TIMEOUT_NS: u64 = 2_000_000_000;

/// Runs one experiment over `port`. Returns when all cycles ran, on a stop request (via
/// `ctl.stop` or `shutdown`), or on a fault; in every case the last frame sent puts the
/// outputs at the safe value.
pub fn run<P: DaemonPort, O: Observer, C: CycleClock>(
    port: &mut P,
    prep: &mut Prepared,
    obs: &mut O,
    ctl: &RunControl,
    shutdown: &AtomicBool,
    clock: &C,
) -> RunOutcome {
    let exp = &prep.experiment;
    let f = &exp.file;
    let period = exp.period_ns;
    let ts = exp.ts();
    let safe = f.limits.safe_output;
    let (out_min, out_max) = (f.limits.output_min, f.limits.output_max);
    let realtime = f.mode == Mode::Realtime;
    let reply_timeout = if realtime {
        (period as f64 * f.reply_timeout_fraction) as u64
    } else {
        (f.lockstep_timeout_ms * 1e6) as u64
    };

    let mut out = RunOutcome {
        end: EndReason::Completed,
        cycles_done: 0,
        missed_samples: 0,
        overruns: 0,
        late_replies: 0,
        refused_replies: 0,
        io_status_seen: 0,
        io_source: String::new(),
        metrics: Metrics::default(),
        eval_start_s: exp.eval_start as f64 * ts,
        peak_abs_u_run: 0.0,
        settling_band: f.evaluation.settling_band,
        settling_time_s: None,
        timing: Timing::new(),
        cycles_to_safe: None,
    };
    prep.controller.reset();

    // Handshake: the I/O process resets (a simulator re-discretises for our period).
    while let Ok(Some(_)) = port.try_recv() {}
    let mut begin = Downlink::new(DOWNLINK_BEGIN, Header::new(0, clock.now(), 0), &[safe]);
    begin.period_ns = period;
    begin.seed = f.seed;
    if let Err(e) = port.send(&begin) {
        out.end = EndReason::Transport(e.to_string());
        return out;
    }
    let t0 = clock.now();
    loop {
        match port.try_recv() {
            Ok(Some(up)) if up.validate().is_ok() && up.kind == UPLINK_READY => {
                out.io_source = up.source().to_owned();
                out.io_status_seen |= up.status;
                break;
            }
            Ok(Some(up)) if up.kind == UPLINK_STATUS && up.status & STATUS_DEVICE_FAULT != 0 => {
                out.end = EndReason::IoFault(format!(
                    "the I/O process could not begin the experiment (status 0x{:x}); see its log",
                    up.status
                ));
                return out;
            }
            Ok(_) => {}
            Err(e) => {
                out.end = EndReason::Transport(e.to_string());
                return out;
            }
        }
        if clock.now() - t0 > BEGIN_TIMEOUT_NS || shutdown.load(Ordering::Relaxed) {
            out.end = EndReason::NoPeer(
                "no I/O process answered the experiment start within 2 s: is hil-plant-sim or \
                 hil-daq running for this rig?"
                    .into(),
            );
            return out;
        }
        core::hint::spin_loop();
    }

    let mut acc = MetricsAccumulator::default();
    let mut settling = f.evaluation.settling_band.map(SettlingTracker::new);
    let mut u_prev = safe;
    let mut consecutive_missed: u32 = 0;
    let mut outage_start: Option<u64> = None;
    let mut outage_safe_at: Option<u64> = None;
    let start = clock.now()
        + if realtime {
            10 * period.max(100_000)
        } else {
            0
        };
    let mut k: u64 = 0;
    let mut prev_wake: Option<u64> = None;
    let mut rec = Telemetry::new(Header::new(0, 0, 0));

    while k < exp.cycles {
        if ctl.stop.load(Ordering::Relaxed) {
            out.end = EndReason::Stopped;
            break;
        }
        if ctl.recording_failed.load(Ordering::Relaxed) {
            out.end = EndReason::RecordingFailed(String::new());
            break;
        }
        if shutdown.load(Ordering::Relaxed) {
            out.end = EndReason::Signal;
            break;
        }
        let mut flags = 0u32;
        let mut wake_latency = 0u64;
        // --- wait for the deadline
        let deadline = start + k * period;
        let wake = if realtime {
            clock.sleep_until(deadline);
            let now = clock.now();
            // A deadline passed by whole periods is an overrun: skip those cycles so
            // experiment time stays true to the wall clock, and count every one.
            // Latency against the deadline this wake-up was for, before any skipping, so
            // the histogram shows the real worst case.
            wake_latency = now.saturating_sub(deadline);
            out.timing.wake_latency.record(wake_latency);
            let behind = now.saturating_sub(deadline) / period;
            if behind > 0 {
                let skip = behind.min(exp.cycles - 1 - k);
                out.overruns += behind;
                flags |= TELEMETRY_OVERRUN;
                k += skip;
            }
            now
        } else {
            clock.now()
        };
        if let Some(p) = prev_wake {
            out.timing.period.record(wake - p);
        }
        prev_wake = Some(wake);
        let deadline = start + k * period;
        // The deadline travels with the frames so an I/O process can sleep until just
        // before the next one; lockstep has none (0), its peer must answer at once.
        let frame_deadline = if realtime { deadline } else { 0 };

        // --- read: request the sample of cycle k and poll for it
        let t_req = clock.now();
        let req = Downlink::new(DOWNLINK_SAMPLE, Header::new(k, t_req, frame_deadline), &[]);
        if let Err(e) = port.send(&req) {
            out.end = EndReason::Transport(e.to_string());
            break;
        }
        let mut sample: Option<Uplink> = None;
        loop {
            match port.try_recv() {
                Ok(Some(up)) => {
                    out.io_status_seen |= up.status;
                    if up.validate().is_err() {
                        out.refused_replies += 1;
                    } else if up.kind == UPLINK_SAMPLE && up.header.seq == k {
                        sample = Some(up);
                        break;
                    } else if up.header.seq < k {
                        out.late_replies += 1;
                    } else if up.kind == UPLINK_STATUS && up.header.seq == k {
                        // The I/O process answered but could not sample: a fault.
                        out.refused_replies += 1;
                        break;
                    }
                }
                Ok(None) => {}
                Err(e) => {
                    out.end = EndReason::Transport(e.to_string());
                    break;
                }
            }
            if clock.now() - t_req > reply_timeout {
                break;
            }
            core::hint::spin_loop();
        }
        if matches!(out.end, EndReason::Transport(_)) {
            break;
        }
        let t_rx = clock.now();

        // --- update: compute (or fall back)
        let t = k as f64 * ts;
        let rs = prep.reference.eval(t);
        let (y, u) = match &sample {
            Some(up) => {
                consecutive_missed = 0;
                outage_start = None;
                outage_safe_at = None;
                out.timing.exchange.record(t_rx - t_req);
                let y = up.inputs[0];
                // A second input channel is the output velocity (the simulator's true
                // plant velocity); controllers that estimate it ignore the offer.
                if up.n_inputs >= 2 {
                    prep.controller.velocity(up.inputs[1]);
                }
                let raw = prep.controller.step(&CycleInput {
                    t,
                    r: rs.r,
                    r_dot: rs.r_dot,
                    r_ddot: rs.r_ddot,
                    y,
                });
                let u = if raw.is_finite() {
                    raw.clamp(out_min, out_max)
                } else {
                    safe
                };
                if u != raw {
                    flags |= TELEMETRY_LIMITED;
                    prep.controller.applied(u);
                }
                (y, u)
            }
            None => {
                out.missed_samples += 1;
                consecutive_missed += 1;
                flags |= TELEMETRY_MISSED_SAMPLE;
                outage_start.get_or_insert(k);
                let u = if consecutive_missed >= f.peer_lost_after {
                    safe
                } else {
                    match f.on_missed_sample {
                        MissedSample::Hold => u_prev,
                        MissedSample::Safe => safe,
                    }
                };
                if u == safe {
                    outage_safe_at.get_or_insert(k);
                }
                (f64::NAN, u)
            }
        };
        let t_comp = clock.now();
        out.timing.compute.record(t_comp - t_rx);

        // --- write: actuate
        let act = Downlink::new(
            DOWNLINK_ACTUATE,
            Header::new(k, t_comp, frame_deadline),
            &[u],
        );
        if let Err(e) = port.send(&act) {
            out.end = EndReason::Transport(e.to_string());
            break;
        }
        let t_act = clock.now();
        if let Some(up) = &sample {
            out.timing
                .sample_to_actuation
                .record(t_act.saturating_sub(up.header.t_ref_ns));
        }
        u_prev = u;
        out.cycles_done += 1;

        // --- bookkeeping (atomics and a preallocated record only)
        let e = rs.r - y;
        out.peak_abs_u_run = out.peak_abs_u_run.max(u.abs());
        if let Some(st) = &mut settling {
            // A missed sample (y = NaN) counts as outside the band.
            st.push(t, ts, e);
        }
        if sample.is_some() && k >= exp.eval_start {
            acc.push(e, u);
            if let Some(limit) = f.limits.abort_error {
                if e.abs() > limit {
                    out.end = EndReason::ErrorLimit(format!(
                        "|e| = {:.4} exceeded limits.abort_error = {limit} at t = {t:.6} s",
                        e.abs()
                    ));
                }
            }
        }
        rec.header = Header::new(k, t_act, deadline);
        rec.t = t;
        rec.r = rs.r;
        rec.y = y;
        rec.u = u;
        rec.e = e;
        rec.wake_latency_ns = wake_latency;
        rec.exchange_ns = t_rx - t_req;
        rec.compute_ns = t_comp - t_rx;
        rec.sample_to_actuation_ns = sample
            .as_ref()
            .map_or(0, |up| t_act.saturating_sub(up.header.t_ref_ns));
        rec.overruns = out.overruns;
        rec.missed_samples = out.missed_samples;
        rec.flags = flags;
        obs.record(&rec);
        ctl.cycles_done.store(out.cycles_done, Ordering::Relaxed);
        ctl.missed_samples
            .store(out.missed_samples, Ordering::Relaxed);
        ctl.overruns.store(out.overruns, Ordering::Relaxed);

        if consecutive_missed >= f.peer_lost_after {
            out.end = EndReason::PeerLost(format!(
                "{consecutive_missed} consecutive samples missed (from cycle {}); outputs put \
                 at the safe value {safe}",
                outage_start.unwrap_or(k)
            ));
            break;
        }
        if out.end != EndReason::Completed {
            break;
        }
        k += 1;
    }

    // Safe state, whatever happened.
    let safe_frame = Downlink::new(DOWNLINK_SAFE, Header::new(k, clock.now(), 0), &[safe]);
    let _ = port.send(&safe_frame);
    // An outage still open at the end: how many cycles it took to reach the safe output
    // (the closing safe frame counts if the fallback never got there).
    if let Some(s) = outage_start {
        out.cycles_to_safe = Some(outage_safe_at.unwrap_or(k).saturating_sub(s));
    }
    out.metrics = acc.finish();
    out.settling_time_s = settling.and_then(|s| s.settling_time());
    out
}
