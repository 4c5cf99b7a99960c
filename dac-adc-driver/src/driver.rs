//! The driver proper: the daemon's frames in, card operations out, with the output clamp,
//! the watchdog and fault reporting in one place for every backend. It answers exactly as
//! plant-sim does (same kinds, same status bits, same sequence checks), so the daemon
//! cannot tell them apart.
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use hil_exchange::IoHandler;
use shm_schema::*;

use crate::config::{InputMap, OutputMap};
use crate::faultlog::{FaultCounters, FaultKind};
use crate::{Backend, BackendError, MAX_CARD};

/// While the card keeps failing, the outputs are safe and the daemon has been quiet this
/// long, the card is tried this often (a SAFE command, which also brings a faulted serial
/// line back in step), so a dead card is noticed and a recovered one is seen without the
/// daemon's frames. The quiet time keeps the probe out of a running loop.
const PROBE_EVERY_NS: u64 = 250_000_000;

/// Counters of a driver's life, for the exit report.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DriverStats {
    /// Faults counted (reported to the daemon in `Uplink::faults`).
    pub faults: u64,
    /// Watchdog trips (no command in time, or the daemon's node dead).
    pub watchdog_trips: u64,
    /// Outputs clamped.
    pub clamped: u64,
    /// Backend errors by kind: timeouts, protocol, device, out of range, open.
    pub timeouts: u64,
    /// See [`DriverStats::timeouts`].
    pub protocol: u64,
    /// See [`DriverStats::timeouts`].
    pub device: u64,
    /// See [`DriverStats::timeouts`].
    pub out_of_range: u64,
}

/// What the driver needs besides the backend.
#[derive(Clone, Debug)]
pub struct DriverSettings {
    /// Daemon output i → card (clamp range and safe value in daemon units).
    pub outputs: Vec<OutputMap>,
    /// Card → daemon input i.
    pub inputs: Vec<InputMap>,
    /// Outputs safe after this many periods without a frame.
    pub watchdog_cycles: u32,
    /// Give up when every card operation failed for this long, ms (0: never): the
    /// driver then stops serving, so its service manager can restart it.
    pub device_dead_after_ms: u64,
}

/// Why the driver stopped serving by itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GaveUp {
    /// How long every card operation had failed, ns.
    pub failing_for_ns: u64,
    /// The last failure.
    pub last: FaultKind,
    /// Its detail (see [`FaultKind::describe`]).
    pub detail: u64,
}

impl std::fmt::Display for GaveUp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "every operation on the card failed for {:.1} s (last: {}); giving up so that \
             the service manager restarts the driver",
            self.failing_for_ns as f64 * 1e-9,
            self.last.describe(self.detail)
        )
    }
}

/// An [`IoHandler`] over one [`Backend`].
pub struct Driver<B: Backend> {
    settings: DriverSettings,
    backend: B,
    source: String,
    daemon_dead: Option<Arc<AtomicBool>>,
    // Card-side buffers, preallocated: channel-indexed volts.
    card_out: [f64; MAX_CARD],
    card_held: [f64; MAX_CARD],
    card_safe: [f64; MAX_CARD],
    card_in: [f64; MAX_CARD],
    n_card_out: usize,
    n_card_in: usize,
    applied: [f64; MAX_CHANNELS],
    outputs_live: bool,
    in_experiment: bool,
    period_ns: u64,
    last_frame_ns: u64,
    last_seq: u64,
    next_actuation: u64,
    actuations: u64,
    sticky: u32,
    stats: DriverStats,
    log: Arc<FaultCounters>,
    now_ns: u64,
    // Since when every card operation has failed (None: the last one worked).
    failing_since: Option<u64>,
    last_failure: (FaultKind, u64),
    last_probe_ns: u64,
    gave_up: Option<GaveUp>,
    stop_on_give_up: Option<&'static AtomicBool>,
}

