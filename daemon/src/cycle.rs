//! The control cycle: **wait → read → update → write → record**, ros2_control style, with
//! the hardware read and write kept apart from the controller update and each timed.
//!
//! Everything the loop touches is allocated before the first cycle; the loop itself does
//! no allocation, locking, file or terminal I/O, or logging. Progress leaves it through
//! atomics and one telemetry record per cycle (an [`Observer`]).
//!
//! Each phase is a method of [`Cycle`], so it can be read, and tested with a scripted
//! port and a virtual clock, on its own.
use core::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use hil_control::metrics::{Metrics, MetricsAccumulator, SettlingTracker};
use hil_control::reference::RefSample;
use hil_control::CycleInput;
use hil_exchange::DaemonPort;
use shm_schema::*;

use crate::experiment::{MissedSample, Mode, Prepared, SignalSource};
use crate::timing::Timing;

/// Receives one record per cycle. Must not block or allocate.
pub trait Observer {
    /// Called once per cycle, after the actuation was sent.
    fn record(&mut self, rec: &Telemetry);
}

impl Observer for hil_exchange::TelemetryFeed {
    #[inline]
    fn record(&mut self, rec: &Telemetry) {
        self.push(rec);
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
    /// Set by the recorder when it can no longer write; the run ends as a fault.
    pub recording_failed: AtomicBool,
    /// Cycles done.
    pub cycles_done: AtomicU64,
    /// Missed samples so far.
    pub missed_samples: AtomicU64,
    /// Overruns so far.
    pub overruns: AtomicU64,
    /// Who answered the BEGIN, once it has (set during the handshake, before any cycle).
    pub io_source: std::sync::OnceLock<String>,
    /// The run's directory, once the run thread made it.
    pub run_dir: std::sync::OnceLock<std::path::PathBuf>,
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
    /// The recording could not be written; the run was stopped so nothing goes unrecorded.
    RecordingFailed(String),
}

impl EndReason {
    /// In words, for people: `completed`, or `FAULT (peer lost): …` with the detail.
    pub fn describe(&self) -> String {
        let (what, detail) = match self {
            Self::Completed => return "completed".into(),
            Self::Stopped => return "stopped on request".into(),
            Self::Signal => return "stopped by a signal".into(),
            Self::NoPeer(d) => ("no I/O process", d),
            Self::PeerLost(d) => ("I/O process lost", d),
            Self::IoFault(d) => ("I/O fault", d),
            Self::Transport(d) => ("transport failed", d),
            Self::ErrorLimit(d) => ("tracking error limit", d),
            Self::RecordingFailed(d) => ("recording failed", d),
        };
        format!("FAULT ({what}): {detail}")
    }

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
    /// OR of every status word of the validated frames the I/O process sent.
    pub io_status_seen: u32,
    /// Who answered (from the READY frame).
    pub io_source: String,
    /// The channels the I/O process declared in its READY.
    pub io_channels: Option<ChannelMap>,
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
    /// Wall time from the handshake's end to the closing SAFE frame, ns.
    pub elapsed_ns: u64,
    /// The parameter changes applied, in order, each with the cycle it took effect at.
    pub changes: Vec<crate::tuning::ChangeRecord>,
    /// Changes sent for cycles the run never reached.
    pub changes_unapplied: usize,
}

/// The clock the cycle reads and sleeps on. Real time uses CLOCK_MONOTONIC; tests
/// substitute a virtual one.
pub trait CycleClock {
    /// Now, ns.
    fn now(&self) -> u64;
    /// Sleeps until the absolute time `deadline_ns`.
    fn sleep_until(&self, deadline_ns: u64);
    /// Sleeps until `deadline_ns − spin_ns`, then busy-waits to `deadline_ns` (0: sleep
    /// only). The busy-wait absorbs the timer's lateness.
    fn wait_until(&self, deadline_ns: u64, spin_ns: u64) {
        if spin_ns == 0 {
            return self.sleep_until(deadline_ns);
        }
        let wake = deadline_ns.saturating_sub(spin_ns);
        if self.now() < wake {
            self.sleep_until(wake);
        }
        while self.now() < deadline_ns {
            core::hint::spin_loop();
        }
    }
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
    #[inline]
    fn wait_until(&self, deadline_ns: u64, spin_ns: u64) {
        hil_rt::wait_until(deadline_ns, spin_ns)
    }
}

/// How long the I/O process has to answer BEGIN.
pub const BEGIN_TIMEOUT_NS: u64 = 2_000_000_000;
/// BEGIN is repeated this often until it is answered.
const BEGIN_REPEAT_NS: u64 = 100_000_000;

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
    let mut cycle = Cycle::new(port, prep, obs, ctl, shutdown, clock);
    if let Err(end) = cycle.handshake() {
        cycle.out.end = end;
        // The I/O process may have begun (a READY refused for its declarations): tell it
        // to hold the safe output, as after every run.
        cycle.send_safe();
        return cycle.out;
    }
    cycle.run_cycles();
    cycle.finish()
}

