//! The serial backend: a microcontroller board on a UART or USB-CDC line speaking the
//! protocol of [`crate::protocol`]. The port is opened and put in raw mode by the
//! `serialport` crate; in the loop the driver talks to the file descriptor with
//! `write`/`ppoll`/`read` directly, because those neither allocate nor round the reply
//! budget to whole milliseconds. One command, one reply, no retransmission: a reply that
//! is late, corrupt or missing is a missed sample.
//!
//! The descriptor is non-blocking and every write and read waits in `ppoll` with a time
//! budget, so no call can hang on a board that stopped reading (a full line would
//! otherwise block `write` for good, and with it SIGTERM). After any fault the line is
//! resynchronised before the next command: stale bytes are read and thrown away, the
//! decoder is reset and a lone delimiter ends whatever partial frame the board holds;
//! the next good reply makes the line healthy again.
use std::os::fd::{AsRawFd, RawFd};

use shm_schema::{STATUS_OUTPUT_CLAMPED, STATUS_WATCHDOG_TRIPPED};

use crate::protocol::*;
use crate::{Backend, BackendError, BackendEvents, ChannelCounts, CycleStamp};

/// What the serial backend needs to know.
#[derive(Clone, Debug, PartialEq)]
pub struct SerialSettings {
    /// Device path, e.g. `/dev/ttyACM0`.
    pub device: String,
    /// Line rate, baud (USB-CDC ignores it).
    pub baud: u32,
    /// How long to wait for a reply in the loop, µs.
    pub reply_timeout_us: u64,
    /// How long to wait for the reply to CONFIGURE (outside the loop), ms.
    pub configure_timeout_ms: u64,
    /// The board's own watchdog, ms (0: off): it drives its outputs safe when no command
    /// arrives for this long, which covers a driver that dies.
    pub board_watchdog_ms: u16,
    /// Safe value of every board output, volts at the connector.
    pub safe_volts: Vec<f64>,
    /// Inputs on the board.
    pub inputs: usize,
}

/// Counters of the line, for the exit report.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SerialStats {
    /// Commands sent.
    pub commands: u64,
    /// Replies that did not come within the budget.
    pub timeouts: u64,
    /// Frames refused (framing, CRC, layout).
    pub bad_frames: u64,
    /// Valid replies to an earlier command (late or duplicated), discarded.
    pub stale: u64,
    /// Device errors (vanished port).
    pub device_errors: u64,
}

/// A board on a serial line.
pub struct SerialBackend {
    settings: SerialSettings,
    name: String,
    port: Option<serialport::TTYPort>,
    fd: RawFd,
    seq: u32,
    decoder: FrameDecoder,
    healthy: bool,
    // A fault happened since the last good reply: resynchronise before the next command.
    resync: bool,
    safe_uv: [i32; MAX_WIRE_CHANNELS],
    events: BackendEvents,
    stats: SerialStats,
    period_ns: u64,
    seed: u64,
    // The sample that answers BEGIN is outside the loop: it gets the CONFIGURE budget.
    generous_next: bool,
    // When the current command's budget started, ns.
    sent_at: u64,
}

impl SerialBackend {
    /// Opens `settings.device` and configures the board (outputs safe).
    pub fn open(settings: SerialSettings) -> Result<Self, BackendError> {
        let outputs = settings.safe_volts.len();
        if outputs > MAX_WIRE_CHANNELS || settings.inputs > MAX_WIRE_CHANNELS {
            return Err(BackendError::Open {
                device: settings.device.clone(),
                reason: format!("at most {MAX_WIRE_CHANNELS} channels per direction"),
            });
        }
        let mut safe_uv = [0; MAX_WIRE_CHANNELS];
        for (d, &v) in safe_uv.iter_mut().zip(&settings.safe_volts) {
            *d = volts_to_uv(v);
        }
        let mut b = Self {
            name: format!("serial:{}", settings.device),
            settings,
            port: None,
            fd: -1,
            seq: 0,
            decoder: FrameDecoder::new(),
            healthy: false,
            resync: false,
            safe_uv,
            events: BackendEvents::default(),
            stats: SerialStats::default(),
            period_ns: 1_000_000,
            seed: 0,
            generous_next: false,
            sent_at: 0,
        };
        b.reopen()?;
        b.configure()?;
        Ok(b)
    }