impl<B: Backend> Driver<B> {
    /// A driver over `backend`; writes the safe values at once.
    pub fn new(settings: DriverSettings, backend: B) -> Result<Self, BackendError> {
        let ch = backend.channels();
        let need_out = settings
            .outputs
            .iter()
            .map(|m| m.channel + 1)
            .max()
            .unwrap_or(0);
        let need_in = settings
            .inputs
            .iter()
            .map(|m| m.channel + 1)
            .max()
            .unwrap_or(0);
        if need_out > ch.outputs
            || need_in > ch.inputs
            || ch.outputs > MAX_CARD
            || ch.inputs > MAX_CARD
        {
            return Err(BackendError::Open {
                device: backend.name().to_owned(),
                reason: format!(
                    "the channel map needs {need_out} outputs and {need_in} inputs, the card has {} and {} (at most {MAX_CARD})",
                    ch.outputs, ch.inputs
                ),
            });
        }
        let mut card_safe = [0.0; MAX_CARD];
        let mut applied = [0.0; MAX_CHANNELS];
        for (i, m) in settings.outputs.iter().enumerate() {
            card_safe[m.channel] = m.volts(m.safe);
            applied[i] = m.safe;
        }
        let source = backend.name().chars().take(32).collect();
        let mut d = Self {
            settings,
            backend,
            source,
            daemon_dead: None,
            card_out: card_safe,
            card_held: card_safe,
            card_safe,
            card_in: [0.0; MAX_CARD],
            n_card_out: ch.outputs,
            n_card_in: ch.inputs,
            applied,
            outputs_live: false,
            in_experiment: false,
            period_ns: 0,
            last_frame_ns: 0,
            last_seq: 0,
            next_actuation: 0,
            actuations: 0,
            sticky: STATUS_OUTPUTS_SAFE,
            stats: DriverStats::default(),
            log: Arc::new(FaultCounters::default()),
            now_ns: 0,
            failing_since: None,
            last_failure: (FaultKind::DeviceLost, 0),
            last_probe_ns: 0,
            gave_up: None,
            stop_on_give_up: None,
        };
        d.backend.write_safe()?;
        Ok(d)
    }

    /// The fault counters the loop writes, for a [`crate::FaultLogger`].
    pub fn fault_counters(&self) -> Arc<FaultCounters> {
        self.log.clone()
    }

    /// Sets `stop` when the driver gives up on a dead card (see
    /// [`DriverSettings::device_dead_after_ms`]), so its serving loop ends.
    pub fn stop_on_give_up(&mut self, stop: &'static AtomicBool) {
        self.stop_on_give_up = Some(stop);
    }

    /// Why the driver gave up, if it did.
    pub fn gave_up(&self) -> Option<GaveUp> {
        self.gave_up
    }

    // Every card operation's result passes here: the dead-card clock.
    fn track<T>(&mut self, r: Result<T, BackendError>) -> Result<T, BackendError> {
        match &r {
            Ok(_) => self.failing_since = None,
            // A reading out of range comes from a working card.
            Err(BackendError::OutOfRange { .. }) => {}
            Err(e) => {
                self.failing_since.get_or_insert(self.now_ns);
                self.last_failure = kind_of(e);
            }
        }
        r
    }

    /// Trips the watchdog whenever `flag` is set (the daemon's node was seen dead).
    pub fn watch_daemon(&mut self, flag: Arc<AtomicBool>) {
        self.daemon_dead = Some(flag);
    }