/// What one cycle's sample request got back.
// Boxing the frame would allocate every cycle; it lives on the stack for one cycle.
#[allow(clippy::large_enum_variant)]
enum Reply {
    /// The sample of this cycle.
    Sample(Uplink),
    /// No usable sample: too late, or the I/O process answered it could not sample.
    Missed,
}

/// One run's settings and state. The phases of a cycle are its methods.
pub struct Cycle<'a, P, O, C> {
    port: &'a mut P,
    prep: &'a mut Prepared,
    obs: &'a mut O,
    ctl: &'a RunControl,
    shutdown: &'a AtomicBool,
    clock: &'a C,
    // Settings, fixed for the run.
    period: u64,
    ts: f64,
    safe: f64,
    realtime: bool,
    /// Realtime: the reply budget within a period. Lockstep: how long the peer may be
    /// silent before it counts as lost (virtual time must not depend on load).
    reply_timeout: u64,
    spin_ns: u64,
    cycles: u64,
    eval_start: u64,
    begin_seq: u64,
    /// Where the position and velocity are, from the READY's declarations.
    channels: ChannelMap,
    // State.
    out: RunOutcome,
    acc: MetricsAccumulator,
    settling: Option<SettlingTracker>,
    u_prev: f64,
    consecutive_missed: u32,
    outage_start: Option<u64>,
    outage_safe_at: Option<u64>,
    start: u64,
    k: u64,
    prev_wake: Option<u64>,
    /// This cycle's inputs as they arrived (NaN without a sample), for `[recording]
    /// signals`.
    inputs: [f64; MAX_CHANNELS],
    rec: Telemetry,
}

impl<'a, P: DaemonPort, O: Observer, C: CycleClock> Cycle<'a, P, O, C> {
    /// Settings from the experiment; nothing is sent yet.
    pub fn new(
        port: &'a mut P,
        prep: &'a mut Prepared,
        obs: &'a mut O,
        ctl: &'a RunControl,
        shutdown: &'a AtomicBool,
        clock: &'a C,
    ) -> Self {
        let exp = &prep.experiment;
        let f = &exp.file;
        let period = exp.period_ns;
        let realtime = f.mode == Mode::Realtime;
        let reply_timeout = if realtime {
            (period as f64 * f.reply_timeout_fraction) as u64
        } else {
            (f.lockstep_timeout_ms * 1e6) as u64
        };
        let out = RunOutcome {
            end: EndReason::Completed,
            cycles_done: 0,
            missed_samples: 0,
            overruns: 0,
            late_replies: 0,
            refused_replies: 0,
            io_status_seen: 0,
            io_source: String::new(),
            io_channels: None,
            metrics: Metrics::default(),
            eval_start_s: exp.eval_start as f64 * exp.ts(),
            peak_abs_u_run: 0.0,
            settling_band: f.evaluation.settling_band,
            settling_time_s: None,
            timing: Timing::new(),
            cycles_to_safe: None,
            elapsed_ns: 0,
            changes: Vec::new(),
            changes_unapplied: 0,
        };
        let safe = f.limits.safe_output;
        let settling = f.evaluation.settling_band.map(SettlingTracker::new);
        let (cycles, eval_start, ts) = (exp.cycles, exp.eval_start, exp.ts());
        let spin_ns = if realtime { prep.wake_spin_ns } else { 0 };
        Self {
            port,
            prep,
            obs,
            ctl,
            shutdown,
            clock,
            period,
            ts,
            safe,
            realtime,
            reply_timeout,
            spin_ns,
            cycles,
            eval_start,
            begin_seq: 0,
            channels: ChannelMap::default(),
            out,
            acc: MetricsAccumulator::default(),
            settling,
            u_prev: safe,
            consecutive_missed: 0,
            outage_start: None,
            outage_safe_at: None,
            start: 0,
            k: 0,
            prev_wake: None,
            inputs: [f64::NAN; MAX_CHANNELS],
            rec: Telemetry::new(Header::new(0, 0, 0)),
        }
    }

