//! The driver proper: the daemon's frames in, card operations out, with the output clamp,
//! the watchdog and fault reporting in one place for every backend. It answers exactly as
//! plant-sim does (same kinds, same status bits, same sequence checks), so the daemon
//! cannot tell them apart.
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use hil_exchange::IoHandler;
use shm_schema::*;

use crate::config::{InputMap, OutputMap};
use crate::{Backend, BackendError, MAX_CARD};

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
        };
        d.backend.write_safe()?;
        Ok(d)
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

    // Any failed card operation: count it, report it, outputs safe. The next actuation
    // from the daemon (which has been told: the sample is missing) may apply outputs
    // again; a dead card keeps failing and the daemon declares its peer lost.
    fn fault(&mut self, e: &BackendError) -> u32 {
        let bits = self.count(e);
        self.sticky |= bits;
        self.go_safe();
        if self.backend.write_safe().is_err() {
            self.stats.faults += 1;
        }
        bits
    }

    fn answer(&mut self, kind: u32, seq: u64, now_ns: u64) -> Uplink {
        let ev = self.backend.take_events();
        self.stats.faults += ev.faults;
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
        match r {
            Ok(stamp) => {
                self.in_experiment = true;
                let mut up = self.answer(UPLINK_READY, frame.header.seq, now_ns);
                up.header.t_ref_ns = stamp.sampled_ns;
                self.read_inputs(&mut up);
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
            let mut up = self.answer(UPLINK_STATUS, seq, now_ns);
            up.status |= STATUS_DEVICE_FAULT;
            return up;
        }
        if seq != self.next_actuation {
            self.sticky |= STATUS_SEQUENCE_GAP;
        }
        let n = self.n_card_in;
        match self
            .backend
            .sample(&self.card_held[..self.n_card_out], &mut self.card_in[..n])
        {
            Ok(stamp) => {
                let mut up = self.answer(UPLINK_SAMPLE, seq, now_ns);
                up.header.t_ref_ns = stamp.sampled_ns;
                self.read_inputs(&mut up);
                up
            }
            Err(e) => {
                let bits = self.fault(&e);
                let mut up = self.answer(UPLINK_STATUS, seq, now_ns);
                up.status |= bits;
                up
            }
        }
    }

    fn actuate(&mut self, frame: &Downlink) {
        if !self.in_experiment {
            self.stats.faults += 1;
            self.sticky |= STATUS_FRAME_REFUSED;
            return;
        }
        let req = frame.outputs();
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
        match self
            .backend
            .cycle(&self.card_out[..self.n_card_out], &mut self.card_in[..n])
        {
            Ok(_) => {
                self.card_held = self.card_out;
                self.outputs_live = true;
                self.sticky &= !STATUS_OUTPUTS_SAFE;
                self.actuations += 1;
                self.next_actuation = frame.header.seq + 1;
            }
            Err(e) => {
                self.fault(&e);
                self.next_actuation = frame.header.seq + 1;
            }
        }
    }
}

impl<B: Backend> IoHandler for Driver<B> {
    fn handle(&mut self, frame: &Downlink, now_ns: u64) -> Option<Uplink> {
        self.last_frame_ns = now_ns;
        self.last_seq = frame.header.seq;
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
                if let Err(e) = self.backend.write_safe() {
                    let bits = self.count(&e);
                    self.sticky |= bits;
                }
                Some(self.answer(UPLINK_STATUS, frame.header.seq, now_ns))
            }
            _ => None,
        }
    }

    fn refused(&mut self, frame: &Downlink, now_ns: u64) -> Option<Uplink> {
        self.stats.faults += 1;
        let mut up = self.answer(UPLINK_STATUS, frame.header.seq, now_ns);
        up.status |= STATUS_FRAME_REFUSED;
        Some(up)
    }

    fn idle(&mut self, now_ns: u64) -> Option<Uplink> {
        if !self.outputs_live {
            return None;
        }
        let silent = now_ns.saturating_sub(self.last_frame_ns)
            > self.settings.watchdog_cycles as u64 * self.period_ns.max(1);
        let dead = self
            .daemon_dead
            .as_ref()
            .is_some_and(|f| f.load(Ordering::Relaxed));
        if !(silent || dead) {
            return None;
        }
        self.stats.watchdog_trips += 1;
        self.stats.faults += 1;
        self.sticky |= STATUS_WATCHDOG_TRIPPED;
        self.go_safe();
        if let Err(e) = self.backend.write_safe() {
            let bits = self.count(&e);
            self.sticky |= bits;
        }
        self.in_experiment = false;
        // Unasked, so a daemon that is still there (stalled, not dead) learns why.
        Some(self.answer(UPLINK_STATUS, self.last_seq, now_ns))
    }
}

impl<B: Backend> Drop for Driver<B> {
    fn drop(&mut self) {
        // Unwinding from a panic or leaving main: the last thing a driver does.
        let _ = self.backend.write_safe();
    }
}