    /// The counters.
    pub fn stats(&self) -> DriverStats {
        self.stats
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// Whether the outputs are at their safe values.
    pub fn outputs_safe(&self) -> bool {
        !self.outputs_live
    }

    /// Drives the outputs safe (exit, signal). Errors are counted and returned.
    pub fn make_safe(&mut self) -> Result<(), BackendError> {
        self.go_safe();
        let r = self.backend.write_safe();
        let r = self.track(r);
        if let Err(e) = &r {
            self.count(e);
        }
        r
    }

    fn go_safe(&mut self) {
        self.outputs_live = false;
        self.card_held = self.card_safe;
        for (i, m) in self.settings.outputs.iter().enumerate() {
            self.applied[i] = m.safe;
        }
        self.sticky |= STATUS_OUTPUTS_SAFE;
    }

    fn count(&mut self, e: &BackendError) -> u32 {
        self.stats.faults += 1;
        let (kind, detail) = kind_of(e);
        self.log.note(kind, detail);
        match e {
            BackendError::Timeout { .. } => {
                self.stats.timeouts += 1;
                STATUS_DEVICE_FAULT
            }
            BackendError::Protocol(_) | BackendError::Frame(_) | BackendError::Refused { .. } => {
                self.stats.protocol += 1;
                STATUS_DEVICE_FAULT
            }
            BackendError::OutOfRange { .. } => {
                self.stats.out_of_range += 1;
                STATUS_INPUT_OUT_OF_RANGE
            }
            BackendError::Device(_) | BackendError::Gone(_) | BackendError::Open { .. } => {
                self.stats.device += 1;
                STATUS_DEVICE_FAULT
            }
        }
    }

    // A failed card operation outside the loop (BEGIN): count it, report it, outputs
    // safe.
    fn fault(&mut self, e: &BackendError) -> u32 {
        let bits = self.count(e);
        self.sticky |= bits;
        self.go_safe();
        let r = self.backend.write_safe();
        if let Err(e) = self.track(r) {
            self.count(&e);
        }
        bits
    }

    // A failed exchange inside the loop: a missed cycle. Counted and reported, and the
    // outputs hold what the card last confirmed: the daemon, told that the sample is
    // missing, decides what comes next (hold, its safe value, or the end of the run with
    // a SAFE frame), and the watchdogs (ours, the board's) cover a daemon that stops.
    // Going safe here would turn every missed sample into a step to the safe value and
    // back under "hold".
    fn miss(&mut self, e: &BackendError) -> u32 {
        let bits = self.count(e);
        self.sticky |= bits;
        bits
    }

    fn answer(&mut self, kind: u32, seq: u64, now_ns: u64) -> Uplink {
        let ev = self.backend.take_events();
        self.stats.faults += ev.faults;
        if ev.faults != 0 {
            self.log.note(FaultKind::CardEvent, ev.status as u64);
        }
        self.sticky |= ev.status;
        let mut up = Uplink::new(kind, Header::new(seq, now_ns, now_ns));
        up.status = self.sticky;
        if self.outputs_live {
            up.status &= !STATUS_OUTPUTS_SAFE;
        }
        // Events are reported once; the safe bit describes the present.
        self.sticky &= STATUS_OUTPUTS_SAFE;
        up.actuations = self.actuations;
        up.faults = self.stats.faults;
        up.set_outputs_applied(&self.applied[..self.settings.outputs.len()]);
        up.set_source(&self.source);
        up
    }

    fn read_inputs(&mut self, up: &mut Uplink) {
        let mut y = [0.0; MAX_CHANNELS];
        for (i, m) in self.settings.inputs.iter().enumerate() {
            y[i] = m.um(self.card_in[m.channel]);
        }
        up.set_inputs(&y[..self.settings.inputs.len()]);
    }

    fn begin(&mut self, frame: &Downlink, now_ns: u64) -> Uplink {
        self.period_ns = frame.period_ns;
        self.actuations = 0;
        self.next_actuation = 0;
        self.go_safe();
        self.in_experiment = false;
        let r = self
            .backend
            .begin(frame.period_ns, frame.seed)
            .and_then(|()| self.backend.write_safe())
            .and_then(|()| {
                let n = self.n_card_in;
                self.backend
                    .sample(&self.card_held[..self.n_card_out], &mut self.card_in[..n])
            });
        match self.track(r) {
            Ok(stamp) => {
                self.in_experiment = true;
                let mut up = self.answer(UPLINK_READY, frame.header.seq, now_ns);
                up.header.t_ref_ns = stamp.sampled_ns;
                self.read_inputs(&mut up);
                let mut ins = [ChannelInfo::default(); MAX_CHANNELS];
                let mut outs = [ChannelInfo::default(); MAX_CHANNELS];
                let (ni, no) = (self.settings.inputs.len(), self.settings.outputs.len());
                for (d, m) in ins.iter_mut().zip(&self.settings.inputs) {
                    *d = m.info;
                }
                for (d, m) in outs.iter_mut().zip(&self.settings.outputs) {
                    *d = m.info;
                }
                up.declare(&ins[..ni], &outs[..no]);
                up
            }
            Err(e) => {
                self.fault(&e);
                let mut up = self.answer(UPLINK_STATUS, frame.header.seq, now_ns);
                up.status |= STATUS_DEVICE_FAULT;
                up
            }
        }
    }

    fn sample(&mut self, frame: &Downlink, now_ns: u64) -> Uplink {
        let seq = frame.header.seq;
        if !self.in_experiment {
            self.stats.faults += 1;
            self.log.note(FaultKind::DaemonFrame, 0);
            let mut up = self.answer(UPLINK_STATUS, seq, now_ns);
            up.status |= STATUS_DEVICE_FAULT;
            return up;
        }
        if seq != self.next_actuation {
            self.sticky |= STATUS_SEQUENCE_GAP;
        }
        let n = self.n_card_in;
        let r = self
            .backend
            .sample(&self.card_held[..self.n_card_out], &mut self.card_in[..n]);
        match self.track(r) {
            Ok(stamp) => {
                let mut up = self.answer(UPLINK_SAMPLE, seq, now_ns);
                up.header.t_ref_ns = stamp.sampled_ns;
                self.read_inputs(&mut up);
                up
            }
            Err(e) => {
                let bits = self.miss(&e);
                let mut up = self.answer(UPLINK_STATUS, seq, now_ns);
                up.status |= bits;
                up
            }
        }
    }

    fn actuate(&mut self, frame: &Downlink) {
        if !self.in_experiment {
            self.stats.faults += 1;
            self.log.note(FaultKind::DaemonFrame, 0);
            self.sticky |= STATUS_FRAME_REFUSED;
            return;
        }
        let req = frame.outputs();
        let confirmed = self.applied;
        let mut clamped = false;
        self.card_out = self.card_safe;
        for (i, m) in self.settings.outputs.iter().enumerate() {
            // A missing channel in the frame holds the applied value.
            let want = req.get(i).copied().unwrap_or(self.applied[i]);
            let u = want.clamp(m.min, m.max);
            clamped |= u != want;
            self.applied[i] = u;
            self.card_out[m.channel] = m.volts(u);
        }
        if clamped {
            self.stats.clamped += 1;
            self.sticky |= STATUS_OUTPUT_CLAMPED;
        }
        let n = self.n_card_in;
        let r = self
            .backend
            .cycle(&self.card_out[..self.n_card_out], &mut self.card_in[..n]);
        match self.track(r) {
            Ok(_) => {
                self.card_held = self.card_out;
                self.outputs_live = true;
                self.sticky &= !STATUS_OUTPUTS_SAFE;
                self.actuations += 1;
                self.next_actuation = frame.header.seq + 1;
            }
            Err(e) => {
                // What the card holds is the last confirmed output (or, if the command
                // got through unanswered, this one): report the confirmed one.
                self.applied = confirmed;
                self.miss(&e);
                self.next_actuation = frame.header.seq + 1;
            }
        }
    }
}

impl<B: Backend> IoHandler for Driver<B> {
    fn handle(&mut self, frame: &Downlink, now_ns: u64) -> Option<Uplink> {
        self.now_ns = now_ns;
        self.last_frame_ns = now_ns;
        self.last_seq = frame.header.seq;
        let answer = self.handle_frame(frame, now_ns);
        self.give_up_if_dead(now_ns);
        answer
    }