    /// BEGIN and its READY: the I/O process resets (a simulator re-discretises for our
    /// period). Only a validated READY that answers this BEGIN counts.
    pub fn handshake(&mut self) -> Result<(), EndReason> {
        self.prep.controller.reset();
        while let Ok(Some(_)) = self.port.try_recv() {}
        let now = self.clock.now();
        // Any answer to an earlier BEGIN (a stale READY) carries another number.
        self.begin_seq = now | 1;
        let f = &self.prep.experiment.file;
        let mut begin = Downlink::new(
            DOWNLINK_BEGIN,
            Header::new(self.begin_seq, now, 0),
            &[self.safe],
        );
        begin.period_ns = self.period;
        begin.seed = f.seed;
        self.port
            .send(&begin)
            .map_err(|e| EndReason::Transport(e.to_string()))?;
        let t0 = self.clock.now();
        let mut last_begin = t0;
        // A card's first configuration can fail for a moment (a serial board still
        // starting, a loaded machine): the BEGIN is repeated for the whole budget, and
        // only a fault that lasts ends the run as one.
        let mut fault = None;
        loop {
            // An I/O process that is still starting (its timer calibration takes 0.3 s)
            // has no subscriber yet and never sees a frame sent before it: say BEGIN again.
            let now = self.clock.now();
            if now.saturating_sub(last_begin) > BEGIN_REPEAT_NS {
                last_begin = now;
                self.port
                    .send(&begin)
                    .map_err(|e| EndReason::Transport(e.to_string()))?;
            }
            match self.port.try_recv() {
                Ok(Some(up)) if up.validate().is_ok() && up.header.seq == self.begin_seq => {
                    self.out.io_status_seen |= up.status;
                    if up.kind == UPLINK_READY {
                        self.out.io_source = up.source().to_owned();
                        let _ = self.ctl.io_source.set(self.out.io_source.clone());
                        let map = up.channel_map().map_err(|e| {
                            EndReason::IoFault(format!(
                                "the I/O process declared channels the daemon cannot use: \
                                 {e}; fix its configuration"
                            ))
                        })?;
                        self.channels = map;
                        self.out.io_channels = Some(map);
                        break;
                    }
                    if up.kind == UPLINK_STATUS && up.status & STATUS_DEVICE_FAULT != 0 {
                        fault = Some(up.status);
                    }
                }
                Ok(_) => {}
                Err(e) => return Err(EndReason::Transport(e.to_string())),
            }
            if self.clock.now().saturating_sub(t0) > BEGIN_TIMEOUT_NS
                || self.shutdown.load(Ordering::Relaxed)
            {
                if let Some(status) = fault {
                    return Err(EndReason::IoFault(format!(
                        "the I/O process could not begin the experiment ({}), asked again for \
                         2 s; see its log",
                        status_words(status)
                    )));
                }
                return Err(EndReason::NoPeer(
                    "no I/O process answered the experiment start within 2 s: is \
                     hil-plant-sim or hil-daq running for this rig?"
                        .into(),
                ));
            }
            core::hint::spin_loop();
        }
        self.start = self.clock.now()
            + if self.realtime {
                10 * self.period.max(100_000)
            } else {
                0
            };
        Ok(())
    }

    fn run_cycles(&mut self) {
        while self.k < self.cycles {
            if let Some(end) = self.stop_requested() {
                self.out.end = end;
                break;
            }
            if !self.one_cycle() {
                break;
            }
            self.k += 1;
        }
    }

    fn stop_requested(&self) -> Option<EndReason> {
        if self.ctl.recording_failed.load(Ordering::Relaxed) {
            return Some(EndReason::RecordingFailed(
                "the recorder could not write the run's files (see the recording section of \
                 the summary); the run was stopped with the outputs safe"
                    .into(),
            ));
        }
        if self.ctl.stop.load(Ordering::Relaxed) {
            return Some(EndReason::Stopped);
        }
        if self.shutdown.load(Ordering::Relaxed) {
            return Some(EndReason::Signal);
        }
        None
    }

