//! [`DaemonPort`]: what the cycle needs from the exchange, so tests can script the peer.
use shm_schema::{Downlink, Uplink};

use crate::{DaemonLink, ExchangeError, IoHandler};

/// The daemon's view of its I/O peer: send a frame, poll for an answer. Implemented by
/// the iceoryx2 link and by [`Loopback`], so the daemon's cycle is one piece of code
/// whether its peer is another process or runs in its own thread.
pub trait DaemonPort {
    /// Sends one frame, never blocking.
    fn send(&mut self, frame: &Downlink) -> Result<(), ExchangeError>;
    /// Takes the oldest waiting answer, never blocking.
    fn try_recv(&mut self) -> Result<Option<Uplink>, ExchangeError>;
}

impl DaemonPort for DaemonLink {
    #[inline]
    fn send(&mut self, frame: &Downlink) -> Result<(), ExchangeError> {
        DaemonLink::send(self, frame)
    }

    #[inline]
    fn try_recv(&mut self) -> Result<Option<Uplink>, ExchangeError> {
        DaemonLink::try_recv(self)
    }
}

const LOOPBACK_QUEUE: usize = 16;

/// An [`IoHandler`] run in the caller's thread: what `serve` would do on the other side
/// of iceoryx2, without the process boundary. Used for the in-process reference run that
/// the cross-process lockstep run must reproduce bit for bit.
pub struct Loopback<H: IoHandler> {
    handler: H,
    queue: [Option<Uplink>; LOOPBACK_QUEUE],
    head: usize,
    len: usize,
    clock: fn() -> u64,
}

impl<H: IoHandler> Loopback<H> {
    /// Wraps `handler`; `clock` stamps frames like the I/O process's clock would.
    pub fn new(handler: H, clock: fn() -> u64) -> Self {
        Self {
            handler,
            queue: [None; LOOPBACK_QUEUE],
            head: 0,
            len: 0,
            clock,
        }
    }

    /// The wrapped handler.
    pub fn handler(&self) -> &H {
        &self.handler
    }
}

impl<H: IoHandler> DaemonPort for Loopback<H> {
    fn send(&mut self, frame: &Downlink) -> Result<(), ExchangeError> {
        let now = (self.clock)();
        let answer = match frame.validate() {
            Ok(()) => self.handler.handle(frame, now),
            Err(_) => self.handler.refused(frame, now),
        };
        if let Some(up) = answer {
            // A full queue loses its oldest answer, as the iceoryx2 queue would.
            let tail = (self.head + self.len) % LOOPBACK_QUEUE;
            self.queue[tail] = Some(up);
            if self.len == LOOPBACK_QUEUE {
                self.head = (self.head + 1) % LOOPBACK_QUEUE;
            } else {
                self.len += 1;
            }
        }
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<Uplink>, ExchangeError> {
        if self.len == 0 {
            return Ok(None);
        }
        let up = self.queue[self.head].take();
        self.head = (self.head + 1) % LOOPBACK_QUEUE;
        self.len -= 1;
        Ok(up)
    }
}