    fn refused(&mut self, frame: &Downlink, now_ns: u64) -> Option<Uplink> {
        self.stats.faults += 1;
        self.log.note(FaultKind::DaemonFrame, 0);
        let mut up = self.answer(UPLINK_STATUS, frame.header.seq, now_ns);
        up.status |= STATUS_FRAME_REFUSED;
        Some(up)
    }

    fn idle(&mut self, now_ns: u64) -> Option<Uplink> {
        self.now_ns = now_ns;
        if !self.outputs_live {
            self.check_card(now_ns);
            return None;
        }
        let silent = now_ns.saturating_sub(self.last_frame_ns)
            > self.settings.watchdog_cycles as u64 * self.period_ns.max(1);
        // The watcher may report the death of a daemon that a new one has replaced:
        // under load its listing can lag the new daemon's BEGIN. A daemon that is dead
        // has also stopped sending, so the flag counts only after a silence of its own.
        let quiet = now_ns.saturating_sub(self.last_frame_ns) > (2 * self.period_ns).max(1_000_000);
        let dead = quiet
            && self
                .daemon_dead
                .as_ref()
                .is_some_and(|f| f.load(Ordering::Relaxed));
        if !(silent || dead) {
            self.check_card(now_ns);
            return None;
        }
        self.stats.watchdog_trips += 1;
        self.stats.faults += 1;
        self.log
            .note(FaultKind::Watchdog, u64::from(dead && !silent));
        self.sticky |= STATUS_WATCHDOG_TRIPPED;
        self.go_safe();
        let r = self.backend.write_safe();
        if let Err(e) = self.track(r) {
            let bits = self.count(&e);
            self.sticky |= bits;
        }
        self.in_experiment = false;
        // Unasked, so a daemon that is still there (stalled, not dead) learns why.
        Some(self.answer(UPLINK_STATUS, self.last_seq, now_ns))
    }
}

impl<B: Backend> Driver<B> {
    fn handle_frame(&mut self, frame: &Downlink, now_ns: u64) -> Option<Uplink> {
        match frame.kind {
            DOWNLINK_BEGIN => Some(self.begin(frame, now_ns)),
            DOWNLINK_SAMPLE => Some(self.sample(frame, now_ns)),
            DOWNLINK_ACTUATE => {
                self.actuate(frame);
                None
            }
            DOWNLINK_SAFE => {
                // The daemon's safe value is its business; ours is the configured one,
                // which the daemon's must not be able to override.
                self.go_safe();
                let r = self.backend.write_safe();
                if let Err(e) = self.track(r) {
                    let bits = self.count(&e);
                    self.sticky |= bits;
                }
                Some(self.answer(UPLINK_STATUS, frame.header.seq, now_ns))
            }
            _ => None,
        }
    }