    /// One cycle at `self.k` (which `wait` may move past skipped deadlines). Returns
    /// whether the run goes on.
    fn one_cycle(&mut self) -> bool {
        let (mut flags, wake_latency) = self.wait();
        // Changes are taken at the boundary, before this cycle's reference and step.
        let p = &mut *self.prep;
        let t_k = self.k as f64 * self.ts;
        if p.inbox
            .apply(self.k, t_k, &mut *p.controller, &mut p.reference)
        {
            flags |= TELEMETRY_RETUNED;
        }
        let deadline = self.start + self.k * self.period;
        // The deadline travels with the frames so an I/O process can sleep until just
        // before the next one; lockstep has none (0), its peer must answer at once.
        let frame_deadline = if self.realtime { deadline } else { 0 };
        let t_req = self.clock.now();
        let reply = match self.read(t_req, frame_deadline) {
            Ok(r) => r,
            Err(end) => {
                self.out.end = end;
                return false;
            }
        };
        let t_rx = self.clock.now();
        let t = self.k as f64 * self.ts;
        let rs = self.prep.reference.eval(t);
        let (y, u) = self.update(&reply, &rs, t, &mut flags, t_rx - t_req);
        let t_comp = self.clock.now();
        self.out.timing.compute.record(t_comp - t_rx);
        if let Err(end) = self.write(u, t_comp, frame_deadline) {
            self.out.end = end;
            return false;
        }
        let t_act = self.clock.now();
        let s2a = match &reply {
            Reply::Sample(up) => {
                let d = t_act.saturating_sub(up.header.t_ref_ns);
                self.out.timing.sample_to_actuation.record(d);
                d
            }
            Reply::Missed => 0,
        };
        let times = Times {
            deadline,
            wake_latency,
            exchange: t_rx - t_req,
            compute: t_comp - t_rx,
            sample_to_actuation: s2a,
            t_act,
        };
        self.record(&reply, t, rs.r, y, u, flags, &times);
        self.verdict()
    }

    /// Waits for the deadline of cycle `k`. In realtime, a deadline passed by whole periods
    /// is an overrun: those cycles are skipped, so experiment time stays true to the wall
    /// clock, and every one is counted. Returns the record's flags and the wake-up latency.
    fn wait(&mut self) -> (u32, u64) {
        let mut flags = 0;
        let mut latency = 0;
        let wake = if self.realtime {
            let deadline = self.start + self.k * self.period;
            self.clock.wait_until(deadline, self.spin_ns);
            let now = self.clock.now();
            // Against the deadline this wake-up was for, before any skipping, so the
            // histogram shows the real worst case.
            latency = now.saturating_sub(deadline);
            self.out.timing.wake_latency.record(latency);
            let behind = latency / self.period;
            if behind > 0 {
                let skip = behind.min(self.cycles - 1 - self.k);
                self.out.overruns += behind;
                flags |= TELEMETRY_OVERRUN;
                self.k += skip;
            }
            now
        } else {
            self.clock.now()
        };
        if let Some(p) = self.prev_wake {
            self.out.timing.period.record(wake - p);
        }
        self.prev_wake = Some(wake);
        (flags, latency)
    }

    /// Requests the sample of cycle `k` and polls for it until the reply budget runs out.
    fn read(&mut self, t_req: u64, frame_deadline: u64) -> Result<Reply, EndReason> {
        let k = self.k;
        let req = Downlink::new(DOWNLINK_SAMPLE, Header::new(k, t_req, frame_deadline), &[]);
        self.port
            .send(&req)
            .map_err(|e| EndReason::Transport(e.to_string()))?;
        loop {
            match self.port.try_recv() {
                Ok(Some(up)) => {
                    if up.validate().is_err() {
                        self.out.refused_replies += 1;
                    } else if up.header.seq < k {
                        self.out.io_status_seen |= up.status;
                        self.out.late_replies += 1;
                    } else if up.header.seq == k {
                        self.out.io_status_seen |= up.status;
                        match up.kind {
                            UPLINK_SAMPLE if up.n_inputs as usize == self.channels.n_inputs => {
                                return Ok(Reply::Sample(up))
                            }
                            // A sample of another shape than the READY declared, or an
                            // answer that it could not sample: no measurement this cycle.
                            _ => {
                                self.out.refused_replies += 1;
                                return Ok(Reply::Missed);
                            }
                        }
                    }
                }
                Ok(None) => {}
                Err(e) => return Err(EndReason::Transport(e.to_string())),
            }
            if self.clock.now().saturating_sub(t_req) > self.reply_timeout {
                if !self.realtime {
                    // Lockstep has no deadline to keep: a silence this long is a lost
                    // peer, never a fallback that would make the trace depend on load.
                    // The closing SAFE frame follows at once: this very cycle.
                    self.out.missed_samples += 1;
                    self.outage_start.get_or_insert(k);
                    self.outage_safe_at.get_or_insert(k);
                    return Err(EndReason::PeerLost(format!(
                        "the I/O process did not answer the sample request of cycle {k} \
                         within lockstep_timeout_ms = {} ms; outputs put at the safe value {}",
                        self.prep.experiment.file.lockstep_timeout_ms, self.safe
                    )));
                }
                return Ok(Reply::Missed);
            }
            core::hint::spin_loop();
        }
    }

