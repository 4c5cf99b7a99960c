use core::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use shm_schema::{
    Downlink, Header, Uplink, DOWNLINK_ACTUATE, DOWNLINK_BEGIN, STATUS_FRAME_REFUSED, UPLINK_STATUS,
};

use crate::{ExchangeError, IoLink};

/// What an I/O process does with the daemon's frames. The plant simulator and the DAQ
/// driver implement it; [`serve`] runs it over iceoryx2 and [`crate::Loopback`] runs it
/// in the daemon's own thread, so both paths execute the same code.
pub trait IoHandler {
    /// Handles one validated frame; returns the answer, if the frame's kind has one.
    fn handle(&mut self, frame: &Downlink, now_ns: u64) -> Option<Uplink>;

    /// Called when a frame was refused (bad header, NaN output, ...). The default counts
    /// nothing and answers a status with [`STATUS_FRAME_REFUSED`].
    fn refused(&mut self, frame: &Downlink, now_ns: u64) -> Option<Uplink> {
        let mut up = Uplink::new(UPLINK_STATUS, Header::new(frame.header.seq, now_ns, now_ns));
        up.status = STATUS_FRAME_REFUSED;
        Some(up)
    }

    /// Called whenever no frame was waiting (watchdogs live here).
    fn idle(&mut self, _now_ns: u64) -> Option<Uplink> {
        None
    }
}

/// How [`serve`] waits for frames.
#[derive(Clone, Copy, Debug)]
pub struct PollPolicy {
    /// Keep spinning this long after the last frame: the daemon's next frame is expected
    /// within a period, and a wake-up from sleep costs tens of microseconds.
    pub spin_for: Duration,
    /// Sleep between polls once the link has been quiet for `spin_for`.
    pub idle_sleep: Duration,
    /// After an actuation that carries a deadline (realtime mode), sleep until this long
    /// before the next deadline instead of spinning through the period. A process that
    /// spins flat out is throttled by the kernel under SCHED_FIFO (~50 ms per second)
    /// and starved by other work without it; `None` always spins.
    pub wake_guard: Option<Duration>,
}

impl Default for PollPolicy {
    fn default() -> Self {
        Self {
            spin_for: Duration::from_millis(200),
            idle_sleep: Duration::from_micros(500),
            // Above the timer wake-up latency tail of a loaded lab PC or VM (p99 ~190 µs
            // measured here): at 10 kHz it never sleeps and so spins, which measured
            // best (0.2 % missed samples against 5 % with a 40 µs guard); at 1 kHz it
            // sleeps ~0.8 ms per period.
            wake_guard: Some(Duration::from_micros(200)),
        }
    }
}

/// Counters of one [`serve`] run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServeStats {
    /// Frames handled.
    pub frames: u64,
    /// Frames refused.
    pub refused: u64,
    /// Answers that could not be sent.
    pub send_failures: u64,
    /// Sleeps until just before the next deadline (see [`PollPolicy::wake_guard`]).
    pub paced_sleeps: u64,
}

/// Runs `handler` on every frame arriving on `link` until `stop` is set. Polls: spins
/// while frames come, sleeps briefly when the link is quiet.
pub fn serve(
    link: &IoLink,
    handler: &mut impl IoHandler,
    stop: &AtomicBool,
    policy: PollPolicy,
    clock: impl Fn() -> u64,
) -> Result<ServeStats, ExchangeError> {
    let mut stats = ServeStats::default();
    let spin_ns = policy.spin_for.as_nanos() as u64;
    let guard_ns = policy.wake_guard.map(|g| g.as_nanos() as u64);
    let mut period_ns = 0u64;
    let mut last_frame = clock();
    while !stop.load(Ordering::Relaxed) {
        let now = clock();
        match link.try_recv()? {
            Some(frame) => {
                last_frame = now;
                stats.frames += 1;
                let answer = match frame.validate() {
                    Ok(()) => handler.handle(&frame, now),
                    Err(_) => {
                        stats.refused += 1;
                        handler.refused(&frame, now)
                    }
                };
                if let Some(mut up) = answer {
                    up.header.t_sent_ns = clock();
                    if link.send(&up).is_err() {
                        stats.send_failures += 1;
                    }
                }
                match frame.kind {
                    DOWNLINK_BEGIN => period_ns = frame.period_ns,
                    DOWNLINK_ACTUATE if frame.header.t_ref_ns != 0 && period_ns != 0 => {
                        if let Some(guard) = guard_ns {
                            let wake = (frame.header.t_ref_ns + period_ns).saturating_sub(guard);
                            if wake > clock() {
                                hil_rt::sleep_until(wake);
                                stats.paced_sleeps += 1;
                            }
                        }
                    }
                    _ => {}
                }
            }
            None => {
                if let Some(up) = handler.idle(now) {
                    if link.send(&up).is_err() {
                        stats.send_failures += 1;
                    }
                }
                if now.saturating_sub(last_frame) > spin_ns {
                    std::thread::sleep(policy.idle_sleep);
                } else {
                    core::hint::spin_loop();
                }
            }
        }
    }
    Ok(stats)
}