    // After every frame and between frames: a card that has failed every operation for
    // the configured time is given up on. Checked after frames too, because a daemon
    // whose heartbeats come faster than a dead card's budgets leaves no idle moment.
    fn give_up_if_dead(&mut self, now_ns: u64) {
        let Some(since) = self.failing_since else {
            return;
        };
        let limit = self.settings.device_dead_after_ms.saturating_mul(1_000_000);
        if self.gave_up.is_some() || limit == 0 || now_ns.saturating_sub(since) < limit {
            return;
        }
        self.gave_up = Some(GaveUp {
            failing_for_ns: now_ns - since,
            last: self.last_failure.0,
            detail: self.last_failure.1,
        });
        if let Some(stop) = self.stop_on_give_up {
            stop.store(true, Ordering::SeqCst);
        }
    }

    // Between frames: a failing card is probed while the outputs are safe and the
    // daemon is quiet, and given up on once it has failed for the configured time.
    fn check_card(&mut self, now_ns: u64) {
        if self.failing_since.is_none() {
            return;
        }
        self.give_up_if_dead(now_ns);
        if self.gave_up.is_some() {
            return;
        }
        let quiet = now_ns.saturating_sub(self.last_frame_ns) >= PROBE_EVERY_NS;
        if !self.outputs_live
            && quiet
            && now_ns.saturating_sub(self.last_probe_ns) >= PROBE_EVERY_NS
        {
            self.last_probe_ns = now_ns;
            let r = self.backend.write_safe();
            if let Err(e) = self.track(r) {
                self.count(&e);
            }
        }
    }
}

fn kind_of(e: &BackendError) -> (FaultKind, u64) {
    match e {
        BackendError::Timeout { budget_us } => (FaultKind::NoReply, *budget_us),
        BackendError::Protocol(_) | BackendError::Frame(_) => (FaultKind::BadReply, 0),
        BackendError::Refused { status } => (FaultKind::Refused, *status as u64),
        BackendError::OutOfRange { channel } => (FaultKind::InputOutOfRange, *channel as u64),
        BackendError::Device(_) | BackendError::Gone(_) | BackendError::Open { .. } => {
            (FaultKind::DeviceLost, 0)
        }
    }
}

impl<B: Backend> Drop for Driver<B> {
    fn drop(&mut self) {
        // Unwinding from a panic or leaving main: the last thing a driver does.
        let _ = self.backend.write_safe();
    }
}