    /// Computes the output from the sample, or falls back when there is none. Returns the
    /// measured y (NaN when missed) and the output to send.
    fn update(
        &mut self,
        reply: &Reply,
        rs: &RefSample,
        t: f64,
        flags: &mut u32,
        exchange_ns: u64,
    ) -> (f64, f64) {
        let f = &self.prep.experiment.file;
        match reply {
            Reply::Sample(up) => {
                self.consecutive_missed = 0;
                self.outage_start = None;
                self.outage_safe_at = None;
                self.out.timing.exchange.record(exchange_ns);
                let y = up.inputs[self.channels.position];
                // Channels the peer does not have read NaN, never a zero.
                let n = (up.n_inputs as usize).min(MAX_CHANNELS);
                self.inputs = [f64::NAN; MAX_CHANNELS];
                self.inputs[..n].copy_from_slice(&up.inputs[..n]);
                // Only a channel declared as the velocity is one; controllers that
                // estimate it ignore the offer.
                if let Some(v) = self.channels.velocity {
                    self.prep.controller.velocity(up.inputs[v]);
                }
                let raw = self.prep.controller.step(&CycleInput {
                    t,
                    r: rs.r,
                    r_dot: rs.r_dot,
                    r_ddot: rs.r_ddot,
                    y,
                });
                let l = &f.limits;
                let u = if raw.is_finite() {
                    raw.clamp(l.output_min, l.output_max)
                } else {
                    self.safe
                };
                if u != raw {
                    *flags |= TELEMETRY_LIMITED;
                    self.prep.controller.applied(u);
                }
                (y, u)
            }
            Reply::Missed => {
                self.inputs = [f64::NAN; MAX_CHANNELS];
                self.out.missed_samples += 1;
                self.consecutive_missed += 1;
                *flags |= TELEMETRY_MISSED_SAMPLE;
                self.outage_start.get_or_insert(self.k);
                let u = if self.consecutive_missed >= f.peer_lost_after {
                    self.safe
                } else {
                    match f.on_missed_sample {
                        MissedSample::Hold => self.u_prev,
                        MissedSample::Safe => self.safe,
                    }
                };
                if u == self.safe {
                    self.outage_safe_at.get_or_insert(self.k);
                }
                // The controller was not stepped, so it is not told of the fallback
                // either (`Controller::applied` follows a step): its state stays frozen.
                (f64::NAN, u)
            }
        }
    }

    /// Sends the actuation of cycle `k`.
    fn write(&mut self, u: f64, t_comp: u64, frame_deadline: u64) -> Result<(), EndReason> {
        let act = Downlink::new(
            DOWNLINK_ACTUATE,
            Header::new(self.k, t_comp, frame_deadline),
            &[u],
        );
        self.port
            .send(&act)
            .map_err(|e| EndReason::Transport(e.to_string()))?;
        self.u_prev = u;
        self.out.cycles_done += 1;
        Ok(())
    }

