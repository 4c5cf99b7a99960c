//! Faults logged as they happen, in words, at most one line per second per kind.
//!
//! The driver's loop is the I/O path of the daemon's cycle: a fault is noted there with
//! two relaxed atomic operations on counters allocated before the loop, and a thread of
//! its own (at SCHED_OTHER) turns the counters into log lines. Writing to stderr from the
//! loop could block on a full pipe or journal for as long as the reader likes, which is
//! exactly when faults come in bursts; logging "between exchanges when the budget allows"
//! would need the loop to know its budget, which it does not in lockstep. The cost is
//! that a line appears up to one poll interval after the fault.
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// What went wrong, for the log.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(usize)]
pub enum FaultKind {
    /// No reply within the budget (detail: the budget, µs).
    NoReply = 0,
    /// A reply that could not be read (framing, CRC, layout).
    BadReply,
    /// The card refused a command (detail: its status word).
    Refused,
    /// The device failed or went away.
    DeviceLost,
    /// An input read out of range (detail: the channel).
    InputOutOfRange,
    /// The watchdog drove the outputs safe (detail: 1 if the daemon's node was dead).
    Watchdog,
    /// A frame from the daemon was refused or came out of turn.
    DaemonFrame,
    /// The card reported a fault of its own: a stale or duplicated reply, its own
    /// watchdog, a receive error (detail: the contract's status bits).
    CardEvent,
}

const KINDS: usize = 8;
const ALL: [FaultKind; KINDS] = [
    FaultKind::NoReply,
    FaultKind::BadReply,
    FaultKind::Refused,
    FaultKind::DeviceLost,
    FaultKind::InputOutOfRange,
    FaultKind::Watchdog,
    FaultKind::DaemonFrame,
    FaultKind::CardEvent,
];

impl FaultKind {
    /// The fault in words, with its detail.
    pub fn describe(self, detail: u64) -> String {
        match self {
            FaultKind::NoReply => {
                format!("no reply from the card within {detail} µs (a missed sample)")
            }
            FaultKind::BadReply => {
                "a reply from the card could not be read (framing, CRC or layout)".into()
            }
            FaultKind::Refused => {
                format!("the card refused a command (status 0x{detail:04x})")
            }
            FaultKind::DeviceLost => {
                "the device failed or went away (hung up, unplugged or an I/O error)".into()
            }
            FaultKind::InputOutOfRange => format!("input channel {detail} read out of range"),
            FaultKind::Watchdog if detail == 1 => {
                "watchdog: the daemon's node is dead; outputs driven safe".into()
            }
            FaultKind::Watchdog => {
                "watchdog: no frame from the daemon in time; outputs driven safe".into()
            }
            FaultKind::DaemonFrame => {
                "a frame from the daemon was refused (bad header or value, or out of turn)".into()
            }
            FaultKind::CardEvent => format!(
                "the card reported a fault of its own (stale or duplicated reply, its own \
                 watchdog or a receive error; status 0x{detail:x})"
            ),
        }
    }
}

/// Counters the loop writes and the logger reads; allocated once, never locked.
#[derive(Default)]
pub struct FaultCounters {
    count: [AtomicU64; KINDS],
    detail: [AtomicU64; KINDS],
}

impl FaultCounters {
    /// Notes one fault of `kind` (allocation-free, lock-free).
    #[inline]
    pub fn note(&self, kind: FaultKind, detail: u64) {
        self.detail[kind as usize].store(detail, Ordering::Relaxed);
        self.count[kind as usize].fetch_add(1, Ordering::Relaxed);
    }

    /// Faults of `kind` noted so far.
    pub fn count(&self, kind: FaultKind) -> u64 {
        self.count[kind as usize].load(Ordering::Relaxed)
    }
}

/// Turns counter changes into lines: the first fault of a kind at once, then at most one
/// line per `min_gap` per kind, each saying how many faults of the kind it stands for.
pub struct RateLimiter {
    min_gap_ns: u64,
    logged: [u64; KINDS],
    last_line_ns: [Option<u64>; KINDS],
}

impl RateLimiter {
    /// A limiter allowing one line per `min_gap` per kind.
    pub fn new(min_gap: Duration) -> Self {
        Self {
            min_gap_ns: min_gap.as_nanos() as u64,
            logged: [0; KINDS],
            last_line_ns: [None; KINDS],
        }
    }

    /// The lines due at `now_ns`.
    pub fn lines(&mut self, c: &FaultCounters, now_ns: u64) -> Vec<String> {
        let mut out = Vec::new();
        for kind in ALL {
            let i = kind as usize;
            let n = c.count[i].load(Ordering::Relaxed);
            let new = n - self.logged[i];
            if new == 0 {
                continue;
            }
            if let Some(t) = self.last_line_ns[i] {
                if now_ns.saturating_sub(t) < self.min_gap_ns {
                    continue;
                }
            }
            let words = kind.describe(c.detail[i].load(Ordering::Relaxed));
            out.push(if new == 1 {
                format!("hil-daq: fault: {words}")
            } else {
                format!(
                    "hil-daq: fault: {words} ({new} of this kind since the last line, {} \
                     suppressed)",
                    new - 1
                )
            });
            self.logged[i] = n;
            self.last_line_ns[i] = Some(now_ns);
        }
        out
    }
}

/// The logging thread; it logs what is left and ends when dropped.
pub struct FaultLogger {
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl FaultLogger {
    /// Starts a thread that checks `counters` every `every` and writes due lines to
    /// stderr. The thread drops to SCHED_OTHER first: it inherits the caller's policy,
    /// and terminal output has no place at real-time priority.
    pub fn start(counters: Arc<FaultCounters>, every: Duration) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let handle = std::thread::Builder::new()
            .name("hil-daq-log".into())
            .spawn(move || {
                // A thread inherits the driver's SCHED_FIFO; the log is no real-time work.
                let _ = hil_rt::set_current_thread_fifo(None);
                let mut limiter = RateLimiter::new(Duration::from_secs(1));
                loop {
                    let last = s.load(Ordering::Relaxed);
                    for line in limiter.lines(&counters, hil_rt::monotonic_ns()) {
                        eprintln!("{line}");
                    }
                    if last {
                        return;
                    }
                    std::thread::sleep(every);
                }
            })?;
        Ok(Self {
            stop,
            handle: Some(handle),
        })
    }
}

impl Drop for FaultLogger {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn first_fault_at_once_then_one_line_per_gap_with_the_suppressed_count() {
        let c = FaultCounters::default();
        let mut l = RateLimiter::new(Duration::from_secs(1));
        assert!(l.lines(&c, 0).is_empty());
        c.note(FaultKind::NoReply, 400);
        let first = l.lines(&c, S / 10);
        assert_eq!(first.len(), 1, "{first:?}");
        assert!(first[0].contains("no reply from the card within 400 µs"));
        for _ in 0..5 {
            c.note(FaultKind::NoReply, 400);
        }
        c.note(FaultKind::DeviceLost, 0);
        let mid = l.lines(&c, S / 2);
        assert_eq!(mid.len(), 1, "another kind is not held back: {mid:?}");
        assert!(mid[0].contains("went away"));
        let later = l.lines(&c, S / 10 + S);
        assert_eq!(later.len(), 1, "{later:?}");
        assert!(later[0].contains("5 of this kind"), "{later:?}");
        assert!(later[0].contains("4 suppressed"), "{later:?}");
        assert!(l.lines(&c, 10 * S).is_empty(), "nothing new, nothing said");
    }
}