    /// The line's counters.
    pub fn stats(&self) -> SerialStats {
        self.stats
    }

    /// Whether the last command got its reply (the line is in step with the board).
    pub fn healthy(&self) -> bool {
        self.healthy
    }

    fn reopen(&mut self) -> Result<(), BackendError> {
        let dev = &self.settings.device;
        let port = serialport::new(dev, self.settings.baud)
            .timeout(std::time::Duration::from_millis(10))
            .open_native()
            .map_err(|e| BackendError::Open {
                device: dev.clone(),
                reason: e.to_string(),
            })?;
        let fd = port.as_raw_fd();
        // SAFETY: fcntl on a descriptor we own; failure is reported, nothing is changed.
        let nonblocking = unsafe {
            let flags = libc::fcntl(fd, libc::F_GETFL);
            flags >= 0 && libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) == 0
        };
        if !nonblocking {
            return Err(BackendError::Open {
                device: dev.clone(),
                reason: format!(
                    "cannot make the descriptor non-blocking: {}",
                    std::io::Error::last_os_error()
                ),
            });
        }
        self.fd = fd;
        self.port = Some(port);
        self.decoder.reset();
        self.drain();
        Ok(())
    }

    // After a fault: whatever the line holds belongs to earlier commands, a partial
    // frame in the decoder will never be completed, and the board may hold a partial
    // command of ours (a write cut short by its budget). The delimiter sent with the
    // next command ends that on the board's side.
    fn resynchronise(&mut self) {
        self.drain();
        self.decoder.reset();
    }

    // Throws away whatever the line holds (replies to a previous driver's commands).
    fn drain(&mut self) {
        let mut buf = [0u8; 256];
        // Bounded: a board that floods the line must not keep the driver here.
        for _ in 0..64 {
            if self.wait(libc::POLLIN, 0) != Ready::Yes {
                break;
            }
            // SAFETY: fd is open while `port` is Some; buf is valid for its length.
            let n = unsafe { libc::read(self.fd, buf.as_mut_ptr().cast(), buf.len()) };
            if n <= 0 {
                break;
            }
        }
    }

    fn configure(&mut self) -> Result<(), BackendError> {
        let mut cmd = self.command(CMD_CONFIGURE);
        cmd.period_ns = self.period_ns.min(u32::MAX as u64) as u32;
        cmd.watchdog_ms = self.settings.board_watchdog_ms;
        cmd.seed = self.seed;
        cmd.outputs = self.safe_uv;
        let budget = self.settings.configure_timeout_ms * 1000;
        self.transact(&cmd, budget).map(|_| ())
    }

    fn command(&mut self, kind: u8) -> Command {
        self.seq = self.seq.wrapping_add(1);
        Command::new(
            kind,
            self.seq,
            self.settings.safe_volts.len() as u8,
            self.settings.inputs as u8,
        )
    }

    fn lost(&mut self, what: &'static str) -> BackendError {
        self.stats.device_errors += 1;
        self.port = None;
        self.fd = -1;
        self.fault_seen();
        BackendError::Gone(what)
    }

    /// Writes `cmd`, waiting for room on the line until `deadline_ns` at most.
    fn send(&mut self, cmd: &Command, deadline_ns: u64) -> Result<(), BackendError> {
        if self.port.is_none() {
            return Err(BackendError::Gone(
                "the port was closed after an earlier failure",
            ));
        }
        let mut frame = [0u8; MAX_WIRE];
        let len = encode_command(cmd, &mut frame);
        let mut wire = [0u8; MAX_WIRE + 1];
        // After a fault, a leading delimiter ends any partial command the board holds
        // (an empty frame, which it skips).
        let lead = usize::from(core::mem::take(&mut self.resync));
        if lead == 1 {
            self.resynchronise();
        }
        wire[lead..lead + len].copy_from_slice(&frame[..len]);
        let n = lead + len;
        let mut at = 0;
        while at < n {
            // SAFETY: fd is open while `port` is Some; the slice is valid.
            let w = unsafe { libc::write(self.fd, wire[at..n].as_ptr().cast(), n - at) };
            if w >= 0 {
                at += w as usize;
                continue;
            }
            match std::io::Error::last_os_error().kind() {
                std::io::ErrorKind::Interrupted => {}
                std::io::ErrorKind::WouldBlock => {
                    let now = hil_rt::monotonic_ns();
                    if now >= deadline_ns {
                        // The board stopped reading. What went out may be half a
                        // command: resynchronise before the next one.
                        self.stats.timeouts += 1;
                        self.fault_seen();
                        return Err(BackendError::Timeout {
                            budget_us: (deadline_ns - self.sent_at) / 1000,
                        });
                    }
                    if self.wait(libc::POLLOUT, deadline_ns - now) == Ready::Gone {
                        return Err(self.lost("hung up (board unplugged?)"));
                    }
                }
                _ => return Err(self.lost("write failed")),
            }
        }
        self.stats.commands += 1;
        Ok(())
    }

    fn fault_seen(&mut self) {
        self.healthy = false;
        self.resync = true;
    }

    // One ppoll for `events`; a signal (EINTR) is an early "not yet": every caller
    // re-checks its deadline, so a signal never extends a wait and never hangs one.
    fn wait(&self, events: libc::c_short, budget_ns: u64) -> Ready {
        let mut pfd = libc::pollfd {
            fd: self.fd,
            events,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: (budget_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (budget_ns % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
        let r = unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
        if r <= 0 {
            return Ready::No;
        }
        if pfd.revents & events != 0 {
            Ready::Yes
        } else if pfd.revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0 {
            Ready::Gone
        } else {
            Ready::No
        }
    }

    /// Sends `cmd` and waits up to `budget_us` for its reply.
    fn transact(&mut self, cmd: &Command, budget_us: u64) -> Result<Reply, BackendError> {
        let t0 = hil_rt::monotonic_ns();
        self.sent_at = t0;
        // One budget for writing and reading: a line that takes no bytes costs no more
        // than one that returns none.
        let deadline = t0 + budget_us * 1000;
        self.send(cmd, deadline)?;
        let mut buf = [0u8; 128];
        let mut found: Option<Reply> = None;
        let mut refused: Option<DecodeError> = None;
        loop {
            let now = hil_rt::monotonic_ns();
            if now >= deadline {
                self.stats.timeouts += 1;
                // Its rest may never come; the next reply must not be glued to it.
                self.decoder.reset();
                self.fault_seen();
                return Err(BackendError::Timeout { budget_us });
            }
            match self.wait(libc::POLLIN, deadline - now) {
                Ready::No => continue,
                Ready::Gone => return Err(self.lost("hung up (board unplugged?)")),
                Ready::Yes => {}
            }
            // SAFETY: fd is open while `port` is Some; buf is valid for its length.
            let n = unsafe { libc::read(self.fd, buf.as_mut_ptr().cast(), buf.len()) };
            if n == 0 {
                return Err(self.lost("end of file"));
            }
            if n < 0 {
                let e = std::io::Error::last_os_error();
                match e.kind() {
                    std::io::ErrorKind::Interrupted | std::io::ErrorKind::WouldBlock => continue,
                    _ => return Err(self.lost("read failed")),
                }
            }
            // The whole chunk is consumed, so a duplicate that arrived with the reply is
            // counted now rather than confusing the next command.
            for &b in &buf[..n as usize] {
                match self.decoder.push(b) {
                    None => {}
                    Some(Ok(payload)) => match Reply::parse(payload) {
                        Ok(r) if r.seq == cmd.seq && r.kind == cmd.kind | REPLY_BIT => {
                            if found.is_some() {
                                self.stats.stale += 1;
                                self.events.faults += 1;
                            } else {
                                found = Some(r);
                            }
                        }
                        Ok(_) => {
                            self.stats.stale += 1;
                            self.events.faults += 1;
                        }
                        Err(e) => {
                            self.stats.bad_frames += 1;
                            refused.get_or_insert(e);
                        }
                    },
                    Some(Err(e)) => {
                        self.stats.bad_frames += 1;
                        refused.get_or_insert(e);
                    }
                }
            }
            if let Some(r) = found {
                self.healthy = true;
                self.resync = false;
                self.note_status(r.status);
                if r.status & (BOARD_REFUSED | BOARD_NOT_CONFIGURED) != 0 {
                    return Err(BackendError::Refused { status: r.status });
                }
                return Ok(r);
            }
            // With one command outstanding a broken frame is almost surely its reply,
            // which will not come again: give up now rather than at the budget's end.
            if let Some(e) = refused {
                self.fault_seen();
                return Err(BackendError::Frame(e));
            }
        }
    }

    fn note_status(&mut self, status: u16) {
        if status & BOARD_OUTPUT_CLAMPED != 0 {
            self.events.status |= STATUS_OUTPUT_CLAMPED;
        }
        if status & BOARD_WATCHDOG != 0 {
            self.events.status |= STATUS_WATCHDOG_TRIPPED;
            self.events.faults += 1;
        }
        if status & BOARD_RX_ERROR != 0 {
            self.events.faults += 1;
        }
    }

    fn exchange(
        &mut self,
        apply: Option<&[f64]>,
        inputs: &mut [f64],
    ) -> Result<CycleStamp, BackendError> {
        let mut cmd = self.command(CMD_EXCHANGE);
        if let Some(out) = apply {
            cmd.flags = FLAG_APPLY;
            for (d, &v) in cmd.outputs.iter_mut().zip(out) {
                *d = volts_to_uv(v);
            }
        }
        let budget = if core::mem::take(&mut self.generous_next) {
            self.settings.configure_timeout_ms * 1000
        } else {
            self.settings.reply_timeout_us
        };
        let r = self.transact(&cmd, budget)?;
        let sampled_ns = hil_rt::monotonic_ns();
        if (r.n_in as usize) < inputs.len() {
            return Err(BackendError::Frame(DecodeError::Channels(r.n_in)));
        }
        for (channel, (d, &s)) in inputs.iter_mut().zip(&r.inputs).enumerate() {
            *d = uv_to_volts(s).ok_or(BackendError::OutOfRange { channel })?;
        }
        Ok(CycleStamp {
            sampled_ns,
            card_cycle: r.cycle as u64,
        })
    }
}

#[derive(PartialEq, Eq)]
enum Ready {
    Yes,
    No,
    Gone,
}

impl Backend for SerialBackend {
    fn name(&self) -> &str {
        &self.name
    }

    fn channels(&self) -> ChannelCounts {
        ChannelCounts {
            outputs: self.settings.safe_volts.len(),
            inputs: self.settings.inputs,
        }
    }

    fn cycle(&mut self, outputs: &[f64], inputs: &mut [f64]) -> Result<CycleStamp, BackendError> {
        self.exchange(Some(outputs), inputs)
    }

    fn sample(&mut self, _held: &[f64], inputs: &mut [f64]) -> Result<CycleStamp, BackendError> {
        self.exchange(None, inputs)
    }

    fn write_safe(&mut self) -> Result<(), BackendError> {
        // Outside the loop (start, exit, end of a run, idle heartbeats, a watchdog): the
        // board confirms, and reading its reply is what brings a faulted line back in
        // step. A command sent without reading its reply would leave the reply on the
        // line, and a line nobody reads fills up until the board stops reading too.
        let cmd = self.command(CMD_SAFE);
        let budget = self.settings.configure_timeout_ms * 1000;
        self.transact(&cmd, budget).map(|_| ())
    }

    fn begin(&mut self, period_ns: u64, seed: u64) -> Result<(), BackendError> {
        self.period_ns = period_ns;
        self.seed = seed;
        if self.port.is_none() {
            self.reopen()?;
        } else {
            self.resynchronise();
        }
        self.configure()?;
        self.generous_next = true;
        Ok(())
    }

    fn take_events(&mut self) -> BackendEvents {
        core::mem::take(&mut self.events)
    }
}