    /// Metrics, the telemetry record and the progress atomics: a preallocated record and
    /// atomics only.
    #[allow(clippy::too_many_arguments)]
    fn record(&mut self, reply: &Reply, t: f64, r: f64, y: f64, u: f64, flags: u32, times: &Times) {
        let e = r - y;
        self.out.peak_abs_u_run = self.out.peak_abs_u_run.max(u.abs());
        if let Some(st) = &mut self.settling {
            // A missed sample (y = NaN) counts as outside the band.
            st.push(t, self.ts, e);
        }
        if matches!(reply, Reply::Sample(_)) && self.k >= self.eval_start {
            self.acc.push(e, u);
            if let Some(limit) = self.prep.experiment.file.limits.abort_error {
                if e.abs() > limit {
                    self.out.end = EndReason::ErrorLimit(format!(
                        "|e| = {:.4} exceeded limits.abort_error = {limit} at t = {t:.6} s",
                        e.abs()
                    ));
                }
            }
        }
        let rec = &mut self.rec;
        rec.header = Header::new(self.k, times.t_act, times.deadline);
        rec.t = t;
        rec.r = r;
        rec.y = y;
        rec.u = u;
        rec.e = e;
        rec.wake_latency_ns = times.wake_latency;
        rec.exchange_ns = times.exchange;
        rec.compute_ns = times.compute;
        rec.sample_to_actuation_ns = times.sample_to_actuation;
        rec.overruns = self.out.overruns;
        rec.missed_samples = self.out.missed_samples;
        rec.flags = flags;
        for (slot, src) in rec.signals.iter_mut().zip(&self.prep.signals) {
            *slot = match *src {
                SignalSource::Velocity => {
                    self.channels.velocity.map_or(f64::NAN, |v| self.inputs[v])
                }
                SignalSource::Input(i) => self.inputs[i],
                SignalSource::Controller(i) => self.prep.controller.signal(i),
            };
        }
        self.obs.record(rec);
        self.ctl
            .cycles_done
            .store(self.out.cycles_done, Ordering::Relaxed);
        self.ctl
            .missed_samples
            .store(self.out.missed_samples, Ordering::Relaxed);
        self.ctl
            .overruns
            .store(self.out.overruns, Ordering::Relaxed);
    }

    /// Whether the run goes on after this cycle.
    fn verdict(&mut self) -> bool {
        let f = &self.prep.experiment.file;
        if self.consecutive_missed >= f.peer_lost_after {
            self.out.end = EndReason::PeerLost(format!(
                "{} consecutive samples missed (from cycle {}); outputs put at the safe value {}",
                self.consecutive_missed,
                self.outage_start.unwrap_or(self.k),
                self.safe
            ));
            return false;
        }
        self.out.end == EndReason::Completed
    }

    /// Puts the outputs at the safe value; the last frame of every run, completed or not.
    fn send_safe(&mut self) {
        let safe_frame = Downlink::new(
            DOWNLINK_SAFE,
            Header::new(self.k, self.clock.now(), 0),
            &[self.safe],
        );
        let _ = self.port.send(&safe_frame);
    }

    /// The safe state, whatever happened, and the run's totals.
    fn finish(mut self) -> RunOutcome {
        let now = self.clock.now();
        let began = if self.realtime {
            self.start.saturating_sub(10 * self.period.max(100_000))
        } else {
            self.start
        };
        self.out.elapsed_ns = now.saturating_sub(began);
        self.send_safe();
        // An outage still open at the end: how many cycles it took to reach the safe
        // output (the closing safe frame counts if the fallback never got there).
        if let Some(s) = self.outage_start {
            self.out.cycles_to_safe = Some(self.outage_safe_at.unwrap_or(self.k).saturating_sub(s));
        }
        self.out.metrics = self.acc.finish();
        self.out.settling_time_s = self.settling.and_then(|s| s.settling_time());
        self.out.changes = self.prep.inbox.records();
        self.out.changes_unapplied = self.prep.inbox.pending();
        self.out
    }
}

/// The instants of one cycle that go into its record.
struct Times {
    deadline: u64,
    wake_latency: u64,
    exchange: u64,
    compute: u64,
    sample_to_actuation: u64,
    t_act: u64,
}

/// Status bits by name, for messages.
pub fn status_words(status: u32) -> String {
    const NAMES: [(u32, &str); 7] = [
        (STATUS_OUTPUTS_SAFE, "outputs safe"),
        (STATUS_OUTPUT_CLAMPED, "output clamped"),
        (STATUS_WATCHDOG_TRIPPED, "watchdog tripped"),
        (STATUS_INPUT_OUT_OF_RANGE, "input out of range"),
        (STATUS_DEVICE_FAULT, "device fault"),
        (STATUS_FRAME_REFUSED, "frame refused"),
        (STATUS_SEQUENCE_GAP, "sequence gap"),
    ];
    let words: Vec<&str> = NAMES
        .iter()
        .filter(|(bit, _)| status & bit != 0)
        .map(|(_, n)| *n)
        .collect();
    if words.is_empty() {
        "no status bits".into()
    } else {
        words.join(", ")
    }
}

#[cfg(test)]
#[path = "cycle_tests.rs"]
mod tests;
